"""The paper's studies at the smoke preset: each writes what it says, and what it writes
agrees with itself and with the runs it read. The studies share one working folder, so
the main jobs' runs (SpikingNav's and ANNNav's) are the ones the others find."""

import functools
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from envs import corruptions
from spikenav_jax import run_config
from tests.conftest import refused
from tests.study_commands import ROOT, keep_run, last_json, rows_of, run


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("studies")


@pytest.fixture(scope="module")
def main_job(work):
    """The main job at smoke (with its milestones evaluated), where the studies look for its run."""
    out = work / "runs" / "objectnav" / "spikingnav_smoke_seed0"
    return out, last_json(run("experiments.objectnav", "--seed", "0", "--val-curve", "--out", str(out), cwd=work))


def test_behaviour_replays_the_main_jobs_clean_evaluation(work, main_job, tmp_path, monkeypatch, capsys):
    """experiments.behaviour on the smoke job's folder: its agent, rebuilt from config.json,
    plays the clean evaluation's episodes with its key, so every episode ends as it did in
    the job (success, length, path, against episodes.json); with argmax actions, as a
    greedy evaluation plays them; a folder that holds no run exits 2 in one line, before
    any work."""
    from experiments import behaviour
    from experiments.common import navigation

    out, results = main_job
    r = subprocess.run(
        [sys.executable, "-m", "experiments.behaviour", str(out), "--out", "beh", "--json"],
        capture_output=True,
        text=True,
        cwd=work,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=900,
    )
    b = last_json(r)["runs"][0]
    saved = json.loads((out / "episodes.json").read_text())["runs"]["clean"]
    for k in ("success", "episode_length", "path_length"):
        np.testing.assert_array_equal(np.asarray(b["episode"][k]), np.asarray(saved[k]), err_msg=k)
    assert b["replay_differs"] == 0 and b["episodes"] == results["eval"]["clean"]["episodes"]
    assert round(b["sr"] * b["episodes"]) == round(results["eval"]["clean"]["sr"] * b["episodes"])
    # only End or the step limit end an episode: the lost ones that stopped early called End
    limit = run_config.resolve("objectnav", "spikingnav", "smoke").env.task.eval_max_steps
    early_loss = (np.asarray(saved["episode_length"]) < limit) & (np.asarray(saved["success"]) == 0)
    assert b["failures"]["wrong_end"] == int(early_loss.sum())
    # argmax actions (--actions greedy): the episodes as a greedy evaluation plays them, not checked
    from envs.episodes import eval_set
    from spikenav_jax.evaluation import evaluate

    monkeypatch.chdir(work)
    loaded = navigation.load_trained(out, log=lambda *_: None)
    g = behaviour.behaviour(out, loaded, greedy=True)
    cfg, trained = loaded
    pool = evaluate.subset(eval_set(trained.env_cfg, cfg.eval.split), cfg.eval.episodes_per_scene)
    policy = evaluate.trained_policy(trained.agent_cfg, trained.params, trained.frozen, True)
    clean = evaluate.run_conditions(policy, trained.env_cfg, pool, ("clean",), navigation.eval_rng(0))["clean"]
    assert g["greedy"] and g["replay_differs"] is None and not cfg.eval.greedy
    for k in ("success", "episode_length", "path_length"):
        np.testing.assert_array_equal(np.asarray(g["episode"][k]), np.asarray(clean[k]), err_msg=k)
    code, lines = refused(behaviour.main, [str(out), str(tmp_path)], tmp_path, monkeypatch, capsys)
    assert code == 2 and len(lines) == 1 and "runs: " in lines[0] and "not a finished run" in lines[0]


@pytest.fixture(scope="module")
def annnav_job(work):
    """ANNNav's main job at smoke (no baselines), where the studies look for its run."""
    out = work / "runs" / "objectnav" / "annnav_smoke_seed0"
    args = ("--seed", "0", "--model", "annnav", "--no-baselines", "--out", str(out))
    return out, last_json(run("experiments.objectnav", *args, cwd=work))


@pytest.fixture(scope="module")
def retention(work, main_job, annnav_job):
    """The retention study over the two main jobs' runs, kept under work/kept_pair."""
    root = work / "kept_pair"
    for out, _ in (main_job, annnav_job):
        keep_run(out, root, work)
    return last_json(run("experiments.retention", "--root", str(root), "--out", "ret", cwd=work))


