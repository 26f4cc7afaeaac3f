"""The training loop: resume equals uninterrupted (bitwise), determinism, refused
checkpoints, the divergence guard, and data-parallel sharding over two devices."""
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import numpy as np
import pytest

import envs
from spikenav_jax import checkpoints, config, ppo, training
from tests.conftest import with_xla_flag


@pytest.fixture(scope="module")
def algo():
    """The blind smoke PPO: 4 updates in 2 chunks of 2, a checkpoint after each chunk."""
    a_cfg = config.resolve("blind", "pointnav", "smoke")
    e_cfg = envs.resolve("pointnav", "smoke", width=8, height=8, depth=False)
    return ppo.PPO(e_cfg, a_cfg, ppo.resolve("smoke", "pointnav"))


def leaves(state):
    return [np.asarray(x) for x in jax.tree.leaves(state)]


def run(algo, run_dir=None, **kw):
    return training.run(algo, {}, seed=1, run_dir=run_dir, fingerprint="fp", log=lambda *_: None, **kw)


def test_same_seed_same_result_and_resume_equals_uninterrupted(algo, tmp_path):
    whole = run(algo, tmp_path / "whole")
    again = run(algo)
    for a, b in zip(leaves(whole.state), leaves(again.state)):
        np.testing.assert_array_equal(a, b)
    assert [p.name for p in checkpoints.complete(tmp_path / "whole")] == ["00000002", "00000004"]

    killed = run(algo, tmp_path / "cut", stop_after=1)  # as if killed after the first chunk
    assert int(killed.state.update) == 2
    resumed = run(algo, tmp_path / "cut", resume=True)
    assert resumed.resumed_from == 2
    for a, b in zip(leaves(whole.state), leaves(resumed.state)):
        np.testing.assert_array_equal(a, b)
    strip = lambda curve: [{k: v for k, v in r.items() if k != "wall_s"} for r in curve]
    assert strip(resumed.curve) == strip(whole.curve)


def test_grid_run_equals_single_runs_and_resumes(algo, tmp_path):
    """Grid mode: each point of a vmapped run is its own single run (same seed; equal up to
    the float reassociation of batched kernels), curves per point, and a killed grid run
    resumes to the uninterrupted result (bitwise)."""
    single = run(algo)
    grid = dict(leak=np.array([0.5, 0.9]), threshold=np.array([1.0, 1.0]))
    whole = run(algo, **grid)
    assert len(whole.curve) == 2 and all(len(c) == len(single.curve) for c in whole.curve)
    for g in range(2):
        point = jax.tree.map(lambda x: np.asarray(x)[g], whole.state)
        assert point.leak == np.float32(grid["leak"][g])
        point = point.replace(leak=single.state.leak, threshold=single.state.threshold)
        for a, b in zip(leaves(single.state), leaves(point)):
            if np.issubdtype(a.dtype, np.floating):
                np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)
            else:  # keys, counters, env state indices, flags: exactly
                np.testing.assert_array_equal(a, b)
    run(algo, tmp_path, stop_after=1, **grid)
    resumed = run(algo, tmp_path, resume=True, **grid)
    assert resumed.resumed_from == 2
    for a, b in zip(leaves(whole.state), leaves(resumed.state)):
        np.testing.assert_array_equal(a, b)


