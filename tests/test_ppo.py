"""PPO: GAE against numpy, the two done flags, re-running the carry, vmapping over the SPN's
leak and threshold, and learning a tiny task."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from spikenav_jax import agents, config, sse
from spikenav_jax.training import loop, ppo, recipes

ROOM = """yaw: 0
#######
#.....#
#.S...#
#.....#
#...G.#
#######
"""


def np_gae(rewards, values, dones, last_value, gamma, lam):
    """The textbook backward recursion, one agent at a time."""
    L, B = rewards.shape
    adv = np.zeros((L, B))
    for b in range(B):
        running = 0.0
        for t in reversed(range(L)):
            next_v = last_value[b] if t == L - 1 else values[t + 1, b]
            keep = 1.0 - dones[t, b]
            delta = rewards[t, b] + gamma * next_v * keep - values[t, b]
            running = delta + gamma * lam * keep * running
            adv[t, b] = running
    return adv


def test_adam_eps_is_pytorchs_default():
    # AllenAct's pipelines use torch.optim.Adam(lr=lr): eps 1e-8, in every preset
    assert all(p.adam_eps == 1e-8 for p in ppo.PRESETS.values())


def test_gae_matches_numpy_and_cuts_at_done():
    rng = np.random.default_rng(0)
    rewards = rng.normal(size=(9, 3))
    values = rng.normal(size=(9, 3))
    dones = np.zeros((9, 3))
    dones[3, 0] = dones[8, 1] = dones[0, 2] = dones[5, 2] = 1
    last = rng.normal(size=3)
    adv, target = ppo.gae(
        jnp.asarray(rewards), jnp.asarray(values), jnp.asarray(dones, bool), jnp.asarray(last), 0.99, 0.95
    )
    want = np_gae(rewards, values, dones, last, 0.99, 0.95)
    np.testing.assert_allclose(np.asarray(adv), want, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(target), want + values, rtol=1e-5, atol=1e-5)
    # done at t = 3: the advantage there sees its own reward only, nothing from t >= 4
    np.testing.assert_allclose(float(adv[3, 0]), rewards[3, 0] - values[3, 0], rtol=1e-5)


def test_hand_built_trajectory_done_cuts_gae_first_resets_carry():
    """An episode ends at t = 1 (done[1]); the next starts at t = 2 (first[2]). GAE must
    cut between 1 and 2, and the carry must be zeroed before step 2, not before 1 or 3."""
    rewards = np.array([[0.0], [10.0], [0.0], [1.0]])
    values = np.array([[1.0], [2.0], [3.0], [4.0]])
    done = np.array([[0], [1], [0], [0]], bool)
    first = np.array([[1], [0], [1], [0]], bool)
    assert (first[1:] == done[:-1]).all()  # the same event, one step apart
    adv, _ = ppo.gae(jnp.asarray(rewards), jnp.asarray(values), jnp.asarray(done), jnp.asarray([5.0]), 1.0, 1.0)
    np.testing.assert_allclose(np.asarray(adv)[:, 0], [10 - 1.0, 10 - 2.0, 1 + 5 - 3.0, 1 + 5 - 4.0])

    cfg = config.resolve("spikingnav", "pointnav", "smoke")
    params, _ = agents.split_frozen(agents.init_params(cfg, jax.random.PRNGKey(0)))
    agent = agents.make_agent(cfg)
    r = jax.random.normal(jax.random.PRNGKey(1), (4, 1, cfg.d_in)) * 3
    carry0 = jnp.full((1, cfg.hidden), 0.7)
    spn = agents.spn_constants(cfg)

    def states(reset):
        out, u = [], carry0
        for t in range(4):
            u, _ = agent.apply({"params": params}, u, r[t], jnp.asarray(reset[t]), *spn, method=agent._core_step)
            out.append(np.asarray(u))
        return out

    got = states(first)
    fresh = agent.apply(
        {"params": params}, jnp.zeros_like(carry0), r[2], jnp.asarray([False]), *spn, method=agent._core_step
    )[0]
    np.testing.assert_allclose(got[2], np.asarray(fresh))  # step 2 starts from zeros
    assert not np.allclose(states(done)[2], got[2])  # using done as the reset flag is wrong


@pytest.fixture(scope="module")
def smoke():
    """The smoke SpikingNav PPO on PointNav (compiled once for this module)."""
    a_cfg = config.resolve("spikingnav", "pointnav", "smoke")
    size = a_cfg.backbone.input_size
    e_cfg = envs.resolve("pointnav", "smoke", width=size, height=size, depth=False)
    algo = ppo.PPO(e_cfg, a_cfg, ppo.resolve("smoke", "pointnav", recipe="ppo"))
    _, frozen = agents.split_frozen(agents.init_params(a_cfg, jax.random.PRNGKey(0)))
    pool = envs.episodes.train_pool(e_cfg)
    return algo, pool, frozen


def test_epochs_rerun_the_carry_from_the_rollouts_start(smoke):
    """Before any update, the unrolled loss sees exactly the rollout's own log-probs:
    the carry re-run from the rollout's first carry with the `first` resets reproduces
    every step (several episodes end inside this rollout)."""
    algo, pool, frozen = smoke
    state = jax.jit(algo.init)(jax.random.PRNGKey(3), pool, frozen)
    state, _ = algo.chunk(state, pool, frozen, 1)  # a carry that is not zeros
    _, traj, carry0, _ = jax.jit(algo.rollout)(state, pool, frozen)
    assert traj.done.any() and traj.first[1:].any()
    agent = algo.agent
    _, (logits, _) = agent.apply(
        {"params": state.params},
        carry0,
        algo.unstore(traj.feats, 1),
        traj.goal,
        traj.first,
        state.leak,
        state.threshold,
        method=agent.unroll,
    )
    logp = jnp.take_along_axis(jax.nn.log_softmax(logits), traj.action[..., None], -1)[..., 0]
    np.testing.assert_allclose(np.asarray(logp), np.asarray(traj.logp), atol=1e-5)
    _, (wrong, _) = agent.apply(
        {"params": state.params},
        carry0,
        algo.unstore(traj.feats, 1),
        traj.goal,
        traj.done,
        state.leak,
        state.threshold,
        method=agent.unroll,
    )
    assert not np.allclose(np.asarray(wrong), np.asarray(logits), atol=1e-5)


def test_training_vmaps_over_leak_and_threshold(smoke):
    algo, pool, frozen = smoke
    leaks, thresholds = jnp.array([0.3, 0.8]), jnp.array([0.5, 1.5])
    keys = jnp.stack([jax.random.PRNGKey(5)] * 2)
    init = jax.vmap(algo.init, in_axes=(0, None, None, 0, 0))
    states = jax.jit(init)(keys, pool, frozen, leaks, thresholds)
    step = jax.jit(jax.vmap(algo.update, in_axes=(0, None, None)))
    states, logs = step(states, pool, frozen)
    single, single_logs = jax.jit(algo.update)(jax.jit(algo.init)(keys[1], pool, frozen, 0.8, 1.5), pool, frozen)
    pick = lambda tree: jax.tree.map(lambda x: x[1], tree)
    for a, b in zip(jax.tree.leaves(pick(states.params)), jax.tree.leaves(single.params)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-6)
    assert float(logs["spike_rate"][0]) != float(logs["spike_rate"][1])


def train_in_room(tmp_path, updates: int, **overrides) -> dict:
    """The blind agent (goal sensor + GRU, hidden 32) trained in the open room: 16 agents
    x 32 steps an update; the stacked per-update logs (numpy)."""
    a_cfg = config.resolve("blind", "pointnav", "smoke", hidden=32)
    e_cfg, pool = room_pool(tmp_path)
    p_cfg = dataclasses.replace(
        ppo.resolve("smoke", "pointnav"),
        num_envs=16,
        rollout=32,
        epochs=4,
        minibatches=2,
        total_steps=16 * 32 * updates,
        chunk=25,
        **overrides,
    )
    algo = ppo.PPO(e_cfg, a_cfg, p_cfg)
    state = jax.jit(algo.init)(jax.random.PRNGKey(0), pool, {})
    logs = []
    for first, n in loop.schedule(p_cfg.num_updates, p_cfg.chunk, (p_cfg.imitation_updates,)):
        state, chunk_logs = algo.chunk(state, pool, {}, n, p_cfg.epochs_at(first))
        logs.append(chunk_logs)
    return jax.tree.map(lambda *xs: np.concatenate(xs), *logs)


def test_ppo_learns_a_one_room_pointnav(tmp_path):
    """The blind agent in one open room: PPO's own machinery must take it from the random
    agent's SR to nearly always reaching and calling End at the goal."""
    logs = train_in_room(tmp_path, 200, recipe="ppo", lr=1e-3)
    sr = lambda sl: float(logs["success_sum"][sl].sum() / max(logs["episodes"][sl].sum(), 1))
    assert sr(slice(0, 3)) < 0.4  # (sampled actions, the training episodes' SR)
    assert sr(slice(-10, None)) > 0.85


