"""A PointNav expert that plans on the map as seen: unseen cells are taken to be free.

At a wall the shortest-path follower (`envs.oracle`) turns toward the way round that only
the whole map shows, and a student that sees its camera answers with a coin. This expert
knows what the agent's view has swept this episode (`envs.search.view_cells`) and plans
the shortest path to the goal with the blocking cells it has seen and every other cell
free (the free-space assumption of planning in unknown terrain): it heads for the goal's
bearing until a seen wall is in the way, then goes round the side the seen walls leave
open, and replans every step as more walls come into view. It calls End within the
success distance, like the follower.

The plan is a geodesic field on the scene's G x G cells, recomputed at every step (on the
navigation sub-grid it would cost subdiv^4 = 81 times more at subdiv 3): a cell is free
when any of its sub-cells is, under the agent disc's clearance from the seen walls, so a
passage the disc fits through stays open. The follower's greedy step runs down it among
the headings whose step moves at least half a step. The coarse grid can leave open a
squeeze the disc cannot pass, where the greedy step finds no way down (a local minimum,
or no way at all); from then on, for the rest of the episode, the expert is the
shortest-path follower, which always arrives. The follower also takes the last steps,
within two cells of the goal (the plan ends at the goal cell's centre). The plan is made
once a step, in `update`; `action` reads it. Pure and jittable, one agent; batch with vmap.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from envs import geodesic, oracle, search
from envs.tasks import END, NavEnv, NavState


@struct.dataclass
class PlanState:
    seen: jax.Array  # (G, G) bool: cells the view has swept this episode
    field: jax.Array  # (G, G) float32 metres: the plan on the seen map (`plan`)
    stuck: jax.Array  # () bool: the plan has met a squeeze; the follower decides from here on


def plan(env: NavEnv, nav: NavState, seen: jax.Array) -> jax.Array:
    """(G, G) float32 metres: the geodesic distance from each scene cell to the goal's cell
    on the map where the blocking cells in `seen` (G, G) bool block and all else is free;
    `inf` where that map leaves no way."""
    t, cell = env.cfg.task, env.cfg.scene.cell_m
    sc = nav.episode.scene
    g, s = sc.blocking.shape[0], t.geodesic_subdiv
    known = sc.blocking & seen
    clear = geodesic.free_subgrid(known, s, t.agent_radius_m, cell)  # (G s, G s)
    free = clear.reshape(g, s, g, s).any(axis=(1, 3))
    goal = jnp.clip(jnp.floor(nav.episode.goal_pos / cell).astype(jnp.int32), 0, g - 1)  # (x, y) -> col, row
    source = jnp.zeros((g, g), bool).at[goal[1], goal[0]].set(True)
    return geodesic.distance_field(free | source, source) * cell


def _min_move(env: NavEnv) -> float:
    return env.cfg.task.step_m / 2


def _near(env: NavEnv, nav: NavState) -> jax.Array:
    """Within two cells of the goal: the coarse plan ends at the goal cell's centre, up to
    0.18 m from the goal, so the follower takes the last steps (straight, in view)."""
    return jnp.linalg.norm(nav.episode.goal_pos - nav.pos) <= 2 * env.cfg.scene.cell_m


def empty(nav: NavState) -> PlanState:
    """Nothing seen yet (the shapes of `nav`'s episode)."""
    g = nav.episode.scene.blocking.shape[0]
    return PlanState(seen=jnp.zeros((g, g), bool), field=jnp.zeros((g, g), jnp.float32), stuck=jnp.array(False))


def update(env: NavEnv, nav: NavState, memory: PlanState) -> PlanState:
    """The current view added, the plan made on it, and `stuck` once no step leads down
    the plan from where `nav` stands."""
    t, cell = env.cfg.task, env.cfg.scene.cell_m
    seen = memory.seen | search.view_cells(env, nav)
    field = plan(env, nav, seen)
    here = geodesic.distance_at(field, nav.pos, cell)
    best = oracle.headings(env, nav, field, cell, _min_move(env)).min()
    trapped = ~jnp.isfinite(here) | (best > here - t.expert_slack_m)
    return PlanState(seen=seen, field=field, stuck=memory.stuck | (trapped & ~_near(env, nav)))


def action(env: NavEnv, nav: NavState, memory: PlanState, turning: jax.Array | int = 0) -> jax.Array:
    """The expert's action (int32) where `nav` stands, given its memory as `update` left
    it for `nav` (`turning`: see `envs.oracle.toward`)."""
    t, cell = env.cfg.task, env.cfg.scene.cell_m
    planned = oracle.toward(env, nav, memory.field, turning, sub_m=cell, min_move_m=_min_move(env))
    follow = memory.stuck | _near(env, nav)
    step = jnp.where(follow, oracle.toward(env, nav, nav.episode.geo, turning), planned)
    return jnp.where(nav.geo <= t.pointnav_success_m, END, step).astype(jnp.int32)
