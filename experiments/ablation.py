"""The ablation: which spiking part buys what. ANNNav (ANN encoder, GRU), SSE-only (spiking
encoder, GRU), SPN-only (ANN encoder, spiking policy), LIF+GRU (spiking encoder, the
paper's alternative core) and SpikingNav (both), on the same ObjectNav episodes, clean
and averaged over the seven corruptions.

    python -m experiments.ablation [--task objectnav] [--models annnav sse_only spn_only lif_gru spikingnav]

Runs come from the main job (runs/{task}/{model}_{preset}_seed{seed}/, trained first
where missing). Every model is checked to have played the same episodes; each row is
then set against SpikingNav by a paired test per metric: the mean difference, its paired
bootstrap 95% CI, and a sign-flip randomisation p-value. Writes ablation.csv (the
paper's table), ablation.png and results.json. `python -m experiments.report` tabulates the
same comparison from the kept runs of the variants, with the figure of the kept ablation
(`python -m experiments.keep runs/ablation/objectnav_cpu_seed0`) beside it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from experiments import keep
from experiments.common import cli, figures, markdown, navigation, paired
from spikenav_jax.evaluation import evaluate

MODELS = ("annnav", "sse_only", "spn_only", "lif_gru", "spikingnav")
REFERENCE = "spikingnav"


def compare(found: dict, reference: str, resamples: int, level: float) -> dict:
    """{model: {metric: paired test of model - reference}} for every other model."""
    ref = found[reference]["runs"]
    return {
        model: paired.compare(saved["runs"], ref, resamples, level)
        for model, saved in found.items()
        if model != reference
    }


def main():
    p = cli.parser("ablation", __doc__.splitlines()[0])
    p.add_argument("--task", choices=("objectnav", "pointnav"), default="objectnav")
    p.add_argument(
        "--models", nargs="+", default=list(MODELS), help=f"models to compare (from {MODELS}; must include {REFERENCE})"
    )
    args = p.parse_args()
    bad = [m for m in args.models if m not in MODELS]
    if bad:
        raise cli.UsageError(f"--models: {bad[0]!r} is not one of {MODELS}")
    if REFERENCE not in args.models or len(set(args.models)) < 2:
        raise cli.UsageError(f"--models must include {REFERENCE} and at least one other model")
    preset = cli.resolve_preset(args)
    eval_cfg = evaluate.PRESETS[preset]
    out = args.out or cli.default_out("ablation", args.task, preset, f"seed{args.seed}")
    models = list(dict.fromkeys(args.models))
    found = {m: navigation.obtain(args.task, m, preset, args.seed)[1] for m in models}
    ids = found[REFERENCE]["episode_id"]
    for m, saved in found.items():
        if not np.array_equal(saved["episode_id"], ids):
            raise cli.UsageError(
                f"{m}'s run was evaluated on other episodes than {REFERENCE}'s; rerun it with the main job's defaults"
            )
    table = {m: evaluate.summarise(saved["runs"], eval_cfg.bootstrap, eval_cfg.ci) for m, saved in found.items()}
    tests = compare(found, REFERENCE, eval_cfg.bootstrap, eval_cfg.ci)

    header = [
        "model",
        "clean_sr",
        "clean_sr_lo",
        "clean_sr_hi",
        "clean_spl",
        "avg_sr",
        "avg_sr_lo",
        "avg_sr_hi",
        "avg_spl",
    ] + [f"{k}_minus_{REFERENCE}{s}" for k in paired.METRICS for s in ("", "_p")]
    rows = []
    for m in models:
        c, a = table[m]["clean"], table[m]["avg"]
        diffs = sum(([tests[m][k]["diff"], tests[m][k]["p"]] if m in tests else ["", ""] for k in paired.METRICS), [])
        rows.append([m, c["sr"], *c["sr_ci"], c["spl"], a["sr"], *a["sr_ci"], a["spl"], *diffs])
    out.mkdir(parents=True, exist_ok=True)
    cli.write_csv(out / "ablation.csv", header, rows)
    figures.ablation_bars(
        table, out / "ablation.png", f"ablation on {args.task} ({preset}, seed {args.seed}, {len(ids)} episodes)"
    )
    print(
        f"{'model':<11} {'clean SR':>8} {'SPL':>6} {'avg SR':>7} {'SPL':>6}   vs {REFERENCE}: "
        f"d(clean SR) p, d(avg SR) p"
    )
    for m in models:
        c, a = table[m]["clean"], table[m]["avg"]
        vs = (
            ""
            if m not in tests
            else (
                f"{tests[m]['clean_sr']['diff']:+.3f} p={tests[m]['clean_sr']['p']:.3f}, "
                f"{tests[m]['avg_sr']['diff']:+.3f} p={tests[m]['avg_sr']['p']:.3f}"
            )
        )
        print(f"{m:<11} {c['sr']:8.3f} {c['spl']:6.3f} {a['sr']:7.3f} {a['spl']:6.3f}   {vs}")
    results = {
        "task": args.task,
        "preset": preset,
        "seed": args.seed,
        "models": models,
        "reference": REFERENCE,
        "episode_id": ids,
        "table": table,
        "paired_tests": tests,
        "figures": ["ablation.png"],
        "csv": "ablation.csv",
    }
    study = {"study": "ablation", "task": args.task, "model": "all", "preset": preset, "seed": args.seed}
    cli.finish(args, out, {**study, "models": models, "eval": eval_cfg}, results)


def ablation_section(runs: list[keep.Kept], root: Path) -> list[str]:
    """The ablation from the kept runs: for each task, preset and seed with SpikingNav and
    at least one of its single-part variants kept (SSE-only, SPN-only, LIF+GRU), every
    kept model of `MODELS`, clean SR and SPL and corrupted SR with CIs, and its SR
    differences from SpikingNav paired over the episodes both played (the test split where
    all of them have it, `paired.reported`); the figure of the
    kept ablation study of the same task, preset and seed, where there is one."""
    found: dict[tuple[str, str, int], dict[str, keep.Kept]] = {}
    for run in runs:
        found.setdefault((run[1].preset, run[1].task, run[1].seed), {})[run[1].model] = run
    parts = {"sse_only", "spn_only", "lif_gru"}
    out = []
    for (preset, task, seed), models in sorted(found.items()):
        if REFERENCE not in models or not parts & set(models):
            continue
        ev = models[REFERENCE][2]["config"]["eval"]
        kept = [m for m in MODELS if m in models]
        split, played = paired.reported(*(json.loads((models[m][0] / "episodes.json").read_text()) for m in kept))
        episodes = dict(zip(kept, played))
        ref = episodes[REFERENCE]
        rows = []
        for model in kept:
            mine, results = episodes[model], models[model][1]
            tests = {}
            if model != REFERENCE and mine["episode_id"] == ref["episode_id"]:
                tests = paired.compare(mine["runs"], ref["runs"], ev["bootstrap"], ev["ci"])
            vs = lambda k: f"{markdown.signed(tests[k])}, p = {tests[k]['p']:.3f}" if k in tests else ""
            ev_ = results.test if split == "test" else results.eval
            rows.append(
                [
                    model,
                    markdown.cell(ev_.get("clean"), "sr"),
                    markdown.cell(ev_.get("clean"), "spl"),
                    markdown.cell(ev_.get("avg"), "sr"),
                    vs("clean_sr"),
                    vs("avg_sr"),
                ]
            )
        out += [
            f"### {task}, seed {seed} (`{preset}`)",
            "",
            f"Each kept model on the same {len(ref['episode_id'])} {split} episodes; against {REFERENCE}: "
            "the mean difference paired over the episodes, its paired bootstrap CI and a sign-flip p.",
            "",
            *markdown.table(
                [
                    "model",
                    "clean SR",
                    "clean SPL",
                    "corrupted SR",
                    f"clean SR - {REFERENCE}",
                    f"corrupted SR - {REFERENCE}",
                ],
                rows,
            ),
            "",
            *_ablation_figure(keep.study_path("ablation", task, "all", preset, seed, root), set(models), root),
        ]
    return ["## The ablation", "", *out] if out else []


def _ablation_figure(folder: Path, kept: set[str], root: Path) -> list[str]:
    """The figure of the kept ablation study of the table's task, preset and seed, when
    there is one, saying which models it draws when they are not the table's."""
    if not (folder / "meta.json").exists():
        return []
    _, c, r = markdown.load_study(folder)
    drawn = [m for m in MODELS if m in c["models"]]
    note = "" if set(drawn) == kept else f", which draws {', '.join(drawn)}"
    return [
        f"The figure is the kept ablation study's (`{markdown.kept_at(folder, root)}`){note}:",
        "",
        f"![ablation](../{markdown.kept_at(folder, root)}/{r['figures'][0]})",
        "",
    ]


if __name__ == "__main__":
    cli.main_guard(main)
