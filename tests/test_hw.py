"""The chip model: hand-counted inventories, exact activity, the cost model's laws, the
calibration on the paper's measurement, its energy per operation and sensitivity (hand-
computed on tiny cores), and the command."""

import dataclasses
import json
import re
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hw import accounting, core, graph, reference, sensitivity
from spikenav_jax import neurons
from tests.conftest import refused


def tiny_net(params, x):
    """conv 3x3 (1 -> 4 channels, SAME) on (B, 6, 6, 1), spike, then dense 144 -> 5."""
    y = jax.lax.conv_general_dilated(x, params["k"], (1, 1), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC"))
    s = neurons.spike(y - 0.5)
    return s.reshape(s.shape[0], -1) @ params["w"]


@pytest.fixture(scope="module")
def tiny():
    rng = np.random.default_rng(0)
    params = {
        "k": jnp.asarray(rng.normal(size=(3, 3, 1, 4)), jnp.float32),
        "w": jnp.asarray(rng.normal(size=(144, 5)), jnp.float32),
    }
    x = (rng.random((2, 6, 6, 1)) < 0.3).astype(np.float32)  # a hand-built spike input
    return params, jnp.asarray(x)


def test_inventory_of_a_tiny_net_matches_hand_counts(tiny):
    params, x = tiny
    layers = graph.inventory(tiny_net, params, x)
    conv, neuron, dense = [l for l in layers if l.kind in ("conv", "neuron", "matmul")]
    assert conv.macs == 2 * 6 * 6 * 4 * 9 and conv.weight_shape == (3, 3, 1, 4)
    conv_only = lambda k, x: jax.lax.conv_general_dilated(
        x, k, (1, 1), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC")
    )
    (c,) = graph.inventory(conv_only, params["k"], x)
    assert 2 * c.valid_macs == graph.xla_flops(conv_only, params["k"], x)  # XLA skips padding taps
    assert c.valid_macs == 2 * 4 * (4 * 3 + 2 * 2) ** 2  # per side: 4 rows see 3 taps, 2 see 2
    assert dense.macs == 2 * 144 * 5 and dense.weight_bytes == 144 * 5 * 4
    assert conv.nonzero == int((np.asarray(x) != 0).sum()) and conv.binary  # exact, spikes
    y = jax.lax.conv_general_dilated(x, params["k"], (1, 1), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC"))
    spikes = int((np.asarray(y) >= 0.5).sum())
    assert neuron.macs == y.size and neuron.outputs_nonzero == spikes
    assert dense.nonzero == spikes and dense.binary
    assert not graph.inventory(tiny_net, params, x * 0.5)[0].binary
    ops = accounting.operations(layers, batch=2)
    assert ops["effective_acs"] == pytest.approx((conv.nonzero * 36 + spikes * 5) / 2)  # nonzero x fan-out
    assert ops["effective_macs"] == 0 and ops["dense_macs"] == (conv.macs + dense.macs) / 2


def test_a_scans_length_multiplies_its_counts():
    w = jnp.ones((3, 4))

    def body(c, x):
        y = x @ w
        return c + y.sum(), y

    def looped(w, xs):
        return jax.lax.scan(body, 0.0, xs)[1]

    xs = jnp.asarray(np.random.default_rng(1).normal(size=(5, 2, 3)), jnp.float32)
    (mm,) = [l for l in graph.inventory(looped, w, xs) if l.kind == "matmul"]
    assert mm.count == 5 and mm.macs == 5 * 2 * 3 * 4 and mm.inputs == 5 * 6


STATIC = (
    "name",
    "kind",
    "in_shape",
    "out_shape",
    "weight_shape",
    "count",
    "macs",
    "valid_macs",
    "inputs",
    "outputs",
    "weight_bytes",
    "in_bytes",
    "out_bytes",
)


def test_a_shapes_only_walk_gives_the_same_static_counts(tiny):
    params, x = tiny
    xs = jnp.stack([x, 1 - x, x])  # three steps of a scan over the tiny net
    looped = lambda p, xs: jax.lax.scan(lambda c, x: (c, tiny_net(p, x)), 0.0, xs)[1]
    for fn, args in ((tiny_net, (params, x)), (looped, (params, xs))):
        full = graph.inventory(fn, *args)
        shapes = jax.tree.map(lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype), args)
        static = graph.inventory(fn, *shapes, values=False)
        assert [[getattr(l, f) for f in STATIC] for l in static] == [[getattr(l, f) for f in STATIC] for l in full]
        assert all(np.isnan(l.nonzero) and not l.binary for l in static)
    assert graph.inventory(looped, params, xs, values=False)[0].count == 3
    c = core.PRESETS["thruster_v2"]
    cycles = lambda layers: core.estimate(layers, c, "dense", 2)["cycles_per_sample"]
    assert cycles(static) == cycles(full)
    with pytest.raises(ValueError, match="values=True"):
        graph.inventory(lambda x: jax.lax.while_loop(lambda v: v.sum() < 10, lambda v: v + 1, x), x, values=False)


def test_dense_flops_agree_with_xla_on_the_smoke_sse():
    from experiments.chip import sse_fn
    from spikenav_jax import agents, config

    cfg = config.resolve("spikingnav", "objectnav", "smoke")
    v = agents.init_params(cfg, jax.random.PRNGKey(0))
    rgb, goal = agents.dummy_inputs(cfg, 2)
    layers = graph.inventory(sse_fn(cfg), v, rgb, goal)
    ours = 2 * sum(l.valid_macs for l in layers if l.kind in ("conv", "matmul"))
    xla = graph.xla_flops(sse_fn(cfg), v, rgb, goal)
    # XLA adds the element-wise arithmetic (BatchNorm, LIF updates) to the products
    assert ours < xla < ours * 1.1


def layer(macs, rate, binary=True, size=1000):
    inputs = size
    return graph.Layer(
        "l",
        "conv",
        (size,),
        (size,),
        count=1,
        macs=macs,
        inputs=inputs,
        nonzero=rate * inputs,
        binary=binary,
        weight_bytes=4 * 9 * 64,
        in_bytes=4 * size,
        out_bytes=4 * size,
    )


def test_cycles_grow_with_size_and_event_cycles_with_spike_rate():
    c = core.PRESETS["thruster_v2"]
    cyc = lambda l, mode: core.estimate([l], c, mode, 1)["cycles_per_sample"]
    assert cyc(layer(2e6, 0.2), "dense") > cyc(layer(1e6, 0.2), "dense")
    assert cyc(layer(1e6, 0.1), "dense") == cyc(layer(1e6, 0.9), "dense")  # dense ignores rates
    rates = [cyc(layer(1e6, r), "event") for r in (0.05, 0.2, 0.5, 0.9)]
    assert all(a < b for a, b in zip(rates, rates[1:]))
    assert cyc(layer(1e6, 0.1), "event") < cyc(layer(1e6, 0.1), "dense")


# 1 V at 1 GHz: a cycle at 100 mA is 100 pJ; 4 lanes at half their peak: a lane-op is 0.5
# cycles; 8 B/cycle streaming at half the compute current: 50 pJ a cycle
TINY = core.CoreConfig(
    frequency_hz=1e9,
    voltage_v=1.0,
    lanes=4,
    efficiency=0.5,
    bandwidth_bytes_per_cycle=8.0,
    layer_overhead_cycles=0.0,
    neuron_ops=4.0,
    event_decode_cycles=2.0,
    bytes_per_value=4.0,
    i_compute_ma=100.0,
    memory_current_ratio=0.5,
)


def test_energy_per_op_of_a_tiny_core_matches_hand_counts():
    e = core.op_energy(TINY)
    assert e["compute_cycle_pj"] == pytest.approx(100.0) and e["memory_cycle_pj"] == pytest.approx(50.0)
    assert e["mac_pj"] == e["accumulate_pj"] == pytest.approx(50.0)  # 100 pJ / (4 lanes x 0.5)
    assert e["decode_per_event_pj"] == pytest.approx(400.0)  # 2 cycles x 4 lanes lane-ops
    assert e["neuron_update_pj"] == pytest.approx(4 * 50.0 + 50.0 * 8 / 8)  # 4 lane-ops + 8 B streamed
    # all-in over a graph: a conv (800 MACs, 100 inputs of which 25 spikes, no weights) and
    # its neurons (100 updates)
    conv = graph.Layer(
        "c", "conv", (100,), (100,), count=1, macs=800, inputs=100, nonzero=25, binary=True, in_bytes=400, out_bytes=400
    )
    neu = graph.Layer("n", "neuron", (100,), (100,), count=1, macs=100, inputs=100, in_bytes=400, out_bytes=400)
    dense = core.workload_op_energy([conv, neu], TINY, "dense", 1)
    assert dense["per_synaptic_op_pj"] == pytest.approx((400 * 100 + 100 * 50) / 800)  # 400 compute, 100 memory cycles
    assert dense["per_neuron_update_pj"] == pytest.approx(e["neuron_update_pj"])
    event = core.workload_op_energy([conv, neu], TINY, "event", 1)
    # 25 x 8 accumulates + 25 x 2 x 4 decode lane-ops = 200 cycles; 25 two-byte addresses in, 400 B out
    assert event["per_spike_synaptic_op_pj"] == pytest.approx((200 * 100 + (50 + 400) / 8 * 50) / 200)
    assert event["per_spike_synaptic_op_pj"] == event["per_synaptic_op_pj"]
    real = dataclasses.replace(conv, binary=False)
    assert np.isnan(core.workload_op_energy([real], TINY, "event", 1)["per_spike_synaptic_op_pj"])
    rows = {(r["chip"], r["quantity"], r["published_pj"]): r for r in reference.compare({"mac": ("synaptic_op", 50.0)})}
    assert rows[("Loihi", "synaptic_op", 23.6)]["ours"]["mac"]["ratio"] == pytest.approx(50.0 / 23.6)
    assert rows[("TrueNorth", "synaptic_op", 26.0)]["ours"]["mac"]["ratio"] == pytest.approx(50.0 / 26.0)
    assert rows[("Loihi", "synaptic_update", 120.0)]["ours"] == {}  # no learning in the model
    for f in reference.FIGURES:  # each figure says where it is from, what it counts and how it was checked
        assert re.search(r"\b(19|20)\d\d\b", f.source) and f.definition and f.verified and f.process


def test_sensitivity_moves_by_the_hand_computed_factor():
    c = dataclasses.replace(TINY, event_decode_cycles=0.0)
    # compute-bound: 200 spikes x 1000 fan-out = 2e5 lane-ops, 1e5 cycles; 838 memory cycles
    work = [[layer(1e6, 0.2)]]
    compute, memory = 2e5 / (4 * 0.5), (4 * 9 * 64 + 200 * 2 + 4000) / 8
    varied = (
        sensitivity.Assumption("lanes", 2, 8, ""),
        sensitivity.Assumption("bandwidth_bytes_per_cycle", 4, 16, ""),
        sensitivity.Assumption("event_decode_cycles", 0, 2, ""),
    )
    held = {r["assumption"]: r for r in sensitivity.table(c, work, 1, varied)}
    assert held["lanes"]["nominal_cycles"] == pytest.approx(compute)
    assert held["lanes"]["high_cycles_ratio"] == pytest.approx(0.5)  # twice the lanes, half the cycles
    assert held["lanes"]["low_cycles_ratio"] == pytest.approx(2.0)
    e_c, e_m = compute * 100.0, memory * 50.0  # pJ: compute and streaming energy
    assert held["lanes"]["high_energy_ratio"] == pytest.approx((e_c / 2 + e_m) / (e_c + e_m))
    assert held["bandwidth_bytes_per_cycle"]["high_cycles_ratio"] == pytest.approx(1.0)  # not memory-bound
    assert held["bandwidth_bytes_per_cycle"]["high_energy_ratio"] == pytest.approx((e_c + e_m / 2) / (e_c + e_m))
    assert held["event_decode_cycles"]["high_cycles_ratio"] == pytest.approx((compute + 200 * 2 / 0.5) / compute)
    # refitted to a compute-bound measurement, lanes x efficiency is what the fit pins: the
    # prediction of compute-bound work without decode no longer moves; one lane cannot reach it
    target = {"cycles_per_sample": 5e5, "current_ma": 100.0}  # 1e6 MACs at 4 lanes x 0.5
    cal = ([layer(1e6, 0.2)], 1, target)
    fit = core.calibrate(cal[0], c, 1, target)
    assert fit.efficiency == pytest.approx(0.5)
    (refit,) = sensitivity.table(fit, work, 1, (sensitivity.Assumption("lanes", 1, 8, ""),), calibration=cal)
    assert refit["high_cycles_ratio"] == pytest.approx(1.0) and refit["high_energy_ratio"] == pytest.approx(1.0)
    assert refit["high_fit"]["efficiency"] == pytest.approx(0.25)
    assert refit["low_cycles"] is None and "no efficiency" in refit["low_note"]


def test_calibration_reproduces_the_paper_cycles_and_current():
    from experiments.chip import calibrated_core

    fitted, info = calibrated_core(log=lambda *_: None)
    p = core.PAPER
    got = info["paper_preset_dense"]
    assert abs(got["cycles_per_sample"] - p["cycles_per_sample"]) < p["cycles_std"]
    assert abs(got["current_ma"] - p["current_ma"]) < p["current_std_ma"]
    # the energy (cycles / f x V x I of these two) then matches by construction: not tested
    assert "implied by construction" in info["energy"]
    assert 0 < fitted.efficiency <= 1
    changed = {
        f.name
        for f in dataclasses.fields(core.CoreConfig)
        if getattr(fitted, f.name) != getattr(core.PRESETS["thruster_v2"], f.name)
    }
    assert changed == {"efficiency", "i_compute_ma"}  # the only fitted constants


def test_chip_command_writes_its_table(tmp_path, monkeypatch, capsys):
    root = Path(__file__).resolve().parents[1]
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "experiments.chip",
            "--preset",
            "smoke",
            "--batch",
            "8",
            "--repeats",
            "2",
            "--out",
            str(tmp_path),
            "--json",
        ],
        capture_output=True,
        text=True,
        cwd=root,
        timeout=900,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert set(res["chip"]) == {"dense", "event"} and res["chip"]["dense"]["cycles_std"] == 0.0
    assert res["chip"]["event"]["cycles_per_sample"] < res["chip"]["dense"]["cycles_per_sample"]
    assert (tmp_path / "layers.png").exists() and (tmp_path / "layers.csv").read_text().startswith("layer,")
    assert set(res["variants"]) == {"spikingnav", "annnav", "sse_only", "spn_only", "lif_gru"}
    fitted = core.CoreConfig(**res["core"])
    e = res["energy_per_op"]
    assert e["marginal_pj"] == pytest.approx(core.op_energy(fitted))
    rows = {(r["chip"], r["quantity"]): r for r in e["comparison"]}
    assert {
        ("Loihi", "synaptic_op"),
        ("TrueNorth", "synaptic_op"),
        ("SpiNNaker 2 (28 nm prototype)", "synaptic_op"),
        ("Loihi", "neuron_update"),
    } <= set(rows)
    loihi = rows[("Loihi", "synaptic_op")]["ours"]
    assert loihi["event_accumulate"]["ratio"] == pytest.approx(e["marginal_pj"]["accumulate_pj"] / 23.6)
    spike_op = e["workload_pj"]["event"]["per_spike_synaptic_op_pj"]
    assert loihi["event_all_in_per_spike_op"]["pj"] == pytest.approx(spike_op)
    refit = {r["assumption"]: r for r in res["sensitivity"]["refit"]}
    assert set(refit) == {a.field for a in sensitivity.ASSUMPTIONS}
    assert refit["lanes"]["nominal_cycles"] == pytest.approx(res["chip"]["event"]["cycles_per_sample"])
    assert refit["sram_kib"]["low_cycles_ratio"] == refit["sram_kib"]["high_energy_ratio"] == 1.0  # control row
    assert refit["event_decode_cycles"]["low_cycles_ratio"] < 1 < refit["event_decode_cycles"]["high_cycles_ratio"]
    # kept (experiments.keep) and tabulated (experiments.report): the dense and event rows as results.json has them
    from experiments import chip, report

    keep = [sys.executable, "-m", "experiments.keep", str(tmp_path), "--root", str(tmp_path / "kept")]
    assert subprocess.run(keep, capture_output=True, cwd=root, timeout=300).returncode == 0
    text = report.generate(tmp_path / "kept").split("## The chip model on kept weights", 1)[1]
    line = next(line for line in text.splitlines() if line.startswith("| cycles per sample |"))
    dense, event = res["chip"]["dense"]["cycles_per_sample"], res["chip"]["event"]["cycles_per_sample"]
    (d_scale, d_unit), (e_scale, e_unit) = (chip.units(c, "cycles_per_sample") for c in (dense, event))
    spread = res["chip"]["event"]["cycles_std"] / e_scale
    assert line.endswith(f"| {dense / d_scale:.4g} +- 0 {d_unit} | {event / e_scale:.4g} +- {spread:.2g} {e_unit} |"), (
        line
    )  # dense mode does not depend on the inputs: no spread over the repeats
    assert "| spikingnav |" in text and "(`smoke`, initial weights)" in text

    code, lines = refused(chip.main, ["--preset", "smoke", "--batch", "0", "--out", "x"], tmp_path, monkeypatch, capsys)
    assert code == 2 and len(lines) == 1 and not (tmp_path / "x").exists()
    code, lines = refused(
        chip.main,
        ["--preset", "smoke", "--checkpoint", str(tmp_path / "nothing"), "--out", "y"],
        tmp_path,
        monkeypatch,
        capsys,
    )
    assert code == 2 and len(lines) == 1 and not (tmp_path / "y").exists()
    assert "--checkpoint" in lines[0] and "not a finished run" in lines[0]


