"""How a trained agent behaves on the evaluation episodes: what it does, where it gets to,
when it calls End, and how far it agrees with the shortest-path follower on its own states.

    python -m experiments.behaviour RUN [RUN ...]   # a finished job's folder (runs/ or results/)

Each run's agent (its configuration rebuilt from its config.json, its final weights) plays
its evaluation's clean episodes (`run.eval`: split, episodes, sampled or greedy) with the
main job's key, so the episodes and the SR are those of its clean evaluation. Every step
records the action probabilities, whether End would succeed there ("a success state":
PointNav within the success distance, ObjectNav a target in success view) and the
follower's action for that state (the world's own shortest path, which knows the map: the
label the default recipe imitates). Reported per run, in results.json and printed:

- failures: episodes lost by a wrong End and by running out of steps, the median step and
  distance to the goal of the wrong Ends;
- the action mix of the agent and of the follower on the same states, and their agreement
  (the argmax's and the executed action's);
- reach: the fraction of episodes that ever stand in a success state, how many of those
  are won, the fraction of steps spent in one;
- End's calibration: the mean End probability in success states and elsewhere, and the
  ranking AUC between them (0.5: End does not tell the two apart).
"""

from __future__ import annotations

import functools
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from envs import oracle
from envs.episodes import eval_set
from envs.tasks import ACTION_NAMES, END, ROTATE_LEFT, ROTATE_RIGHT, NavEnv
from experiments import cli, navigation
from spikenav_jax import agents, episode_loop, evaluate


def auc(positive: np.ndarray, negative: np.ndarray) -> float | None:
    """P(a positive scores above a negative), ties counted half (the Mann-Whitney U over
    |P| |N|); None when either side is empty."""
    if len(positive) == 0 or len(negative) == 0:
        return None
    neg = np.sort(negative)
    below = np.searchsorted(neg, positive, "left")
    at_or_below = np.searchsorted(neg, positive, "right")
    return float((below + 0.5 * (at_or_below - below)).sum() / (len(positive) * len(negative)))


def summarise(rec: dict, result: dict, num_actions: int) -> dict:
    """The behaviour of E episodes from their step records (T, E) (`action` int, `probs`
    (T, E, A), `reached` and `live` bool, `label` int: the follower's action) and their
    final metrics (E,) (`success`, `episode_length`, `distance_to_goal` metres). A live
    step is one taken before its episode ended (the step that ends it included)."""
    live, reached = rec["live"], rec["reached"] & rec["live"]
    action, label = rec["action"], rec["label"]
    success = np.asarray(result["success"]) > 0
    n_live = live.sum(0)
    last = action[np.maximum(n_live - 1, 0), np.arange(live.shape[1])]
    wrong_end = ~success & (last == END) & (n_live > 0)
    out_of_steps = ~success & ~wrong_end
    ever = reached.any(0)
    p_end = rec["probs"][..., END]
    mix = lambda a: {ACTION_NAMES[i]: float(np.mean(a[live] == i)) for i in range(num_actions)}
    median = lambda x: float(np.median(x)) if len(x) else None
    return {
        "episodes": int(live.shape[1]),
        "sr": float(success.mean()),
        "failures": {"wrong_end": int(wrong_end.sum()), "out_of_steps": int(out_of_steps.sum())},
        "wrong_end_step_median": median(np.asarray(result["episode_length"])[wrong_end]),
        "wrong_end_distance_median_m": median(np.asarray(result["distance_to_goal"])[wrong_end]),
        "actions": mix(action),
        "follower_actions": mix(label),
        "agreement_argmax": float(np.mean(rec["probs"].argmax(-1)[live] == label[live])),
        "agreement_executed": float(np.mean(action[live] == label[live])),
        "reach": {
            "episodes": float(ever.mean()),
            "won_of_reached": float(success[ever].mean()) if ever.any() else None,
            "steps": float(reached.sum() / live.sum()),
        },
        "end": {
            "p_in_success_states": float(p_end[reached].mean()) if reached.any() else None,
            "p_elsewhere": float(p_end[live & ~reached].mean()),
            "auc": auc(p_end[reached], p_end[live & ~reached]),
        },
    }


