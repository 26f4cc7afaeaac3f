"""A first-person raycaster: RGB (uint8), depth (metres) and object visibility.

One ray per image column walks the cell grid (DDA, at most 2G + 2 cells). Along it
we keep the first opaque cell (wall or tall cabinet) and the first run of low
furniture; objects are camera-facing billboards, the `sprites_per_column` nearest per
column. Each pixel then takes the nearest of: floor/ceiling plane, wall, furniture
(front face or top), sprites: a per-pixel depth test, so objects hide behind walls,
furniture and each other. Everything is a gather or an elementwise op on fixed shapes:
vmap it over agents.

What depends on a column only is computed per column (the silhouettes as thresholds
on the row slope, the column terms of the textures) and materialised, so the
per-pixel work is a few comparisons, the texture of the one visible surface, and one
packed colour; XLA's CPU loop fusion would otherwise recompute it for every pixel.

Depth is planar: the distance along the agent's horizontal forward axis. Pitch is a
vertical shear (see CameraConfig).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs import catalog
from envs.config import CameraConfig, SceneConfig
from envs.scene import LOW, OPAQUE, TALL, Scene, isin

_LOOKS = catalog.look_table()
_EPS = 1e-6
_PACK = 16.0  # metres: depth and surface id share one float per pixel (see render)


def _max_crossings(profiles: np.ndarray) -> int:
    """The most times any profile (kinds, 8) crosses one level, over all levels: how
    many silhouette edges a column can meet within one object's height. Counts change
    only at knot values, so the midpoints between them are all the levels to try."""
    levels = np.unique(profiles)
    mids = (levels[1:] + levels[:-1]) / 2
    above = profiles[:, None, :] >= mids[None, :, None]  # (kinds, levels, 8)
    return int((above[..., 1:] != above[..., :-1]).sum(-1).max(initial=0))


_CROSSINGS = _max_crossings(_LOOKS["profile"])
# Per object kind, as rows: the 8 profile knots, pattern frequency, pattern id, split.
_LOOK_ROWS = np.concatenate(
    [
        _LOOKS["profile"].T,
        _LOOKS["pattern_freq"][None],
        _LOOKS["pattern"][None].astype(np.float32),
        _LOOKS["split"][None],
    ]
)
_FAR = 1e6  # beyond any profile position q or row slope s, and finite
# Floor materials as one int32 each: R | G << 8 | B << 16 | pattern << 24.
_FLOOR_CODES = (catalog.FLOOR_MATERIALS.astype(np.int32) << np.array([0, 8, 16, 24], np.int32)).sum(-1).astype(np.int32)


@struct.dataclass
class Frame:
    rgb: jax.Array  # (H, W, 3) uint8
    depth: jax.Array  # (H, W, 1) float32 metres, clipped to max_depth_m
    visible: jax.Array  # (N,) bool: at least one pixel of object n is in view
    pixels: jax.Array  # (N,) int32: how many pixels object n covers


def intrinsics(cam: CameraConfig) -> tuple[np.ndarray, np.ndarray]:
    """Per-column lateral slopes (W,) and per-row vertical slopes at zero pitch (H,).

    Column c sees the direction forward + xs[c] * right; row r the slope ys[r] (down
    positive) per metre of forward distance. The squeezed 4:3 camera gives fx != fy.
    """
    tan_h = math.tan(math.radians(cam.hfov_deg) / 2)
    tan_v = tan_h / cam.aspect
    xs = ((np.arange(cam.width) + 0.5) / cam.width * 2 - 1) * tan_h
    ys = ((np.arange(cam.height) + 0.5) / cam.height * 2 - 1) * tan_v
    return xs.astype(np.float32), ys.astype(np.float32)


@struct.dataclass
class Hits:
    """What one ray per column met, each (W,): the first opaque cell (wall or cabinet)
    and the first run of low furniture in front of it. Depths in cells of planar
    distance; face 0 is a cell's x face, 1 its y face."""

    z_wall: jax.Array
    wall_face: jax.Array
    wall_kind: jax.Array
    wall_cell: tuple  # (row, col) of the opaque cell
    before_wall: tuple  # (row, col) of the cell the ray left to enter it
    has_furniture: jax.Array  # bool
    z_furniture_in: jax.Array
    z_furniture_out: jax.Array
    furniture_face: jax.Array
    furniture_cell: tuple  # (row, col) of the run's first cell


