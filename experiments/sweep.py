"""The SPN's leak/threshold sweep: one SpikingNav per grid point, trained side by side in
one vmapped program, each evaluated clean and under the seven corruptions.

    python -m experiments.sweep --task pointnav --leak 0.25 0.5 0.75 --threshold 0.5 1.0 1.5

Every grid point trains from the same seed (common random numbers: the points differ
only in the SPN's constants) for the preset's budget (`cpu`: 327,680 env steps a point,
where the default recipe reaches 0.8 of its full-budget val SR on PointNav), each
evaluated on the test split (`--split`). Points are
trained in groups of `--group` (default: the whole grid in one program; smaller groups
bound the memory), split over the local devices when there are several. Resumable: a
point with a result in `points/` is never redone, and a group killed mid-training
continues from its last checkpoint. A point the kept sweep of the same task, preset and
seed holds (results/studies/sweep/..., `python -m experiments.keep OUT`), made under the
same settings, is taken from it instead of trained: a grid grows over several runs, each
kept as it finishes (`--leak 0.25` today, the whole grid tomorrow).

Writes sweep.csv (one row a point), heatmaps.png (clean SR, corrupted SR, retention
R = SR_corrupted / SR_clean, and the SPN's spike rate over the last 10% of training),
points/NAME.json (each point's record: its curve, evaluation, settings and seconds),
results.json (the same matrices, and the grid's training and evaluation time, summed
over its points wherever they were made).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import jax
import numpy as np

from envs import corruptions
from envs.episodes import eval_set
from experiments import keep
from experiments.common import cli, figures, markdown, navigation
from spikenav_jax import presets, run_config
from spikenav_jax.evaluation import evaluate
from spikenav_jax.run_config import RunConfig
from spikenav_jax.training import ppo

STEPS = presets.SWEEP_STEPS  # env steps a point (None: the PPO preset's)
METRICS = ("clean_sr", "corrupted_sr", "retention", "spike_rate")
TITLES = {
    "clean_sr": "clean SR",
    "corrupted_sr": "corrupted SR (avg of 7)",
    "retention": "retention SR_corr / SR_clean",
    "spike_rate": "SPN spike rate",
}


def point_name(leak: float, threshold: float) -> str:
    return f"leak{leak:g}_threshold{threshold:g}"


def spike_rate(curve: list[dict], tail: float = 0.1) -> float:
    """Mean SPN firing rate over the last `tail` of training's updates."""
    rows = curve[-max(1, int(len(curve) * tail)) :]
    return float(np.mean([r["spike_rate"] for r in rows]))


def retention(clean: float, corrupted: float) -> float | None:
    """R_ret = P_corrupt / P_clean (None when the clean SR is 0: undefined)."""
    return corrupted / clean if clean > 0 else None


def train_group(run: RunConfig, points: list[tuple[float, float]], out: Path, log=print):
    """Trains `run` (SpikingNav) at each of `points` (leak, threshold) in one vmapped
    program (checkpointed in out/groups/); returns (agent config, env config, frozen
    backbone, training Result)."""
    agent_cfg, env_cfg, ppo_cfg = run.agent, run.env, run.ppo
    frozen, name, _ = navigation.backbone(run, log)
    fp = run.fingerprint(name, points)
    leak, threshold = (np.array([p[i] for p in points], np.float32) for i in (0, 1))
    log(
        f"training {len(points)} SpikingNavs side by side: {ppo_cfg.num_updates} updates of "
        f"{ppo_cfg.num_envs} agents x {ppo_cfg.rollout} steps each"
    )
    result = navigation.fit(run, frozen, out / "groups" / fp, fp, True, log, leak=leak, threshold=threshold)
    return agent_cfg, env_cfg, frozen, result


def evaluate_point(agent_cfg, env_cfg, params, frozen, leak, threshold, eval_cfg, pool, key, log=print) -> dict:
    """Clean and corrupted SR/SPL of one trained point (every point shares the compiled
    episode program: weights and constants are its inputs)."""
    policy = evaluate.trained_policy(agent_cfg, params, frozen, eval_cfg.greedy, leak=leak, threshold=threshold)
    runs = evaluate.run_conditions(policy, env_cfg, pool, evaluate.CONDITIONS, key, eval_cfg.severity, log=log)
    return evaluate.summarise(runs, eval_cfg.bootstrap, eval_cfg.ci)