def test_an_episodes_chip_cost_is_a_decisions_times_its_steps(tmp_path):
    """Per episode: each mode's per-sample cycles and energy times the mean steps of the
    run's clean test episodes (val's where it has no test section), seconds at the core's
    clock; worked by hand on four episodes of 10 to 40 steps."""
    from experiments import chip

    val = {"episode_id": [0, 1], "runs": {"clean": {"episode_length": [5, 5]}}}
    test = {"episode_id": [2, 3, 4, 5], "runs": {"clean": {"episode_length": [10, 20, 30, 40]}}}
    (tmp_path / "episodes.json").write_text(json.dumps({**val, "test": test}))
    table = {
        "dense": {"cycles_per_sample": 2e6, "frequency_hz": 5e8, "energy_j": 0.004},
        "event": {"cycles_per_sample": 5e5, "frequency_hz": 5e8, "energy_j": 0.001},
    }
    e = chip.per_episode(table, tmp_path, 2000, 0.95)
    assert (e["split"], e["episodes"], e["steps"]) == ("test", 4, 25.0)
    assert e["dense"] == pytest.approx({"cycles": 5e7, "seconds": 0.1, "energy_j": 0.1})
    assert e["event"] == pytest.approx({"cycles": 1.25e7, "seconds": 0.025, "energy_j": 0.025})
    lo, hi = e["steps_ci"]
    assert 10 <= lo < 25 < hi <= 40
    (tmp_path / "episodes.json").write_text(json.dumps(val))  # a run kept before the test split
    e = chip.per_episode(table, tmp_path, 2000, 0.95)
    assert (e["split"], e["steps"]) == ("val", 5.0) and e["dense"]["energy_j"] == pytest.approx(0.02)
