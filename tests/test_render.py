"""Rendering invariants on drawn maps, checked against hand-computed geometry."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs import catalog, mapfile, render

ROOM = """\
#########
#.......#
#S......#
#.......#
#########
"""
PILLAR = """\
##########
#........#
#........#
#S..{c}.k..#
#........#
#........#
##########
"""


@pytest.fixture(scope="module")
def cfg():
    return envs.resolve("pointnav", "smoke", width=32, height=32)


_render = jax.jit(render.render, static_argnums=(4, 5))


def view(cfg, text, yaw=0.0, horizon=0.0, cam=None):
    m = mapfile.parse(text, cfg)
    sc = jax.tree.map(jnp.asarray, m.scene)
    return m, _render(
        sc, jnp.asarray(m.start_pos), jnp.float32(yaw), jnp.float32(horizon), cam or cfg.camera, cfg.scene
    )


def test_wall_straight_ahead_has_its_planar_distance(cfg):
    m, f = view(cfg, ROOM)
    depth = np.asarray(f.depth[..., 0])
    h, w = depth.shape
    # the start is at x = 0.375 m; the east wall's face at x = 2.0 m
    want = 2.0 - float(m.start_pos[0])
    assert depth[h // 2, w // 2] == pytest.approx(want, abs=1e-4)
    # planar depth: every pixel of that wall on the horizon row shares it
    assert np.allclose(depth[h // 2, w // 2 - 3 : w // 2 + 3], want, atol=1e-4)


def test_floor_depth_follows_the_pitch(cfg):
    _, f = view(cfg, ROOM, horizon=30.0)
    depth = np.asarray(f.depth[..., 0])
    _, ys = render.intrinsics(cfg.camera)
    slope = ys[-1] + math.tan(math.radians(30))
    assert depth[-1, cfg.camera.width // 2] == pytest.approx(cfg.camera.camera_height_m / slope, rel=1e-4)


def test_object_in_front_is_seen_and_hidden_behind_a_pillar(cfg):
    m, open_view = view(cfg, PILLAR.format(c="."))
    n = int(np.argmax(np.asarray(m.scene.obj_kind) == catalog.CATEGORIES.index("BasketBall")))
    assert bool(open_view.visible[n])
    h, w = open_view.rgb.shape[:2]
    want = float(m.scene.obj_pos[n][0] - m.start_pos[0])
    ball_row = np.argmin(np.abs(np.asarray(open_view.depth[:, w // 2, 0]) - want))
    assert np.asarray(open_view.depth)[ball_row, w // 2, 0] == pytest.approx(want, abs=1e-4)
    r, g, b = np.asarray(open_view.rgb[ball_row, w // 2], float)
    assert r > g > b  # orange
    _, hidden = view(cfg, PILLAR.format(c="#"))
    assert not bool(hidden.visible[n])
    pillar = 1.0 - float(m.start_pos[0])  # the pillar's west face is at x = 1.0 m
    assert np.asarray(hidden.depth)[ball_row, w // 2, 0] == pytest.approx(pillar, abs=1e-4)


def test_narrow_fov_is_the_central_crop(cfg):
    # tan(wide/2) = 2 tan(narrow/2): the narrow camera's rays are the wide camera's
    # central half, pixel for pixel.
    narrow = 39.5
    wide = math.degrees(2 * math.atan(2 * math.tan(math.radians(narrow / 2))))
    cam_w = dataclasses.replace(cfg.camera, width=32, height=32, hfov_deg=wide)
    cam_n = dataclasses.replace(cfg.camera, width=16, height=16, hfov_deg=narrow)
    _, fw = view(cfg, ROOM, yaw=0.3, cam=cam_w)
    _, fn = view(cfg, ROOM, yaw=0.3, cam=cam_n)
    crop = np.asarray(fw.rgb[8:24, 8:24], int)
    assert np.abs(crop - np.asarray(fn.rgb, int)).max() <= 1
    np.testing.assert_allclose(np.asarray(fw.depth[8:24, 8:24]), np.asarray(fn.depth), atol=1e-4)


def test_lower_fov_vertical_angle():
    cam = envs.resolve("objectnav", "cpu", hfov_deg=39.5).camera
    assert cam.vfov_deg == pytest.approx(30.14, abs=0.01)
    assert envs.resolve("objectnav", "cpu").camera.vfov_deg == pytest.approx(63.45, abs=0.01)


def test_views_vary_with_heading(objectnav):
    sc = jax.tree.map(lambda x: x[0], objectnav.pool.scene)
    pos = objectnav.pool.start_pos[0]
    cfg = objectnav.cfg
    frames = [
        np.asarray(_render(sc, pos, jnp.float32(y), jnp.float32(30), cfg.camera, cfg.scene).rgb)
        for y in np.linspace(0, 2 * np.pi, 4, endpoint=False)
    ]
    for i in range(4):
        assert frames[i].std() > 5  # shaded, textured: not a flat fill
        for j in range(i):
            assert np.abs(frames[i].astype(int) - frames[j]).mean() > 5


def _sampled_ray(kind, pos_c, d, t_max=80.0, dt=1e-3):
    """The cells along pos_c + t * d sampled every dt (cells of planar depth): a brute
    reference for the DDA. Returns (t, row, col) per sample."""
    t = np.arange(0.0, t_max, dt)
    x, y = pos_c[0] + t * d[0], pos_c[1] + t * d[1]
    g = kind.shape[0]
    return t, np.clip(np.floor(y).astype(int), 0, g - 1), np.clip(np.floor(x).astype(int), 0, g - 1)


def test_march_finds_the_first_wall_and_furniture_run_along_each_ray():
    from envs.scene import LOW, OPAQUE, generate

    cfg = envs.resolve("objectnav", "cpu")
    sc = generate(1000, cfg.scene, cfg.task)
    kind = np.asarray(sc.kind)
    assert (kind == LOW).any()
    rng = np.random.default_rng(0)
    free = np.argwhere(kind == 0)
    march = jax.jit(render._march, static_argnums=4)
    seen_furniture = 0
    for r, c in free[rng.choice(len(free), 12, replace=False)]:
        pos_c = np.array([c, r]) + rng.uniform(0.1, 0.9, 2)
        ang = rng.uniform(0, 2 * np.pi, 16)
        dx, dy = np.cos(ang) / 0.9, np.sin(ang) / 0.9  # per unit planar depth
        hits = march(
            jnp.asarray(kind),
            jnp.asarray(pos_c, jnp.float32),
            jnp.asarray(dx, jnp.float32),
            jnp.asarray(dy, jnp.float32),
            2 * kind.shape[0] + 2,
        )
        for i in range(len(ang)):
            t, rows, cols = _sampled_ray(kind, pos_c, (dx[i], dy[i]))
            k = kind[rows, cols]
            w = np.argmax(np.isin(k, OPAQUE))
            assert float(hits.z_wall[i]) == pytest.approx(t[w], abs=2e-3)
            assert (int(hits.wall_cell[0][i]), int(hits.wall_cell[1][i])) == (rows[w], cols[w])
            assert int(hits.wall_kind[i]) == k[w]
            # the cell the ray left: the last sample before the wall
            assert (int(hits.before_wall[0][i]), int(hits.before_wall[1][i])) == (rows[w - 1], cols[w - 1])
            low = k[:w] == LOW
            assert bool(hits.has_furniture[i]) == low.any()
            if low.any():
                seen_furniture += 1
                f0 = np.argmax(low)
                f1 = f0 + np.argmax(k[f0:] != LOW)
                assert float(hits.z_furniture_in[i]) == pytest.approx(t[f0], abs=2e-3)
                assert float(hits.z_furniture_out[i]) == pytest.approx(t[f1], abs=2e-3)
                assert (int(hits.furniture_cell[0][i]), int(hits.furniture_cell[1][i])) == (rows[f0], cols[f0])
                # the face crossed: x face when entering through a column boundary
                assert int(hits.furniture_face[i]) == int(cols[f0] == cols[f0 - 1])
    assert seen_furniture >= 5


def test_materialise_returns_its_input_exactly():
    # the packed depth-and-surface codes the render materialises, and a wide range of
    # other finite values, through jit and vmap (a product with the identity)
    rng = np.random.default_rng(4)
    codes = rng.integers(0, 8, (3, 5, 64)) * 16.0 + rng.random((3, 5, 64)) * 15.999
    wide = rng.standard_normal((3, 5, 64)) * 10.0 ** rng.integers(-30, 30, (3, 5, 64))
    for x in (codes.astype(np.float32), wide.astype(np.float32)):
        got = np.asarray(jax.jit(jax.vmap(render._materialise))(jnp.asarray(x)))
        np.testing.assert_array_equal(got, x)


def test_silhouette_edges_give_the_profile_by_parity():
    # against the profile evaluated directly (np.interp over its 8 knots): q is inside
    # where the half-width at q reaches |u|, which the edges say by parity
    profiles = render._LOOKS["profile"]
    assert render._CROSSINGS == render._max_crossings(profiles) >= 1
    rng = np.random.default_rng(2)
    kinds = np.repeat(np.arange(len(profiles)), 40)
    c = rng.uniform(0, 1.05, kinds.size).astype(np.float32)
    edges = jax.jit(render._silhouette_edges)([jnp.asarray(profiles[kinds, j]) for j in range(8)], jnp.asarray(c))
    edges = np.stack([np.asarray(e) for e in edges], -1)  # (n, 1 + crossings)
    assert np.all(np.diff(edges[:, 1:], axis=-1) >= 0)  # the crossings, ascending in q
    q = np.linspace(0, 7, 701)
    width = np.stack([np.interp(q, np.arange(8), profiles[k]) for k in kinds])  # (n, q)
    want = width >= c[:, None]
    got = (np.sum(edges[:, None, :] <= q[None, :, None], -1) % 2) == 1
    near = np.abs(width - c[:, None]) < 1e-5  # on an edge, either answer is right
    assert np.array_equal(got[~near], want[~near])
    assert want.any() and (~want).any()


def test_columns_returns_its_inputs_exactly():
    rng = np.random.default_rng(3)
    xs = [(rng.standard_normal((2, 64)) * 10.0 ** rng.integers(-20, 20, (2, 64))).astype(np.float32) for _ in range(5)]
    got = jax.jit(jax.vmap(lambda *a: render._columns(*a)))(*[jnp.asarray(x) for x in xs])
    for g, x in zip(got, xs):
        np.testing.assert_array_equal(np.asarray(g), x)
