"""The navigation runs' figures: the training curve and SR/SPL per corruption."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _smooth(steps, values, weights, window: int):
    """Episode-weighted moving average over `window` updates (None where no episode ended)."""
    v = np.array([0.0 if x is None else x for x in values]) * weights
    w = np.convolve(weights, np.ones(window), "same")
    s = np.convolve(v, np.ones(window), "same")
    return np.where(w > 0, s / np.maximum(w, 1e-9), np.nan)


def training_curve(curve: list[dict], path: Path, title: str) -> None:
    steps = np.array([r["steps"] for r in curve])
    eps = np.array([r["episodes"] for r in curve], float)
    window = max(1, len(curve) // 20)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.4))
    axes[0].plot(steps, _smooth(steps, [r["success"] for r in curve], eps, window), label="SR")
    axes[0].plot(steps, _smooth(steps, [r["spl"] for r in curve], eps, window), label="SPL")
    axes[0].set(xlabel="env steps", ylabel="training episodes", ylim=(0, 1), title="success")
    axes[0].legend()
    axes[1].plot(steps, _smooth(steps, [r["return"] for r in curve], eps, window))
    axes[1].set(xlabel="env steps", title="episode return")
    axes[2].plot(steps, [r["entropy"] for r in curve], label="entropy")
    axes[2].plot(steps, [r["value_loss"] for r in curve], label="value loss")
    axes[2].set(xlabel="env steps", title="PPO")
    axes[2].legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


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
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