def test_recipe_schedule_worked_by_hand():
    """10 updates, forcing over the first 2, imitation alone over the first 5, weight 2."""
    cfg = dataclasses.replace(
        ppo.resolve("smoke", "pointnav"),
        total_steps=10 * 32,
        recipe="dagger",
        forcing_frac=0.2,
        imitation_frac=0.5,
        imitation_coef=2.0,
    )
    assert cfg.num_updates == 10
    got = [{k: float(v) for k, v in ppo.recipe_schedule(cfg, u).items()} for u in range(10)]
    want = [
        (1.0, 0, 2),
        (0.5, 0, 2),
        (0, 0, 2),
        (0, 0, 2),
        (0, 0, 2),
        (0, 1, 2),
        (0, 1, 1.6),
        (0, 1, 1.2),
        (0, 1, 0.8),
        (0, 1, 0.4),
    ]
    for g, (forcing, rl, imitation) in zip(got, want):
        assert (g["forcing"], g["ppo"]) == pytest.approx((forcing, rl)) and g["imitation"] == pytest.approx(imitation)
    assert all((g["actor_step"], g["critic_step"]) == (1.0, 1.0) for g in got)
    plain = ppo.recipe_schedule(dataclasses.replace(cfg, recipe="ppo"), 0)
    assert {k: float(v) for k, v in plain.items()} == {
        "forcing": 0.0,
        "ppo": 1.0,
        "imitation": 0.0,
        "actor_step": 1.0,
        "critic_step": 1.0,
    }
    # forcing held at 1 up to update 1, then annealed to 0 at update 3
    held = dataclasses.replace(cfg, forcing_hold=0.1, forcing_frac=0.3)
    assert [float(ppo.recipe_schedule(held, u)["forcing"]) for u in range(4)] == pytest.approx([1, 1, 0.5, 0])


