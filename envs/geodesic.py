"""Geodesic distances on the free-space grid, in JAX (vmappable, bounded loops).

The navigation grid subdivides each scene cell into `subdiv` x `subdiv` sub-cells. A
sub-cell is free when its centre is at least the agent radius from every blocking
cell (the free space eroded by the agent's disc). Distances are any-angle to within
0.75%: besides the 8 neighbours, a sub-cell reaches the 32 others at offsets up to 4
sub-cells along the directions (4, 1), (3, 1), (2, 1), (3, 2) and their mirrors, each
move costing its Euclidean length, legal when every sub-cell its segment touches is
free. In open space a straight line whose direction falls between two adjacent of the
40 directions is matched by a mix of the two (adjacent directions form a unimodular
pair, so every grid offset in between is such a mix); the widest gap, 14.04 degrees,
bounds the excess by 1 / cos(7.02 deg) - 1 = 0.75% (an 8-connected grid: 8.2%).
Relaxed to a fixed point by a bounded `while_loop`, one Bellman-Ford sweep per
iteration. Fields are computed once per episode; a step only looks one up
(`distance_at`).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

INF = jnp.inf
# First-octant directions (dx, dy), consecutive pairs with determinant 1.
_OCTANT = ((1, 0), (4, 1), (3, 1), (2, 1), (3, 2), (1, 1))
REACH = max(max(d) for d in _OCTANT)  # sub-cells


def _cover(dy: int, dx: int) -> tuple[tuple[int, int], ...]:
    """Offsets of the sub-cells whose closed square meets the segment from the centre
    of (0, 0) to that of (dy, dx): a segment through a corner touches all four cells
    around it, so a diagonal step needs both orthogonal neighbours free."""
    cells = []
    for oy in range(min(0, dy) - 1, max(0, dy) + 2):
        for ox in range(min(0, dx) - 1, max(0, dx) + 2):
            lo, hi = 0.0, 1.0  # the segment's parameter range inside the square
            for d, c in ((dy, oy), (dx, ox)):
                if d == 0:
                    lo = lo if abs(c) <= 0.5 else 2.0
                else:
                    t1, t2 = sorted(((c - 0.5) / d, (c + 0.5) / d))
                    lo, hi = max(lo, t1), min(hi, t2)
            if lo <= hi + 1e-9:
                cells.append((oy, ox))
    return tuple(cells)


def _moves() -> tuple[tuple[int, int, float, tuple], ...]:
    """(dy, dx, length in sub-cells, covered offsets) for the 40 moves."""
    offsets = {(sy * a, sx * b) for x, y in _OCTANT for a, b in ((y, x), (x, y)) for sy in (1, -1) for sx in (1, -1)}
    return tuple((dy, dx, math.hypot(dy, dx), _cover(dy, dx)) for dy, dx in sorted(offsets))


MOVES = _moves()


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


def _shifted(padded: jax.Array, dy: int, dx: int, shape) -> jax.Array:
    """y[i, j] = x[i + dy, j + dx] of the array `padded` by REACH on every side."""
    return padded[REACH + dy : REACH + dy + shape[0], REACH + dx : REACH + dx + shape[1]]


def move_costs(free: jax.Array) -> jax.Array:
    """(N, N) bool -> (40, N, N) float32: the length of each move from each sub-cell in
    sub-cells, `inf` where the move touches a blocked sub-cell (or leaves the grid)."""
    padded = jnp.pad(free, REACH, constant_values=False)
    costs = []
    for _dy, _dx, length, cells in MOVES:
        ok = free
        for oy, ox in cells:
            ok = ok & _shifted(padded, oy, ox, free.shape)
        costs.append(jnp.where(ok, jnp.float32(length), INF))
    return jnp.stack(costs)


def distance_field(free: jax.Array, sources: jax.Array, max_iters: int | None = None) -> jax.Array:
    """Geodesic distance (in sub-cells) from every free sub-cell to the `sources` set.

    free, sources: (N, N) bool. Returns (N, N) float32, `inf` where unreachable or blocked.
    """
    max_iters = max_iters or free.shape[0] * free.shape[1]
    dist0 = jnp.where(free & sources, 0.0, INF).astype(jnp.float32)
    costs = move_costs(free)

    def sweep(dist):
        padded = jnp.pad(dist, REACH, constant_values=INF)
        best = dist
        for k, (dy, dx, _, _) in enumerate(MOVES):
            best = jnp.minimum(best, _shifted(padded, dy, dx, dist.shape) + costs[k])
        return best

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


def _hop_covers(window: int) -> np.ndarray:
    """(K, K, K, K) bool for K = 2 window + 1: [i, j] marks the window cells that the
    segment from the centre cell to cell (i, j) touches, the centre cell itself left
    out (the agent may stand in a sub-cell whose centre is too near a wall)."""
    k = 2 * window + 1
    out = np.zeros((k, k, k, k), bool)
    for i in range(k):
        for j in range(k):
            for oy, ox in _cover(i - window, j - window):
                if (oy, ox) != (0, 0):
                    out[i, j, oy + window, ox + window] = True
    return out


def distance_at(field: jax.Array, pos: jax.Array, sub_m: float, window: int = 2) -> jax.Array:
    """Geodesic distance in metres from a continuous position (x, y) to the field's sources.

    field: (n, n) metres (`distance_field` * sub_m). The result is the min over the
    sub-cells c within `window` of pos of field[c] + |pos - c|, over the c whose
    straight hop from pos's sub-cell touches only reachable sub-cells (a hop through a
    wall corner would make a local minimum that traps a greedy follower): continuous
    in pos, and exact where that hop is the start of the shortest path. Where no hop is
    clear (a squeezed corner of the free space) every nearby c counts; `inf` when no
    nearby sub-cell is reachable.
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
    blocked = ~jnp.isfinite(vals)
    clear = ~jnp.any(jnp.asarray(_hop_covers(window)) & blocked, axis=(-2, -1))
    best_clear = jnp.min(jnp.where(clear, vals + hop, INF))
    return jnp.where(jnp.isfinite(best_clear), best_clear, jnp.min(vals + hop))
