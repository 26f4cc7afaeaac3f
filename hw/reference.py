"""Published per-operation energies of other digital neuromorphic cores, each with its
source, its exact definition, its process node and how it was checked here: the held-out
figures the Thruster-V2 model (`hw.core`) can be wrong about.

The model's own per-op energies (`core.op_energy`, `core.workload_op_energy`) are
*dynamic* energies of one 5 V core (the paper's supply) fitted to one measurement; these
figures were taken at 0.75-1.0 V on 14-28 nm parts, some all-in (leakage included), one
pre-silicon. A ratio to them says how far the fitted core sits from other chips' costs per
operation, not that either is right: the definitions differ and are stated beside each.

Verification (no paper PDF could be opened in this environment): where a number is given
as "cross-checked", several independent transcriptions of the cited table or sentence
agree on it; where "secondary only", one tool's table cites the paper and the number was
not checked against the paper itself. Nothing here is invented; a figure that could not be
traced is left out rather than guessed.
"""

from __future__ import annotations

from dataclasses import dataclass

# quantities the core model also predicts (`core.op_energy` keys map onto these)
SYNAPTIC_OP = "synaptic_op"  # one input event delivered over one synapse
NEURON_UPDATE = "neuron_update"  # one membrane-state update of one neuron
SYNAPTIC_UPDATE = "synaptic_update"  # one learning-rule weight update: no counterpart here


@dataclass(frozen=True)
class Figure:
    """One published energy per operation, in pJ."""

    chip: str
    quantity: str  # SYNAPTIC_OP | NEURON_UPDATE | SYNAPTIC_UPDATE
    value_pj: float
    definition: str  # what one operation includes, as the source defines it
    process: str
    voltage_v: float | None  # the operating point's supply, where the source states one
    evidence: str  # measured on silicon, or pre-silicon simulation
    source: str  # paper, venue, year, table or section
    verified: str  # how the value was checked in this project


DAVIES_2018 = (
    "Davies et al., 'Loihi: a neuromorphic manycore processor with on-chip learning', "
    "IEEE Micro 38(1):82-99, 2018, Table 2 (core energy and performance at 0.75 V)"
)
LOIHI_CHECK = (
    "cross-checked: several independent transcriptions of Table 2 agree on 23.6 pJ, "
    "120 pJ, 81 / 52 pJ, 0.75 V and the table's 'pre-silicon' caption; the PDF was not opened here"
)
MEROLLA_2014 = (
    "Merolla et al., 'A million spiking-neuron integrated circuit with a scalable "
    "communication network and interface', Science 345(6197):668-673, 2014 (main text and Fig. 4)"
)
HOPPNER_2019 = (
    "Hoeppner et al., 'Dynamic power management for neuromorphic many-core systems', "
    "IEEE Trans. Circuits Syst. I 66(8):2973-2986, 2019 (arXiv:1903.08941)"
)
SPINNAKER2_CHECK = (
    "secondary only: the value is KerasSpiking's 'spinnaker2' device entry "
    "(nengo/keras-spiking, keras_spiking/model_energy.py), which cites this paper; not "
    "checked against the paper's own table, and the DVFS performance level it belongs "
    "to is not stated there"
)

