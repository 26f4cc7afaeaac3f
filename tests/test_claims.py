"""The claims section's rows read from the kept studies of this repository (results/):
each row's figures as the study's results.json gives them, computed here again."""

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