def test_bc_ppo_schedule_worked_by_hand():
    """20 updates: the expert drives the first 10 (imitation alone), then RL: the critic
    alone for ceil(0.1 * 10) = 1 update, the actor warmed up over the next 2 while the
    critic's step decays from 1 to 0.2 over those 3, both at 0.2 from update 13 on."""
    cfg = dataclasses.replace(
        ppo.resolve("smoke", "pointnav"),
        total_steps=20 * 32,
        recipe="bc_ppo",
        imitation_frac=0.5,
        critic_frac=0.1,
        actor_warmup_frac=0.2,
        rl_lr_scale=0.2,
    )
    assert ppo.handover_updates(cfg) == (11, 13)
    got = [{k: float(v) for k, v in ppo.recipe_schedule(cfg, u).items()} for u in range(20)]
    for g in got[:10]:
        assert g == pytest.approx({"forcing": 1, "ppo": 0, "imitation": 1, "actor_step": 1, "critic_step": 1})
    actor = [g["actor_step"] for g in got[10:14]]
    critic = [g["critic_step"] for g in got[10:14]]
    assert actor == pytest.approx([0, 0, 0.1, 0.2]) and critic == pytest.approx([1, 1 - 0.8 / 3, 1 - 1.6 / 3, 0.2])
    for g in got[10:]:
        assert (g["forcing"], g["ppo"], g["imitation"]) == (0, 1, 0)
    assert all(g["actor_step"] == pytest.approx(0.2) == g["critic_step"] for g in got[13:])


def test_step_scales_split_the_critic_head_from_the_rest():
    params = {"heads": {"critic": {"kernel": jnp.ones(2)}, "actor": {"kernel": jnp.ones(2)}}, "core": jnp.ones(3)}
    scaled = recipes.step_scales(params, {"actor_step": 0.0, "critic_step": 0.5})
    assert scaled["heads"]["critic"]["kernel"].tolist() == [0.5, 0.5]
    assert scaled["heads"]["actor"]["kernel"].tolist() == [0, 0] and scaled["core"].tolist() == [0, 0, 0]
    zeroed = recipes.zero_critic(params)
    assert zeroed["heads"]["critic"]["kernel"].tolist() == [0, 0] and zeroed["core"].tolist() == [1, 1, 1]


