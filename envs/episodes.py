"""Episodes: a scene, a start, a goal and the goal's geodesic field; pools and fixed sets.

A pool is an `Episode` pytree with a leading episode axis. Training draws resets from a
pool generated from the train seed range (refresh it between updates with a new
`round`); val and test use fixed episode sets stored as small JSON files under
`envs/data/episodes/`, regenerated from their scene seeds on load.

ObjectNav's goal region is the set of free sub-cells within the success distance of a
target instance, in line of sight, from whose centre the view `envs.sighting` takes
(facing the nearest instance) shows a target pixel to the success camera: every
episode can be won by an agent that goes there and looks, and the geodesic field, the
shaping and SPL's shortest path all measure the distance to where success is possible.
The sighted instance is sought within the success distance less one sub-cell, so that
any position within a sub-cell of a region centre is in range.

Episode file format (JSON, named `{task}_{split}_{episodes_hash}.json`): {"format": 2,
"task", "split", "episodes_hash",
"episodes": [{"scene": seed, "start": [x, y], "yaw": radians, "goal": [x, y] (PointNav)
or "category": name (ObjectNav), "shortest_path_m": metres}, ...]}. On load the scenes
are regenerated from their seeds and each shortest path is checked against the stored
one, so a file made under another world config is refused.
"""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs import catalog, geodesic, render, sighting
from envs import scene as scene_lib
from envs.config import ConfigError, EnvConfig, split_seed

DATA_DIR = Path(__file__).parent / "data" / "episodes"
FILE_FORMAT = 2
_LOS_SAMPLES = 16
_VIEW_BATCH = 256  # goal-region candidates rendered per call (one compile per config)
_PROBES = ((0.0, 0.0), (-0.5, -0.5), (-0.5, 0.5), (0.5, -0.5), (0.5, 0.5))  # in sub-cells


@struct.dataclass
class Episode:
    scene: scene_lib.Scene
    start_pos: jax.Array  # (2,) metres
    start_yaw: jax.Array  # () radians
    goal_pos: jax.Array  # (2,) metres (PointNav; zeros for ObjectNav)
    goal_cat: jax.Array  # () int32 target category (ObjectNav; -1 for PointNav)
    geo: jax.Array  # (n, n) float32 geodesic metres to success, inf where unreachable
    shortest: jax.Array  # () float32 geodesic metres from the start
    episode_id: jax.Array  # () int32
    # (R, n, n) float32 geodesic metres to each room's centre (`room_fields`), for the
    # searching expert; None otherwise (no zero-size leaves: orbax refuses to save them)
    rooms: jax.Array | None = None


def object_sources(kind, obj_kind, obj_pos, free, goal_cat, success_m, cell_m, subdiv):
    """Free sub-cells within `success_m` of an instance of `goal_cat`, in line of sight."""
    n = free.shape[0]
    sub = cell_m / subdiv
    c = (jnp.arange(n) + 0.5) * sub
    centres = jnp.stack(jnp.meshgrid(c, c, indexing="xy"), -1)  # (n, n, 2) as (x, y)
    rel = obj_pos[None, None] - centres[:, :, None]  # (n, n, N, 2)
    near = jnp.linalg.norm(rel, axis=-1) <= success_m
    fr = (jnp.arange(_LOS_SAMPLES) + 0.5) / _LOS_SAMPLES
    pts = centres[:, :, None, None] + fr[:, None] * rel[:, :, :, None]  # (n, n, N, L, 2)
    g = kind.shape[0]
    col = jnp.clip(jnp.floor(pts[..., 0] / cell_m).astype(jnp.int32), 0, g - 1)
    row = jnp.clip(jnp.floor(pts[..., 1] / cell_m).astype(jnp.int32), 0, g - 1)
    opaque = scene_lib.isin(kind, scene_lib.OPAQUE)
    seen = ~jnp.any(opaque[row, col], axis=-1)
    target = (obj_kind == goal_cat)[None, None]
    return free & jnp.any(near & seen & target, axis=-1)


