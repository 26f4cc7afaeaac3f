"""The experts by name (`TaskConfig.expert`), behind one interface over what each
remembers of its episode: "shortest", the shortest-path follower (`envs.oracle`: no
memory, None); "optimistic", PointNav's planner on the map as seen (`envs.optimistic`:
a `PlanState`, the map of swept cells and the plan on it); "bug", PointNav's wall
follower (`envs.bug`: a `BugState`, its mode and the wall's side); "search", ObjectNav's searching expert
(`envs.search`: a `SearchState`). A new episode's memory is `update(empty(...))`: the
first view is seen. Pure and jittable, one agent; batch with vmap.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from envs import bug, optimistic, oracle, search
from envs.tasks import ROTATE_LEFT, ROTATE_RIGHT, NavEnv, NavState

_MODULES = {"bug": bug, "optimistic": optimistic, "search": search}


def empty(env: NavEnv, nav: NavState):
    """The memory of an episode before its first view (None for the follower)."""
    name = env.cfg.task.expert
    return _MODULES[name].empty(nav) if name in _MODULES else None


def update(env: NavEnv, nav: NavState, memory):
    """The memory once the agent stands in `nav` (its view added)."""
    name = env.cfg.task.expert
    return _MODULES[name].update(env, nav, memory) if name in _MODULES else None


def start(env: NavEnv, nav: NavState):
    """The memory at an episode's first state."""
    return update(env, nav, empty(env, nav))


def action(env: NavEnv, nav: NavState, memory, turning: jax.Array | int = 0) -> jax.Array:
    """The expert's action (int32) in `nav` (`turning`: see `envs.oracle.toward`)."""
    name = env.cfg.task.expert
    return _MODULES[name].action(env, nav, memory, turning) if name in _MODULES else oracle.action(env, nav, turning)


def turning(action: jax.Array) -> jax.Array:
    """The turn an action puts under way (int32: +1 left, -1 right, 0 none): what the
    experts' `turning` argument takes from the agent's last action."""
    return jnp.where(action == ROTATE_LEFT, 1, jnp.where(action == ROTATE_RIGHT, -1, 0)).astype(jnp.int32)
