"""Visual backbones: ResNet (ANN) and its spiking twin, MS-ResNet, both ending in 7x7.

The spiking backbone is an MS-ResNet (membrane shortcut; Hu et al.): each block is
LIF -> conv -> BN -> LIF -> conv -> BN, and the shortcut adds real-valued pre-spike
activations, so every convolution after the stem receives binary spikes and, on a
neuromorphic core, costs accumulates only (SEW-ResNet's spike-add would feed 0/1/2
counts). Direct encoding: the stem (conv + BN, and max-pool for the ImageNet stem)
sees the image once and drives all T steps; a final LIF layer emits the output spikes
(T, B, 7, 7, C). Convolutions run on the merged (T * B) batch; LIF neurons scan over T.
BatchNorm uses running averages unless `train` (always, when the backbone is frozen).
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from spikenav_jax import neurons
from spikenav_jax.config import BackboneConfig

_BN = dict(momentum=0.9, epsilon=1e-5)


def _conv(width, k, stride, name):
    return nn.Conv(
        width,
        (k, k),
        (stride, stride),
        padding=[(k // 2, k // 2)] * 2,
        use_bias=False,
        kernel_init=nn.initializers.kaiming_normal(),
        name=name,
    )


class Stem(nn.Module):
    cfg: BackboneConfig

    @nn.compact
    def __call__(self, x, train: bool):
        if self.cfg.stem == "imagenet":
            x = _conv(self.cfg.stem_width, 7, 2, "conv")(x)
            x = nn.BatchNorm(use_running_average=not train, name="bn", **_BN)(x)
            return x  # pooled after the activation
        x = _conv(self.cfg.stem_width, 3, 2, "conv")(x)
        return nn.BatchNorm(use_running_average=not train, name="bn", **_BN)(x)


def _pool(x, cfg: BackboneConfig):
    if cfg.stem == "imagenet":
        return nn.max_pool(x, (3, 3), (2, 2), padding=[(1, 1), (1, 1)])
    return x


class BasicBlock(nn.Module):
    """ResNet's basic block (ReLU)."""

    width: int
    stride: int

    @nn.compact
    def __call__(self, x, train: bool):
        y = _conv(self.width, 3, self.stride, "conv1")(x)
        y = nn.relu(nn.BatchNorm(use_running_average=not train, name="bn1", **_BN)(y))
        y = _conv(self.width, 3, 1, "conv2")(y)
        y = nn.BatchNorm(use_running_average=not train, name="bn2", scale_init=nn.initializers.zeros, **_BN)(y)
        if self.stride != 1 or x.shape[-1] != self.width:
            x = _conv(self.width, 1, self.stride, "down")(x)
            x = nn.BatchNorm(use_running_average=not train, name="down_bn", **_BN)(x)
        return nn.relu(x + y)


class ResNet(nn.Module):
    """(B, H, W, 3) float -> (B, 7, 7, C) ReLU features."""

    cfg: BackboneConfig

    @nn.compact
    def __call__(self, x, train: bool = False):
        x = _pool(nn.relu(Stem(self.cfg, name="stem")(x, train)), self.cfg)
        for i, (w, n, s) in enumerate(zip(self.cfg.widths, self.cfg.blocks, self.cfg.strides)):
            for j in range(n):
                x = BasicBlock(w, s if j == 0 else 1, name=f"layer{i + 1}_{j}")(x, train)
        return x


def _merge(x):  # (T, B, ...) -> (T * B, ...)
    return x.reshape((-1,) + x.shape[2:])


def _split(x, t):  # (T * B, ...) -> (T, B, ...)
    return x.reshape((t, -1) + x.shape[1:])


class MSBlock(nn.Module):
    """Membrane-shortcut block on real-valued (T, B, H, W, C) pre-activations."""

    width: int
    stride: int
    leak: float
    threshold: float
    surrogate: str
    alpha: float

    @nn.compact
    def __call__(self, x, train: bool):
        t = x.shape[0]
        lif = lambda c: neurons.lif_run(c, self.leak, self.threshold, self.surrogate, self.alpha)
        s = lif(x)  # binary spikes into every convolution
        y = _conv(self.width, 3, self.stride, "conv1")(_merge(s))
        y = nn.BatchNorm(use_running_average=not train, name="bn1", **_BN)(y)
        y = _conv(self.width, 3, 1, "conv2")(_merge(lif(_split(y, t))))
        y = _split(nn.BatchNorm(use_running_average=not train, name="bn2", **_BN)(y), t)
        if self.stride != 1 or x.shape[-1] != self.width:
            x = _conv(self.width, 1, self.stride, "down")(_merge(s))
            x = _split(nn.BatchNorm(use_running_average=not train, name="down_bn", **_BN)(x), t)
        return x + y


class SpikingResNet(nn.Module):
    """(B, H, W, 3) float -> (T, B, 7, 7, C) binary spikes (MS-ResNet)."""

    cfg: BackboneConfig
    time_steps: int = 4
    leak: float = 0.5
    threshold: float = 1.0
    surrogate: str = "atan"
    alpha: float = 2.0

    @nn.compact
    def __call__(self, x, train: bool = False):
        x = _pool(Stem(self.cfg, name="stem")(x, train), self.cfg)
        x = jnp.broadcast_to(x, (self.time_steps,) + x.shape)  # direct encoding
        for i, (w, n, s) in enumerate(zip(self.cfg.widths, self.cfg.blocks, self.cfg.strides)):
            for j in range(n):
                x = MSBlock(
                    w,
                    s if j == 0 else 1,
                    self.leak,
                    self.threshold,
                    self.surrogate,
                    self.alpha,
                    name=f"layer{i + 1}_{j}",
                )(x, train)
        return neurons.lif_run(x, self.leak, self.threshold, self.surrogate, self.alpha)


def normalise(rgb: jax.Array) -> jax.Array:
    """uint8 RGB -> float, ImageNet mean/std (the backbones' input convention)."""
    mean = jnp.array([0.485, 0.456, 0.406])
    std = jnp.array([0.229, 0.224, 0.225])
    return (rgb.astype(jnp.float32) / 255.0 - mean) / std
