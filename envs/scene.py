"""Scenes: the `Scene` pytree and procedural apartments generated from a seed.

Coordinates: world (x, y) in metres with the origin at the grid's corner; cell
(row, col) = (floor(y / cell), floor(x / cell)). Generation runs in numpy, once per
scene, outside any training scan; the result is a fixed-shape pytree so that scenes
stack into pools.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs import catalog, geodesic
from envs.config import SceneConfig, TaskConfig

# Cell kinds. Opaque kinds stop rays; blocking kinds stop the agent.
FLOOR, WALL, TALL, LOW, BLOCK = 0, 1, 2, 3, 4
OPAQUE = (WALL, TALL)
BLOCKING = (WALL, TALL, LOW, BLOCK)
MAX_ROOMS = 8


@struct.dataclass
class Scene:
    """One apartment. G = grid side in cells, N = object slots (kind -1 = empty)."""

    kind: jax.Array  # (G, G) int8 cell kind
    room: jax.Array  # (G, G) int8 room id (-1 on walls)
    fmat: jax.Array  # (G, G) int8 furniture material (TALL, LOW)
    fheight: jax.Array  # (G, G) float32 furniture height, metres
    wall_mat: jax.Array  # (MAX_ROOMS,) int8 wall material per room
    floor_mat: jax.Array  # (G, G) int8 floor material of each cell (its room's)
    obj_kind: jax.Array  # (N,) int32: 0..11 targets, 12.. distractors, -1 empty
    obj_pos: jax.Array  # (N, 2) float32 centre (x, y), metres
    obj_hw: jax.Array  # (N,) float32 half-width, metres
    obj_h: jax.Array  # (N,) float32 height, metres
    obj_base: jax.Array  # (N,) float32 height of the object's bottom above the floor
    obj_rgb: jax.Array  # (N, 2, 3) float32 bottom/top zone colours in [0, 1]
    obj_phase: jax.Array  # (N,) float32 texture phase, radians
    scene_id: jax.Array  # () int32: the seed, or a user map's id

    @property
    def blocking(self) -> jax.Array:
        return isin(self.kind, BLOCKING)

    @property
    def opaque(self) -> jax.Array:
        return isin(self.kind, OPAQUE)


def isin(x, values):
    out = x == values[0]
    for v in values[1:]:
        out = out | (x == v)
    return out


class SceneDraft:
    """Mutable numpy scene under construction (by the generator or the map parser)."""

    def __init__(self, grid: int, max_objects: int, scene_id: int):
        self.kind = np.full((grid, grid), WALL, np.int8)
        self.room = np.full((grid, grid), -1, np.int8)
        self.fmat = np.zeros((grid, grid), np.int8)
        self.fheight = np.zeros((grid, grid), np.float32)
        self.wall_mat = np.zeros(MAX_ROOMS, np.int8)
        self.floor_mat = np.zeros(MAX_ROOMS, np.int8)  # per room while drafting
        self.objects: list[tuple] = []
        self.max_objects = max_objects
        self.scene_id = scene_id

    def add_object(self, kind_id: int, x: float, y: float, base: float, rng: np.random.Generator | None = None) -> bool:
        """Adds an instance of `kind_id`; `rng` varies its size, colour and phase."""
        if len(self.objects) >= self.max_objects:
            return False
        look = catalog.LOOKS[catalog.ALL_KINDS[kind_id]]
        rgb = np.array([look.bottom_rgb, look.top_rgb], np.float32)
        scale, phase = 1.0, 0.0
        if rng is not None:
            scale = rng.uniform(0.85, 1.15)
            rgb = rgb + rng.uniform(-25, 25, size=(1, 3))  # one tint per instance
            phase = rng.uniform(0, 2 * np.pi)
        rgb = np.clip(rgb, 0, 255) / 255.0
        self.objects.append((kind_id, x, y, look.half_width_m * scale, look.height_m * scale, base, rgb, phase))
        return True

    def finish(self) -> Scene:
        n = self.max_objects
        kind = np.full(n, -1, np.int32)
        pos = np.zeros((n, 2), np.float32)
        hw, h, base, phase = (np.zeros(n, np.float32) for _ in range(4))
        rgb = np.zeros((n, 2, 3), np.float32)
        for i, (k, x, y, w, hh, b, c, p) in enumerate(self.objects):
            kind[i], pos[i], hw[i], h[i], base[i], rgb[i], phase[i] = k, (x, y), w, hh, b, c, p
        # per cell, so that the renderer's one per-pixel lookup is a single gather
        floor_cells = self.floor_mat[np.maximum(self.room, 0)]
        return Scene(
            kind=self.kind,
            room=self.room,
            fmat=self.fmat,
            fheight=self.fheight,
            wall_mat=self.wall_mat,
            floor_mat=floor_cells,
            obj_kind=kind,
            obj_pos=pos,
            obj_hw=hw,
            obj_h=h,
            obj_base=base,
            obj_rgb=rgb,
            obj_phase=phase,
            scene_id=np.int32(self.scene_id),
        )


free_subgrid_jit = jax.jit(geodesic.free_subgrid, static_argnums=(1, 2, 3))
distance_field_jit = jax.jit(geodesic.distance_field)


def navigable(kind: np.ndarray, task: TaskConfig, cell_m: float) -> np.ndarray:
    """(G, G) kinds -> (G*s, G*s) bool sub-cells where the agent's centre may rest."""
    blocking = np.isin(kind, BLOCKING)
    return np.asarray(free_subgrid_jit(jnp.asarray(blocking), task.geodesic_subdiv, task.agent_radius_m, cell_m))


