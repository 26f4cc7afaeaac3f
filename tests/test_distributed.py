"""Two processes on this machine (CPU collectives over gloo) train one run: the result is
the single process's, and a killed process fails the run with one line instead of a hang."""

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import jax
import numpy as np
from flax import serialization

ROOT = Path(__file__).resolve().parents[1]

# The main job's training (`navigation.train_agent`) at smoke, alone or as process I of N;
# process 0 saves the trained layers' leaves
WORKER = textwrap.dedent("""
    import sys
    from pathlib import Path
    import jax, numpy as np
    from experiments import navigation
    from spikenav_jax import distributed
    out, n, i, port = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
    if n > 1:
        distributed.initialize(f"localhost:{port}", n, i, timeout_s=120)
    assert len(jax.devices()) == n and len(jax.local_devices()) == 1
    trained = navigation.train_agent("pointnav", "spikingnav", "smoke", 0, out, resume=False,
                                     log=lambda *_: None)
    distributed.leave()
    if distributed.primary():
        np.savez(out / "params.npz", *jax.tree.leaves(trained.params))
    print("ok", jax.process_index())
""")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def start(args, cwd, **kw):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu"}
    return subprocess.Popen(
        [sys.executable, *args], cwd=cwd, env=env, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw
    )


def test_two_processes_train_what_one_process_trains(tmp_path):
    """SpikingNav at smoke, its agent batch split over two processes of one device each:
    the trained layers equal one process's (to float tolerance), the checkpoints and
    milestones are written once, by process 0."""
    one = start(["-c", WORKER, str(tmp_path / "one"), "1", "0", "0"], tmp_path)  # also pretrains the backbone
    assert one.wait(600) == 0, one.stderr.read()[-3000:]
    port = str(free_port())
    two = [start(["-c", WORKER, str(tmp_path / "two"), "2", str(i), port], tmp_path) for i in range(2)]
    outs = [p.communicate(timeout=600) for p in two]
    for p, (stdout, stderr) in zip(two, outs):
        assert p.returncode == 0 and stdout.split()[-2:] == ["ok", str(two.index(p))], stderr[-3000:]
    a, b = (np.load(tmp_path / run / "params.npz") for run in ("one", "two"))
    assert len(a.files) == len(b.files) > 10
    for k in a.files:
        np.testing.assert_allclose(a[k], b[k], rtol=2e-4, atol=2e-6)
    for run in ("one", "two"):  # the same files, complete
        ckpts = sorted(p.name for p in (tmp_path / run / "checkpoints").iterdir())
        assert ckpts and all((tmp_path / run / "checkpoints" / c / "meta.json").exists() for c in ckpts)
    assert ckpts == sorted(p.name for p in (tmp_path / "one" / "checkpoints").iterdir())
    last = sorted((tmp_path / "two" / "milestones").glob("*.msgpack"))[-1]
    for x, k in zip(jax.tree.leaves(serialization.msgpack_restore(last.read_bytes())), a.files):
        np.testing.assert_allclose(x, a[k], rtol=2e-4, atol=2e-6)


def test_a_killed_process_ends_the_run_with_one_line(tmp_path):
    """The main job as two processes; process 1 killed once training runs: process 0 exits
    with status 1 and says why on one line, within seconds rather than a timeout."""
    port = str(free_port())
    cmd = lambda i: [
        "-u",
        "-m",
        "experiments.pointnav",
        "--preset",
        "smoke",
        "--steps",
        "20000",
        "--no-baselines",
        "--out",
        "run",
        "--coordinator",
        f"localhost:{port}",
        "--num-processes",
        "2",
        "--process-id",
        str(i),
    ]
    procs = [start(cmd(i), tmp_path) for i in range(2)]
    try:
        seen = []
        for line in procs[0].stdout:  # up to the first progress line: the group trains
            seen.append(line)
            if "] update " in line:
                break
        else:
            raise AssertionError(procs[0].stderr.read()[-3000:])
        assert "process 0 of 2, 1 local of 2 device(s)" in seen[0], seen[0]
        procs[1].send_signal(signal.SIGKILL)
        t0 = time.monotonic()
        _, stderr = procs[0].communicate(timeout=120)
        waited = time.monotonic() - t0
    finally:
        for p in procs:
            p.kill()
    lines = [ln for ln in stderr.splitlines() if ln.startswith("error:")]
    assert procs[0].returncode == 1, stderr[-3000:]
    assert len(lines) == 1 and lines[0].startswith("error: process 0 of 2:"), lines
    assert "a peer process failed" in lines[0], lines
    assert waited < 60, waited
