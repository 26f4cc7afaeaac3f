"""The SSE on one Thruster-V2 core: cycles, current and energy per sample, per layer, dense
and event-driven, calibrated on the paper's measurement; its energy per operation beside
other chips' published figures; the event mode's sensitivity to each assumption; and the
operation accounting of every variant.

    python -m experiments.chip --preset paper [--json]
    python -m experiments.chip --preset cpu --checkpoint results/cpu/objectnav/spikingnav_seed0
    python -m experiments.chip --preset cpu --checkpoint results/cpu/pointnav/spikingnav_seed0

Inputs: 5 repeats x 128 rendered val observations (each an episode's first view) with
their target tokens, as the paper measured. Weights: the frozen pretrained backbone
(initial weights where none exists for the preset, said in the output) and, with
--checkpoint, the trained compressor/fusion/goal embedding of a finished SpikingNav run (in
runs/ or kept), and for the accounting of the other variants their runs of that preset
and seed where finished or kept (initial weights where not; the results say which).
With --checkpoint the task is the run's, and the cost of an episode follows: a decision
(one SSE pass a step) times the mean steps of the run's clean test episodes.
The dense energy per sample follows from the two fitted quantities (cycles / f x V x I)
and so matches the paper by construction; the held-out comparisons are the per-op
energies (`hw.reference`) and the sensitivity table (`hw.sensitivity`).
Writes results.json, layers.csv, layers.png; `python -m experiments.keep OUT` keeps them.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import functools
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from experiments.common import cli, job_results, markdown, measurement, navigation, paired
from hw import accounting, core, graph, reference, sensitivity
from spikenav_jax import agents, config
from spikenav_jax.evaluation import evaluate, stats


def sse_fn(cfg: config.AgentConfig):
    """The deployed module: backbone, target-token encoding and fusion (no policy)."""
    agent = agents.make_agent(cfg)

    def sse(variables, rgb, goal, depth=None):  # depth (B, H, W, 1) for an RGB-D agent
        feats = agent.apply(variables, rgb, depth, method=agent.features)
        return agent.apply(variables, feats, goal, method=lambda m, f, g: m.encoder.fuse(f, g))

    return sse


def step_fn(cfg: config.AgentConfig):
    """One whole navigation step of a variant (encoder, core, heads)."""
    agent = agents.make_agent(cfg)

    def step(variables, rgb, goal, depth=None):
        feats = agent.apply(variables, rgb, depth, method=agent.features)
        carry = agents.initial_carry(cfg, rgb.shape[0])
        reset = jnp.zeros((rgb.shape[0],), bool)
        return agent.apply(variables, carry, feats, goal, reset, *agents.spn_constants(cfg), method=agent.step)

    return step


def observations(cfg: config.AgentConfig, preset: str, batch: int, repeats: int):
    """repeats x (rgb (batch, H, W, 3) uint8, goal, depth (batch, H, W, 1) or None): val
    episodes' first views of `cfg.task`."""
    size = cfg.backbone.input_size
    return [
        evaluate.first_views(cfg.task, preset, size, batch, first=r * batch, seed=r, depth=cfg.depth)
        for r in range(repeats)
    ]


def per_episode(table: dict, run_dir: Path, resamples: int, level: float) -> dict:
    """Cycles, seconds and energy per episode in each mode: a decision's (one SSE pass per
    step) times the steps of the run's clean episodes on the split it reports (test where it
    has it), with the bootstrap CI of their mean: {"split", "episodes", "steps", "steps_ci",
    mode: {"cycles", "seconds", "energy_j"}}."""
    split, (played,) = paired.reported(json.loads((run_dir / "episodes.json").read_text()))
    steps = np.asarray(played["runs"]["clean"]["episode_length"], float)
    mean = float(steps.mean())
    out = {
        "split": split,
        "episodes": len(steps),
        "steps": mean,
        "steps_ci": stats.bootstrap_ci(steps, resamples, level),
    }
    for mode, row in table.items():
        cycles = row["cycles_per_sample"] * mean
        out[mode] = {"cycles": cycles, "seconds": cycles / row["frequency_hz"], "energy_j": row["energy_j"] * mean}
    return out


