"""A gymnasium adapter: one agent, numpy in and out, for RL libraries outside JAX.

    env = GymnasiumEnv(envs.make("pointnav", preset="smoke"))
    obs, info = env.reset(seed=0); obs, r, terminated, truncated, info = env.step(0)

`terminated` is an End call; `truncated` is running out of steps. `info` holds the
episode metrics (success, spl, ...) on the last step.
"""

from __future__ import annotations

import gymnasium as gym
import jax
import numpy as np
from gymnasium import spaces

from envs import catalog
from envs.tasks import NavEnv


class GymnasiumEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, env: NavEnv, render_mode: str | None = None):
        self.env = env
        self.render_mode = render_mode
        cam = env.cfg.camera
        obs = {"rgb": spaces.Box(0, 255, (cam.height, cam.width, 3), np.uint8)}
        if cam.depth:
            obs["depth"] = spaces.Box(0.0, cam.max_depth_m, (cam.height, cam.width, 1), np.float32)
        if env.is_pointnav:
            obs["goal"] = spaces.Box(
                np.array([0.0, -np.pi], np.float32),
                np.array([env.cfg.scene.size_m * 1.5, np.pi], np.float32),
                dtype=np.float32,
            )
        else:
            obs["goal"] = spaces.Discrete(catalog.NUM_CATEGORIES)
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Discrete(env.action_size)
        self._reset = jax.jit(env.reset)
        self._step = jax.jit(env.step)
        self._state = None

    def _obs(self):
        obs = {k: np.asarray(v) for k, v in self._state.obs.items()}
        if not self.env.is_pointnav:
            obs["goal"] = int(obs["goal"])
        return obs

    def reset(self, *, seed: int | None = None, options=None):
        super().reset(seed=seed)
        key = jax.random.PRNGKey(int(self.np_random.integers(0, 2**31 - 1)))
        self._state = self._reset(key)
        return self._obs(), {}

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        self._state = self._step(self._state, np.int32(action))
        done = bool(self._state.done)
        truncated = bool(self._state.info["truncation"])
        info = {k: float(v) for k, v in self._state.metrics.items()} if done else {}
        return self._obs(), float(self._state.reward), done and not truncated, truncated, info

    def render(self):
        return None if self._state is None else np.asarray(self._state.obs["rgb"])