def _fields(subdiv: int, cell: float, success_m: float):
    sub = cell / subdiv

    @jax.jit
    def point_fields(free, goals_rc):  # (n, n), (E, 2) -> (E, n, n) metres
        n = free.shape[0]
        src = (
            jax.nn.one_hot(goals_rc[:, 0], n, dtype=bool)[:, :, None]
            & jax.nn.one_hot(goals_rc[:, 1], n, dtype=bool)[:, None, :]
        )
        return jax.vmap(lambda s: geodesic.distance_field(free, s))(src) * sub

    @jax.jit
    def in_sight(kind, obj_kind, obj_pos, free, cats):  # cats (C,) -> (C, n, n) bool
        return jax.vmap(lambda k: object_sources(kind, obj_kind, obj_pos, free, k, success_m, cell, subdiv))(cats)

    @jax.jit
    def source_fields(free, sources):  # (n, n), (C, n, n) -> (C, n, n) metres
        return jax.vmap(lambda s: geodesic.distance_field(free, s))(sources) * sub

    at = jax.jit(jax.vmap(lambda f, p: geodesic.distance_at(f, p, sub)))
    return point_fields, in_sight, source_fields, at


def fields_for(cfg: EnvConfig):
    """The jitted field builders for cfg's geometry, compiled once per geometry."""
    return _fields_cached(cfg.task.geodesic_subdiv, cfg.scene.cell_m, cfg.task.objectnav_success_m)


@functools.cache
def _fields_cached(subdiv: int, cell_m: float, success_m: float):
    return _fields(subdiv, cell_m, success_m)


@functools.cache
def _viewer(cfg: EnvConfig):
    """Jitted fn(scene, centres (B, 2), goal_cat) -> (B,) bool: from each sub-cell's
    centre and its four corners, the sighting view shows a target pixel within the
    success distance to the success camera (only the visibility is computed: XLA drops
    the colours)."""
    task, cam, world = cfg.task, cfg.success_camera, cfg.scene
    reach = task.objectnav_success_m - world.cell_m / task.geodesic_subdiv

    # the centre and the corners of the sub-cell: the agent stands near, not on, a centre
    probes = jnp.asarray(_PROBES) * world.cell_m / task.geodesic_subdiv

    def seen_from(sc, pos, goal_cat):
        has, yaw, horizon, _ = sighting.sight(sc, pos, goal_cat, reach, task, cam)
        frame = render.render(sc, pos, yaw, horizon, cam, world)
        close = jnp.linalg.norm(sc.obj_pos - pos, axis=-1) <= task.objectnav_success_m
        return has & jnp.any(frame.visible & close & (sc.obj_kind == goal_cat))

    def one(sc, centre, goal_cat):
        return jnp.all(jax.vmap(lambda p: seen_from(sc, centre + p, goal_cat))(probes))

    return jax.jit(jax.vmap(one, in_axes=(None, 0, None)))


def _slots(cfg: EnvConfig, count: int) -> int:
    """Categories per scene padded to a fixed count, so one compile serves every scene."""
    return max(count, cfg.scene.categories_per_scene[1])


