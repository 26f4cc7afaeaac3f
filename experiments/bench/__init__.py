"""Benchmarks: speed and memory, measured, never asserted in tests. One module a benchmark.

    python -m experiments.bench env --json        # batched env step, several batch sizes
    python -m experiments.bench env --parts       # ... and the render alone, beside it
    python -m experiments.bench corruptions       # each corruption beside the render, per frame
    python -m experiments.bench models            # encoder forward frames/s vs the measured peak
    python -m experiments.bench train --json      # PPO end to end: env steps/s, time split, memory
    python -m experiments.bench sweep --points 4  # a vmapped leak/threshold grid vs one run after another
    python -m experiments.bench plan --preset paper --batches 1024 16384  # memory and hours before renting a GPU
    python -m experiments.bench device --out runs/device  # on a GPU: the env, encoders, an update, one JSON
    XLA_FLAGS=--xla_force_host_platform_device_count=2 python -m experiments.bench env

With several devices the agent batch is sharded across them (data parallel). `--out DIR`
writes config.json and results.json there.
"""


def batches(args, default) -> list[int]:
    """`--batches` as the command line gave them, else the benchmark's own `default`."""
    return list(args.batches) if args.batches is not None else list(default)