def test_main_job_trains_evaluates_and_writes_results(work, main_job):
    import dataclasses

    from envs import corruptions
    from spikenav_jax import config
    from spikenav_jax.training import pretrain

    out, results = main_job
    assert json.loads((out / "results.json").read_text()) == results
    assert set(results["eval"]) == {"clean", "avg", *corruptions.ALL}
    assert set(results["baselines"]) == {"random", "blind"}
    for row in list(results["eval"].values()) + list(results["baselines"].values()):
        lo, hi = row["sr_ci"]
        assert 0 <= lo <= row["sr"] <= hi <= 1 and row["episodes"] == results["eval"]["clean"]["episodes"]
    assert len(results["curve"]) == 4 and results["curve"][-1]["steps"] == results["env_steps"]
    assert (out / "training_curve.png").stat().st_size > 1000 and (out / "robustness.png").exists()
    assert (out / "checkpoints").exists()
    recorded = json.loads((out / "config.json").read_text())["config"]
    assert "ppo" in recorded and recorded["pretrain"] == dataclasses.asdict(pretrain.PRESETS["smoke"])
    cfg = config.resolve("spikingnav", "objectnav", "smoke")
    assert recorded["backbone"] == pretrain.find(pretrain.setup(cfg, True, "smoke")[0], True).name
    # every milestone evaluated clean on the same episodes with the same key; the job keeps
    # the one of best val SR (the first of equals), so the clean evaluation is its row
    val = results["val_curve"]
    assert [r["update"] for r in val] == [r["update"] for r in results["curve"]][1::2]  # a milestone a chunk
    chosen = results["chosen"]
    best = max(val, key=lambda r: r["sr"])
    assert (chosen["update"], chosen["val_sr"], chosen["last_update"]) == (
        best["update"],
        best["sr"],
        val[-1]["update"],
    )
    assert (best["sr"], best["spl"]) == (results["eval"]["clean"]["sr"], results["eval"]["clean"]["spl"])
    assert all(r["episodes"] == results["eval"]["clean"]["episodes"] for r in val)
    assert bool(results["test_last"]) == (chosen["update"] != chosen["last_update"])  # the last's test SR beside
    saved = json.loads((out / "episodes.json").read_text())  # per-episode metrics, for paired studies
    assert set(saved["runs"]) == {"clean", *corruptions.ALL}
    n = len(saved["episode_id"])
    for cond, row in results["eval"].items():
        if cond != "avg":
            assert sum(saved["runs"][cond]["spl"]) == pytest.approx(row["spl"] * n)
    # the test split: the same layout as val's, on other episodes; argmax actions clean
    assert set(results["test"]) == set(results["eval"]) and set(results["test_greedy"]) == {"clean"}
    assert set(results["test_baselines"]) == {"random", "blind"}
    held = saved["test"]
    from envs.episodes import eval_set
    from spikenav_jax.evaluation import evaluate

    env_cfg = run_config.resolve("objectnav", "spikingnav", "smoke").env
    per_scene = evaluate.PRESETS["smoke"].episodes_per_scene
    test_pool, val_pool = (evaluate.subset(eval_set(env_cfg, split), per_scene) for split in ("test", "val"))
    assert held["episode_id"] == np.asarray(test_pool.episode_id).tolist()  # the test split's own episodes
    assert not np.allclose(np.asarray(test_pool.start_pos), np.asarray(val_pool.start_pos))  # in other scenes
    assert len(held["episode_id"]) == results["test"]["clean"]["episodes"]
    for part, runs in (("test", held["runs"]), ("test_greedy", held["greedy"]), ("test_baselines", held["baselines"])):
        for cond, m in runs.items():
            assert np.mean(m["success"]) == pytest.approx(results[part][cond]["sr"]), (part, cond)
    again = subprocess.run(
        [sys.executable, "-m", "experiments.objectnav", "--preset", "smoke", "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=work,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert again.returncode == 2 and "--resume" in again.stderr  # an existing run is not overwritten


def test_a_kept_run_gives_its_weights_without_training(work, main_job, monkeypatch, tmp_path):
    """experiments.keep copies the finished main job (its outputs and the final trained
    layers); a fresh checkout without runs/ then gets those weights from train_agent, and
    a kept run from other configs is not used."""
    import jax

    from experiments import keep
    from experiments.common import navigation
    from spikenav_jax.training import checkpoints

    out, results = main_job
    r = subprocess.run(
        [sys.executable, "-m", "experiments.keep", str(out), "--root", str(work / "kept")],
        capture_output=True,
        text=True,
        cwd=work,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert r.returncode == 0, r.stderr[-2000:]
    dest = work / "kept" / "smoke" / "objectnav" / "spikingnav_seed0"
    assert {p.name for p in dest.iterdir()} == {
        "config.json",
        "results.json",
        "episodes.json",
        "params.msgpack",
        "meta.json",
        *results["figures"],
    }
    assert json.loads((dest / "results.json").read_text()) == results
    last = checkpoints.latest(out)
    meta = json.loads((last / "meta.json").read_text())
    state, _ = checkpoints.load(last, None, meta["fingerprint"])
    # the weights kept are those the job evaluated: the milestone of best val SR (--val-curve)
    state = {"params": checkpoints.load_milestone_at(out, results["chosen"]["update"], state["params"])}

    monkeypatch.chdir(work)  # the shipped backbone is found from here
    monkeypatch.setattr(keep, "ROOT", work / "kept")
    logs = []
    fresh = tmp_path / "fresh"
    run = run_config.resolve("objectnav", "spikingnav", "smoke", 0)
    trained = navigation.train_agent(run, fresh, resume=True, log=logs.append)
    assert any("kept run" in line for line in logs) and not fresh.exists()  # nothing trained
    assert trained.fingerprint == meta["fingerprint"] and trained.curve == results["curve"]
    for a, b in zip(jax.tree.leaves(trained.params), jax.tree.leaves(state["params"])):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert keep.final_params(dest, "another-fingerprint", trained.params) is None
    for folder in (dest, out):  # kept, and the runs/ folder's latest checkpoint, as saved
        for a, b in zip(
            jax.tree.leaves(keep.final_params(folder, meta["fingerprint"])), jax.tree.leaves(state["params"])
        ):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert keep.final_params(out, "another-fingerprint") is None

    class Trains(Exception):
        pass

    def fit(*_, **__):
        raise Trains

    monkeypatch.setattr(navigation, "fit", fit)  # a study that needs milestones trains anyway
    with pytest.raises(Trains):
        navigation.train_agent(run, tmp_path / "again", resume=True, log=logs.append, reuse_kept=False)
    assert navigation.finished("objectnav", "spikingnav", "smoke", 1) is None  # no such run anywhere
    bad = subprocess.run(
        [sys.executable, "-m", "experiments.keep", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=work,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert bad.returncode == 2 and "not a finished run" in bad.stderr and len(bad.stderr.splitlines()) == 1


def test_backfilled_test_sections_are_the_jobs_own(work, main_job, tmp_path):
    """A run finished before the job evaluated the test split (its results and episodes
    without the test sections, schema 2) gets, from experiments.backfill_test, exactly the
    sections the job itself writes (same weights, episodes and key), and nothing else in
    its files changes; a second call leaves it as it is."""
    import shutil

    out, results = main_job
    old = tmp_path / "old"
    shutil.copytree(out, old)
    parts = ("test", "test_greedy", "test_baselines")
    record = {k: v for k, v in results.items() if k not in parts} | {"schema": 2}
    (old / "results.json").write_text(json.dumps(record))
    episodes = json.loads((out / "episodes.json").read_text())
    (old / "episodes.json").write_text(json.dumps({k: v for k, v in episodes.items() if k != "test"}))
    cmd = [sys.executable, "-m", "experiments.backfill_test", str(old)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=work, env=env, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    filled = json.loads((old / "results.json").read_text())
    for part in parts:
        assert filled[part] == results[part], part
    assert {k: v for k, v in filled.items() if k != "timings"} == {k: v for k, v in results.items() if k != "timings"}
    assert json.loads((old / "episodes.json").read_text()) == episodes
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=work, env=env, timeout=900)
    assert r.returncode == 0 and "left as it is" in r.stderr


def test_the_report_is_the_kept_runs_formatted(work, main_job, tmp_path):
    """experiments.report writes each kept run's conditions and baselines, numbers and CIs
    as its results.json has them, between the markers, leaving the hand-written rest
    alone; --check then passes, and fails once the document is edited."""
    from experiments import keep, report

    out, results = main_job
    kept = work / "kept"
    if not (kept / "smoke" / "objectnav" / "spikingnav_seed0" / "meta.json").exists():
        keep_run(out, kept, work)
    doc = tmp_path / "results.md"
    doc.write_text("# Results\n\nwritten by hand\n")
    cmd = [sys.executable, "-m", "experiments.report", "--root", str(kept), "--document", str(doc)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    assert subprocess.run(cmd, capture_output=True, cwd=work, env=env).returncode == 0
    text = doc.read_text()
    assert text.startswith("# Results\n\nwritten by hand\n") and report.BEGIN in text and report.END in text
    lines = text.splitlines()
    cell = lambda row, m: f"{row[m]:.3f} [{row[m + '_ci'][0]:.3f}, {row[m + '_ci'][1]:.3f}]"
    for cond, row in results["eval"].items():  # val beside test, each as its results.json has it
        name = "average of the seven" if cond == "avg" else cond
        held = results["test"][cond]
        want = f"| {name} | {cell(row, 'sr')} | {cell(row, 'spl')} | {cell(held, 'sr')} | {cell(held, 'spl')} |"
        assert want in lines, cond
    assert sum(line.startswith("| [") for line in lines) == len(results["baselines"]) == 2
    greedy = results["test_greedy"]["clean"]
    assert f"| clean, argmax actions |  |  | {cell(greedy, 'sr')} | {cell(greedy, 'spl')} |" in lines
    # the paper's table beside the kept runs, in percent, on the test split: this run's
    # row, and one not kept (the paper's retention is its corrupted SR over its clean SR:
    # 40.18%, as it reports)
    clean = results["test"]["clean"]
    mine = (
        f"| objectnav | spikingnav | 34.12 / 16.20 | 13.71 | 40.18 | `smoke`, seed 0, test | {100 * clean['sr']:.1f} ["
    )
    row = next(line for line in lines if line.startswith(mine))
    episodes = json.loads((out / "episodes.json").read_text())["test"]["runs"]
    clean_sr = np.mean(episodes["clean"]["success"])
    corrupted_sr = np.mean([episodes[c]["success"] for c in corruptions.ALL])
    retention = f"{100 * corrupted_sr / clean_sr:.1f} [" if clean_sr > 0 else "undefined (no clean success) |"
    assert row.split("| ")[-1].startswith(retention), row
    assert "| pointnav | spikingnav | 96.54 / 72.93 |  |  |  | not kept | not kept | not kept | not kept |" in lines
    assert subprocess.run(cmd, capture_output=True, cwd=work, env=env).returncode == 0
    assert doc.read_text() == text  # regenerating changes nothing
    assert subprocess.run(cmd + ["--check"], capture_output=True, cwd=work, env=env).returncode == 0
    doc.write_text(text.replace("| clean |", "| clean (edited) |"))
    assert subprocess.run(cmd + ["--check"], capture_output=True, cwd=work, env=env).returncode == 1
    # the README's headline table: a row for each task and model of the pair on test, the
    # blind agent beside; with one seed its pooled SR is the run's own, with its own CI
    blind, avg = results["test_baselines"]["blind"], results["test"]["avg"]
    want = (
        f"| objectnav | spikingnav | `smoke`, seed 0 | test | {cell(clean, 'sr')} | {clean['sr']:.3f} | "
        f"{clean['spl']:.3f} | {avg['sr']:.3f} | {cell(blind, 'sr')} | 0.341 |"
    )
    headline = report.headline(keep.kept_runs(kept))
    assert headline.startswith(report.BEGIN) and want in headline.splitlines()
    readme = tmp_path / "README.md"
    readme.write_text(f"# A tool\n\n{headline}\nwritten by hand\n".replace(want, want.replace("test", "val")))
    check = cmd + ["--readme", str(readme), "--check"]
    doc.write_text(text)
    assert subprocess.run(check, capture_output=True, cwd=work, env=env).returncode == 1  # the README is stale


def test_a_run_in_another_world_is_kept_and_reported_apart(work, main_job, tmp_path):
    """A run of another world (`--world`) is kept under TASK-WORLD and gets its own section,
    outside every table that pools the standard world's runs."""
    import shutil

    from experiments import keep, report

    out, results = main_job
    small = tmp_path / "run_small"
    shutil.copytree(out, small)
    record = json.loads((small / "results.json").read_text())
    (small / "results.json").write_text(json.dumps({**record, "world": "small"}))
    root = tmp_path / "results"
    keep_run(out, root, work)
    keep_run(small, root, work)
    assert (root / "smoke" / "objectnav-small" / "spikingnav_seed0" / "meta.json").exists()
    assert [r.world for _, r, _ in keep.kept_runs(root)] == ["standard"]
    assert [r.world for _, r, _ in keep.kept_runs(root, standard=False)] == ["small"]
    text = report.generate(root)
    standard, elsewhere = text.split("## Kept runs in other worlds", 1)
    assert "from the 1 run(s) kept" in standard and "(small world)" not in standard
    assert "### objectnav (small world), spikingnav, seed 0 (`smoke`)" in elsewhere


def test_config_changes_read_a_missing_field_as_off_or_as_not_comparable():
    from experiments.common import runs_section

    old = {"config": {"agent": {"leak": 0.5}, "ppo": {"lr": 1e-3}}}  # kept before prev_action and pretrain
    new = {"config": {"agent": {"leak": 0.5, "prev_action": False}, "ppo": {"lr": 1e-3}, "pretrain": {"steps": 3000}}}
    assert runs_section.config_changes(new, old) == ([], ["pretrain.steps"])
    assert runs_section.config_changes(old, new) == ([], ["pretrain.steps"])
    new["config"]["agent"]["prev_action"] = True  # against its off value, which the old run had
    new["config"]["ppo"]["lr"] = 2e-3
    assert runs_section.config_changes(new, old) == (["agent.prev_action = true", "ppo.lr = 0.002"], ["pretrain.steps"])
    assert runs_section.config_changes(old, old) == ([], [])


def test_the_report_sets_a_kept_variant_against_its_default_run(work, main_job, tmp_path):
    """A run kept under results/variants/<name>/ gets its own section: the config fields it
    changes (a field the default run predates reads as its off value, so it is not one)
    and each condition's difference from the default, paired over the same test episodes,
    as the per-episode values give it; a variant that played other episodes is not paired."""
    import shutil

    from experiments import report

    out, _ = main_job
    root = tmp_path / "results"
    keep_run(out, root, work)
    default = root / "smoke" / "objectnav" / "spikingnav_seed0"
    variant = root / "variants" / "probe" / "smoke" / "objectnav" / "spikingnav_seed0"
    shutil.copytree(default, variant)
    ref_config = json.loads((default / "config.json").read_text())
    del ref_config["config"]["agent"]["prev_action"]  # as in a run kept before the field existed
    (default / "config.json").write_text(json.dumps(ref_config))
    config = json.loads((variant / "config.json").read_text())
    config["config"]["ppo"]["lr"] = 2 * config["config"]["ppo"]["lr"]
    (variant / "config.json").write_text(json.dumps(config))
    episodes = json.loads((variant / "episodes.json").read_text())
    clean = episodes["test"]["runs"]["clean"]  # the split compared: val's stay the default's
    ref_sr, ref_spl = np.mean(clean["success"]), np.mean(clean["spl"])
    clean["success"] = [1.0] * len(clean["success"])
    clean["spl"] = [0.5] * len(clean["spl"])
    (variant / "episodes.json").write_text(json.dumps(episodes))

    text = report.generate(root)
    val_curve = json.loads((default / "results.json").read_text())["val_curve"]
    assert val_curve and "The params kept during training (milestones)" in text
    for r in val_curve:  # the kept run's evaluation curve, a row a milestone
        assert f"| {r['update']} | {r['steps']:,} | {r['sr']:.3f} [{r['sr_ci'][0]:.3f}, " in text
    section = text.split("### probe: objectnav, spikingnav, seed 0 (`smoke`)", 1)[1]
    assert f"differs from in: ppo.lr = {json.dumps(config['config']['ppo']['lr'])}. Paired" in section
    assert f"Paired over the {len(episodes['test']['episode_id'])} test episodes" in section
    pairs = section.split("Paired over", 1)[1].splitlines()  # the differences' table
    row = next(line for line in pairs if line.startswith("| clean |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1].startswith(f"{1.0 - ref_sr:+.3f} [") and cells[3].startswith(f"{0.5 - ref_spl:+.3f} [")
    same = next(line for line in pairs if line.startswith("| spatter |"))
    assert same.split("|")[2].strip() == "+0.000 [+0.000, +0.000]"  # an untouched condition

    episodes["test"]["episode_id"] = [i + 1000 for i in episodes["test"]["episode_id"]]
    (variant / "episodes.json").write_text(json.dumps(episodes))
    assert "Played other episodes than the default run" in report.generate(root)


def test_the_report_sets_the_papers_pair_against_each_other_over_seeds(work, main_job, tmp_path):
    """With SpikingNav and ANNNav kept for two seeds on the same episodes, the report gives
    each seed's clean SR difference on the test split as numpy computes it from
    episodes.json, and over the seeds the difference of the seed means with Student's t CI
    (scipy) and the exact sign-flip p of two seeds (0.5 at best). Only the test outcomes
    differ between the copies, so a section read from val would show no difference."""
    import shutil

    from scipy import stats as sps

    from experiments import report

    out, _ = main_job
    root = tmp_path / "results"
    keep_run(out, root, work)
    base = root / "smoke" / "objectnav" / "spikingnav_seed0"
    success = {}
    for model, seed, flip in (("spikingnav", 1, 2), ("annnav", 0, 3), ("annnav", 1, 5)):
        dest = root / "smoke" / "objectnav" / f"{model}_seed{seed}"
        shutil.copytree(base, dest)
        results = json.loads((dest / "results.json").read_text())
        (dest / "results.json").write_text(json.dumps({**results, "model": model, "seed": seed}))
        episodes = json.loads((dest / "episodes.json").read_text())
        clean = np.asarray(episodes["test"]["runs"]["clean"]["success"], float)
        clean[::flip] = 1 - clean[::flip]  # another run's outcomes on the same episodes
        episodes["test"]["runs"]["clean"]["success"] = clean.tolist()
        (dest / "episodes.json").write_text(json.dumps(episodes))
        success[model, seed] = clean
    saved = json.loads((base / "episodes.json").read_text())
    success["spikingnav", 0] = np.asarray(saved["test"]["runs"]["clean"]["success"])
    text = report.generate(root)
    section = text.split("### objectnav: spikingnav against annnav (`smoke`, seeds 0, 1)", 1)[1].split("\n## ", 1)[0]
    assert f"the same {len(saved['test']['episode_id'])} test episodes" in section
    lines = section.splitlines()
    for seed in (0, 1):
        d = success["spikingnav", seed].mean() - success["annnav", seed].mean()
        row = next(line for line in lines if line.startswith(f"| {seed} |"))
        assert row.split(" | ")[3].startswith(f"{d:+.3f} ["), row
    diffs = np.array([success["spikingnav", s].mean() - success["annnav", s].mean() for s in (0, 1)])
    half = sps.t.ppf(0.975, 1) * diffs.std(ddof=1) / np.sqrt(2)
    row = next(line for line in lines if line.startswith("| clean SR |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[3] == f"{diffs.mean():+.3f} [{diffs.mean() - half:+.3f}, {diffs.mean() + half:+.3f}]", row
    flips = [abs(a * diffs[0] + b * diffs[1]) / 2 >= abs(diffs.mean()) - 1e-12 for a in (-1, 1) for b in (-1, 1)]
    assert cells[4] == f"{np.mean(flips):.3f} (2 seeds)"
    pooled = np.concatenate([success["spikingnav", s] for s in (0, 1)]) - np.concatenate(
        [success["annnav", s] for s in (0, 1)]
    )
    assert cells[5].startswith(f"{pooled.mean():+.3f} [")
    assert "## The ablation" not in text  # no single-part variant kept yet

    # a kept SSE-only run of seed 0: the ablation table sets it against SpikingNav on its episodes
    dest = root / "smoke" / "objectnav" / "sse_only_seed0"
    shutil.copytree(base, dest)
    results = json.loads((dest / "results.json").read_text())
    (dest / "results.json").write_text(json.dumps({**results, "model": "sse_only"}))
    episodes = json.loads((dest / "episodes.json").read_text())
    clean = 1 - np.asarray(episodes["test"]["runs"]["clean"]["success"], float)
    episodes["test"]["runs"]["clean"]["success"] = clean.tolist()
    (dest / "episodes.json").write_text(json.dumps(episodes))
    section = report.generate(root).split("## The ablation", 1)[1].split("\n## ", 1)[0]
    assert "### objectnav, seed 0 (`smoke`)" in section and "seed 1" not in section
    assert "test episodes" in section
    rows = {line.split(" | ")[0].strip("| "): line for line in section.splitlines() if line.startswith("| ")}
    assert list(rows)[2:] == ["annnav", "sse_only", "spikingnav"]  # ablation.MODELS' order, after the header
    d = clean.mean() - success["spikingnav", 0].mean()
    assert rows["sse_only"].split(" | ")[4].startswith(f"{d:+.3f} ["), rows["sse_only"]
    assert [c.strip() for c in rows["spikingnav"].strip("|").split("|")][-2:] == ["", ""]  # the reference itself


def test_the_claims_section_judges_each_claim_by_its_rule(work, main_job, tmp_path):
    """The closing section's rows on two seeds of the pair whose test outcomes are set by
    hand: SpikingNav wins every clean test episode and ANNNav half (its clean SR claim
    agrees, +0.5 over the pooled episodes), ANNNav wins every corrupted one (the corrupted
    SR claim disagrees, and retention, 0 against 1 / 0.5, too), SPL is untouched (both the
    same run: unresolved); a seed whose run lacks its test section is left out."""
    import shutil

    from envs import corruptions
    from experiments import report

    out, _ = main_job
    root = tmp_path / "results"
    keep_run(out, root, work)
    base = root / "smoke" / "objectnav" / "spikingnav_seed0"
    folders = {}
    for model, seed in (("spikingnav", 0), ("spikingnav", 1), ("annnav", 0), ("annnav", 1)):
        dest = root / "smoke" / "objectnav" / f"{model}_seed{seed}"
        if dest != base:
            shutil.copytree(base, dest)
            results = json.loads((dest / "results.json").read_text())
            (dest / "results.json").write_text(json.dumps({**results, "model": model, "seed": seed}))
        episodes = json.loads((dest / "episodes.json").read_text())
        runs = episodes["test"]["runs"]
        n = len(runs["clean"]["success"])
        runs["clean"]["success"] = [1.0] * n if model == "spikingnav" else [float(i < n / 2) for i in range(n)]
        for c in corruptions.ALL:
            runs[c]["success"] = [float(model == "annnav")] * n
        (dest / "episodes.json").write_text(json.dumps(episodes))
        folders[model, seed] = dest

    def rows():
        section = report.generate(root).split("## What this world says", 1)[1].split("\n## ", 1)[0]
        table = [[c.strip() for c in r.strip("|").split("|")] for r in section.splitlines() if r.startswith("| ")]
        return {cells[0]: cells for cells in table}

    found = rows()
    clean = found["objectnav: SpikingNav above ANNNav in clean SR"]
    ann_sr = np.mean([float(i < n / 2) for i in range(n)])
    assert clean[2] == f"1.000 vs {ann_sr:.3f} (seeds 0, 1; {2 * n} test episodes)", clean
    assert clean[3].startswith(f"{1 - ann_sr:+.3f} [") and clean[4] == "agrees", clean
    corrupted = found["objectnav: SpikingNav above ANNNav in corrupted SR"]
    assert corrupted[3] == "-1.000 [-1.000, -1.000]" and corrupted[4] == "disagrees", corrupted
    retention = found["objectnav: SpikingNav above ANNNav in navigation retention"]
    assert retention[3].startswith(f"{0 - 1 / ann_sr:+.3f} [") and retention[4] == "disagrees", retention
    spl = found["objectnav: SpikingNav above ANNNav in clean SPL"]
    assert spl[3] == "+0.000 [+0.000, +0.000]" and spl[4] == "unresolved", spl
    assert found["objectnav: SpikingNav above SSE-only in corrupted SR"][2] == "not kept on test for both"

    for name in ("episodes.json", "results.json"):  # as a run kept before the test split was evaluated
        path = folders["annnav", 1] / name
        path.write_text(json.dumps({k: v for k, v in json.loads(path.read_text()).items() if not k.startswith("test")}))
    clean = rows()["objectnav: SpikingNav above ANNNav in clean SR"]
    assert clean[2] == f"1.000 vs {ann_sr:.3f} (seed 0; {n} test episodes)", clean


def np_paired_run(w_r, w_h, r, r_hat, leak, threshold, floor):
    """The SPN stepped in numpy (float64) on a clean and a perturbed stream (S, E, D_in),
    both from rest, with its membrane floor (in thresholds) and Proposition 1's budget,
    margin and certificate written out: (||leak I + W_h||, {name: (S, E)})."""
    n = w_h.shape[0]
    norm = np.abs(leak * np.eye(n) + w_h).sum(0).max()  # row-vector states: the largest column sum
    u = u_hat = np.zeros((r.shape[1], n))
    budget, certified = np.zeros(r.shape[1]), np.ones(r.shape[1], bool)
    out = []
    for x, x_hat in zip(r, r_hat):
        v, v_hat = leak * u + x @ w_r + u @ w_h, leak * u_hat + x_hat @ w_r + u_hat @ w_h
        s, s_hat = v >= threshold, v_hat >= threshold
        low = -floor * threshold
        u, u_hat = np.where(s, 0.0, np.maximum(v, low)), np.where(s_hat, 0.0, np.maximum(v_hat, low))
        recurrent, input_term = norm * budget, np.abs((x_hat - x) @ w_r).max(-1)
        budget = recurrent + input_term
        margin = np.abs(v - threshold).min(-1)
        certified = certified & (budget < margin)
        out.append(
            {
                "budget": budget,
                "margin": margin,
                "certified": certified,
                "preserved": (s == s_hat).all(-1),
                "input_term": input_term,
                "recurrent_term": recurrent,
            }
        )
    return norm, {k: np.stack([o[k] for o in out]) for k in out[0]}


def kept_study_in_report(out: Path, cwd: Path, title: str, row: str, table: dict) -> None:
    """Keeps a Proposition 1 study's folder with `experiments.keep` and checks that the report,
    under `title`, gives its `row` with the steps and the certified and preserved fractions
    of `table`, and in the table of the budget's terms the fraction of steps whose input
    term alone reached the margin."""
    import tempfile

    from experiments import report

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "results"
        keep_run(out, root, cwd)
        text = report.generate(root).split(f"## {title}", 1)[1]
        want = table[row]
        line, terms = [line for line in text.splitlines() if line.startswith(f"| {row} |")][:2]
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[1:4] == [f"{want['steps']:,}", f"{want['certified']:.3f}", f"{want['preserved']:.3f}"], line
        assert [c.strip() for c in terms.strip("|").split("|")][3] == f"{want['input_alone_breaks']:.3f}", terms


def test_robustness_study_writes_consistent_tables(work, main_job, monkeypatch):
    """The study's spatter row recomputed here: its sensory streams regenerated (the study's
    key, episodes and step count) and the main job's SPN, with the weights and constants
    of its checkpoint, stepped in numpy on them. Then, since no spike flips at the smoke
    corruptions (the membranes stay far from threshold, so a zero certified-but-flipped
    count would hold for any certificate), the same streams with the perturbation scaled
    up until spikes flip: the study's `paired_run` finds the flips numpy finds, and
    certifies none of them (Proposition 1)."""
    import jax

    from envs.episodes import eval_set
    from experiments import robustness as study
    from spikenav_jax import agents, config
    from spikenav_jax.evaluation import evaluate, robustness
    from spikenav_jax.training import checkpoints, pretrain

    res = last_json(
        run(
            "experiments.robustness",
            "--task",
            "objectnav",
            "--corruptions",
            "spatter",
            "lower_fov",
            "--out",
            "rob",
            cwd=work,
        )
    )
    assert set(res["per_corruption"]) == {"spatter", "lower_fov"}
    for row in rows_of(work / "rob" / "robustness.csv"):
        want = res["per_corruption"][row["corruption"]]
        assert float(row["certified"]) == pytest.approx(want["certified"])
        assert int(row["certified_but_flipped"]) == want["certified_but_flipped"]
        assert int(row["bound_violations"]) == want["bound_violations"] == 0
    assert (work / "rob" / "budget.png").exists()
    kept_study_in_report(work / "rob", work, "Proposition 1 on the trained agents", "spatter", res["per_corruption"])

    run_dir = main_job[0]
    assert work / res["run"] == run_dir  # the study read the main job's run
    last = checkpoints.latest(run_dir)
    state, _ = checkpoints.load(last, None, json.loads((last / "meta.json").read_text())["fingerprint"])
    monkeypatch.chdir(work)  # where the studies find the pretrained backbone
    cfg = config.resolve("spikingnav", "objectnav", "smoke")
    env_cfg = run_config.resolve("objectnav", "spikingnav", "smoke").env
    frozen = agents.frozen_from_pretrained(pretrain.obtain(cfg, "smoke", log=lambda *_: None)[0])
    pool = evaluate.subset(eval_set(env_cfg, "val"), evaluate.PRESETS["smoke"].episodes_per_scene)
    streams = robustness.sensory_streams(
        cfg, state["params"], frozen, env_cfg, pool, "spatter", study.STEPS["smoke"], jax.random.PRNGKey(20_000)
    )
    alive = np.asarray(streams["alive"])
    r, r_hat = (np.asarray(streams[k], np.float64) for k in ("r", "r_hat"))
    core = state["params"]["core"]
    w_r, w_h = (np.asarray(core[k], np.float64) for k in ("w_r", "w_h"))
    leak, threshold = float(state["leak"]), float(state["threshold"])
    norm, mine = np_paired_run(w_r, w_h, r, r_hat, leak, threshold, cfg.membrane_floor)

    row = res["per_corruption"]["spatter"]
    cert = mine["certified"] & alive
    assert res["episodes"] == alive.shape[1] and row["steps"] == alive.sum()
    assert row["certified"] == pytest.approx(cert.sum() / alive.sum(), abs=1e-12)
    assert row["preserved"] == pytest.approx((mine["preserved"] & alive).sum() / alive.sum(), abs=1e-12)
    assert row["certified_but_flipped"] == (cert & ~mine["preserved"]).sum()
    assert 0 < row["certified"] < 1  # the certificate decides: some steps are certified, some not
    for name in ("budget", "margin", "input_term", "recurrent_term"):
        assert row[f"{name}_median"] == pytest.approx(np.median(mine[name][alive]), rel=1e-4, abs=1e-6)
    for name in ("budget", "margin"):
        trace = res["trace_episode_0"]["spatter"][name]  # episode 0 while it runs
        np.testing.assert_allclose(trace, mine[name][alive[:, 0], 0], rtol=1e-4, atol=1e-6)
    # which term breaks the certificate at a step: the input's alone, or the budget carried over
    alone = (mine["input_term"] >= mine["margin"]) & alive
    carried = (mine["input_term"] < mine["margin"]) & (mine["budget"] >= mine["margin"]) & alive
    assert row["input_alone_breaks"] == pytest.approx(alone.sum() / alive.sum(), abs=1e-12)
    assert row["recurrent_breaks"] == pytest.approx(carried.sum() / alive.sum(), abs=1e-12)
    assert res["state_norm"] == pytest.approx(norm, rel=1e-5)

    paired = functools.partial(robustness.paired_run, floor=cfg.membrane_floor)
    pairs = jax.jit(jax.vmap(paired, in_axes=(None, None, None, 1, 1, None, None), out_axes=1))
    heads = state["params"]["heads"]["actor"]["kernel"]
    flipped = certified_perturbed = 0
    for scale in (0.1, 1.0, 10.0, 100.0):
        r_scaled = r + scale * (r_hat - r)
        out = {
            k: np.asarray(v)
            for k, v in pairs(
                core["w_r"], core["w_h"], heads, r.astype(np.float32), r_scaled.astype(np.float32), leak, threshold
            ).items()
        }
        _, ref = np_paired_run(w_r, w_h, r, r_scaled, leak, threshold, cfg.membrane_floor)
        np.testing.assert_array_equal(out["preserved"][alive], ref["preserved"][alive])
        cert = out["certified"] & alive
        assert not (cert & ~out["preserved"]).any(), scale  # Proposition 1
        flipped += (~out["preserved"] & alive).sum()
        certified_perturbed += (cert & (out["budget"] > 0)).sum()
    assert row["preserved"] == 1.0 and flipped > 0 and certified_perturbed > 0  # both sides occur


def test_retention_is_the_ratio_of_the_kept_runs_test_performances(work, retention, tmp_path, monkeypatch, capsys):
    """The retention study on the kept pair: navigation is each kept run's test SR (clean and
    the seven corruptions' average, as episodes.json's test outcomes give it), recognition
    counts of views classified right by the backbone that run froze, each R_ret their ratio,
    the SNN-minus-ANN differences as numpy computes them from the same items; the report
    tabulates it and the claims section reads its recognition difference. A root with no
    kept pair exits 2 naming --root."""
    import shutil

    from experiments import report
    from experiments import retention as study

    table = rows_of(work / "ret" / "retention.csv")
    assert len(table) == 4 and (work / "ret" / "retention.png").stat().st_size > 1000
    t = retention["tasks"]["objectnav"]
    assert list(retention["tasks"]) == ["objectnav"] and t["seeds"] == [0]  # no PointNav pair kept
    kept = work / "kept_pair" / "smoke" / "objectnav"
    items = {}
    for backbone, model in (("ann", "annnav"), ("snn", "spikingnav")):
        row = t["rows"][backbone]
        saved = json.loads((kept / f"{model}_seed0" / "episodes.json").read_text())["test"]["runs"]
        clean = np.asarray(saved["clean"]["success"], float)
        corrupted = np.stack([saved[c]["success"] for c in corruptions.ALL], -1).astype(float)
        nav = row["navigation"]
        assert nav["clean"] == pytest.approx(clean.mean()) and nav["corrupted"] == pytest.approx(corrupted.mean())
        assert nav["items"] == len(clean)
        items[backbone] = (clean, corrupted)
        config = json.loads((kept / f"{model}_seed0" / "config.json").read_text())["config"]
        assert row["backbone"] == config["backbone"]  # the checkpoint the run froze
        for part in ("recognition", "navigation"):
            r = row[part]
            assert r["retention"] == (pytest.approx(r["corrupted"] / r["clean"]) if r["clean"] > 0 else None)
            csv_row = next(x for x in table if x["backbone"] == backbone and x["part"] == part)
            assert float(csv_row["clean"]) == pytest.approx(r["clean"], abs=1e-4)
        views, rec = row["recognition"]["items"], row["recognition"]
        # accuracies are counts of views classified right: of `views` clean, of 7 x `views` corrupted
        assert views > 0 and rec["clean"] * views == pytest.approx(round(rec["clean"] * views), abs=1e-9)
        assert rec["corrupted"] * 7 * views == pytest.approx(round(rec["corrupted"] * 7 * views), abs=1e-9)
    d = t["difference"]["navigation"]
    ratio = lambda clean, corrupted: corrupted.mean() / clean.mean() if clean.mean() > 0 else None
    want = [ratio(*items[k]) for k in ("snn", "ann")]
    assert d["diff"] == (None if None in want else pytest.approx(want[0] - want[1]))
    rec = {k: t["rows"][k]["recognition"] for k in ("ann", "snn")}
    got = t["difference"]["recognition"]["diff"]
    assert got == pytest.approx(rec["snn"]["retention"] - rec["ann"]["retention"])

    root = tmp_path / "results"  # the pair's runs and the study kept together
    shutil.copytree(work / "kept_pair", root)
    keep_run(work / "ret", root, work)
    text = report.generate(root)
    section = text.split("## Recognition against navigation: the retention ratio", 1)[1]
    for backbone, model in (("ann", "annnav"), ("snn", "spikingnav")):
        r = t["rows"][backbone]["recognition"]
        want = f"| {backbone.upper()} ({model}) | recognition accuracy | {r['items']} | {r['clean']:.3f} | "
        assert any(line.startswith(want) for line in section.splitlines()), want
    claim = next(line for line in text.splitlines() if line.startswith("| recognition: the ANN backbone above"))
    assert f"{-100 * got:+.1f} [" in claim, claim

    (tmp_path / "empty").mkdir()
    args = ["--preset", "smoke", "--root", str(tmp_path / "empty")]
    code, lines = refused(study.main, args, tmp_path, monkeypatch, capsys)
    assert code == 2 and len(lines) == 1 and "--root" in lines[0] and "no task has both" in lines[0], lines
    assert not (tmp_path / "runs").exists()  # nothing written


def test_ablation_rows_are_paired_on_the_same_episodes(work, annnav_job, tmp_path):
    res = last_json(run("experiments.ablation", "--models", "spikingnav", "annnav", "--out", "abl", cwd=work))
    table = {r["model"]: r for r in rows_of(work / "abl" / "ablation.csv")}
    assert set(table) == {"spikingnav", "annnav"} and (work / "abl" / "ablation.png").exists()
    ids = {
        m: json.loads((work / "runs" / "objectnav" / f"{m}_smoke_seed0" / "episodes.json").read_text())
        for m in ("spikingnav", "annnav")
    }
    assert ids["spikingnav"]["episode_id"] == ids["annnav"]["episode_id"] == res["episode_id"]
    # each paired test again from the saved per-episode metrics: the difference of means, and
    # the sign-flip p-value by exact enumeration, which the study's Monte-Carlo p must match
    from envs import corruptions
    from spikenav_jax.evaluation import evaluate
    from tests.test_stats import check_monte_carlo_p, exact_sign_flip_p

    per_episode = lambda m, cond, metric: (
        np.asarray(ids[m]["runs"][cond][metric], float)
        if cond == "clean"
        else np.mean([ids[m]["runs"][c][metric] for c in corruptions.ALL], axis=0)
    )
    for name, cond, metric in (
        ("clean_sr", "clean", "success"),
        ("clean_spl", "clean", "spl"),
        ("avg_sr", "avg", "success"),
        ("avg_spl", "avg", "spl"),
    ):
        test = res["paired_tests"]["annnav"][name]
        d = per_episode("annnav", cond, metric) - per_episode("spikingnav", cond, metric)
        assert test["diff"] == pytest.approx(d.mean(), abs=1e-12) and test["episodes"] == len(d)
        check_monte_carlo_p(test["p"], exact_sign_flip_p(d), evaluate.PRESETS["smoke"].bootstrap)
        assert float(table["annnav"][f"{name}_minus_spikingnav_p"]) == pytest.approx(test["p"])
        assert float(table["annnav"][f"{name}_minus_spikingnav"]) == pytest.approx(test["diff"], abs=1e-12)
    assert float(table["annnav"]["clean_sr"]) == pytest.approx(res["table"]["annnav"]["clean"]["sr"])

    # kept, the study is found by task, preset and seed, and the report draws its figure,
    # saying which models it draws when the table has others
    from experiments import ablation, keep

    root = tmp_path / "results"
    keep_run(work / "abl", root, work)
    kept = keep.study_path("ablation", "objectnav", "all", "smoke", 0, root)
    assert {"ablation.png", "ablation.csv", "meta.json"} <= {p.name for p in kept.iterdir()}
    assert keep.studies("ablation", root) == [kept]
    figure = "![ablation](../results/studies/ablation/smoke/objectnav/all_seed0/ablation.png)"
    assert figure in ablation._ablation_figure(kept, {"annnav", "spikingnav"}, root)
    more = ablation._ablation_figure(kept, {"annnav", "sse_only", "spikingnav"}, root)
    assert "which draws annnav, spikingnav" in more[0]


def test_qualitative_plays_the_evaluations_episode_under_each_condition(work, main_job, tmp_path):
    """The episode pictured is the main job's first clean success, and under each condition
    it plays as the job's evaluation played it (episodes.json: success, length, path; the
    whole pool's SR); each path moves only on MoveAhead and sums to its path length, each
    GIF lasts the episode, and the kept study's report rows are the results'."""
    from PIL import Image

    from experiments import report

    out, job = main_job
    saved = json.loads((out / "episodes.json").read_text())["runs"]
    conditions = ["clean", "spatter", "lower_fov"]
    res = last_json(run("experiments.qualitative", "--corruption", *conditions, "--out", "qual", cwd=work))
    assert list(res["conditions"]) == conditions
    won = np.flatnonzero(np.asarray(saved["clean"]["success"]) > 0)
    assert res["clean_successes"] == won.tolist()
    assert res["episode"] == (won[0] if len(won) else 0) and res["chosen"] == "first clean success"
    i = res["episode"]
    for cond, played in res["conditions"].items():
        assert played["metrics"]["success"] == saved[cond]["success"][i]
        assert played["steps"] == saved[cond]["episode_length"][i]
        assert played["metrics"]["path_length"] == pytest.approx(saved[cond]["path_length"][i], abs=1e-5)
        assert played["evaluation_sr"] == pytest.approx(job["eval"][cond]["sr"])
        path, actions = np.asarray(played["path"]), np.asarray(played["actions"])
        assert len(path) == played["steps"] + 1 and len(actions) == played["steps"]
        step = np.linalg.norm(np.diff(path, axis=0), axis=1)
        moved = actions == 0  # MoveAhead: at most 0.25 m; anything else: no motion
        assert np.all(step[~moved] < 1e-6) and np.all(step[moved] <= 0.25 + 1e-5)
        assert played["metrics"]["path_length"] == pytest.approx(step.sum(), abs=1e-4)
        gif = Image.open(work / "qual" / f"episode_{cond}.gif")
        assert gif.size[0] == 2 * gif.size[1]  # clean | seen
        duration = 0  # identical frames may be merged into one longer frame: count time, not frames
        for k in range(gif.n_frames):
            gif.seek(k)
            duration += gif.info["duration"]
        assert duration == 150 * played["steps"]
    assert res["figures"] == ["trajectories.png", *(f"strip_{c}.png" for c in conditions)]
    assert all((work / "qual" / f).stat().st_size > 1000 for f in res["figures"])

    root = tmp_path / "results"
    keep_run(work / "qual", root, work)
    kept = root / "studies" / "qualitative" / "smoke" / "objectnav" / "spikingnav_seed0"
    assert not list(kept.glob("*.gif"))  # the animations stay in runs/
    text = report.generate(root).split("## One episode under each corruption", 1)[1]
    for cond, played in res["conditions"].items():
        line = next(line for line in text.splitlines() if line.startswith(f"| {cond} |"))
        cells = [c.strip() for c in line.strip("|").split("|")]
        outcome = "success" if played["metrics"]["success"] else "failure"
        assert cells[1:4] == [outcome, f"{played['metrics']['spl']:.2f}", str(played["steps"])], line
    assert f"({'../' + str(Path('results') / kept.relative_to(root) / 'trajectories.png')})" in text


def test_model_scale_table_reads_the_runs_it_finds(work, annnav_job):
    complexity = lambda *args: last_json(run("experiments.complexity", "--batch", "1", *args, cwd=work))
    res = complexity("--models", "spikingnav", "annnav", "sse_only", "--out", "cx")
    table = {r["model"]: r for r in rows_of(work / "cx" / "complexity.csv")}
    found = json.loads((work / "runs" / "objectnav" / "spikingnav_smoke_seed0" / "results.json").read_text())
    assert float(table["spikingnav"]["objectnav_sr"]) == pytest.approx(found["eval"]["clean"]["sr"])
    assert table["sse_only"]["objectnav_sr"] == "" and table["spikingnav"]["pointnav_sr"] == ""  # no such runs
    assert float(table["annnav"]["params_m"]) == pytest.approx(res["annnav"]["params"]["total"] / 1e6)
    # --trained: the spike rates of the run's trained weights where a run exists, the initial ones elsewhere
    trained = complexity("--models", "spikingnav", "sse_only", "--trained", "--out", "cx2")
    assert trained["spikingnav"]["weights"].startswith("trained weights of runs/objectnav/spikingnav_smoke_seed0")
    assert trained["sse_only"]["weights"] == res["sse_only"]["weights"] and not res["spikingnav"]["weights"].startswith(
        "trained"
    )
    assert trained["sse_only"]["effective_ops"] == pytest.approx(res["sse_only"]["effective_ops"])
    from experiments import report  # kept and tabulated: the rows as complexity.csv has them

    keep_run(work / "cx2", work / "kept_cx", work)
    text = report.generate(work / "kept_cx").split("## Model scale at measured spike rates", 1)[1]
    row = {r["model"]: r for r in rows_of(work / "cx2" / "complexity.csv")}["spikingnav"]
    want = f"| spikingnav | {float(row['params_m']):.2f} | {float(row['dense_gmacs']):.4g} | "
    assert any(line.startswith(want) and "trained weights of" in line for line in text.splitlines()), want


@pytest.mark.parametrize(
    "module, args, words",
    [
        ("sweep", ("--leak", "1.2"), "--leak values must be in (0, 1)"),
        ("sweep", ("--threshold", "0.5", "0.5"), "--threshold values must be distinct"),
        ("qualitative", ("--corruption", "fog"), "--corruption: invalid choice"),
        ("qualitative", ("--episode", "100000"), "--episode must be in [0, "),
        ("ablation", ("--models", "annnav"), "--models must include spikingnav"),
        ("robustness", ("--corruptions", "fog"), "--corruptions: 'fog' is not one of"),
    ],
)
def test_study_bad_input_exits_2_with_one_line(module, args, words, tmp_path, monkeypatch, capsys):
    import importlib

    main = importlib.import_module(f"experiments.{module}").main
    code, lines = refused(main, [*args, "--preset", "smoke", "--out", "x"], tmp_path, monkeypatch, capsys)
    assert code == 2 and len(lines) == 1 and words in lines[0], lines
    assert not (tmp_path / "x").exists() and not (tmp_path / "runs").exists()


def finished_record(**fields):
    """A main job's results record with made-up numbers (`experiments.common.job_results`)."""
    from experiments.common import job_results

    score = job_results.Score(episodes=8, sr=0.25, sr_ci=(0.07, 0.59), spl=0.2, spl_ci=(0.0, 0.45))
    base = dict(
        task="objectnav",
        model="spikingnav",
        preset="smoke",
        seed=0,
        split="val",
        greedy=False,
        corruptions_version=2,
        leak=0.5,
        threshold=1.0,
        eval={"clean": score},
        baselines={"blind": score},
        env_steps=128,
        train_steps_per_s=None,
        timings={"train_s": 1.0},
        curve=[{"update": 1, "steps": 128}],
        figures=[],
    )
    return job_results.JobResults(**{**base, **fields})


def test_results_records_round_trip_and_read_older_files_and_refuse_newer():
    from experiments.common import job_results

    rec = finished_record()
    assert job_results.JobResults.from_json(json.loads(json.dumps(rec.to_json()))) == rec
    assert rec.to_json()["schema"] == job_results.SCHEMA
    old = rec.to_json()
    del old["schema"], old["corruptions_version"]  # as written before either was stored
    read = job_results.JobResults.from_json(old)
    assert read.schema == 1 and read.corruptions_version == 1 and read.eval == rec.eval
    with pytest.raises(job_results.SchemaError, match="newer"):
        job_results.JobResults.from_json({**rec.to_json(), "schema": job_results.SCHEMA + 1})
    partial = rec.to_json()
    del partial["curve"]
    with pytest.raises(job_results.SchemaError, match="curve"):
        job_results.JobResults.from_json(partial)
    kept = sorted(  # every kept run reads, variants included (a kept study's results are its own)
        p for p in (ROOT / "results").rglob("results.json") if "studies" not in p.relative_to(ROOT).parts
    )
    assert any("variants" in k.parts for k in kept)
    for path in kept:
        assert job_results.load(path.parent).eval["clean"].episodes > 0


def test_the_kept_default_runs_are_what_the_default_command_trains():
    """Each run kept under results/<preset>/<task>/ has the fingerprint the current code
    gives the default run of its task, model, preset and seed, so the main job and the
    studies reuse it; a run of another option belongs under results/variants/. Runs of
    another world (results/<preset>/<task>-<world>/) are kept with the options they ran
    with, apart from every table of the standard world's (their fingerprints are held by
    the next test)."""
    from experiments.common import job_results, navigation

    metas = [m for m in sorted((ROOT / "results").glob("*/*/*/meta.json")) if "-" not in m.parent.parent.name]
    assert metas
    for meta in metas:
        results = job_results.load(meta.parent)
        run = run_config.resolve(results.task, results.model, results.preset, results.seed)
        _, name, _ = navigation.backbone(run, log=lambda *_: None)
        assert json.loads(meta.read_text())["fingerprint"] == navigation.fingerprint(run, name), meta.parent


def test_every_kept_runs_fingerprint_is_what_its_record_gives_today():
    """Each kept run, the defaults and the variants alike: its config.json rebuilt into a
    run (`run_config.from_record`) has, with the backbone it records, the fingerprint its
    weights were kept under, so a change of the configs' identity cannot pass unseen."""
    from experiments.common import job_results, navigation

    metas = sorted((ROOT / "results").glob("*/*/*/meta.json")) + sorted(
        (ROOT / "results" / "variants").glob("*/*/*/*/meta.json")
    )
    assert len(metas) >= 12
    shipped = ROOT / "spikenav_jax" / "data" / "backbones"
    for meta in metas:
        r = job_results.load(meta.parent)
        record = json.loads((meta.parent / "config.json").read_text())["config"]
        run = run_config.from_record(r.task, r.model, r.preset, r.seed, record)
        # records older than the pretraining's do not name their backbone: one of those shipped
        names = [record["backbone"]] if record.get("backbone") else [p.name for p in shipped.iterdir()]
        made = {navigation.fingerprint(run, name) for name in names}
        assert json.loads(meta.read_text())["fingerprint"] in made, meta


def test_studies_evaluate_again_a_run_made_on_other_episodes(tmp_path, monkeypatch):
    # a finished run evaluated on an older preset's episodes, or under an older version
    # of the corruptions, is evaluated again (the studies pair runs episode by episode,
    # condition by condition); one on the preset's episodes with the current ones is reused
    from envs import corruptions
    from envs.episodes import eval_set
    from experiments.common import navigation
    from spikenav_jax.evaluation import evaluate

    monkeypatch.chdir(tmp_path)
    want = evaluate.PRESETS["smoke"]
    env_cfg = run_config.resolve("objectnav", "spikingnav", "smoke").env
    ids = np.asarray(evaluate.subset(eval_set(env_cfg, want.split), want.episodes_per_scene).episode_id)
    out = navigation.run_path("objectnav", "spikingnav", "smoke", 0)
    out.mkdir(parents=True)
    calls = []

    def fake_job(run, where, **kw):
        assert (run.task, run.model, run.preset, run.seed) == ("objectnav", "spikingnav", "smoke", 0)
        calls.append(kw)
        (where / "episodes.json").write_text(json.dumps({"episode_id": ids.tolist(), "runs": {}}))
        return {"split": want.split, "greedy": want.greedy, "baselines": {}}

    monkeypatch.setattr(navigation, "job", fake_job)
    current = corruptions.VERSION
    for saved, version, evaluated_again in (
        (ids[:-1], current, True),
        (ids, current - 1, True),
        (ids, None, True),
        (ids, current, False),
    ):
        record = finished_record(split=want.split, greedy=want.greedy).to_json()
        if version is None:  # a file from before the corruptions were versioned (and the schema stored)
            del record["corruptions_version"], record["schema"]
        else:
            record["corruptions_version"] = version
        (out / "results.json").write_text(json.dumps(record))
        (out / "episodes.json").write_text(json.dumps({"episode_id": saved.tolist(), "runs": {}}))
        calls.clear()
        _, runs = navigation.obtain("objectnav", "spikingnav", "smoke", 0, log=lambda *_: None)
        assert bool(calls) == evaluated_again and np.array_equal(runs["episode_id"], ids)
        if evaluated_again:  # resumed from its checkpoints (not retrained), baselines kept
            assert calls[0]["resume"] and calls[0]["baselines"]
