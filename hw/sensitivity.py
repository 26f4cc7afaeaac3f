"""How far the core model's event-mode prediction moves with each stated assumption.

The event mode (the sparse execution the paper leaves to future work) is the model's one
prediction off its calibration point, and it rests on constants no one measured for
Thruster-V2 (`core.CoreConfig`'s [assumed] fields). Here each is set, one at a time, to a
low and a high value (`ASSUMPTIONS`, each range with its reason) and the event-mode
cycles and energy per sample of a graph are recomputed beside the nominal. Two ways:

- refit: the two fitted constants (efficiency, i_compute) are fitted again to the paper's
  measurement under the changed assumption, so the dense model still reproduces it; what
  moves then is what that measurement cannot pin down. The chip command's table.
- held: efficiency and i_compute stay at the nominal fit: the cost law's raw response
  (twice the lanes halve a compute-bound layer's cycles, for instance).

A prediction is the mean over the given inventories (the chip command's repeats).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from hw import core as hw_core
from hw.graph import Layer


@dataclass(frozen=True)
class Assumption:
    """One [assumed] `CoreConfig` field and the range it is varied over."""

    field: str
    low: float
    high: float
    why: str


ASSUMPTIONS: tuple[Assumption, ...] = (
    Assumption("lanes", 8, 32, "x0.5 / x2 the assumed 16 vector lanes"),
    Assumption("bandwidth_bytes_per_cycle", 8.0, 32.0, "x0.5 / x2 one 128-bit memory port"),
    Assumption("event_decode_cycles", 0.0, 4.0, "free event decode .. 4 cycles per nonzero input"),
    Assumption("memory_current_ratio", 0.25, 1.0, "streaming draws a quarter of .. as much as busy lanes"),
    Assumption("layer_overhead_cycles", 0.0, 8000.0, "no per-layer set-up .. x4 the assumed 2,000"),
    Assumption("neuron_ops", 2.0, 8.0, "a fused leak-add-compare .. twice the 4 stated ops per update"),
    Assumption("prefetch_depth", 1, 2, "no overlap (streams serialised) .. the stated double buffering"),
    Assumption("bytes_per_value", 1.0, 4.0, "int8 operands .. the stated fp32"),
    Assumption("sram_kib", 128, 512, "control row: the cost laws do not read it (no tiling), so it must not move"),
)


def predict(core: hw_core.CoreConfig, inventories: list[list[Layer]], batch: int, mode: str = "event") -> dict:
    """Mean cycles and energy per sample over the inventories (each a list of layers)."""
    runs = [hw_core.estimate(layers, core, mode, batch) for layers in inventories]
    return {
        "cycles_per_sample": sum(r["cycles_per_sample"] for r in runs) / len(runs),
        "energy_j": sum(r["energy_j"] for r in runs) / len(runs),
    }


def table(
    core: hw_core.CoreConfig,
    inventories: list[list[Layer]],
    batch: int,
    assumptions: tuple[Assumption, ...] = ASSUMPTIONS,
    calibration: tuple | None = None,
    mode: str = "event",
) -> list[dict]:
    """One row per assumption: its nominal, low and high values and the prediction at each.

    core: the nominal (fitted) core. calibration: (layers, batch, target) of the fit, to
    refit efficiency and i_compute under each changed value, or None to hold them.
    Row keys: assumption, why, nominal, low, high, refit, and per side ("low", "high"):
    {side}_cycles, {side}_energy_j, {side}_cycles_ratio, {side}_energy_ratio (to nominal),
    {side}_fit ({efficiency, i_compute_ma} used) and {side}_note (why there is no
    prediction, e.g. no efficiency <= 1 reproduces the measurement; values then None)."""
    nominal = predict(core, inventories, batch, mode)
    rows = []
    for a in assumptions:
        cast = type(getattr(core, a.field))
        row = {
            "assumption": a.field,
            "why": a.why,
            "nominal": getattr(core, a.field),
            "low": cast(a.low),
            "high": cast(a.high),
            "refit": calibration is not None,
            "nominal_cycles": nominal["cycles_per_sample"],
            "nominal_energy_j": nominal["energy_j"],
        }
        for side in ("low", "high"):
            varied = dataclasses.replace(core, **{a.field: row[side]})
            row.update({f"{side}_{k}": None for k in ("cycles", "energy_j", "cycles_ratio", "energy_ratio", "fit")})
            row[f"{side}_note"] = ""
            try:
                if calibration is not None:
                    cal_layers, cal_batch, target = calibration
                    varied = hw_core.calibrate(cal_layers, varied, cal_batch, target)
            except ValueError as err:  # the measurement is out of this core's reach
                row[f"{side}_note"] = str(err)
                continue
            got = predict(varied, inventories, batch, mode)
            row[f"{side}_cycles"] = got["cycles_per_sample"]
            row[f"{side}_energy_j"] = got["energy_j"]
            row[f"{side}_cycles_ratio"] = got["cycles_per_sample"] / nominal["cycles_per_sample"]
            row[f"{side}_energy_ratio"] = got["energy_j"] / nominal["energy_j"]
            row[f"{side}_fit"] = {"efficiency": varied.efficiency, "i_compute_ma": varied.i_compute_ma}
        rows.append(row)
    return rows