def test_only_bc_ppo_departs_from_ppo_at_an_updates_start_and_in_its_steps():
    """The recipes' pieces beside the loss mix: bc_ppo's critic restarts at the hand-over
    update alone (before and after it the params pass as they are) and its steps are
    scaled per part; every other recipe starts from its params and steps as Adam says."""
    cfg = ppo.resolve("smoke", "pointnav", recipe="bc_ppo")
    params = {"heads": {"critic": {"kernel": jnp.ones(2)}}, "core": jnp.ones(3)}
    at = lambda recipe, u: recipes.PARTS[recipe].start(cfg, params, jnp.int32(u))
    h = cfg.imitation_updates
    assert (
        at("bc_ppo", h)["heads"]["critic"]["kernel"].tolist() == [0, 0] and at("bc_ppo", h)["core"].tolist() == [1] * 3
    )
    for u in (h - 1, h + 1):
        assert at("bc_ppo", u)["heads"]["critic"]["kernel"].tolist() == [1, 1]
    weights = {"actor_step": 0.0, "critic_step": 0.5}
    assert recipes.PARTS["bc_ppo"].scale(params, weights)["core"].tolist() == [0] * 3
    for recipe in ("ppo", "dagger", "advisor"):
        assert at(recipe, h) is params and recipes.PARTS[recipe].scale(params, weights) is params
    assert set(recipes.PARTS) == set(ppo.RECIPES)


@pytest.mark.parametrize(
    "bad, match",
    [
        (dict(recipe="bc"), "recipe"),
        (dict(forcing_frac=0.6, imitation_frac=0.5), "forcing_frac"),
        (dict(imitation_coef=-1.0), "imitation_coef"),
        (dict(expert="search"), "expert must be one of .*optimistic.* for pointnav"),
        (dict(expert="oracle"), "expert"),
    ],
)
def test_bad_recipe_options_are_refused(bad, match):
    with pytest.raises(envs.ConfigError, match=match):
        ppo.resolve("smoke", "pointnav", **bad)


def test_the_teacher_is_the_envs_expert():
    """The recipe's `expert` reaches the env the labels come from (and its pools, which
    then carry the searching expert's room fields); PPO alone leaves the env as it is."""
    a_cfg = config.resolve("blind", "objectnav", "smoke")
    e_cfg = envs.resolve("objectnav", "smoke", width=8, height=8, depth=False)
    algo = ppo.PPO(e_cfg, a_cfg, ppo.resolve("smoke", "objectnav", expert="search"))
    assert algo.env_cfg.task.expert == algo.base.cfg.task.expert == "search"
    assert envs.episodes.room_slots(algo.env_cfg) == e_cfg.scene.max_rooms
    plain = ppo.PPO(e_cfg, a_cfg, ppo.resolve("smoke", "objectnav", recipe="ppo", expert="search"))
    assert plain.env_cfg == e_cfg and envs.episodes.room_slots(plain.env_cfg) == 0


def room_pool(tmp_path, max_steps=40):
    (tmp_path / "room.txt").write_text(ROOM)
    e_cfg = envs.resolve("pointnav", "smoke", width=8, height=8, depth=False, max_steps=max_steps)
    return e_cfg, envs.stack(envs.mapfile.episodes(envs.mapfile.load(str(tmp_path / "room.txt"), e_cfg), e_cfg))


def room_learner(tmp_path, recipe: str, **fields):
    """A 16-unit blind PointNav agent in the drawn room, 8 agents x 16 steps an update, the
    PPO preset's other fields replaced by `fields`: (algo, its initial state, the room's
    pool, the PPO config)."""
    a_cfg = config.resolve("blind", "pointnav", "smoke", hidden=16)
    e_cfg, pool = room_pool(tmp_path)
    p_cfg = dataclasses.replace(ppo.resolve("smoke", "pointnav", recipe=recipe), num_envs=8, rollout=16, **fields)
    algo = ppo.PPO(e_cfg, a_cfg, p_cfg)
    return algo, jax.jit(algo.init)(jax.random.PRNGKey(0), pool, {}), pool, p_cfg


