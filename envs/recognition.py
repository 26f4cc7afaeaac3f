"""The in-world recognition data set: rendered egocentric views, each labelled with the
ObjectNav category that covers the most pixels, or "none" (label 12) when no target
covers at least `min_fraction` of the view. Train, val and test views come from the
disjoint scene-seed ranges of their splits. It pretrains the backbones (no ImageNet
weights can be had here) and is the recognition half of the retention figure.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from envs import catalog, presets, render
from envs import scene as scene_lib
from envs.config import EnvConfig, split_seed

NONE = catalog.NUM_CATEGORIES  # the 13th class
LABELS = catalog.CATEGORIES + ("none",)
DEPTH_GRID = 7  # the backbones' output grid: each view's depth target, (7, 7) cells


@dataclass(frozen=True)
class RecognitionConfig:
    scenes: dict  # split -> number of scenes
    views_per_scene: int = 64
    min_fraction: float = 0.005  # of the image's pixels, for a label other than none
    horizons_deg: tuple[float, ...] = (0.0, 30.0)
    aimed: float = 0.7  # fraction of views aimed at a target instance 0.4-2.5 m away


PRESETS = {name: RecognitionConfig(**presets.RECOGNITION[name]) for name in presets.NAMES}


def label_of(pixels: jax.Array, obj_kind: jax.Array, total: int, min_fraction: float) -> jax.Array:
    """The category with the most pixels (summed over its instances), or NONE."""
    per_cat = (
        jnp.zeros(catalog.NUM_CATEGORIES, jnp.int32)
        .at[jnp.clip(obj_kind, 0, catalog.NUM_CATEGORIES - 1)]
        .add(jnp.where((obj_kind >= 0) & (obj_kind < catalog.NUM_CATEGORIES), pixels, 0))
    )
    best = jnp.argmax(per_cat)
    return jnp.where(per_cat[best] >= min_fraction * total, best, NONE).astype(jnp.int32)


def depth_cells(depth: jax.Array, grid: int = DEPTH_GRID) -> jax.Array:
    """(..., H, W, 1) metres -> (..., grid, grid) the mean log(1 + depth) of each cell."""
    *lead, h, w, _ = depth.shape
    if h % grid or w % grid:
        raise ValueError(f"camera width/height must be multiples of {grid} for the depth target, got {w}x{h}")
    cells = jnp.log1p(depth[..., 0]).reshape(*lead, grid, h // grid, grid, w // grid)
    return cells.mean((-3, -1))


def build(env_cfg: EnvConfig, rec: RecognitionConfig, split: str, seed: int = 0) -> dict:
    """{'rgb': (V, H, W, 3) uint8, 'label': (V,) int32, 'scene': (V,) int32, 'depth':
    (V, 7, 7) float32 (`depth_cells`)} for `split`."""
    cam, world = env_cfg.camera, env_cfg.scene
    sub = world.cell_m / env_cfg.task.geodesic_subdiv
    total = cam.width * cam.height
    draw = jax.jit(
        jax.vmap(
            lambda sc, p, y, h: _labelled(render.render(sc, p, y, h, cam, world), sc, total, rec.min_fraction),
            in_axes=(None, 0, 0, 0),
        )
    )
    rng = np.random.default_rng([seed, ("train", "val", "test").index(split)])
    rgbs, labels, scenes, depths = [], [], [], []
    for i in range(rec.scenes[split]):
        sc = scene_lib.generate(split_seed(split, i), world, env_cfg.task)
        pos, yaw = _poses(rng, sc, env_cfg, rec, sub)
        hor = rng.choice(rec.horizons_deg, rec.views_per_scene).astype(np.float32)
        rgb, lab, depth = draw(jax.tree.map(jnp.asarray, sc), pos, yaw, hor)
        rgbs.append(np.asarray(rgb))
        labels.append(np.asarray(lab))
        depths.append(np.asarray(depth))
        scenes.append(np.full(rec.views_per_scene, int(sc.scene_id), np.int32))
    return {
        "rgb": np.concatenate(rgbs),
        "label": np.concatenate(labels),
        "scene": np.concatenate(scenes),
        "depth": np.concatenate(depths),
    }


def _labelled(frame, sc, total, min_fraction):
    return frame.rgb, label_of(frame.pixels, sc.obj_kind, total, min_fraction), depth_cells(frame.depth)


def _poses(rng, sc, env_cfg: EnvConfig, rec: RecognitionConfig, sub: float):
    """Free positions, and yaws: random, or aimed (with +-20 degrees) at a target."""
    free = np.argwhere(scene_lib.navigable(np.asarray(sc.kind), env_cfg.task, env_cfg.scene.cell_m))
    centres = np.stack([(free[:, 1] + 0.5) * sub, (free[:, 0] + 0.5) * sub], -1)
    kinds = np.asarray(sc.obj_kind)
    targets = np.nonzero((kinds >= 0) & (kinds < catalog.NUM_CATEGORIES))[0]
    pos, yaw = [], []
    for _ in range(rec.views_per_scene):
        if len(targets) and rng.random() < rec.aimed:
            obj = np.asarray(sc.obj_pos[rng.choice(targets)])
            d = np.linalg.norm(centres - obj, axis=1)
            near = np.nonzero((d >= 0.4) & (d <= 2.5))[0]
            if len(near):
                p = centres[rng.choice(near)]
                pos.append(p)
                yaw.append(np.arctan2(*(obj - p)[::-1]) + np.deg2rad(rng.uniform(-20, 20)))
                continue
        pos.append(centres[rng.integers(len(centres))])
        yaw.append(rng.uniform(0, 2 * np.pi))
    return np.asarray(pos, np.float32), np.asarray(yaw, np.float32)
