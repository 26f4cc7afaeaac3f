"""The qualitative figure: one val episode of a trained SpikingNav under a corruption, its
top-down trajectory beside a strip of the corrupted frames it saw, and a GIF.

    python -m experiments.qualitative --corruption speckle_noise [--task objectnav] [--episode 0]

The agent is the main job's run (runs/{task}/{model}_{preset}_seed{seed}/, trained first
where missing). Writes qualitative.png, episode.gif (clean | corrupted view, side by side,
each step) and results.json (the episode's metrics and path).
"""

from __future__ import annotations

import jax
import numpy as np

from envs import catalog, tasks
from envs.episodes import eval_set, take
from experiments import cli, figures, navigation, show_env
from spikenav_jax import evaluate, run_config

FRAMES = 8  # frames in the strip


def strip_steps(n: int, k: int = FRAMES) -> list[int]:
    """k step indices spread evenly over an episode of n steps (first and last included)."""
    return sorted(set(np.linspace(0, n - 1, min(k, n)).round().astype(int).tolist()))


def figure(ep, tr: dict, env_cfg, condition: str, path, title: str) -> None:
    import matplotlib.pyplot as plt  # experiments.figures has set the Agg backend

    picks = strip_steps(len(tr["action"]))
    cols = 4
    rows = -(-len(picks) // cols)
    fig = plt.figure(figsize=(5 + 2.2 * cols, 2.3 * max(2, rows) + 0.6))
    grid = fig.add_gridspec(max(2, rows), cols + 2)
    ax = fig.add_subplot(grid[:, :2])
    show_env.draw_map(ax, ep.scene, ep, tr["pos"], env_cfg)
    ax.plot(*tr["pos"][-1], "o", color="tab:blue", mec="k", ms=7)
    for t in picks:
        ax.annotate(str(t), tr["pos"][t], fontsize=6, color="navy")
    m = tr["metrics"]
    goal = catalog.CATEGORIES[int(ep.goal_cat)] if int(ep.goal_cat) >= 0 else "the goal (X)"
    ax.set_title(
        f"to {goal}: {'success' if m['success'] else 'failure'}, SPL {m['spl']:.2f}, {len(tr['action'])} steps",
        fontsize=9,
    )
    for i, t in enumerate(picks):
        a = fig.add_subplot(grid[i // cols, 2 + i % cols])
        a.imshow(tr["seen"][t])
        a.set_title(f"step {t}: {tasks.ACTION_NAMES[int(tr['action'][t])]}", fontsize=7)
        a.set_xticks([])
        a.set_yticks([])
    figures.save(fig, path, f"{title} under {condition}")


def main():
    p = cli.parser("qualitative", __doc__.splitlines()[0])
    p.add_argument("--corruption", choices=evaluate.CONDITIONS, default="speckle_noise")
    p.add_argument("--task", choices=("objectnav", "pointnav"), default="objectnav")
    p.add_argument("--model", choices=("spikingnav", "annnav", "sse_only", "spn_only", "lif_gru"), default="spikingnav")
    p.add_argument("--episode", type=int, default=0, help="index into the evaluation episodes")
    args = p.parse_args()
    preset = cli.resolve_preset(args)
    eval_cfg = evaluate.PRESETS[preset]
    out = args.out or cli.default_out("qualitative", args.task, args.model, args.corruption, preset, f"seed{args.seed}")
    run = run_config.resolve(args.task, args.model, preset, args.seed)
    trained = navigation.train_agent(run, navigation.run_path(args.task, args.model, preset, args.seed), resume=True)
    pool = evaluate.subset(eval_set(trained.env_cfg, eval_cfg.split), eval_cfg.episodes_per_scene)
    n = int(pool.episode_id.shape[0])
    if not 0 <= args.episode < n:
        raise cli.UsageError(f"--episode must be in [0, {n - 1}] (the {eval_cfg.split} episodes), got {args.episode}")
    ep = take(pool, args.episode)
    policy = evaluate.trained_policy(trained.agent_cfg, trained.params, trained.frozen, eval_cfg.greedy)
    tr = evaluate.trace(
        policy, trained.env_cfg, ep, args.corruption, jax.random.PRNGKey(40_000 + args.seed), eval_cfg.severity
    )
    out.mkdir(parents=True, exist_ok=True)
    title = f"{args.model} on {args.task} ({preset}, seed {args.seed}), {eval_cfg.split} episode {args.episode}"
    figure(ep, tr, trained.env_cfg, args.corruption, out / "qualitative.png", title)
    scale = max(1, 224 // trained.env_cfg.camera.width)
    show_env.gif(np.concatenate([tr["clean"], tr["seen"]], axis=2), out / "episode.gif", scale)
    m = tr["metrics"]
    print(
        f"{args.model} under {args.corruption}: {len(tr['action'])} steps, success {m['success']:.0f}, "
        f"SPL {m['spl']:.2f}; wrote {out}/qualitative.png and {out}/episode.gif"
    )
    results = {
        "task": args.task,
        "model": args.model,
        "preset": preset,
        "corruption": args.corruption,
        "episode": args.episode,
        "episode_id": int(ep.episode_id),
        "scene": int(ep.scene.scene_id),
        "steps": len(tr["action"]),
        "metrics": m,
        "path": tr["pos"],
        "actions": tr["action"],
        "strip_steps": strip_steps(len(tr["action"])),
        "figures": ["qualitative.png", "episode.gif"],
    }
    cli.finish(args, out, {"agent": trained.agent_cfg, "eval": eval_cfg}, results)


if __name__ == "__main__":
    cli.main_guard(main)