def _at(grid: jax.Array, row: jax.Array, col: jax.Array) -> jax.Array:
    """grid[row, col] for indices already inside the (G, G) grid: one flat index and no
    negative-index wrapping (jnp's `grid[row, col]` builds a 2-component index vector
    with a wrap per component, for every pixel of the floor lookup)."""
    return _flat_at(grid, row * grid.shape[1] + col)


def _flat_at(grid: jax.Array, index: jax.Array) -> jax.Array:
    """grid.reshape(-1)[index] for indices already inside the grid."""
    return grid.reshape(-1).at[index].get(mode="promise_in_bounds")


def _silhouette_edges(knots: list[jax.Array], c: jax.Array) -> list[jax.Array]:
    """Where a billboard column's silhouette starts and stops along its height.

    knots: 8 arrays (...) of the half-width profile (fractions of the half-width,
    linear between knots at q = 0..7, q = 7 v); c (...): the column's |u|. The column
    is inside where width(q) >= c. Returns 1 + _CROSSINGS arrays (...) of positions in
    q: first -_FAR when q = 0 is inside (else _FAR), then the crossings, ascending, and
    _FAR for each one there is not (finite, for `_materialise`). q is inside iff an odd
    number of them are <= q.
    """
    d = [k - c for k in knots]
    edges = [jnp.where(d[0] >= 0, -_FAR, _FAR)] + [jnp.full_like(c, _FAR)] * _CROSSINGS
    seen = jnp.zeros(c.shape, jnp.int32)  # crossings so far
    for j in range(len(knots) - 1):
        cross = (d[j] >= 0) != (d[j + 1] >= 0)
        # a crossing's segment has d of both signs: the denominator is not 0 there
        x = j + d[j] / jnp.where(cross, d[j] - d[j + 1], 1.0)
        edges[1:] = [jnp.where(cross & (seen == m), x, e) for m, e in enumerate(edges[1:])]
        seen = seen + cross
    return edges


class _Ray(NamedTuple):
    """The DDA state of W rays, carried by `_march`'s loop: each field (W,) but the step count."""

    i: jax.Array | int  # cells stepped (the loop's count)
    ix: jax.Array  # the current cell's column and row
    iy: jax.Array
    nx: jax.Array  # planar depth at which the ray crosses the next column / row boundary
    ny: jax.Array
    t: jax.Array  # planar depth of the last boundary crossed
    face: jax.Array  # 0: that boundary was a column's (x), 1: a row's (y)
    found: jax.Array  # bool: the ray has met its wall
    z_in: jax.Array  # planar depth where the first furniture run opens (inf: none yet)
    z_out: jax.Array  # ... and where it closes
    f_code: jax.Array  # that run's first cell and face, (row * g + col) * 2 + face


