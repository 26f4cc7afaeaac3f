"""Cheap random numbers for the noise corruptions: a counter-based uint32 generator and
standard normals by table lookup (threefry's rounds were most of the noise's cost on
XLA's CPU)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from scipy.special import ndtri

_NORMAL_QUANTILES = ndtri((np.arange(65536) + 0.5) / 65536).astype(np.float32)


def _mix32(x: jax.Array) -> jax.Array:
    """A bijective 32-bit integer hash with strong avalanche (xor-shift-multiply, the
    "lowbias32" constants)."""
    x = (x ^ (x >> 16)) * jnp.uint32(0x7FEB352D)
    x = (x ^ (x >> 15)) * jnp.uint32(0x846CA68B)
    return x ^ (x >> 16)


def counter_bits(key, n: int) -> jax.Array:
    """n pseudo-random uint32 words: a Weyl sequence offset by one word of the key,
    hashed, xored with a second word, hashed again (a counter-based generator like
    threefry, about ten times cheaper per word on XLA's CPU, where threefry's 20 rounds
    were most of the noise corruptions' cost). Two 32-bit key words: frames never share
    a stream, even shifted."""
    a, b = jax.random.bits(key, (2,), jnp.uint32)
    return _mix32(_mix32(jax.lax.iota(jnp.uint32, n) * jnp.uint32(0x9E3779B9) + a) ^ b)


def fast_normal(key, shape) -> jax.Array:
    """Standard normals by inverse CDF from 16-bit uniforms: one 32-bit random word
    (`counter_bits`) per two values and a table lookup (the 65536 normal quantiles), no
    transcendental per value. Exact up to the 16-bit grid; tails end at 4.3 sigma, beyond
    what any corruption can show after clipping."""
    n = int(np.prod(shape))
    bits = counter_bits(key, (n + 1) // 2)
    table = jnp.asarray(_NORMAL_QUANTILES)
    z = jnp.concatenate([table[bits >> 16], table[bits & 0xFFFF]])
    return z[:n].reshape(shape)
