"""A cycle, current and energy model of one Thruster-V2 core over a layer inventory.

The Thruster-V2 (the paper's chip) is a taped-out multi-core neuromorphic processor
derived from GaBAN, a programmable vector neuro-processor whose memory unit streams
operands through asynchronous buffers with Buffets-style prefetching, so memory
latency overlaps computation. Its implementation is unpublished; the paper gives the
supply (5 V), the cycle-counter frequency (625 MHz) and one measurement of the SSE
(batch 128, 5 repeats): 2.133 +- 0.048 G cycles per sample, 229.5 +- 4.7 mA dynamic
current, 3.92 +- 0.14 J per sample.

Per layer (per sample):
    compute = ops / (lanes * efficiency)                 ops: see the two modes
    memory  = streamed bytes / bandwidth                 weights + activations in + out
    cycles  = max(compute, memory) + overhead            with prefetch_depth >= 2 (Buffets
            = compute + memory + overhead                 overlap), else serialised
- mode "dense" (the paper's functional deployment): every synapse is processed, spike or
  not: ops = dense MACs; neuron layers cost one vector op per membrane update.
- mode "event" (the hardware-aware sparse execution the paper leaves to future work):
  only nonzero inputs are processed: ops = nonzero inputs x fan-out (accumulates) plus an
  event-decode cost per nonzero input; binary inputs are streamed as 2-byte addresses.
Current: I = i_compute * (compute / cycles) + i_memory * (memory / cycles), averaged over
layers by cycles; energy = cycles / f * V * I.

Calibration (`calibrate`) fits exactly two constants to the paper's two independent
measured quantities: `efficiency` (sustained fraction of the lanes' peak, from the
cycles) and `i_compute_ma` (from the current). The paper's energy is itself
cycles / f x V x I (2.133 G / 625 MHz x 5 V x 229.5 mA = 3.916 J), so reproducing it is
implied by construction: it tests nothing. What the fitted core can be wrong about is
held out: its energy per operation (`op_energy`, `workload_op_energy`) beside other
chips' published figures (`hw.reference`), and how far its event-mode prediction moves
with each stated assumption (`hw.sensitivity`). Every other parameter is an assumption
stated below.

Energy per operation: overhead cycles draw no dynamic current in this model, so a
layer's energy is V / f x (i_compute x compute cycles + i_memory x memory cycles),
whatever the overlap; one lane-op costs V x i_compute / (f x lanes x efficiency), a MAC
(dense) and an accumulate (event) alike.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from hw.graph import Layer

PAPER = {
    "cycles_per_sample": 2.133e9,
    "cycles_std": 0.048e9,
    "current_ma": 229.5,
    "current_std_ma": 4.7,
    "energy_j": 3.92,
    "energy_std_j": 0.14,
    "voltage_v": 5.0,
    "frequency_hz": 625e6,
    "batch": 128,
    "repeats": 5,
}


@dataclass(frozen=True)
class CoreConfig:
    """One core. Source of each value: [paper] the SpikingNav paper's deployment section;
    [assumed] not published for Thruster-V2, a stated design assumption for a GaBAN-style
    vector core; [fitted] by `calibrate` to the paper's measurement."""

    frequency_hz: float = 625e6  # [paper] cycle-counter frequency
    voltage_v: float = 5.0  # [paper] supply voltage
    lanes: int = 16  # [assumed] vector lanes, one MAC or accumulate per lane per cycle
    efficiency: float = 1.0  # [fitted] sustained fraction of the lanes' peak
    sram_kib: int = 256  # [assumed] on-chip memory of a core (tiles larger layers)
    bandwidth_bytes_per_cycle: float = 16.0  # [assumed] one 128-bit memory port
    prefetch_depth: int = 2  # [assumed] Buffets double buffering: streams overlap compute
    layer_overhead_cycles: float = 2_000.0  # [assumed] per-layer configuration and drain
    neuron_ops: float = 4.0  # [assumed] vector ops per membrane update (leak-mul, add, compare, reset)
    event_decode_cycles: float = 1.0  # [assumed] per nonzero input in event mode, per lane group
    bytes_per_value: float = 4.0  # [assumed] fp32 operands, as the deployed model
    i_compute_ma: float = 250.0  # [fitted] dynamic current while the lanes are busy
    memory_current_ratio: float = 0.5  # [assumed] i_memory / i_compute

    @property
    def i_memory_ma(self) -> float:
        return self.i_compute_ma * self.memory_current_ratio


PRESETS = {"thruster_v2": CoreConfig()}
MODES = ("dense", "event")


