"""Geodesic fields against a plain-Python Dijkstra over any-angle moves, and against
Euclidean distances in the open and around a corner."""

import heapq
import math

import jax.numpy as jnp
import numpy as np

from envs import geodesic, scene

# Every offset up to 4 sub-cells whose direction is one of the field's 40: written out
# here, not taken from the module, so that a changed move set fails the test.
OFFSETS = [
    (dy, dx)
    for dy in range(-4, 5)
    for dx in range(-4, 5)
    if (dy or dx)
    and math.gcd(dy, dx) == 1
    and sorted((abs(dy), abs(dx))) in ([0, 1], [1, 1], [1, 2], [1, 3], [1, 4], [2, 3])
]


def touched(dy, dx, samples=997):
    """Cells met by the segment between the two centres, by dense sampling; a point on
    a cell boundary (or a corner) counts for every cell it touches."""
    cells = set()
    for t in np.linspace(0, 1, samples):
        y, x = t * dy, t * dx
        ys = {math.floor(y + 0.5 + e) for e in (-1e-9, 1e-9)}
        xs = {math.floor(x + 0.5 + e) for e in (-1e-9, 1e-9)}
        cells |= {(a, b) for a in ys for b in xs}
    return cells


def dijkstra(free, sources):
    h, w = free.shape
    moves = [(dy, dx, math.hypot(dy, dx), touched(dy, dx)) for dy, dx in OFFSETS]
    dist = np.full((h, w), np.inf)
    heap = [(0.0, r, c) for r, c in zip(*np.nonzero(free & sources))]
    for _, r, c in heap:
        dist[r, c] = 0.0
    heapq.heapify(heap)
    inside = lambda r, c: 0 <= r < h and 0 <= c < w and free[r, c]
    while heap:
        d, r, c = heapq.heappop(heap)
        if d > dist[r, c]:
            continue
        for dy, dx, length, cells in moves:
            if all(inside(r + a, c + b) for a, b in cells) and d + length < dist[r + dy, c + dx]:
                dist[r + dy, c + dx] = d + length
                heapq.heappush(heap, (d + length, r + dy, c + dx))
    return dist


def test_the_move_set_has_forty_directions():
    assert len(OFFSETS) == 40 and sorted((m[0], m[1]) for m in geodesic.MOVES) == sorted(OFFSETS)


def test_distance_field_matches_dijkstra_on_random_grids():
    rng = np.random.default_rng(0)
    for _ in range(5):
        free = rng.random((20, 24)) > 0.3
        sources = np.zeros_like(free)
        sources[tuple(rng.integers(0, 20, 2) % [20, 24])] = True
        sources[3, 5] = True
        got = np.asarray(geodesic.distance_field(jnp.asarray(free), jnp.asarray(sources)))
        want = dijkstra(free, sources)
        assert np.array_equal(np.isinf(got), np.isinf(want))
        np.testing.assert_allclose(got[np.isfinite(want)], want[np.isfinite(want)], rtol=1e-5)


def test_open_space_distances_are_euclidean_within_the_bound():
    n = 61
    free = np.ones((n, n), bool)
    src = np.zeros_like(free)
    src[30, 30] = True
    got = np.asarray(geodesic.distance_field(jnp.asarray(free), jnp.asarray(src)))
    rows, cols = np.mgrid[:n, :n]
    euclid = np.hypot(rows - 30, cols - 30)
    ratio = got[euclid > 0] / euclid[euclid > 0]
    bound = 1 / math.cos(math.radians(math.degrees(math.atan2(1, 4)) / 2))  # the widest gap
    assert ratio.min() > 1 - 1e-6 and ratio.max() <= bound + 1e-6
    assert ratio.max() > bound - 1e-3  # the bound is attained: it is the right one
    # at 22.5 and 30 degrees, where 8-connected moves overestimate by 8.1% and 7.0%
    for angle in (22.5, 30.0):
        r, c = 30 + round(28 * math.sin(math.radians(angle))), 30 + round(28 * math.cos(math.radians(angle)))
        assert got[r, c] / euclid[r, c] < 1.01


