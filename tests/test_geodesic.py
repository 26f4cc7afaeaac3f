"""Geodesic fields against a plain-Python Dijkstra over the same 8-connected graph."""
import heapq
import math

import jax.numpy as jnp
import numpy as np

from envs import geodesic, scene


def dijkstra(free, sources):
    h, w = free.shape
    dist = np.full((h, w), np.inf)
    heap = [(0.0, r, c) for r, c in zip(*np.nonzero(free & sources))]
    for _, r, c in heap:
        dist[r, c] = 0.0
    heapq.heapify(heap)
    while heap:
        d, r, c = heapq.heappop(heap)
        if d > dist[r, c]:
            continue
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = r + dr, c + dc
                if (dr or dc) and 0 <= rr < h and 0 <= cc < w and free[rr, cc]:
                    if dr and dc and not (free[r + dr, c] and free[r, c + dc]):
                        continue  # no corner cutting
                    nd = d + (math.sqrt(2) if dr and dc else 1.0)
                    if nd < dist[rr, cc]:
                        dist[rr, cc] = nd
                        heapq.heappush(heap, (nd, rr, cc))
    return dist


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
