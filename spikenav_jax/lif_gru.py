"""LIF+GRU: a GRU whose update and reset gates are LIF neurons (the paper's weaker
spiking baseline, after Spiking-GRU formulations).

    z = LIF_z(W_z r + U_z h),  g = LIF_g(W_g r + U_g h)          (binary gates)
    n = tanh(W_n r + g * (U_n h)),   h' = (1 - z) * n + z * h
The gate neurons keep membrane potentials across navigation steps (leak, threshold,
hard reset), so the carry is (h, u_z, u_g).
"""

from __future__ import annotations

import flax.linen as nn
import jax.numpy as jnp

from spikenav_jax import neurons


class LIFGRU(nn.Module):
    hidden: int = 512
    surrogate: str = "atan"
    alpha: float = 2.0

    @nn.compact
    def __call__(self, carry, r_t, leak, threshold):
        h, u_z, u_g = carry
        dense_i = lambda name: nn.Dense(self.hidden, name=name)
        dense_h = lambda name: nn.Dense(
            self.hidden, use_bias=False, name=name, kernel_init=nn.initializers.orthogonal()
        )
        _, z, u_z = neurons.lif_step(
            u_z, dense_i("iz")(r_t) + dense_h("hz")(h), leak, threshold, self.surrogate, self.alpha
        )
        _, g, u_g = neurons.lif_step(
            u_g, dense_i("ig")(r_t) + dense_h("hg")(h), leak, threshold, self.surrogate, self.alpha
        )
        n = jnp.tanh(dense_i("in")(r_t) + g * dense_h("hn")(h))
        h = (1 - z) * n + z * h
        return (h, u_z, u_g), h
