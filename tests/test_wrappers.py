"""Auto-reset, flip augmentation, batching, brax's wrappers and the gymnasium adapter."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.wrappers import training as brax_training
from gymnasium.utils.env_checker import check_env

import envs
from envs import gym_adapter, wrappers
from envs.tasks import END, MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT

BATCH = 4


@pytest.fixture(scope="module")
def batched(objectnav):
    env = wrappers.training_env(objectnav, objectnav.pool, flip=True, batch_size=BATCH)
    return env, jax.jit(env.reset), jax.jit(env.step)


def rollout(batched, key, steps=12, end_every=4):
    env, reset, step = batched
    state = reset(jax.random.PRNGKey(key))
    rng = np.random.default_rng(key)
    out = [state]
    for t in range(steps):
        a = rng.integers(0, 3, BATCH) if (t + 1) % end_every else np.full(BATCH, END)
        state = step(state, jnp.asarray(a, jnp.int32))
        out.append(state)
    return out


def test_auto_reset_draws_fresh_episodes(batched):
    states = rollout(batched, key=0, steps=16, end_every=2)
    ids = {int(s.pipeline_state.episode.episode_id[0]) for s in states}
    assert len(ids) > 2  # End every other step: several different episodes
    for prev, cur in zip(states[:-1], states[1:]):
        done = np.asarray(cur.done) > 0
        # after a done the new episode starts afresh: step counter 0, no path yet
        assert (np.asarray(cur.pipeline_state.t)[done] == 0).all()
        assert (np.asarray(cur.pipeline_state.path_len)[done] == 0).all()
        # the done step reports the finished episode's metrics
        assert (np.asarray(cur.metrics["episode_length"])[done] == np.asarray(prev.pipeline_state.t)[done] + 1).all()


def test_same_key_same_trajectory(batched):
    a, b = rollout(batched, key=3), rollout(batched, key=3)
    for x, y in zip(a, b):
        assert np.array_equal(np.asarray(x.obs["rgb"]), np.asarray(y.obs["rgb"]))
    c = rollout(batched, key=4)
    assert not np.array_equal(np.asarray(a[-1].obs["rgb"]), np.asarray(c[-1].obs["rgb"]))


def test_flip_mirrors_the_world(objectnav):
    inner = wrappers.PoolAutoReset(objectnav, objectnav.pool)
    flipped = wrappers.Flip(inner, pointnav=False)
    # jitted: op by op, each reset renders through hundreds of dispatched kernels
    flipped_reset, inner_reset = jax.jit(flipped.reset), jax.jit(inner.reset)
    for key in range(20):
        rng = jax.random.PRNGKey(key)
        f0 = flipped_reset(rng)
        if bool(f0.info["flip"]):
            break
    k_env = jax.random.split(rng, 3)[0]
    r0 = inner_reset(k_env)
    assert np.array_equal(np.asarray(f0.obs["rgb"]), np.asarray(r0.obs["rgb"])[:, ::-1])
    # RotateLeft in the mirrored world is RotateRight in the real one
    f1 = jax.jit(flipped.step)(f0, jnp.int32(ROTATE_LEFT))
    r1 = jax.jit(inner.step)(r0, jnp.int32(ROTATE_RIGHT))
    assert float(f1.pipeline_state.yaw) == pytest.approx(float(r1.pipeline_state.yaw))
    assert np.array_equal(np.asarray(f1.obs["rgb"]), np.asarray(r1.obs["rgb"])[:, ::-1])


def test_flip_negates_pointnav_phi():
    obs = {"rgb": jnp.zeros((2, 3, 3), jnp.uint8), "goal": jnp.array([2.0, 0.5])}
    out = wrappers.flip_obs(obs, jnp.array(True), pointnav=True)
    np.testing.assert_allclose(np.asarray(out["goal"]), [2.0, -0.5])


def test_brax_wrappers_compose(pointnav):
    env = brax_training.EpisodeWrapper(pointnav, episode_length=3, action_repeat=1)
    env = brax_training.VmapWrapper(env, batch_size=2)
    env = brax_training.AutoResetWrapper(env)
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    dones = []
    for _ in range(4):
        state = step(state, jnp.full((2,), MOVE_AHEAD, jnp.int32))
        dones.append(np.asarray(state.done).tolist())
    assert dones[2] == [1.0, 1.0] and dones[0] == [0.0, 0.0]
    size = pointnav.cfg.camera.height, pointnav.cfg.camera.width
    assert state.obs["rgb"].shape == (2, *size, 3)


@pytest.mark.parametrize("task", ["pointnav", "objectnav"])
def test_gymnasium_checker_passes(task, request):
    env = gym_adapter.GymnasiumEnv(request.getfixturevalue(task))
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(MOVE_AHEAD)
    obs, reward, terminated, truncated, info = env.step(END)
    assert terminated and not truncated and "spl" in info


@pytest.mark.parametrize(
    "task,expert",
    [("objectnav", "shortest"), ("objectnav", "search"), ("pointnav", "optimistic"), ("pointnav", "bug")],
)
def test_expert_labels_are_mirrored_with_the_view_and_win(objectnav, task, expert):
    """Executing the labels through the flipped, auto-reset batch wins every episode that
    ends (a label left unmirrored would turn the wrong way in a flipped episode), and each
    label is the expert's action on the real world's state (an expert with a memory, with
    the map the wrapper carries, restarted at each new episode), its turns swapped where
    the view is flipped."""
    from envs import experts

    base = objectnav if expert == "shortest" else envs.make(task, preset="smoke", expert=expert)
    env = wrappers.training_env(base, base.pool, flip=True, batch_size=BATCH, expert=True)
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    follow = jax.jit(jax.vmap(lambda nav, memory: experts.action(base, nav, memory)))
    start = jax.jit(jax.vmap(lambda nav: experts.start(base, nav)))
    state = reset(jax.random.PRNGKey(1))
    assert ("memory" in state.info) == (expert != "shortest")
    ended, flipped = [], []
    for _ in range(3 * base.cfg.task.max_steps):
        memory = state.info.get("memory")
        if memory is not None:  # a fresh map at every episode start: only the first view in it
            starts = np.asarray(state.pipeline_state.t) == 0
            for kept, fresh in zip(jax.tree.leaves(memory), jax.tree.leaves(start(state.pipeline_state))):
                np.testing.assert_array_equal(np.asarray(kept)[starts], np.asarray(fresh)[starts])
        label = np.asarray(state.info["expert"])
        real = np.asarray(follow(state.pipeline_state, memory))
        flip = np.asarray(state.info["flip"])
        swapped = np.select([real == ROTATE_LEFT, real == ROTATE_RIGHT], [ROTATE_RIGHT, ROTATE_LEFT], real)
        np.testing.assert_array_equal(label, np.where(flip, swapped, real))
        flipped.append(flip[real != label])
        state = step(state, jnp.asarray(label))
        done = np.asarray(state.done) > 0
        ended += list(np.asarray(state.metrics["success"])[done])
        if len(ended) >= 2 * BATCH:
            break
    assert len(ended) >= 2 * BATCH and all(s == 1.0 for s in ended)
    assert np.concatenate(flipped).size > 0  # some labels were mirrored
