"""Paired comparisons of two runs that played the same episodes (episodes.json's "runs":
{condition: {metric: (E,) per-episode values}}): the mean difference per metric, its
paired bootstrap CI and a sign-flip randomisation p-value (`stats.paired_test`), and the
difference of two retention ratios (`retention_difference`). Which split a comparison
reads (`reported`: test where every run has it) and two models' test episodes pooled
over seeds (`pooled_test`). Shared by the studies and the results document."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from envs import corruptions
from spikenav_jax.evaluation import stats

# name: (condition, metric); "avg" pairs each episode's mean over the seven corruptions
METRICS = {
    "clean_sr": ("clean", "success"),
    "clean_spl": ("clean", "spl"),
    "avg_sr": ("avg", "success"),
    "avg_spl": ("avg", "spl"),
}


def per_episode(runs: dict, condition: str, metric: str) -> np.ndarray:
    """(E,) for a condition, (E, 7) for "avg" (the seven corruptions)."""
    if condition == "avg":
        return np.stack([runs[c][metric] for c in corruptions.ALL], -1)
    return np.asarray(runs[condition][metric])


def compare(runs: dict, reference: dict, resamples: int, level: float, metrics: dict | None = None) -> dict:
    """{name: paired test of runs - reference} for each (condition, metric) in `metrics`
    (default METRICS) that both runs have."""
    have = lambda r, cond: cond in r or (cond == "avg" and all(c in r for c in corruptions.ALL))
    return {
        name: stats.paired_test(per_episode(runs, *what), per_episode(reference, *what), resamples, level)
        for name, what in (metrics or METRICS).items()
        if have(runs, what[0]) and have(reference, what[0])
    }


def clean_and_corrupted(per_item: dict) -> tuple[np.ndarray, np.ndarray]:
    """(clean (N,), corrupted (N, 7)) float scores from {condition: (N,)} for clean and the
    seven corruptions (views or episodes)."""
    clean = np.asarray(per_item["clean"], float)
    return clean, np.stack([np.asarray(per_item[c], float) for c in corruptions.ALL], -1)


def retention_difference(a: dict, b: dict, resamples: int, level: float = 0.95) -> dict:
    """R_ret = corrupted / clean of `a` minus that of `b` on the same items, paired (each
    {condition: (N,) per-item success}): {"diff" (None where either has no clean
    success), "ci", "dropped"} (`stats.ratio_difference_ci`)."""
    (clean_a, corr_a), (clean_b, corr_b) = clean_and_corrupted(a), clean_and_corrupted(b)
    ci = stats.ratio_difference_ci((corr_a, clean_a), (corr_b, clean_b), resamples, level)
    both = clean_a.mean() > 0 and clean_b.mean() > 0
    diff = float(corr_a.mean() / clean_a.mean() - corr_b.mean() / clean_b.mean()) if both else None
    return {"diff": diff, "ci": (ci.lo, ci.hi), "dropped": ci.dropped}


def reported(*records: dict) -> tuple[str, list[dict]]:
    """The split a comparison of these episodes.json records reads, and each record's
    episodes on it ({"episode_id", "runs"}): the test split where every record has its test
    section (the split to report), else val for all (older records: one split throughout)."""
    if all("test" in r for r in records):
        return "test", [r["test"] for r in records]
    return "val", list(records)


def pooled_test(pairs: dict[int, tuple[Path, Path]]) -> tuple[list[int], list[dict]]:
    """Two models' test episodes pooled over seeds, the seeds taken as fixed: `pairs`
    {seed: (run folder of model a, of model b)}. Only seeds where both runs have their test
    section, on the same test episodes and with every condition, are pooled; returns (those
    seeds, [runs of a, runs of b]), each {condition: {"success", "spl": (E,) concatenated}}
    ({} where no seed qualifies)."""
    seeds, pooled = [], ([], [])
    for seed, folders in sorted(pairs.items()):
        records = [json.loads((f / "episodes.json").read_text()) for f in folders]
        split, played = reported(*records)
        if split != "test" or played[0]["episode_id"] != played[1]["episode_id"]:
            continue
        if not all(c in p["runs"] for p in played for c in ("clean", *corruptions.ALL)):
            continue
        seeds.append(seed)
        for side, p in zip(pooled, played):
            side.append(p["runs"])
    joined = [
        {c: {k: np.concatenate([r[c][k] for r in side]) for k in ("success", "spl")} for c in side[0]} if side else {}
        for side in pooled
    ]
    return seeds, joined
