"""The paper's Proposition 1, measured: along paired clean and corrupted streams over the
same physical states, how often the bound certifies spike preservation, how often the
spikes were in fact preserved, and the logit change beside its bound.

    python -m experiments.robustness --task objectnav [--corruptions speckle_noise ...] [--json]

The agent (a trained SpikingNav run, found in runs/ or trained first) acts on the clean
stream; the corrupted view of each state is fed to a second copy of the SPN. Writes
results.json, robustness.csv (per corruption) and budget.png (budget and margin over
time in one episode, per corruption); `python -m experiments.keep OUT` keeps them.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path

import jax
import numpy as np

from envs import corruptions
from envs.episodes import eval_set
from experiments.common import cli, figures, markdown, navigation
from spikenav_jax import presets, run_config
from spikenav_jax.evaluation import evaluate, robustness

STEPS = presets.ROBUSTNESS_STEPS  # steps followed per episode


def main():
    p = cli.parser("robustness", __doc__.splitlines()[0])
    p.add_argument("--task", choices=("pointnav", "objectnav"), default="objectnav")
    p.add_argument("--model", choices=("spikingnav", "spn_only"), default="spikingnav")
    p.add_argument("--corruptions", nargs="+", default=list(corruptions.ALL))
    args = p.parse_args()
    bad = [c for c in args.corruptions if c not in corruptions.ALL]
    if bad:
        raise cli.UsageError(f"--corruptions: {bad[0]!r} is not one of {corruptions.ALL}")
    preset = cli.resolve_preset(args)
    out = args.out or cli.default_out("robustness", args.task, args.model, preset, f"seed{args.seed}")
    run_dir = cli.default_out(args.task, args.model, preset, f"seed{args.seed}")
    trained = navigation.train_agent(run_config.resolve(args.task, args.model, preset, args.seed), run_dir, resume=True)
    eval_cfg = evaluate.PRESETS[preset]
    pool = evaluate.subset(eval_set(trained.env_cfg, "val"), eval_cfg.episodes_per_scene)
    core, heads = trained.params["core"], trained.params["heads"]["actor"]["kernel"]
    paired = functools.partial(robustness.paired_run, floor=trained.agent_cfg.membrane_floor)
    pairs = jax.jit(jax.vmap(paired, in_axes=(None, None, None, 1, 1, None, None), out_axes=1))

    input_norm = float(robustness.operator_norm(core["w_r"]))
    table, traces = {}, {}
    for cond in args.corruptions:
        streams = robustness.sensory_streams(
            trained.agent_cfg,
            trained.params,
            trained.frozen,
            trained.env_cfg,
            pool,
            cond,
            STEPS[preset],
            jax.random.PRNGKey(20_000 + args.seed),
        )
        res = {
            k: np.asarray(v)
            for k, v in pairs(
                core["w_r"],
                core["w_h"],
                heads,
                streams["r"],
                streams["r_hat"],
                trained.agent_cfg.leak,
                trained.agent_cfg.threshold,
            ).items()
        }
        alive = np.asarray(streams["alive"])
        cert, pres = res["certified"] & alive, res["preserved"] & alive
        # which term breaks the certificate: the new input's deviation alone, or what the
        # recurrence carries over from before (the input term under the margin, the budget not)
        input_breaks = (res["input_term"] >= res["margin"]) & alive
        recurrent_breaks = (res["input_term"] < res["margin"]) & (res["budget"] >= res["margin"]) & alive
        table[cond] = {
            "steps": int(alive.sum()),
            "certified": float(cert.sum() / alive.sum()),
            "preserved": float(pres.sum() / alive.sum()),
            "certified_but_flipped": int((cert & ~res["preserved"]).sum()),
            "budget_median": float(np.median(res["budget"][alive])),
            "margin_median": float(np.median(res["margin"][alive])),
            "logit_change_median": float(np.median(res["logit_change"][alive])),
            "logit_bound_median": float(np.median(res["logit_bound"][alive])),
            "bound_violations": int((cert & (res["logit_change"] > res["logit_bound"] * (1 + 1e-5) + 1e-6)).sum()),
            "input_term_median": float(np.median(res["input_term"][alive])),
            "recurrent_term_median": float(np.median(res["recurrent_term"][alive])),
            "input_alone_breaks": float(input_breaks.sum() / alive.sum()),
            "recurrent_breaks": float(recurrent_breaks.sum() / alive.sum()),
            "input_change_median": float(np.median(res["input_change"][alive])),
            # the SSE output change under which the input term stays below the step's margin
            "input_change_needed_median": float(np.median(res["margin"][alive] / input_norm)),
        }
        first = alive[:, 0]
        traces[cond] = {k: res[k][first, 0].tolist() for k in ("budget", "margin", "preserved")}
        print(
            f"  {cond:<14} certified {table[cond]['certified']:.3f}  preserved {table[cond]['preserved']:.3f}  "
            f"median B {table[cond]['budget_median']:.3g}  median m {table[cond]['margin_median']:.3g}  "
            f"input term alone over m {table[cond]['input_alone_breaks']:.3f}"
        )

    out.mkdir(parents=True, exist_ok=True)
    fields = list(next(iter(table.values())))
    cli.write_csv(
        out / "robustness.csv", ["corruption", *fields], [[c, *(row[k] for k in fields)] for c, row in table.items()]
    )
    _plot(traces, out / "budget.png", f"Proposition 1 along one {args.task} episode ({args.model}, {preset})")
    norms = {
        "state_norm": float(robustness.state_norm(core["w_h"], trained.agent_cfg.leak)),
        "head_norm": float(robustness.operator_norm(heads)),
        "input_norm": input_norm,
    }
    print(
        f"  ||leak I + W_h|| = {norms['state_norm']:.3g} (the budget grows by this factor per step), "
        f"||W_pi|| = {norms['head_norm']:.3g}"
    )
    results = {
        "task": args.task,
        "model": args.model,
        "preset": preset,
        "run": str(run_dir),
        **norms,
        "episodes": int(pool.episode_id.shape[0]),
        "steps_per_episode": STEPS[preset],
        "per_corruption": table,
        "trace_episode_0": traces,
        "figures": ["budget.png"],
    }
    study = {"study": "robustness", "task": args.task, "model": args.model, "preset": preset, "seed": args.seed}
    config = {**study, "weights": trained.fingerprint, "agent": trained.agent_cfg, "eval": eval_cfg}
    cli.finish(args, out, config, results)


# its section of the results document (`experiments.report`): (title, command, what it measures)
REPORT = (
    "Proposition 1 on the trained agents",
    "python -m experiments.robustness",
    "along paired clean and corrupted streams over the same physical states, how often the bound "
    "certifies spike preservation and how often the spikes were in fact preserved.",
)


def report_section(folder: Path, root: Path) -> list[str]:
    """A kept Proposition 1 study (`experiments.robustness`): per corruption, the steps the
    bound certifies and those whose spikes were in fact preserved, the median budget and
    margin, the logit change beside its bound; the state norm the budget grows by."""
    config, c, r = markdown.load_study(folder)
    g = lambda v: f"{v:.3g}" if math.isfinite(v) else "above float32's range"
    rows = [
        [
            cond,
            f"{t['steps']:,}",
            f"{t['certified']:.3f}",
            f"{t['preserved']:.3f}",
            str(t["certified_but_flipped"]),
            *(g(t[k]) for k in ("budget_median", "margin_median", "logit_change_median", "logit_bound_median")),
            str(t["bound_violations"]),
        ]
        for cond, t in r["per_corruption"].items()
    ]
    header = [
        "corruption",
        "steps",
        "certified",
        "preserved",
        "certified, spikes changed",
        "median budget B",
        "median margin m",
        "median logit change",
        "median logit bound",
        "bound violated",
    ]
    where = markdown.kept_at(folder, root)
    terms = [
        [
            cond,
            g(t["input_term_median"]),
            g(t["recurrent_term_median"]),
            f"{t['input_alone_breaks']:.3f}",
            f"{t['recurrent_breaks']:.3f}",
            g(t["input_change_median"]),
            g(t["input_change_needed_median"]),
        ]
        for cond, t in r["per_corruption"].items()
        if "input_term_median" in t  # recorded since the split was
    ]
    split = []
    if terms:
        split = [
            "What breaks the certificate, per step: the budget's input term ||W_r (r^_t - r_t)|| "
            "and its recurrent term ||leak I + W_h|| B_{t-1} (infinity norms of row vectors, x @ W: "
            "a matrix's largest column sum); the fraction of steps whose input term alone reaches "
            "the margin, and of those where it does not but the budget does (the recurrence breaks "
            f"it); the SSE's output change ||r^_t - r_t|| beside the change m_t / ||W_r|| "
            f"(||W_r|| = {r['input_norm']:.3g}) under which the input term would stay below the margin.",
            "",
            *markdown.table(
                [
                    "corruption",
                    "median input term",
                    "median recurrent term",
                    "input term alone over m",
                    "recurrence breaks it",
                    "median SSE output change",
                    "median change that would hold",
                ],
                terms,
            ),
            "",
        ]
    return [
        *markdown.study_head(
            folder, root, config, f"### {c['task']}, {c['model']}, seed {c['seed']} (`{c['preset']}`)"
        ),
        "",
        f"The trained agent (weights {c['weights']}) acts on the clean stream of {r['episodes']} "
        f"{c['eval']['split']} episodes for up to {r['steps_per_episode']} steps; a second copy of "
        "its SPN is fed the corrupted view of each state. A step is certified when the bound "
        "guarantees that every SPN spike is the clean stream's, preserved when every spike was. "
        f"||leak I + W_h||_inf = {r['state_norm']:.3g} (the budget grows by this factor a step), "
        f"||W_pi|| = {r['head_norm']:.3g}.",
        "",
        *markdown.table(header, rows),
        "",
        *split,
        f"![budget and margin along one episode](../{where}/{r['figures'][0]})",
        "",
    ]


def _plot(traces, path, title):
    import matplotlib.pyplot as plt  # experiments.common.figures has set the Agg backend

    fig, axes = plt.subplots(1, len(traces), figsize=(3.2 * len(traces), 3), squeeze=False, sharey=True)
    for ax, (cond, tr) in zip(axes[0], traces.items()):
        t = np.arange(len(tr["budget"]))
        ax.semilogy(t, np.maximum(tr["budget"], 1e-8), label="budget B")
        ax.semilogy(t, np.maximum(tr["margin"], 1e-8), label="margin m")
        flips = t[~np.asarray(tr["preserved"], bool)]
        ax.plot(flips, np.full(len(flips), 1e-7), "rx", ms=4, label="spikes changed")
        ax.set(title=cond, xlabel="step")
    axes[0][0].legend(fontsize=7)
    figures.save(fig, path, title)


if __name__ == "__main__":
    cli.main_guard(main)