def test_teacher_forcing_at_one_executes_the_experts_actions(tmp_path):
    """At p = 1 every executed action is the expert's label (and the logged log-prob is the
    policy's own for it); at p = 0 (imitation alone, after the forcing) the policy acts."""
    algo, state, pool, _ = room_learner(
        tmp_path, "dagger", total_steps=8 * 16 * 4, forcing_frac=0.25, imitation_frac=1.0
    )
    rollout = jax.jit(algo.rollout)
    _, traj, _, _ = rollout(state, pool, {})
    assert traj.done.any()  # the expert ends episodes (End at the goal) inside the rollout
    np.testing.assert_array_equal(np.asarray(traj.action), np.asarray(traj.expert))
    assert float(traj.success.sum()) == float(traj.done.sum())  # and wins every one
    # the auxiliary head's label: End would succeed, true wherever the expert calls End
    # (it ends exactly when success holds), and not before the goal is near
    ends = np.asarray(traj.expert) == 3
    reached = np.asarray(traj.reached)
    assert ends.any() and reached[ends].all() and not reached.all()
    _, traj, _, _ = rollout(state.replace(update=jnp.int32(1)), pool, {})  # p = 0
    assert (np.asarray(traj.action) != np.asarray(traj.expert)).mean() > 0.3  # a near-uniform policy


def test_an_agent_that_sees_its_last_action_sees_the_executed_one(tmp_path):
    """prev_action under teacher forcing at p = 1: the action the agent sees at the next
    step is the expert's it executed, not its own sample, so the epochs' unroll over the
    stored actions reproduces every logged log-prob (and over other actions it does not)."""
    a_cfg = config.resolve("blind", "pointnav", "smoke", hidden=16, prev_action=True, action_dim=8)
    e_cfg, pool = room_pool(tmp_path)
    p_cfg = dataclasses.replace(
        ppo.resolve("smoke", "pointnav"), num_envs=8, rollout=16, total_steps=8 * 16 * 4, forcing_frac=0.25
    )
    algo = ppo.PPO(e_cfg, a_cfg, p_cfg)
    state = jax.jit(algo.init)(jax.random.PRNGKey(0), pool, {})
    state, _ = jax.jit(algo.update, static_argnums=3)(state, pool, {}, 1)  # a carry that is not zeros
    state = state.replace(update=jnp.int32(0))  # p = 1 again
    _, traj, carry0, _ = jax.jit(algo.rollout)(state, pool, {})
    np.testing.assert_array_equal(np.asarray(traj.action), np.asarray(traj.expert))
    assert np.asarray(carry0.action).any()  # the last rollout's final action is carried over

    def logp(actions):
        logits = algo._unroll(state.params, carry0, traj.replace(action=actions), state.leak, state.threshold)[0]
        return jnp.take_along_axis(jax.nn.log_softmax(logits), traj.action[..., None], -1)[..., 0]

    np.testing.assert_allclose(np.asarray(logp(traj.action)), np.asarray(traj.logp), atol=1e-5)
    assert not np.allclose(np.asarray(logp((traj.action + 1) % 4)), np.asarray(traj.logp), atol=1e-3)


def test_an_rgbd_agent_stores_the_depth_code_of_what_its_camera_saw(tmp_path):
    """RGB-D SpikingNav (agent.depth) in the room: its camera renders depth, the rollout
    stores the depth code of each observation beside the backbone's spikes (recomputed
    here from the env's own depth), and the epochs' unroll over the stored features
    reproduces every logged log-prob."""
    a_cfg = config.resolve("spikingnav", "pointnav", "smoke", depth=True)
    e_cfg, pool = room_pool(tmp_path)
    px = a_cfg.backbone.input_size
    e_cfg = dataclasses.replace(e_cfg, camera=dataclasses.replace(e_cfg.camera, width=px, height=px, depth=True))
    p_cfg = dataclasses.replace(ppo.resolve("smoke", "pointnav"), num_envs=4, rollout=8)
    algo = ppo.PPO(e_cfg, a_cfg, p_cfg)
    _, frozen = agents.split_frozen(agents.init_params(a_cfg, jax.random.PRNGKey(0)))
    state = jax.jit(algo.init)(jax.random.PRNGKey(0), pool, frozen)
    _, traj, carry0, _ = jax.jit(algo.rollout)(state, pool, frozen)
    depth = state.env_state.obs["depth"]  # the first observation's, in metres
    assert depth.shape == (4, px, px, 1) and float(depth.min()) > 0
    code = np.asarray(traj.feats[..., -len(a_cfg.depth_bins) :])  # (L, B, T, 7, 7, bins)
    first = np.asarray(sse.depth_code(depth, a_cfg.depth_bins, 7))
    for t in range(a_cfg.time_steps):
        np.testing.assert_array_equal(code[0, :, t], first)
    assert code.any() and not code.all()  # walls near and far in a room 5 cells wide
    logits = algo._unroll(state.params, carry0, traj, state.leak, state.threshold)[0]
    logp = jnp.take_along_axis(jax.nn.log_softmax(logits), traj.action[..., None], -1)[..., 0]
    np.testing.assert_allclose(np.asarray(logp), np.asarray(traj.logp), atol=1e-5)
    with pytest.raises(envs.ConfigError, match="depth"):
        ppo.PPO(dataclasses.replace(e_cfg, camera=dataclasses.replace(e_cfg.camera, depth=False)), a_cfg, p_cfg)


