"""The leak and threshold sweep at the smoke preset: its CSV, matrices and report rows
agree, and a rerun or a grown grid trains only what is missing."""

import json

import pytest

from tests.study_commands import keep_run, last_json, rows_of, run


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("studies")


def test_sweep_heatmaps_match_the_csv_and_resume_skips_done_points(work, tmp_path):
    """The CSV, the matrices and the kept study's report rows say the same of each point;
    run again, the sweep redoes no finished point; a grid grown by one point, in another
    folder, takes the others from the kept sweep and trains only the new one."""
    import shutil

    from experiments import keep, report

    args = ("experiments.sweep", "--leak", "0.5", "0.9", "--threshold", "0.75", "--out", "sw")
    res = last_json(run(*args, cwd=work))
    rows = rows_of(work / "sw" / "sweep.csv")
    assert len(rows) == 2 and res["points_trained"] == 2 and (work / "sw" / "heatmaps.png").exists()
    root = tmp_path / "results"
    keep_run(work / "sw", root, work)
    text = report.generate(root).split("## The SPN's leak and threshold", 1)[1]
    config = json.loads((work / "sw" / "config.json").read_text())["config"]
    assert config["eval"]["split"] == "test" and "the same test episodes" in text  # it reports: test
    for r in rows:
        i, j = res["leaks"].index(float(r["leak"])), res["thresholds"].index(float(r["threshold"]))
        for m in ("clean_sr", "corrupted_sr", "retention", "spike_rate"):
            cell = res["matrices"][m][i][j]  # None (undefined or diverged) is a blank CSV field
            assert (r[m] == "") == (cell is None) and (cell is None or float(r[m]) == pytest.approx(cell))
        line = next(line for line in text.splitlines() if line.startswith(f"| {r['leak']} | {r['threshold']} |"))
        cells = [c.strip() for c in line.strip("|").split("|")]
        if r["diverged_at"]:
            assert cells[2] == f"diverged at update {r['diverged_at']}", line
        else:
            ci = f"{float(r['clean_sr']):.3f} [{float(r['clean_sr_lo']):.3f}, {float(r['clean_sr_hi']):.3f}]"
            assert cells[2] == ci and cells[5] == f"{float(r['spike_rate']):.3f}", line
    points = sorted((work / "sw" / "points").iterdir())
    stamps = [p.stat().st_mtime_ns for p in points]
    again = last_json(run(*args, cwd=work))
    assert again["points_trained"] == 0 and again["matrices"] == res["matrices"]
    assert [p.stat().st_mtime_ns for p in points] == stamps  # finished points are not redone

    kept = keep.study_path("sweep", "objectnav", "spikingnav", "smoke", 0, work / keep.ROOT)
    try:
        keep_run(work / "sw", work / keep.ROOT, work)  # where the sweep looks, from its working folder
        assert sorted(p.name for p in (kept / "points").iterdir()) == [p.name for p in points]
        grown = last_json(
            run("experiments.sweep", "--leak", "0.5", "0.9", "0.7", "--threshold", "0.75", "--out", "sw2", cwd=work)
        )
    finally:
        shutil.rmtree(kept.parents[2])  # results/studies/sweep: other tests share `work`
    assert grown["points_trained"] == 1
    for p in points:
        assert json.loads((work / "sw2" / "points" / p.name).read_text()) == json.loads(p.read_text())
    records = [json.loads((work / "sw2" / r).read_text()) for r in grown["records"]]
    assert len(records) == 3 and all(r["train_s"] > 0 for r in records)
    assert grown["timings"]["train_s"] == pytest.approx(sum(r["train_s"] for r in records))
    assert grown["matrices"]["clean_sr"][:2] == res["matrices"]["clean_sr"]  # leaks 0.5 and 0.9, as kept