def test_distances_around_a_corner_match_the_continuous_shortest_path():
    # The quadrant x, y >= 3 m blocked; the agent's centre keeps 0.18 m from it, so the
    # shortest path from the left of the block to below it is two tangents to the
    # 0.18 m circle around the corner (3, 3) and the arc between them.
    g, cell, subdiv, radius = 24, 0.25, 3, 0.18
    blocking = np.zeros((g, g), bool)
    blocking[12:, 12:] = True
    free = np.asarray(geodesic.free_subgrid(jnp.asarray(blocking), subdiv, radius, cell))
    sub = cell / subdiv
    corner = np.array([3.0, 3.0])
    for s_rc, t_rc in [((66, 12), (12, 66)), ((66, 30), (30, 66)), ((69, 32), (2, 69)), ((70, 6), (24, 70))]:
        src = np.zeros_like(free)
        src[s_rc] = True
        field = np.asarray(geodesic.distance_field(jnp.asarray(free), jnp.asarray(src))) * sub
        s, t = [(np.array([rc[1], rc[0]]) + 0.5) * sub - corner for rc in (s_rc, t_rc)]
        ds, dt = np.linalg.norm(s), np.linalg.norm(t)
        around = (math.atan2(t[1], t[0]) - math.atan2(s[1], s[0])) % (2 * math.pi)  # via the free side
        arc = around - math.acos(radius / ds) - math.acos(radius / dt)
        assert arc > 0  # the path does wrap the corner
        exact = math.sqrt(ds**2 - radius**2) + math.sqrt(dt**2 - radius**2) + radius * arc
        # 0.75% from the directions, and up to two sub-cells (0.17 m) from rounding the
        # 0.18 m arc through sub-cell centres
        assert exact - 0.01 <= field[t_rc] <= exact * 1.0075 + 2 * sub, (s_rc, t_rc, field[t_rc], exact)


def test_free_subgrid_matches_brute_force_erosion():
    rng = np.random.default_rng(1)
    blocking = rng.random((8, 8)) > 0.75
    cell, radius, s = 0.25, 0.18, 3
    got = np.asarray(geodesic.free_subgrid(jnp.asarray(blocking), s, radius, cell))
    want = np.ones((24, 24), bool)
    for i in range(24):
        for j in range(24):
            y, x = (i + 0.5) * cell / s, (j + 0.5) * cell / s
            for r, c in zip(*np.nonzero(blocking)):
                dy = max(r * cell - y, y - (r + 1) * cell, 0)
                dx = max(c * cell - x, x - (c + 1) * cell, 0)
                if dx * dx + dy * dy < radius * radius:
                    want[i, j] = False
    assert np.array_equal(got, want)


def test_distance_at_is_euclidean_in_open_space_and_continuous():
    free = np.ones((24, 24), bool)
    src = np.zeros_like(free)
    src[12, 12] = True
    field = geodesic.distance_field(jnp.asarray(free), jnp.asarray(src)) * 0.125
    goal = np.array([12.5, 12.5]) * 0.125
    for off in ([0.1, 0.0], [0.05, -0.07], [0.2, 0.2]):
        p = goal + np.array(off)
        d = float(geodesic.distance_at(field, jnp.asarray(p, jnp.float32), 0.125))
        assert abs(d - np.linalg.norm(off)) < 1e-5
    a = float(geodesic.distance_at(field, jnp.asarray(goal + [0.6, 0.3], jnp.float32), 0.125))
    b = float(geodesic.distance_at(field, jnp.asarray(goal + [0.6, 0.301], jnp.float32), 0.125))
    assert abs(a - b) < 0.01


def test_scene_free_space_is_one_component(pointnav):
    sc = jax_tree_take(pointnav.pool.scene, 0)
    free = scene.navigable(np.asarray(sc.kind), pointnav.cfg.task, pointnav.cfg.scene.cell_m)
    src = np.zeros_like(free)
    src[tuple(np.argwhere(free)[0])] = True
    assert np.isfinite(dijkstra(free, src)[free]).all()


def jax_tree_take(tree, i):
    import jax

    return jax.tree.map(lambda x: np.asarray(x[i]), tree)
