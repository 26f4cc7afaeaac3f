"""The main job, shared by `experiments.objectnav` and `experiments.pointnav`: pretrain or
load the backbone, train with PPO (progress, checkpoints, resumable), evaluate clean and
under the seven corruptions beside a random and a blind agent, write results and figures.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

import envs
from envs import corruptions
from envs.episodes import eval_set
from experiments import keep
from experiments.common import cli, figures, job_results
from spikenav_jax import agents, config, run_config
from spikenav_jax.evaluation import evaluate
from spikenav_jax.run_config import RunConfig
from spikenav_jax.training import checkpoints, distributed, loop, ppo, pretrain


@dataclasses.dataclass
class Trained:
    agent_cfg: config.AgentConfig
    env_cfg: envs.EnvConfig
    ppo_cfg: ppo.PPOConfig
    params: dict
    frozen: dict
    curve: list
    timings: dict
    fingerprint: str
    backbone: str | None  # the frozen backbone checkpoint's name (None: the blind agent)


def backbone(run: RunConfig, log=print, pretrain_missing: bool = True) -> tuple[dict, str | None, float]:
    """The run's frozen backbone (`pretrain.obtain`: found, or pretrained now unless
    `pretrain_missing` is False, when a missing one raises `pretrain.NotPretrained`): (frozen
    variables, {} for the blind agent; the checkpoint's name, which hashes its
    pretraining, None for the blind agent; seconds spent pretraining)."""
    variables, info = pretrain.obtain(
        run.agent, run.preset, seed=0, log=log, pre=run.pretrain, pretrain_missing=pretrain_missing
    )
    frozen = agents.frozen_from_pretrained(variables) if variables is not None else {}
    return frozen, info["path"] and Path(info["path"]).name, info["pretrain_s"]


def fingerprint(run: RunConfig, backbone_name: str | None) -> str:
    """The identity of `run`'s checkpoints and kept weights: its configs and seed, the
    frozen backbone's checkpoint name (None: the blind agent) and how often the training
    pool is renewed."""
    return run.fingerprint(backbone_name, run.ppo.pool_chunks)


def evaluation_key(eval_cfg, pool) -> str:
    """What names a cached evaluation: the evaluation config and the episodes' ids."""
    return checkpoints.fingerprint(cli.to_jsonable(eval_cfg), np.asarray(pool.episode_id).tolist())


def eval_rng(seed: int) -> jax.Array:
    """The key of the main job's evaluation of a run of `seed`: every study that plays the
    same episodes with it makes the same draws (paired over episodes)."""
    return jax.random.PRNGKey(10_000 + seed)


def fit(run: RunConfig, frozen: dict, run_dir: Path, fp: str, resume: bool, log=print, on_milestone=None, **grid):
    """`loop.run` of `run` over its frozen backbone, the one trainer of the main job
    and the sweep: checkpoints in run_dir under the fingerprint `fp`, a new training pool every
    `ppo.pool_chunks` chunks, the params kept every `ppo.checkpoint_every` chunks (single
    runs; `on_milestone` called with each, `loop.run`); `grid` (leak=, threshold=: (G,)
    arrays) trains G points in one vmapped program."""
    c = run.ppo
    return loop.run(
        ppo.PPO(run.env, run.agent, c),
        frozen,
        seed=run.seed,
        run_dir=run_dir,
        resume=resume,
        fingerprint=fp,
        pool_every=c.pool_chunks,
        log=log,
        milestone_every=c.checkpoint_every,
        on_milestone=on_milestone,
        **grid,
    )


def params_template(agent_cfg: config.AgentConfig) -> dict:
    """The shape of an agent's trained params (the frozen backbone apart): what kept and
    checkpointed weights are read into."""
    return agents.split_frozen(agents.init_params(agent_cfg, jax.random.PRNGKey(0)))[0]