@functools.lru_cache(maxsize=1)
def calibration_graph() -> tuple[tuple[graph.Layer, ...], int]:
    """The paper-preset SSE's layers (shapes only) at the paper's batch, and that batch:
    what `calibrate` fits on (the sensitivity table refits on it too)."""
    cfg = config.resolve("spikingnav", "objectnav", "paper")
    # shapes only: initialising and running the paper-size SSE op by op took ~20 s
    variables = jax.eval_shape(lambda: agents.init_params(cfg, jax.random.PRNGKey(0)))
    rgb, goal = agents.dummy_inputs(cfg, 1)
    depth = agents.dummy_depth(cfg, 1)
    batch = core.PAPER["batch"]  # weights are streamed once per batch: calibrate at the paper's
    layers = graph.scale_batch(graph.inventory(sse_fn(cfg), variables, rgb, goal, depth, values=False), batch)
    return tuple(layers), batch


def calibrated_core(log=print) -> tuple[core.CoreConfig, dict]:
    """The core fitted on the paper-preset SSE (dense mode needs shapes only)."""
    layers, batch = calibration_graph()
    fitted = core.calibrate(list(layers), core.PRESETS["thruster_v2"], batch=batch)
    dense = core.estimate(list(layers), fitted, "dense", batch)
    log(
        f"calibration on the paper-preset SSE: efficiency {fitted.efficiency:.4f}, "
        f"i_compute {fitted.i_compute_ma:.1f} mA (fitted); energy {dense['energy_j']:.3f} J "
        f"(paper {core.PAPER['energy_j']} J), implied by construction: cycles / f x V x I of the two fitted quantities"
    )
    return fitted, {
        "fitted": {"efficiency": fitted.efficiency, "i_compute_ma": fitted.i_compute_ma},
        "paper_preset_dense": {k: dense[k] for k in ("cycles_per_sample", "current_ma", "energy_j")},
        "energy": "implied by construction (cycles / f x V x I of the fitted cycles and current), "
        "not a test of the model",
    }


def per_op(fitted: core.CoreConfig, inventories: list[list[graph.Layer]], batch: int) -> dict:
    """The core's energy per operation (pJ): marginal from its constants, all-in over the
    measured graph (mean over repeats), and both beside the published figures."""
    marginal = core.op_energy(fitted)
    workload = {}
    for mode in core.MODES:
        runs = [core.workload_op_energy(layers, fitted, mode, batch) for layers in inventories]
        workload[mode] = {k: float(np.mean([r[k] for r in runs])) for k in runs[0]}
    ours = {
        "dense_mac": (reference.SYNAPTIC_OP, marginal["mac_pj"]),
        "event_accumulate": (reference.SYNAPTIC_OP, marginal["accumulate_pj"]),
        "dense_all_in_per_mac": (reference.SYNAPTIC_OP, workload["dense"]["per_synaptic_op_pj"]),
        "event_all_in_per_spike_op": (reference.SYNAPTIC_OP, workload["event"]["per_spike_synaptic_op_pj"]),
        "neuron_update": (reference.NEURON_UPDATE, marginal["neuron_update_pj"]),
    }
    return {"marginal_pj": marginal, "workload_pj": workload, "comparison": reference.compare(ours)}


