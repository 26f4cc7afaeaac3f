"""A plain-text map format for drawing one's own apartment.

    ; a comment            (lines starting with ';')
    yaw: 90                (optional header lines "key: value": yaw of the start in
    target: Mug             degrees, 0 = east, counter-clockwise; ObjectNav target)
    ##########
    #S..#...t#             the first grid line is the north edge: map north is +y
    #...D...T#
    #.T.#..G.#
    ##########

Symbols: `#` wall, `.` floor, `D` doorway (floor joining two rooms), ` ` outside,
`T` table (0.75 m), `B` bed (0.55 m), `C` cabinet (full height), `S` start,
`G` PointNav goal; objects (lowercase): a AlarmClock, p Apple, b BaseballBat,
k BasketBall, w Bowl, g GarbageCan, h HousePlant, l Laptop, m Mug, s SprayBottle,
t Television, v Vase; distractors o Book, x Box, f FloorLamp, y Bottle. A tabletop
object (clock, apple, bowl, laptop, mug, spray bottle, TV, vase, book, bottle) stands
on a table drawn under it; a floor object blocks its cell. Rooms are the floor areas
between walls and doorways; each gets its own wall and floor materials.

A malformed map raises `MapError` naming the line and column: unknown symbol, open
boundary (floor touching the outside or the map's edge), no start, an unreachable
goal or object, or a map larger than the config's grid.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from envs import catalog
from envs import scene as scene_lib
from envs.config import ConfigError, EnvConfig
from envs.episodes import object_sources, scene_episodes

OBJECT_SYMBOLS = dict(zip("apbkwghlmsvt", (0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 10)))
OBJECT_SYMBOLS.update({"o": 12, "x": 13, "f": 14, "y": 15})
TERRAIN = {"#", ".", "D", " ", "T", "B", "C", "S", "G"}
TABLE_HEIGHT, BED_HEIGHT = 0.75, 0.55


class MapError(ConfigError):
    """A map that cannot be used; the message names the line and column."""


@dataclass
class UserMap:
    scene: scene_lib.Scene
    start_pos: np.ndarray  # (2,) metres
    start_yaw: float  # radians
    goal_pos: np.ndarray | None  # (2,) metres, when a `G` is drawn
    target: int | None  # ObjectNav category from the header, if any
    name: str


def parse(text: str, cfg: EnvConfig, name: str = "<map>") -> UserMap:
    header: dict[str, tuple[str, int]] = {}
    grid_lines: list[tuple[int, str]] = []
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.rstrip("\n")
        if line.startswith(";") or not line.strip():
            continue
        if ":" in line and not grid_lines:
            key, value = line.split(":", 1)
            header[key.strip().lower()] = (value.strip(), number)
            continue
        grid_lines.append((number, line.rstrip()))
    if not grid_lines:
        raise MapError(f"{name}: no map lines")
    g, cell = cfg.scene.grid, cfg.scene.cell_m
    rows, cols = len(grid_lines), max(len(line) for _, line in grid_lines)
    if rows > g or cols > g:
        raise MapError(
            f"{name}: map is {rows} x {cols} cells; this config holds at most {g} x {g} (size_m={cfg.scene.size_m})"
        )
    sym = np.full((g, g), " ", dtype="<U1")
    where = {}
    for i, (number, line) in enumerate(grid_lines):
        r = rows - 1 - i  # first line is north (largest y)
        for c, ch in enumerate(line):
            if ch not in TERRAIN and ch not in OBJECT_SYMBOLS:
                raise MapError(
                    f"{name}: line {number}, column {c + 1}: unknown symbol {ch!r}; "
                    f"allowed: {''.join(sorted(TERRAIN - {' '}))} and objects "
                    f"{''.join(sorted(OBJECT_SYMBOLS))}"
                )
            sym[r, c] = ch
            where[(r, c)] = (number, c + 1)
    inside = (sym != " ") & (sym != "#")
    for (r, c), (number, col) in sorted(where.items(), key=lambda kv: kv[1]):
        if not inside[r, c]:
            continue
        for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0)):
            rr, cc = r + dr, c + dc
            if not (0 <= rr < rows and 0 <= cc < cols) or sym[rr, cc] == " ":
                raise MapError(
                    f"{name}: line {number}, column {col}: open boundary (floor touches the outside; close it with '#')"
                )
    starts = [rc for rc, s in np.ndenumerate(sym) if s == "S"]
    if not starts:
        raise MapError(f"{name}: no start: draw one 'S'")
    if len(starts) > 1:
        raise MapError(
            f"{name}: line {where[starts[1]][0]}, column {where[starts[1]][1]}: a second start 'S'; draw exactly one"
        )
    goals = [rc for rc, s in np.ndenumerate(sym) if s == "G"]

    map_id = zlib.crc32(text.encode()) & 0x7FFFFFFF
    rng = np.random.default_rng(map_id)
    d = scene_lib.SceneDraft(g, cfg.scene.max_objects, map_id)
    d.kind[inside] = scene_lib.FLOOR
    _label_rooms(d, sym, inside, name)
    d.wall_mat[:] = rng.integers(0, len(catalog.WALL_MATERIALS), scene_lib.MAX_ROOMS)
    d.floor_mat[:] = rng.integers(0, len(catalog.FLOOR_MATERIALS), scene_lib.MAX_ROOMS)
    for (r, c), s in np.ndenumerate(sym):
        if s in "TB":
            d.kind[r, c], d.fheight[r, c] = scene_lib.LOW, TABLE_HEIGHT if s == "T" else BED_HEIGHT
        elif s == "C":
            d.kind[r, c], d.fheight[r, c] = scene_lib.TALL, cfg.scene.wall_height_m
        elif s in OBJECT_SYMBOLS:
            k = OBJECT_SYMBOLS[s]
            on_table = catalog.LOOKS[catalog.ALL_KINDS[k]].on_table
            d.kind[r, c] = scene_lib.LOW if on_table else scene_lib.BLOCK
            d.fheight[r, c] = TABLE_HEIGHT if on_table else 0.0
            if not d.add_object(k, (c + 0.5) * cell, (r + 0.5) * cell, float(d.fheight[r, c])):
                raise MapError(
                    f"{name}: line {where[(r, c)][0]}, column {where[(r, c)][1]}: "
                    f"more than max_objects={cfg.scene.max_objects} objects"
                )
    sc = d.finish()

    target = None
    if "target" in header:
        value, number = header["target"]
        if value not in catalog.CATEGORIES:
            raise MapError(f"{name}: line {number}: target must be one of {catalog.CATEGORIES}")
        target = catalog.CATEGORIES.index(value)
    yaw = 0.0
    if "yaw" in header:
        value, number = header["yaw"]
        try:
            yaw = float(value)
        except ValueError:
            raise MapError(f"{name}: line {number}: yaw must be a number of degrees") from None
    free = _check_reachable(sc, cfg, starts[0], goals, where, name)
    spot = lambda rc: _free_spot(free, rc, cfg)
    return UserMap(
        scene=sc,
        start_pos=spot(starts[0]),
        start_yaw=float(np.deg2rad(yaw)),
        goal_pos=spot(goals[0]) if goals else None,
        target=target,
        name=name,
    )


def _free_spot(free, rc, cfg: EnvConfig) -> np.ndarray:
    """The free sub-cell centre nearest the centre of cell rc (x, y metres): a cell
    beside a wall is drawable, but the agent's disc rests a little away from it."""
    s, sub = cfg.task.geodesic_subdiv, cfg.scene.cell_m / cfg.task.geodesic_subdiv
    block = free[rc[0] * s : (rc[0] + 1) * s, rc[1] * s : (rc[1] + 1) * s]
    ij = np.argwhere(block)
    mid = (s - 1) / 2
    i, j = ij[np.argmin(((ij - mid) ** 2).sum(1))]
    return np.array([(rc[1] * s + j + 0.5) * sub, (rc[0] * s + i + 0.5) * sub], np.float32)


