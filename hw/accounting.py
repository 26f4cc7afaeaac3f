"""The operation and energy accounting of a network, and NeuroBench's metrics, from a layer
inventory (`hw.graph`) with its measured activity.

The effective-operations convention (the one every table of this project reports as
"effective ops"; `layer_ops` is its only implementation):

- A convolution or matrix product whose input is real-valued (every ANN layer, ReLU
  zeros included; the spiking backbone's stem on the image; the SPN's W_r on the fused
  r and W_h on the membrane state u; the heads on u) costs its dense multiply-
  accumulates: MACs = output elements x contraction size, every input counted. An input
  that mixes spikes with real values (the fusion's first layer, on spikes concatenated
  with the goal feature) is real-valued.
- One whose input is a spike train (`graph.Layer.spike_input`) costs accumulates only,
  one per spike and outgoing synapse: ACs = input spike rate x dense MACs, where the
  dense MACs already include the T internal steps it runs (direct encoding: the stem
  runs once).
- Effective ops = MACs + ACs, one operation each; "G" in the tables is 1e9 of them.
  (Dense FLOPs = 2 x dense MACs is XLA's convention, kept only as the cross-check
  against its `cost_analysis`, never as the paper's figure.)

Where it comes from: the paper (Table "Model scale and clean performance" and Sec.
"Navigation Performance, Model Scale, and Efficiency") reports per-step FLOPs, ANNNav
4.21 G against SpikingNav 0.97 G, "the per-step forward computation measured under the
same input resolution", and defines nothing further. SpikingNav's T = 4 backbone does
more dense MACs than ANNNav's, so its figure must weight spike-driven layers by their
activity; the rule above is the SNN literature's standard one for that (dense MACs for
an ANN, as FLOP counters report them; rate x MACs as ACs for spike inputs; the encoding
layer as MACs), whose 45 nm energies (Horowitz, ISSCC 2014) it also uses: E_MAC = 4.6 pJ
(32-bit float multiply-add), E_AC = 0.9 pJ (32-bit float add). One MAC as one operation
is how FLOP counters quote ResNet-18 at 224x224 (1.82 G).

A second count, kept apart under NeuroBench's name and never called "effective ops":
NeuroBench's effective synaptic operations (Yik et al., "NeuroBench: a framework for
benchmarking neuromorphic computing algorithms and systems", 2023/2025) count only the
synapses driven by a nonzero input, real-valued ones too (MACs = nonzero inputs x
fan-out), which is what a zero-skipping (event-driven) engine executes.
NeuroBench's other metrics here: footprint (bytes of parameters and buffers), connection
sparsity (fraction of zero weights), activation sparsity (fraction of zero layer inputs,
over all conv/matmul inputs), dense SynOps (every synapse) and membrane updates (neuron
state updates).
"""

from __future__ import annotations

import jax
import numpy as np

from hw.graph import Layer

E_MAC_PJ = 4.6
E_AC_PJ = 0.9
PJ = 1e-12  # joules per picojoule
FLOPS_PER_MAC = 2  # XLA's convention (a multiply and an add), for the dense cross-check only
# what "effective ops" counts, for the tables' labels
CONVENTION = (
    "MACs + ACs, one op each: a layer on real-valued inputs (all of an ANN; an SNN's stem, "
    "recurrent core and heads) costs its dense MACs, one on spikes ACs = input spike rate x "
    "dense MACs (T steps included)"
)


def layer_ops(dense_macs: float, input_rate: float, spike_input: bool) -> tuple[float, float]:
    """One layer's (MACs, ACs) under the convention above: dense_macs, the layer's dense
    multiply-accumulates (all its executions: T steps, batch); input_rate, the fraction
    of its inputs that were nonzero (used only for a spike input; NaN where unmeasured
    makes the ACs NaN); spike_input, whether that input is a spike train."""
    if spike_input:
        return 0.0, input_rate * dense_macs
    return dense_macs, 0.0


def _synaptic(layers):
    return [l for l in layers if l.kind in ("conv", "matmul")]


def operations(layers: list[Layer], batch: int) -> dict:
    """Per-sample counts of a batch's inventory: dense MACs (and XLA-convention dense
    FLOPs), effective MACs, ACs and ops (`layer_ops`), membrane updates, and the 45 nm
    energy in joules. NaN ACs where a spiking layer's activity was not measured
    (an inventory walked with values=False)."""
    syn = _synaptic(layers)
    per = [layer_ops(l.macs, l.input_rate, l.spike_input) for l in syn]
    dense = sum(l.macs for l in syn) / batch
    macs = sum(m for m, _ in per) / batch
    acs = sum(a for _, a in per) / batch
    return {
        "convention": CONVENTION,
        "dense_macs": dense,
        "dense_flops": FLOPS_PER_MAC * dense,
        "effective_macs": macs,
        "effective_acs": acs,
        "effective_ops": macs + acs,
        "membrane_updates": sum(l.macs for l in layers if l.kind == "neuron") / batch,
        "energy_45nm_j": (E_MAC_PJ * macs + E_AC_PJ * acs) * PJ,
    }


def neurobench(layers: list[Layer], variables, batch: int) -> dict:
    """NeuroBench's static and workload metrics (per sample where a count). Its effective
    SynOps count nonzero inputs x fan-out (see the module's docstring): keys prefixed
    `neurobench_`, not this project's effective ops."""
    leaves = jax.tree.leaves(variables)
    footprint = float(sum(np.asarray(x).nbytes for x in leaves))
    kernels = [np.asarray(x) for x in leaves if np.ndim(x) >= 2]
    weights = sum(k.size for k in kernels)
    zeros = sum(int((k == 0).sum()) for k in kernels)
    syn = _synaptic(layers)
    inputs = sum(l.inputs for l in syn)
    acs = sum(l.nonzero * l.fan_out for l in syn if l.spike_input) / batch
    macs = sum(l.nonzero * l.fan_out for l in syn if not l.spike_input) / batch
    return {
        "footprint_bytes": footprint,
        "connection_sparsity": zeros / weights if weights else 0.0,
        "activation_sparsity": 1.0 - sum(l.nonzero for l in syn) / inputs if inputs else 0.0,
        "dense_synops": sum(l.macs for l in syn) / batch,
        "neurobench_effective_synops": macs + acs,
        "neurobench_effective_macs": macs,
        "neurobench_effective_acs": acs,
        "membrane_updates": sum(l.macs for l in layers if l.kind == "neuron") / batch,
    }
