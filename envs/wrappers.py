"""Wrappers over `NavEnv`: pool auto-reset, the expert's label, left-right flip
augmentation, batching.

The training stack is `Batch(Flip(PoolAutoReset(NavEnv, pool)))`, built by
`training_env`; imitation adds `Expert` above the auto-reset, evaluation under a
corruption adds `Corrupt` inside the batching. The pool is an argument, not a constant: build the stack inside the
jitted function that receives the pool, and a refreshed pool of the same shape runs
without recompiling:

    @jax.jit
    def rollout(pool, state, actions):
        env = training_env(base, pool, batch_size=None)
        ...
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from envs import corruptions, experts
from envs.brax_api import State, VmapWrapper, Wrapper
from envs.episodes import Episode, pool_size, take
from envs.tasks import ROTATE_LEFT, ROTATE_RIGHT, NavEnv

Batch = VmapWrapper  # brax's: reset(key) splits into batch_size agents, step vmaps


def _where(cond, a, b):
    return jax.tree.map(lambda x, y: jnp.where(cond, x, y), a, b)


class PoolAutoReset(Wrapper):
    """A finished episode is replaced by a fresh one drawn uniformly from `pool`.

    Unlike brax's AutoResetWrapper (which replays the first episode), every reset is a
    new draw. The state at a `done` step carries the finished episode's reward, done
    flag and metrics, and the new episode's first observation (brax's convention).
    Wraps a `NavEnv` directly: it renders once per step, after the swap.
    """

    def __init__(self, env: NavEnv, pool: Episode):
        if not isinstance(env, NavEnv):
            raise TypeError("PoolAutoReset wraps a NavEnv directly")
        super().__init__(env)
        self.pool = pool

    def _draw(self, key) -> Episode:
        return take(self.pool, jax.random.randint(key, (), 0, pool_size(self.pool)))

    def reset(self, rng: jax.Array) -> State:
        k_ep, k_reset, k_next = jax.random.split(rng, 3)
        state = self.env.reset_to(self._draw(k_ep), k_reset)
        state.info["reset_key"] = k_next
        return state

    def step(self, state: State, action: jax.Array) -> State:
        nav, reward, done, metrics, trunc = self.env.transition(state.pipeline_state, action)
        key, k_ep, k_nav = jax.random.split(state.info["reset_key"], 3)
        fresh = self.env.initial(self._draw(k_ep), k_nav)
        nav = _where(done > 0, fresh, nav)
        obs, nav = self.env.observe(nav)
        info = {**state.info, "truncation": trunc, "reset_key": key}
        return state.replace(pipeline_state=nav, obs=obs, reward=reward, done=done, metrics=metrics, info=info)


class Expert(Wrapper):
    """Labels every state with the expert's action for it, in `state.info["expert"]`
    (int32): what the task's expert (`task.expert`, `envs.experts`) would do where the
    agent now stands; an expert's memory of this episode (the map of what the agent has
    seen) rides in `state.info["memory"]`. A label for imitation, never an input to the
    policy. Wraps a `PoolAutoReset` (or a `NavEnv`), so a new episode's first state is
    labelled too."""

    def __init__(self, env):
        super().__init__(env)
        self.nav_env = env.env if isinstance(env, PoolAutoReset) else env
        if not isinstance(self.nav_env, NavEnv):
            raise TypeError("Expert wraps a NavEnv or a PoolAutoReset over one")
        if self.nav_env.cfg.task.expert == "search" and isinstance(env, PoolAutoReset) and env.pool.rooms is None:
            raise ValueError(
                "the searching expert needs the episodes' room fields: build the pool "
                "under a config with expert='search'"
            )

    def _label(self, state: State, memory, turning: jax.Array) -> State:
        state.info["expert"] = experts.action(self.nav_env, state.pipeline_state, memory, turning)
        if memory is not None:
            state.info["memory"] = memory
        return state

    def reset(self, rng: jax.Array) -> State:
        state = self.env.reset(rng)
        return self._label(state, experts.start(self.nav_env, state.pipeline_state), jnp.int32(0))

    def step(self, state: State, action: jax.Array) -> State:
        new = self.env.step(state, action)
        # the turn the agent has under way (+1 left, -1 right), none at an episode's start
        turning = jnp.where(new.done > 0, 0, experts.turning(action))
        nav = new.pipeline_state
        memory = None
        if "memory" in state.info:  # a new episode (after an auto-reset) starts with an empty map
            memory = _where(new.done > 0, experts.empty(self.nav_env, nav), state.info["memory"])
            memory = experts.update(self.nav_env, nav, memory)
        return self._label(new, memory, turning)


def _swap_turns(action: jax.Array) -> jax.Array:
    return jnp.where(action == ROTATE_LEFT, ROTATE_RIGHT, jnp.where(action == ROTATE_RIGHT, ROTATE_LEFT, action))


def flip_obs(obs: dict, flip: jax.Array, pointnav: bool) -> dict:
    """Mirrors an observation left-right when `flip` (image columns, and phi's sign)."""
    out = dict(obs)
    for name in ("rgb", "depth"):
        if name in obs:
            # a column gather, not where(flip, x[:, ::-1], x): XLA's CPU fusion would
            # evaluate the whole fused renderer for both branches (measured 7x slower)
            w = obs[name].shape[1]
            cols = jnp.where(flip, jnp.arange(w)[::-1], jnp.arange(w))
            out[name] = jnp.take(obs[name], cols, axis=1)
    if pointnav:
        out["goal"] = obs["goal"] * jnp.where(flip, jnp.array([1.0, -1.0]), 1.0)
    return out


class Flip(Wrapper):
    """Mirror-world augmentation: per episode, with probability 1/2, the agent sees the
    world flipped left-right, so RotateLeft and RotateRight swap and phi changes sign.
    A new coin is tossed at every episode start (including auto-resets). An expert's
    label (`info["expert"]`) is mirrored with the view."""

    def __init__(self, env, pointnav: bool):
        super().__init__(env)
        self.pointnav = pointnav

    def reset(self, rng: jax.Array) -> State:
        k_env, k_flip, k_next = jax.random.split(rng, 3)
        state = self.env.reset(k_env)
        flip = jax.random.bernoulli(k_flip)
        state.info.update(flip=flip, flip_key=k_next)
        return self._mirror(state, flip)

    def step(self, state: State, action: jax.Array) -> State:
        flip = state.info["flip"]
        state = self.env.step(state, jnp.where(flip, _swap_turns(action), action))
        key, k_flip = jax.random.split(state.info["flip_key"])
        flip = jnp.where(state.done > 0, jax.random.bernoulli(k_flip), flip)
        state.info.update(flip=flip, flip_key=key)
        return self._mirror(state, flip)

    def _mirror(self, state: State, flip: jax.Array) -> State:
        if "expert" in state.info:
            state.info["expert"] = jnp.where(flip, _swap_turns(state.info["expert"]), state.info["expert"])
        return state.replace(obs=flip_obs(state.obs, flip, self.pointnav))


def _scene_id(state: State) -> jax.Array:
    nav = state.pipeline_state
    episode = getattr(nav, "episode", None)
    return episode.scene.scene_id if episode is not None else state.info.get("scene_id", jnp.int32(0))


class Corrupt(Wrapper):
    """Applies one image corruption to obs["rgb"] (never to depth), with a fresh key for
    every frame; the camera crack is seeded by the current episode's scene id. Wrap
    outside any auto-reset, so a new episode's first frame gets its scene's crack."""

    def __init__(self, env, name: str, severity: int = 5):
        corruptions.check(name, severity)
        super().__init__(env)
        self.name, self.severity = name, severity

    def _apply(self, state: State, key: jax.Array) -> State:
        rgb = corruptions.corrupt(self.name, key, state.obs["rgb"], self.severity, _scene_id(state))
        return state.replace(obs={**state.obs, "rgb": rgb})

    def reset(self, rng: jax.Array) -> State:
        k_env, k_frame, k_next = jax.random.split(rng, 3)
        state = self.env.reset(k_env)
        state.info["corrupt_key"] = k_next
        return self._apply(state, k_frame)

    def step(self, state: State, action: jax.Array) -> State:
        state = self.env.step(state, action)
        key, k_frame = jax.random.split(state.info["corrupt_key"])
        state.info["corrupt_key"] = key
        return self._apply(state, k_frame)


def training_env(
    base: NavEnv,
    pool: Episode,
    flip: bool = True,
    batch_size: int | None = None,
    corruption: str | None = None,
    severity: int = 5,
    expert: bool = False,
):
    """The stack PPO trains (and evaluation runs) on: pool auto-reset, optional expert
    labels, optional corruption, optional flip, batched. For `lower_fov`, build `base`
    with `corruptions.env_overrides("lower_fov")` instead."""
    env = PoolAutoReset(base, pool)
    if expert:
        env = Expert(env)
    if corruption is not None:
        env = Corrupt(env, corruption, severity)
    if flip:
        env = Flip(env, base.is_pointnav)
    return Batch(env, batch_size=batch_size)
