"""Proposition 1 on random small SPNs: wherever the bound certifies preservation, the
spikes are preserved and the logit change stays within ||W_pi|| B."""

import jax
import jax.numpy as jnp
import numpy as np

from spikenav_jax.evaluation import robustness


def test_state_norm_is_the_induced_norm_for_row_vectors():
    rng = np.random.default_rng(0)
    w_h = rng.normal(size=(6, 6))
    m = 0.4 * np.eye(6) + w_h
    norm = float(robustness.state_norm(jnp.asarray(w_h), 0.4))
    xs = rng.normal(size=(2000, 6))
    gains = np.abs(xs @ m).max(1) / np.abs(xs).max(1)  # ||x M||_inf / ||x||_inf
    assert gains.max() <= norm + 1e-9
    x = np.sign(m[:, np.abs(m).sum(0).argmax()])  # the maximising direction
    np.testing.assert_allclose(np.abs(x @ m).max(), norm, rtol=1e-6)


def test_proposition_1_holds_on_random_small_spns():
    rng = np.random.default_rng(1)
    certified_steps = flipped_uncertified = 0
    run = jax.jit(robustness.paired_run)
    for _ in range(60):
        n, d, a, length = 8, 5, 4, 12
        w_r = jnp.asarray(rng.normal(0, 0.6, (d, n)), jnp.float32)
        w_h = jnp.asarray(rng.normal(0, 0.15, (n, n)), jnp.float32)
        w_pi = jnp.asarray(rng.normal(0, 1.0, (n, a)), jnp.float32)
        r = rng.normal(0, 1, (length, d))
        scale = 10.0 ** rng.uniform(-4, 0)  # from negligible to spike-flipping perturbations
        r_hat = r + rng.normal(0, scale, r.shape)
        out = {
            k: np.asarray(v)
            for k, v in run(
                w_r, w_h, w_pi, jnp.asarray(r, jnp.float32), jnp.asarray(r_hat, jnp.float32), 0.6, 0.8
            ).items()
        }
        cert = out["certified"]
        # certified up to t => preserved at every step up to t, and the logit bound holds
        upto = np.cumprod(out["preserved"]).astype(bool)
        assert np.all(upto[cert])
        assert np.all(out["logit_change"][cert] <= out["logit_bound"][cert] * (1 + 1e-5) + 1e-6)
        certified_steps += cert.sum()
        flipped_uncertified += (~out["preserved"] & ~cert).sum()
    assert certified_steps > 50 and flipped_uncertified > 10  # both sides occur: the check has teeth


def test_budget_follows_its_recursion():
    w_r = jnp.eye(3, 4) * 2.0
    w_h = jnp.zeros((4, 4))
    r = jnp.zeros((3, 3))
    r_hat = r.at[0, 1].set(0.1).at[2, 0].set(-0.05)
    out = robustness.paired_run(w_r, w_h, jnp.ones((4, 2)), r, r_hat, 0.5, 1.0)
    # ||M|| = 0.5, ||d|| = 0.2, 0, 0.1: B = 0.2, 0.1, 0.05 + 0.1
    np.testing.assert_allclose(np.asarray(out["budget"]), [0.2, 0.1, 0.15], rtol=1e-6)
    # its two terms: the new input's ||d|| and 0.5 x the budget before
    np.testing.assert_allclose(np.asarray(out["input_term"]), [0.2, 0.0, 0.1], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(out["recurrent_term"]), [0.0, 0.1, 0.05], rtol=1e-6)
    # the SSE's output change, which ||W_r|| = 2 scales into the input term
    np.testing.assert_allclose(np.asarray(out["input_change"]), [0.1, 0.0, 0.05], rtol=1e-6)
    assert float(robustness.operator_norm(w_r)) == 2.0
