"""A shortest-path follower: the privileged expert that reads the geodesic field.

Among the 12 headings reachable by 30-degree turns it picks the one whose MoveAhead
lowers the geodesic distance most (the move checked for collisions like a real one),
turns toward it, and moves; at the goal it calls End (ObjectNav: once the target is in
success view; until then it turns in place). Pure and jittable: a reference for
solvability of episodes, for pictures, and a scripted policy for tests.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from envs import dynamics, geodesic
from envs.tasks import END, MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT, NavEnv, NavState


def action(env: NavEnv, nav: NavState) -> jax.Array:
    t, cell = env.cfg.task, env.cfg.scene.cell_m
    sub = cell / t.geodesic_subdiv
    turns = round(360 / t.turn_deg)
    k = jnp.arange(turns)
    yaws = nav.yaw + k * jnp.deg2rad(t.turn_deg)
    blocking = nav.episode.scene.blocking
    moved = jax.vmap(lambda y: dynamics.move_ahead(blocking, nav.pos, y, t.step_m, t, cell)[0])(yaws)
    geo = jax.vmap(lambda p: geodesic.distance_at(nav.episode.geo, p, sub))(moved)
    best = jnp.argmin(geo)
    # fewest turns to the best heading: k left turns, or turns - k right turns
    turn = jnp.where(best == 0, MOVE_AHEAD, jnp.where(best <= turns // 2, ROTATE_LEFT, ROTATE_RIGHT))
    if env.is_pointnav:
        at_goal = nav.geo <= t.pointnav_success_m
        return jnp.where(at_goal, END, turn).astype(jnp.int32)
    in_region = nav.geo <= sub
    return jnp.where(nav.target_visible, END,
                     jnp.where(in_region, ROTATE_LEFT, turn)).astype(jnp.int32)
