"""The experts by name (`TaskConfig.expert`), behind one interface over what each
remembers of its episode: "shortest", the shortest-path follower (`envs.oracle`: no
memory, None); "optimistic", PointNav's planner on the map as seen (`envs.optimistic`:
a `PlanState`, the map of swept cells and the plan on it); "bug", PointNav's wall
follower (`envs.bug`: a `BugState`, its mode and the wall's side); "search", ObjectNav's searching expert
(`envs.search`: a `SearchState`). A new episode's memory is `update(empty(...))`: the
first view is seen. Pure and jittable, one agent; batch with vmap. `solve` plays a
pool's episodes with its task's expert.

The registry imports the experts; none imports it back (they build on `envs.oracle`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from envs import bug, optimistic, oracle, search
from envs.episodes import pool_size, take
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


def solve(env: NavEnv, batch: int = 256, key: jax.Array | None = None) -> dict:
    """Plays every episode of env.pool with the task's expert (`task.expert`) for the
    config's `max_steps`:
    {metric: (E,) numpy} of each finished episode (see `envs.tasks.METRICS`), episodes
    run `batch` at a time (one compile for all batches)."""
    key = jax.random.PRNGKey(0) if key is None else key
    run = _solver(env)
    size = pool_size(env.pool)
    out = []
    for first in range(0, size, batch):
        index = jnp.minimum(jnp.arange(first, first + batch), size - 1)  # the last batch padded
        metrics = run(take(env.pool, index), jax.random.split(jax.random.fold_in(key, first), batch))
        out.append(jax.tree.map(lambda x: np.asarray(x)[: min(batch, size - first)], metrics))
    return {m: np.concatenate([o[m] for o in out]) for m in out[0]}


def _solver(env: NavEnv):
    def one(episode, key):
        state = env.reset_to(episode, key)
        memory = start(env, state.pipeline_state)

        def cond(carry):
            return ~carry[3]  # under vmap: until every episode of the batch has ended

        def body(carry):
            state, memory, final, _ = carry
            state = env.step(state, action(env, state.pipeline_state, memory))
            memory = update(env, state.pipeline_state, memory)
            final = jax.tree.map(lambda f, m: jnp.where(state.done > 0, m, f), final, state.metrics)
            return state, memory, final, state.done > 0

        first = (state, memory, state.metrics, jnp.array(False))
        _, _, final, _ = jax.lax.while_loop(cond, body, first)
        return final  # every episode ends: End or the config's max_steps

    return jax.jit(jax.vmap(one))
