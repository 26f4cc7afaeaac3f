"""Leaky integrate-and-fire neurons with surrogate gradients.

One step (the paper's Eq. 1-3):  v = leak * u_prev + current;  s = H(v - threshold);
u = v * (1 - s)  (hard reset through the spike gate). Multi-step runs are `lax.scan`s.
`leak` and `threshold` may be traced arrays (training can be vmapped over them).

Surrogate gradients (the forward pass is always the exact Heaviside step). With
x = v - threshold and the sharpness `alpha`, dH/dx is replaced by:
- "atan" (default, alpha = 2): alpha / 2 / (1 + (pi / 2 * alpha * x)^2), the derivative of
  arctan(pi / 2 * alpha * x) / pi + 1 / 2. This is SpikingJelly's ATan convention: its
  peak is alpha / 2 = 1 at x = 0 (other libraries scale alpha differently: with
  1 / (1 + (alpha x)^2) the same name has a peak of 1 and a width twice as narrow).
- "sigmoid" (alpha = 4): alpha * sig(alpha x) * (1 - sig(alpha x)).
- "rectangular" (alpha = 1): 1 / alpha where |x| < alpha / 2, else 0.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp

SURROGATES = ("atan", "sigmoid", "rectangular")
DEFAULT_ALPHA = {"atan": 2.0, "sigmoid": 4.0, "rectangular": 1.0}


def surrogate_grad(x: jax.Array, kind: str, alpha: float) -> jax.Array:
    """The surrogate derivative dH/dx at x (closed forms above)."""
    if kind == "atan":
        return alpha / 2 / (1 + (math.pi / 2 * alpha * x) ** 2)
    if kind == "sigmoid":
        sig = jax.nn.sigmoid(alpha * x)
        return alpha * sig * (1 - sig)
    if kind == "rectangular":
        return jnp.where(jnp.abs(x) < alpha / 2, 1.0 / alpha, 0.0).astype(x.dtype)
    raise ValueError(f"surrogate must be one of {SURROGATES}, got {kind!r}")


@functools.partial(jax.custom_vjp, nondiff_argnums=(1, 2))
def spike(x: jax.Array, kind: str = "atan", alpha: float = 2.0) -> jax.Array:
    """Heaviside step H(x) (1 where x >= 0) with a surrogate gradient."""
    return (x >= 0).astype(x.dtype)


def _spike_fwd(x, kind, alpha):
    return spike(x, kind, alpha), x


def _spike_bwd(kind, alpha, x, g):
    return (g * surrogate_grad(x, kind, alpha),)


spike.defvjp(_spike_fwd, _spike_bwd)


def lif_step(
    u_prev: jax.Array, current: jax.Array, leak, threshold, kind: str = "atan", alpha: float = 2.0, floor=None
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """One LIF update. Returns (v, s, u): pre-reset potential, spikes, post-reset state.

    `floor` (None: none, the equations as written) is a lower bound on the post-reset
    state, u = max(v, floor) (1 - s): spikes are judged on v, so it changes no spike of
    this step; it keeps a potential driven down step after step from growing without
    bound (neuromorphic chips bound the membrane the same way)."""
    v = leak * u_prev + current
    s = spike(v - threshold, kind, alpha)
    kept = v if floor is None else jnp.maximum(v, floor)
    return v, s, kept * (1 - s)


def lif_run(
    currents: jax.Array, leak, threshold, kind: str = "atan", alpha: float = 2.0, u0: jax.Array | None = None
) -> jax.Array:
    """Runs LIF neurons over the leading (time) axis of `currents` (T, ...); returns the
    spikes (T, ...), starting from rest (or `u0`)."""
    u0 = jnp.zeros_like(currents[0]) if u0 is None else u0

    def step(u, c):
        _, s, u = lif_step(u, c, leak, threshold, kind, alpha)
        return u, s

    # T is small (4): unrolled, XLA fuses the LIF updates with the convolutions around them
    return jax.lax.scan(step, u0, currents, unroll=True)[1]
