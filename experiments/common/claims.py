"""What this world says of each claim of the paper: one row a claim, from the kept runs and
studies, judged by a rule fixed before the runs (`RULE`). The report's closing section.

A navigation claim puts one model above another in one metric (`NavClaim`); its
difference is paired over the pooled test episodes of every seed kept for both models
(the seeds taken as fixed): `stats.paired_test` for a mean, `stats.ratio_difference_ci`
for the retention ratio. Counts (parameters, operations) are exact, so their order is
read as it is; figures that are fitted to the paper's (the chip's dense mode) say so.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

from experiments import keep
from experiments.common import markdown, pair, paired
from experiments.common import paper as reported_by_paper
from spikenav_jax.evaluation import stats

RULE = (
    "**agrees** where the 95% CI of the difference, paired over the pooled test episodes of all "
    "seeds kept for both models, excludes 0 in the paper's direction; **disagrees** where it "
    "excludes 0 against it; **unresolved** otherwise"
)
NAMES = {
    "spikingnav": "SpikingNav",
    "annnav": "ANNNav",
    "sse_only": "SSE-only",
    "spn_only": "SPN-only",
    "lif_gru": "LIF+GRU",
}
METRIC_NAMES = {
    "clean_sr": "clean SR",
    "clean_spl": "clean SPL",
    "avg_sr": "corrupted SR",
    "retention": "navigation retention",
}


class NavClaim(NamedTuple):
    """The paper puts `above` over `below` in `metric` (a key of METRIC_NAMES) on `task`;
    `source` says where (the figures come from `paper.NAVIGATION` where it has them)."""

    task: str
    metric: str
    above: str
    below: str
    source: str


NAV_CLAIMS = (
    NavClaim("pointnav", "clean_sr", "annnav", "spikingnav", "model-scale table"),
    NavClaim("pointnav", "clean_spl", "annnav", "spikingnav", "model-scale table"),
    NavClaim("pointnav", "avg_sr", "spikingnav", "annnav", "robustness figure: under several corruptions"),
    NavClaim("objectnav", "clean_sr", "spikingnav", "annnav", "model-scale table"),
    NavClaim("objectnav", "clean_spl", "spikingnav", "annnav", "model-scale table"),
    NavClaim("objectnav", "avg_sr", "spikingnav", "annnav", "ablation table"),
    NavClaim("objectnav", "retention", "spikingnav", "annnav", "retention figure"),
    # the module ablation and the spiking baseline of the results table
    NavClaim("objectnav", "avg_sr", "sse_only", "annnav", "ablation table: the SSE alone"),
    NavClaim("objectnav", "avg_sr", "spn_only", "annnav", "ablation table: the SPN alone"),
    NavClaim("objectnav", "avg_sr", "spikingnav", "sse_only", "ablation table: adding the SPN"),
    NavClaim("objectnav", "avg_sr", "spikingnav", "spn_only", "ablation table: adding the SSE"),
    NavClaim("objectnav", "clean_sr", "spikingnav", "lif_gru", "results table"),
)


def paper_figure(task: str, model: str, metric: str) -> float | None:
    """The paper's figure (percent) for a model's metric, None where it reports none."""
    row = reported_by_paper.NAVIGATION.get((task, model))
    if row is None:
        return None
    sr, spl, avg_sr, _ = row
    if metric == "retention":
        return None if avg_sr is None else 100 * avg_sr / sr
    return {"clean_sr": sr, "clean_spl": spl, "avg_sr": avg_sr}[metric]


def verdict(diff_ci: tuple[float | None, float | None]) -> str:
    """RULE on a difference taken in the paper's direction (above minus below)."""
    lo, hi = diff_ci
    if lo is None:
        return "unresolved"
    return "agrees" if lo > 0 else "disagrees" if hi < 0 else "unresolved"


