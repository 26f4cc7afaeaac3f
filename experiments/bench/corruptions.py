"""Each corruption's frames/s beside the render's."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import PartitionSpec

import envs
from experiments import bench
from experiments.bench import timing


def run(args, preset: str) -> dict:
    """Frames/s of each corruption at 224x224 and 56x56, beside rendering the frame.

    With several devices the frames are split across them and each device corrupts
    (and renders) its own share: shard_map, since jit's automatic partitioning of the
    chunked passes ran slower than one device (defocus at 224x224: 665 against 882
    frames/s on two host devices and on one)."""
    from envs import corruptions, render

    batch = bench.batches(args, [256])[0]
    split, _ = timing.shardings()
    mesh = split.mesh
    local = lambda fn, specs: (
        fn if mesh.size == 1 else jax.shard_map(fn, mesh=mesh, in_specs=specs, out_specs=PartitionSpec("batch"))
    )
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
            fps = timing.throughput(fn, (jax.random.PRNGKey(0), frames, ids), batch, args.seconds)
            # the render timed again beside each corruption: this machine's speed drifts
            # by 20% or more over a run, which a single render timing would fold in
            render_fps = timing.throughput(draw, view, batch, args.seconds)
            row["corruptions"][name] = {"fps": fps, "render_fps": render_fps, "cost_vs_render": render_fps / fps}
            print(
                f"    {name:14s} {fps:9.0f} frames/s, render beside it {render_fps:7.0f}  "
                f"({render_fps / fps:.2f}x the render's time)",
                flush=True,
            )
        row["render_fps"] = float(np.median([c["render_fps"] for c in row["corruptions"].values()]))
        results["sizes"][f"{size}x{size}"] = row
    return results
