"""Pretrains a backbone on the in-world recognition task and saves an orbax checkpoint.

    python -m experiments.pretrain --backbone snn --preset cpu

The checkpoint goes to runs/backbones/{ann,snn}_{hash}/ (the hash covers the backbone,
neuron, camera, data and training configs), where RL finds it; an existing one (there,
or shipped in spikenav_jax/data/backbones/) is reused, its accuracy re-measured, unless
--force.
"""

from __future__ import annotations

import time

from envs import recognition
from experiments.common import cli
from spikenav_jax import config
from spikenav_jax.training import pretrain


def main():
    p = cli.parser("pretrain", __doc__.splitlines()[0])
    p.add_argument("--backbone", choices=("ann", "snn"), required=True)
    p.add_argument("--steps", type=int, default=None, help="training steps (default: the preset's)")
    what = "any pretraining option, e.g. lr=3e-4"
    cli.add_fields(p, "--pretrain", "spikenav_jax.training.pretrain.PretrainConfig", what)
    p.add_argument("--force", action="store_true", help="retrain even if a checkpoint exists")
    args = p.parse_args()
    preset = cli.resolve_preset(args)
    over = cli.field_overrides(args.pretrain, pretrain.PretrainConfig, "--pretrain")
    if args.steps is not None:
        if "steps" in over:
            raise cli.UsageError("--steps and --pretrain steps=N: give one")
        if args.steps < 1:
            raise cli.UsageError(f"--steps must be an integer >= 1, got {args.steps}")
        over["steps"] = args.steps
    pre = pretrain.resolve(preset, **over)
    spiking = args.backbone == "snn"
    cfg = config.resolve("spikingnav" if spiking else "annnav", "objectnav", preset)
    key, env_cfg, pre, rec = pretrain.setup(cfg, spiking, preset, pre)
    found = None if args.force or args.out else pretrain.find(key, spiking)
    path = args.out or found or pretrain.checkpoint_dir(key, spiking)
    timings = {}
    t0 = time.perf_counter()
    data = {s: recognition.build(env_cfg, rec, s, seed=args.seed) for s in ("train", "val", "test")}
    timings["data_s"] = time.perf_counter() - t0
    print("recognition views: " + ", ".join(f"{s} {len(d['label'])}" for s, d in data.items()))
    trained = not ((path / "meta.json").exists() and not args.force)
    if not trained:
        variables, meta = pretrain.load(path, cfg, spiking)
        print(f"found checkpoint {path}")
    else:
        t0 = time.perf_counter()
        every = max(1, pre.steps // 10)
        log = lambda step, loss: (
            print(
                f"  step {step + 1}/{pre.steps}  loss {loss:.3f}  "
                f"({(step + 1) / (time.perf_counter() - t0):.1f} steps/s)",
                flush=True,
            )
            if (step + 1) % every == 0
            else None
        )
        variables = pretrain.train(cfg, spiking, data["train"], pre, seed=args.seed, progress=log)
        timings["train_s"] = time.perf_counter() - t0
        meta = pretrain.checkpoint_meta(spiking, preset, key, pre)
    acc = {s: pretrain.accuracy(cfg, spiking, variables, d) for s, d in data.items()}
    chance = {s: float((d["label"] == recognition.NONE).mean()) for s, d in data.items()}
    r2 = {s: pretrain.depth_r2(cfg, spiking, variables, d) for s, d in data.items()}
    meta.update(accuracy=acc, none_fraction=chance, depth_r2=r2)
    if trained:
        path.mkdir(parents=True, exist_ok=True)
        pretrain.save(path, variables, meta)
    print(
        f"{args.backbone} backbone: accuracy train {acc['train']:.3f}, val {acc['val']:.3f}, "
        f"test {acc['test']:.3f} (always 'none': {chance['test']:.3f})"
        + (f"; depth R^2 test {r2['test']:.3f}" if r2["test"] is not None else "")
        + f"; checkpoint {path}"
    )
    results = {
        "backbone": args.backbone,
        "checkpoint": str(path),
        "accuracy": acc,
        "none_fraction": chance,
        "depth_r2": r2,
        "timings": timings,
    }
    shipped = path.resolve().is_relative_to(pretrain.SHIPPED_ROOT.resolve())  # read-only
    cli.finish(
        args,
        None if shipped else path,
        {"agent": cfg, "env": env_cfg.to_dict(), "pretrain": pre, "recognition": rec.__dict__},
        results,
    )


if __name__ == "__main__":
    cli.main_guard(main)