def components_ok(kind: np.ndarray, room: np.ndarray, task: TaskConfig, cell_m: float) -> bool:
    """True when the free space is one connected piece that reaches every room."""
    free = navigable(kind, task, cell_m)
    if not free.any():
        return False
    seed = np.zeros_like(free)
    seed[tuple(np.argwhere(free)[0])] = True
    reach = np.isfinite(np.asarray(distance_field_jit(jnp.asarray(free), jnp.asarray(seed))))
    if (free & ~reach).any():
        return False
    s = task.geodesic_subdiv
    room_sub = np.repeat(np.repeat(room, s, 0), s, 1)
    return all((reach & (room_sub == r)).any() for r in np.unique(room[room >= 0]))


def _split_rooms(rng, g: int, cfg: SceneConfig):
    """Binary space partition of the interior into rooms; returns rects and doors."""
    min_c = int(round(cfg.min_room_m / cfg.cell_m))
    target = int(rng.integers(cfg.min_rooms, cfg.max_rooms + 1))
    rects = [(1, 1, g - 1, g - 1)]  # (r0, c0, r1, c1), exclusive ends
    walls: list[tuple] = []  # (axis, index, lo, hi): a wall line and its span
    doors: set[tuple[int, int]] = set()
    while len(rects) < target:
        order = sorted(range(len(rects)), key=lambda i: -(rects[i][2] - rects[i][0]) * (rects[i][3] - rects[i][1]))
        for i in order:
            r0, c0, r1, c1 = rects[i]
            vertical = (c1 - c0) >= (r1 - r0)  # split across the longer side
            lo, hi = (c0, c1) if vertical else (r0, r1)
            span = (r0, r1) if vertical else (c0, c1)
            choices = [k for k in range(lo + min_c, hi - min_c) if not _touches_door(k, span, vertical, doors)]
            if choices and span[1] - span[0] >= cfg.door_cells + 2:
                break
        else:
            break  # nothing can be split further
        k = int(rng.choice(choices))
        d0 = int(rng.integers(span[0] + 1, span[1] - cfg.door_cells))
        door = [(r, k) if vertical else (k, r) for r in range(d0, d0 + cfg.door_cells)]
        walls.append((vertical, k, span[0], span[1]))
        doors.update(door)
        rects[i] = (r0, c0, r1, k) if vertical else (r0, c0, k, c1)
        rects.append((r0, k + 1, r1, c1) if vertical else (k + 1, c0, r1, c1))
    return rects, walls, doors


def _touches_door(k, span, vertical, doors) -> bool:
    """Whether a wall at line k across `span` would end against an existing doorway."""
    ends = [(span[0] - 1, k), (span[1], k)] if vertical else [(k, span[0] - 1), (k, span[1])]
    return any(e in doors for e in ends)


def generate(seed: int, cfg: SceneConfig, task: TaskConfig) -> Scene:
    """A procedural apartment from `seed` (deterministic; the seed is the scene id)."""
    rng = np.random.default_rng(seed)
    g = cfg.grid
    for _ in range(20):  # a layout that cannot connect is redrawn from the same stream
        draft = _layout(rng, g, cfg, task, seed)
        if draft is not None:
            return draft.finish()
    raise RuntimeError(f"scene {seed}: no connected layout in 20 draws")