def matrices(rows: list[dict], leaks, thresholds) -> dict:
    """{metric: (len(leaks), len(thresholds)) nested lists, None where undefined}."""
    at = {(r["leak"], r["threshold"]): r for r in rows}
    return {m: [[at[(l, t)][m] for t in thresholds] for l in leaks] for m in METRICS}


def pending_points(
    grid: list[tuple[float, float]], out: Path, settings: str, kept: Path | None = None, log=print
) -> list[tuple[float, float]]:
    """The grid points without a result in out/points/; a result made under other
    settings there is refused (one sweep folder never mixes two). A point that the kept
    sweep `kept` holds under the same settings is first copied into out/points/ (a kept
    point made under other settings is stale: it is trained again)."""
    pending, reused = [], []
    for pt in grid:
        path = out / "points" / f"{point_name(*pt)}.json"
        found = kept / "points" / path.name if kept is not None else None
        if not path.exists() and found is not None and found.exists():
            row = json.loads(found.read_text())
            if row.get("settings") == settings:
                cli.write_json(path, row)
                reused.append(pt)
        if not path.exists():
            pending.append(pt)
        elif json.loads(path.read_text()).get("settings") != settings:
            raise cli.UsageError(
                f"--out {out} holds a sweep made with other settings ({path.name}); choose another --out"
            )
    if reused:
        log(f"{len(reused)} grid point(s) taken from the kept sweep {kept}")
    return pending


def point_row(
    leak, threshold, curve: list[dict], diverged_at, settings: str, table: dict | None, seconds: dict
) -> dict:
    """One point's record (points/NAME.json): its curve, its share of its group's
    training time and its evaluation time (`seconds`: {"train_s", "eval_s"}) and, unless
    it diverged (`table` None), its clean and corrupted SR/SPL with CIs and the retention."""
    row = {
        "leak": leak,
        "threshold": threshold,
        "diverged_at": diverged_at,
        "env_steps": curve[-1]["steps"] if curve else 0,
        "curve": curve,
        "settings": settings,
        **seconds,
        **dict.fromkeys(("clean_sr", "corrupted_sr", "clean_spl", "corrupted_spl", "retention", "eval"), None),
        "clean_sr_ci": [None, None],
        "corrupted_sr_ci": [None, None],
        "spike_rate": spike_rate(curve) if curve else None,
    }
    if table is not None:
        row.update(
            clean_sr=table["clean"]["sr"],
            clean_sr_ci=table["clean"]["sr_ci"],
            corrupted_sr=table["avg"]["sr"],
            corrupted_sr_ci=table["avg"]["sr_ci"],
            clean_spl=table["clean"]["spl"],
            corrupted_spl=table["avg"]["spl"],
            retention=retention(table["clean"]["sr"], table["avg"]["sr"]),
            eval=table,
        )
    return row


COLUMNS = (
    "leak",
    "threshold",
    "clean_sr",
    "clean_sr_lo",
    "clean_sr_hi",
    "corrupted_sr",
    "corrupted_sr_lo",
    "corrupted_sr_hi",
    "clean_spl",
    "corrupted_spl",
    "retention",
    "spike_rate",
    "env_steps",
    "diverged_at",
)


def write_csv(path: Path, rows: list[dict]) -> None:
    """sweep.csv: one row a point in `COLUMNS`' order, blank where undefined or diverged."""
    blank = lambda v: "" if v is None else v
    cells = lambda r: (
        r["leak"],
        r["threshold"],
        r["clean_sr"],
        *r["clean_sr_ci"],
        r["corrupted_sr"],
        *r["corrupted_sr_ci"],
        r["clean_spl"],
        r["corrupted_spl"],
        r["retention"],
        r["spike_rate"],
        r["env_steps"],
        r["diverged_at"],
    )
    cli.write_csv(path, list(COLUMNS), [[blank(v) for v in cells(r)] for r in rows])


def print_table(rows: list[dict]) -> None:
    print(f"{'leak':>6} {'thr':>5}  clean SR  corrupted SR  retention  spike rate")
    for r in rows:
        if r["diverged_at"] is not None:
            print(f"{r['leak']:6g} {r['threshold']:5g}  diverged at update {r['diverged_at']}")
            continue
        ret = "n/a" if r["retention"] is None else f"{r['retention']:.2f}"
        print(
            f"{r['leak']:6g} {r['threshold']:5g}  {r['clean_sr']:8.3f}  {r['corrupted_sr']:12.3f}  "
            f"{ret:>9}  {r['spike_rate']:10.3f}"
        )


