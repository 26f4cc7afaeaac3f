"""The retention-ratio figure from the kept runs: does a backbone's robustness in recognition
carry over to navigation? R_ret = P_corrupted / P_clean, for the ANN and SNN backbones.

    python -m experiments.retention [--preset cpu] [--root results] [--seed 0] [--json]

Navigation: the test-split SR of the kept ANNNav and SpikingNav runs (`experiments.keep`),
clean and averaged over the seven corruptions at severity 5, pooled over every seed kept
for both with its test section: ObjectNav (the paper's figure) and PointNav beside it.
Recognition: the very backbones those runs froze (each run loaded as `behaviour` loads it,
so its fingerprint, which names the checkpoint, vouches for it) as static classifiers of
this world's recognition test views (`envs.recognition`, drawn with `--seed`), clean and
under the same corruptions (Lower FOV re-renders the same poses with the 39.5 degree
camera); the paper measured its backbones on ImageNet-C. Each R_ret has a percentile
bootstrap CI, and SpikingNav's side minus ANNNav's is paired over the same views or
episodes (`stats.ratio_difference_ci`). Writes retention.csv, retention.png (this world's
bars with CIs beside the paper's) and results.json; `python -m experiments.keep OUT` keeps
them. Nothing is trained here: a task without both models kept is left out, and none at
all is refused.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import envs
from envs import corruptions, recognition
from experiments import keep
from experiments.common import cli, figures, markdown, navigation, paired
from spikenav_jax.evaluation import evaluate, stats
from spikenav_jax.training import pretrain

MODELS = {"ann": "annnav", "snn": "spikingnav"}  # backbone -> the navigator built on it
TASKS = ("objectnav", "pointnav")  # the paper's figure is ObjectNav's; PointNav beside it
SEVERITY = 5
# the paper's retention figure, percent: recognition on ImageNet-C, navigation ObjectNav SR
PAPER = {"recognition": {"ann": 49.33, "snn": 44.82}, "objectnav": {"ann": 27.21, "snn": 40.18}}


def recognition_hits(cfg, variables: dict, preset: str, seed: int, log=print) -> dict[str, np.ndarray]:
    """{condition: (V,) bool, the backbone (`variables`, pretrained for agent config `cfg`)
    classified the test view right}; the views are the same poses under every condition."""
    spiking = cfg.encoder == "sse"
    _, env_cfg, _, rec = pretrain.setup(cfg, spiking, preset)
    data = recognition.build(env_cfg, rec, "test", seed=seed)
    narrow = envs.resolve(
        "objectnav",
        preset,
        width=env_cfg.camera.width,
        height=env_cfg.camera.height,
        **corruptions.env_overrides("lower_fov"),
    )
    fov = recognition.build(narrow, rec, "test", seed=seed)
    corrupt = jax.jit(corruptions.corrupt, static_argnums=(0, 3))
    key = jax.random.PRNGKey(30_000 + seed)
    hits = {}
    for cond in evaluate.CONDITIONS:
        if cond == "lower_fov":
            rgb, label = fov["rgb"], fov["label"]
        elif cond == "clean":
            rgb, label = data["rgb"], data["label"]
        else:
            k = jax.random.fold_in(key, evaluate.condition_index(cond))
            rgb = np.asarray(corrupt(cond, k, jnp.asarray(data["rgb"]), SEVERITY, jnp.asarray(data["scene"])))
            label = data["label"]
        hits[cond] = pretrain.predictions(cfg, spiking, variables, rgb) == label
        log(f"  {'snn' if spiking else 'ann'} recognition {cond:<14} accuracy {hits[cond].mean():.3f}")
    return hits


def performance(per_item: dict[str, np.ndarray], resamples: int, level: float) -> dict:
    """Clean and corruption-averaged means with CIs, and R_ret with its CI, from per-item
    scores (views or episodes) under every condition. "retention_ci_dropped" is the
    fraction of bootstrap resamples with no clean success, left out of "retention_ci"."""
    clean, corrupted = paired.clean_and_corrupted(per_item)
    p_clean, p_corr = float(clean.mean()), float(corrupted.mean())
    ratio = stats.ratio_ci(corrupted, clean, resamples, level)
    return {
        "clean": p_clean,
        "clean_ci": stats.bootstrap_ci(clean, resamples, level),
        "corrupted": p_corr,
        "corrupted_ci": stats.bootstrap_ci(corrupted, resamples, level),
        "retention": p_corr / p_clean if p_clean > 0 else None,
        "retention_ci": (ratio.lo, ratio.hi),
        "retention_ci_dropped": ratio.dropped,
        "items": len(clean),
    }


def kept_pairs(root: Path, preset: str) -> dict[str, dict[int, tuple[Path, Path]]]:
    """{task: {seed: (ANNNav's kept folder, SpikingNav's)}} for each of TASKS and seed kept
    for both models at `preset` in the standard world."""
    found = {(r.task, r.model, r.seed): folder for folder, r, _ in keep.kept_runs(root) if r.preset == preset}
    pairs = {}
    for task in TASKS:
        seeds = {s for t, m, s in found if (t, m) == (task, MODELS["ann"])}
        seeds &= {s for t, m, s in found if (t, m) == (task, MODELS["snn"])}
        if seeds:
            pairs[task] = {s: tuple(found[task, MODELS[b], s] for b in ("ann", "snn")) for s in sorted(seeds)}
    return pairs


def frozen_backbone(folder: Path, log=print) -> tuple[str, object, dict]:
    """(checkpoint name, agent config, pretrained variables with the classifier head) of the
    backbone the kept run in `folder` froze: the run is loaded only if its fingerprint,
    which names that checkpoint, is the one the current code gives (`load_trained`)."""
    run, trained = navigation.load_trained(folder, log=log)
    variables, info = pretrain.obtain(run.agent, run.preset, log=log, pre=run.pretrain, pretrain_missing=False)
    if Path(info["path"]).name != trained.backbone:  # obtain and load_trained resolve the same key
        raise RuntimeError(f"{folder}: found backbone {info['path']}, the run froze {trained.backbone}")
    return trained.backbone, run.agent, variables


def task_results(task: str, by_seed: dict, hits: dict, preset: str, views_seed: int, eval_cfg) -> dict | None:
    """One task's part of results.json from its kept pairs `by_seed` ({seed: (ANNNav's
    folder, SpikingNav's)}): the seeds pooled, each side's recognition and navigation
    performance and SNN minus ANN in R_ret; None where no seed has both on the same test
    episodes. `hits` caches recognition by checkpoint name across tasks."""
    level, resamples = eval_cfg.ci, eval_cfg.bootstrap
    seeds, pooled = paired.pooled_test(by_seed)
    if not seeds:
        return None
    rows, success = {}, {}
    for side, kind in enumerate(("ann", "snn")):
        backbones = [frozen_backbone(by_seed[s][side], log=lambda *_: None) for s in seeds]
        name, cfg, variables = backbones[0]
        if len({b[0] for b in backbones}) > 1:
            raise cli.UsageError(f"--root: the {MODELS[kind]} runs of {task} froze different backbones")
        if name not in hits:
            hits[name] = recognition_hits(cfg, variables, preset, views_seed)
        success[kind] = {c: pooled[side][c]["success"] for c in evaluate.CONDITIONS}
        rows[kind] = {
            "model": MODELS[kind],
            "backbone": name,
            "recognition": performance(hits[name], resamples, level),
            "navigation": performance(success[kind], resamples, level),
        }
    views = {k: hits[rows[k]["backbone"]] for k in ("ann", "snn")}
    same_views = len(views["ann"]["clean"]) == len(views["snn"]["clean"])  # else nothing to pair over
    return {
        "seeds": seeds,
        "rows": rows,
        "difference": {  # SNN minus ANN
            "recognition": paired.retention_difference(views["snn"], views["ann"], resamples, level)
            if same_views
            else None,
            "navigation": paired.retention_difference(success["snn"], success["ann"], resamples, level),
        },
    }


def csv_lines(task: str, t: dict) -> list[list]:
    """retention.csv's rows of one task: each side's recognition and navigation."""
    fmt = lambda v: "" if v is None else f"{v:.4f}"
    lines = []
    for kind, row in t["rows"].items():
        for part, metric in (("recognition", "accuracy"), ("navigation", "SR")):
            r = row[part]
            lines.append(
                [task, kind, row["model"], row["backbone"], part, metric, fmt(r["clean"]), fmt(r["corrupted"])]
                + [fmt(r["retention"]), *(fmt(v) for v in r["retention_ci"]), r["items"]]
            )
    return lines


def main():
    p = cli.parser("retention", __doc__.splitlines()[0])
    p.add_argument("--root", type=Path, default=keep.ROOT, help=f"where kept runs live (default {keep.ROOT})")
    args = p.parse_args()
    if not args.root.exists():
        raise cli.UsageError(f"--root {args.root} does not exist")
    preset = cli.resolve_preset(args)
    pairs = kept_pairs(args.root, preset)
    if not pairs:
        raise cli.UsageError(
            f"--root {args.root}: no task has both {' and '.join(MODELS.values())} kept at preset {preset} "
            "(python -m experiments.keep RUN keeps a finished run)"
        )
    eval_cfg = evaluate.PRESETS[preset]
    hits: dict[str, dict] = {}  # checkpoint name -> recognition hits, measured once
    tasks = {}
    for task, by_seed in pairs.items():
        found = task_results(task, by_seed, hits, preset, args.seed, eval_cfg)
        if found is None:
            print(f"{task}: no seed has both runs on the same test episodes; left out")
        else:
            tasks[task] = found
    lines = [line for task, t in tasks.items() for line in csv_lines(task, t)]
    if not tasks:
        raise cli.UsageError(f"--root {args.root}: no kept pair of runs has its test sections on the same episodes")
    out = args.out or cli.default_out("retention", preset, f"seed{args.seed}")
    out.mkdir(parents=True, exist_ok=True)
    header = ["task", "backbone", "model", "checkpoint", "part", "metric", "clean", "corrupted", "retention"]
    cli.write_csv(out / "retention.csv", header + ["retention_lo", "retention_hi", "items"], lines)
    figures.retention_bars(tasks, PAPER, out / "retention.png", f"retention ratio ({preset}, test split)")
    for line in lines:
        print(f"{line[0]:<10} {line[1]:4} {line[4]:12} clean {line[6]:>7} corrupted {line[7]:>7} R_ret {line[8]:>7}")
    study = {"study": "retention", "task": "objectnav", "model": "_".join(MODELS.values()), "preset": preset}
    config = {**study, "seed": args.seed, "eval": eval_cfg, "severity": SEVERITY}
    results = {"preset": preset, "seed": args.seed, "tasks": tasks, "paper": PAPER}
    cli.finish(args, out, config, {**results, "figures": ["retention.png"], "table": "retention.csv"})


# its section of the results document (`experiments.report`): (title, command, what it measures)
REPORT = (
    "Recognition against navigation: the retention ratio",
    "python -m experiments.retention",
    "does a backbone's robustness in recognition carry over to navigation?",
)


def report_section(folder: Path, root: Path) -> list[str]:
    """A kept retention study: per task, each backbone's recognition and its navigator's
    test SR, clean and corrupted, R_ret with its CI beside the paper's, and SpikingNav's
    minus ANNNav's R_ret paired; the figure."""
    config, c, r = markdown.load_study(folder)
    fmt = lambda v: "undefined" if v is None else f"{v:.3f}"
    span = lambda lo, hi: "" if lo is None else f" [{lo:.3f}, {hi:.3f}]"
    out = [
        *markdown.study_head(folder, root, config, f"### seed {c['seed']}'s views (`{c['preset']}`)"),
        "",
        "Recognition: the backbone each kept run froze, as a classifier of this world's recognition "
        "test views (the paper: ImageNet-C); navigation: the test SR of those runs, pooled over the "
        f"seeds kept for both. Corrupted: the seven corruptions' average at severity {c['severity']}; "
        f"R_ret = corrupted / clean with its {c['eval']['ci']:.0%} percentile bootstrap CI (views or "
        "episodes resampled jointly across conditions); the paper's R_ret in percent.",
        "",
    ]
    for task, t in r["tasks"].items():
        rows = []
        for kind, row in t["rows"].items():
            for part, metric in (("recognition", "accuracy"), ("navigation", "SR")):
                p = row[part]
                theirs = r["paper"].get("recognition" if part == "recognition" else task, {}).get(kind)
                rows.append(
                    [
                        f"{kind.upper()} ({row['model']})",
                        f"{part} {metric}",
                        str(p["items"]),
                        fmt(p["clean"]),
                        fmt(p["corrupted"]),
                        fmt(p["retention"]) + span(*p["retention_ci"]),
                        "" if theirs is None else f"{theirs:.2f}",
                    ]
                )
        diffs = [f"{part} {_signed(d)}" for part, d in t["difference"].items()]
        out += [
            f"{task} (seeds {', '.join(map(str, t['seeds']))}):",
            "",
            *markdown.table(["backbone", "measure", "items", "clean", "corrupted", "R_ret", "paper R_ret"], rows),
            "",
            f"SNN minus ANN in R_ret, paired over the same views and episodes: {'; '.join(diffs)}.",
            "",
        ]
    return [*out, f"![retention](../{markdown.kept_at(folder, root)}/{r['figures'][0]})", ""]


def _signed(d: dict | None) -> str:
    """A difference of `difference` as "+d [+lo, +hi]"."""
    if d is None:
        return "not paired"
    if d["diff"] is None or d["ci"][0] is None:
        return "undefined"
    return markdown.signed({"diff": d["diff"], "diff_ci": d["ci"]})


if __name__ == "__main__":
    cli.main_guard(main)
