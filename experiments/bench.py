"""Benchmarks: speed and memory, measured, never asserted in tests.

    python -m experiments.bench env --json        # batched env step, several batch sizes
    python -m experiments.bench env --parts       # ... and the render alone, beside it
    python -m experiments.bench corruptions       # each corruption beside the render, per frame
    python -m experiments.bench models            # encoder forward frames/s vs the measured peak
    python -m experiments.bench train --json      # PPO end to end: env steps/s, time split, memory
    python -m experiments.bench sweep --points 4  # a vmapped leak/threshold grid vs one run after another
    XLA_FLAGS=--xla_force_host_platform_device_count=2 python -m experiments.bench env

With several devices the agent batch is sharded across them (data parallel).
"""
from __future__ import annotations

import resource
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

import envs
from envs import wrappers
from experiments import cli


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def shardings():
    """(agent-batch sharding, replicated sharding) over all local devices."""
    mesh = Mesh(np.array(jax.devices()), ("batch",))
    return NamedSharding(mesh, PartitionSpec("batch")), NamedSharding(mesh, PartitionSpec())


def time_env(cfg, batch: int, steps: int, min_seconds: float) -> dict:
    """Steps `batch` agents `steps` times per call (random actions, pool auto-reset)."""
    base = envs.NavEnv(cfg, pool=None)
    pool = envs.train_pool(cfg)
    n_act = cfg.task.num_actions

    def run(pool, state, key):
        env = wrappers.training_env(base, pool, flip=False)

        def body(carry, k):
            s = carry
            a = jax.random.randint(k, (batch,), 0, n_act)
            s = env.step(s, a)
            return s, s.reward.mean()

        state, r = jax.lax.scan(body, state, jax.random.split(key, steps))
        return state, r.mean()

    env0 = wrappers.training_env(base, pool, flip=False)
    by_agent, replicated = shardings()  # data parallel: agents split across devices
    pool = jax.device_put(pool, replicated)
    state = jax.device_put(jax.jit(env0.reset)(jax.random.split(jax.random.PRNGKey(0), batch)), by_agent)
    timed = _timed(run, (pool, state), (replicated, by_agent), batch * steps, min_seconds)
    return {"batch": batch, **timed, "steps_per_call": steps}


def time_render(cfg, batch: int, steps: int, min_seconds: float) -> dict:
    """The render alone, as the env step calls it (`NavEnv.observe`, vmapped over the
    agents), `steps` times per call: each agent at its episode's start, turned 0.1 rad
    further each time so that no two renders are the same computation. Rows as
    `time_env`'s, "steps" being frames."""
    base = envs.NavEnv(cfg, pool=None)
    env0 = wrappers.training_env(base, envs.train_pool(cfg), flip=False)
    state = jax.jit(env0.reset)(jax.random.split(jax.random.PRNGKey(0), batch))

    def run(nav, obs, key):
        def body(obs, turn):
            obs, _ = jax.vmap(base.observe)(nav.replace(yaw=nav.yaw + turn))
            return obs, None

        obs, _ = jax.lax.scan(body, obs, 0.1 * jnp.arange(1, steps + 1, dtype=jnp.float32))
        return obs, key  # the same signature as time_env's run

    by_agent, _ = shardings()
    args = jax.device_put((state.pipeline_state, state.obs), by_agent)
    return {"batch": batch, **_timed(run, args, (by_agent, by_agent), batch * steps, min_seconds),
            "steps_per_call": steps}


def _timed(run, args: tuple, shardings_in: tuple, steps_per_call: int, min_seconds: float) -> dict:
    """Compiles run(*args, key) -> (new args[-1], value), args placed by shardings_in,
    the last one donated and carried from call to call, and times it for at least
    min_seconds after one warm-up call (compile time apart)."""
    _, replicated = shardings()
    head, carried = args[:-1], args[-1]
    t0 = time.perf_counter()
    compiled = jax.jit(run, donate_argnums=len(args) - 1, in_shardings=(*shardings_in, replicated),
                       out_shardings=(shardings_in[-1], replicated)).lower(*args, jax.random.PRNGKey(1)).compile()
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
    return {"steps_per_s": steps_per_call * calls / wall, "compile_s": compile_s,
            "xla_memory_mb": xla_mb, "seconds": wall, "calls": calls}