def _march(kind: jax.Array, pos_c: jax.Array, dx: jax.Array, dy: jax.Array, steps: int) -> Hits:
    """DDA over the grid for W rays, at most `steps` cells each. pos_c in cells; (dx, dy)
    per unit planar depth.

    A ray that has met its wall stops stepping, so its final DDA state is the wall hit:
    the loop carries only that state and the first furniture run, never a record per
    step (every carried array is read and written once per step by XLA's loop, and
    that traffic, not the arithmetic, is most of the march's cost). Step 0 is the
    agent's own cell at depth 0.
    """
    g = kind.shape[0]
    ix = jnp.floor(pos_c[0]).astype(jnp.int32) * jnp.ones_like(dx, jnp.int32)
    iy = jnp.floor(pos_c[1]).astype(jnp.int32) * jnp.ones_like(dy, jnp.int32)
    sx = jnp.where(dx > 0, 1, -1)
    sy = jnp.where(dy > 0, 1, -1)
    tdx = 1.0 / jnp.maximum(jnp.abs(dx), _EPS)
    tdy = 1.0 / jnp.maximum(jnp.abs(dy), _EPS)
    nx = jnp.where(dx > 0, ix + 1 - pos_c[0], pos_c[0] - ix) * tdx
    ny = jnp.where(dy > 0, iy + 1 - pos_c[1], pos_c[1] - iy) * tdy
    clip = lambda i: jnp.clip(i, 0, g - 1)
    start = (clip(iy), clip(ix))
    inside = isin(_at(kind, *start), OPAQUE)  # the agent's own cell is opaque: the wall is at depth 0
    zero, none = jnp.zeros_like(dx), jnp.full_like(dx, jnp.inf)
    no_cell = jnp.zeros_like(ix)

    def step(ray: _Ray) -> _Ray:
        i, ix, iy, nx, ny, t, face, found, z_in, z_out, f_code = ray
        go = ~found & (i < steps)
        cross_x = (nx < ny) & go
        cross_y = (nx >= ny) & go
        t = jnp.where(cross_x, nx, jnp.where(cross_y, ny, t))
        face = jnp.where(cross_x, 0, jnp.where(cross_y, 1, face))
        ix = jnp.where(cross_x, ix + sx, ix)
        iy = jnp.where(cross_y, iy + sy, iy)
        nx = jnp.where(cross_x, nx + tdx, nx)
        ny = jnp.where(cross_y, ny + tdy, ny)
        k = _at(kind, clip(iy), clip(ix))
        # a run of low furniture opens at its first cell and closes at the next cell
        # that is not low furniture (at the wall at the latest)
        enter = (k == LOW) & ~found & (z_in == jnp.inf)
        leave = (k != LOW) & (z_in < jnp.inf) & (z_out == jnp.inf)
        f_code = jnp.where(enter, (clip(iy) * g + clip(ix)) * 2 + face, f_code)
        z_in = jnp.where(enter, t, z_in)
        z_out = jnp.where(leave, t, z_out)
        return _Ray(i + 1, ix, iy, nx, ny, t, face, found | isin(k, OPAQUE), z_in, z_out, f_code)

    # Every ray has met its wall (and closed its furniture run) long before the bound
    # in most frames: stop when all have.
    more = lambda ray: (ray.i < steps) & ~jnp.all(ray.found)
    body = lambda ray: step(step(step(step(ray))))  # four cells a trip: a quarter of the kernel launches
    start_ray = _Ray(0, ix, iy, nx, ny, zero, no_cell, inside, none, none, no_cell)
    _, ix, iy, nx, ny, t, face, found, z_in, z_out, f_code = jax.lax.while_loop(more, body, start_ray)
    cell = (clip(iy), clip(ix))
    before = (clip(iy - sy * face), clip(ix - sx * (1 - face)))
    # A ray that never met a wall (only in an unenclosed map) reports step 0, as the
    # first of no hits would.
    met = found & ~inside
    cell = jax.tree.map(lambda a, b: jnp.where(met, a, b), cell, start)
    before = jax.tree.map(lambda a, b: jnp.where(met, a, b), before, start)
    has = z_in < jnp.inf
    f_cell = f_code // 2
    return Hits(
        z_wall=jnp.where(met, t, 0.0),
        wall_face=jnp.where(met, face, 0),
        wall_kind=kind[cell],
        wall_cell=cell,
        before_wall=before,
        has_furniture=has,
        z_furniture_in=jnp.where(has, z_in, 0.0),
        z_furniture_out=jnp.where(z_out < jnp.inf, z_out, 0.0),
        furniture_face=f_code % 2,
        furniture_cell=(f_cell // g, f_cell % g),
    )


def _materialise(x: jax.Array) -> jax.Array:
    """Returns x (..., W), finite, unchanged, but computed once into memory.

    XLA's CPU loop fusion is elemental: every consumer of a fused expression (each
    colour channel, the depth output, the visibility reduction), and every element of
    a stacked output, recomputes it, so the per-pixel depth test would run about ten
    times per pixel. A matrix product is never fused into its operands, and one with
    the identity returns each finite x exactly (x * 1 plus zeros). It replaced a
    cumulative sum over a trailing [x, 0] pair (a reduce-window, also unfused): the
    render at 64x64, batch 1024 went 1.31x faster, frames bitwise the same.
    (optimization_barrier would say this, but the CPU pipeline drops it.)
    """
    return jnp.dot(x, jnp.eye(x.shape[-1], dtype=x.dtype), precision=jax.lax.Precision.HIGHEST)


def _reduced(x: jax.Array) -> jax.Array:
    """Returns x unchanged, computed by a kernel of its own: a sum over a stacked zero
    (XLA does not fuse a reduction into its consumers), exact (a float -0.0 becomes 0.0).

    For gathers: XLA's CPU backend emits a gather as scalar code, and with it every
    expression fused into the gather's loop. The floor lookup computed its index (the
    floor point, floored and clipped) per pixel without vectors; apart, the index takes
    a vectorised pass and the gather only loads. Gathered values read by per-pixel
    loops go the other way: gathered apart, so those loops stay vectorised. Each 1.07x
    on the env step at 64x64 RGB-D, batch 1024 (alternated), frames bitwise the same.
    """
    return jnp.sum(jnp.stack([x, jnp.zeros_like(x)]), axis=0)


def _nearest(z: jax.Array, k: int) -> tuple[jax.Array, jax.Array]:
    """Indices and values of the k smallest entries along the last axis (ascending).

    A few masked min passes: on CPU this beats `lax.top_k`, which sorts."""
    n = z.shape[-1]
    iota = jnp.arange(n)
    idx, val = [], []
    for _ in range(k):
        m = jnp.min(z, axis=-1, keepdims=True)
        i = jnp.min(jnp.where(z == m, iota, n), axis=-1)
        i = jnp.minimum(i, n - 1)
        idx.append(i)
        val.append(m[..., 0])
        z = jnp.where(iota == i[..., None], jnp.inf, z)
    return jnp.stack(idx, -1), jnp.stack(val, -1)


def _choose(index, options, default):
    """options[i] where index == i, else default: a where-chain (jnp.select lowers to a
    variadic argmax reduce, slow on CPU)."""
    out = default
    for i, value in options:
        out = jnp.where(index == i, value, out)
    return out


def _frac(x):
    return x - jnp.floor(x)


def _line(x, width):
    """True near integer values of x (a grout/seam line of relative `width`)."""
    f = _frac(x)
    return (f < width) | (1 - f < width)  # min(f, 1 - f) < width, without a NaN-aware min


def _columns(*xs: jax.Array) -> list[jax.Array]:
    """The per-column arrays xs (each (..., W), the same shape), materialised once, as
    float32 and with the column axis contiguous (per-pixel loops load them as vectors).

    XLA fuses cheap per-column expressions into each per-pixel loop that reads them,
    so they would be recomputed for every pixel of their column; see `_materialise`.
    """
    stacked = jnp.stack([jnp.asarray(x, jnp.float32) for x in xs])  # (P, ..., W)
    # the identity product over the short stacking axis: P multiply-adds an entry
    out = jnp.tensordot(jnp.eye(len(xs), dtype=jnp.float32), stacked, axes=1, precision=jax.lax.Precision.HIGHEST)
    return list(out)


# Textures: each a factor on the albedo, split into what depends on the column only
# (computed per column) and what varies down it (per pixel).
def _wall_columns(u):
    """Per-column parts of the wall textures; u (W,) metres along the wall."""
    stripes = 1 - 0.12 * (_frac(u / 0.3) < 0.5)
    return stripes, _line(u / 0.3, 0.06), _line(u / 0.6, 0.04), _line(u / 0.5, 0.03)


def _wall_shade(pattern, stripes, tile_u, panel_u, h):
    """Texture factor of wall materials, h height (metres)."""
    tiles = 1 - 0.3 * ((tile_u > 0) | _line(h / 0.3, 0.06))
    panels = jnp.where(h < 0.9, 0.82 - 0.2 * panel_u, 1.0)
    return _choose(
        pattern, [(catalog.WALL_STRIPES, stripes), (catalog.WALL_TILES, tiles), (catalog.WALL_PANELS, panels)], 1.0
    )


def _cabinet_shade(seam_u, h):
    return 1 - 0.35 * seam_u - 0.2 * (_frac(h / 0.7) < 0.04)


def _floor_shade(pattern, x, y):
    row = jnp.floor(y / 0.18)
    planks = 1 - 0.25 * (_line(y / 0.18, 0.05) | _line(x / 0.9 + 0.37 * row, 0.02))
    planks = planks * (0.92 + 0.08 * _frac(row * 0.618))
    tiles = 1 - 0.35 * (_line(x / 0.5, 0.04) | _line(y / 0.5, 0.04))
    carpet = 0.9 + 0.1 * _frac(3.7 * jnp.floor(x / 0.05) + 1.3 * jnp.floor(y / 0.05))
    return _choose(pattern, [(catalog.FLOOR_PLANKS, planks), (catalog.FLOOR_TILES, tiles)], carpet)


def _object_columns(freq, u, phase):
    """Per-column parts of an object's texture; u (K, W) across the billboard in [-1, 1]."""
    turn = phase / 6.283
    ribs = 1 - 0.2 * (_frac(u * freq * 0.5 + turn) < 0.3)
    seam_u = _line(u * 0.5 + 0.5, 0.05)
    leaf_u = jnp.floor(u * freq) * 0.618
    screen_u = jnp.abs(u) < 0.82
    rounding = 0.72 + 0.28 * jnp.sqrt(jnp.maximum(1 - u * u, 0.0))  # cylindrical shading
    return turn, ribs, seam_u, leaf_u, screen_u, rounding


def _object_shade(pattern, freq, phase, turn, ribs, seam_u, leaf_u, screen_u, rounding, v):
    """Texture factor of an object, v up its height in [0, 1]."""
    bands = 1 - 0.3 * (_frac(v * freq + turn) < 0.25)
    seams = 1 - 0.75 * (_line(v * freq * 0.5, 0.04) | (seam_u > 0))
    leaves = 0.7 + 0.5 * _frac(leaf_u + jnp.floor(v * freq) * 0.382 + phase)
    screen = jnp.where((screen_u > 0) & (v > 0.3) & (v < 0.92), 0.5 + 0.3 * v, 1.0)
    shade = _choose(
        pattern,
        [
            (catalog.BANDS, bands),
            (catalog.RIBS, ribs),
            (catalog.SEAMS, seams),
            (catalog.LEAVES, leaves),
            (catalog.SCREEN, screen),
        ],
        1.0,
    )
    return shade * rounding


def render(
    scene: Scene, pos: jax.Array, yaw: jax.Array, horizon_deg: jax.Array, cam: CameraConfig, world: SceneConfig
) -> Frame:
    """Renders one agent's view. pos (2,) metres, yaw radians (0 = +x, CCW), horizon
    degrees (positive = looking down)."""
    cell, wall_h, cam_h = world.cell_m, world.wall_height_m, cam.camera_height_m
    xs_np, ys_np = intrinsics(cam)
    xs = jnp.asarray(xs_np)
    c, s_, t_ = jnp.cos(yaw), jnp.sin(yaw), jnp.tan(jnp.deg2rad(horizon_deg))
    fwd, right = jnp.stack([c, s_]), jnp.stack([s_, -c])
    # The camera vectors as small matrix products: a dot is never fused into the
    # per-pixel loops, so they are materialised once per frame. (As elementwise ops,
    # XLA duplicates their sin/cos/tan into every per-pixel fusion, several times per
    # pixel; optimization_barrier is dropped on CPU.)
    rays = jnp.dot(jnp.stack([fwd, right], 1), jnp.stack([jnp.ones_like(xs), xs]))  # (2, W)
    dx, dy = rays[0], rays[1]  # (W,) ray direction per metre of planar depth
    ys = jnp.dot(
        jnp.stack([jnp.ones_like(t_), t_]), jnp.stack([jnp.asarray(ys_np), jnp.ones_like(jnp.asarray(ys_np))])
    )  # (H,) shear = pitch

    # --- one ray per column through the grid
    g = scene.kind.shape[0]
    hits = _march(scene.kind, pos / cell, dx, dy, 2 * g + 2)
    z_w = hits.z_wall * cell  # (W,) metres
    w_side, w_kind = hits.wall_face, hits.wall_kind
    w_row, w_col = hits.wall_cell
    prev_room = scene.room[hits.before_wall]
    has_f = hits.has_furniture
    z_fin, z_fout = hits.z_furniture_in * cell, hits.z_furniture_out * cell
    f_row, f_col = hits.furniture_cell
    f_h = jnp.where(has_f, scene.fheight[f_row, f_col], 0.0)
    f_side = hits.furniture_face

    # --- object billboards: K nearest in front of the wall, per column
    rel = scene.obj_pos - pos
    z_n = rel @ fwd  # (N,) planar depth
    x_n = rel @ right
    valid = (scene.obj_kind >= 0) & (z_n > 0.05)
    u_all = (z_n[None] * xs[:, None] - x_n[None]) / jnp.maximum(scene.obj_hw[None], _EPS)  # (W, N)
    overlap = valid[None] & (jnp.abs(u_all) <= 1) & (z_n[None] < z_w[:, None])
    idx, spr_z = _nearest(jnp.where(overlap, z_n[None], jnp.inf), cam.sprites_per_column)
    spr_on = jnp.isfinite(spr_z)  # (W, K)
    spr_z = jnp.where(spr_on, spr_z, 1.0)
    spr_u = jnp.take_along_axis(u_all, idx, 1)

    # --- per pixel: nearest surface
    s = ys[:, None]  # (H, 1) downward slope
    z_plane = jnp.where(
        s > _EPS, cam_h / jnp.maximum(s, _EPS), jnp.where(s < -_EPS, (cam_h - wall_h) / jnp.minimum(s, -_EPS), 1e3)
    )
    z_plane = jnp.broadcast_to(z_plane, (cam.height, cam.width))
    z_wall = jnp.broadcast_to(z_w[None], z_plane.shape)
    h_in = cam_h - s * z_fin[None]
    front = has_f[None] & (h_in >= 0) & (h_in <= f_h[None])
    z_top = (cam_h - f_h[None]) / jnp.maximum(s, _EPS)
    top = has_f[None] & (s > _EPS) & (z_top >= z_fin[None]) & (z_top <= z_fout[None]) & ~front
    z_furn = jnp.where(front, z_fin[None], jnp.where(top, z_top, jnp.inf))
    # Sprites: each column's silhouette edges become thresholds on the row slope s
    # (v = (cam_h - s z - base) / h falls as s grows), so the per-pixel test is a few
    # comparisons against per-column values, each (K, W): top, bottom and the edges.
    # Per sprite and column as (K, W) from here on, the column axis contiguous for the
    # per-pixel loops that read them (gathered in that layout: a transpose would be
    # read strided).
    idx_t, u_t, z_t = idx.T, spr_u.T, spr_z.T
    # What the sprites need of their objects, gathered once and computed apart (see
    # `_reduced`): fused into the per-pixel loops, these gathers made them scalar.
    n_obj = scene.obj_kind.shape[0]
    attrs = jnp.concatenate(
        [
            jnp.asarray(_LOOK_ROWS)[:, jnp.maximum(scene.obj_kind, 0)],
            scene.obj_base[None],
            jnp.maximum(scene.obj_h, _EPS)[None],
            scene.obj_phase[None],
            (scene.obj_rgb * 255.0).reshape(n_obj, 6).T,
        ]
    )  # (P, N)
    per_sprite = list(_reduced(attrs[:, idx_t]))  # P arrays (K, W)
    profile, (freq, pattern, split, base_t, height_t, phase), zone_rgb = (
        per_sprite[:8],
        per_sprite[8:14],
        per_sprite[14:],
    )
    q_edges = _silhouette_edges(profile, jnp.abs(u_t))
    rise = cam_h - base_t  # camera height above the object's base
    s_edges = [(rise - q * (height_t / 7.0)) / z_t for q in q_edges]  # q(s) >= edge <=> s <= this
    s_top = jnp.where(spr_on.T, rise / z_t, -_FAR)  # v >= 0
    s_bottom = (rise - height_t) / z_t  # v <= 1
    spr_top, spr_bottom, *edges = _columns(s_top, s_bottom, *s_edges)
    spr_in = []
    for k in range(cam.sprites_per_column):
        odd = s <= edges[0][k][None]
        for e in edges[1:]:
            odd = odd ^ (s <= e[k][None])
        spr_in.append((s <= spr_top[k][None]) & (s >= spr_bottom[k][None]) & odd)
    cands = [z_plane, z_wall, z_furn] + [
        jnp.where(spr_in[k], spr_z[None, :, k], jnp.inf) for k in range(cam.sprites_per_column)
    ]
    # depth test as a running min: elementwise, where an argmin over a stacked axis
    # becomes a slow variadic reduce on CPU
    depth, surf = cands[0], jnp.zeros(z_plane.shape, jnp.int32)
    for k, z in enumerate(cands[1:], start=1):
        nearer = z < depth
        surf = jnp.where(nearer, k, surf)
        depth = jnp.minimum(z, depth)
    # One materialised scalar per pixel carries both results: surface id in the high
    # part, depth (< 16 m) in the low part; see `_materialise`.
    code = _materialise(jnp.minimum(depth, _PACK - 1e-3) + _PACK * surf)
    surf = jnp.floor(code / _PACK).astype(jnp.int32)
    depth = code - _PACK * surf

    # --- colours: one shade factor and three albedos per pixel, packed into one int32
    # (R | G << 8 | B << 16) so the per-pixel texture work runs once, not per channel
    # (XLA's elemental fusion would recompute everything upstream of each channel).
    px = pos[0] + z_plane * dx[None]
    py = pos[1] + z_plane * dy[None]
    frow = jnp.clip(jnp.floor(py / cell).astype(jnp.int32), 0, g - 1)
    fcol = jnp.clip(jnp.floor(px / cell).astype(jnp.int32), 0, g - 1)
    # the only per-pixel gather, its index computed apart (see `_reduced`)
    floor_mat = _flat_at(jnp.asarray(_FLOOR_CODES)[scene.floor_mat], _reduced(frow * g + fcol))
    floor_rgb = [((floor_mat >> (8 * c)) & 255).astype(jnp.float32) for c in range(3)]
    floor_shade = _floor_shade(floor_mat >> 24, px, py)
    ceiling = jnp.asarray(catalog.CEILING_RGB)

    wmat = jnp.asarray(catalog.WALL_MATERIALS)[scene.wall_mat[jnp.maximum(prev_room, 0)]]  # (W, 4)
    cab = jnp.asarray(catalog.FURNITURE_MATERIALS)[scene.fmat[w_row, w_col]]
    is_cab = w_kind == TALL
    hit_x, hit_y = pos[0] + z_w * dx, pos[1] + z_w * dy
    u_wall = jnp.where(w_side == 0, hit_y, hit_x)
    wall_base = jnp.where(is_cab[:, None], cab, wmat[:, :3])  # (W, 3)
    furn_base = jnp.asarray(catalog.FURNITURE_MATERIALS)[scene.fmat[f_row, f_col]]  # (W, 3)
    wall_cols = _columns(
        wmat[:, 3],
        *_wall_columns(u_wall),
        is_cab,
        jnp.where(w_side == 0, 1.0, 0.78),
        *wall_base.T,
        *furn_base.T,
        jnp.where(f_side == 0, 0.8, 0.64),
    )
    wall_pattern, stripes, tile_u, panel_u, seam_u, cab_col, side, *bases, furn_side = [x[None] for x in wall_cols]
    h_wall = cam_h - s * z_w[None]
    wall_shade = (
        jnp.where(
            cab_col > 0, _cabinet_shade(seam_u, h_wall), _wall_shade(wall_pattern, stripes, tile_u, panel_u, h_wall)
        )
        * side
    )
    furn_shade = jnp.where(front, furn_side, 1.05)

    # Objects: the visible sprite's inputs are chosen per pixel first, so one object
    # texture is evaluated per pixel, not one per sprite; its column terms materialised.
    column_terms = _columns(*_object_columns(freq, u_t, phase))
    pick = lambda a: _choose(surf, [(3 + k, a[k][None]) for k in range(1, cam.sprites_per_column)], a[0][None])
    obj_tex = [pick(x) for x in (pattern.astype(jnp.int32), freq, phase, *column_terms)]
    z, base, height = pick(z_t), pick(base_t), pick(height_t)
    split = pick(split)
    zones = [pick(x) for x in zone_rgb]  # lower zone r, g, b, then the upper one
    v = (cam_h - s * z - base) / height
    lower = v < split
    obj_shade = _object_shade(*obj_tex, v)

    is_floor = s > 0
    light = 0.5 + 0.5 * jnp.exp(-depth / 5.0)  # distance falloff
    packed = jnp.zeros(depth.shape, jnp.int32)
    for c in range(3):
        colour = jnp.where(is_floor, floor_rgb[c] * floor_shade, ceiling[c])
        colour = jnp.where(surf == 1, bases[c] * wall_shade, colour)
        colour = jnp.where(surf == 2, bases[3 + c] * furn_shade, colour)
        colour = jnp.where(surf >= 3, jnp.where(lower, zones[c], zones[3 + c]) * obj_shade, colour)
        byte = colour * light
        byte = jnp.where(byte < 255, byte, 255).astype(jnp.int32)  # every factor is >= 0
        packed = packed | (byte << (8 * c))
    packed = _materialise(packed.astype(jnp.float32)).astype(jnp.int32)  # < 2**24: exact
    rgb = ((packed[..., None] >> jnp.array([0, 8, 16])) & 255).astype(jnp.uint8)

    # --- how many pixels of each object are on screen
    # Several sprites per reduction: sprite k's column count in its own bit field.
    bits = cam.height.bit_length()
    per_word = 31 // bits
    shown = []
    for first in range(0, cam.sprites_per_column, per_word):
        ks = range(first, min(first + per_word, cam.sprites_per_column))
        field = jnp.where(
            (surf >= 3 + first) & (surf < 3 + ks[-1] + 1),
            jnp.left_shift(1, bits * jnp.clip(surf - 3 - first, 0, len(ks) - 1)),
            0,
        )
        total = jnp.sum(field, axis=0)  # (W,)
        shown += [(total >> (bits * (k - first))) & ((1 << bits) - 1) for k in ks]
    shown = jnp.stack(shown, -1)  # (W, K) pixels of each column's sprites
    pixels = jnp.zeros(scene.obj_kind.shape, jnp.int32).at[idx].add(shown)
    depth = jnp.minimum(depth, cam.max_depth_m)[..., None].astype(jnp.float32)
    return Frame(rgb=rgb, depth=depth, visible=pixels > 0, pixels=pixels)
