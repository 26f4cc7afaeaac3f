"""Recurrent PPO, jitted end to end (the PureJaxRL layout: one update is one pure function).

    algo = PPO(env_cfg, agent_cfg, ppo_cfg)
    state = algo.init(key, pool, frozen)                     # TrainState (a pytree)
    state, logs = algo.chunk(state, pool, frozen, 8, epochs) # jitted lax.scan over updates

One update: a rollout of `rollout` steps over `num_envs` agents of the batched env
(each step: the frozen backbone's features, which are stored; the agent's step; the env
step), GAE, then `epochs` passes over `minibatches` minibatches formed over agents (never
over time), each re-running the recurrent core from the carry the rollout started with.
The backbone is frozen, so the epochs read its stored output and never run it again.

Two flags, kept apart (conflating them is the classic recurrent-PPO bug):
- `first[t]`: obs_t starts an episode, so the carry is zeroed before step t;
- `done[t]`: the episode ended with action a_t, so GAE does not bootstrap v_{t+1}.
first[t + 1] == done[t]: the same event, read at different steps.
Time-limit truncation is treated as termination (as AllenAct does).

Leak and threshold live in the TrainState as arrays: `jax.vmap(algo.init)` over keys,
leaks and thresholds, then `jax.vmap` of the update, trains many SPNs in one program.

Three recipes (`PPOConfig.recipe`), the same update each way:
- `ppo`: the paper's, PPO from scratch.
- `dagger`: imitation of the world's expert, then PPO. The env labels every state with
  the expert's action (`envs.wrappers.Expert`); the loss adds the cross-entropy to the
  labels of every visited state (the core re-run from the rollout's carry, as PPO's).
  `recipe_schedule` sets, from the update index: the teacher forcing probability p (the
  executed action is the expert's with probability p: DAgger's mixture, held at 1 up to
  `forcing_hold`, then annealed to 0), whether the PPO terms are on (off while imitating
  alone), and the imitation weight (constant while imitating alone, then decaying
  linearly to 0 at the end of the run, so the final policy is an RL policy given a good
  start). The critic learns throughout.
- `bc_ppo`: behaviour cloning with the expert driving every step up to `imitation_frac`,
  then PPO alone with PIRLNav's hand-over (Ramrakhya et al., CVPR 2023): the critic's
  last layer restarts at zero and learns alone with the actor frozen for `critic_frac` of
  the RL phase, then the actor's step size warms up from 0 over `actor_warmup_frac` while
  the critic's decays, both reaching `rl_lr_scale` of the learning rate. The step sizes
  scale Adam's updates per part (`step_scales`: the critic's head, the rest).
- `advisor`: ADVISOR (Weihs et al., NeurIPS 2021): PPO and imitation from the start, mixed
  per step. An auxiliary actor head learns the teacher's labels alone; where it gives the
  teacher's action probability p, the policy's step weighs the cross-entropy to the label
  by w = p^alpha (`advisor_alpha`) and PPO's terms by 1 - w: it imitates where imitation
  is possible from what the student sees, and learns from reward where it is not.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import optax
from flax import struct

from envs import wrappers
from envs.config import EXPERTS, EnvConfig
from envs.config_tools import ConfigError, require
from envs.tasks import NavEnv
from spikenav_jax import agents, auxiliary, presets
from spikenav_jax.config import AgentConfig


@dataclass(frozen=True)
class PPOConfig:
    """AllenAct's RoboTHOR settings (docs/protocol.md) are the defaults."""

    num_envs: int = 60
    rollout: int = 128
    epochs: int = 4
    minibatches: int = 1
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.1  # policy ratio clip, also the value clip
    value_coef: float = 0.5
    entropy_coef: float = 0.01
    lr: float = 3e-4
    anneal_lr: bool = True  # linear decay to 0 over the run
    max_grad_norm: float = 0.5
    # AllenAct's (RobustNav's) PPO pipelines build torch.optim.Adam(lr=lr) and so take
    # PyTorch's default eps, 1e-8 (added to sqrt(v_hat), as optax.adam adds it)
    adam_eps: float = 1e-8
    total_steps: int = 75_000_000  # env steps (all agents)
    chunk: int = 10  # updates per jitted call: progress, logs, checks between chunks
    checkpoint_every: int = 5  # chunks between checkpoints (and one at the end)
    # chunks one training pool serves before fresh train scenes replace it (0: checkpoint_every):
    # a student fitting many epochs to few scenes memorises them (docs/results.md)
    pool_every: int = 0
    flip: bool = True  # mirror-world augmentation
    # the imitation recipes (module docstring): fractions of the run's updates
    recipe: str = "ppo"  # "ppo" | "dagger" | "bc_ppo"
    forcing_frac: float = 0.2  # teacher forcing anneals 1 -> 0 over this first part
    forcing_hold: float = 0.0  # ... after holding at 1 up to here (AllenAct's RoboTHOR DAgger holds it)
    imitation_frac: float = 0.3  # imitation alone (PPO's terms off) up to here
    # bc_ppo's hand-over, as fractions of the RL phase (the updates after imitation_frac)
    # and of the learning rate: PIRLNav's 50k-update ObjectNav runs hold the actor for
    # 1,500 updates (3%), warm it up by 3,000 (6%), and fine-tune at 1.5e-5 against an
    # imitation learning rate of 1e-3 (1.5%)
    critic_frac: float = 0.03
    actor_warmup_frac: float = 0.03
    rl_lr_scale: float = 0.015
    # advisor's exponent on the auxiliary actor's probability of the label (ADVISOR's
    # lighthouse experiments: 20); larger: imitation only where the label is near certain
    advisor_alpha: float = 20.0
    imitation_coef: float = 1.0  # the cross-entropy's weight, decaying to 0 after imitation_frac
    # the teacher (envs.wrappers.Expert): "shortest" (the shortest-path follower), for
    # PointNav "optimistic" (the shortest path on the map as seen) and "bug" (wall
    # following, from the view), for ObjectNav "search" (the searching expert): all but
    # the first know only what the agent has seen
    expert: str = "shortest"
    # epochs of an update while imitating alone: the labels do not depend on the policy, so
    # a rollout bears more passes than PPO's clipped ratio allows
    imitation_epochs: int = 4
    # DAgger's aggregated data set, bounded: the last `replay` rollouts' labelled steps are
    # kept (a ring in the TrainState) and each update while imitating alone adds one pass
    # of the cross-entropy over them, at no env cost (0: off)
    replay: int = 0
    # weight of the auxiliary loss (any recipe; 0: off): a logistic head on the encoder's
    # output predicts, at every step, whether End would succeed there (`Agent.reach`),
    # a balanced cross-entropy (positives and negatives weigh half each: success states
    # are rare)
    reach_coef: float = 0.0
    # self-supervised losses on the core (any recipe; 0: off; `spikenav_jax.auxiliary`):
    # CPC|A's weight, its longest horizon (steps) and its start steps an agent and
    # minibatch, and inverse dynamics' weight
    cpca_coef: float = 0.0
    cpca_horizon: int = 16
    cpca_starts: int = 8
    inverse_coef: float = 0.0

    @property
    def imitation_updates(self) -> int:
        """Updates of imitation alone (0 under `ppo`): the first part of the run."""
        return math.ceil(self.imitation_frac * self.num_updates) if self.recipe in IMITATION_RECIPES else 0

    def epochs_at(self, update: int) -> int:
        """Epochs of update `update` (0-based)."""
        return self.imitation_epochs if update < self.imitation_updates else self.epochs

    @property
    def gradient_steps(self) -> int:
        """Optimiser steps over the run (the learning rate decays to 0 over them), the replay
        passes' included (update u while imitating alone replays min(u, replay) rollouts)."""
        first = self.imitation_updates
        replayed = sum(min(u, self.replay) for u in range(first)) if self.recipe in IMITATION_RECIPES else 0
        return (first * self.imitation_epochs + (self.num_updates - first) * self.epochs + replayed) * self.minibatches

    @property
    def pool_chunks(self) -> int:
        """Chunks a training pool serves (`training.pool_for`)."""
        return self.pool_every or self.checkpoint_every

    @property
    def steps_per_update(self) -> int:
        return self.num_envs * self.rollout

    @property
    def num_updates(self) -> int:
        return max(1, self.total_steps // self.steps_per_update)


PRESETS = {name: PPOConfig(**presets.PPO[name]) for name in presets.NAMES}  # cpu's recipe: presets.py says why
TOTAL_STEPS = presets.PPO_TOTAL_STEPS
RECIPES = ("ppo", "dagger", "bc_ppo", "advisor")
IMITATION_RECIPES = ("dagger", "bc_ppo", "advisor")  # the env labels every state with the teacher's action
CORE_STATS = ("spike_rate", "membrane_max")  # what the SPN sows (spn.py), per agent and step


def recipe_schedule(cfg: PPOConfig, update: jax.Array) -> dict:
    """The recipe's weights at `update` (0-based, traced): {"forcing": teacher forcing
    probability, "ppo": 1.0 with PPO's terms on, else 0.0, "imitation": the cross-entropy's
    weight, "actor_step" / "critic_step": the factors on Adam's step for the critic's head
    and for every other trained layer}. `ppo`: always (0, 1, 0, 1, 1). `advisor` takes
    only "forcing" of dagger's schedule: its loss weighs each step itself."""
    u = jnp.asarray(update, jnp.float32)
    one, zero = jnp.float32(1), jnp.float32(0)
    if cfg.recipe == "ppo":
        return {"forcing": zero, "ppo": one, "imitation": zero, "actor_step": one, "critic_step": one}
    n, imitation_end = cfg.num_updates, cfg.imitation_updates
    rl = u >= imitation_end
    if cfg.recipe == "bc_ppo":
        critic_end, warm_end = handover_updates(cfg)
        ramp = lambda start, end: jnp.clip((u - start) / max(end - start, 1e-9), 0, 1)
        scale = cfg.rl_lr_scale
        return {
            "forcing": jnp.where(rl, zero, one),
            "ppo": rl.astype(jnp.float32),
            "imitation": jnp.where(rl, zero, jnp.float32(cfg.imitation_coef)),
            "actor_step": jnp.where(rl, scale * ramp(critic_end, warm_end), one),
            "critic_step": jnp.where(rl, 1 - (1 - scale) * ramp(imitation_end, warm_end), one),
        }
    hold, forcing_end = cfg.forcing_hold * n, cfg.forcing_frac * n
    anneal = jnp.clip(1 - (u - hold) / max(forcing_end - hold, 1e-9), 0, 1)
    forcing = jnp.where(u < hold, one, anneal) if forcing_end > 0 else zero
    decay = jnp.clip(1 - (u - imitation_end) / max(n - imitation_end, 1e-9), 0, 1)
    return {
        "forcing": forcing,
        "ppo": rl.astype(jnp.float32),
        "imitation": cfg.imitation_coef * jnp.where(rl, decay, 1.0),
        "actor_step": one,
        "critic_step": one,
    }


def handover_updates(cfg: PPOConfig) -> tuple[int, int]:
    """bc_ppo's hand-over (0-based updates): (the first update the actor learns again,
    the first at the end of its warm-up)."""
    start, rl = cfg.imitation_updates, cfg.num_updates - cfg.imitation_updates
    critic_end = start + math.ceil(cfg.critic_frac * rl)
    return critic_end, critic_end + math.ceil(cfg.actor_warmup_frac * rl)


def is_critic(path) -> bool:
    """A param path (`jax.tree_util` keys) inside the value head (`agents.Heads`' critic)."""
    return any(getattr(k, "key", None) == "critic" for k in path)


def step_scales(updates, weights: dict):
    """Adam's updates with the critic's head scaled by weights["critic_step"] and every
    other layer by weights["actor_step"] (`recipe_schedule`)."""
    pick = lambda path, x: x * (weights["critic_step"] if is_critic(path) else weights["actor_step"])
    return jax.tree_util.tree_map_with_path(pick, updates)


def zero_critic(params):
    """The params with the value head's last layer at zero (PIRLNav's critic restart)."""
    return jax.tree_util.tree_map_with_path(lambda p, x: jnp.zeros_like(x) if is_critic(p) else x, params)


def resolve(preset: str, task: str, **overrides) -> PPOConfig:
    if preset not in PRESETS:
        raise ConfigError(f"preset must be one of {tuple(PRESETS)}, got {preset!r}")
    base = PRESETS[preset]
    departures = presets.PPO_RECIPES[preset].get(overrides.get("recipe", base.recipe), {})
    base = dataclasses.replace(base, **departures)
    if (preset, task) in TOTAL_STEPS:
        base = dataclasses.replace(base, total_steps=TOTAL_STEPS[preset, task])
    names = {f.name for f in dataclasses.fields(PPOConfig)}
    bad = sorted(set(overrides) - names)
    if bad:
        raise ConfigError(f"unknown PPO option {bad[0]!r}; allowed: {sorted(names)}")
    cfg = dataclasses.replace(base, **overrides)
    rules = [
        (cfg.num_envs >= 1, "num_envs", "an integer >= 1"),
        (cfg.rollout >= 1, "rollout", "an integer >= 1"),
        (
            cfg.minibatches >= 1 and cfg.num_envs % cfg.minibatches == 0,
            "minibatches",
            f"a divisor of num_envs ({cfg.num_envs})",
        ),
        (cfg.epochs >= 1 and cfg.imitation_epochs >= 1, "epochs/imitation_epochs", "an integer >= 1"),
        (cfg.total_steps >= 1, "total_steps (--steps)", "an integer >= 1"),
        (0 < cfg.gamma <= 1 and 0 <= cfg.gae_lambda <= 1, "gamma/gae_lambda", "in (0, 1]"),
        (cfg.clip > 0, "clip", "> 0"),
        (cfg.lr > 0, "lr", "> 0"),
        (cfg.chunk >= 1 and cfg.checkpoint_every >= 1, "chunk/checkpoint_every", ">= 1"),
        (cfg.recipe in RECIPES, "recipe", f"one of {RECIPES}"),
        (
            0 <= cfg.forcing_hold <= cfg.forcing_frac <= cfg.imitation_frac <= 1,
            "forcing_hold/forcing_frac/imitation_frac",
            "0 <= forcing_hold <= forcing_frac <= imitation_frac <= 1",
        ),
        (
            0 <= cfg.critic_frac and 0 <= cfg.actor_warmup_frac and cfg.critic_frac + cfg.actor_warmup_frac <= 1,
            "critic_frac/actor_warmup_frac",
            ">= 0, summing to at most 1",
        ),
        (0 < cfg.rl_lr_scale <= 1, "rl_lr_scale", "in (0, 1]"),
        (cfg.advisor_alpha > 0, "advisor_alpha", "> 0"),
        (cfg.imitation_coef >= 0, "imitation_coef", ">= 0"),
        (cfg.replay >= 0, "replay", "an integer >= 0"),
        (cfg.reach_coef >= 0, "reach_coef", ">= 0"),
        (cfg.cpca_coef >= 0 and cfg.inverse_coef >= 0, "cpca_coef/inverse_coef", ">= 0"),
        (
            cfg.cpca_coef == 0 or 1 <= cfg.cpca_horizon < cfg.rollout,
            "cpca_horizon",
            f"an integer in [1, rollout = {cfg.rollout})",
        ),
        (cfg.cpca_starts >= 1, "cpca_starts", "an integer >= 1"),
        (cfg.pool_every >= 0, "pool_every", "an integer >= 0 (0: checkpoint_every)"),
        (cfg.expert in EXPERTS.get(task, ()), "expert", f"one of {EXPERTS.get(task, ())} for {task}"),
    ]
    require(rules)
    return cfg


@struct.dataclass
class Transition:
    """One rollout step of all agents; fields (B, ...), stacked to (L, B, ...)."""

    feats: jax.Array  # the frozen backbone's output, batch first (SSE spikes as bool)
    goal: jax.Array
    first: jax.Array  # (B,) bool: obs_t starts an episode (carry reset before the step)
    action: jax.Array
    logp: jax.Array
    value: jax.Array
    reward: jax.Array
    done: jax.Array  # (B,) bool: the episode ended with this action (GAE cut)
    success: jax.Array  # the finished episode's metrics where done, else 0
    spl: jax.Array
    ep_return: jax.Array
    spike_rate: jax.Array  # (B,) the SPN's firing rate this step (0 for other cores)
    membrane_max: jax.Array  # (B,) the SPN's largest |u| this step (0 for other cores)
    expert: jax.Array  # (B,) int32 the expert's action for obs_t (recipe ppo: unused zeros)
    # (B,) bool the policy's argmax is the expert's label, as the rollout met the state:
    # the agreement on states not yet trained on (the loss's `agreement` is measured while
    # the epochs fit the rollout, so it flatters the policy while the learning rate is high)
    agrees: jax.Array
    reached: jax.Array  # (B,) bool End would succeed at obs_t (`NavEnv.reached`)


@struct.dataclass
class Replay:
    """The last K rollouts' imitation data, a ring (`PPOConfig.replay`): feats, goal,
    first, expert, action (K, L, B, ...) as in `Transition` (feats None for an agent without
    features: orbax refuses zero-size arrays), carry0 (K, B, hidden) the carry each
    rollout started from, filled (K,) bool."""

    feats: jax.Array | None
    goal: jax.Array
    first: jax.Array
    expert: jax.Array
    carry0: object
    filled: jax.Array
    action: jax.Array  # the executed actions: an agent with `prev_action` sees them


@struct.dataclass
class TrainState:
    params: dict  # trainable agent params (the backbone is apart, frozen)
    opt_state: optax.OptState
    env_state: object  # the batched brax State
    carry: object  # recurrent state (B, hidden) or a tuple of them
    first: jax.Array  # (B,) bool
    ep_return: jax.Array  # (B,) running return of each agent's episode
    key: jax.Array
    update: jax.Array  # () int32 updates done
    leak: jax.Array  # () the SPN's leak and threshold (arrays: vmappable)
    threshold: jax.Array
    replay: Replay | None = None  # the imitation replay ring (None: PPOConfig.replay = 0)


def carry_batch(carry) -> tuple[int]:
    """(B,) of a recurrent carry (an array or a tuple of them)."""
    return jax.tree.leaves(carry)[0].shape[:1]


def cross_entropy(logp_all: jax.Array, labels: jax.Array) -> jax.Array:
    """Mean -log p(label) over every step: logp_all (..., A), labels (...) int."""
    return -jnp.take_along_axis(logp_all, labels[..., None], -1).mean()


def balanced_logistic(logit: jax.Array, label: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The logistic loss with each class weighing half, whatever its frequency, and the
    balanced accuracy (the mean of the true positive and true negative rates): logit,
    label (...). A class absent from the batch adds 0 to both."""
    pos = label.astype(jnp.float32)
    mean = lambda x, w: (x * w).sum() / jnp.maximum(w.sum(), 1.0)
    loss = 0.5 * (mean(-jax.nn.log_sigmoid(logit), pos) + mean(-jax.nn.log_sigmoid(-logit), 1 - pos))
    accuracy = 0.5 * (mean(logit > 0, pos) + mean(logit <= 0, 1 - pos))
    return loss, accuracy


def gae(reward, value, done, last_value, gamma: float, lam: float):
    """Generalised advantage estimation over the leading time axis (L, B).

    done[t] cuts the bootstrap from value[t + 1] (or last_value at t = L - 1).
    Returns (advantages, value targets), each (L, B)."""

    def body(carry, xs):
        adv, next_value = carry
        r, v, d = xs
        keep = 1.0 - d.astype(jnp.float32)
        delta = r + gamma * next_value * keep - v
        adv = delta + gamma * lam * keep * adv
        return (adv, v), adv

    _, adv = jax.lax.scan(body, (jnp.zeros_like(last_value), last_value), (reward, value, done), reverse=True)
    return adv, adv + value


class PPO:
    """The algorithm for one (env, agent, PPO) configuration; methods are pure."""

    def __init__(self, env_cfg: EnvConfig, agent_cfg: AgentConfig, cfg: PPOConfig):
        cam = env_cfg.camera
        size = agent_cfg.backbone.input_size
        if agent_cfg.encoder != "none" and (cam.width, cam.height) != (size, size):
            raise ConfigError(f"camera {cam.width}x{cam.height} must match the backbone's input {size}x{size}")
        if agent_cfg.depth and not cam.depth:
            raise ConfigError("the agent reads depth (agent.depth): the camera must render it (camera depth)")
        if env_cfg.task.task != agent_cfg.task:
            raise ConfigError(f"env task {env_cfg.task.task!r} != agent task {agent_cfg.task!r}")
        if cfg.recipe in IMITATION_RECIPES:  # the env labels states with the teacher's actions
            env_cfg = dataclasses.replace(env_cfg, task=dataclasses.replace(env_cfg.task, expert=cfg.expert))
        self.env_cfg, self.agent_cfg, self.cfg = env_cfg, agent_cfg, cfg
        self.agent = agents.make_agent(agent_cfg)
        self.imitating = cfg.recipe != "ppo"
        self.base = NavEnv(env_cfg, pool=None)
        lr = optax.linear_schedule(cfg.lr, 0.0, cfg.gradient_steps) if cfg.anneal_lr else cfg.lr
        self.tx = optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(lr, eps=cfg.adam_eps))
        self.chunk = jax.jit(self._chunk, static_argnums=(3, 4))
        # G agents (a sweep's grid points) trained side by side: every leaf of the state
        # gains a leading G axis; the pool and the backbone are shared.
        self.grid_chunk = jax.jit(
            lambda state, pool, frozen, n, epochs=None: jax.vmap(lambda s: self._chunk(s, pool, frozen, n, epochs))(
                state
            ),
            static_argnums=(3, 4),
        )
        self.grid_init = jax.vmap(self.init, in_axes=(None, None, None, 0, 0))

    # -- pieces ---------------------------------------------------------------------------
    def env(self, pool):
        return wrappers.training_env(self.base, pool, flip=self.cfg.flip, batch_size=None, expert=self.imitating)

    @property
    def _spiking_feats(self) -> bool:
        return self.agent_cfg.encoder == "sse"

    def features(self, frozen, obs):
        """Frozen backbone over an observation (`agents.sensed`) -> stored form (B, ...):
        SSE spikes (T, B, ...) -> (B, T, ...) bool."""
        f = jax.lax.stop_gradient(self.agent.apply(frozen, *agents.sensed(obs), method=self.agent.features))
        return jnp.moveaxis(f, 0, 1).astype(bool) if self._spiking_feats else f

    def unstore(self, feats, batch_axis: int):
        """Stored features -> the agent's layout (SSE: time axis before the batch axis)."""
        if self._spiking_feats:
            return jnp.moveaxis(feats, batch_axis + 1, batch_axis).astype(jnp.float32)
        return feats

    def policy(self, params, carry, feats, goal, first, leak, threshold):
        """One agent step from stored features. Returns (carry, logits, value, core stats
        {"spike_rate", "membrane_max"}: the SPN's firing rate and largest |u| per agent
        (B,), zeros for other cores)."""
        (carry, (logits, value)), inter = self.agent.apply(
            {"params": params},
            carry,
            self.unstore(feats, 0),
            goal,
            first,
            leak,
            threshold,
            method=self.agent.step,
            mutable=["intermediates"],
        )
        sown = inter.get("intermediates", {}).get("core", {})
        stats = {k: sown[k][0] if k in sown else jnp.zeros_like(value) for k in CORE_STATS}
        return carry, logits, value, stats

    # -- the algorithm -------------------------------------------------------------------
    def init(self, key, pool, frozen, leak=None, threshold=None, params=None) -> TrainState:
        """A fresh TrainState: agent params (trainable part), optimiser, reset agents."""
        c, a = self.cfg, self.agent_cfg
        k_params, k_env, k_run = jax.random.split(key, 3)
        if params is None:
            params, _ = agents.split_frozen(agents.init_params(a, k_params))
        if c.reach_coef > 0 and "reach_head" not in params:  # folded: off, the key stream is as before
            params = {**params, **agents.init_reach(a, jax.random.fold_in(k_params, 1))}
        if auxiliary.on(c) and not {"cpca", "inverse"} & set(params):
            width = a.goal_dim if a.encoder == "none" else a.d_in  # r's size
            params = {**params, **auxiliary.init(c, a.num_actions, a.hidden, width, jax.random.fold_in(k_params, 3))}
        if c.recipe == "advisor" and "aux_actor" not in params["heads"]:
            aux_actor = agents.init_aux_actor(a, jax.random.fold_in(k_params, 2))
            params = {**params, "heads": {**params["heads"], "aux_actor": aux_actor}}
        env_state = self.env(pool).reset(jax.random.split(k_env, c.num_envs))
        f32 = lambda x, default: jnp.asarray(default if x is None else x, jnp.float32)
        carry = agents.initial_carry(a, c.num_envs)
        return TrainState(
            params=params,
            opt_state=self.tx.init(params),
            env_state=env_state,
            carry=carry,
            first=jnp.ones((c.num_envs,), bool),
            ep_return=jnp.zeros((c.num_envs,)),
            key=k_run,
            update=jnp.int32(0),
            leak=f32(leak, a.leak),
            threshold=f32(threshold, a.threshold),
            replay=self._empty_replay(frozen, env_state.obs, carry),
        )

    def _empty_replay(self, frozen, obs, carry) -> Replay | None:
        k, length = self.cfg.replay, self.cfg.rollout
        if not (k and self.imitating):
            return None
        feats = jax.eval_shape(lambda o: self.features(frozen, o), obs)
        ring = lambda x: jnp.zeros((k, length) + x.shape, x.dtype)
        return Replay(
            feats=ring(feats) if feats.size else None,
            goal=ring(obs["goal"]),
            first=ring(jnp.zeros(carry_batch(carry), bool)),
            expert=ring(jnp.zeros(carry_batch(carry), jnp.int32)),
            carry0=jax.tree.map(lambda x: jnp.zeros((k,) + x.shape, x.dtype), carry),
            filled=jnp.zeros((k,), bool),
            action=ring(jnp.zeros(carry_batch(carry), jnp.int32)),
        )

    def rollout(self, state: TrainState, pool, frozen):
        """`rollout` steps of every agent. Returns (state after, trajectory (L, B, ...),
        the carry the rollout started from, bootstrap value (B,))."""
        env = self.env(pool)
        forcing = recipe_schedule(self.cfg, state.update)["forcing"]

        def step(carry, _):
            env_state, rec, first, ep_return, key = carry
            obs = env_state.obs
            feats = self.features(frozen, obs)
            rec, logits, value, stats = self.policy(
                state.params, rec, feats, obs["goal"], first, state.leak, state.threshold
            )
            if self.imitating:
                key, k_act, k_force = jax.random.split(key, 3)
                expert = env_state.info["expert"]
                forced = jax.random.bernoulli(k_force, forcing, expert.shape)
                action = jnp.where(forced, expert, jax.random.categorical(k_act, logits))
                agrees = logits.argmax(-1) == expert
            else:
                key, k_act = jax.random.split(key)
                action = jax.random.categorical(k_act, logits)
                expert = jnp.zeros_like(action)
                agrees = jnp.zeros(action.shape, bool)
            logp = jnp.take_along_axis(jax.nn.log_softmax(logits), action[:, None], -1)[:, 0]
            rec = agents.noted(self.agent_cfg, rec, action)
            reached = jax.vmap(self.base.reached)(env_state.pipeline_state)
            env_state = env.step(env_state, action)
            done = env_state.done > 0
            ep_return = ep_return + env_state.reward
            m = env_state.metrics
            tr = Transition(
                feats=feats,
                goal=obs["goal"],
                first=first,
                action=action,
                logp=logp,
                value=value,
                reward=env_state.reward,
                done=done,
                success=m["success"] * done,
                spl=m["spl"] * done,
                ep_return=ep_return * done,
                expert=expert,
                agrees=agrees,
                reached=reached,
                **stats,
            )
            return (env_state, rec, done, jnp.where(done, 0.0, ep_return), key), tr

        start = (state.env_state, state.carry, state.first, state.ep_return, state.key)
        (env_state, rec, first, ep_return, key), traj = jax.lax.scan(step, start, None, self.cfg.rollout)
        obs = env_state.obs
        _, _, last_value, _ = self.policy(
            state.params, rec, self.features(frozen, obs), obs["goal"], first, state.leak, state.threshold
        )
        after = state.replace(env_state=env_state, carry=rec, first=first, ep_return=ep_return, key=key)
        return after, traj, state.carry, last_value

    def _unroll(self, params, carry0, seq, leak, threshold):
        """The agent over stored (L, b) sequences from carry0: (logits, values, the fused
        input r (L, b, D_in), the auxiliary actor's logits under `advisor` (else None), the
        core's state h (L, b, H) where an auxiliary loss reads it (else None))."""
        r = self.agent.apply({"params": params}, self.unstore(seq.feats, 1), seq.goal, method=self.agent.fused)
        advisor, belief = self.cfg.recipe == "advisor", self.cfg.cpca_coef > 0
        _, out = self.agent.apply(
            {"params": params},
            carry0,
            r,
            seq.first,
            leak,
            threshold,
            seq.action,
            advisor,
            belief,
            method=self.agent.unroll_fused,
        )
        out = list(out)
        h = out.pop() if belief else None
        logits, values, aux_logits = out if advisor else (*out, None)
        return logits, values, r, aux_logits, h

    def loss(self, params, carry0, traj: Transition, adv, target, leak, threshold, weights=None, key=None):
        """The clipped PPO objective on (L, b) sequences, re-running the core from carry0;
        under the imitation recipe, weighted by `weights` (`recipe_schedule`) and with the
        cross-entropy to the expert's labels added; the self-supervised losses where on
        (`auxiliary`, drawing from `key`)."""
        c = self.cfg
        logits, value, r, aux_logits, h = self._unroll(params, carry0, traj, leak, threshold)
        logp_all = jax.nn.log_softmax(logits)
        logp = jnp.take_along_axis(logp_all, traj.action[..., None], -1)[..., 0]
        ratio = jnp.exp(logp - traj.logp)
        pg_steps = -jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - c.clip, 1 + c.clip) * adv)
        pg = pg_steps.mean()
        v_clipped = traj.value + jnp.clip(value - traj.value, -c.clip, c.clip)
        v_loss = 0.5 * jnp.maximum((value - target) ** 2, (v_clipped - target) ** 2).mean()
        entropy_steps = -(jnp.exp(logp_all) * logp_all).sum(-1)
        entropy = entropy_steps.mean()
        aux = {
            "policy_loss": pg,
            "value_loss": v_loss,
            "entropy": entropy,
            "approx_kl": ((ratio - 1) - jnp.log(ratio)).mean(),
            "clip_frac": (jnp.abs(ratio - 1) > c.clip).mean(),
        }
        extra = 0.0
        if c.reach_coef > 0:
            logit = self.agent.apply({"params": params}, r, method=self.agent.reach)
            reach_loss, reach_accuracy = balanced_logistic(logit, traj.reached)
            aux.update(reach_loss=reach_loss, reach_accuracy=reach_accuracy)
            extra = c.reach_coef * reach_loss
        if auxiliary.on(c):
            more, logs = auxiliary.losses(c, self.agent_cfg.num_actions, params, key, r, h, traj.action, traj.first)
            aux.update(logs)
            extra = extra + more
        if not self.imitating:
            return pg + c.value_coef * v_loss - c.entropy_coef * entropy + extra, aux
        imitation = cross_entropy(logp_all, traj.expert)
        aux.update(imitation_loss=imitation, agreement=(logits.argmax(-1) == traj.expert).mean())
        if aux_logits is not None:  # advisor: the mix per step, from the auxiliary actor
            ce_aux = -jnp.take_along_axis(jax.nn.log_softmax(aux_logits), traj.expert[..., None], -1)[..., 0]
            w = jax.lax.stop_gradient(jnp.exp(-c.advisor_alpha * ce_aux))  # p_aux(label)^alpha
            ce = -jnp.take_along_axis(logp_all, traj.expert[..., None], -1)[..., 0]
            aux.update(advisor_weight=w.mean(), aux_agreement=(aux_logits.argmax(-1) == traj.expert).mean())
            total = (
                ce_aux.mean()
                + (w * ce).mean()
                + ((1 - w) * (pg_steps - c.entropy_coef * entropy_steps)).mean()
                + c.value_coef * v_loss
                + extra
            )
            return total, aux
        total = (
            weights["ppo"] * (pg - c.entropy_coef * entropy)
            + c.value_coef * v_loss
            + weights["imitation"] * imitation
            + extra
        )
        return total, aux

    def update(self, state: TrainState, pool, frozen, epochs: int | None = None):
        """One update (rollout, GAE, `epochs` (default: the config's) x minibatches).
        Returns (state, logs)."""
        c = self.cfg
        epochs = c.epochs if epochs is None else epochs
        state, traj, carry0, last_value = self.rollout(state, pool, frozen)
        adv, target = gae(traj.reward, traj.value, traj.done, last_value, c.gamma, c.gae_lambda)
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        weights = recipe_schedule(c, state.update)
        grad_fn = jax.value_and_grad(self.loss, has_aux=True)
        params0 = state.params
        if c.recipe == "bc_ppo":  # the critic restarts where RL begins (its targets were the teacher's)
            handover = state.update == c.imitation_updates
            params0 = jax.tree.map(lambda z, p: jnp.where(handover, z, p), zero_critic(params0), params0)

        def minibatch(carry, xs):
            params, opt_state = carry
            idx, k_aux = xs
            pick = lambda x: jnp.take(x, idx, axis=1)  # agents are axis 1 of (L, B, ...)
            (total, aux), grads = grad_fn(
                params,
                jax.tree.map(lambda x: x[idx], carry0),
                jax.tree.map(pick, traj),
                pick(adv),
                pick(target),
                state.leak,
                state.threshold,
                weights,
                k_aux,
            )
            updates, opt_state = self.tx.update(grads, opt_state, params)
            aux = {**aux, "loss": total, "grad_norm": optax.tree.norm(grads)}
            return (optax.apply_updates(params, step_scales(updates, weights)), opt_state), aux

        def epoch(carry, key):
            perm = jax.random.permutation(key, c.num_envs).reshape(c.minibatches, -1)
            # the self-supervised losses' draws: folded from the epoch's key, so that
            # with them off the key stream is as it was
            k_aux = jax.random.split(jax.random.fold_in(key, 1), c.minibatches)
            return jax.lax.scan(minibatch, carry, (perm, k_aux))

        key, k_perm = jax.random.split(state.key)
        (params, opt_state), aux = jax.lax.scan(epoch, (params0, state.opt_state), jax.random.split(k_perm, epochs))
        replay = state.replay
        if replay is not None:  # one pass over the stored rollouts while imitating alone, then store this one
            k_replay = jax.random.fold_in(k_perm, 1)  # off, replay leaves the key stream as it was
            params, opt_state = jax.lax.cond(
                weights["ppo"] == 0,
                lambda po: self._replay_pass(*po, replay, weights, state, k_replay),
                lambda po: po,
                (params, opt_state),
            )
            slot = state.update % c.replay
            put = lambda ring, x: ring.at[slot].set(x)
            replay = Replay(
                feats=None if replay.feats is None else put(replay.feats, traj.feats),
                goal=put(replay.goal, traj.goal),
                first=put(replay.first, traj.first),
                expert=put(replay.expert, traj.expert),
                carry0=jax.tree.map(put, replay.carry0, carry0),
                filled=replay.filled.at[slot].set(True),
                action=put(replay.action, traj.action),
            )
        state = state.replace(params=params, opt_state=opt_state, key=key, update=state.update + 1, replay=replay)
        episodes = traj.done.sum()
        logs = {k: v.mean() for k, v in aux.items()}
        logs.update(
            reward=traj.reward.mean(),
            episodes=episodes,
            success_sum=traj.success.sum(),
            spl_sum=traj.spl.sum(),
            return_sum=traj.ep_return.sum(),
            spike_rate=traj.spike_rate.mean(),
            membrane_max=traj.membrane_max.max(),
            reached_rate=traj.reached.mean(),
        )
        if self.imitating:
            logs.update(
                forcing=weights["forcing"], imitation_weight=weights["imitation"], rollout_agreement=traj.agrees.mean()
            )
        return state, logs

    def _replay_pass(self, params, opt_state, replay: Replay, weights, state: TrainState, key):
        """The cross-entropy, weighted as the recipe says, over each filled slot of the ring
        in `minibatches` minibatches of agents (an empty slot is skipped)."""
        c = self.cfg

        def ce(p, carry0, seq):
            logits = self._unroll(p, carry0, seq, state.leak, state.threshold)[0]
            return weights["imitation"] * cross_entropy(jax.nn.log_softmax(logits), seq.expert)

        def minibatch(po, xs):
            slot, idx = xs
            feats = replay.feats if replay.feats is not None else jnp.zeros(replay.first.shape + (0,))
            seq = jax.tree.map(
                lambda x: jnp.take(x[slot], idx, axis=1),
                Replay(feats, replay.goal, replay.first, replay.expert, None, None, replay.action),
            )
            carry0 = jax.tree.map(lambda x: x[slot][idx], replay.carry0)

            def learn(po):
                p, o = po
                updates, o = self.tx.update(jax.grad(ce)(p, carry0, seq), o, p)
                return optax.apply_updates(p, updates), o

            return jax.lax.cond(replay.filled[slot], learn, lambda po: po, po), None

        slots = jnp.repeat(jnp.arange(c.replay), c.minibatches)
        perms = jax.vmap(lambda k: jax.random.permutation(k, c.num_envs))(jax.random.split(key, c.replay))
        idx = perms.reshape(c.replay * c.minibatches, -1)
        return jax.lax.scan(minibatch, (params, opt_state), (slots, idx))[0]

    def _chunk(self, state: TrainState, pool, frozen, updates: int, epochs: int | None = None):
        """`updates` updates of `epochs` epochs each (a chunk lies within one phase: see
        `PPOConfig.epochs_at` and `training.schedule`)."""
        return jax.lax.scan(lambda s, _: self.update(s, pool, frozen, epochs), state, None, updates)