def navigation_row(claim: NavClaim, found: dict[tuple[str, int], keep.Kept], resamples: int) -> list[str]:
    """The claim's table row from the kept runs of one preset and world: {(model, seed): kept}."""
    a, b = NAMES[claim.above], NAMES[claim.below]
    figures = [paper_figure(claim.task, m, claim.metric) for m in (claim.above, claim.below)]
    paper_cell = " vs ".join(f"{v:.2f}" for v in figures) if None not in figures else "no figure"
    head = [f"{claim.task}: {a} above {b} in {METRIC_NAMES[claim.metric]}", f"{paper_cell} ({claim.source})"]
    both = {s for m, s in found if m == claim.above} & {s for m, s in found if m == claim.below}
    folders = {s: (found[claim.above, s][0], found[claim.below, s][0]) for s in both}
    seeds, (runs_a, runs_b) = paired.pooled_test(folders)
    if not seeds:
        return [*head, "not kept on test for both", "", ""]
    if claim.metric == "retention":
        success = lambda runs: {c: runs[c]["success"] for c in runs}
        test = paired.retention_difference(success(runs_a), success(runs_b), resamples)
        values = [pair.retention_of(runs) for runs in (runs_a, runs_b)]
        diff, ci = test["diff"], test["ci"]
    else:
        condition, metric = paired.METRICS[claim.metric]
        x, y = (paired.per_episode(r, condition, metric) for r in (runs_a, runs_b))
        values = [float(x.mean()), float(y.mean())]
        test = stats.paired_test(x, y, resamples)
        diff, ci = test["diff"], test["diff_ci"]
    episodes = len(runs_a["clean"]["success"])
    fmt = lambda v: "undefined" if v is None else f"{v:.3f}"
    where = f"seed{'s' if len(seeds) > 1 else ''} {', '.join(map(str, seeds))}; {episodes} test episodes"
    diff_cell = "undefined" if diff is None or ci[0] is None else f"{diff:+.3f} [{ci[0]:+.3f}, {ci[1]:+.3f}]"
    return [*head, f"{fmt(values[0])} vs {fmt(values[1])} ({where})", diff_cell, verdict(ci)]


def percent(value: float | None, ci: tuple, signed: bool = False) -> str:
    """A fraction and its CI in percent: "44.8 [41.2, 48.1]" ("+4.5 [+1.0, +8.2]" signed;
    "undefined" without a value or CI)."""
    if value is None or ci[0] is None:
        return "undefined"
    f = "{:+.1f}" if signed else "{:.1f}"
    return f"{f.format(100 * value)} [{f.format(100 * ci[0])}, {f.format(100 * ci[1])}]"


def study_rows(root: Path, preset: str) -> list[list[str]]:
    """The claims read from kept studies of `preset`: the parameter and operation counts
    (complexity), recognition retention (retention), Proposition 1 on the trained cores
    (robustness) and the chip's figures (chip)."""
    rows = []
    for folder in keep.studies("complexity", root):
        res = json.loads((folder / "results.json").read_text())
        kept_preset, task = folder.parts[-3:-1]  # studies/<study>/<preset>/<task>/<model>_seed<n>
        if kept_preset != preset or not {"spikingnav", "annnav"} <= set(res):
            continue
        sn, ann = res["spikingnav"], res["annnav"]
        scale = reported_by_paper.SCALE
        for name, mine, ours, theirs in (
            ("parameters", lambda r: r["params"]["total"] / 1e6, "M", "params_m"),
            ("operations a step", lambda r: r["effective_ops"] / 1e9, "G", "gflops"),
        ):
            s, a = mine(sn), mine(ann)
            rows.append(
                [
                    f"{task}: SpikingNav below ANNNav in {name}",
                    f"{scale['spikingnav'][theirs]}{ours} vs {scale['annnav'][theirs]}{ours} (model-scale table)",
                    f"{s:.3g}{ours} vs {a:.3g}{ours} (`{folder.relative_to(root.parent)}`)",
                    f"{a / s:.2f}x (paper {scale['annnav'][theirs] / scale['spikingnav'][theirs]:.2f}x)",
                    "agrees (exact count)" if s < a else "disagrees (exact count)",
                ]
            )
    for folder in keep.studies("retention", root):
        res = json.loads((folder / "results.json").read_text())
        if folder.parts[-3] != preset:
            continue
        pairs = {task: tuple(t["rows"][k]["backbone"] for k in ("ann", "snn")) for task, t in res["tasks"].items()}
        seen = set()
        for task, t in res["tasks"].items():
            if pairs[task] in seen:  # the same two backbones, measured once
                continue
            seen.add(pairs[task])
            whose = f" ({task}'s backbones)" if len(set(pairs.values())) > 1 else ""
            ann, snn = (t["rows"][k]["recognition"] for k in ("ann", "snn"))
            d = t["difference"]["recognition"]  # SNN minus ANN; the paper puts the ANN above
            claim = None if d is None or d["diff"] is None else (-d["diff"], (-d["ci"][1], -d["ci"][0]))
            rows.append(
                [
                    f"recognition{whose}: the ANN backbone above the SNN in retention",
                    "49.33 vs 44.82 (retention figure, on ImageNet-C)",
                    f"{percent(ann['retention'], ann['retention_ci'])} vs "
                    f"{percent(snn['retention'], snn['retention_ci'])} (this world's views, severity 5)",
                    "not paired" if claim is None else percent(*claim, signed=True),
                    "unresolved" if claim is None else verdict(claim[1]),
                ]
            )
    for folder in keep.studies("robustness", root):
        res = json.loads((folder / "results.json").read_text())
        if folder.parts[-3] != preset:
            continue
        table = res["per_corruption"].values()
        certified = [t["certified"] for t in table]
        steps = sum(round(t["certified"] * t["steps"]) for t in table)
        how_much = "nothing" if steps == 0 else "almost nothing" if max(certified) < 0.01 else "some steps"
        flipped = sum(t["certified_but_flipped"] + t["bound_violations"] for t in table)
        alone = [t["input_alone_breaks"] for t in table if "input_alone_breaks" in t]
        why = ""  # recorded since the budget's split was
        if alone:
            why = f"; the input term alone reaches the margin at {min(alone):.3f}-{max(alone):.3f} of steps"
        rows.append(
            [
                f"{res['task']}: Proposition 1 certifies the SPN's spikes under the corruptions",
                "a bound (proved, not measured)",
                f"certified {steps:,} of {sum(t['steps'] for t in table):,} steps across the {len(certified)} "
                f"corruptions (at most {max(certified):.2g} of one's){why} (`{folder.relative_to(root.parent)}`)",
                "",
                ("holds (no certified step changed its spikes)" if flipped == 0 else "violated")
                + f", certifies {how_much} here",
            ]
        )
    # the fit is the paper's SSE's whatever run a chip study measured: one row
    for folder in [f for f in keep.studies("chip", root) if f.parts[-3] == preset][:1]:
        res = json.loads((folder / "results.json").read_text())
        fit = res["calibration"]["paper_preset_dense"]
        rows.append(
            [
                "the chip: cycles, current and energy of the SSE (dense mode)",
                f"{res['paper']['cycles_per_sample']:.4g} cycles, {res['paper']['current_ma']} mA, "
                f"{res['paper']['energy_j']} J",
                f"{fit['cycles_per_sample']:.4g} cycles, {fit['current_ma']:.1f} mA, {fit['energy_j']:.2f} J "
                "(the paper's SSE on the fitted model)",
                "",
                "by construction (the model's constants are fitted to these figures)",
            ]
        )
    return rows