def bench_env(args, preset: str) -> dict:
    """The batched env step at 64x64 RGB-D and 224x224 RGB; with --parts, also the
    render alone (`time_render`) at each setting, and so what the rest of the step
    (dynamics, reward, auto-reset) costs: the step's time less the render's."""
    settings = {
        "rgbd_64": dict(width=64, height=64, depth=True),
        "rgb_224": dict(width=224, height=224, depth=False),
    }
    for batch in args.batches:
        if batch % len(jax.devices()):
            raise cli.UsageError(f"--batches: {batch} is not divisible by {len(jax.devices())} devices")
    results = {"task": args.task, "preset": preset, "devices": len(jax.devices()), "runs": []}
    for name, over in settings.items():
        cfg = envs.resolve(args.task, preset, **over)
        for batch in args.batches:
            steps = max(1, min(args.steps, 16384 // batch))  # keep a call to ~16k frames
            row = {"setting": name, **time_env(cfg, batch, steps, args.seconds)}
            line = (f"  {name:8s} batch {batch:5d}: {row['steps_per_s']:10.0f} env steps/s  "
                    f"(compile {row['compile_s']:.1f} s, XLA {row['xla_memory_mb'] or 0:.0f} MB")
            if args.parts:
                row["render"] = time_render(cfg, batch, steps, args.seconds)
                step_ms, render_ms = (1e3 * batch / r["steps_per_s"] for r in (row, row["render"]))
                row["ms_per_batch_step"] = {"step": step_ms, "render": render_ms, "rest": step_ms - render_ms}
                line += f"; a step of the batch {step_ms:.1f} ms, the render alone {render_ms:.1f} ms"
            row["peak_rss_mb"] = _peak_rss_mb()
            results["runs"].append(row)
            print(line + f", peak RSS {row['peak_rss_mb']:.0f} MB)", flush=True)
    return results


def _throughput(fn, args, frames: int, min_seconds: float, repeats: int = 3) -> float:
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


def bench_corruptions(args, preset: str) -> dict:
    """Frames/s of each corruption at 224x224 and 56x56, beside rendering the frame.

    With several devices the frames are split across them and each device corrupts
    (and renders) its own share: shard_map, since jit's automatic partitioning of the
    chunked passes ran slower than one device (defocus at 224x224: 665 against 882
    frames/s on two host devices and on one)."""
    from envs import corruptions, render

    batch = args.batches[0] if args.batches != [1, 256, 1024, 4096] else 256
    split, _ = shardings()
    mesh = split.mesh
    local = lambda fn, specs: (fn if mesh.size == 1 else jax.shard_map(
        fn, mesh=mesh, in_specs=specs, out_specs=PartitionSpec("batch")))
    results = {"batch": batch, "preset": preset, "devices": mesh.size, "sizes": {}}
    # 56 first: run after the 224x224 ones in one process, some 56x56 timings came out 2-2.5x slower
    for size in (56, 224):
        cfg = envs.resolve("objectnav", preset, width=size, height=size, depth=False)
        pool = envs.train_pool(cfg)
        idx = jnp.arange(batch) % envs.episodes.pool_size(pool)
        eps = envs.episodes.take(pool, idx)
        draw = jax.vmap(lambda sc, p, y: render.render(sc, p, y, jnp.float32(30.0), cfg.camera, cfg.scene).rgb)
        draw = local(draw, PartitionSpec("batch"))
        view = jax.device_put((eps.scene, eps.start_pos, eps.start_yaw), split)
        frames = jax.block_until_ready(jax.jit(draw)(*view))
        ids = jax.device_put(eps.scene.scene_id, split)
        row = {"corruptions": {}}
        print(f"  {size}x{size}:", flush=True)
        for name in corruptions.NAMES:
            fn = lambda key, x, ids, name=name: corruptions.corrupt(name, key, x, 5, ids)
            fn = local(fn, (PartitionSpec(), PartitionSpec("batch"), PartitionSpec("batch")))
            fps = _throughput(fn, (jax.random.PRNGKey(0), frames, ids), batch, args.seconds)
            # the render timed again beside each corruption: this machine's speed drifts
            # by 20% or more over a run, which a single render timing would fold in
            render_fps = _throughput(draw, view, batch, args.seconds)
            row["corruptions"][name] = {"fps": fps, "render_fps": render_fps, "cost_vs_render": render_fps / fps}
            print(f"    {name:14s} {fps:9.0f} frames/s, render beside it {render_fps:7.0f}  "
                  f"({render_fps / fps:.2f}x the render's time)", flush=True)
        row["render_fps"] = float(np.median([c["render_fps"] for c in row["corruptions"].values()]))
        results["sizes"][f"{size}x{size}"] = row
    return results


def peak_gflops(seconds: float) -> dict:
    """This machine's measured peak: a large f32 matmul and a 3x3 convolution."""
    a = jnp.ones((2048, 2048), jnp.float32)
    mm = _throughput(lambda x: x @ x, (a,), 1, seconds) * 2 * 2048**3 / 1e9
    x = jnp.ones((256, 28, 28, 64), jnp.float32)
    k = jnp.ones((3, 3, 64, 64), jnp.float32) * 0.01
    conv = lambda x: jax.lax.conv_general_dilated(x, k, (1, 1), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC"))
    cv = _throughput(conv, (x,), 1, seconds) * 2 * 256 * 28 * 28 * 64 * 64 * 9 / 1e9
    return {"matmul_gflops": mm, "conv_gflops": cv}


def bench_models(args, preset: str) -> dict:
    """Forward frames/s of each encoder (backbone + compressor + fusion), batch 256, and
    the fraction of the measured peak it reaches (dense FLOPs / time / peak)."""
    from spikenav_jax import agents, complexity, config

    batch = args.batches[0] if args.batches != [1, 256, 1024, 4096] else 256
    peak = peak_gflops(args.seconds)
    print(f"  peak: matmul {peak['matmul_gflops']:.1f} GFLOP/s, conv {peak['conv_gflops']:.1f} GFLOP/s", flush=True)
    results = {"batch": batch, "preset": preset, "peak": peak, "encoders": {}}
    for model, name in (("annnav", "ann"), ("spikingnav", "sse")):
        cfg = config.resolve(model, "objectnav", preset)
        agent = agents.make_agent(cfg)
        variables = agents.init_params(cfg, jax.random.PRNGKey(0))
        size = cfg.backbone.input_size
        rgb = jax.random.randint(jax.random.PRNGKey(1), (batch, size, size, 3), 0, 256).astype(jnp.uint8)
        goal = jnp.zeros((batch,), jnp.int32)
        encode = lambda v, x, g: agent.apply(v, agent.apply(v, x, method=agent.features), g,
                                             method=lambda m, f, g: m.encoder.fuse(f, g))
        fps = _throughput(encode, (variables, rgb, goal), batch, args.seconds)
        rows = complexity.inventory(cfg, variables, rgb[:2], goal[:2])
        flops = sum(2 * r["dense_macs"] for r in rows if r["layer"].startswith("encoder/"))
        achieved = fps * flops / 1e9
        results["encoders"][name] = {"fps": fps, "dense_flops_per_frame": flops, "gflops": achieved,
                                     "fraction_of_conv_peak": achieved / peak["conv_gflops"]}
        print(f"  {name} encoder: {fps:8.0f} frames/s, {achieved:6.1f} GFLOP/s = "
              f"{achieved / peak['conv_gflops']:.0%} of the conv peak", flush=True)
    return results


def _best_seconds(fn, args, repeats: int = 3) -> float:
    """The best of `repeats` wall times of an already compiled fn(*args)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best


def compute_ceiling(a_cfg, p_cfg, peak: dict) -> dict:
    """The env steps/s this machine could reach if every dense operation of a PPO update
    ran at its measured peak: the frozen backbone's forward per step (at the 3x3
    convolution peak) and the trained layers' forward in the rollout plus forward and
    backward (counted as twice the forward) in each epoch (at the matmul peak). Dense
    FLOPs from the layer inventory; the env, the neurons' elementwise work and Adam are
    left out, so the true ceiling is lower."""
    from spikenav_jax import agents, complexity

    variables = agents.init_params(a_cfg, jax.random.PRNGKey(0))
    rows = complexity.inventory(a_cfg, variables, *agents.dummy_inputs(a_cfg, 2))
    frozen = sum(2 * r["dense_macs"] for r in rows if r["layer"].startswith("encoder/backbone"))
    trained = sum(2 * r["dense_macs"] for r in rows if not r["layer"].startswith("encoder/backbone"))
    # rollout forward, then fwd + bwd per epoch (the first update's: imitation's under dagger)
    steps, passes = p_cfg.steps_per_update, 1 + 3 * p_cfg.epochs_at(0)
    seconds = steps * (frozen / (peak["conv_gflops"] * 1e9) + trained * passes / (peak["matmul_gflops"] * 1e9))
    return {"frozen_mflop_per_step": frozen / 1e6, "trained_mflop_per_step": trained / 1e6,
            "update_gflop": steps * (frozen + trained * passes) / 1e9,
            "update_s_at_peak": seconds, "env_steps_per_s_at_peak": steps / seconds}


def bench_train(args, preset: str) -> dict:
    """One training update of SpikingNav (under each recipe: PPO alone, and imitation with
    PPO, whose env also labels every state with the expert's action) and of ANNNav (the
    preset's recipe) at the preset (its agents, rollout, epochs), end to end, and its parts
    timed apart on the same inputs: the env alone (random actions), the frozen backbone
    alone over the rollout's frames, and the epochs (loss, gradients, Adam) on the stored
    rollout. Backbones with initial weights (the cost of dense compute does not depend on
    them). Rows are named model/recipe."""
    from spikenav_jax import agents, config, ppo

    peak = peak_gflops(args.seconds)
    print(f"  peak: matmul {peak['matmul_gflops']:.1f} GFLOP/s, conv {peak['conv_gflops']:.1f} GFLOP/s", flush=True)
    results = {"preset": preset, "task": args.task, "peak": peak, "models": {}}
    default = ppo.resolve(preset, args.task).recipe
    for model, recipe in [("spikingnav", r) for r in ppo.RECIPES] + [("annnav", default)]:
        a_cfg = config.resolve(model, args.task, preset)
        size = a_cfg.backbone.input_size
        e_cfg = envs.resolve(args.task, preset, width=size, height=size, depth=False)
        p_cfg = ppo.resolve(preset, args.task, recipe=recipe)
        algo = ppo.PPO(e_cfg, a_cfg, p_cfg)
        pool = envs.train_pool(e_cfg)
        _, frozen = agents.split_frozen(agents.init_params(a_cfg, jax.random.PRNGKey(0)))
        state = jax.jit(algo.init)(jax.random.PRNGKey(1), pool, frozen)
        epochs = p_cfg.epochs_at(0)  # the first update's: imitation's under dagger
        t0 = time.perf_counter()
        update = jax.jit(lambda s, p, f: algo.update(s, p, f, epochs)).lower(state, pool, frozen).compile()
        compile_s = time.perf_counter() - t0
        mem = update.memory_analysis()
        state, _ = update(state, pool, frozen)
        total = _best_seconds(update, (state, pool, frozen))

        env = algo.env(pool)
        n, L = p_cfg.num_envs, p_cfg.rollout

        def env_only(s, key):
            body = lambda s, k: (env.step(s, jax.random.randint(k, (n,), 0, a_cfg.num_actions)), None)
            return jax.lax.scan(body, s, jax.random.split(key, L))[0].reward

        env_s = _best_seconds(jax.jit(env_only), (state.env_state, jax.random.PRNGKey(2)))
        frames = jax.random.randint(jax.random.PRNGKey(3), (L, n, size, size, 3), 0, 256).astype(jnp.uint8)
        backbone = jax.jit(lambda fr: jax.lax.map(lambda x: algo.features(frozen, x), fr))
        jax.block_until_ready(backbone(frames))
        backbone_s = _best_seconds(backbone, (frames,))
        rollout = jax.jit(algo.rollout)
        jax.block_until_ready(rollout(state, pool, frozen))
        rollout_s = _best_seconds(rollout, (state, pool, frozen))
        steps = p_cfg.steps_per_update
        row = {"env_steps_per_s": steps / total, "update_s": total, "compile_s": compile_s,
               "split_s": {"env": env_s, "backbone": backbone_s,
                           "policy_in_rollout": max(rollout_s - env_s - backbone_s, 0.0),
                           "ppo_epochs": max(total - rollout_s, 0.0)},
               "xla_memory_mb": (mem.temp_size_in_bytes + mem.argument_size_in_bytes
                                 + mem.output_size_in_bytes) / 2**20 if mem is not None else None,
               "peak_rss_mb": _peak_rss_mb(), "num_envs": n, "rollout": L, "epochs": epochs,
               "minibatches": p_cfg.minibatches, "ceiling": compute_ceiling(a_cfg, p_cfg, peak)}
        model = f"{model}/{recipe}"
        results["models"][model] = row
        split = ", ".join(f"{k} {v / total:.0%}" for k, v in row["split_s"].items())
        print(f"  {model:<17} {row['env_steps_per_s']:7.0f} env steps/s  (one update of {steps} steps: "
              f"{total:.2f} s; {split}; XLA {row['xla_memory_mb'] or 0:.0f} MB, "
              f"peak RSS {row['peak_rss_mb']:.0f} MB)", flush=True)
        c = row["ceiling"]
        print(f"  {'':<17} ceiling at the measured peaks: {c['env_steps_per_s_at_peak']:7.0f} env steps/s "
              f"({c['update_gflop']:.1f} GFLOP an update: backbone {c['frozen_mflop_per_step']:.1f} MFLOP a step, "
              f"trained layers {c['trained_mflop_per_step']:.2f} MFLOP a step forward)", flush=True)
    return results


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


def bench_sweep(args, preset: str) -> dict:
    """A leak/threshold sweep of `--points` SpikingNavs, `--updates` PPO updates each, three
    ways: vmapped over the grid in one program (experiments.sweep), one after another
    sharing one compiled program (leak and threshold are inputs), and one after another
    compiling afresh for each point (jax's caches cleared, as separate commands would,
    less process start-up). Each way starts from cleared caches; wall time includes
    compiling, as a sweep's does; compiles and their seconds are counted."""
    from spikenav_jax import agents, config, ppo, training

    counter = CompileCounter()
    a_cfg = config.resolve("spikingnav", args.task, preset)
    size = a_cfg.backbone.input_size
    e_cfg = envs.resolve(args.task, preset, width=size, height=size, depth=False)
    base = ppo.resolve(preset, args.task)
    p_cfg = ppo.resolve(preset, args.task, total_steps=args.updates * base.steps_per_update, chunk=args.updates)
    _, frozen = agents.split_frozen(agents.init_params(a_cfg, jax.random.PRNGKey(0)))
    leaks = np.linspace(0.3, 0.9, args.points).astype(np.float32)
    thresholds = np.ones(args.points, np.float32)
    quiet = lambda *_: None
    training.pool_for(e_cfg, 0, 0)  # the training pool is built (and cached) outside the timings

    def timed(fn):
        jax.clear_caches()
        count, secs, t0 = counter.count, counter.seconds, time.perf_counter()
        fn()
        return {"wall_s": time.perf_counter() - t0, "compiles": counter.count - count,
                "compile_s": counter.seconds - secs}

    def grid():
        r = training.run(ppo.PPO(e_cfg, a_cfg, p_cfg), frozen, leak=leaks, threshold=thresholds, log=quiet)
        jax.block_until_ready(r.state.params)

    def one_after_another(shared: bool):
        algo = ppo.PPO(e_cfg, a_cfg, p_cfg)
        for leak, thr in zip(leaks, thresholds):
            if not shared:
                jax.clear_caches()
                algo = ppo.PPO(e_cfg, a_cfg, p_cfg)
            r = training.run(algo, frozen, leak=float(leak), threshold=float(thr), log=quiet)
            jax.block_until_ready(r.state.params)

    rows = {"vmapped": timed(grid), "sequential_shared_compile": timed(lambda: one_after_another(True)),
            "sequential_separate_compiles": timed(lambda: one_after_another(False))}
    steps = args.points * p_cfg.num_updates * p_cfg.steps_per_update
    for name, row in rows.items():
        row["env_steps_per_s"] = steps / row["wall_s"]
        row["vmapped_speedup"] = row["wall_s"] / rows["vmapped"]["wall_s"]
        print(f"  {name:<29} {row['wall_s']:7.1f} s  {row['compiles']:3d} compiles ({row['compile_s']:5.1f} s)  "
              f"{row['env_steps_per_s']:6.0f} env steps/s  (vmapped is {row['vmapped_speedup']:.2f}x faster)",
              flush=True)
    return {"preset": preset, "task": args.task, "points": args.points, "updates_per_point": p_cfg.num_updates,
            "env_steps": steps, "ways": rows, "peak_rss_mb": _peak_rss_mb()}


BENCHES = {"env": bench_env, "corruptions": bench_corruptions, "models": bench_models,
           "train": bench_train, "sweep": bench_sweep}


def main():
    p = cli.parser("bench", __doc__.splitlines()[0], out=False)
    p.add_argument("what", choices=sorted(BENCHES))
    p.add_argument("--task", choices=envs.TASKS, default="objectnav")
    p.add_argument("--batches", type=int, nargs="+", default=[1, 256, 1024, 4096])
    p.add_argument("--steps", type=int, default=16, help="env steps per jitted call (at most 16k frames)")
    p.add_argument("--seconds", type=float, default=3.0, help="time each setting at least this long")
    p.add_argument("--points", type=int, default=4, help="sweep: grid points")
    p.add_argument("--updates", type=int, default=2, help="sweep: PPO updates a point")
    p.add_argument("--parts", action="store_true", help="env: also time the render alone")
    args = p.parse_args()
    if any(b < 1 for b in args.batches) or args.steps < 1 or args.seconds <= 0:
        raise cli.UsageError("--batches and --steps must be >= 1, --seconds > 0")
    if args.points < 1 or args.updates < 1:
        raise cli.UsageError("--points and --updates must be >= 1")
    preset = cli.resolve_preset(args)
    results = BENCHES[args.what](args, preset)
    results["provenance"] = cli.provenance()
    cli.finish(args, None, {}, results)


if __name__ == "__main__":
    cli.main_guard(main)