def goal_regions(sc: scene_lib.Scene, cfg: EnvConfig, free: np.ndarray, cats: np.ndarray) -> np.ndarray:
    """(n, n) free sub-cells, (C,) categories -> (C, n, n) bool ObjectNav goal regions:
    the cells in line of sight and range of an instance whose sighting view shows it."""
    sub = cfg.scene.cell_m / cfg.task.geodesic_subdiv
    _, in_sight, _, _ = fields_for(cfg)
    padded = np.full(_slots(cfg, len(cats)), -1, np.int32)  # -1 matches no object
    padded[: len(cats)] = cats
    regions = np.array(
        in_sight(
            jnp.asarray(sc.kind),
            jnp.asarray(sc.obj_kind),
            jnp.asarray(sc.obj_pos),
            jnp.asarray(free),
            jnp.asarray(padded),
        )
    )[: len(cats)]
    view, scene = _viewer(cfg), jax.tree.map(jnp.asarray, sc)
    reach = cfg.task.objectnav_success_m - sub  # the sighting's: beyond it no view counts
    for c, cat in enumerate(cats):
        rc = np.argwhere(regions[c])
        pos = np.stack([rc[:, 1] + 0.5, rc[:, 0] + 0.5], -1).astype(np.float32) * sub
        targets = np.asarray(sc.obj_pos)[np.asarray(sc.obj_kind) == cat]
        near = (np.linalg.norm(pos[:, None] - targets[None], axis=-1) <= reach).any(-1)
        regions[c][tuple(rc[~near].T)] = False
        rc, pos = rc[near], pos[near]
        seen = np.zeros(len(rc), bool)
        for first in range(0, len(rc), _VIEW_BATCH):
            chunk = pos[first : first + _VIEW_BATCH]
            padded = np.concatenate([chunk, np.repeat(chunk[:1], _VIEW_BATCH - len(chunk), 0)])
            seen[first : first + len(chunk)] = np.asarray(view(scene, jnp.asarray(padded), jnp.int32(cat)))[
                : len(chunk)
            ]
        regions[c][tuple(rc[~seen].T)] = False
    return regions


def room_slots(cfg: EnvConfig) -> int:
    """Room fields an episode carries: the searching expert's, else none."""
    return cfg.scene.max_rooms if cfg.task.expert == "search" else 0


def room_fields(sc: scene_lib.Scene, cfg: EnvConfig, free: np.ndarray) -> np.ndarray | None:
    """(R, n, n) metres: for each room slot (R = `room_slots`), the geodesic distance to
    the room's centre, the free sub-cells of the room nearest its centroid (within a
    quarter metre of the nearest); `inf` everywhere for a slot with no room. None when
    the config's expert needs none."""
    slots = room_slots(cfg)
    if slots == 0:
        return None
    sources = np.zeros((slots,) + free.shape, bool)
    s = cfg.task.geodesic_subdiv
    room = np.repeat(np.repeat(np.asarray(sc.room), s, 0), s, 1)
    sub = cfg.scene.cell_m / s
    for r in range(slots):
        rc = np.argwhere(free & (room == r))
        if len(rc):
            d = np.linalg.norm(rc - rc.mean(0), axis=1) * sub
            sources[r][tuple(rc[d <= d.min() + 0.25].T)] = True
    _, _, source_fields, _ = fields_for(cfg)
    return np.asarray(source_fields(jnp.asarray(free), jnp.asarray(sources)))


