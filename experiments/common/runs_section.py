"""The kept runs' own tables: one per kept run, and a variant's paired comparison with its default run."""

from __future__ import annotations

import json
from pathlib import Path

from envs import corruptions
from experiments import keep
from experiments.common import job_results, markdown, paired
from spikenav_jax.training import checkpoints

# fields added to a config after runs were kept, with the value a run made before them had
ADDED_OFF = {part: checkpoints.ADDED_OFF[part] for part in ("agent", "ppo", "env.task")}
# two runs whose config.json files agree: the code differs, or the backbone (which the
# main job's config.json records since the pretraining became a part of RunConfig)
NOTHING_RECORDED = (
    "nothing in config.json (the code differs, or the backbone, which older config.json files do not name)"
)


def run_section(folder: Path, results: job_results.JobResults, config: dict, root: Path) -> list[str]:
    """One kept run: where it came from, then a table of every condition and baseline."""
    ppo_cfg, prov = config["config"]["ppo"], config.get("provenance", {})
    recipe = ppo_cfg.get("recipe", "ppo")
    if recipe != "ppo":
        recipe += f" (expert {ppo_cfg.get('expert', 'shortest')})"
    timings = results.timings
    minutes = lambda key: f"{timings[key] / 60:.0f} min" if key in timings else "?"
    baselines = f"baselines {minutes('baselines_s')}" if results.baselines else "no baselines (--no-baselines)"
    world = "" if results.world == "standard" else f" ({results.world} world)"
    title = f"### {results.task}{world}, {results.model}, seed {results.seed} (`{results.preset}`)"
    where = (
        f"Kept in `{markdown.kept_at(folder, root)}`; {markdown.provenance(prov)}. Recipe {recipe}, "
        f"{results.env_steps:,} env steps; training {minutes('train_s')}, evaluation "
        f"{minutes('eval_s')}, {baselines}. {results.split} split, "
        f"{'greedy' if results.greedy else 'sampled'} actions, "
        f"{results.eval['clean'].episodes} episodes, 95% CIs (SR: Wilson; SPL and the "
        f"average: bootstrap)."
    )
    rows = []
    test = results.test  # the figures to report (val is where choices are made); {} in older records
    cells = lambda val, held: [markdown.cell(r, m) for r in ((val, held) if test else (val,)) for m in ("sr", "spl")]
    for cond in ("clean", *corruptions.ALL, "avg"):
        if cond in results.eval:
            name = "average of the seven" if cond == "avg" else cond
            rows.append([name, *cells(results.eval[cond], test.get(cond))])
    for name, row in results.baselines.items():
        rows.append([f"[{name} agent, clean]", *cells(row, results.test_baselines.get(name))])
    if test:
        greedy = results.test_greedy.get("clean")
        rows.append(["clean, argmax actions", "", "", markdown.cell(greedy, "sr"), markdown.cell(greedy, "spl")])
        header = ["condition", "val SR", "val SPL", "test SR", "test SPL"]
    else:
        header = ["condition", "SR", "SPL"]
    out = [title, "", where, "", *markdown.table(header, rows), ""]
    if results.val_curve:
        scores = [(r, job_results.Score.from_json(r)) for r in results.val_curve]
        out += [
            "The params kept during training (milestones), each evaluated clean on the same episodes:",
            "",
            *markdown.table(
                ["update", "env steps", "SR", "SPL"],
                [
                    [str(r["update"]), f"{r['steps']:,}", markdown.cell(sc, "sr"), markdown.cell(sc, "spl")]
                    for r, sc in scores
                ],
            ),
            "",
        ]
    return out


def paired_section(folder: Path, config: dict, default: keep.Kept | None, root: Path) -> list[str]:
    """A variant run set against the default run of its task, model, preset and seed:
    the config fields they differ in and each condition's SR and SPL difference, paired
    over the episodes both played (the test split where both have it, `paired.reported`)."""
    if default is None:
        return ["No default run of this task, model, preset and seed is kept to compare with.", ""]
    ref_folder, _, ref_config = default
    split, (mine, ref) = paired.reported(*(json.loads((f / "episodes.json").read_text()) for f in (folder, ref_folder)))
    where = f"`{root.name}/{ref_folder.relative_to(root)}`"
    if mine["episode_id"] != ref["episode_id"]:
        return [f"Played other episodes than the default run ({where}): no paired comparison.", ""]
    changes, unrecorded = config_changes(config, ref_config)
    changes = changes or [NOTHING_RECORDED]
    groups = sorted({k.split(".")[0] for k in unrecorded})
    unknown = (
        f" Recorded by one of the two config.json files only, so not compared: {', '.join(groups)}." if groups else ""
    )
    resamples, level = config["config"]["eval"]["bootstrap"], config["config"]["eval"]["ci"]
    rows = []
    for cond in ("clean", *corruptions.ALL, "avg"):
        metrics = {m: (cond, m) for m in ("success", "spl")}
        tests = paired.compare(mine["runs"], ref["runs"], resamples, level, metrics)
        if tests:
            name = "average of the seven" if cond == "avg" else cond
            sr, spl = tests["success"], tests["spl"]
            rows.append([name, markdown.signed(sr), f"{sr['p']:.4f}", markdown.signed(spl), f"{spl['p']:.4f}"])
    header = ["condition", "SR difference", "p", "SPL difference", "p"]
    return [
        f"Against the default run ({where}), which it differs from in: {'; '.join(changes)}.{unknown} "
        f"Paired over the {len(mine['episode_id'])} {split} episodes both played: the mean difference "
        f"(this run minus the default), its paired bootstrap {level:.0%} CI and a sign-flip "
        "randomisation p-value.",
        "",
        *markdown.table(header, rows),
        "",
    ]


def config_changes(config: dict, reference: dict) -> tuple[list[str], list[str]]:
    """(changes, unrecorded): each config field (dotted) in which a run's config.json
    differs from a reference run's, as "name = value", a field one of them predates
    reading as its ADDED_OFF value; and the fields without one that only one of them
    records (what config.json came to record later, such as the pretraining), which
    cannot be compared."""
    off = {f"{part}.{k}": list(v) if isinstance(v, tuple) else v for part, t in ADDED_OFF.items() for k, v in t.items()}
    off["world"] = "standard"  # recorded since worlds exist: a record without it ran in the standard one
    a, b = _flat(config["config"]), _flat(reference["config"])
    keys = sorted(set(a) | set(b))
    unrecorded = [k for k in keys if (k in a) != (k in b) and k not in off]
    value = lambda flat, k: flat.get(k, off.get(k))
    changes = [f"{k} = {json.dumps(value(a, k))}" for k in keys if k not in unrecorded and value(a, k) != value(b, k)]
    return changes, unrecorded


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = list(v) if isinstance(v, tuple) else v
    return out
