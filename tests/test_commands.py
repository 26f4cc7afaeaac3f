"""The commands: they run at the smoke preset, write what they say, refuse bad input."""
import json
import subprocess
import sys

import pytest


def run(*args, cwd):
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=600)


@pytest.fixture(scope="module")
def root():
    from pathlib import Path
    return Path(__file__).resolve().parents[1]


def test_show_env_writes_its_pictures(root, tmp_path):
    out = tmp_path / "show"
    r = run("experiments.show_env", "--preset", "smoke", "--task", "pointnav", "--seed", "1",
            "--out", str(out), "--json", cwd=root)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[0].startswith("preset: smoke")
    results = json.loads(r.stdout.strip().splitlines()[-1])
    assert (out / "sheet.png").stat().st_size > 1000 and (out / "walk.gif").exists()
    assert json.loads((out / "results.json").read_text()) == results
    assert results["success"] == 1.0  # the shortest-path follower solves the episode
    assert "provenance" in json.loads((out / "config.json").read_text())


def test_show_corruptions_writes_the_grid(root, tmp_path):
    r = run("experiments.show_corruptions", "--preset", "smoke", "--size", "32", "--out",
            str(tmp_path), cwd=root)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "grid.png").exists()


@pytest.mark.parametrize("args, words", [
    (("experiments.show_env", "--preset", "laptop"), "--preset: invalid choice"),
    (("experiments.show_env", "--preset", "smoke", "--steps", "0"), "--steps must be >= 1"),
    (("experiments.show_corruptions", "--preset", "smoke", "--size", "4"), "--size must be >= 16"),
    (("experiments.bench", "env", "--batches", "0"), "--batches and --steps must be >= 1"),
])
def test_bad_input_exits_2_with_one_line(root, tmp_path, args, words):
    r = run(*args, "--out", str(tmp_path / "x"), cwd=root) if "bench" not in args[0] else run(*args, cwd=root)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and words in lines[0], r.stderr
    assert not (tmp_path / "x").exists()  # nothing half-written


def test_pointnav_trains_evaluates_and_writes_results(root, tmp_path):
    out = tmp_path / "pn"
    r = run("experiments.pointnav", "--preset", "smoke", "--seed", "0", "--out", str(out), "--json", cwd=root)
    assert r.returncode == 0, r.stderr[-3000:]
    results = json.loads(r.stdout.strip().splitlines()[-1])
    assert json.loads((out / "results.json").read_text()) == results
    from envs import corruptions
    assert set(results["eval"]) == {"clean", "avg", *corruptions.ALL}
    assert set(results["baselines"]) == {"random", "blind"}
    for row in list(results["eval"].values()) + list(results["baselines"].values()):
        lo, hi = row["sr_ci"]
        assert 0 <= lo <= row["sr"] <= hi <= 1 and row["episodes"] == results["eval"]["clean"]["episodes"]
    assert len(results["curve"]) == 4 and results["curve"][-1]["steps"] == results["env_steps"]
    assert (out / "training_curve.png").stat().st_size > 1000 and (out / "robustness.png").exists()
    assert (out / "checkpoints").exists() and "ppo" in json.loads((out / "config.json").read_text())["config"]
    saved = json.loads((out / "episodes.json").read_text())  # per-episode metrics, for paired studies
    assert set(saved["runs"]) == {"clean", *corruptions.ALL}
    n = len(saved["episode_id"])
    assert sum(saved["runs"]["clean"]["success"]) == pytest.approx(results["eval"]["clean"]["sr"] * n)
    again = run("experiments.pointnav", "--preset", "smoke", "--out", str(out), cwd=root)
    assert again.returncode == 2 and "--resume" in again.stderr  # an existing run is not overwritten


@pytest.mark.parametrize("args, words", [
    (("--steps", "0"), "--steps must be an integer >= 1"),
    (("--num-envs", "3"), "minibatches must be a divisor of num_envs (3)"),
    (("--leak", "1.5"), "leak must be in (0, 1)"),
    (("--threshold", "0"), "threshold must be > 0"),
    (("--model", "transformer"), "--model: invalid choice"),
])
def test_navigation_bad_input_exits_2_with_one_line(root, tmp_path, args, words):
    r = run("experiments.objectnav", "--preset", "smoke", *args, "--out", str(tmp_path / "x"), cwd=root)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and words in lines[0], r.stderr
    assert not (tmp_path / "x").exists()


def test_robustness_study_writes_consistent_tables(root, tmp_path):
    import csv
    r = run("experiments.robustness", "--preset", "smoke", "--task", "pointnav", "--corruptions", "spatter",
            "lower_fov", "--out", str(tmp_path), "--json", cwd=root)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert set(res["per_corruption"]) == {"spatter", "lower_fov"}
    rows = list(csv.DictReader((tmp_path / "robustness.csv").open()))
    for row in rows:
        want = res["per_corruption"][row["corruption"]]
        assert float(row["certified"]) == pytest.approx(want["certified"])
        assert want["certified_but_flipped"] == 0 and want["bound_violations"] == 0  # Proposition 1
        assert want["certified"] <= want["preserved"] + 1e-9
    assert (tmp_path / "budget.png").exists()
    bad = run("experiments.robustness", "--preset", "smoke", "--corruptions", "fog", "--out", str(tmp_path / "x"),
              cwd=root)
    assert bad.returncode == 2 and "--corruptions" in bad.stderr and not (tmp_path / "x").exists()