def scene_episodes(
    sc: scene_lib.Scene,
    cfg: EnvConfig,
    rng: np.random.Generator,
    count: int,
    first_id: int,
    fixed: list[dict] | None = None,
) -> list[dict]:
    """Samples `count` episodes in one scene (or rebuilds the `fixed` ones)."""
    sub = cfg.scene.cell_m / cfg.task.geodesic_subdiv
    kind = np.asarray(sc.kind)
    free = scene_lib.navigable(kind, cfg.task, cfg.scene.cell_m)
    free_rc = np.argwhere(free)
    point_fields, _, source_fields, distance_at = fields_for(cfg)
    if cfg.task.task == "pointnav":
        if fixed is not None:
            goals = np.array([[e["goal"][1] / sub, e["goal"][0] / sub] for e in fixed]).astype(np.int32)
        else:
            goals = free_rc[rng.integers(0, len(free_rc), count)].astype(np.int32)
        fields = np.asarray(point_fields(jnp.asarray(free), jnp.asarray(goals)))
        goal_pos = (goals[:, ::-1] + 0.5) * sub
        cats = np.full(len(goals), -1, np.int32)
    else:
        present = np.array(
            sorted({int(k) for k in np.asarray(sc.obj_kind) if 0 <= k < catalog.NUM_CATEGORIES}), np.int32
        )
        if fixed is not None:
            wanted = np.array([catalog.CATEGORIES.index(e["category"]) for e in fixed], np.int32)
            unique, cats = np.unique(wanted, return_inverse=True)
            regions = goal_regions(sc, cfg, free, unique)
        else:  # targets drawn among the categories whose goal region is not empty
            regions = goal_regions(sc, cfg, free, present)
            winnable = np.flatnonzero(regions.reshape(len(present), -1).any(-1))
            cats = rng.choice(winnable, count) if len(winnable) else np.zeros(0, np.int64)
            unique = present
        slots = np.zeros((_slots(cfg, len(regions)),) + free.shape, bool)
        slots[: len(regions)] = regions
        fields = np.asarray(source_fields(jnp.asarray(free), jnp.asarray(slots)))[cats]
        cats = unique[cats].astype(np.int32)
        goal_pos = np.zeros((len(cats), 2), np.float32)
    rooms = room_fields(sc, cfg, free)
    out = []
    for i in range(len(fields)):
        f = fields[i]
        if fixed is not None:
            start = np.array(fixed[i]["start"], np.float32)
            yaw = float(fixed[i]["yaw"])
            r, c = int(start[1] / sub), int(start[0] / sub)
        else:
            ok = np.argwhere(np.isfinite(f) & (f >= cfg.pool.min_geodesic_m) & free)
            if len(ok) == 0:
                continue  # this goal has no start far enough: drop it
            r, c = ok[rng.integers(len(ok))]
            start = np.array([(c + 0.5) * sub, (r + 0.5) * sub], np.float32)
            yaw = float(rng.uniform(0, 2 * math.pi))
        out.append(
            dict(
                scene=sc,
                start_pos=start,
                start_yaw=np.float32(yaw),
                goal_pos=goal_pos[i].astype(np.float32),
                goal_cat=np.int32(cats[i]),
                geo=f.astype(np.float32),
                episode_id=np.int32(first_id + len(out)),
                rooms=rooms,
            )
        )
    if out:  # SPL's l: the same geodesic lookup the task uses along the way
        short = distance_at(
            jnp.asarray(np.stack([e["geo"] for e in out])), jnp.asarray(np.stack([e["start_pos"] for e in out]))
        )
        for e, v in zip(out, np.asarray(short)):
            e["shortest"] = np.float32(v)
    return out


def stack(episodes: list[dict]) -> Episode:
    """List of per-episode dicts -> one `Episode` pytree with a leading axis (jnp)."""
    leaves = {k: [e[k] for e in episodes] for k in episodes[0]}
    scenes = jax.tree.map(lambda *xs: jnp.asarray(np.stack(xs)), *leaves.pop("scene"))
    rest = {k: None if v[0] is None else jnp.asarray(np.stack(v)) for k, v in leaves.items()}
    return Episode(scene=scenes, **rest)


def sample(cfg: EnvConfig, seeds: list[int], per_scene: int, rng_seed: int) -> list[dict]:
    rng = np.random.default_rng(rng_seed)
    out: list[dict] = []
    for seed in seeds:
        sc = scene_lib.generate(seed, cfg.scene, cfg.task)
        out += scene_episodes(sc, cfg, rng, per_scene, len(out))
    return out


def train_pool(cfg: EnvConfig, round: int = 0) -> Episode:
    """The training pool for refresh `round` (fresh train scenes each round)."""
    p = cfg.pool
    first = (p.seed + round) * p.scenes
    seeds = [split_seed("train", (first + i) % 1_000_000) for i in range(p.scenes)]
    return stack(sample(cfg, seeds, p.episodes_per_scene, rng_seed=first))


