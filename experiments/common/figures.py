"""The figures of the runs and the studies: training curve, SR/SPL per corruption, the
sweep's heatmaps, the retention lines, the ablation bars."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def save(fig, path: Path, title: str | None = None, fontsize: int = 10, dpi: int = 110) -> None:
    """Titles, lays out (unless the figure brought its own layout engine), writes and
    closes a figure."""
    if title is not None:
        fig.suptitle(title, fontsize=fontsize)
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def _smooth(steps, values, weights, window: int):
    """Episode-weighted moving average over `window` updates (None where no episode ended)."""
    v = np.array([0.0 if x is None else x for x in values]) * weights
    w = np.convolve(weights, np.ones(window), "same")
    s = np.convolve(v, np.ones(window), "same")
    return np.where(w > 0, s / np.maximum(w, 1e-9), np.nan)


def training_curve(curve: list[dict], path: Path, title: str, val_curve: list[dict] = ()) -> None:
    """SR and SPL of the training episodes (with `val_curve`, the milestones' clean
    evaluation SR with its CI too), the return, the entropy and the value loss."""
    steps = np.array([r["steps"] for r in curve])
    eps = np.array([r["episodes"] for r in curve], float)
    window = max(1, len(curve) // 20)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.4))
    axes[0].plot(steps, _smooth(steps, [r["success"] for r in curve], eps, window), label="SR")
    axes[0].plot(steps, _smooth(steps, [r["spl"] for r in curve], eps, window), label="SPL")
    if val_curve:
        x = np.array([r["steps"] for r in val_curve])
        sr = np.array([r["sr"] for r in val_curve])
        lo, hi = (np.array([r["sr_ci"][i] for r in val_curve]) for i in (0, 1))
        axes[0].errorbar(x, sr, yerr=[sr - lo, hi - sr], fmt="o-", ms=3, capsize=2, label="SR, evaluation (clean)")
    axes[0].set(xlabel="env steps", ylabel="training episodes", ylim=(0, 1), title="success")
    axes[0].legend()
    axes[1].plot(steps, _smooth(steps, [r["return"] for r in curve], eps, window))
    axes[1].set(xlabel="env steps", title="episode return")
    axes[2].plot(steps, [r["entropy"] for r in curve], label="entropy")
    axes[2].plot(steps, [r["value_loss"] for r in curve], label="value loss")
    axes[2].set(xlabel="env steps", title="PPO")
    axes[2].legend()
    save(fig, path, title, dpi=110)


def robustness(table: dict, baselines: dict, path: Path, title: str) -> None:
    """Bars of SR and SPL per condition with 95% CIs; baselines (clean) as lines."""
    conds = [c for c in table if c != "avg"] + (["avg"] if "avg" in table else [])
    x = np.arange(len(conds))
    fig, axes = plt.subplots(1, 2, figsize=(13, 3.8))
    for ax, metric in zip(axes, ("sr", "spl")):
        mean = np.array([table[c][metric] for c in conds])
        lo = np.array([table[c][f"{metric}_ci"][0] for c in conds])
        hi = np.array([table[c][f"{metric}_ci"][1] for c in conds])
        colours = ["tab:green" if c == "clean" else "tab:gray" if c == "avg" else "tab:blue" for c in conds]
        ax.bar(x, mean, yerr=[mean - lo, hi - mean], color=colours, capsize=3)
        for (name, row), style in zip(baselines.items(), ("--", ":", "-.")):
            ax.axhline(row[metric], color="tab:red", ls=style, lw=1, label=f"{name} (clean)")
        ax.set_xticks(x, [c.replace("_", "\n") for c in conds], fontsize=8)
        ax.set(ylabel=metric.upper(), ylim=(0, 1))
        if baselines:
            ax.legend(fontsize=8)
    save(fig, path, title, dpi=110)


def sweep_heatmaps(mats: dict, titles: dict, leaks, thresholds, path: Path, title: str) -> None:
    """One annotated heatmap per metric over the (leak, threshold) grid; None cells read n/a."""
    fig, axes = plt.subplots(1, len(mats), figsize=(4.2 * len(mats), 3.6))
    for ax, m in zip(axes, mats):
        grid = np.array([[np.nan if v is None else v for v in row] for row in mats[m]], float)
        im = ax.imshow(grid, cmap="viridis", origin="lower", aspect="auto")
        for i in range(len(leaks)):
            for j in range(len(thresholds)):
                missing = np.isnan(grid[i, j])
                ax.text(
                    j,
                    i,
                    "n/a" if missing else f"{grid[i, j]:.2f}",
                    ha="center",
                    va="center",
                    color="k" if missing else "w",
                    fontsize=9,
                )
        ax.set_xticks(range(len(thresholds)), [f"{t:g}" for t in thresholds])
        ax.set_yticks(range(len(leaks)), [f"{v:g}" for v in leaks])
        ax.set_xlabel("threshold")
        ax.set_ylabel("leak")
        ax.set_title(titles[m], fontsize=10)
        fig.colorbar(im, ax=ax, fraction=0.046)
    save(fig, path, title, dpi=110)


def retention_bars(tasks: dict, paper: dict, path: Path, title: str) -> None:
    """R_ret of the ANN and SNN sides with CI bars, per group: recognition (the backbones
    of each task's runs, drawn once where tasks share them) and each task's navigation;
    the paper's bars (`paper`: {"recognition" or task: {kind: percent}}) hatched beside."""
    names = {task: tuple(t["rows"][k]["backbone"] for k in ("ann", "snn")) for task, t in tasks.items()}
    groups, seen = [], set()  # (label, the task's results, part, the paper's bars)
    for task, t in tasks.items():
        if names[task] not in seen:
            seen.add(names[task])
            label = "Recognition" + (f"\n({task}'s backbones)" if len(set(names.values())) > 1 else "")
            groups.append((label, t, "recognition", paper.get("recognition", {})))
    groups += [(f"Navigation\n({task})", t, "navigation", paper.get(task, {})) for task, t in tasks.items()]
    fig, ax = plt.subplots(figsize=(1.9 * len(groups) + 1.5, 3.8))
    width = 0.2
    for g, (_, t, part, theirs) in enumerate(groups):
        bars = [(kind, colour, mine) for kind, colour in (("ann", "tab:blue"), ("snn", "tab:red"))
                for mine in (True, False) if mine or kind in theirs]  # fmt: skip
        for i, (kind, colour, mine) in enumerate(bars):
            x = g + (i - (len(bars) - 1) / 2) * width
            name = f"{kind.upper()} ({t['rows'][kind]['model']})" + ("" if mine else ", paper")
            if not mine:
                ax.bar(x, theirs[kind] / 100, width, color="white", edgecolor=colour, hatch="//", label=name)
                continue
            r = t["rows"][kind][part]
            y = np.nan if r["retention"] is None else r["retention"]
            lo, hi = r["retention_ci"]
            err = [[0.0 if lo is None else y - lo], [0.0 if hi is None else hi - y]]
            ax.bar(x, y, width, yerr=err, capsize=3, color=colour, label=name)
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles))  # one legend entry a kind of bar
    ax.legend(unique.values(), unique.keys(), fontsize=7)
    ax.set_xticks(range(len(groups)), [label for label, _, _, _ in groups], fontsize=8)
    ax.set_ylabel("retention  P_corrupted / P_clean")
    ax.axhline(1.0, color="grey", lw=0.5, ls=":")
    ax.set_title(title, fontsize=9)
    save(fig, path, dpi=120)


