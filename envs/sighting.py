"""Where to look for an ObjectNav target from a position: the view the expert takes and
the one each goal-region sub-cell is checked with, so the two agree by construction.

From a position, the sighted instance is the nearest instance of the target category
within `reach` metres; the view faces it (yaw = its bearing) with the horizon, of those
the agent can set (multiples of `look_deg` within the task's limits), nearest to the
depression of the instance's vertical centre. Pure and jittable.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from envs.config import CameraConfig, TaskConfig
from envs.scene import Scene


def sight(scene: Scene, pos: jax.Array, goal_cat: jax.Array, reach: float, task: TaskConfig, cam: CameraConfig):
    """pos (2,) metres -> (has () bool, yaw () radians, horizon () degrees, index () int32)."""
    rel = scene.obj_pos - pos  # (N, 2)
    dist = jnp.linalg.norm(rel, axis=-1)
    ok = (scene.obj_kind == goal_cat) & (dist <= reach)
    index = jnp.argmin(jnp.where(ok, dist, jnp.inf))
    centre = scene.obj_base[index] + scene.obj_h[index] / 2
    down = jnp.rad2deg(jnp.arctan2(cam.camera_height_m - centre, jnp.maximum(dist[index], 1e-3)))
    horizon = jnp.clip(jnp.round(down / task.look_deg) * task.look_deg, task.horizon_min_deg, task.horizon_max_deg)
    yaw = jnp.arctan2(rel[index, 1], rel[index, 0])
    return jnp.any(ok), yaw, horizon, index.astype(jnp.int32)