def pool_size(pool: Episode) -> int:
    return int(pool.episode_id.shape[0])


def take(pool: Episode, index) -> Episode:
    return jax.tree.map(lambda x: x[index], pool)


# --- fixed evaluation sets -------------------------------------------------------------


def episode_file(cfg: EnvConfig, split: str, data_dir: Path | None = None) -> Path:
    """Where the fixed set of this world config lives (named by `episodes_hash`)."""
    return (data_dir or DATA_DIR) / f"{cfg.task.task}_{split}_{cfg.episodes_hash()}.json"


def build_eval_set(cfg: EnvConfig, split: str) -> list[dict]:
    """Deterministic val/test episodes: `eval_scenes` scenes of the split's seed range."""
    if split not in ("val", "test"):
        raise ConfigError(f"split must be 'val' or 'test' for a fixed set, got {split!r}")
    seeds = [split_seed(split, i) for i in range(cfg.pool.eval_scenes)]
    return sample(
        cfg,
        seeds,
        cfg.pool.eval_episodes_per_scene,
        rng_seed=1 + (split == "test") + 10 * (cfg.task.task == "objectnav"),
    )


def save_eval_set(episodes: list[dict], cfg: EnvConfig, split: str, path: Path) -> None:
    rows = []
    for e in episodes:
        row = {
            "scene": int(e["scene"].scene_id),
            "start": [round(float(v), 4) for v in e["start_pos"]],
            "yaw": round(float(e["start_yaw"]), 6),
            "shortest_path_m": round(float(e["shortest"]), 4),
        }
        if cfg.task.task == "pointnav":
            row["goal"] = [round(float(v), 4) for v in e["goal_pos"]]
        else:
            row["category"] = catalog.CATEGORIES[int(e["goal_cat"])]
        rows.append(row)
    doc = {
        "format": FILE_FORMAT,
        "task": cfg.task.task,
        "split": split,
        "episodes_hash": cfg.episodes_hash(),
        "episodes": rows,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(doc, separators=(",", ":")))
    tmp.replace(path)  # never leave a half-written file


def load_eval_set(cfg: EnvConfig, path: Path) -> list[dict]:
    """Rebuilds the episodes listed in `path`; refuses a file of another world config."""
    try:
        doc = json.loads(Path(path).read_text())
        rows = doc["episodes"]
    except (OSError, ValueError, KeyError) as err:
        raise ConfigError(f"episode file {path}: unreadable ({err})") from None
    if doc.get("format") != FILE_FORMAT or doc.get("task") != cfg.task.task:
        raise ConfigError(f"episode file {path}: format/task mismatch")
    if doc.get("episodes_hash") != cfg.episodes_hash():
        raise ConfigError(
            f"episode file {path}: made for another world config ({doc.get('episodes_hash')} != {cfg.episodes_hash()})"
        )
    by_scene: dict[int, list[dict]] = {}
    for row in rows:
        by_scene.setdefault(row["scene"], []).append(row)
    out: list[dict] = []
    for seed, group in by_scene.items():
        sc = scene_lib.generate(seed, cfg.scene, cfg.task)
        out += scene_episodes(sc, cfg, np.random.default_rng(0), len(group), len(out), fixed=group)
    for row, e in zip([r for g in by_scene.values() for r in g], out):
        if abs(float(e["shortest"]) - row["shortest_path_m"]) > 1e-3:
            raise ConfigError(
                f"episode file {path}: episode in scene {row['scene']} does not match the regenerated world"
            )
    return out


def eval_set(cfg: EnvConfig, split: str, data_dir: Path | None = None) -> Episode:
    """The fixed `split` episodes: loaded from the stored file, or built (and stored)."""
    path = episode_file(cfg, split, data_dir)
    if path.exists():
        return stack(load_eval_set(cfg, path))
    episodes = build_eval_set(cfg, split)
    save_eval_set(episodes, cfg, split, path)
    return stack(episodes)
