"""A PointNav expert whose labels follow from the agent's surroundings within a step and a
few bits of memory: head for the goal; at a wall, follow it until the way to the goal is
open, nearer than where the wall was met (the family of "bug" algorithms).

The shortest-path follower (`envs.oracle`) and the optimistic planner (`envs.optimistic`)
turn at a wall toward a way round that rests on the whole map, or on everything seen
this episode; a student answers such labels with a coin. This expert decides from what
one frame holds (whether a step straight ahead, or one turn to either side, is open: the
camera's 79-degree field of view spans both) and what a recurrent core can carry: whether
it is following a wall, on which side, the goal distance where it met the wall, whether
its last action moved it, and (to leave the wall) whether a step along the goal's bearing
is open, which for a bearing outside the view it has seen on its way.

- Heading for the goal: turn toward the goal's bearing until it is within half a turn of
  the heading, then MoveAhead. If that step is blocked, follow the wall: turned away
  from it toward the side whose one-turn step is open (both or neither: the side the
  goal lies on), the wall on the other side.
- Following (wall on the side opposite `side`): after a step that moved, turn toward the
  wall if a step that way is open (round a corner, back to the wall); else MoveAhead if
  open; else turn away. Back to heading for the goal once the step along the goal's
  bearing is open and the goal is nearer than where the wall was met by at least a step
  (so no wall is met twice at the same distance), or once no wall has been in the way
  (ahead or one turn toward it) for `LOST_STEPS` steps.
- End within the success distance, like the follower.

Mirror-symmetric (no side preferred but the goal's), so the flip augmentation's labels
stay consistent. Pure and jittable, one agent; batch with vmap.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from envs import dynamics
from envs.tasks import END, MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT, NavEnv, NavState, goal_polar

# steps without a wall in the way (ahead, or one turn toward it) after which the wall is
# taken to be lost (rounded, or a post): back to heading for the goal, not circling on
LOST_STEPS = 6


@struct.dataclass
class BugState:
    following: jax.Array  # () bool: following a wall
    side: jax.Array  # () int32: +1 turned left from the wall (wall on the right), -1 the other way
    hit_rho: jax.Array  # () float32 metres: the goal distance where the wall was met
    prev_pos: jax.Array  # (2,) metres: where the agent stood at the last update
    moved: jax.Array  # () bool: the last action moved the agent
    since: jax.Array  # () int32: steps since a wall was last in the way (ahead or one turn toward it)


def _open(env: NavEnv, nav: NavState, turns: jax.Array) -> jax.Array:
    """(k,) bool: a MoveAhead after `turns` (k,) int turns (> 0 left) moves at least half a step."""
    t = env.cfg.task
    yaws = nav.yaw + turns * jnp.deg2rad(t.turn_deg)
    blocking = nav.episode.scene.blocking
    _, dist = jax.vmap(lambda y: dynamics.move_ahead(blocking, nav.pos, y, t.step_m, t, env.cfg.scene.cell_m))(yaws)
    return dist >= t.step_m / 2


def _turns_to(env: NavEnv, phi: jax.Array) -> jax.Array:
    """() int32: the whole turns (> 0 left) nearest the bearing phi (radians)."""
    return jnp.round(phi / jnp.deg2rad(env.cfg.task.turn_deg)).astype(jnp.int32)


def empty(nav: NavState) -> BugState:
    """Heading for the goal, nothing met yet."""
    return BugState(
        following=jnp.array(False),
        side=jnp.int32(1),
        hit_rho=jnp.float32(jnp.inf),
        prev_pos=nav.pos,
        moved=jnp.array(False),
        since=jnp.int32(0),
    )


def update(env: NavEnv, nav: NavState, memory: BugState) -> BugState:
    """The memory once the agent stands in `nav`: whether it moved, and the mode for this
    state (a wall met straight ahead starts following; an open way to the goal, nearer
    than the wall was, or a lost wall ends it)."""
    t = env.cfg.task
    moved = jnp.linalg.norm(nav.pos - memory.prev_pos) >= t.step_m / 2
    rho, phi = goal_polar(nav)
    left, ahead, right = _open(env, nav, jnp.array([1, 0, -1]))
    facing = jnp.abs(phi) <= jnp.deg2rad(t.turn_deg / 2)
    hit = ~memory.following & facing & ~ahead
    toward_goal = jnp.where(phi >= 0, 1, -1).astype(jnp.int32)
    side = jnp.where(left & ~right, 1, jnp.where(right & ~left, -1, toward_goal)).astype(jnp.int32)
    way = _open(env, nav, _turns_to(env, phi)[None])[0]
    to_wall = jnp.where(memory.side > 0, right, left)
    since = jnp.where(~to_wall | ~ahead, 0, memory.since + 1)
    lost = since > LOST_STEPS
    leave = memory.following & ((way & (rho <= memory.hit_rho - t.step_m)) | lost)
    return BugState(
        following=(memory.following | hit) & ~leave,
        side=jnp.where(hit, side, memory.side),
        hit_rho=jnp.where(hit, rho, memory.hit_rho),
        prev_pos=nav.pos,
        moved=moved,
        since=jnp.where(hit, 0, since).astype(jnp.int32),
    )


def _turn(direction: jax.Array) -> jax.Array:
    return jnp.where(direction > 0, ROTATE_LEFT, ROTATE_RIGHT)


def action(env: NavEnv, nav: NavState, memory: BugState, turning: jax.Array | int = 0) -> jax.Array:
    """The expert's action (int32) where `nav` stands, given its memory as `update` left it
    for `nav` (`turning` is not read: the side it follows a wall on is its commitment)."""
    t = env.cfg.task
    _, phi = goal_polar(nav)
    s = memory.side
    to_wall, ahead = _open(env, nav, jnp.stack([-s, jnp.int32(0)]))
    facing = jnp.abs(phi) <= jnp.deg2rad(t.turn_deg / 2)
    seek = jnp.where(facing, MOVE_AHEAD, _turn(phi))
    follow = jnp.where(memory.moved & to_wall, _turn(-s), jnp.where(ahead, MOVE_AHEAD, _turn(s)))
    step = jnp.where(memory.following, follow, seek)
    return jnp.where(nav.geo <= t.pointnav_success_m, END, step).astype(jnp.int32)
