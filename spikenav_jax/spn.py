"""The Spiking Policy Network: a leaky integrate-and-fire recurrent core.

    c_sens = W_r r_t,   c_mem = W_h u_{t-1}
    v_t = leak * u_{t-1} + c_sens + c_mem
    s_t = H(v_t - threshold)
    u_t = max(v_t, -floor * threshold) * (1 - s_t)          h_t = u_t

The actor (softmax over actions) and critic read h_t = u_t (`agents.Heads`).

The paper's equations reset the membrane only from above (u_t < threshold always), so
with ||leak I + W_h|| > 1 a potential driven negative can grow step after step along an
episode and reach the critic through h = u: PPO from scratch at the cpu preset drove
the value loss to 1e34 that way. `floor` (`AgentConfig.membrane_floor`, in units of the
threshold; None: the equations as written) bounds it below, so h_t lies in
[-floor * threshold, threshold). The bound is 1-Lipschitz and spikes are judged on v_t,
so Proposition 1's budget (`robustness.py`) holds unchanged.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from spikenav_jax import neurons


def spn_cell(
    w_r: jax.Array,
    w_h: jax.Array,
    r_t: jax.Array,
    u_prev: jax.Array,
    leak,
    threshold,
    kind: str = "atan",
    alpha: float = 2.0,
    floor: float | None = None,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """One SPN step. w_r (D_in, N), w_h (N, N), r_t (..., D_in), u_prev (..., N); `floor`
    in units of the threshold (None: unbounded below).

    Returns (v_t, s_t, u_t), each (..., N): the pre-reset membrane potential, the spikes
    and the post-reset state (the policy state h_t)."""
    current = r_t @ w_r + u_prev @ w_h
    bound = None if floor is None else -floor * threshold
    return neurons.lif_step(u_prev, current, leak, threshold, kind, alpha, bound)


class SPN(nn.Module):
    """The SPN as a recurrent cell: carry u (..., hidden), input r (..., D_in).

    Over a whole sequence the input current W_r r_t does not depend on the state: `sense`
    computes it for every step at once (one large product instead of one small one a
    step, and so in the gradient), and the cell then takes it with `sensed=True`."""

    hidden: int = 512
    surrogate: str = "atan"
    alpha: float = 2.0
    floor: float | None = 1.0  # the membrane's lower bound, in thresholds (None: none)

    @nn.compact
    def __call__(self, u_prev: jax.Array, r_t: jax.Array, leak, threshold, sensed: bool = False):
        """One step; with `sensed`, r_t is already the input current W_r r_t (`sense`)."""
        if sensed:  # the params exist: only an initialised cell is given currents
            w_h = self.param("w_h", nn.initializers.orthogonal(scale=0.5), (self.hidden, self.hidden))
            bound = None if self.floor is None else -self.floor * threshold
            v, s, u = neurons.lif_step(u_prev, r_t + u_prev @ w_h, leak, threshold, self.surrogate, self.alpha, bound)
        else:  # w_r first: the order the params are drawn in
            w_r = self.param("w_r", nn.initializers.lecun_normal(), (r_t.shape[-1], self.hidden))
            w_h = self.param("w_h", nn.initializers.orthogonal(scale=0.5), (self.hidden, self.hidden))
            v, s, u = spn_cell(w_r, w_h, r_t, u_prev, leak, threshold, self.surrogate, self.alpha, self.floor)
        self.sow("intermediates", "spike_rate", s.mean(-1))  # (...,): read by PPO's logs
        # the largest |u|: what ran away before the floor (and still can without one)
        self.sow("intermediates", "membrane_max", jnp.abs(u).max(-1))
        return u, (v, s, u)

    def sense(self, r: jax.Array) -> jax.Array:
        """The input current W_r r of every step: r (..., D_in) -> (..., hidden)."""
        return r @ self.get_variable("params", "w_r")