def _values(name: str, values: list[float], low: float, high: float | None) -> list[float]:
    if not values:
        raise cli.UsageError(f"--{name} needs at least one value")
    for v in values:
        if not (v > low and (high is None or v < high)):
            allowed = f"in ({low:g}, {high:g})" if high is not None else f"> {low:g}"
            raise cli.UsageError(f"--{name} values must be {allowed}, got {v:g}")
    if len(set(values)) != len(values):
        raise cli.UsageError(f"--{name} values must be distinct, got {values}")
    return [float(v) for v in values]


def main():
    p = cli.parser("sweep", __doc__.splitlines()[0])
    p.add_argument("--task", choices=("objectnav", "pointnav"), default="objectnav")
    p.add_argument("--leak", type=float, nargs="+", default=[0.25, 0.5, 0.75])
    p.add_argument("--threshold", type=float, nargs="+", default=[0.5, 1.0, 1.5])
    p.add_argument("--steps", type=int, default=None, help="env steps a point (default: the preset's)")
    p.add_argument(
        "--recipe", choices=ppo.RECIPES, default=None, help="the training recipe of every point (default: the preset's)"
    )
    p.add_argument(
        "--group",
        type=int,
        default=None,
        help="grid points trained in one program (default: all; fewer use less memory)",
    )
    p.add_argument(
        "--split",
        choices=("test", "val"),
        default="test",
        help="the episodes every point is evaluated on (default test: the sweep reports, it chooses nothing)",
    )
    args = p.parse_args()
    preset = cli.resolve_preset(args)
    leaks = _values("leak", args.leak, 0.0, 1.0)
    thresholds = _values("threshold", args.threshold, 0.0, None)
    grid = [(l, t) for l in leaks for t in thresholds]
    group = len(grid) if args.group is None else args.group
    if group < 1:
        raise cli.UsageError(f"--group must be an integer >= 1, got {group}")
    steps = args.steps if args.steps is not None else STEPS[preset]
    if steps is not None and steps < 1:
        raise cli.UsageError(f"--steps must be an integer >= 1, got {steps}")
    over = {} if steps is None else {"total_steps": steps}
    if args.recipe is not None:
        over["recipe"] = args.recipe
    # bad values exit 2 before any work
    run = run_config.resolve(args.task, "spikingnav", preset, args.seed, {f"ppo.{k}": v for k, v in over.items()})
    budget = run.ppo
    out = args.out or cli.default_out("sweep", args.task, preset, f"seed{args.seed}")
    eval_cfg = dataclasses.replace(evaluate.PRESETS[preset], split=args.split)
    t_start = time.perf_counter()

    # the world, the agent, the budget, the evaluation and the corruptions' version: a point
    # trained in another world or evaluated under older corruptions is not mixed in
    settings = run.fingerprint(cli.to_jsonable(eval_cfg), corruptions.VERSION)
    kept = keep.study_path("sweep", args.task, "spikingnav", preset, args.seed)
    pending = pending_points(grid, out, settings, kept if (kept / "meta.json").exists() else None)
    # a group of G > 1 points splits its points over the devices (one point: its agents)
    devices = len(jax.devices())
    uneven = [n for n in {min(group, len(pending) - i) for i in range(0, len(pending), group)} if n > 1 and n % devices]
    if uneven:
        raise cli.UsageError(
            f"--group: a group of {min(uneven)} points does not split over the {devices} devices; "
            f"give --group as 1 or a multiple of {devices} that leaves no smaller group of the "
            f"{len(pending)} points to train"
        )
    if len(pending) < len(grid):
        print(f"{len(grid) - len(pending)} of {len(grid)} grid points already done in {out}/points")
    key = navigation.eval_rng(args.seed)
    pool = None
    for g0 in range(0, len(pending), group):
        points = pending[g0 : g0 + group]
        t0 = time.perf_counter()
        agent_cfg, env_cfg, frozen, result = train_group(run, points, out)
        train_s = (time.perf_counter() - t0) / len(points)
        if pool is None:
            pool = evaluate.subset(eval_set(env_cfg, eval_cfg.split), eval_cfg.episodes_per_scene)
        params = jax.device_get(result.state.params)
        for g, (leak, threshold) in enumerate(points):
            t0, table = time.perf_counter(), None
            if result.diverged[g] is None:  # a diverged point has no policy to evaluate
                print(f"evaluating leak {leak:g}, threshold {threshold:g}")
                point_params = jax.tree.map(lambda x: x[g], params)
                table = evaluate_point(agent_cfg, env_cfg, point_params, frozen, leak, threshold, eval_cfg, pool, key)
            seconds = {"train_s": train_s, "eval_s": time.perf_counter() - t0}
            row = point_row(leak, threshold, result.curve[g], result.diverged[g], settings, table, seconds)
            cli.write_json(out / "points" / f"{point_name(leak, threshold)}.json", row)

    rows = [json.loads((out / "points" / f"{point_name(*pt)}.json").read_text()) for pt in grid]
    # what the grid cost, wherever its points were made (a point of before the seconds were recorded: 0)
    timings = {k: sum(r.get(k, 0.0) for r in rows) for k in ("train_s", "eval_s")}
    mats = matrices(rows, leaks, thresholds)
    write_csv(out / "sweep.csv", rows)
    title = (
        f"SpikingNav {args.task} sweep ({preset}, seed {args.seed}, "
        f"{budget.num_updates * budget.steps_per_update:,} steps a point; n/a: undefined or diverged)"
    )
    figures.sweep_heatmaps(mats, TITLES, leaks, thresholds, out / "heatmaps.png", title)
    timings["wall_s"] = time.perf_counter() - t_start  # this run's, points taken from elsewhere included
    print_table(rows)
    results = {
        "task": args.task,
        "preset": preset,
        "seed": args.seed,
        "leaks": leaks,
        "thresholds": thresholds,
        "points_trained": len(pending),
        "steps_per_point": budget.num_updates * budget.steps_per_update,
        "matrices": mats,
        "diverged": [[r["leak"], r["threshold"], r["diverged_at"]] for r in rows if r["diverged_at"] is not None],
        "timings": timings,
        "points": [{k: v for k, v in r.items() if k not in ("curve", "eval", "settings")} for r in rows],
        "records": [f"points/{point_name(*pt)}.json" for pt in grid],
        "figures": ["heatmaps.png"],
        "table": "sweep.csv",
    }
    cli.finish(
        args,
        out,
        {
            "study": "sweep",
            "task": args.task,
            "model": "spikingnav",
            "preset": preset,
            "seed": args.seed,
            "leaks": leaks,
            "thresholds": thresholds,
            "group": group,
            "ppo": budget,
            "eval": eval_cfg,
        },
        results,
    )


