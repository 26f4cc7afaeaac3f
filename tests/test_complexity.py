"""Layer inventory and operation counts against hand-computed MACs."""
import jax
import jax.numpy as jnp
import pytest

from spikenav_jax import agents, complexity, config


@pytest.fixture(scope="module")
def smoke_rows():
    out = {}
    for model in ("annnav", "spikingnav"):
        cfg = config.resolve(model, "objectnav", "smoke")
        variables = agents.init_params(cfg, jax.random.PRNGKey(0), 2)
        rgb = jax.random.randint(jax.random.PRNGKey(1), (2, 28, 28, 3), 0, 256).astype(jnp.uint8)
        out[model] = (cfg, complexity.inventory(cfg, variables, rgb, jnp.array([1, 4])))
    return out


def by_name(rows, name):
    return next(r for r in rows if r["layer"] == name)


def test_dense_macs_by_hand(smoke_rows):
    cfg, rows = smoke_rows["annnav"]
    # stem: 3x3 stride 2, 3 -> 8 channels, 28x28 -> 14x14
    assert by_name(rows, "encoder/backbone/stem/conv")["dense_macs"] == 14 * 14 * 8 * 3 * 3 * 3
    # compressor 1x1: 16 -> 16 channels on 7x7
    assert by_name(rows, "encoder/compress_0")["dense_macs"] == 7 * 7 * 16 * 16
    # the spiking twin runs its blocks T = 2 times, its stem once
    cfg_s, rows_s = smoke_rows["spikingnav"]
    assert by_name(rows_s, "encoder/backbone/stem/conv")["dense_macs"] == 14 * 14 * 8 * 27
    ann_b = by_name(rows, "encoder/backbone/layer1_0/conv1")["dense_macs"]
    assert by_name(rows_s, "encoder/backbone/layer1_0/conv1")["dense_macs"] == cfg_s.time_steps * ann_b
    # the SPN's two products
    assert by_name(rows_s, "core/w_r")["dense_macs"] == cfg_s.d_in * cfg_s.hidden
    assert by_name(rows_s, "core/w_h")["dense_macs"] == cfg_s.hidden ** 2


def test_spiking_layers_count_accumulates_at_their_rate(smoke_rows):
    cfg, rows = smoke_rows["spikingnav"]
    binary = [r for r in rows if r["binary"]]
    assert binary and all(r["layer"].startswith("encoder/") for r in binary)
    assert not by_name(rows, "encoder/backbone/stem/conv")["binary"]  # the image is real-valued
    s = complexity.summary(rows)
    assert s["effective_acs"] == pytest.approx(sum(r["dense_macs"] * r["nonzero"] for r in binary))
    assert s["effective_macs"] == pytest.approx(sum(r["dense_macs"] for r in rows if not r["binary"]))
    assert s["energy_uj"] == pytest.approx((4.6 * s["effective_macs"] + 0.9 * s["effective_acs"]) * 1e-6)
    ann = complexity.summary(smoke_rows["annnav"][1])
    assert ann["effective_acs"] == 0 and ann["effective_macs"] == ann["dense_macs"]


def test_xla_agrees_with_the_inventory(smoke_rows):
    cfg, rows = smoke_rows["annnav"]
    variables = agents.init_params(cfg, jax.random.PRNGKey(0), 2)
    rgb = jnp.zeros((2, 28, 28, 3), jnp.uint8)
    flops = complexity.xla_flops(cfg, variables, rgb, jnp.array([1, 4]))
    dense = complexity.summary(rows)["dense_flops"]
    assert 0.8 * dense < flops < 1.5 * dense  # XLA adds elementwise work