@functools.lru_cache(maxsize=8)
def _player(cfg, env_cfg, greedy: bool):
    """A jitted fn(pool, key, args) -> (final metrics (E,), step records (T, E, ...)): the
    agent (`trained_policy`'s args) plays every episode of `pool` clean for the episode
    length, the follower labelling each state it meets."""
    env = NavEnv(env_cfg, pool=None)
    logits_of = evaluate.agent_logits(cfg)
    follower = jax.vmap(oracle.action, in_axes=(None, 0, 0))

    def bind(args):
        def step(state, carry, first, k_img, k_act):
            del k_img  # clean: nothing to corrupt
            agent_carry, turning = carry  # turning: the follower's turn under way (+1 left, -1 right)
            nav = state.pipeline_state
            label = follower(env, nav, jnp.where(first, 0, turning))
            agent_carry, logits = logits_of(args, agent_carry, state.obs, first)
            action = jnp.argmax(logits, -1) if greedy else jax.random.categorical(k_act, logits)
            turning = jnp.where(action == ROTATE_LEFT, 1, jnp.where(action == ROTATE_RIGHT, -1, 0)).astype(jnp.int32)
            out = {"probs": jax.nn.softmax(logits), "reached": jax.vmap(env.reached)(nav), "label": label}
            carry = (agents.noted(cfg, agent_carry, action), turning)
            return jax.vmap(env.step)(state, action), carry, {**out, "action": action}

        return step

    def record(before, after, out):
        return {**out, "live": ~before.ended}

    @jax.jit
    def play(pool, key, args):
        init = lambda b: (agents.initial_carry(cfg, b), jnp.zeros((b,), jnp.int32))
        start = episode_loop.start(env, pool, key, init)
        end, rec = episode_loop.recorded(bind(args), start, env_cfg.task.max_steps, record, evaluation_keys=True)
        return end.result, rec

    return play


def behaviour(run_dir: Path, log=print) -> dict:
    """The behaviour summary (`summarise`) of the run in `run_dir`, with what it ran."""
    run, trained = navigation.load_trained(run_dir, log)
    env_cfg = evaluate.condition_env(trained.env_cfg, "clean")
    pool = evaluate.subset(eval_set(trained.env_cfg, run.eval.split), run.eval.episodes_per_scene)
    policy = evaluate.trained_policy(trained.agent_cfg, trained.params, trained.frozen, run.eval.greedy)
    play = _player(trained.agent_cfg, env_cfg, run.eval.greedy)
    result, rec = jax.device_get(play(pool, navigation.eval_rng(run.seed), policy.args))
    summary = summarise(rec, result, env_cfg.task.num_actions)
    return {
        "run": str(run_dir),
        "task": run.task,
        "model": run.model,
        "expert": run.ppo.expert,
        "split": run.eval.split,
        "greedy": run.eval.greedy,
        **summary,
    }


def lines(b: dict) -> list[str]:
    """A run's summary as a few readable lines."""
    pct = lambda x: "n/a" if x is None else f"{100 * x:.1f}%"
    num = lambda x, f="{:.3f}": "n/a" if x is None else f.format(x)
    f, r, e = b["failures"], b["reach"], b["end"]
    mix = lambda m: "  ".join(f"{k} {v:.2f}" for k, v in m.items())
    return [
        f"{b['run']}: {b['model']} on {b['task']} (expert {b['expert']}), {b['episodes']} {b['split']} episodes, "
        f"{'greedy' if b['greedy'] else 'sampled'} actions, SR {b['sr']:.3f}",
        f"  failures: {f['wrong_end']} wrong End (median step {num(b['wrong_end_step_median'], '{:.0f}')}, "
        f"{num(b['wrong_end_distance_median_m'], '{:.2f}')} m from the goal), {f['out_of_steps']} out of steps",
        f"  actions:  {mix(b['actions'])}",
        f"  follower: {mix(b['follower_actions'])}",
        f"  agreement with the follower: argmax {b['agreement_argmax']:.3f}, executed {b['agreement_executed']:.3f}",
        f"  reach: {pct(r['episodes'])} of the episodes stand in a success state ({pct(r['won_of_reached'])} of "
        f"them won), {pct(r['steps'])} of the steps",
        f"  End: P {num(e['p_in_success_states'], '{:.4f}')} in success states, {e['p_elsewhere']:.4f} "
        f"elsewhere, AUC {num(e['auc'])}",
    ]


def main():
    p = cli.parser("behaviour", __doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path, help="finished main-job run folders (runs/... or results/...)")
    args = p.parse_args()
    for run_dir in args.runs:  # refuse a bad folder before any work
        if not (run_dir / "config.json").exists():
            raise cli.UsageError(f"{run_dir} is not a finished run (no config.json)")
    found = [behaviour(run_dir) for run_dir in args.runs]
    for b in found:
        print("\n".join(lines(b)))
    out = args.out or cli.default_out("behaviour", *(d.name for d in args.runs[:1]))
    cli.finish(args, out, {"runs": [str(d) for d in args.runs]}, {"runs": found})


if __name__ == "__main__":
    cli.main_guard(main)
