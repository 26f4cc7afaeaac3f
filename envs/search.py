"""A searching expert for ObjectNav: it knows only what it has seen.

The shortest-path follower (`envs.oracle`) heads for the target before it could have
seen it, which a student that sees only its camera cannot imitate. This expert keeps a
map of the cells its view has swept (`SearchState.seen`: rays across the camera's
horizontal field of view, `task.search_range_m` long, stopped by walls and tall
furniture) and, until a target instance stands on a swept cell, visits the rooms in
turn: it walks down the geodesic field of the nearest room (by geodesic distance) whose
floor is less than `task.search_coverage` swept, and turns in place at the room's
centre until it is (or for one full turn: a corner hidden behind furniture). Once a target has
been in view (or every reachable room has been
swept) it is the shortest-path follower, which also looks up or down and calls End
when success holds. The room fields are the episode's (`Episode.rooms`, built when
`task.expert == "search"`). Pure and jittable, one agent; batch with vmap.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from envs import geodesic, oracle
from envs.scene import Scene
from envs.tasks import ROTATE_LEFT, NavEnv, NavState

_RAYS_PER_DEGREE = 0.25  # view rays: one every 4 degrees (a 79-degree view: 21 rays)


@struct.dataclass
class SearchState:
    seen: jax.Array  # (G, G) bool: cells the view has swept this episode
    found: jax.Array  # () bool: a target instance has stood on a swept cell
    dwell: jax.Array  # (R,) int32: steps spent at each room's centre (a full turn there
    #                   searches the room, whatever its coverage: occluded corners)


def view_cells(env: NavEnv, nav: NavState) -> jax.Array:
    """(G, G) bool: the cells swept by the current view, on rays across the horizontal
    field of view, each stopped at the first opaque cell (walls, tall furniture: the
    opaque cell itself is swept, so the objects on it count)."""
    sc, cfg = nav.episode.scene, env.cfg
    cell, reach = cfg.scene.cell_m, cfg.task.search_range_m
    half = math.radians(cfg.camera.hfov_deg) / 2
    rays = max(2, math.ceil(cfg.camera.hfov_deg * _RAYS_PER_DEGREE) + 1)
    samples = math.ceil(2 * reach / cell)  # two a cell: no cell skipped along a ray
    yaws = nav.yaw + jnp.linspace(-half, half, rays)
    dist = (jnp.arange(samples) + 0.5) * reach / samples
    pts = nav.pos + dist[None, :, None] * jnp.stack([jnp.cos(yaws), jnp.sin(yaws)], -1)[:, None, :]
    g = sc.kind.shape[0]
    col = jnp.clip(jnp.floor(pts[..., 0] / cell).astype(jnp.int32), 0, g - 1)
    row = jnp.clip(jnp.floor(pts[..., 1] / cell).astype(jnp.int32), 0, g - 1)
    opaque = sc.opaque[row, col]  # (rays, samples)
    # a sample is in view when no opaque cell comes before it on its ray
    before = jnp.cumsum(opaque, axis=1) - opaque
    in_view = before == 0
    return jnp.zeros((g, g), jnp.int32).at[row, col].max(in_view.astype(jnp.int32)) > 0


def _room_distances(env: NavEnv, nav: NavState) -> jax.Array:
    """(R,) geodesic metres from the agent to each room's centre."""
    sub = env.cfg.scene.cell_m / env.cfg.task.geodesic_subdiv
    return jax.vmap(lambda f: geodesic.distance_at(f, nav.pos, sub))(nav.episode.rooms)


def empty(nav: NavState) -> SearchState:
    """Nothing seen yet (the shapes of `nav`'s episode)."""
    g, rooms = nav.episode.scene.kind.shape[0], nav.episode.rooms.shape[0]
    return SearchState(seen=jnp.zeros((g, g), bool), found=jnp.array(False), dwell=jnp.zeros((rooms,), jnp.int32))


def start(env: NavEnv, nav: NavState) -> SearchState:
    """The search at an episode's first state: nothing seen but the first view."""
    return update(env, nav, empty(nav))


def update(env: NavEnv, nav: NavState, search: SearchState) -> SearchState:
    """Adds the current view to the map; `found` once a target instance is on a swept
    cell; a step at a room's centre adds to its dwell."""
    sc = nav.episode.scene
    seen = search.seen | view_cells(env, nav)
    g = sc.kind.shape[0]
    col = jnp.clip(jnp.floor(sc.obj_pos[:, 0] / env.cfg.scene.cell_m).astype(jnp.int32), 0, g - 1)
    row = jnp.clip(jnp.floor(sc.obj_pos[:, 1] / env.cfg.scene.cell_m).astype(jnp.int32), 0, g - 1)
    target = (sc.obj_kind == nav.episode.goal_cat) & (sc.obj_kind >= 0)
    at_centre = _room_distances(env, nav) <= env.cfg.scene.cell_m / env.cfg.task.geodesic_subdiv
    return SearchState(seen=seen, found=search.found | jnp.any(target & seen[row, col]), dwell=search.dwell + at_centre)


def coverage(sc: Scene, seen: jax.Array, rooms: int) -> tuple[jax.Array, jax.Array]:
    """(fraction of each room's floor swept (R,), the room has floor (R,) bool)."""
    floor = ~sc.blocking
    ids = jnp.arange(rooms)[:, None, None]
    in_room = floor[None] & (sc.room[None] == ids)
    total = in_room.sum((1, 2))
    swept = (in_room & seen[None]).sum((1, 2))
    return swept / jnp.maximum(total, 1), total > 0


def action(env: NavEnv, nav: NavState, search: SearchState, turning: jax.Array | int = 0) -> jax.Array:
    """The searching expert's action (int32) in `nav`, given what it has seen (`turning`:
    see `envs.oracle.toward`)."""
    t = env.cfg.task
    fields = nav.episode.rooms  # (R, n, n)
    sub = env.cfg.scene.cell_m / t.geodesic_subdiv
    swept, has_floor = coverage(nav.episode.scene, search.seen, fields.shape[0])
    dist = _room_distances(env, nav)
    full_turn = round(360 / t.turn_deg)
    todo = has_floor & (swept < t.search_coverage) & (search.dwell < full_turn) & jnp.isfinite(dist)
    nearest = jnp.argmin(jnp.where(todo, dist, jnp.inf))
    at_centre = dist[nearest] <= sub
    explore = jnp.where(at_centre, ROTATE_LEFT, oracle.toward(env, nav, fields[nearest], turning))
    searching = ~search.found & jnp.any(todo)
    return jnp.where(searching, explore, oracle.action(env, nav, turning)).astype(jnp.int32)