def _label_rooms(d, sym, inside, name):
    """Rooms: 4-connected floor areas, split by walls and doorways."""
    roomy = inside & (sym != "D")
    label = 0
    for start in zip(*np.nonzero(roomy)):
        if d.room[start] >= 0:
            continue
        if label >= scene_lib.MAX_ROOMS:
            raise MapError(f"{name}: more than {scene_lib.MAX_ROOMS} rooms")
        stack = [start]
        d.room[start] = label
        while stack:
            r, c = stack.pop()
            for rr, cc in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
                if roomy[rr, cc] and d.room[rr, cc] < 0:
                    d.room[rr, cc] = label
                    stack.append((rr, cc))
        label += 1
    for r, c in zip(*np.nonzero(sym == "D")):
        d.room[r, c] = max(d.room[r - 1 : r + 2, c - 1 : c + 2].max(), 0)


def _check_reachable(sc, cfg: EnvConfig, start, goals, where, name):
    s = cfg.task.geodesic_subdiv
    free = scene_lib.navigable(np.asarray(sc.kind), cfg.task, cfg.scene.cell_m)
    sub_start = np.zeros_like(free)
    sub_start[start[0] * s : (start[0] + 1) * s, start[1] * s : (start[1] + 1) * s] = True
    if not (free & sub_start).any():
        raise MapError(
            f"{name}: line {where[start][0]}, column {where[start][1]}: the start "
            f"is too close to an obstacle for the agent's {cfg.task.agent_radius_m} m radius"
        )
    reach = np.isfinite(np.asarray(scene_lib.distance_field_jit(jnp.asarray(free), jnp.asarray(sub_start & free))))
    for rc in goals:
        if not reach[rc[0] * s : (rc[0] + 1) * s, rc[1] * s : (rc[1] + 1) * s].any():
            raise MapError(
                f"{name}: line {where[rc][0]}, column {where[rc][1]}: unreachable goal "
                f"(walled off, or too tight for the agent's {cfg.task.agent_radius_m} m radius)"
            )
    for n, k in enumerate(np.asarray(sc.obj_kind)):
        if not 0 <= k < catalog.NUM_CATEGORIES:
            continue
        region = np.asarray(
            object_sources(
                jnp.asarray(sc.kind),
                jnp.asarray(sc.obj_kind[n : n + 1]),
                jnp.asarray(sc.obj_pos[n : n + 1]),
                jnp.asarray(free),
                k,
                cfg.task.objectnav_success_m,
                cfg.scene.cell_m,
                s,
            )
        )
        if not (region & reach).any():
            x, y = sc.obj_pos[n]
            rc = (int(y / cfg.scene.cell_m), int(x / cfg.scene.cell_m))
            raise MapError(
                f"{name}: line {where[rc][0]}, column {where[rc][1]}: unreachable goal object {catalog.CATEGORIES[k]}"
            )
    return free