def layer_cost(layer: Layer, core: CoreConfig, mode: str, batch: int) -> dict:
    """Cycles (and their compute / memory parts) of one layer per sample."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    per = lambda x: x / batch
    scale = core.bytes_per_value / 4.0  # the inventory's bytes are of fp32 arrays
    weights = layer.weight_bytes * scale * layer.count / batch if layer.weight_bytes else 0.0
    act_in = per(layer.in_bytes * layer.count) * scale
    act_out = per(layer.out_bytes * layer.count) * scale
    if layer.kind == "neuron":
        ops = per(layer.macs) * core.neuron_ops
    elif mode == "dense":
        ops = per(layer.macs)
    else:
        ops = per(layer.nonzero) * layer.fan_out + per(layer.nonzero) * core.event_decode_cycles * core.lanes
        if layer.binary and layer.kind in ("conv", "matmul"):
            act_in = per(layer.nonzero) * 2.0  # addresses of the spikes
    compute = ops / (core.lanes * core.efficiency)
    memory = (weights + act_in + act_out) / core.bandwidth_bytes_per_cycle
    busy = max(compute, memory) if core.prefetch_depth >= 2 else compute + memory
    cycles = busy + core.layer_overhead_cycles
    return {"cycles": cycles, "compute": compute, "memory": memory, "ops": ops}


def estimate(layers: list[Layer], core: CoreConfig, mode: str, batch: int) -> dict:
    """Per-sample cycles, current, time and energy of the whole graph, and per layer."""
    rows = [
        dict(name=l.name, kind=l.kind, input_rate=l.input_rate, binary=l.binary, **layer_cost(l, core, mode, batch))
        for l in layers
    ]
    cycles = sum(r["cycles"] for r in rows)
    for r in rows:
        r["current_ma"] = (core.i_compute_ma * r["compute"] + core.i_memory_ma * r["memory"]) / r["cycles"]
        r["energy_j"] = r["cycles"] / core.frequency_hz * core.voltage_v * r["current_ma"] / 1e3
    current = sum(r["current_ma"] * r["cycles"] for r in rows) / cycles
    seconds = cycles / core.frequency_hz
    return {
        "mode": mode,
        "cycles_per_sample": cycles,
        "seconds_per_sample": seconds,
        "current_ma": current,
        "energy_j": seconds * core.voltage_v * current / 1e3,
        "layers": rows,
    }


def calibrate(layers: list[Layer], core: CoreConfig, batch: int, target: dict = PAPER) -> CoreConfig:
    """Fits `efficiency` (cycles) then `i_compute_ma` (current) in dense mode so the
    estimate reproduces the measured cycles and current; nothing else moves."""
    lo, hi = 1e-4, 1.0
    if (
        estimate(layers, dataclasses.replace(core, efficiency=hi), "dense", batch)["cycles_per_sample"]
        > target["cycles_per_sample"]
    ):
        raise ValueError("the measured cycles are below this core's peak: no efficiency <= 1 fits")
    for _ in range(100):  # cycles fall monotonically as efficiency grows
        mid = (lo * hi) ** 0.5
        got = estimate(layers, dataclasses.replace(core, efficiency=mid), "dense", batch)["cycles_per_sample"]
        lo, hi = (mid, hi) if got > target["cycles_per_sample"] else (lo, mid)
    fitted = dataclasses.replace(core, efficiency=hi)
    unit = estimate(layers, dataclasses.replace(fitted, i_compute_ma=1.0), "dense", batch)["current_ma"]
    return dataclasses.replace(fitted, i_compute_ma=target["current_ma"] / unit)  # current is linear in it


def op_energy(core: CoreConfig) -> dict:
    """Marginal dynamic energy per operation of a core, in pJ, from its constants alone.

    - compute_cycle_pj / memory_cycle_pj: one cycle of busy lanes / of streaming
      (V x I / f).
    - mac_pj (dense) and accumulate_pj (event): one lane-op, V x i_compute /
      (f x lanes x efficiency): the model charges both alike; streaming excluded.
    - decode_per_event_pj: the event-mode decode of one nonzero input
      (event_decode_cycles x lanes lane-ops).
    - neuron_update_pj: neuron_ops lane-ops plus streaming one input and one output value
      (bytes_per_value each) at bandwidth_bytes_per_cycle: a neuron layer's whole cost per
      update, the same in both modes."""
    to_pj = core.voltage_v / core.frequency_hz * 1e-3 * 1e12  # mA x cycles -> pJ
    compute_cycle = core.i_compute_ma * to_pj
    memory_cycle = core.i_memory_ma * to_pj
    op = compute_cycle / (core.lanes * core.efficiency)
    return {
        "compute_cycle_pj": compute_cycle,
        "memory_cycle_pj": memory_cycle,
        "mac_pj": op,
        "accumulate_pj": op,
        "decode_per_event_pj": op * core.event_decode_cycles * core.lanes,
        "neuron_update_pj": op * core.neuron_ops
        + memory_cycle * 2 * core.bytes_per_value / core.bandwidth_bytes_per_cycle,
    }


def workload_op_energy(layers: list[Layer], core: CoreConfig, mode: str, batch: int) -> dict:
    """All-in dynamic energy per operation of a graph, in pJ: a layer kind's energy
    (compute, streaming of weights and activations, decode) over its operations.

    - per_synaptic_op_pj: conv/matmul energy over their synaptic ops (dense: every MAC;
      event: nonzero inputs x fan-out, multiply-accumulates and accumulates together).
    - per_spike_synaptic_op_pj: the same over the layers whose inputs were all binary
      spikes (event mode: accumulates only; dense mode: those layers' MACs; NaN without
      such layers).
    - per_neuron_update_pj: neuron-layer energy over membrane updates.
    NaN where a kind has no operations (or activity is unknown, a shapes-only walk)."""
    rows = estimate(layers, core, mode, batch)["layers"]
    syn = [(l, r) for l, r in zip(layers, rows) if l.kind in ("conv", "matmul")]
    ops = lambda l: l.macs if mode == "dense" else l.nonzero * l.fan_out
    ratio = lambda e, n: e * 1e12 / n if n else float("nan")
    spikes = [(l, r) for l, r in syn if l.binary]
    neurons = [(l, r) for l, r in zip(layers, rows) if l.kind == "neuron"]
    return {
        "per_synaptic_op_pj": ratio(sum(r["energy_j"] for _, r in syn), sum(ops(l) for l, _ in syn) / batch),
        "per_spike_synaptic_op_pj": ratio(
            sum(r["energy_j"] for _, r in spikes), sum(ops(l) for l, _ in spikes) / batch
        ),
        "per_neuron_update_pj": ratio(sum(r["energy_j"] for _, r in neurons), sum(l.macs for l, _ in neurons) / batch),
    }