def main():
    p = cli.parser("chip", __doc__.splitlines()[0])
    p.add_argument(
        "--checkpoint",
        type=Path,
        default=None,
        help="a finished SpikingNav run, in runs/ or kept (its trained weights)",
    )
    p.add_argument("--batch", type=int, default=128)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    cli.at_least("--batch", args.batch, 1)
    cli.at_least("--repeats", args.repeats, 1)
    preset = cli.resolve_preset(args)
    # a refusal from the folder given names --checkpoint; without one, nothing of the user's is read
    with cli.about("--checkpoint") if args.checkpoint else contextlib.nullcontext():
        task = "objectnav"  # the paper's deployment, without a run
        if args.checkpoint:
            if not (args.checkpoint / "results.json").exists():
                raise cli.UsageError(f"{args.checkpoint} is not a finished run (no results.json)")
            task = job_results.load(args.checkpoint).task
        cfg = config.resolve("spikingnav", task, preset)
        variables, source = measurement.measured_variables(cfg, preset, args.checkpoint)
    seed = job_results.load(args.checkpoint).seed if args.checkpoint else args.seed
    out = args.out or cli.default_out("chip", preset, f"seed{seed}")
    fitted, calibration = calibrated_core()
    inputs = observations(cfg, preset, args.batch, args.repeats)

    per_mode = {m: [] for m in core.MODES}
    inventories = []
    for r, views in enumerate(inputs):
        layers = graph.inventory(sse_fn(cfg), variables, *views)
        inventories.append(layers)
        for mode in core.MODES:
            per_mode[mode].append(core.estimate(layers, fitted, mode, args.batch))
        print(
            f"  repeat {r + 1}/{args.repeats}: dense {per_mode['dense'][-1]['cycles_per_sample'] / 1e6:.1f} M, "
            f"event {per_mode['event'][-1]['cycles_per_sample'] / 1e6:.1f} M cycles per sample",
            flush=True,
        )
    table = {}
    for mode, runs in per_mode.items():
        cyc = np.array([r["cycles_per_sample"] for r in runs])
        cur = np.array([r["current_ma"] for r in runs])
        en = np.array([r["energy_j"] for r in runs])
        table[mode] = {
            "voltage_v": fitted.voltage_v,
            "frequency_hz": fitted.frequency_hz,
            "cycles_per_sample": float(cyc.mean()),
            "cycles_std": float(cyc.std()),
            "current_ma": float(cur.mean()),
            "current_std_ma": float(cur.std()),
            "energy_j": float(en.mean()),
            "energy_std_j": float(en.std()),
        }
    dense_flops = 2 * sum(l.macs for l in layers if l.kind in ("conv", "matmul")) / args.batch
    valid_flops = 2 * sum(l.valid_macs for l in layers if l.kind in ("conv", "matmul")) / args.batch
    xla = graph.xla_flops(sse_fn(cfg), variables, *inputs[0])
    xla = xla / args.batch if xla else float("nan")
    last = per_mode["dense"][-1]["layers"], per_mode["event"][-1]["layers"]
    rows = [
        {
            "layer": d["name"],
            "kind": d["kind"],
            "input_spike_rate": d["input_rate"],
            "binary_input": d["binary"],
            "dense_cycles": d["cycles"],
            "dense_energy_j": d["energy_j"],
            "event_cycles": e["cycles"],
            "event_energy_j": e["energy_j"],
        }
        for d, e in zip(*last)
    ]

    variants = {}
    for model in config.MODELS:
        v_cfg = config.resolve(model, task, preset)
        if model == cfg.model:
            v_vars, v_source = variables, source
        else:
            v_run = navigation.finished(task, model, preset, seed) if args.checkpoint else None
            v_vars, v_source = measurement.measured_variables(v_cfg, preset, v_run, lambda *_: None, strict=False)
        rgb, goal, depth = (
            inputs[0]
            if v_cfg.depth == cfg.depth
            else evaluate.first_views(task, preset, v_cfg.backbone.input_size, args.batch, depth=v_cfg.depth)
        )
        v_layers = graph.inventory(step_fn(v_cfg), v_vars, rgb[:8], goal[:8], None if depth is None else depth[:8])
        variants[model] = {
            **accounting.operations(v_layers, 8),
            **accounting.neurobench(v_layers, v_vars, 8),
            "weights": v_source,
        }

    energy_per_op = per_op(fitted, inventories, args.batch)
    cal_layers, cal_batch = calibration_graph()
    sens = {
        "refit": sensitivity.table(
            fitted, inventories, args.batch, calibration=(list(cal_layers), cal_batch, core.PAPER)
        ),
        "held": sensitivity.table(fitted, inventories, args.batch),
    }

    print(f"\nThruster-V2, one core: the SSE at the {preset} preset ({source})")
    print(f"  {'':28s} {'paper (measured)':>18s} {'model, dense':>18s} {'model, event':>18s}")

    def fmt(mode, key, std):
        scale, unit = units(table["dense"][key], key)
        return f"{table[mode][key] / scale:.3f} +- {table[mode][std] / scale:.3f} {unit}"

    for label, paper, key, std in (
        ("cycles per sample", "2.133 +- 0.048 G", "cycles_per_sample", "cycles_std"),
        ("dynamic current", "229.5 +- 4.7 mA", "current_ma", "current_std_ma"),
        ("dynamic energy per sample", "3.92 +- 0.14 J", "energy_j", "energy_std_j"),
    ):
        print(f"  {label:28s} {paper:>18s} {fmt('dense', key, std):>18s} {fmt('event', key, std):>18s}")
    print("  (the dense energy is implied by construction: cycles / f x V x I of the two fitted quantities)")
    _print_per_op(energy_per_op)
    _print_sensitivity(sens["refit"])
    print(
        f"  dense FLOPs per sample: {dense_flops / 1e9:.4f} G from the inventory (full kernels), "
        f"{valid_flops / 1e9:.4f} G without padding taps, {xla / 1e9:.4f} G by XLA's cost analysis "
        "(which skips padding taps and adds element-wise ops)"
    )
    print("  accounting per navigation step (dense MACs, effective MACs + ACs, 45 nm energy):")
    for model, v in variants.items():
        print(
            f"    {model:<10} {v['dense_macs'] / 1e6:9.2f} M  {v['effective_macs'] / 1e6:9.2f} M + "
            f"{v['effective_acs'] / 1e6:9.2f} M  {v['energy_45nm_j'] * 1e6:9.2f} uJ  "
            f"activation sparsity {v['activation_sparsity']:.2f}"
        )

    out.mkdir(parents=True, exist_ok=True)
    with open(out / ".layers.csv.tmp", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    (out / ".layers.csv.tmp").replace(out / "layers.csv")
    _bar_chart(rows, out / "layers.png", f"SSE ({preset}) on one Thruster-V2 core")
    results = {
        "preset": preset,
        "weights": source,
        "batch": args.batch,
        "repeats": args.repeats,
        "paper": core.PAPER,
        "core": dataclasses.asdict(fitted),
        "calibration": calibration,
        "chip": table,
        "layers": rows,
        "energy_per_op": energy_per_op,
        "sensitivity": sens,
        "dense_flops_per_sample": dense_flops,
        "valid_flops_per_sample": valid_flops,
        "xla_flops_per_sample": xla,
        "variants": variants,
    }
    if args.checkpoint:
        ev = evaluate.PRESETS[preset]
        results["per_episode"] = per_episode(table, args.checkpoint, ev.bootstrap, ev.ci)
        e = results["per_episode"]
        print(
            f"  per episode ({e['episodes']} clean {e['split']} episodes, {e['steps']:.1f} steps on average): "
            + ", ".join(f"{m} {e[m]['energy_j']:.4g} J in {e[m]['seconds']:.4g} s" for m in core.MODES)
        )
    study = {"study": "chip", "task": task, "model": cfg.model, "preset": preset, "seed": seed}
    weights = "trained" if args.checkpoint else "initial"
    cli.finish(
        args, out, {**study, "weights": weights, "agent": cfg, "core": fitted}, {**results, "figures": ["layers.png"]}
    )


# its section of the results document (`experiments.report`): (title, command, what it measures)
REPORT = (
    "The chip model on kept weights",
    "python -m experiments.chip",
    "the SSE on one Thruster-V2 core, calibrated on the paper's measurement, and the operation "
    "accounting of every variant.",
)


def report_section(folder: Path, root: Path) -> list[str]:
    """A kept chip study (`experiments.chip`): the SSE's cycles, current and energy per
    sample on one core, dense (fitted to the paper's measurement) and event-driven (the
    prediction), and every variant's operations per navigation step."""
    config, c, r = markdown.load_study(folder)
    paper_, chip = r["paper"], r["chip"]
    rows = []
    for name, key, std in (
        ("cycles per sample", "cycles_per_sample", "cycles_std"),
        ("dynamic current", "current_ma", "current_std_ma"),
        ("dynamic energy per sample", "energy_j", "energy_std_j"),
    ):

        def cell(d):
            scale, unit = units(d[key], key)
            spread = d[std] if d[std] > 1e-9 * d[key] else 0.0  # float noise of identical repeats
            return f"{d[key] / scale:.4g} +- {spread / scale:.2g} {unit}"

        rows.append([name, cell(paper_), cell(chip["dense"]), cell(chip["event"])])
    variants = [
        [
            model,
            f"{v['dense_macs'] / 1e6:.2f} M",
            f"{v['effective_macs'] / 1e6:.2f} M",
            f"{v['effective_acs'] / 1e6:.2f} M",
            f"{v['energy_45nm_j'] * 1e6:.2f} uJ",
            f"{v['activation_sparsity']:.2f}",
            v.get("weights", "initial"),
        ]
        for model, v in r["variants"].items()
    ]
    ratio_cell = lambda row, side, key: (
        row[f"{side}_note"][:60] if row[f"{side}_{key}_ratio"] is None else f"{row[f'{side}_{key}_ratio']:.3f}x"
    )
    refits = [
        [
            f"`{row['assumption']}`",
            f"{row['low']} .. {row['high']} (nominal {row['nominal']})",
            f"{ratio_cell(row, 'low', 'cycles')} .. {ratio_cell(row, 'high', 'cycles')}",
            f"{ratio_cell(row, 'low', 'energy')} .. {ratio_cell(row, 'high', 'energy')}",
        ]
        for row in r["sensitivity"]["refit"]
    ]
    per_op = [
        [f"{row['chip']}: {row['quantity'].replace('_', ' ')}", f"{row['published_pj']:g} pJ"]
        + [
            "; ".join(
                f"{name.replace('_', ' ')} {o['pj']:,.0f} pJ (x{o['ratio']:.2f})" for name, o in row["ours"].items()
            )
        ]
        for row in r["energy_per_op"]["comparison"]
        if row["ours"]
    ]
    where = markdown.kept_at(folder, root)
    ratio = chip["dense"]["cycles_per_sample"] / chip["event"]["cycles_per_sample"]
    return [
        *markdown.study_head(
            folder,
            root,
            config,
            f"### {c['model']}'s SSE on {c['task']}, seed {c['seed']} (`{c['preset']}`, {c['weights']} weights)",
        ),
        "",
        f"Weights: {r['weights']}. Inputs: {r['repeats']} repeats x {r['batch']} rendered val views "
        "with their target tokens; the +- is the spread over the repeats (the paper's: its "
        f"measurement's). The core is fitted on the `paper` SSE (efficiency "
        f"{r['core']['efficiency']:.3f} of {r['core']['lanes']} lanes), so the paper-preset dense "
        "row matches the paper by construction; at another preset the rows are that SSE's. The "
        f"event mode takes {ratio:.1f}x fewer cycles at these spike rates. Dense FLOPs of this SSE "
        f"a sample: {r['dense_flops_per_sample'] / 1e9:.4g} G with full kernels, "
        f"{r['valid_flops_per_sample'] / 1e9:.4g} G without the padding taps, "
        f"{r['xla_flops_per_sample'] / 1e9:.4g} G by XLA's cost analysis (which adds the element-wise ops).",
        "",
        *markdown.table(["", "paper (measured)", "model, dense", "model, event (prediction)"], rows),
        "",
        *_per_episode_lines(r.get("per_episode")),
        "Every variant's navigation step (encoder, core, heads) on 8 views, counted by `hw.accounting` "
        "(effective MACs at the measured activity, ACs for binary inputs, 45 nm energy):",
        "",
        *markdown.table(
            [
                "variant",
                "dense MACs",
                "effective MACs",
                "effective ACs",
                "45 nm energy",
                "activation sparsity",
                "weights",
            ],
            variants,
        ),
        "",
        "The core's dynamic energy per operation (5 V) beside published figures of other chips "
        "(`hw.reference`; ours over theirs in brackets):",
        "",
        *markdown.table(["published figure", "published", "this core"], per_op),
        "",
        "The event-mode prediction's sensitivity: each assumed constant varied over its range, the "
        "two fitted constants refitted to the paper's measurement each time (`hw.sensitivity`); "
        "cycles and energy per sample relative to the nominal prediction:",
        "",
        *markdown.table(["constant", "range", "cycles per sample", "energy per sample"], refits),
        "",
        f"![the SSE per layer on one core](../{where}/{r['figures'][0]})",
        "",
    ]


def _per_episode_lines(e: dict | None) -> list[str]:
    """The report's lines on a decision's and an episode's cost (none without a run)."""
    if e is None:
        return []
    lo, hi = e["steps_ci"]
    cost = lambda m: (
        f"{m}: {e[m]['energy_j']:.4g} J and {e[m]['cycles'] / 1e9:.4g} G cycles ({e[m]['seconds']:.4g} s) an episode"
    )
    return [
        f"An episode: the run's {e['episodes']} clean {e['split']} episodes last {e['steps']:.1f} "
        f"[{lo:.1f}, {hi:.1f}] steps on average, one SSE pass a decision; {cost('dense')}; {cost('event')}.",
        "",
    ]


def _print_per_op(e: dict) -> None:
    m, w = e["marginal_pj"], e["workload_pj"]
    print("  energy per operation, pJ (dynamic, 5 V; marginal from the fitted constants | all-in over this graph):")
    print(
        f"    dense MAC {m['mac_pj']:.0f} | {w['dense']['per_synaptic_op_pj']:.0f};  "
        f"event accumulate {m['accumulate_pj']:.0f} | per spike synaptic op "
        f"{w['event']['per_spike_synaptic_op_pj']:.0f} (decode {m['decode_per_event_pj']:.0f} per event);  "
        f"neuron update {m['neuron_update_pj']:.0f} | {w['event']['per_neuron_update_pj']:.0f}"
    )
    print("  beside published figures (ratio = ours / published; definitions in results.json):")
    for row in e["comparison"]:
        ours = ", ".join(f"{k} x{v['ratio']:.3g}" for k, v in row["ours"].items()) or "no counterpart in the model"
        print(f"    {row['chip']:<30s} {row['quantity']:<16s} {row['published_pj']:>7.1f} pJ  {ours}")
    for source in dict.fromkeys((r["chip"], r["evidence"], r["process"], r["source"]) for r in e["comparison"]):
        print("    {}: {}, {}; {}".format(*source))


def _print_sensitivity(rows: list[dict]) -> None:
    print(
        "  event-mode prediction per sample under each assumption, one at a time (efficiency and "
        "i_compute refitted to the paper's measurement each time):"
    )
    print(
        f"    {'assumption':<26s} {'nominal':>8s} {'low':>7s} {'high':>7s}  {'cycles low/high':>22s}  "
        f"{'energy low/high':>22s}  ratio to nominal (cycles; energy)"
    )
    for r in rows:

        def side(s, key, scale, unit):
            return "no fit" if r[f"{s}_cycles"] is None else f"{r[f'{s}_{key}'] / scale:.3f}{unit}"

        ratio = lambda s, k: "-" if r[f"{s}_{k}_ratio"] is None else f"{r[f'{s}_{k}_ratio']:.3f}"
        cyc = f"{side('low', 'cycles', 1e6, 'M')} / {side('high', 'cycles', 1e6, 'M')}"
        en = f"{side('low', 'energy_j', 1e-3, 'mJ')} / {side('high', 'energy_j', 1e-3, 'mJ')}"
        print(
            f"    {r['assumption']:<26s} {r['nominal']:>8g} {r['low']:>7g} {r['high']:>7g}  {cyc:>22s}  {en:>22s}  "
            f"{ratio('low', 'cycles')}/{ratio('high', 'cycles')}; {ratio('low', 'energy')}/{ratio('high', 'energy')}"
        )


def units(value: float, key: str) -> tuple[float, str]:
    if key == "cycles_per_sample":
        return (1e9, "G") if value >= 1e8 else (1e6, "M")
    if key == "energy_j":
        return (1.0, "J") if value >= 0.1 else (1e-3, "mJ")
    return 1.0, "mA"


def _bar_chart(rows, path, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    big = [r for r in rows if r["kind"] in ("conv", "matmul")]
    x = np.arange(len(big))
    fig, ax = plt.subplots(2, 1, figsize=(max(8, len(big) * 0.45), 6), sharex=True)
    ax[0].bar(x - 0.2, [r["dense_cycles"] / 1e6 for r in big], 0.4, label="dense")
    ax[0].bar(x + 0.2, [r["event_cycles"] / 1e6 for r in big], 0.4, label="event")
    ax[0].set(ylabel="M cycles / sample", title=title)
    ax[0].legend()
    colours = ["tab:orange" if r["binary_input"] else "tab:gray" for r in big]
    ax[1].bar(x, [r["input_spike_rate"] for r in big], color=colours)
    ax[1].set(ylabel="input nonzero rate\n(orange: spikes)")
    ax[1].set_xticks(x, [r["layer"].split("/")[-1] for r in big], rotation=70, fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    cli.main_guard(main)
