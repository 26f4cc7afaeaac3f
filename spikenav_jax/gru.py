"""The ANN cores' GRU: flax's `GRUCell`, whose input projections can be computed for a whole sequence at once.

    r_t = sigmoid(W_ir x_t + b_ir + W_hr h_{t-1})
    z_t = sigmoid(W_iz x_t + b_iz + W_hz h_{t-1})
    n_t = tanh(W_in x_t + b_in + r_t * (W_hn h_{t-1} + b_hn))
    h_t = (1 - z_t) * n_t + z_t * h_{t-1}

The three input terms do not depend on the state: `sense` computes them for every step
of a sequence (one large product each instead of one small one a step, and so in the
gradient), and the cell then takes them with `sensed=True`. The params are flax's,
names and initialisers alike (runs trained with `nn.GRUCell` load as they are).
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

GATES = ("ir", "iz", "in")  # the input projections, stacked in this order by `sense`


class GRU(nn.Module):
    """carry h (..., features); params as `nn.GRUCell(features)`'s, drawn in its order."""

    features: int

    @nn.compact
    def __call__(self, carry, inputs, sensed: bool = False):
        """One step: inputs x (..., D), or with `sensed` the stacked input terms
        (..., 3, features) that `sense` gives (the cell is initialised by then).
        Returns (h_t, h_t)."""
        h = carry
        dense_i = lambda name: nn.Dense(self.features, name=name)  # lecun_normal, zero bias: flax's
        dense_h = lambda name, bias: nn.Dense(
            self.features, use_bias=bias, kernel_init=nn.initializers.orthogonal(), name=name
        )
        if sensed:
            i_r, i_z, i_n = (inputs[..., k, :] for k in range(3))
        else:
            i_r, i_z, i_n = (dense_i(g) for g in GATES)
        # flax's order (ir, hr, iz, hz, in, hn): the same draws from the same key
        r = nn.sigmoid((i_r if sensed else i_r(inputs)) + dense_h("hr", False)(h))
        z = nn.sigmoid((i_z if sensed else i_z(inputs)) + dense_h("hz", False)(h))
        n = jnp.tanh((i_n if sensed else i_n(inputs)) + r * dense_h("hn", True)(h))
        new_h = (1.0 - z) * n + z * h
        return new_h, new_h

    def sense(self, x: jax.Array) -> jax.Array:
        """The input terms of every step: x (..., D) -> (..., 3, features), in `GATES` order."""
        ps = [self.get_variable("params", g) for g in GATES]
        return jnp.stack([x @ p["kernel"] + p["bias"] for p in ps], -2)
