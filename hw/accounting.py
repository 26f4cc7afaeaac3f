"""The SNN literature's operation and energy accounting, and NeuroBench's metrics, from a
layer inventory (`hw.graph`) with its measured activity.

- Dense MACs: every synapse of every conv/matmul (all T steps), per sample.
- Effective operations: a layer whose inputs were all binary spikes does accumulates
  only, one per nonzero input and outgoing synapse (ACs = nonzero x fan-out); any other
  layer does multiply-accumulates on its nonzero inputs (MACs = nonzero x fan-out).
- Energy at 45 nm (Horowitz, ISSCC 2014, as used across the SNN literature): E_MAC = 4.6 pJ
  (32-bit float multiply-add), E_AC = 0.9 pJ (32-bit float add).
- NeuroBench (Yik et al., "NeuroBench: a framework for benchmarking neuromorphic computing
  algorithms and systems", 2023/2025): footprint (bytes of parameters and buffers),
  connection sparsity (fraction of zero weights), activation sparsity (fraction of zero
  layer inputs, over all conv/matmul inputs), dense and effective synaptic operations
  (SynOps: dense counts every synapse; effective counts those driven by a nonzero input,
  split into MACs and ACs as above), and membrane updates (neuron state updates).
"""
from __future__ import annotations

import jax
import numpy as np

from hw.graph import Layer

E_MAC_PJ = 4.6
E_AC_PJ = 0.9


def _synaptic(layers):
    return [l for l in layers if l.kind in ("conv", "matmul")]


def operations(layers: list[Layer], batch: int) -> dict:
    """Per-sample dense MACs, effective MACs and ACs, membrane updates and 45 nm energy."""
    syn = _synaptic(layers)
    dense = sum(l.macs for l in syn) / batch
    acs = sum(l.nonzero * l.fan_out for l in syn if l.binary) / batch
    macs = sum(l.nonzero * l.fan_out for l in syn if not l.binary) / batch
    return {"dense_macs": dense, "dense_flops": 2 * dense, "effective_macs": macs, "effective_acs": acs,
            "membrane_updates": sum(l.macs for l in layers if l.kind == "neuron") / batch,
            "energy_45nm_j": (E_MAC_PJ * macs + E_AC_PJ * acs) * 1e-12}


def neurobench(layers: list[Layer], variables, batch: int) -> dict:
    """NeuroBench's static and workload metrics (per sample where a count)."""
    leaves = jax.tree.leaves(variables)
    footprint = float(sum(np.asarray(x).nbytes for x in leaves))
    kernels = [np.asarray(x) for x in leaves if np.ndim(x) >= 2]
    weights = sum(k.size for k in kernels)
    zeros = sum(int((k == 0).sum()) for k in kernels)
    syn = _synaptic(layers)
    inputs = sum(l.inputs for l in syn)
    ops = operations(layers, batch)
    return {"footprint_bytes": footprint, "connection_sparsity": zeros / weights if weights else 0.0,
            "activation_sparsity": 1.0 - sum(l.nonzero for l in syn) / inputs if inputs else 0.0,
            "dense_synops": ops["dense_macs"], "effective_synops": ops["effective_macs"] + ops["effective_acs"],
            "effective_macs": ops["effective_macs"], "effective_acs": ops["effective_acs"],
            "membrane_updates": ops["membrane_updates"]}