def load(path: str | Path, cfg: EnvConfig) -> UserMap:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise MapError(f"map {path}: unreadable ({err.strerror})") from None
    return parse(text, cfg, name=str(path))


def episodes(user_map: UserMap, cfg: EnvConfig) -> list[dict]:
    """The map's episodes: PointNav to its `G`; ObjectNav to the header's target, or
    one episode per target category drawn on the map."""
    sc = user_map.scene
    if cfg.task.task == "pointnav":
        if user_map.goal_pos is None:
            raise MapError(f"{user_map.name}: PointNav needs a goal: draw one 'G'")
        fixed = [dict(goal=user_map.goal_pos.tolist())]
    else:
        cats = (
            [user_map.target]
            if user_map.target is not None
            else sorted({int(k) for k in np.asarray(sc.obj_kind) if 0 <= k < catalog.NUM_CATEGORIES})
        )
        if not cats:
            raise MapError(f"{user_map.name}: ObjectNav needs a target object on the map")
        fixed = [dict(category=catalog.CATEGORIES[k]) for k in cats]
    for row in fixed:
        row.update(start=user_map.start_pos.tolist(), yaw=user_map.start_yaw)
    out = scene_episodes(sc, cfg, np.random.default_rng(0), len(fixed), 0, fixed=fixed)
    for row, e in zip(fixed, out):
        if not np.isfinite(e["shortest"]):
            raise MapError(
                f"{user_map.name}: no reachable place within {cfg.task.objectnav_success_m} m "
                f"shows the {row['category']} to the success camera"
            )
    return out