def ablation_bars(table: dict, path: Path, title: str) -> None:
    """Clean and corruption-averaged SR and SPL of each model, with CI bars."""
    models = list(table)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, metric in zip(axes, ("sr", "spl")):
        for k, (cond, colour) in enumerate((("clean", "tab:green"), ("avg", "tab:purple"))):
            ys = [table[m][cond][metric] for m in models]
            err = np.array(
                [
                    [y - table[m][cond][f"{metric}_ci"][0], table[m][cond][f"{metric}_ci"][1] - y]
                    for m, y in zip(models, ys)
                ]
            ).T
            ax.bar(
                np.arange(len(models)) + (k - 0.5) * 0.38,
                ys,
                0.38,
                yerr=err,
                capsize=3,
                color=colour,
                label="clean" if cond == "clean" else "corrupted (avg of 7)",
            )
        ax.set_xticks(range(len(models)), models, fontsize=8)
        ax.set_ylabel(metric.upper())
        ax.legend(fontsize=8)
    save(fig, path, title, fontsize=10, dpi=120)


def recipe_curves(rows: list[dict], path: Path, title: str) -> None:
    """Clean val SR (95% CI band) of each recipe against env steps and training minutes."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for recipe in dict.fromkeys(r["recipe"] for r in rows):
        mine = [r for r in rows if r["recipe"] == recipe]
        sr = np.array([r["sr"] for r in mine])
        lo, hi = np.array([r["sr_ci"][0] for r in mine]), np.array([r["sr_ci"][1] for r in mine])
        for ax, x in zip(axes, (np.array([r["steps"] for r in mine]), np.array([r["train_min"] for r in mine]))):
            ax.plot(x, sr, marker="o", label=recipe)
            ax.fill_between(x, lo, hi, alpha=0.2)
    # SR's scale up to the highest CI bound (rounded up to 0.05), so that low curves read
    top = min(1.0, max(0.1, np.ceil(20 * max(r["sr_ci"][1] for r in rows)) / 20))
    axes[0].set(xlabel="env steps", ylabel="SR (val, clean)", ylim=(0, top))
    axes[1].set(xlabel="training minutes", ylim=(0, top))
    axes[0].legend()
    save(fig, path, title)
