"""Frozen agent configurations with the `smoke`, `cpu` and `paper` presets."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from envs.config_tools import ConfigError
from spikenav_jax import presets
from spikenav_jax.neurons import DEFAULT_ALPHA, SURROGATES

MODELS = ("spikingnav", "annnav", "sse_only", "spn_only", "lif_gru")
BASELINES = ("blind",)  # evaluated beside every trained model, not a model of the paper's
# which encoder and which recurrent core each variant composes ("none": goal sensor only)
VARIANTS = {
    "annnav": ("ann", "gru"),
    "sse_only": ("sse", "gru"),
    "spn_only": ("ann", "spn"),
    "spikingnav": ("sse", "spn"),
    "lif_gru": ("sse", "lif_gru"),
    "blind": ("none", "gru"),
}


class AgentConfigError(ConfigError):
    """An agent option is unknown or out of range (the message names it); commands
    report it in one line with exit status 2, like every ConfigError."""


@dataclass(frozen=True)
class BackboneConfig:
    """A ResNet ending in a 7x7 map. stem "imagenet": 7x7/2 conv + 3x3/2 max-pool (224 ->
    56); "small": 3x3/2 conv (56 -> 28)."""

    stem: str = "imagenet"
    stem_width: int = 64
    widths: tuple[int, ...] = (64, 128, 256, 512)
    blocks: tuple[int, ...] = (2, 2, 2, 2)
    strides: tuple[int, ...] = (1, 2, 2, 2)
    input_size: int = 224

    @property
    def out_channels(self) -> int:
        return self.widths[-1]


@dataclass(frozen=True)
class AgentConfig:
    model: str = "spikingnav"
    task: str = "objectnav"
    backbone: BackboneConfig = field(default_factory=BackboneConfig)
    time_steps: int = 4  # T, the spiking backbone's internal steps (direct encoding)
    backbone_leak: float = 0.5  # LIF neurons of the SSE (fixed; the sweep is over the SPN's)
    backbone_threshold: float = 1.0
    hidden: int = 512  # recurrent state size (GRU and SPN)
    leak: float = 0.5  # the SPN's lambda, in (0, 1)
    threshold: float = 1.0  # the SPN's theta, > 0
    # the SPN's membrane never goes below -membrane_floor * threshold (spn.py says why);
    # None: unbounded below, the paper's equations as written
    membrane_floor: float | None = 1.0
    surrogate: str = "atan"
    alpha: float = DEFAULT_ALPHA["atan"]
    compress: tuple[int, int] = (128, 32)  # compressor channels: D_z = 32
    goal_dim: int = 32  # D_q
    fusion: tuple[int, int] = (128, 32)
    num_categories: int = 12
    # the agent's last executed action as an input (as DD-PPO's agents have it): one-hot,
    # zeros at an episode's start, embedded to `action_dim` features beside the encoder's
    # output. With the expert's turn commitment the label of a turn under way depends on
    # that action, which the agent then sees instead of inferring it
    prev_action: bool = False
    action_dim: int = 32
    # RGB-D (the paper's input "depends on the enabled sensor configuration"): the camera
    # renders depth too, and each cell of the backbone's 7x7 map gains one binary channel
    # per bin, set where the nearest surface the cell sees is nearer than the bin (metres;
    # a thermometer code, so the spiking features stay spikes). At 56x56 and 0.88 m up the
    # frame hides the floor for any wall nearer than 1.4 m, so RGB alone cannot tell a wall
    # in the way from one a few steps off (docs/results.md); the bins resolve the 0.43 m of
    # a blocked step
    depth: bool = False
    depth_bins: tuple[float, ...] = (0.3, 0.45, 0.6, 0.8, 1.0, 1.5, 2.0, 3.0)

    @property
    def num_actions(self) -> int:
        return 4 if self.task == "pointnav" else 6

    @property
    def encoder(self) -> str:
        return VARIANTS[self.model][0]

    @property
    def core(self) -> str:
        return VARIANTS[self.model][1]

    @property
    def d_in(self) -> int:
        return 7 * 7 * self.fusion[-1]


def _increasing_positive(xs: tuple[float, ...]) -> bool:
    return len(xs) >= 1 and xs[0] > 0 and all(a < b for a, b in zip(xs, xs[1:]))


def check(cfg: AgentConfig) -> AgentConfig:
    rules = [
        (cfg.model in MODELS + BASELINES, "model", f"one of {MODELS}"),
        (cfg.task in ("pointnav", "objectnav"), "task", "pointnav or objectnav"),
        (0 < cfg.leak < 1, "leak", "in (0, 1)"),
        (cfg.threshold > 0, "threshold", "> 0"),
        (cfg.membrane_floor is None or cfg.membrane_floor > 0, "membrane_floor", "> 0 or None"),
        (0 < cfg.backbone_leak < 1, "backbone_leak", "in (0, 1)"),
        (cfg.backbone_threshold > 0, "backbone_threshold", "> 0"),
        (cfg.surrogate in SURROGATES, "surrogate", f"one of {SURROGATES}"),
        (cfg.alpha > 0, "alpha", "> 0"),
        (cfg.time_steps >= 1, "time_steps", ">= 1"),
        (cfg.hidden >= 1, "hidden", ">= 1"),
        (cfg.action_dim >= 1, "action_dim", ">= 1"),
        (_increasing_positive(cfg.depth_bins), "depth_bins", "one or more increasing distances > 0 (metres)"),
        (not (cfg.depth and cfg.encoder == "none"), "depth", "false for the blind baseline (it has no camera)"),
        (cfg.backbone.stem in ("imagenet", "small"), "stem", "imagenet or small"),
        (
            len(cfg.backbone.widths) == len(cfg.backbone.blocks) == len(cfg.backbone.strides),
            "widths/blocks/strides",
            "of equal length",
        ),
    ]
    for ok, name, allowed in rules:
        if not ok:
            raise AgentConfigError(
                f"{name} must be {allowed}, got {getattr(cfg, name, None)!r}"
                if hasattr(cfg, name)
                else f"{name} must be {allowed}"
            )
    return cfg


def resolve(model: str = "spikingnav", task: str = "objectnav", preset: str = "cpu", **overrides) -> AgentConfig:
    if preset not in presets.AGENT:
        raise AgentConfigError(f"preset must be one of {presets.NAMES}, got {preset!r}")
    table = dict(presets.AGENT[preset])
    if VARIANTS.get(model, ("",))[0] == "none":
        table.pop("depth", None)  # the blind agent has no camera to read depth from
    if "backbone" in table:
        table["backbone"] = BackboneConfig(**table["backbone"])
    base = AgentConfig(model=model, task=task, **table)
    names = {f.name for f in dataclasses.fields(AgentConfig)}
    bad = sorted(set(overrides) - names)
    if bad:
        raise AgentConfigError(f"unknown agent option {bad[0]!r}; allowed: {sorted(names)}")
    if "surrogate" in overrides and "alpha" not in overrides:
        overrides["alpha"] = DEFAULT_ALPHA.get(overrides["surrogate"], 1.0)
    if "depth_bins" in overrides:  # a list from the command line or a run's config.json
        overrides["depth_bins"] = tuple(float(b) for b in overrides["depth_bins"])
    return check(dataclasses.replace(base, **overrides))