def train_agent(run: RunConfig, run_dir: Path, resume: bool, log=print, reuse_kept: bool = True, watch=None) -> Trained:
    """Trains (or resumes, or reloads a finished) `run`; checkpoints in run_dir. With
    no checkpoint in run_dir, a kept run of the same fingerprint (`experiments.keep`)
    gives the trained weights without training, unless `reuse_kept` is False (a study
    that needs the training's milestones, which a kept run does not hold). `watch(frozen)`
    gives the function each milestone is handed to as training goes (`loop.run`'s
    `on_milestone`)."""
    task, model, preset, seed = run.task, run.model, run.preset, run.seed
    agent_cfg, env_cfg, ppo_cfg = run.agent, run.env, run.ppo
    frozen, name, pretrain_s = backbone(run, log)
    fp = fingerprint(run, name)
    kept_dir = keep.find(task, model, preset, seed, world=run.world)
    if reuse_kept and resume and kept_dir is not None and checkpoints.latest(run_dir) is None:
        params = keep.final_params(kept_dir, fp, params_template(agent_cfg))
        if params is not None:
            curve = job_results.load(kept_dir).curve
            log(f"{model} on {task}: the trained weights of the kept run {kept_dir}")
            timings = {"pretrain_s": 0.0, "train_s": 0.0}
            return Trained(agent_cfg, env_cfg, ppo_cfg, params, frozen, curve, timings, fp, name)
        log(f"{model} on {task}: the kept run {kept_dir} was made by other code or configs; training")
    log(
        f"training {model} on {task}: {ppo_cfg.num_updates} updates of {ppo_cfg.num_envs} agents x "
        f"{ppo_cfg.rollout} steps ({ppo_cfg.num_updates * ppo_cfg.steps_per_update:,} env steps)"
    )
    result = fit(run, frozen, run_dir, fp, resume, log, on_milestone=watch(frozen) if watch else None)
    timings = {"pretrain_s": pretrain_s, **result.timings}
    params = jax.device_get(result.state.params)
    return Trained(agent_cfg, env_cfg, ppo_cfg, params, frozen, result.curve, timings, fp, name)


def load_trained(run_dir: Path, log=print) -> tuple[RunConfig, Trained]:
    """The run a finished job's folder holds (a runs/ folder or a kept one under
    results/): its configuration rebuilt from its config.json (`run_config.from_record`)
    and its final trained weights, loaded only when their fingerprint is the one the
    current code gives that configuration (else a UsageError)."""
    run_dir = Path(run_dir)
    if not (run_dir / "config.json").exists() or not (run_dir / "results.json").exists():
        raise cli.UsageError(f"{run_dir} is not a finished run (no config.json and results.json)")
    r = job_results.load(run_dir)
    record = json.loads((run_dir / "config.json").read_text())["config"]
    run = run_config.from_record(r.task, r.model, r.preset, r.seed, record)
    try:  # found, never pretrained here: a record may not say how it was
        frozen, name, _ = backbone(run, log, pretrain_missing=False)
    except pretrain.NotPretrained:
        raise cli.UsageError(
            f"{run_dir}: the backbone its config.json gives is not on this machine (pretrain it with "
            "python -m experiments.pretrain and the run's --pretrain options; records older than the "
            "pretraining's do not say how theirs was pretrained)"
        ) from None
    fp = fingerprint(run, name)
    params = keep.final_params(run_dir, fp, params_template(run.agent))
    if params is None:
        raise cli.UsageError(
            f"{run_dir}: its weights were made by other code or configs than its config.json gives today "
            "(or the folder holds no checkpoint)"
        )
    trained = Trained(run.agent, run.env, run.ppo, params, frozen, r.curve, r.timings, fp, name)
    return run, trained


def milestone_score(agent_cfg, env_cfg, frozen, params, update: int, run_dir: Path, pool, eval_cfg, key) -> dict:
    """A milestone's clean evaluation on `pool` with `key`: {sr, sr_ci, spl, spl_ci,
    episodes, outcomes}, cached in run_dir per evaluation config and episodes (and update),
    so each is played once whether during training or after it. `outcomes` is each
    episode's success as a string of 0s and 1s in the pool's order, so that milestones of
    runs evaluated on the same episodes can be compared paired (caches written before it
    was kept lack it)."""
    cache = Path(run_dir) / f"milestone_evals_{evaluation_key(eval_cfg, pool)}.json"
    done = json.loads(cache.read_text()) if cache.exists() else {}
    if str(update) not in done:
        policy = evaluate.trained_policy(agent_cfg, params, frozen, eval_cfg.greedy)
        runs = evaluate.run_conditions(policy, env_cfg, pool, ("clean",), key)
        row = evaluate.summarise(runs, eval_cfg.bootstrap, eval_cfg.ci)["clean"]
        done[str(update)] = {k: row[k] for k in ("sr", "sr_ci", "spl", "spl_ci", "episodes")}
        done[str(update)]["outcomes"] = "".join("1" if s else "0" for s in np.asarray(runs["clean"]["success"]))
        cli.write_json(cache, done)
    return done[str(update)]


