"""SpikingNav against ANNNav over the seeds kept for both: the report's section on the paper's pair."""

from __future__ import annotations

import json

import numpy as np

from envs import corruptions
from experiments import keep
from experiments.common import markdown, paired
from spikenav_jax.evaluation import stats

PAIR = ("spikingnav", "annnav")  # the paper's headline pair: differences are the first minus the second

# the over-seeds table's rows: (name, condition, metric); retention is computed per seed
SEED_METRICS = (
    ("clean SR", "clean", "success"),
    ("clean SPL", "clean", "spl"),
    ("corrupted SR", "avg", "success"),
    ("corrupted SPL", "avg", "spl"),
)


def pair_section(runs: list[keep.Kept]) -> list[str]:
    """SpikingNav against ANNNav for each task and preset with seeds kept for both, on the
    test split where all their runs have it (`paired.reported`): per seed, the difference
    paired over the episodes both played; over the seeds, the difference
    of the seed means (paired by seed: Student's t CI, exact sign-flip p) and the
    difference paired over all their episodes pooled."""
    found: dict[tuple[str, str, str], dict[int, keep.Kept]] = {}
    for run in runs:
        found.setdefault((run[1].preset, run[1].task, run[1].model), {})[run[1].seed] = run
    out = []
    for preset, task in sorted({(k[0], k[1]) for k in found}):
        mine, ref = (found.get((preset, task, m), {}) for m in PAIR)
        both = sorted(set(mine) & set(ref))
        records = [json.loads((side[s][0] / "episodes.json").read_text()) for side in (mine, ref) for s in both]
        split, played = paired.reported(*records)
        episodes = dict(zip([(m, s) for m in PAIR for s in both], played))
        scores = lambda run: run[1].test if split == "test" else run[1].eval
        seeds = sorted(
            seed
            for seed in both
            if episodes[PAIR[0], seed]["episode_id"] == episodes[PAIR[1], seed]["episode_id"]
            and all(c in episodes[m, seed]["runs"] for m in PAIR for c in ("clean", *corruptions.ALL))
        )
        if not seeds:
            continue
        ev = mine[seeds[0]][2]["config"]["eval"]
        resamples, level = ev["bootstrap"], ev["ci"]
        runs_of = {(m, s): episodes[m, s]["runs"] for m in PAIR for s in seeds}
        fmt = lambda v: "undefined" if v is None else f"{v:.3f}"
        per_seed = []
        for s in seeds:
            tests = paired.compare(runs_of[PAIR[0], s], runs_of[PAIR[1], s], resamples, level)
            per_seed.append(
                [
                    str(s),
                    *(markdown.cell(scores(side[s])["clean"], "sr") for side in (mine, ref)),
                    f"{markdown.signed(tests['clean_sr'])}, p = {tests['clean_sr']['p']:.3f}",
                    f"{markdown.signed(tests['avg_sr'])}, p = {tests['avg_sr']['p']:.3f}",
                    *(fmt(retention_of(runs_of[m, s])) for m in PAIR),
                ]
            )
        over = _over_seeds(runs_of, seeds, resamples, level)
        a, b = PAIR
        out += [
            f"### {task}: {a} against {b} (`{preset}`, seeds {', '.join(map(str, seeds))})",
            "",
            f"Each seed's two runs played the same {len(episodes[PAIR[0], seeds[0]]['episode_id'])} "
            f"{split} episodes: per seed, {a} minus {b}, paired over them (the mean difference, its paired "
            f"bootstrap {level:.0%} CI and a sign-flip p-value); the corrupted SR is the seven "
            "corruptions' average, the retention corrupted SR over clean SR.",
            "",
            *markdown.table(
                [
                    "seed",
                    f"{a} clean SR",
                    f"{b} clean SR",
                    "clean SR difference",
                    "corrupted SR difference",
                    f"{a} retention",
                    f"{b} retention",
                ],
                per_seed,
            ),
            "",
            f"Over the seeds: each model's mean of its seed scores (the scores), the difference of "
            f"the means with Student's t {level:.0%} CI over the seeds paired by seed, the exact "
            f"sign-flip p over the seeds (never below {2 / 2 ** len(seeds):.3f} with {len(seeds)}), "
            "and the difference paired over all the seeds' episodes pooled (the seeds taken as fixed).",
            "",
            *markdown.table(
                ["metric", a, b, "difference over seeds", "p over seeds", "difference over pooled episodes"], over
            ),
            "",
        ]
    if out:
        out = ["## The paper's pair, over seeds", "", *out]
    return out


def _over_seeds(runs_of: dict, seeds: list[int], resamples: int, level: float) -> list[list[str]]:
    """The over-seeds table's rows: per metric each model's seed mean (and its seed scores),
    the difference of the means (`stats.seed_test`) and the difference paired over the
    pooled episodes; runs_of: {(model, seed): episodes.json's "runs"}."""
    rows = []
    pooled = {m: _pooled([runs_of[m, s] for s in seeds]) for m in PAIR}
    for name, cond, metric in (*SEED_METRICS, ("retention", None, None)):
        if cond is None:  # a ratio per seed: over the seeds where both are defined
            values = {m: [retention_of(runs_of[m, s]) for s in seeds] for m in PAIR}
            both = [i for i in range(len(seeds)) if all(values[m][i] is not None for m in PAIR)]
            values = {m: np.array([values[m][i] for i in both]) for m in PAIR}
            pooled_cell = "(a ratio: not paired per episode)"
        else:
            values = {
                m: np.array([paired.per_episode(runs_of[m, s], cond, metric).mean() for s in seeds]) for m in PAIR
            }
            test = paired.compare(pooled[PAIR[0]], pooled[PAIR[1]], resamples, level, {"d": (cond, metric)})["d"]
            pooled_cell = f"{markdown.signed(test)}, p = {test['p']:.3f}"
        if not len(values[PAIR[0]]):
            rows.append([name, "undefined", "undefined", "", "", pooled_cell])
            continue
        test = stats.seed_test(values[PAIR[0]], values[PAIR[1]], level)
        ci = "" if test["diff_ci"] is None else " [{:+.3f}, {:+.3f}]".format(*test["diff_ci"])
        rows.append(
            [
                name,
                *(f"{v.mean():.3f} ({', '.join(f'{x:.3f}' for x in v)})" for v in values.values()),
                f"{test['diff']:+.3f}{ci}",
                f"{test['p']:.3f} ({test['seeds']} seeds)",
                pooled_cell,
            ]
        )
    return rows


def _pooled(per_seed: list[dict]) -> dict:
    """The episodes of several runs as one run: {condition: {metric: concatenated}}."""
    return {
        cond: {m: [v for runs in per_seed for v in runs[cond][m]] for m in ("success", "spl")} for cond in per_seed[0]
    }


def retention_of(runs: dict) -> float | None:
    """corrupted SR / clean SR of one run's episodes (None without a clean success)."""
    clean = paired.per_episode(runs, "clean", "success").mean()
    return float(paired.per_episode(runs, "avg", "success").mean() / clean) if clean > 0 else None
