"""The Spiking Sensing Encoder and its ANN twin (RobustNav's encoder).

    rgb (B, H, W, 3) uint8 --backbone--> features --compressor (1x1: 128, 32)-->
    concat(goal feature tiled to 7x7: 32) --fusion (1x1: 128, 32)--> flatten r (B, 1568)

(the fusion's first layer takes the goal's part once a step: `Encoder._fusion_in`)

(1x1 convolutions are per-position Dense layers: the same map, faster on XLA's CPU.)
The blind baseline (encoder "none") has no backbone: r is the goal feature alone.
With `cfg.depth` (RGB-D) the features gain the depth code (`depth_code`) as extra
channels of the 7x7 map, which the compressor reads beside the backbone's.

`features` is the (frozen) backbone alone, so PPO can store its output and never rerun
it; `fuse` is the trained rest. In the SSE the compressor and fusion stay spiking over
the backbone's T steps (LIF after each conv but the last); the T steps are collapsed at
the very end by averaging the last conv's output over T (a rate readout), so r is
real-valued like the ANN's. The ANN encoder uses ReLUs (compressor conv-ReLU-conv-ReLU,
fusion conv-ReLU-conv), exactly RobustNav's.
"""

from __future__ import annotations

import flax.linen as nn
import jax.numpy as jnp

from spikenav_jax import backbones, neurons
from spikenav_jax.config import AgentConfig


class GoalEncoder(nn.Module):
    """ObjectNav: Embedding(12, D_q) of the category; PointNav: Linear(2, D_q) of (rho, phi)."""

    cfg: AgentConfig

    @nn.compact
    def __call__(self, goal):
        if self.cfg.task == "objectnav":
            return nn.Embed(self.cfg.num_categories, self.cfg.goal_dim, name="embed")(goal.astype(jnp.int32))
        return nn.Dense(self.cfg.goal_dim, name="linear")(goal.astype(jnp.float32))


def _tile(g, like):  # (B, D) -> (..., B, 7, 7, D) matching like's leading axes
    return jnp.broadcast_to(g[..., None, None, :], like.shape[:-1] + (g.shape[-1],))


def pointwise(dense: nn.Dense, x):
    """A 1x1 convolution: `dense` over the last axis of x (..., C), applied to x flattened
    to (N, C). XLA's CPU dot and its gradient are faster on the 2-D array than on
    (T, B, 7, 7, C): the SSE's compressor and fusion gradient 1.35x, a SpikingNav PPO
    update 1.1-1.18x, with the same results."""
    return dense(x.reshape(-1, x.shape[-1])).reshape(x.shape[:-1] + (dense.features,))


def depth_code(depth, bins: tuple[float, ...], cells: int):
    """depth (B, H, W, 1) metres -> (B, cells, cells, len(bins)) float 0/1: channel j is
    1 where the nearest surface of the cell's (H / cells, W / cells) pixel block is nearer
    than bins[j] (a thermometer code: binary, so the SSE's features stay spikes)."""
    b, h, w, _ = depth.shape
    if h % cells or w % cells:
        raise ValueError(f"depth of {h}x{w} pixels does not split into {cells}x{cells} cells")
    nearest = depth[..., 0].reshape(b, cells, h // cells, cells, w // cells).min((2, 4))
    return (nearest[..., None] < jnp.asarray(bins, jnp.float32)).astype(jnp.float32)


class Encoder(nn.Module):
    """The SSE when cfg.encoder == "sse", else RobustNav's ANN encoder: the same layers,
    with LIF neurons over T steps in place of ReLUs."""

    cfg: AgentConfig

    @property
    def spiking(self) -> bool:
        return self.cfg.encoder == "sse"

    @property
    def blind(self) -> bool:
        return self.cfg.encoder == "none"

    def setup(self):
        c = self.cfg
        self.goal = GoalEncoder(c)
        if self.blind:
            return
        if self.spiking:
            self.backbone = backbones.SpikingResNet(
                c.backbone, c.time_steps, c.backbone_leak, c.backbone_threshold, c.surrogate, c.alpha
            )
        else:
            self.backbone = backbones.ResNet(c.backbone)
        # 1x1 convolutions as per-position Dense layers: the same map, and XLA's CPU dot is
        # about 3x faster than its 1x1 convolution, forward and backward
        self.compress = [nn.Dense(n) for n in c.compress]
        self.fusion = [nn.Dense(n) for n in c.fusion]

    def _act(self, x):
        c = self.cfg
        if self.spiking:
            return neurons.lif_run(x, c.backbone_leak, c.backbone_threshold, c.surrogate, c.alpha)
        return nn.relu(x)

    def features(self, rgb, depth=None, train: bool = False):
        """rgb (B, H, W, 3) uint8 (and with `cfg.depth` depth (B, H, W, 1) metres) ->
        backbone output: (T, B, 7, 7, C) binary spikes (SSE) or (B, 7, 7, C) ReLU
        features (ANN), C the backbone's channels plus len(depth_bins) with depth;
        (B, 0) for the blind baseline."""
        if self.blind:
            return jnp.zeros((rgb.shape[0], 0))
        feats = self.backbone(backbones.normalise(rgb), train)
        if not self.cfg.depth:
            return feats
        if depth is None:
            raise ValueError("this agent reads depth (cfg.depth): pass the observation's depth")
        code = depth_code(depth, self.cfg.depth_bins, feats.shape[-2])
        code = jnp.broadcast_to(code, feats.shape[:-1] + code.shape[-1:])  # the same code each of T
        return jnp.concatenate([feats, code.astype(feats.dtype)], -1)

    def fuse(self, feats, goal):
        """Backbone output, goal (B,) category or (B, 2) (rho, phi) -> r (B, D_in)
        (the blind baseline: r is the goal feature alone, (B, D_q))."""
        if self.blind:
            return self.goal(goal)
        x = self._act(pointwise(self.compress[1], self._act(pointwise(self.compress[0], feats))))
        x = pointwise(self.fusion[1], self._act(self._fusion_in(x, self.goal(goal))))
        if self.spiking:
            x = x.mean(0)  # collapse T: rate readout of the last (non-spiking) layer
        return x.reshape(x.shape[0], -1)

    def _fusion_in(self, x, g):
        """The fusion's first 1x1 layer over concat(x, g tiled over the map): x
        (..., B, 7, 7, C), g (B, D_q) -> (..., B, 7, 7, F). The layer is linear, so the
        goal's part, the same at every position and time step, is one product a step,
        added to each position's (the tiled concatenation costs it 7 x 7 x T products)."""
        dense = self.fusion[0]
        if self.is_initializing():  # the layer's params are made for the whole input
            return pointwise(dense, jnp.concatenate([x, _tile(g, x)], -1))
        kernel, bias = dense.variables["params"]["kernel"], dense.variables["params"]["bias"]
        c = x.shape[-1]
        own = (x.reshape(-1, c) @ kernel[:c]).reshape(x.shape[:-1] + kernel.shape[-1:])
        return own + (g @ kernel[c:] + bias)[..., None, None, :]

    def __call__(self, rgb, goal, depth=None, train: bool = False):
        return self.fuse(self.features(rgb, depth, train), goal)
