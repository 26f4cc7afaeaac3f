"""The paper's reported numbers (RoboTHOR), for comparison only, never for tuning: the
studies print them beside this world's, and docs/protocol.md lists them. Percent as
printed in the paper, except where a name says otherwise. Below them, the report's
sections that set the kept default runs beside them: the results document's navigation
table (`paper_section`) and the README's headline table (`headline`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from envs import corruptions
from experiments import keep
from experiments.common import job_results, markdown, pair, paired
from spikenav_jax.evaluation import stats

# (task, model): clean SR, clean SPL, and the seven corruptions' average SR and SPL
# (None: not reported)
NAVIGATION = {
    ("pointnav", "annnav"): (98.21, 82.13, None, None),
    ("pointnav", "spikingnav"): (96.54, 72.93, None, None),
    ("objectnav", "annnav"): (31.05, 14.26, 8.45, 3.59),
    ("objectnav", "spikingnav"): (34.12, 16.20, 13.71, 5.67),
    ("objectnav", "sse_only"): (30.70, 15.30, 9.58, 4.74),
    ("objectnav", "spn_only"): (31.00, 12.60, 10.20, 4.25),
    ("objectnav", "lif_gru"): (23.4, 10.2, None, None),  # the results table's spiking baseline
}
# the model-scale table: parameters (millions) and FLOPs a step (G)
SCALE = {"spikingnav": {"params_m": 12.1, "gflops": 0.97}, "annnav": {"params_m": 14.0, "gflops": 4.21}}


def paper_section(runs: list[keep.Kept]) -> list[str]:
    """The paper's navigation table (RoboTHOR) beside the kept default runs of each of
    its rows, per preset and seed kept (in percent, with 95% CIs), and the navigation
    retention of each."""
    kept: dict[tuple[str, str], list[keep.Kept]] = {}
    for run in runs:
        kept.setdefault((run[1].task, run[1].model), []).append(run)
    rows = []
    for (task, model), (sr, spl, avg_sr, _) in NAVIGATION.items():
        for run in kept.get((task, model)) or [None]:
            folder, results, config = run or (None, None, None)
            split, ev, _ = reported(results) if results is not None else ("", {}, {})
            where = f"`{results.preset}`, seed {results.seed}, {split}" if results is not None else ""
            rows.append(
                [
                    task,
                    model,
                    f"{sr:.2f} / {spl:.2f}",
                    "" if avg_sr is None else f"{avg_sr:.2f}",
                    "" if avg_sr is None else f"{100 * avg_sr / sr:.2f}",
                    where,
                    markdown.cell(ev.get("clean"), "sr", percent=True),
                    markdown.cell(ev.get("clean"), "spl", percent=True),
                    markdown.cell(ev.get("avg"), "sr", percent=True),
                    "not kept" if run is None else _retention(folder, config, split),
                ]
            )
    header = [
        "task",
        "model",
        "paper: clean SR / SPL",
        "paper: corrupted SR",
        "paper: retention",
        "here: run",
        "here: clean SR",
        "here: clean SPL",
        "here: corrupted SR",
        "here: retention",
    ]
    return [
        "## This world beside the paper's",
        "",
        "The paper's numbers are RoboTHOR's (its tables, in percent); this world's are the kept "
        "default runs below, in percent with 95% CIs, on the held-out test split where a run has "
        "its test sections (else val, which older runs were evaluated on alone). The corrupted SR "
        "is the seven corruptions' "
        "average at severity 5; the retention is the corrupted SR over the clean SR (R_ret, the "
        "retention figure's navigation half), its CI a percentile bootstrap with the episodes "
        "resampled jointly, so its width says how much a run can tell.",
        "",
        *markdown.table(header, rows),
        "",
    ]


def reported(results: job_results.JobResults) -> tuple[str, dict, dict]:
    """(split, scores, baselines) a kept run's headline figures come from: the test split's
    where the run has its test sections (the split to report), else val's (older records)."""
    if results.test:
        return "test", results.test, results.test_baselines
    return "val", results.eval, results.baselines