def test_the_replay_ring_holds_the_last_rollouts_and_each_is_replayed(tmp_path):
    """PPOConfig.replay = 2: after an update, the ring's slot holds that update's rollout
    (labels, flags, goals and the carry it started from, as `rollout` gives them); each
    update while imitating alone adds one pass over the filled slots, so the optimiser
    counts the steps `gradient_steps` says (the learning rate decays over them), and a
    PPO-phase update replays nothing."""
    fields = dict(total_steps=8 * 16 * 5, forcing_frac=0.2, imitation_frac=0.8, replay=2)
    algo, state, pool, p_cfg = room_learner(tmp_path, "dagger", **fields)
    update = jax.jit(algo.update, static_argnums=3)
    steps = lambda s: int(jax.tree.leaves(s.opt_state)[0])  # clip's state is empty; Adam's count leads
    mb, e_imit, e_ppo = p_cfg.minibatches, p_cfg.imitation_epochs, p_cfg.epochs
    counts = []
    for u in range(5):
        _, traj, carry0, _ = algo.rollout(state, pool, {})
        state, _ = update(state, pool, {}, p_cfg.epochs_at(u))
        slot = u % 2
        for got, want in (
            (state.replay.expert[slot], traj.expert),
            (state.replay.first[slot], traj.first),
            (state.replay.goal[slot], traj.goal),
            (state.replay.carry0[slot], carry0),
            (state.replay.action[slot], traj.action),
        ):
            np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
        counts.append(steps(state))
    assert state.replay.feats is None  # the blind agent stores no features (orbax refuses zero-size leaves)
    # imitating alone at updates 0-3 (replaying 0, 1, 2, 2 slots), PPO at update 4
    want = np.cumsum([(e_imit + 0) * mb, (e_imit + 1) * mb, (e_imit + 2) * mb, (e_imit + 2) * mb, e_ppo * mb])
    assert counts == want.tolist() and counts[-1] == p_cfg.gradient_steps


def test_a_runs_identity_leaves_out_added_options_while_they_are_off():
    """Runs kept before the PPO fields of ADDED_OFF existed keep their fingerprint while
    those are off; on, each is part of the identity (a checkpoint made with it is another
    run's)."""
    from spikenav_jax.training import checkpoints

    cfg = ppo.resolve("smoke", "pointnav")
    off = checkpoints.ADDED_OFF["ppo"]
    assert {k: getattr(cfg, k) for k in off} == off  # the preset leaves every one off
    assert not set(off) & set(checkpoints.identity("ppo", cfg))
    assert {**checkpoints.identity("ppo", cfg), **off} == dataclasses.asdict(cfg)
    for name, on in (("replay", 2), ("reach_coef", 0.5), ("pool_every", 1), ("forcing_hold", 0.1), ("cpca_coef", 0.1)):
        assert checkpoints.identity("ppo", dataclasses.replace(cfg, **{name: on}))[name] == on