# its section of the results document (`experiments.report`): (title, command, what it measures)
REPORT = (
    "The SPN's leak and threshold",
    "python -m experiments.sweep",
    "which constants of the SPN's membrane learn, and how robustly, at one budget for every point.",
)


def report_section(folder: Path, root: Path) -> list[str]:
    """A kept leak/threshold sweep (`experiments.sweep`): per grid point its clean and
    corrupted SR with CIs, retention and SPN spike rate, or the update it diverged at;
    the heatmaps."""
    config, c, r = markdown.load_study(folder)
    with_ci = lambda v, ci: f"{v:.3f} [{ci[0]:.3f}, {ci[1]:.3f}]"
    rows = []
    for p in r["points"]:
        if p["diverged_at"] is not None:
            rows.append([f"{p['leak']:g}", f"{p['threshold']:g}", f"diverged at update {p['diverged_at']}", "", "", ""])
            continue
        rows.append(
            [
                f"{p['leak']:g}",
                f"{p['threshold']:g}",
                with_ci(p["clean_sr"], p["clean_sr_ci"]),
                with_ci(p["corrupted_sr"], p["corrupted_sr_ci"]),
                "undefined" if p["retention"] is None else f"{p['retention']:.2f}",
                f"{p['spike_rate']:.3f}",
            ]
        )
    where = markdown.kept_at(folder, root)
    minutes = lambda k: f"{r['timings'][k] / 60:.0f} min"
    return [
        *markdown.study_head(folder, root, config, f"### {c['task']}, seed {c['seed']} (`{c['preset']}`)"),
        "",
        f"{len(r['points'])} SpikingNavs, one a point, each trained from the same seed for "
        f"{r['steps_per_point']:,} env steps (recipe {c['ppo']['recipe']}; training {minutes('train_s')}, "
        f"evaluation {minutes('eval_s')}); "
        f"each evaluated on the same {c['eval']['split']} episodes with the same key, clean and under the "
        "seven corruptions. Retention: the corrupted SR (average of the seven) over the clean; spike "
        "rate: the SPN's over the last 10% of training.",
        "",
        *markdown.table(["leak", "threshold", "clean SR", "corrupted SR", "retention", "spike rate"], rows),
        "",
        f"![the sweep's heatmaps](../{where}/{r['figures'][0]})",
        "",
    ]


if __name__ == "__main__":
    cli.main_guard(main)