def _layout(rng, g, cfg: SceneConfig, task: TaskConfig, seed: int):
    d = SceneDraft(g, cfg.max_objects, seed)
    rects, walls, doors = _split_rooms(rng, g, cfg)
    for r, (r0, c0, r1, c1) in enumerate(rects):
        d.kind[r0:r1, c0:c1] = FLOOR
        d.room[r0:r1, c0:c1] = r
    for rc in doors:
        d.kind[rc] = FLOOR
        nb = [d.room[rc[0] + a, rc[1] + b] for a, b in ((0, -1), (-1, 0), (0, 1), (1, 0))]
        d.room[rc] = max(nb)
    d.wall_mat[:] = rng.integers(0, len(catalog.WALL_MATERIALS), MAX_ROOMS)
    d.floor_mat[:] = rng.integers(0, len(catalog.FLOOR_MATERIALS), MAX_ROOMS)
    if not components_ok(d.kind, d.room, task, cfg.cell_m):
        return None
    near_door = np.zeros((g, g), bool)
    for r, c in doors:
        near_door[max(r - 2, 0) : r + 3, max(c - 2, 0) : c + 3] = True

    def try_place(cells, kind, height, mat) -> bool:
        rr, cc = cells
        if (d.kind[rr, cc] != FLOOR).any() or near_door[rr, cc].any():
            return False
        old = d.kind.copy()
        d.kind[rr, cc], d.fheight[rr, cc], d.fmat[rr, cc] = kind, height, mat
        if components_ok(d.kind, d.room, task, cfg.cell_m):
            return True
        d.kind[:] = old
        d.fheight[rr, cc] = 0.0
        return False

    for r0, c0, r1, c1 in rects:
        for _ in range(int(rng.integers(cfg.furniture_per_room[0], cfg.furniture_per_room[1] + 1))):
            mat = int(rng.integers(0, len(catalog.FURNITURE_MATERIALS)))
            for _attempt in range(6):
                if rng.random() < 0.3:  # a tall cabinet against a wall
                    length = int(rng.integers(1, 3))
                    along_rows = rng.random() < 0.5
                    if along_rows:
                        rs = int(rng.integers(r0, max(r0 + 1, r1 - length)))
                        c = c0 if rng.random() < 0.5 else c1 - 1
                        cells = (slice(rs, rs + length), slice(c, c + 1))
                    else:
                        cs = int(rng.integers(c0, max(c0 + 1, c1 - length)))
                        r = r0 if rng.random() < 0.5 else r1 - 1
                        cells = (slice(r, r + 1), slice(cs, cs + length))
                    ok = try_place(cells, TALL, cfg.wall_height_m, mat)
                else:  # a table, bed or sofa
                    h, w = int(rng.integers(1, 4)), int(rng.integers(1, 4))
                    if r1 - r0 <= h or c1 - c0 <= w:
                        continue
                    rs, cs = int(rng.integers(r0, r1 - h + 1)), int(rng.integers(c0, c1 - w + 1))
                    height = float(rng.choice(catalog.LOW_FURNITURE_HEIGHTS))
                    ok = try_place((slice(rs, rs + h), slice(cs, cs + w)), LOW, height, mat)
                if ok:
                    break
    _place_objects(rng, d, cfg, task, near_door)
    return d


def _place_objects(rng, d: SceneDraft, cfg: SceneConfig, task: TaskConfig, near_door):
    n_cat = int(rng.integers(cfg.categories_per_scene[0], cfg.categories_per_scene[1] + 1))
    kinds = [
        int(k)
        for k in rng.choice(catalog.NUM_CATEGORIES, n_cat, replace=False)
        for _ in range(int(rng.integers(cfg.instances_per_category[0], cfg.instances_per_category[1] + 1)))
    ]
    n_distract = int(rng.integers(cfg.distractors[0], cfg.distractors[1] + 1))
    kinds += [int(k) for k in rng.integers(catalog.NUM_CATEGORIES, len(catalog.ALL_KINDS), n_distract)]
    tables = [tuple(rc) for rc in np.argwhere(d.kind == LOW)]
    rng.shuffle(tables)
    used = set()
    for k in kinds:
        look = catalog.LOOKS[catalog.ALL_KINDS[k]]
        spot = None
        if look.on_table:
            spot = next((t for t in tables if t not in used), None)
        if spot is not None:
            used.add(spot)
            r, c = spot
            base = float(d.fheight[r, c])
            jitter = 0.06
        else:  # on the floor: the object blocks its cell
            floor = np.argwhere((d.kind == FLOOR) & ~near_door)
            if len(floor) == 0:
                continue
            placed = False
            for idx in rng.permutation(len(floor))[:10]:
                r, c = floor[idx]
                d.kind[r, c] = BLOCK
                if components_ok(d.kind, d.room, task, cfg.cell_m):
                    placed = True
                    break
                d.kind[r, c] = FLOOR
            if not placed:
                continue
            base, jitter = 0.0, 0.03
        x = (c + 0.5) * cfg.cell_m + rng.uniform(-jitter, jitter)
        y = (r + 0.5) * cfg.cell_m + rng.uniform(-jitter, jitter)
        if not d.add_object(k, x, y, base, rng):
            break