LOIHI_SYNAPTIC_OP = Figure(
    "Loihi",
    SYNAPTIC_OP,
    23.6,
    "energy per synaptic spike op, listed as a minimum: one spike delivered over one synapse "
    "(weight read and accumulate into the target compartment), routing and neuron update excluded",
    "Intel 14 nm FinFET",
    0.75,
    "pre-silicon simulation (SDF and SPICE)",
    DAVIES_2018,
    LOIHI_CHECK,
)
LOIHI_SYNAPTIC_UPDATE = Figure(
    "Loihi",
    SYNAPTIC_UPDATE,
    120.0,
    "energy per synaptic update under pairwise STDP (on-chip learning): a weight write, not an inference op",
    "Intel 14 nm FinFET",
    0.75,
    "pre-silicon simulation (SDF and SPICE)",
    DAVIES_2018,
    LOIHI_CHECK,
)
LOIHI_NEURON_ACTIVE = Figure(
    "Loihi",
    NEURON_UPDATE,
    81.0,
    "energy per neuron (compartment) update, active: the compartment received input this step",
    "Intel 14 nm FinFET",
    0.75,
    "pre-silicon simulation (SDF and SPICE)",
    DAVIES_2018,
    LOIHI_CHECK,
)
LOIHI_NEURON_INACTIVE = Figure(
    "Loihi",
    NEURON_UPDATE,
    52.0,
    "energy per neuron (compartment) update, inactive: the state is stepped without input",
    "Intel 14 nm FinFET",
    0.75,
    "pre-silicon simulation (SDF and SPICE)",
    DAVIES_2018,
    LOIHI_CHECK,
)
TRUENORTH_SYNAPTIC_OP = Figure(
    "TrueNorth",
    SYNAPTIC_OP,
    26.0,
    "total chip energy (passive plus active) per synaptic event at one operating point: neurons firing "
    "20 Hz on average with 128 active synapses each; leakage, routing and neuron updates are inside it",
    "Samsung 28 nm",
    0.775,
    "measured on silicon",
    MEROLLA_2014,
    "cross-checked against the paper's sentence as quoted by secondary sources (72 mW at 0.775 V, "
    "26 pJ per synaptic event considering total energy); the paper itself was not opened here",
)
SPINNAKER2_SYNAPTIC_OP = Figure(
    "SpiNNaker 2 (28 nm prototype)",
    SYNAPTIC_OP,
    450.0,
    "energy per synaptic event processed in software on an ARM Cortex-M4F processing element of the "
    "4-PE test chip with per-PE DVFS (0.7-1.0 V, 125-500 MHz); not the 22 nm FDSOI production chip",
    "28 nm SLP CMOS",
    None,
    "measured on silicon (test chip)",
    HOPPNER_2019,
    SPINNAKER2_CHECK,
)
SPINNAKER2_NEURON = Figure(
    "SpiNNaker 2 (28 nm prototype)",
    NEURON_UPDATE,
    2190.0,
    "energy per neuron update in software on one processing element of the same test chip",
    "28 nm SLP CMOS",
    None,
    "measured on silicon (test chip)",
    HOPPNER_2019,
    SPINNAKER2_CHECK,
)

FIGURES: tuple[Figure, ...] = (
    LOIHI_SYNAPTIC_OP,
    LOIHI_SYNAPTIC_UPDATE,
    LOIHI_NEURON_ACTIVE,
    LOIHI_NEURON_INACTIVE,
    TRUENORTH_SYNAPTIC_OP,
    SPINNAKER2_SYNAPTIC_OP,
    SPINNAKER2_NEURON,
)


def compare(ours: dict[str, tuple[str, float]], figures: tuple[Figure, ...] = FIGURES) -> list[dict]:
    """One row per published figure with our estimates of the same quantity beside it.

    ours: name -> (quantity, pJ), e.g. {"dense_mac": (SYNAPTIC_OP, 562.0)}. Each row holds
    the figure's fields and `ours`: name -> {"pj", "ratio"} (ratio = ours / published);
    a figure whose quantity we do not model (a learning update) gets an empty `ours`."""
    rows = []
    for f in figures:
        mine = {name: {"pj": pj, "ratio": pj / f.value_pj} for name, (q, pj) in ours.items() if q == f.quantity}
        rows.append(
            {
                "chip": f.chip,
                "quantity": f.quantity,
                "published_pj": f.value_pj,
                "definition": f.definition,
                "process": f.process,
                "voltage_v": f.voltage_v,
                "evidence": f.evidence,
                "source": f.source,
                "verified": f.verified,
                "ours": mine,
            }
        )
    return rows
