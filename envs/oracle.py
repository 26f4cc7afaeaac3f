"""A shortest-path follower: the privileged expert that reads the geodesic field.

Among the 12 headings reachable by 30-degree turns it picks the one whose MoveAhead
lowers the geodesic distance most (the move checked for collisions like a real one),
turns toward it, and moves (it keeps moving ahead while that comes within
`task.expert_slack_m` of the best). PointNav: End within the success distance. ObjectNav: End
as soon as a target is in success view (with `task.expert_end` "sighted": only at the
sighting view, below); inside the goal region (within a sub-cell of
it) it takes the sighting view (`envs.sighting`: faces the nearest instance, then
LookUp/LookDown to the horizon that centres it), the view every region cell was
checked with from its centre and corners; if that still shows nothing (the agent's
heading is up to half a turn off the bearing) it alternates between the two headings
either side of the bearing. Pure and jittable: a reference
for solvability of episodes, for pictures, and a scripted policy for tests.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from envs import dynamics, geodesic, sighting
from envs.tasks import END, LOOK_DOWN, LOOK_UP, MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT, NavEnv, NavState


def _turn_toward(dyaw: jax.Array, half_turn: jax.Array, aligned: jax.Array) -> jax.Array:
    """The action that turns by the signed angle dyaw (radians), `aligned` if within half a turn."""
    return jnp.where(jnp.abs(dyaw) <= half_turn, aligned, jnp.where(dyaw > 0, ROTATE_LEFT, ROTATE_RIGHT))


def headings(
    env: NavEnv, nav: NavState, field: jax.Array, sub_m: float | None = None, min_move_m: float = 0.0
) -> jax.Array:
    """(turns,) metres: the geodesic `field` (n, n) metres on cells of `sub_m` metres
    (default: the navigation sub-grid's) where a MoveAhead would leave the agent after k
    turns (k left for k <= turns / 2, else turns - k right), `inf` for a heading whose
    step moves less than `min_move_m` (into a wall)."""
    t, cell = env.cfg.task, env.cfg.scene.cell_m
    sub = cell / t.geodesic_subdiv if sub_m is None else sub_m
    turns = round(360 / t.turn_deg)
    k = jnp.arange(turns)
    # each heading as the turns would leave it (left for k <= turns / 2, else right, then
    # wrapped, as `transition` does): a heading one turn away is judged from here exactly
    # as it will be from there, so a float difference at a wall contact cannot make the
    # follower turn back and forth
    turn = jnp.deg2rad(t.turn_deg)
    yaws = jnp.mod(jnp.where(k <= turns // 2, nav.yaw + k * turn, nav.yaw - (turns - k) * turn), 2 * jnp.pi)
    blocking = nav.episode.scene.blocking
    moved, dist = jax.vmap(lambda y: dynamics.move_ahead(blocking, nav.pos, y, t.step_m, t, cell))(yaws)
    geo = jax.vmap(lambda p: geodesic.distance_at(field, p, sub))(moved)
    if min_move_m > 0:
        geo = jnp.where(dist >= min_move_m, geo, jnp.inf)
    return geo


def toward(
    env: NavEnv,
    nav: NavState,
    field: jax.Array,
    turning: jax.Array | int = 0,
    sub_m: float | None = None,
    min_move_m: float = 0.0,
) -> jax.Array:
    """The greedy step down a geodesic `field` (`headings`): MoveAhead if the current
    heading's step gets within `task.expert_slack_m` of the best of the 12 headings',
    else the turn that reaches the best soonest. `turning` () int: +1 if the agent's
    last action was RotateLeft, -1 RotateRight, 0 otherwise; it keeps turning that way
    while that costs at most `task.expert_commit_turns` turns more than the other way."""
    t = env.cfg.task
    turns = round(360 / t.turn_deg)
    geo = headings(env, nav, field, sub_m, min_move_m)
    best = jnp.argmin(geo)
    ahead = geo[0] <= geo[best] + t.expert_slack_m
    # fewest turns to the best heading: k left turns, or turns - k right turns; a turn
    # under way goes on within the commitment (the student cannot tell a heading 30
    # degrees either side of straight behind, so without it the labels of consecutive
    # states reverse where the agent's own turns put it)
    extra = (turns - best) - best  # right turns needed minus left turns needed
    commit = t.expert_commit_turns
    left = best <= turns // 2
    if commit > 0:
        left = jnp.where(turning > 0, extra >= -commit, jnp.where(turning < 0, extra > commit, left))
    return jnp.where(ahead, MOVE_AHEAD, jnp.where(left, ROTATE_LEFT, ROTATE_RIGHT))


def action(env: NavEnv, nav: NavState, turning: jax.Array | int = 0) -> jax.Array:
    """The follower's action where `nav` stands (`turning`: see `toward`)."""
    t, cell = env.cfg.task, env.cfg.scene.cell_m
    sub = cell / t.geodesic_subdiv
    turn = toward(env, nav, nav.episode.geo, turning)
    if env.is_pointnav:
        at_goal = nav.geo <= t.pointnav_success_m
        return jnp.where(at_goal, END, turn).astype(jnp.int32)
    # the full success distance: a region cell sights an instance within one sub-cell
    # less, and the agent stands within a sub-cell of it
    _, yaw, horizon, _ = sighting.sight(
        nav.episode.scene, nav.pos, nav.episode.goal_cat, t.objectnav_success_m, t, env.cfg.success_camera
    )
    dyaw = jnp.arctan2(jnp.sin(yaw - nav.yaw), jnp.cos(yaw - nav.yaw))
    half_look = t.look_deg / 2
    # facing it and still nothing on screen: turn to the heading on the instance's other
    # side (and back, the next step): the two views bracketing its bearing
    other_side = jnp.where(dyaw > 0, ROTATE_LEFT, ROTATE_RIGHT)
    look = jnp.where(
        nav.horizon < horizon - half_look, LOOK_DOWN, jnp.where(nav.horizon > horizon + half_look, LOOK_UP, other_side)
    )
    sight_view = _turn_toward(dyaw, jnp.deg2rad(t.turn_deg / 2), look)
    in_region = nav.geo <= sub
    end = nav.target_visible
    if t.expert_end == "sighted":  # within a turn of the bearing: either bracketing heading
        sighted = (jnp.abs(dyaw) <= jnp.deg2rad(t.turn_deg) + 1e-4) & (jnp.abs(nav.horizon - horizon) <= half_look)
        end = end & in_region & sighted
    return jnp.where(end, END, jnp.where(in_region, sight_view, turn)).astype(jnp.int32)
