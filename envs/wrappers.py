"""Wrappers over `NavEnv`: pool auto-reset, left-right flip augmentation, batching.

The training stack is `Batch(Flip(PoolAutoReset(NavEnv, pool)))`, built by
`training_env`. The pool is an argument, not a constant: build the stack inside the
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
from brax.envs.base import State, Wrapper
from brax.envs.wrappers.training import VmapWrapper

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
        return state.replace(pipeline_state=nav, obs=obs, reward=reward, done=done,
                             metrics=metrics, info=info)


def flip_obs(obs: dict, flip: jax.Array, pointnav: bool) -> dict:
    """Mirrors an observation left-right when `flip` (image columns, and phi's sign)."""
    out = dict(obs)
    for name in ("rgb", "depth"):
        if name in obs:
            out[name] = jnp.where(flip, obs[name][:, ::-1], obs[name])
    if pointnav:
        out["goal"] = obs["goal"] * jnp.where(flip, jnp.array([1.0, -1.0]), 1.0)
    return out


class Flip(Wrapper):
    """Mirror-world augmentation: per episode, with probability 1/2, the agent sees the
    world flipped left-right, so RotateLeft and RotateRight swap and phi changes sign.
    A new coin is tossed at every episode start (including auto-resets)."""

    def __init__(self, env, pointnav: bool):
        super().__init__(env)
        self.pointnav = pointnav

    def reset(self, rng: jax.Array) -> State:
        k_env, k_flip, k_next = jax.random.split(rng, 3)
        state = self.env.reset(k_env)
        flip = jax.random.bernoulli(k_flip)
        state.info.update(flip=flip, flip_key=k_next)
        return state.replace(obs=flip_obs(state.obs, flip, self.pointnav))

    def step(self, state: State, action: jax.Array) -> State:
        flip = state.info["flip"]
        swapped = jnp.where(action == ROTATE_LEFT, ROTATE_RIGHT,
                            jnp.where(action == ROTATE_RIGHT, ROTATE_LEFT, action))
        state = self.env.step(state, jnp.where(flip, swapped, action))
        key, k_flip = jax.random.split(state.info["flip_key"])
        flip = jnp.where(state.done > 0, jax.random.bernoulli(k_flip), flip)
        state.info.update(flip=flip, flip_key=key)
        return state.replace(obs=flip_obs(state.obs, flip, self.pointnav))


def training_env(base: NavEnv, pool: Episode, flip: bool = True,
                 batch_size: int | None = None):
    """The stack PPO trains on: pool auto-reset, optional flip, batched."""
    env = PoolAutoReset(base, pool)
    if flip:
        env = Flip(env, base.is_pointnav)
    return Batch(env, batch_size=batch_size)
