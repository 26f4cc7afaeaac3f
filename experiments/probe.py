"""What one frame tells a student about the expert: a backbone judged in minutes, not by an hour of training.

    python -m experiments.probe --task pointnav                  # SpikingNav's backbone, cpu
    python -m experiments.probe --task objectnav --model annnav --rounds 4
    python -m experiments.probe --task pointnav --expert bug     # another teacher's labels

Expert-driven rollouts (every executed action the expert's, as teacher forcing at p = 1)
of the PPO preset's agents on `rounds` training pools (the pools a training run meets
first), then, offline and without recurrence, three students fit to the expert's labels
by Adam on the same minibatches:

- `goal`: the goal sensor alone (the agent's goal encoder and an MLP);
- `features`: the frozen backbone's output and the goal (the agent's trainable encoder,
  compressor and fusion, and the MLP): what imitation can take from the backbone;
- `pixels`: the raw RGB and the goal (a small CNN trained end to end): what the frame
  itself holds, the reference the backbone is measured against.

Each reports its agreement with the expert on its own steps and on rollouts of an unseen
pool (held out), along the fit. `features` above `goal` on held-out steps means the
backbone carries something transferable; `features` far above on its own steps but not
held out means the student memorises the scenes (more rounds: more scenes). `--expert`
judges another teacher the same way: how much of its labels one frame predicts.
Writes results.json.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax

import envs
from experiments.common import cli, navigation
from spikenav_jax import config, presets, run_config
from spikenav_jax.config import AgentConfig
from spikenav_jax.sse import Encoder, GoalEncoder
from spikenav_jax.training import loop, ppo

STUDENTS = ("goal", "features", "pixels")
HELD_OUT_ROUND = 1000  # a pool round no training run reaches (a run of the cpu preset uses < 64)


@dataclass(frozen=True)
class ProbeConfig:
    rounds: int = 16  # training pools, each of its own scenes
    rollouts: int = 3  # rollouts of the PPO preset's agents on each pool
    held_out_rollouts: int = 3  # on the unseen pool
    iters: int = 3000  # Adam steps of each student
    batch: int = 128
    lr: float = 1e-3
    hidden: int = 256  # the MLP's width
    evals: int = 3  # agreements measured this many times along the fit (and at its start)


PRESETS = {name: ProbeConfig(**presets.PROBE[name]) for name in presets.NAMES}


class Student(nn.Module):
    """Logits over the actions from what the student `reads` and the goal (batch first):
    goal (B, ...) with, for "features", the backbone's output in the agent's layout
    ((T, B, 7, 7, C) spikes or (B, 7, 7, C)) and, for "pixels", rgb (B, H, W, 3) uint8."""

    cfg: AgentConfig
    reads: str
    hidden: int

    @nn.compact
    def __call__(self, seen, goal):
        if self.reads == "goal":
            r = GoalEncoder(self.cfg)(goal)
        elif self.reads == "features":
            r = Encoder(self.cfg).fuse(seen.astype(jnp.float32), goal)
        else:
            x = seen.astype(jnp.float32) / 255.0
            for width in (16, 32, 64):
                x = nn.relu(nn.Conv(width, (3, 3), strides=2)(x))
            r = jnp.concatenate(
                [nn.relu(nn.Dense(self.hidden)(x.reshape(x.shape[0], -1))), GoalEncoder(self.cfg)(goal)], -1
            )
        return nn.Dense(self.cfg.num_actions)(nn.relu(nn.Dense(self.hidden)(r)))


def collect(algo: ppo.PPO, round_: int, rollouts: int, key) -> dict:
    """`rollouts` expert-driven rollouts of the agents on pool `round_`: {"rgb", "goal",
    "expert"} (and "depth" where the camera renders it) with the steps of all agents
    flattened to one leading axis."""
    env = algo.env(loop.pool_for(algo.env_cfg, round_, 1))
    c = algo.cfg

    @jax.jit
    def run(state):
        def step(state, _):
            label = state.info["expert"]
            return env.step(state, label), {**state.obs, "expert": label}

        return jax.lax.scan(step, state, None, c.rollout)

    state = jax.jit(env.reset)(jax.random.split(key, c.num_envs))
    parts = []
    for _ in range(rollouts):
        state, part = run(state)
        parts.append(jax.tree.map(lambda x: np.asarray(x).reshape((-1,) + x.shape[2:]), part))
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def add_features(algo: ppo.PPO, frozen: dict, data: dict, batch: int = 512) -> dict:
    """data with "features": the frozen backbone's output of every frame, stored batch
    first (`PPO.features`: SSE spikes as bool)."""
    f = jax.jit(algo.features)
    seen = {k: v for k, v in data.items() if k in ("rgb", "depth")}
    chunk = lambda i: {k: v[i : i + batch] for k, v in seen.items()}
    feats = [np.asarray(f(frozen, chunk(i))) for i in range(0, len(data["expert"]), batch)]
    return {**data, "features": np.concatenate(feats)}


def fit(
    cfg: AgentConfig, reads: str, probe: ProbeConfig, train: dict, held_out: dict, algo: ppo.PPO, seed: int, log=print
) -> dict:
    """Fits one student; {"curve": [{"iter", "train", "held_out"}], "train", "held_out",
    "best_held_out"} (agreements with the expert; "train" on at most 4,096 of its steps)."""
    model = Student(cfg, reads, probe.hidden)
    field = {"goal": "goal", "features": "features", "pixels": "rgb"}[reads]
    layout = (lambda x: algo.unstore(x, 0)) if reads == "features" else (lambda x: x)
    apply = lambda p, seen, goal: model.apply(p, layout(seen), goal)
    params = jax.jit(model.init)(
        jax.random.PRNGKey(seed), layout(jnp.asarray(train[field][:2])), jnp.asarray(train["goal"][:2])
    )
    tx = optax.adam(probe.lr)

    @jax.jit
    def step(params, opt, seen, goal, label):
        loss = lambda p: optax.softmax_cross_entropy_with_integer_labels(apply(p, seen, goal), label).mean()
        grads = jax.grad(loss)(params)
        updates, opt = tx.update(grads, opt, params)
        return optax.apply_updates(params, updates), opt

    predict = jax.jit(lambda p, seen, goal: apply(p, seen, goal).argmax(-1))

    def agreement(params, data, n=None):
        n = len(data["expert"]) if n is None else min(n, len(data["expert"]))
        hits = [
            np.asarray(predict(params, data[field][i : i + 1024], data["goal"][i : i + 1024]))
            == data["expert"][i : i + 1024]
            for i in range(0, n, 1024)
        ]
        return float(np.concatenate(hits)[:n].mean())

    rng = np.random.default_rng(seed)
    opt = tx.init(params)
    every = max(1, probe.iters // probe.evals)
    curve = []
    for it in range(probe.iters + 1):
        if it % every == 0 or it == probe.iters:
            row = {"iter": it, "train": agreement(params, train, 4096), "held_out": agreement(params, held_out)}
            curve.append(row)
            log(f"  {reads:<8} iter {it:5d}: agreement {row['train']:.3f} on its steps, {row['held_out']:.3f} held out")
        if it == probe.iters:
            break
        i = rng.integers(0, len(train["expert"]), probe.batch)
        params, opt = step(params, opt, train[field][i], train["goal"][i], train["expert"][i])
    return {
        "curve": curve,
        "train": curve[-1]["train"],
        "held_out": curve[-1]["held_out"],
        "best_held_out": max(r["held_out"] for r in curve),
    }


def run(
    task: str,
    model: str,
    preset: str,
    probe: ProbeConfig,
    seed: int = 0,
    students=STUDENTS,
    expert: str | None = None,
    agent: dict | None = None,
    log=print,
) -> dict:
    """The probe of `model`'s backbone against the labels of `expert` (None: the preset's);
    `agent` overrides agent options (e.g. {"depth": True}: the features with the depth code)."""
    over = {"ppo.recipe": "dagger"} | ({"ppo.expert": expert} if expert else {})  # its env labels every state
    over |= {f"agent.{k}": v for k, v in (agent or {}).items()}
    run_cfg = run_config.resolve(task, model, preset, seed, over)
    cfg = run_cfg.agent
    if cfg.encoder == "none":
        raise cli.UsageError("--model must have a backbone (not blind)")
    algo = ppo.PPO(run_cfg.env, cfg, run_cfg.ppo)
    env_cfg = run_cfg.env
    frozen, backbone_name, _ = navigation.backbone(run_cfg, log)
    t0 = time.perf_counter()
    parts = [collect(algo, r, probe.rollouts, jax.random.PRNGKey(seed * 7919 + r)) for r in range(probe.rounds)]
    train = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    held_out = collect(algo, HELD_OUT_ROUND, probe.held_out_rollouts, jax.random.PRNGKey(seed * 7919 + HELD_OUT_ROUND))
    if "features" in students:
        train, held_out = (add_features(algo, frozen, d) for d in (train, held_out))
    mix = np.bincount(train["expert"], minlength=cfg.num_actions) / len(train["expert"])
    log(
        f"{len(train['expert']):,} expert-driven steps on {probe.rounds * env_cfg.pool.scenes} train scenes, "
        f"{len(held_out['expert']):,} held out on {env_cfg.pool.scenes} unseen ({time.perf_counter() - t0:.0f} s); "
        f"labels {np.round(mix, 3).tolist()}"
    )
    collect_s = time.perf_counter() - t0
    fits = {}
    for reads in students:
        t1 = time.perf_counter()
        fits[reads] = {
            **fit(cfg, reads, probe, train, held_out, algo, seed, log=log),
            "seconds": time.perf_counter() - t1,
        }
    return {
        "task": task,
        "model": model,
        "preset": preset,
        "seed": seed,
        "expert": run_cfg.ppo.expert,
        "probe": dataclasses.asdict(probe),
        "backbone": backbone_name,
        "steps": {"train": len(train["expert"]), "held_out": len(held_out["expert"])},
        "scenes": {"train": probe.rounds * env_cfg.pool.scenes, "held_out": env_cfg.pool.scenes},
        "label_mix": mix.tolist(),
        "majority": float(mix.max()),
        "students": fits,
        "timings": {"collect_s": collect_s, "total_s": time.perf_counter() - t0},
    }


def main():
    p = cli.parser("probe", __doc__.splitlines()[0])
    p.add_argument("--task", choices=("objectnav", "pointnav"), default="pointnav")
    p.add_argument("--model", choices=[m for m in config.MODELS if m != "blind"], default="spikingnav")
    p.add_argument("--students", nargs="+", choices=STUDENTS, default=list(STUDENTS))
    p.add_argument(
        "--expert", choices=envs.config.EXPERT_NAMES, default=None, help="the teacher (default: the preset's)"
    )
    cli.add_fields(p, "--agent", "spikenav_jax.config.AgentConfig", "any agent option, e.g. depth=true")
    for f in ("rounds", "rollouts", "iters"):
        p.add_argument(f"--{f}", type=int, default=None, help=f"default: the preset's {f}")
    args = p.parse_args()
    preset = cli.resolve_preset(args)
    over = {f: getattr(args, f) for f in ("rounds", "rollouts", "iters") if getattr(args, f) is not None}
    for name, value in over.items():
        if value < 1:
            raise cli.UsageError(f"--{name} must be an integer >= 1, got {value}")
    probe = dataclasses.replace(PRESETS[preset], **over)
    out = args.out or cli.default_out("probe", args.task, args.model, preset, f"seed{args.seed}")
    agent = cli.field_overrides(args.agent, config.AgentConfig, "--agent")
    students = tuple(dict.fromkeys(args.students))
    results = run(args.task, args.model, preset, probe, args.seed, students, args.expert, agent)
    print(f"\nagreement with the expert (majority label {results['majority']:.3f}):")
    for reads, row in results["students"].items():
        print(
            f"  {reads:<8} {row['held_out']:.3f} held out (best {row['best_held_out']:.3f}), "
            f"{row['train']:.3f} on its own steps"
        )
    config_out = {"probe": probe, "task": args.task, "model": args.model, "expert": args.expert, "agent": agent}
    cli.finish(args, out, config_out, results)


if __name__ == "__main__":
    cli.main_guard(main)
