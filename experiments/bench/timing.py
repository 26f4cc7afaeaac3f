"""What the benchmarks share: timing a compiled function, the machine's measured peak,
peak memory, compile counts."""

from __future__ import annotations

import resource
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def shardings():
    """(agent-batch sharding, replicated sharding) over all local devices."""
    mesh = Mesh(np.array(jax.devices()), ("batch",))
    return NamedSharding(mesh, PartitionSpec("batch")), NamedSharding(mesh, PartitionSpec())


def timed(run, args: tuple, shardings_in: tuple, steps_per_call: int, min_seconds: float) -> dict:
    """Compiles run(*args, key) -> (new args[-1], value), args placed by shardings_in,
    the last one donated and carried from call to call, and times it for at least
    min_seconds after one warm-up call (compile time apart)."""
    _, replicated = shardings()
    head, carried = args[:-1], args[-1]
    t0 = time.perf_counter()
    compiled = (
        jax.jit(
            run,
            donate_argnums=len(args) - 1,
            in_shardings=(*shardings_in, replicated),
            out_shardings=(shardings_in[-1], replicated),
        )
        .lower(*args, jax.random.PRNGKey(1))
        .compile()
    )
    compile_s = time.perf_counter() - t0
    mem = compiled.memory_analysis()
    carried, _ = compiled(*head, carried, jax.random.PRNGKey(1))  # warm-up
    jax.block_until_ready(carried)
    calls, t0 = 0, time.perf_counter()
    while True:
        carried, r = compiled(*head, carried, jax.random.PRNGKey(2 + calls))
        jax.block_until_ready((carried, r))
        calls += 1
        if time.perf_counter() - t0 >= min_seconds:
            break
    wall = time.perf_counter() - t0
    xla_mb = None
    if mem is not None:
        xla_mb = (mem.temp_size_in_bytes + mem.argument_size_in_bytes + mem.output_size_in_bytes) / 2**20
    return {
        "steps_per_s": steps_per_call * calls / wall,
        "compile_s": compile_s,
        "xla_memory_mb": xla_mb,
        "seconds": wall,
        "calls": calls,
    }


def throughput(fn, args, frames: int, min_seconds: float, repeats: int = 3) -> float:
    """Frames per second of a jitted fn(*args) -> array (compile excluded): the best of
    `repeats` timings of min_seconds / repeats each, since this machine is shared."""
    f = jax.jit(fn)
    jax.block_until_ready(f(*args))
    best = 0.0
    for _ in range(repeats):
        calls, t0 = 0, time.perf_counter()
        while True:
            jax.block_until_ready(f(*args))
            calls += 1
            if time.perf_counter() - t0 >= min_seconds / repeats:
                break
        best = max(best, frames * calls / (time.perf_counter() - t0))
    return best


def best_seconds(fn, args, repeats: int = 3) -> float:
    """The best of `repeats` wall times of an already compiled fn(*args)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best


def peak_gflops(seconds: float) -> dict:
    """This machine's measured peak: a large f32 matmul and a 3x3 convolution."""
    a = jnp.ones((2048, 2048), jnp.float32)
    mm = throughput(lambda x: x @ x, (a,), 1, seconds) * 2 * 2048**3 / 1e9
    x = jnp.ones((256, 28, 28, 64), jnp.float32)
    k = jnp.ones((3, 3, 64, 64), jnp.float32) * 0.01
    conv = lambda x: jax.lax.conv_general_dilated(x, k, (1, 1), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC"))
    cv = throughput(conv, (x,), 1, seconds) * 2 * 256 * 28 * 28 * 64 * 64 * 9 / 1e9
    return {"matmul_gflops": mm, "conv_gflops": cv}


class CompileCounter:
    """Counts XLA backend compiles, and their seconds, while the process runs
    (jax.monitoring's compile event)."""

    def __init__(self):
        self.count, self.seconds = 0, 0.0
        jax.monitoring.register_event_duration_secs_listener(self._on_event)

    def _on_event(self, event: str, seconds: float, **_) -> None:
        if event == "/jax/core/compile/backend_compile_duration":
            self.count += 1
            self.seconds += seconds