def milestone_watch(run: RunConfig, run_dir: Path, pool, key):
    """`train_agent`'s `watch` for a job with `--val-curve`: each milestone evaluated clean
    on `pool` as training goes (`milestone_score`), its SR on the progress lines after it."""

    def watch(frozen):
        def on_milestone(params, meta):
            row = milestone_score(run.agent, run.env, frozen, params, meta["update"], run_dir, pool, run.eval, key)
            return f"val SR {row['sr']:.3f} at update {meta['update']}"

        return on_milestone

    return watch


def best_milestone(trained: Trained, run_dir: Path, rows: list[dict], log=print) -> tuple[Trained, dict]:
    """The policy a job with `--val-curve` keeps: the milestone of best val SR (the first of
    equals) among `rows` (`milestone_curve`), as (the trained agent with its params, the
    record {"update", "steps", "val_sr", "last_update", "last_val_sr"}); without
    milestones (a kept run's weights), the agent as it is and {}."""
    if not rows:
        return trained, {}
    best, last = max(rows, key=lambda r: r["sr"]), rows[-1]
    chosen = {
        "update": best["update"],
        "steps": best["steps"],
        "val_sr": best["sr"],
        "last_update": last["update"],
        "last_val_sr": last["sr"],
    }
    log(
        f"keeping the milestone of best val SR: update {best['update']} (SR {best['sr']:.3f}; "
        f"the last, update {last['update']}: {last['sr']:.3f})"
    )
    if best is last:
        return trained, chosen
    return dataclasses.replace(
        trained, params=checkpoints.load_milestone_at(run_dir, best["update"], trained.params)
    ), chosen


def milestone_curve(trained: Trained, run_dir: Path, pool, eval_cfg, key, log=print) -> list[dict]:
    """The evaluation SR against training: rows {update, steps, train_min, sr, sr_ci, spl,
    spl_ci, episodes}, one per milestone of the run in `run_dir` (its params every
    `ppo.checkpoint_every` chunks and at the end), each evaluated clean on `pool` with
    `key` (`milestone_score`: once, cached), so the last row is the final params' clean
    evaluation. A killed job goes on where it stopped."""
    rows = []
    for m in checkpoints.milestones(run_dir):
        params = checkpoints.load_milestone(m["path"], trained.params)
        args = (trained.agent_cfg, trained.env_cfg, trained.frozen, params, m["update"])
        row = milestone_score(*args, run_dir, pool, eval_cfg, key)
        log(f"  milestone {m['update']:5d} ({m['steps']:,} steps): SR {row['sr']:.3f}  SPL {row['spl']:.3f}")
        rows.append({"update": m["update"], "steps": m["steps"], "train_min": m["train_s"] / 60, **row})
    return rows


def blind_run_dir(run: RunConfig) -> Path:
    """Where the blind baseline of `run`'s world and budget trains: one per (task, preset,
    world, budget, seed); the world names the expert's labels and the episodes."""
    blind = run.for_model("blind")
    return Path("runs") / "baselines" / f"blind_{run.task}_{run.preset}_{blind.fingerprint()}"


def blind_baseline(run: RunConfig, eval_cfg, pool, key, log=print) -> dict:
    """The blind agent (goal sensor + GRU), trained with `run`'s world and PPO budget once
    per (task, preset, world, budget, seed) in runs/baselines/ (a finished training is
    reloaded); returns its clean per-episode metrics on `pool` (cached per evaluation config)."""
    run_dir = blind_run_dir(run)
    episodes = evaluation_key(eval_cfg, pool)
    cached = run_dir / f"episodes_{episodes}.json"
    if cached.exists():
        log(f"blind baseline: cached in {run_dir}")
        return {k: np.asarray(v) for k, v in json.loads(cached.read_text()).items()}
    trained = train_agent(run.for_model("blind"), run_dir, resume=True, log=log)
    policy = evaluate.trained_policy(trained.agent_cfg, trained.params, {}, eval_cfg.greedy)
    runs = evaluate.run_conditions(policy, trained.env_cfg, pool, ("clean",), key, log=log)
    cli.write_json(cached, runs["clean"])
    return runs["clean"]


