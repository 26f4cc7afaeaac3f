"""python -m experiments.bench WHAT: the command line (the package docstring lists the benchmarks)."""

from __future__ import annotations

import importlib

import envs
from experiments import bench
from experiments.common import cli
from spikenav_jax.training.ppo_config import RECIPES

BENCHES = ("env", "corruptions", "models", "train", "sweep", "plan", "device")


def main():
    p = cli.parser("bench", bench.__doc__.splitlines()[0])
    p.add_argument("what", choices=sorted(BENCHES))
    p.add_argument("--task", choices=envs.TASKS, default="objectnav")
    p.add_argument("--batches", type=int, nargs="+", default=None, help="batch sizes (default: each benchmark's own)")
    p.add_argument("--steps", type=int, default=16, help="env steps per jitted call (at most 16k frames)")
    p.add_argument("--seconds", type=float, default=3.0, help="time each setting at least this long")
    p.add_argument("--points", type=int, default=4, help="sweep: grid points")
    p.add_argument("--updates", type=int, default=2, help="sweep: PPO updates a point")
    p.add_argument("--parts", action="store_true", help="env: also time the render alone")
    p.add_argument(
        "--expert",
        choices=envs.config.EXPERT_NAMES,
        default=None,
        help="train: the imitation recipe's teacher (default: the preset's; the task decides which are allowed)",
    )
    cli.add_fields(p, "--agent", "spikenav_jax.config.AgentConfig", "train: any agent option, e.g. depth=false")
    p.add_argument(
        "--recipes",
        nargs="+",
        choices=RECIPES,
        default=None,
        help="plan, device: the recipes whose update is compiled (default: all); train: SpikingNav's "
        "(default: ppo and the preset's; ANNNav is timed under the preset's)",
    )
    p.add_argument("--memory-gb", type=float, default=80.0, help="plan: the device memory to fit (default an H100's)")
    p.add_argument(
        "--plan-envs",
        type=int,
        nargs=2,
        default=[2, 4],
        metavar=("SMALL", "LARGE"),
        help="plan: the two agent counts the update is compiled at (memory is fitted linearly)",
    )
    args = p.parse_args()
    for flag, value in (("--batches", min(args.batches or [1])), ("--steps", args.steps)):
        cli.at_least(flag, value, 1)
    cli.at_least("--points", args.points, 1)
    cli.at_least("--updates", args.updates, 1)
    for flag, value in (("--seconds", args.seconds), ("--memory-gb", args.memory_gb)):
        if value <= 0:
            raise cli.UsageError(f"{flag} must be > 0, got {value}")
    if not 1 <= args.plan_envs[0] < args.plan_envs[1]:
        raise cli.UsageError(f"--plan-envs must be two agent counts 1 <= SMALL < LARGE, got {args.plan_envs}")
    preset = cli.resolve_preset(args)
    results = importlib.import_module(f"experiments.bench.{args.what}").run(args, preset)
    results["provenance"] = cli.provenance()
    cli.finish(args, args.out, {"bench": args.what, **{k: v for k, v in vars(args).items() if k != "out"}}, results)


if __name__ == "__main__":
    cli.main_guard(main)
