"""Geodesic distances on the free-space grid, in JAX (vmappable, bounded loops).

The navigation grid subdivides each scene cell into `subdiv` x `subdiv` sub-cells. A
sub-cell is free when its centre is at least the agent radius from every blocking
cell (the free space eroded by the agent's disc). Distances follow 8-connected moves
(cost 1 straight, sqrt(2) diagonal, in sub-cells; no corner cutting), relaxed to a
fixed point by a bounded `while_loop`: a Bellman-Ford sweep per iteration. Fields are
computed once per episode; a step only looks one up (`distance_at`).
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp

INF = jnp.inf
SQRT2 = math.sqrt(2.0)
# (dy, dx, cost in sub-cells); diagonals need both orthogonal neighbours free.
_MOVES = ((-1, 0, 1.0), (1, 0, 1.0), (0, -1, 1.0), (0, 1, 1.0),
          (-1, -1, SQRT2), (-1, 1, SQRT2), (1, -1, SQRT2), (1, 1, SQRT2))


def _shift(x: jax.Array, dy: int, dx: int, fill) -> jax.Array:
    """y[i, j] = x[i + dy, j + dx], `fill` outside."""
    h, w = x.shape
    padded = jnp.pad(x, 1, constant_values=fill)
    return jax.lax.dynamic_slice(padded, (1 + dy, 1 + dx), (h, w))


def free_subgrid(blocking: jax.Array, subdiv: int, radius_m: float, cell_m: float) -> jax.Array:
    """(G, G) bool blocking cells -> (G*subdiv, G*subdiv) bool free sub-cells.

    A sub-cell is free iff the distance from its centre to every blocking cell square
    is >= `radius_m` (and its own cell is not blocking).
    """
    g = blocking.shape[0]
    n = g * subdiv
    sub = cell_m / subdiv
    centres = (jnp.arange(n) + 0.5) * sub  # (n,) metres
    reach = int(math.ceil(radius_m / cell_m)) + 1
    ci = jnp.arange(n) // subdiv  # cell index of each sub-cell row / column
    free = ~jnp.repeat(jnp.repeat(blocking, subdiv, 0), subdiv, 1)
    for oy in range(-reach, reach + 1):
        for ox in range(-reach, reach + 1):
            cy = jnp.clip(ci + oy, 0, g - 1)
            cx = jnp.clip(ci + ox, 0, g - 1)
            blocked = blocking[cy[:, None], cx[None, :]]
            # distance from a sub-cell centre to the square of cell (cy, cx)
            dy = jnp.maximum(jnp.maximum(cy * cell_m - centres, centres - (cy + 1) * cell_m), 0.0)
            dx = jnp.maximum(jnp.maximum(cx * cell_m - centres, centres - (cx + 1) * cell_m), 0.0)
            near = dy[:, None] ** 2 + dx[None, :] ** 2 < radius_m**2
            free = free & ~(blocked & near)
    return free


def distance_field(free: jax.Array, sources: jax.Array, max_iters: int | None = None) -> jax.Array:
    """Geodesic distance (in sub-cells) from every free sub-cell to the `sources` set.

    free, sources: (N, N) bool. Returns (N, N) float32, `inf` where unreachable or blocked.
    """
    n_h, n_w = free.shape
    max_iters = max_iters or n_h * n_w
    dist0 = jnp.where(free & sources, 0.0, INF).astype(jnp.float32)
    # Diagonal moves are legal only when both orthogonal neighbours are free.
    legal = []
    for dy, dx, _ in _MOVES:
        ok = free & _shift(free, dy, dx, False)
        if dy and dx:
            ok = ok & _shift(free, dy, 0, False) & _shift(free, 0, dx, False)
        legal.append(ok)

    def sweep(dist):
        best = dist
        for (dy, dx, cost), ok in zip(_MOVES, legal):
            best = jnp.minimum(best, jnp.where(ok, _shift(dist, dy, dx, INF) + cost, INF))
        return jnp.where(free, best, INF)

    def cond(carry):
        i, _, changed = carry
        return changed & (i < max_iters)

    def body(carry):
        i, dist, _ = carry
        new = sweep(dist)
        return i + 1, new, jnp.any(new != dist)

    _, dist, _ = jax.lax.while_loop(cond, body, (0, dist0, jnp.array(True)))
    return dist


def subcell_of(pos: jax.Array, sub_m: float, n: int) -> jax.Array:
    """(..., 2) metres (x, y) -> (..., 2) int32 sub-cell indices (row, col), clipped."""
    col = jnp.clip(jnp.floor(pos[..., 0] / sub_m), 0, n - 1).astype(jnp.int32)
    row = jnp.clip(jnp.floor(pos[..., 1] / sub_m), 0, n - 1).astype(jnp.int32)
    return jnp.stack([row, col], -1)


def distance_at(field: jax.Array, pos: jax.Array, sub_m: float, window: int = 2) -> jax.Array:
    """Geodesic distance in metres from a continuous position (x, y) to the field's sources.

    field: (n, n) metres (`distance_field` * sub_m). The result is the min over the
    sub-cells c within `window` of pos of field[c] + |pos - c|: continuous in pos,
    defined for every position the collision rule allows, and a little shorter than the
    octile field where a straight hop beats the 8-connected path. `inf` when no nearby
    sub-cell is reachable.
    """
    n = field.shape[0]
    rc = subcell_of(pos, sub_m, n)
    offs = jnp.arange(-window, window + 1)
    rows = jnp.clip(rc[0] + offs, 0, n - 1)
    cols = jnp.clip(rc[1] + offs, 0, n - 1)
    vals = field[rows[:, None], cols[None, :]]
    cy = (rows + 0.5) * sub_m
    cx = (cols + 0.5) * sub_m
    hop = jnp.sqrt((cy[:, None] - pos[1]) ** 2 + (cx[None, :] - pos[0]) ** 2)
    return jnp.min(vals + hop)