def evaluate_split(trained: Trained, eval_cfg, split: str, conditions, key, greedy: bool, log=print):
    """(pool, per-episode runs, table) of the trained policy on `split`'s fixed episodes
    (`eval_cfg.episodes_per_scene` of each scene) under `conditions`, with `key`."""
    pool = evaluate.subset(eval_set(trained.env_cfg, split), eval_cfg.episodes_per_scene)
    policy = evaluate.trained_policy(trained.agent_cfg, trained.params, trained.frozen, greedy)
    runs = evaluate.run_conditions(policy, trained.env_cfg, pool, conditions, key, eval_cfg.severity, log=log)
    return pool, runs, evaluate.summarise(runs, eval_cfg.bootstrap, eval_cfg.ci)


def baselines_on(run: RunConfig, trained: Trained, eval_cfg, pool, key, log=print) -> tuple[dict, dict]:
    """The random and the blind agent on `pool`, clean, with `key`: ({name: score row},
    {name: per-episode metrics})."""
    rand = evaluate.run_conditions(
        evaluate.random_policy(run.agent.num_actions), trained.env_cfg, pool, ("clean",), key, log=log
    )["clean"]
    runs = {"random": rand, "blind": blind_baseline(run, eval_cfg, pool, key, log=log)}
    rows = {
        name: evaluate.summarise({"clean": m}, eval_cfg.bootstrap, eval_cfg.ci)["clean"] for name, m in runs.items()
    }
    return rows, runs


def held_out(run: RunConfig, trained: Trained, key, baselines: bool = True, log=print) -> tuple[dict, dict]:
    """The policy on the test split, which nothing is chosen on: sampled actions clean and
    under the seven corruptions, argmax actions clean, and (with `baselines`) the random
    and blind agents clean, all on the same episodes with `key`. Returns (the results'
    sections {"test", "test_greedy", "test_baselines"}: score rows as in "eval"; the
    episodes' record {"episode_id", "runs", "greedy", "baselines"}: per-episode metrics)."""
    eval_cfg = run.eval
    log(f"evaluating on the test split ({eval_cfg.episodes_per_scene or 'all'} episodes a scene)")
    pool, runs, table = evaluate_split(trained, eval_cfg, "test", evaluate.CONDITIONS, key, False, log)
    _, greedy_runs, greedy = evaluate_split(trained, eval_cfg, "test", ("clean",), key, True, log)
    rows, base_runs = baselines_on(run, trained, eval_cfg, pool, key, log) if baselines else ({}, {})
    sections = {"test": table, "test_greedy": greedy, "test_baselines": rows}
    record = {"episode_id": np.asarray(pool.episode_id), "runs": runs, "greedy": greedy_runs, "baselines": base_runs}
    return sections, record