def test_balanced_logistic_by_hand():
    """One positive among four: each class weighs half, whatever its count."""
    logit = jnp.array([2.0, -1.0, 0.5, -3.0])
    label = jnp.array([True, False, False, False])
    loss, accuracy = ppo.balanced_logistic(logit, label)
    softplus = lambda x: np.log1p(np.exp(x))  # -log sigmoid(-x)
    want = 0.5 * softplus(-2.0) + 0.5 * np.mean([softplus(-1.0), softplus(0.5), softplus(-3.0)])
    np.testing.assert_allclose(float(loss), want, rtol=1e-6)
    assert float(accuracy) == pytest.approx(0.5 * 1 + 0.5 * (2 / 3))  # 0.5 is a false positive
    loss, accuracy = ppo.balanced_logistic(logit[1:], label[1:])  # no positive: it adds 0
    assert float(accuracy) == pytest.approx(0.5 * (2 / 3))


def test_the_reach_head_learns_when_end_would_succeed(tmp_path):
    """PPOConfig.reach_coef: the blind agent in the open room, whose encoder output is
    its goal sensor's embedding, learns to tell from (rho, phi) whether End would succeed:
    the head's balanced accuracy goes from chance to near 1. Its params join the agent's,
    and acting never reads them."""
    # the head reads a linear embedding of raw metres and radians, so it needs large
    # weights: a high learning rate gets there within the budget
    logs = train_in_room(
        tmp_path, 30, recipe="dagger", lr=1e-2, forcing_frac=0.5, imitation_frac=1.0, imitation_epochs=4, reach_coef=1.0
    )
    assert 0.0 < float(logs["reached_rate"].mean()) < 0.5  # positives are the rarer class
    assert float(logs["reach_accuracy"][:2].mean()) < 0.8
    assert float(logs["reach_accuracy"][-10:].mean()) > 0.95
    rows = loop.curve_rows(logs, 0, 16 * 32)  # the run's curve and progress line carry it
    assert rows[-1]["reach_accuracy"] == pytest.approx(float(logs["reach_accuracy"][-1]))
    assert "reach 0.9" in loop.summary_line(rows) or "reach 1.0" in loop.summary_line(rows)


def test_imitation_alone_learns_a_one_room_pointnav(tmp_path):
    """The blind agent in the open room, by the expert's labels alone (no reward in the
    loss): half of PPO's budget above takes it to agreeing with the expert and reaching
    the goal on its own (forcing off for the last half)."""
    logs = train_in_room(
        tmp_path, 100, recipe="dagger", lr=3e-3, forcing_frac=0.5, imitation_frac=1.0, imitation_epochs=4
    )
    assert float(logs["forcing"][0]) == 1.0 and (logs["forcing"][50:] == 0).all()
    assert (logs["imitation_loss"][:3] > 1.0).all()  # ~log 4 at first
    last = slice(-5, None)
    assert float(logs["agreement"][last].mean()) > 0.95
    assert float(logs["rollout_agreement"][last].mean()) > 0.9  # on states met before being trained on
    assert float(logs["success_sum"][last].sum() / logs["episodes"][last].sum()) > 0.9