def _retention(folder: Path, config: dict, split: str = "val") -> str:
    """A kept run's navigation retention R_ret = corrupted SR / clean SR in percent on
    `split`, with its percentile bootstrap CI (`stats.ratio_ci`, as `experiments.retention`
    computes it)."""
    episodes = json.loads((folder / "episodes.json").read_text())
    runs = episodes["test"]["runs"] if split == "test" else episodes["runs"]
    if not all(c in runs for c in ("clean", *corruptions.ALL)):
        return "not evaluated"
    value = pair.retention_of(runs)
    if value is None:
        return "undefined (no clean success)"
    ev = config["config"]["eval"]
    clean, corrupted = (paired.per_episode(runs, c, "success") for c in ("clean", "avg"))
    ratio = stats.ratio_ci(corrupted, clean, ev["bootstrap"], ev["ci"])
    return f"{100 * value:.1f} [{100 * ratio.lo:.1f}, {100 * ratio.hi:.1f}]"


def headline(runs: list[keep.Kept]) -> list[str]:
    """The README's generated part, without the marker lines (`experiments.report.headline`
    puts it between them): one row for each task, model of the paper's pair and preset,
    its kept seeds on the split `reported` gives (test where any has it, those seeds
    alone): SR pooled over their episodes (Wilson CI) and each seed's, the seeds' mean SPL
    and corrupted SR, the blind agent pooled likewise, and the paper's clean SR
    (RoboTHOR's). Every table, with each seed's CIs: docs/results.md."""
    groups: dict[tuple[str, str, str], list[job_results.JobResults]] = {}
    for _, results, _ in runs:
        if results.model in pair.PAIR:
            groups.setdefault((results.task, results.model, results.preset), []).append(results)
    rows = []
    for (task, model, preset), found in groups.items():
        on_test = [r for r in found if r.test]
        split, kept = ("test", on_test) if on_test else ("val", found)
        scores = [reported(r)[1] for r in kept]
        blind = [reported(r)[2].get("blind") for r in kept]
        paper_sr = NAVIGATION.get((task, model), (None,))[0]
        rows.append(
            [
                task,
                model,
                f"`{preset}`, seed{'s' if len(kept) > 1 else ''} {', '.join(str(r.seed) for r in kept)}",
                split,
                _pooled_sr([s["clean"] for s in scores]),
                ", ".join(f"{s['clean'].sr:.3f}" for s in scores),
                f"{np.mean([s['clean'].spl for s in scores]):.3f}",
                f"{np.mean([s['avg'].sr for s in scores]):.3f}",
                _pooled_sr(blind) if None not in blind else "not run",
                "" if paper_sr is None else f"{paper_sr / 100:.3f}",
            ]
        )
    header = [
        "task",
        "model",
        "runs",
        "split",
        "SR, pooled",
        "SR a seed",
        "SPL",
        "corrupted SR",
        "blind agent SR",
        "paper's SR",
    ]
    return [
        *markdown.table(header, rows),
        "",
        "Generated by `python -m experiments.report` from the runs kept under `results/`: SR pooled over the "
        "seeds' episodes (95% Wilson CI) and each seed's; SPL and corrupted SR (the seven corruptions' "
        "average at severity 5) the seeds' mean; every table, with each seed's CIs: [results](docs/results.md).",
        "",
    ]


def _pooled_sr(scores: list) -> str:
    """SR over the episodes of several runs' scores, as one proportion with its Wilson CI."""
    wins = sum(round(sc.sr * sc.episodes) for sc in scores)
    episodes = sum(sc.episodes for sc in scores)
    lo, hi = stats.proportion_ci(wins, episodes)
    return f"{wins / episodes:.3f} [{lo:.3f}, {hi:.3f}]"
