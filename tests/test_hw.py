"""The chip model: hand-counted inventories, exact activity, the cost model's laws, the
calibration on the paper's measurement, and the command."""
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tests.conftest import refused

from hw import accounting, core, graph
from spikenav_jax import neurons


def tiny_net(params, x):
    """conv 3x3 (1 -> 4 channels, SAME) on (B, 6, 6, 1), spike, then dense 144 -> 5."""
    y = jax.lax.conv_general_dilated(x, params["k"], (1, 1), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC"))
    s = neurons.spike(y - 0.5)
    return s.reshape(s.shape[0], -1) @ params["w"]


@pytest.fixture(scope="module")
def tiny():
    rng = np.random.default_rng(0)
    params = {"k": jnp.asarray(rng.normal(size=(3, 3, 1, 4)), jnp.float32),
              "w": jnp.asarray(rng.normal(size=(144, 5)), jnp.float32)}
    x = (rng.random((2, 6, 6, 1)) < 0.3).astype(np.float32)  # a hand-built spike input
    return params, jnp.asarray(x)


def test_inventory_of_a_tiny_net_matches_hand_counts(tiny):
    params, x = tiny
    layers = graph.inventory(tiny_net, params, x)
    conv, neuron, dense = [l for l in layers if l.kind in ("conv", "neuron", "matmul")]
    assert conv.macs == 2 * 6 * 6 * 4 * 9 and conv.weight_shape == (3, 3, 1, 4)
    conv_only = lambda k, x: jax.lax.conv_general_dilated(x, k, (1, 1), "SAME",
                                                          dimension_numbers=("NHWC", "HWIO", "NHWC"))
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


STATIC = ("name", "kind", "in_shape", "out_shape", "weight_shape", "count", "macs", "valid_macs", "inputs",
          "outputs", "weight_bytes", "in_bytes", "out_bytes")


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
    assert core.estimate(static, c, "dense", 2)["cycles_per_sample"] == core.estimate(full, c, "dense", 2)["cycles_per_sample"]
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
    return graph.Layer("l", "conv", (size,), (size,), count=1, macs=macs, inputs=inputs, nonzero=rate * inputs,
                       binary=binary, weight_bytes=4 * 9 * 64, in_bytes=4 * size, out_bytes=4 * size)


def test_cycles_grow_with_size_and_event_cycles_with_spike_rate():
    c = core.PRESETS["thruster_v2"]
    cyc = lambda l, mode: core.estimate([l], c, mode, 1)["cycles_per_sample"]
    assert cyc(layer(2e6, 0.2), "dense") > cyc(layer(1e6, 0.2), "dense")
    assert cyc(layer(1e6, 0.1), "dense") == cyc(layer(1e6, 0.9), "dense")  # dense ignores rates
    rates = [cyc(layer(1e6, r), "event") for r in (0.05, 0.2, 0.5, 0.9)]
    assert all(a < b for a, b in zip(rates, rates[1:]))
    assert cyc(layer(1e6, 0.1), "event") < cyc(layer(1e6, 0.1), "dense")


def test_energy_is_cycles_over_f_times_v_times_i():
    c = dataclasses.replace(core.PRESETS["thruster_v2"], i_compute_ma=200.0)
    e = core.estimate([layer(3e6, 0.3), layer(1e5, 0.5, binary=False)], c, "dense", 1)
    assert e["energy_j"] == pytest.approx(e["cycles_per_sample"] / c.frequency_hz * c.voltage_v * e["current_ma"] / 1e3)
    assert sum(r["energy_j"] for r in e["layers"]) == pytest.approx(e["energy_j"])


def test_calibration_reproduces_the_paper_and_energy_is_a_check():
    from experiments.chip import calibrated_core
    fitted, info = calibrated_core(log=lambda *_: None)
    p = core.PAPER
    got = info["paper_preset_dense"]
    assert abs(got["cycles_per_sample"] - p["cycles_per_sample"]) < p["cycles_std"]
    assert abs(got["current_ma"] - p["current_ma"]) < p["current_std_ma"]
    assert abs(got["energy_j"] - p["energy_j"]) < p["energy_std_j"]  # not fitted: a consequence
    assert 0 < fitted.efficiency <= 1
    changed = {f.name for f in dataclasses.fields(core.CoreConfig)
               if getattr(fitted, f.name) != getattr(core.PRESETS["thruster_v2"], f.name)}
    assert changed == {"efficiency", "i_compute_ma"}  # the only fitted constants


def test_chip_command_writes_its_table(tmp_path, monkeypatch, capsys):
    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, "-m", "experiments.chip", "--preset", "smoke", "--batch", "8",
                        "--repeats", "2", "--out", str(tmp_path), "--json"], capture_output=True, text=True,
                       cwd=root, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert set(res["chip"]) == {"dense", "event"} and res["chip"]["dense"]["cycles_std"] == 0.0
    assert res["chip"]["event"]["cycles_per_sample"] < res["chip"]["dense"]["cycles_per_sample"]
    assert (tmp_path / "layers.png").exists() and (tmp_path / "layers.csv").read_text().startswith("layer,")
    assert set(res["variants"]) == {"spikingnav", "annnav", "sse_only", "spn_only", "lif_gru"}
    from experiments import chip
    code, lines = refused(chip.main, ["--preset", "smoke", "--batch", "0", "--out", "x"], tmp_path, monkeypatch, capsys)
    assert code == 2 and len(lines) == 1 and not (tmp_path / "x").exists()
    code, lines = refused(chip.main, ["--preset", "smoke", "--checkpoint", str(tmp_path / "nothing"), "--out", "y"],
                          tmp_path, monkeypatch, capsys)
    assert code == 2 and "no complete checkpoint" in lines[0] and not (tmp_path / "y").exists()