def add_arguments(p) -> None:
    p.add_argument("--model", choices=config.MODELS, default="spikingnav")
    cli.add_world(p)
    p.add_argument("--steps", type=int, default=None, help="env steps to train (default: the preset's)")
    p.add_argument("--num-envs", type=int, default=None, help="parallel agents (default: the preset's)")
    p.add_argument(
        "--recipe",
        choices=ppo.RECIPES,
        default=None,
        help="dagger: imitation of the expert, then PPO; ppo: the paper's "
        "(default: the preset's; dagger at smoke and cpu, ppo at paper)",
    )
    p.add_argument(
        "--expert",
        choices=envs.config.EXPERT_NAMES,
        default=None,
        help="dagger's teacher: shortest (the shortest-path follower), optimistic (PointNav: "
        "the shortest path on the map as seen), bug (PointNav: heads for the goal, follows the "
        "walls it meets) or search (ObjectNav: sweeps the rooms it has not seen); default: the preset's",
    )
    cli.add_fields(p, "--ppo", "spikenav_jax.training.ppo.PPOConfig", "any other PPO option, e.g. reach_coef=1.0")
    cli.add_fields(p, "--agent", "spikenav_jax.config.AgentConfig", "any agent option, e.g. depth=true (RGB-D)")
    cli.add_fields(p, "--env", "envs.config.TaskConfig", "any task option, e.g. expert_end=sighted")
    cli.add_fields(
        p,
        "--pretrain",
        "spikenav_jax.training.pretrain.PretrainConfig",
        "the frozen backbone's pretraining, e.g. steps=3000 (a backbone not yet pretrained so is pretrained first)",
    )
    p.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in --out")
    p.add_argument("--leak", type=float, default=None, help="the SPN's leak, in (0, 1)")
    p.add_argument("--threshold", type=float, default=None, help="the SPN's threshold, > 0")
    p.add_argument(
        "--greedy",
        action="store_true",
        default=None,
        help="evaluate with argmax actions (default: the preset's, sampled)",
    )
    p.add_argument(
        "--split", choices=evaluate.SPLITS, default=None, help="evaluation episodes (default: the preset's, val)"
    )
    p.add_argument("--no-baselines", action="store_true", help="skip the random and blind agents")
    p.add_argument(
        "--val-curve",
        action="store_true",
        help="also evaluate every milestone (the params every ppo.checkpoint_every chunks) clean on the same "
        "episodes: the evaluation SR against training, in results.json and training_curve.png",
    )
    g = p.add_argument_group("several processes (training data parallel across them; process 0 evaluates)")
    g.add_argument(
        "--coordinator",
        metavar="HOST:PORT",
        default=None,
        help="process 0's address, the same for every process; or auto (the cluster's environment)",
    )
    g.add_argument("--num-processes", type=int, default=None, metavar="N")
    g.add_argument("--process-id", type=int, default=None, metavar="I", help="this process, in [0, N)")


def run_path(task: str, model: str, preset: str, seed: int, world: str = "standard") -> Path:
    """Where the main job puts a run by default, and where the studies look for it."""
    return cli.default_out(cli.in_world(task, world), model, preset, f"seed{seed}")