def claims_section(root: Path) -> list[str]:
    """The closing section: for each preset and world with kept runs, one row a claim."""
    runs = [*keep.kept_runs(root), *keep.kept_runs(root, standard=False)]
    found: dict[tuple[str, str, str], dict[tuple[str, int], keep.Kept]] = {}
    for run in runs:
        res = run[1]
        found.setdefault((res.preset, res.world, res.task), {})[res.model, res.seed] = run
    out = []
    for preset in sorted({p for p, _, _ in found}):
        for world in sorted({w for p, w, _ in found if p == preset}, key=lambda w: (w != "standard", w)):
            resamples = stats_resamples(found, preset, world)
            # the standard world lists every claim (what is still to run, too); another
            # world only those it has both models of
            rows = [
                navigation_row(c, found[preset, world, c.task], resamples)
                for c in NAV_CLAIMS
                if (preset, world, c.task) in found
                and (world == "standard" or {c.above, c.below} <= {m for m, _ in found[preset, world, c.task]})
            ]
            if not rows:
                continue
            if world == "standard":
                rows += study_rows(root, preset)
            label = "" if world == "standard" else f", the {world} world (an easier world: labelled apart)"
            out += [
                f"### `{preset}`{label}",
                "",
                *markdown.table(["the paper's claim", "paper", "this world", "difference [95% CI]", "verdict"], rows),
                "",
            ]
    if not out:
        return []
    return [
        "## What this world says",
        "",
        f"One row a claim of the paper, by a rule fixed before the runs: {RULE} (the figure and CI "
        "either way). The paper's figures are RoboTHOR's, in percent; this world's are fractions.",
        "",
        *out,
    ]


def stats_resamples(found: dict, preset: str, world: str) -> int:
    """The bootstrap resamples the kept runs of a preset and world were evaluated with."""
    runs = [run for (p, w, _), kept in found.items() if (p, w) == (preset, world) for run in kept.values()]
    return runs[0][2]["config"]["eval"]["bootstrap"]
