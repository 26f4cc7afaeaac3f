"""The world: scenes, geodesics, renderer, PointNav/ObjectNav, wrappers.

env = envs.make("objectnav", preset="cpu")            # train pool, 500-step episodes
env = envs.make("pointnav", preset="cpu", split="val") # fixed val set, 300 steps
state = env.reset(jax.random.PRNGKey(0)); state = env.step(state, 0)
"""

from __future__ import annotations

import dataclasses

from envs import mapfile
from envs.config import PRESETS, SPLITS, TASKS, WORLDS, ConfigError, EnvConfig, resolve
from envs.episodes import Episode, eval_set, stack, train_pool
from envs.tasks import ACTION_NAMES, METRICS, NavEnv

__all__ = [
    "make",
    "resolve",
    "NavEnv",
    "Episode",
    "EnvConfig",
    "ConfigError",
    "TASKS",
    "PRESETS",
    "WORLDS",
    "SPLITS",
    "ACTION_NAMES",
    "METRICS",
]


def make(
    task: str,
    preset: str = "cpu",
    split: str = "train",
    pool: Episode | None = None,
    map_file: str | None = None,
    **overrides,
) -> NavEnv:
    """A brax `Env` for one agent of `task` ("pointnav" or "objectnav").

    split "train" draws resets from a generated train pool (episodes of `max_steps`);
    "val"/"test" from the fixed evaluation set (episodes of `eval_max_steps`). Keyword
    overrides name any config field (see `envs.config`); `pool` replaces the episodes;
    `map_file` plays the episodes of a hand-drawn map (see `envs.mapfile`).
    """
    cfg = resolve(task, preset, **overrides)
    if split not in SPLITS:
        raise ConfigError(f"split must be one of {SPLITS}, got {split!r}")
    if split != "train":
        cfg = dataclasses.replace(cfg, task=dataclasses.replace(cfg.task, max_steps=cfg.task.eval_max_steps))
    if map_file is not None:
        pool = stack(mapfile.episodes(mapfile.load(map_file, cfg), cfg))
    if pool is None:
        pool = train_pool(cfg) if split == "train" else eval_set(cfg, split)
    return NavEnv(cfg, pool)