def test_a_diverged_grid_point_is_recorded_and_the_others_go_on(algo, monkeypatch):
    """Point 1's loss turns NaN in the second chunk: it is kept at its state after the first
    chunk, its curve ends there, point 0 trains to the end as if alone; all NaN raises."""
    import jax.numpy as jnp
    real = algo.grid_chunk
    calls = []

    def poisoned(bad_points):
        def chunk(state, pool, frozen, n):
            new, logs = real(state, pool, frozen, n)
            calls.append(jax.tree.map(np.asarray, state))
            if len(calls) == 2:
                logs = {**logs, "loss": logs["loss"].at[jnp.asarray(bad_points)].set(jnp.nan)}
            return new, logs
        return chunk

    grid = dict(leak=np.array([0.5, 0.9]), threshold=np.array([1.0, 1.0]))
    monkeypatch.setattr(algo, "grid_chunk", poisoned([1]))
    res = run(algo, **grid)
    assert res.diverged == [None, 3]  # the second chunk holds updates 3-4
    assert len(res.curve[0]) == 4 and len(res.curve[1]) == 2
    before = jax.tree.map(lambda x: x[1], calls[1])  # point 1 going into the poisoned chunk
    for a, b in zip(leaves(before), leaves(jax.tree.map(lambda x: np.asarray(x)[1], res.state))):
        np.testing.assert_array_equal(a, b)
    clean = run(algo.__class__(algo.env_cfg, algo.agent_cfg, algo.cfg), **grid)
    for a, b in zip(leaves(jax.tree.map(lambda x: np.asarray(x)[0], clean.state)),
                    leaves(jax.tree.map(lambda x: np.asarray(x)[0], res.state))):
        np.testing.assert_array_equal(a, b)
    calls.clear()
    monkeypatch.setattr(algo, "grid_chunk", poisoned([0, 1]))
    with pytest.raises(training.TrainingDiverged, match="diverged at update 3-4"):
        run(algo, **grid)


def test_truncated_and_foreign_checkpoints_are_refused(algo, tmp_path):
    run(algo, tmp_path)
    last = checkpoints.latest(tmp_path)
    with pytest.raises(checkpoints.CheckpointError, match="another configuration"):
        training.run(algo, {}, seed=1, run_dir=tmp_path, resume=True, fingerprint="other",
                     log=lambda *_: None)
    for f in (last / "state").rglob("*"):
        if f.is_file() and f.stat().st_size > 100:
            f.write_bytes(f.read_bytes()[:20])  # truncate the array data
    with pytest.raises(checkpoints.CheckpointError, match="unreadable"):
        run(algo, tmp_path, resume=True)
    (last / "meta.json").unlink()
    with pytest.raises(checkpoints.CheckpointError, match="incomplete"):
        checkpoints.load(last, None, "fp")


def test_nan_stops_the_run_and_keeps_the_last_good_checkpoint(algo, tmp_path, monkeypatch):
    real = algo.chunk
    calls = []

    def poisoned(state, pool, frozen, n):
        state, logs = real(state, pool, frozen, n)
        calls.append(n)
        if len(calls) == 2:
            logs = {**logs, "loss": logs["loss"] * np.nan}
        return state, logs

    monkeypatch.setattr(algo, "chunk", poisoned)
    with pytest.raises(training.TrainingDiverged, match="update 3-4"):
        run(algo, tmp_path)
    assert [p.name for p in checkpoints.complete(tmp_path)] == ["00000002"]


SHARDED = textwrap.dedent("""
    import jax, numpy as np, envs
    from spikenav_jax import config, ppo, training
    assert len(jax.devices()) == 2
    a = config.resolve("blind", "pointnav", "smoke")
    e = envs.resolve("pointnav", "smoke", width=8, height=8, depth=False)
    algo = ppo.PPO(e, a, ppo.resolve("smoke", "pointnav"))
    one = training.run(algo, {}, seed=2, log=lambda *_: None, devices=jax.devices()[:1])
    two = training.run(algo, {}, seed=2, log=lambda *_: None, devices=jax.devices())
    shards = {len(x.sharding.device_set) for x in jax.tree.leaves(two.state.env_state)}
    assert shards == {2}, shards
    for x, y in zip(jax.tree.leaves(one.state.params), jax.tree.leaves(two.state.params)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=2e-4, atol=2e-6)
    grid = training.run(algo, {}, seed=2, log=lambda *_: None, leak=np.array([0.5, 0.9]),
                        threshold=np.array([1.0, 1.0]), devices=jax.devices())
    assert {len(x.sharding.device_set) for x in jax.tree.leaves(grid.state.params)} == {2}  # a point a device
    for x, y in zip(jax.tree.leaves(one.state.params), jax.tree.leaves(grid.state.params)):
        for g in range(2):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y)[g], rtol=2e-4, atol=2e-6)
    print("ok")
""")


def test_sharded_over_two_devices_equals_one_device():
    """The agent batch split over 2 devices, and a 2-point grid split a point a device,
    give one device's result (to float tolerance)."""
    env = with_xla_flag("--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, "-c", SHARDED], capture_output=True, text=True, cwd=root,
                       env=env, timeout=600)
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stderr[-3000:]