def job(
    run: RunConfig, out: Path, *, resume: bool = False, baselines: bool = True, val_curve: bool = False, log=print
) -> job_results.JobResults | None:
    """Train (or resume) `run`, evaluate it as `run.eval` says, clean and under the
    corruptions (beside the random and blind agents unless `baselines` is off), then on
    the test split (`held_out`); write results.json, episodes.json (per-episode metrics of
    every condition, for paired comparisons) and the figures into `out`. With
    `val_curve`, every milestone is evaluated clean on the val episodes as training goes
    (its SR on the progress lines), and the policy evaluated and kept is the milestone of
    best val SR (`best_milestone`; results "chosen"), the last one's test SR beside it
    ("test_last"). Returns the results."""
    t_start = time.perf_counter()
    started = cli.provenance()
    task, model, preset, seed, agent_cfg = run.task, run.model, run.preset, run.seed, run.agent
    eval_cfg = run.eval
    key = eval_rng(seed)
    pool = evaluate.subset(eval_set(run.env, eval_cfg.split), eval_cfg.episodes_per_scene)
    watch = milestone_watch(run, out, pool, key) if val_curve else None
    try:
        trained = train_agent(run, out, resume, log=log, watch=watch)
    except loop.TrainingDiverged as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(1) from None
    if baselines and distributed.active():  # the group trains the blind baseline too; process 0 reloads it
        train_agent(run.for_model("blind"), blind_run_dir(run), True, log=log)
    distributed.leave()  # a group trains together; process 0 alone evaluates and writes
    if not distributed.primary():
        log(f"process {jax.process_index()}: training done; process 0 evaluates and writes {out}")
        return None
    train_steps_s = (
        trained.curve[-1]["steps"] / max(trained.timings["train_s"], 1e-9) if trained.timings["train_s"] > 0 else None
    )

    timings = dict(trained.timings)
    milestones, chosen, last = [], {}, trained
    if val_curve:
        t0 = time.perf_counter()
        log("the milestones, clean (evaluated as training went, else now)")
        milestones = milestone_curve(trained, out, pool, eval_cfg, key, log=log)
        trained, chosen = best_milestone(trained, out, milestones, log)
        timings["val_curve_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    log(
        f"evaluating on the {eval_cfg.split} episodes ({'greedy' if eval_cfg.greedy else 'sampled'} actions), "
        f"clean and under {len(corruptions.ALL)} corruptions at severity {eval_cfg.severity}"
    )
    _, runs, table = evaluate_split(trained, eval_cfg, eval_cfg.split, evaluate.CONDITIONS, key, eval_cfg.greedy, log)
    timings["eval_s"] = time.perf_counter() - t0

    found = {}
    if baselines:
        t0 = time.perf_counter()
        found, _ = baselines_on(run, trained, eval_cfg, pool, key, log)
        timings["baselines_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    test, test_record = held_out(run, trained, key, baselines, log)
    if chosen and chosen["update"] != chosen["last_update"]:  # the last policy's test SR, beside the chosen one's
        test["test_last"] = evaluate_split(last, eval_cfg, "test", ("clean",), key, False, log)[2]
    timings["test_s"] = time.perf_counter() - t0
    timings["total_s"] = time.perf_counter() - t_start

    ci = lambda row, m: f"{row[m]:.3f} [{row[m + '_ci'][0]:.3f}, {row[m + '_ci'][1]:.3f}]"
    log(f"\n{model} on {task} ({preset}, seed {seed}, {trained.curve[-1]['steps']:,} steps):")
    for split, rows, base in ((eval_cfg.split, table, found), ("test", test["test"], test["test_baselines"])):
        log(f" {split}:")
        for cond, row in list(rows.items()) + [(f"[{k}]", v) for k, v in base.items()]:
            log(f"  {cond:<16} SR {ci(row, 'sr')}   SPL {ci(row, 'spl')}")
    log(f"  {'clean, argmax':<16} SR {ci(test['test_greedy']['clean'], 'sr')}")
    log("  times: " + ", ".join(f"{k} {v:.0f} s" for k, v in timings.items()))

    out.mkdir(parents=True, exist_ok=True)
    title = f"{model} {cli.in_world(task, run.world)} ({preset}, seed {seed})"
    figures.training_curve(trained.curve, out / "training_curve.png", title, milestones)
    figures.robustness(table, found, out / "robustness.png", title)
    cli.write_json(
        out / "episodes.json", {"episode_id": np.asarray(pool.episode_id), "runs": runs, "test": test_record}
    )
    score = lambda rows: {name: job_results.Score.from_json(row) for name, row in rows.items()}
    results = job_results.JobResults(
        task=task,
        model=model,
        preset=preset,
        seed=seed,
        split=eval_cfg.split,
        greedy=eval_cfg.greedy,
        corruptions_version=corruptions.VERSION,
        leak=agent_cfg.leak,
        threshold=agent_cfg.threshold,
        eval=score(table),
        baselines=score(found),
        env_steps=trained.curve[-1]["steps"],
        train_steps_per_s=train_steps_s,
        timings=timings,
        curve=trained.curve,
        figures=["training_curve.png", "robustness.png"],
        val_curve=milestones,
        chosen=chosen,
        world=run.world,
        **{name: score(rows) for name, rows in test.items()},
    )
    cli.finish(
        None,
        out,
        run_config.record(run, trained.backbone),
        results.to_json(),
        log=log,
        started=started,
    )
    return results


def finished(task: str, model: str, preset: str, seed: int) -> Path | None:
    """The folder with the results of the main job's run of `model`: runs/ when it has
    them, else the kept run under results/ (`experiments.keep`), else None."""
    out = run_path(task, model, preset, seed)
    if (out / "results.json").exists() and (out / "episodes.json").exists():
        return out
    return keep.find(task, model, preset, seed)


def obtain(task: str, model: str, preset: str, seed: int, log=print) -> tuple[job_results.JobResults, dict]:
    """(results, per-episode runs) of the main job's run of `model`, from runs/ when it is
    there (a finished job), else trained and evaluated now (without the baselines) at the
    evaluation preset's settings. A run evaluated otherwise (test split, greedy) is refused:
    studies compare runs on the same episodes. One evaluated on other episodes of the split
    (an older preset's count), or under an older version of the corruptions, is evaluated
    again (from its checkpoint), on the preset's episodes with the current corruptions."""
    out = run_path(task, model, preset, seed)
    run = run_config.resolve(task, model, preset, seed)
    want = run.eval
    found = finished(task, model, preset, seed)
    if found is not None:
        results = job_results.load(found)
        if (results.split, results.greedy) != (want.split, want.greedy):
            raise cli.UsageError(
                f"{out} was evaluated on split {results.split!r} with greedy="
                f"{results.greedy}; the studies need {want.split!r}, greedy={want.greedy}"
            )
        env_cfg = run.env
        ids = np.asarray(evaluate.subset(eval_set(env_cfg, want.split), want.episodes_per_scene).episode_id)
        saved = np.asarray(json.loads((found / "episodes.json").read_text())["episode_id"])
        version = results.corruptions_version
        same_episodes = np.array_equal(saved, ids)
        if not same_episodes or version != corruptions.VERSION:
            why = (
                f"under corruptions version {version}, the current is {corruptions.VERSION}"
                if same_episodes
                else f"on {len(saved)} episodes, the preset's are {len(ids)}"
            )
            log(f"{model} on {task}: {found} was evaluated {why}; evaluating it again")
            results = job(run, out, resume=True, baselines=bool(results.baselines), log=log)
            found = out
        else:
            log(f"{model} on {task}: found {found}")
    else:
        log(f"{model} on {task}: no finished run in {out}; running it")
        results = job(run, out, resume=True, baselines=False, log=log)
        found = out
    saved = json.loads((found / "episodes.json").read_text())
    runs = {c: {k: np.asarray(v) for k, v in m.items()} for c, m in saved["runs"].items()}
    return results, {"episode_id": np.asarray(saved["episode_id"]), "runs": runs}


def main(task: str, doc: str) -> None:
    p = cli.parser(task, doc)
    add_arguments(p)
    args = p.parse_args()
    if args.coordinator is not None:
        distributed.initialize(args.coordinator, args.num_processes, args.process_id)
    elif args.num_processes is not None or args.process_id is not None:
        raise cli.UsageError("--num-processes and --process-id go with --coordinator HOST:PORT")
    with distributed.failures_end_the_run():
        _main(task, args)


def _main(task: str, args) -> None:
    preset = cli.resolve_preset(args)
    for name in ("steps", "num_envs"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise cli.UsageError(f"--{name.replace('_', '-')} must be an integer >= 1, got {value}")
    agent_over = {
        **cli.field_overrides(args.agent, config.AgentConfig, "--agent"),
        **{k: v for k, v in (("leak", args.leak), ("threshold", args.threshold)) if v is not None},
    }
    over = {
        **cli.field_overrides(args.ppo, ppo.PPOConfig, "--ppo"),
        **{
            k: v
            for k, v in (
                ("total_steps", args.steps),
                ("num_envs", args.num_envs),
                ("recipe", args.recipe),
                ("expert", args.expert),
            )
            if v is not None
        },
    }
    env_over = cli.field_overrides(args.env, envs.config.TaskConfig, "--env")
    pretrain_over = cli.field_overrides(args.pretrain, pretrain.PretrainConfig, "--pretrain")
    if "task" in env_over:
        raise cli.UsageError("--env task: the task is the command's (python -m experiments.pointnav / objectnav)")
    if "expert" in env_over:
        raise cli.UsageError("--env expert: the teacher is set by --expert")
    dotted = {
        **{f"env.{k}": v for k, v in env_over.items()},
        **{f"agent.{k}": v for k, v in agent_over.items()},
        **{f"ppo.{k}": v for k, v in over.items()},
        **{f"pretrain.{k}": v for k, v in pretrain_over.items()},
        **{f"eval.{k}": v for k, v in (("split", args.split), ("greedy", args.greedy)) if v is not None},
    }
    run = run_config.resolve(task, args.model, preset, args.seed, dotted, args.world)  # bad values exit 2 first
    out = args.out or run_path(task, args.model, preset, args.seed, args.world)
    if checkpoints.latest(out) is not None and not args.resume:
        raise cli.UsageError(f"--out {out} already holds a run; pass --resume to continue it, or choose another --out")
    results = job(run, out, resume=args.resume, baselines=not args.no_baselines, val_curve=args.val_curve)
    if args.json and results:
        print(json.dumps(cli.to_jsonable(results.to_json()), separators=(",", ":")))
