"""The claims section's rows and the README's headline, read from the runs and studies kept
in this repository (results/): each figure as the kept results.json files give it,
computed here again."""

import json
from pathlib import Path

import pytest

from experiments import keep
from experiments.common import claims

ROOT = Path(__file__).resolve().parents[1] / "results"


@pytest.fixture(scope="module")
def rows():
    return {r[0]: r for r in claims.study_rows(ROOT, "cpu")}


def kept(study: str, task: str) -> dict:
    found = [f for f in keep.studies(study, ROOT) if f.parts[-3:-1] == ("cpu", task)]
    assert found, f"no kept {study} study of {task} at cpu under results/"
    return json.loads((found[0] / "results.json").read_text())


def test_counts_are_read_as_they_are(rows):
    res = kept("complexity", "objectnav")
    sn, ann = (res[m]["params"]["total"] for m in ("spikingnav", "annnav"))
    row = rows["objectnav: SpikingNav below ANNNav in parameters"]
    assert row[2].startswith(f"{sn / 1e6:.3g}M vs {ann / 1e6:.3g}M") and row[3].startswith(f"{ann / sn:.2f}x")
    assert row[4] == ("agrees (exact count)" if sn < ann else "disagrees (exact count)")


def test_recognition_retention_is_the_studys_paired_difference_turned_to_the_papers_direction(rows):
    d = kept("retention", "objectnav")["tasks"]["objectnav"]["difference"]["recognition"]
    row = next(r for name, r in rows.items() if name.startswith("recognition"))
    lo, hi = -d["ci"][1], -d["ci"][0]  # the paper puts the ANN above: ANN minus SNN
    assert row[3] == f"{-100 * d['diff']:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}]"
    assert row[4] == claims.verdict((lo, hi))


def test_proposition_1_rows_count_the_certified_steps(rows):
    for task in ("objectnav", "pointnav"):
        table = kept("robustness", task)["per_corruption"].values()
        certified = sum(round(t["certified"] * t["steps"]) for t in table)
        row = rows[f"{task}: Proposition 1 certifies the SPN's spikes under the corruptions"]
        assert row[2].startswith(f"certified {certified:,} of {sum(t['steps'] for t in table):,} steps")
        violated = sum(t["certified_but_flipped"] + t["bound_violations"] for t in table)
        assert row[4].startswith("holds") == (violated == 0)


def test_the_chip_row_is_fitted_by_construction_and_given_once(rows):
    chip = [r for name, r in rows.items() if name.startswith("the chip")]
    assert len(chip) == 1 and chip[0][4].startswith("by construction")


def test_the_verdict_follows_the_rule():
    assert claims.verdict((0.01, 0.2)) == "agrees"
    assert claims.verdict((-0.2, -0.01)) == "disagrees"
    assert claims.verdict((-0.1, 0.1)) == claims.verdict((0.0, 0.1)) == claims.verdict((None, None)) == "unresolved"


def test_the_readmes_headline_pools_each_models_seeds():
    """The README's row for PointNav ANNNav (three seeds kept): SR over the seeds' test
    episodes pooled, with the Wilson CI of that count, then each seed's SR in seed order,
    and the seeds' mean SPL."""
    import numpy as np

    from experiments.common import paper
    from spikenav_jax.evaluation import stats

    runs = keep.kept_runs(ROOT)
    mine = sorted(
        (r for _, r, _ in runs if (r.task, r.model, r.preset) == ("pointnav", "annnav", "cpu")), key=lambda r: r.seed
    )
    assert len(mine) >= 2 and all(r.test for r in mine)
    clean = [r.test["clean"] for r in mine]
    wins, episodes = sum(round(c.sr * c.episodes) for c in clean), sum(c.episodes for c in clean)
    lo, hi = stats.proportion_ci(wins, episodes)
    row = next(line for line in paper.headline(runs) if line.startswith("| pointnav | annnav |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[2] == f"`cpu`, seeds {', '.join(str(r.seed) for r in mine)}" and cells[3] == "test"
    assert cells[4] == f"{wins / episodes:.3f} [{lo:.3f}, {hi:.3f}]"
    assert cells[5] == ", ".join(f"{c.sr:.3f}" for c in clean)
    assert cells[6] == f"{np.mean([c.spl for c in clean]):.3f}"
