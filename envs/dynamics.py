"""Agent motion: a disc of `agent_radius_m` moving on the cell grid.

A MoveAhead is checked at `move_substeps` evenly spaced points along its segment; the
agent advances to the last point before the first collision (so it stops at, or
slides no further than, the free space allows). A position collides when the disc
overlaps any blocking cell square or leaves the grid.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from envs.config import TaskConfig


def collides(blocking: jax.Array, pos: jax.Array, radius: float, cell: float) -> jax.Array:
    """Whether a disc at pos (..., 2) metres overlaps a blocking cell. Returns (...,) bool."""
    g = blocking.shape[0]
    col = jnp.floor(pos[..., 0] / cell).astype(jnp.int32)
    row = jnp.floor(pos[..., 1] / cell).astype(jnp.int32)
    reach = int(radius // cell) + 1
    hit = (col < 0) | (row < 0) | (col >= g) | (row >= g)
    for oy in range(-reach, reach + 1):
        for ox in range(-reach, reach + 1):
            r, c = row + oy, col + ox
            blocked = blocking[jnp.clip(r, 0, g - 1), jnp.clip(c, 0, g - 1)]
            blocked = blocked | (r < 0) | (c < 0) | (r >= g) | (c >= g)
            dy = jnp.maximum(jnp.maximum(r * cell - pos[..., 1], pos[..., 1] - (r + 1) * cell), 0.0)
            dx = jnp.maximum(jnp.maximum(c * cell - pos[..., 0], pos[..., 0] - (c + 1) * cell), 0.0)
            hit = hit | (blocked & (dx * dx + dy * dy < radius * radius))
    return hit


def move_ahead(
    blocking: jax.Array, pos: jax.Array, yaw: jax.Array, dist: jax.Array, cfg: TaskConfig, cell: float
) -> tuple[jax.Array, jax.Array]:
    """Moves up to `dist` metres along yaw. Returns (new pos (2,), distance moved)."""
    fracs = jnp.arange(1, cfg.move_substeps + 1) / cfg.move_substeps
    heading = jnp.stack([jnp.cos(yaw), jnp.sin(yaw)])
    pts = pos + (fracs * dist)[:, None] * heading
    ok = jnp.cumprod(~collides(blocking, pts, cfg.agent_radius_m, cell))  # free prefix
    frac = jnp.max(jnp.where(ok > 0, fracs, 0.0))
    return pos + frac * dist * heading, frac * dist