def test_advisors_loss_mixes_imitation_and_ppo_per_step_by_the_auxiliary_actor(tmp_path):
    """advisor: the loss is the auxiliary actor's cross-entropy, plus per step w = p_aux(label)^alpha
    times the policy's cross-entropy and 1 - w times PPO's clipped surrogate and entropy
    bonus, plus the value loss: computed here in numpy from the same unrolled logits. The
    weight carries no gradient (the auxiliary actor learns from its own cross-entropy)."""
    algo, state, pool, p_cfg = room_learner(tmp_path, "advisor", advisor_alpha=2.0)
    assert (p_cfg.forcing_frac, p_cfg.imitation_updates) == (0.0, 0)  # PPO and imitation from the first update
    assert "aux_actor" in state.params["heads"]
    # the auxiliary actor apart from the policy's, so that w varies over the steps
    heads = state.params["heads"]
    noise = jax.random.normal(jax.random.PRNGKey(1), heads["aux_actor"]["kernel"].shape)
    params = {**state.params, "heads": {**heads, "aux_actor": {**heads["aux_actor"], "kernel": noise}}}
    state, traj, carry0, last_value = jax.jit(algo.rollout)(state.replace(params=params), pool, {})
    adv, target = ppo.gae(traj.reward, traj.value, traj.done, last_value, p_cfg.gamma, p_cfg.gae_lambda)
    weights = ppo.recipe_schedule(p_cfg, state.update)
    total, aux = algo.loss(params, carry0, traj, adv, target, state.leak, state.threshold, weights)
    logits, value, _, aux_logits, _ = algo._unroll(params, carry0, traj, state.leak, state.threshold)

    def log_softmax(x):
        x = np.asarray(x, np.float64)
        x = x - x.max(-1, keepdims=True)
        return x - np.log(np.exp(x).sum(-1, keepdims=True))

    label = np.asarray(traj.expert)[..., None]
    lp, lp_aux = log_softmax(logits), log_softmax(aux_logits)
    ce, ce_aux = -np.take_along_axis(lp, label, -1)[..., 0], -np.take_along_axis(lp_aux, label, -1)[..., 0]
    w = np.exp(-2.0 * ce_aux)
    assert w.min() < 0.1 and w.max() > 0.5  # a per-step mix, not one weight
    adv, old, act = np.asarray(adv, np.float64), np.asarray(traj.logp, np.float64), np.asarray(traj.action)
    ratio = np.exp(np.take_along_axis(lp, act[..., None], -1)[..., 0] - old)
    pg = -np.minimum(ratio * adv, np.clip(ratio, 1 - p_cfg.clip, 1 + p_cfg.clip) * adv)
    entropy = -(np.exp(lp) * lp).sum(-1)
    v, v_old, tgt = (np.asarray(x, np.float64) for x in (value, traj.value, target))
    v_clipped = v_old + np.clip(v - v_old, -p_cfg.clip, p_cfg.clip)
    v_loss = 0.5 * np.maximum((v - tgt) ** 2, (v_clipped - tgt) ** 2).mean()
    want = ce_aux.mean() + (w * ce).mean() + ((1 - w) * (pg - p_cfg.entropy_coef * entropy)).mean()
    want += p_cfg.value_coef * v_loss
    assert float(total) == pytest.approx(want, rel=1e-4)
    assert float(aux["advisor_weight"]) == pytest.approx(w.mean(), rel=1e-4)
    # the weight's gradient is stopped: the auxiliary actor's gradient is its cross-entropy's alone
    grad = jax.grad(lambda p: algo.loss(p, carry0, traj, adv, target, state.leak, state.threshold, weights)[0])(params)
    own = jax.grad(
        lambda k: (
            -jnp.take_along_axis(
                jax.nn.log_softmax(
                    algo._unroll(
                        {
                            **params,
                            "heads": {**params["heads"], "aux_actor": {**params["heads"]["aux_actor"], "kernel": k}},
                        },
                        carry0,
                        traj,
                        state.leak,
                        state.threshold,
                    )[3]
                ),
                traj.expert[..., None],
                -1,
            ).mean()
        )
    )(params["heads"]["aux_actor"]["kernel"])
    np.testing.assert_allclose(np.asarray(grad["heads"]["aux_actor"]["kernel"]), np.asarray(own), rtol=1e-4, atol=1e-7)


def test_the_self_supervised_losses_learn_the_rooms_dynamics(tmp_path):
    """PPOConfig.cpca_coef and inverse_coef on the blind agent in the open room, whose
    encoder output embeds its goal sensor: which action led from one step to the next
    (inverse dynamics), and which later step follows from the state and the actions taken
    (CPC|A), both become predictable as the heads learn. Their params join the agent's,
    and acting never reads them."""
    logs = train_in_room(
        tmp_path,
        40,
        recipe="dagger",
        lr=3e-3,
        forcing_frac=0.5,
        imitation_frac=1.0,
        cpca_coef=1.0,
        cpca_horizon=4,
        inverse_coef=1.0,
    )
    early, late = (lambda name, sl=sl: float(logs[name][sl].mean()) for sl in (slice(0, 3), slice(-5, None)))
    assert early("inverse_accuracy") < 0.55 and late("inverse_accuracy") > 0.68  # four actions: chance 0.25
    assert early("cpca_accuracy") < 0.65 and late("cpca_accuracy") > early("cpca_accuracy") + 0.12  # chance 0.5
    assert late("cpca_loss") < early("cpca_loss") - 0.15 and late("inverse_loss") < early("inverse_loss") - 0.3
    rows = loop.curve_rows(logs, 0, 16 * 32)  # the run's curve and progress line carry them
    assert rows[-1]["inverse_accuracy"] == pytest.approx(float(logs["inverse_accuracy"][-1]))
    assert "CPC|A 0." in loop.summary_line(rows) and "inverse dynamics 0." in loop.summary_line(rows)
