"""What every study shares: its command line, its output folder, its error handling.

The contract (docs/design.md): `--preset {smoke,cpu,paper}` (default `cpu` on a CPU-only
machine, `paper` where an accelerator is present, said in the first line printed),
`--seed N`, `--out DIR` (default `runs/NAME/...`), `--json`. Outputs `DIR/config.json`
and `DIR/results.json`, each written whole or not at all. Bad input exits with status 2
and one line on stderr naming the parameter and what is allowed.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from envs.config import PRESETS, WORLDS
from envs.config_tools import ConfigError
from spikenav_jax.training.checkpoints import to_jsonable  # noqa: F401  (the commands' cli.to_jsonable)


class UsageError(ConfigError):
    """Bad command-line input: reported in one line, exit status 2."""


@contextlib.contextmanager
def about(parameter: str):
    """Refusals raised inside (any `ConfigError`, such as a checkpoint or a results file
    that cannot be read, or a JSON file that does not parse) name `parameter` (a flag, or
    a positional argument's name): a loader that knows only the folder it was given says
    which input it was."""
    try:
        yield
    except (ConfigError, json.JSONDecodeError) as err:
        said = str(err)
        raise UsageError(said if said.startswith(f"{parameter}:") else f"{parameter}: {said}") from None


class Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, status 2 (argparse prints usage too)
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def accelerator_present() -> bool:
    import jax

    return jax.default_backend() != "cpu"


def parser(name: str, description: str, out: bool = True) -> Parser:
    p = Parser(prog=f"python -m experiments.{name}", description=description)
    p.add_argument(
        "--preset",
        choices=PRESETS,
        default=None,
        help="smoke (tests), cpu (this machine), paper (an accelerator); "
        "default: cpu without an accelerator, paper with one",
    )
    p.add_argument("--seed", type=int, default=0)
    if out:
        p.add_argument("--out", type=Path, default=None, help=f"output folder (default runs/{name}/...)")
    p.add_argument("--json", action="store_true", help="end the output with results.json's object as one line")
    return p


def add_world(p: argparse.ArgumentParser) -> None:
    """--world: the apartments (`envs.WORLDS`; the preset's own unless given)."""
    p.add_argument(
        "--world",
        choices=WORLDS,
        default="standard",
        help="the apartments: the preset's (standard) or another size and room count (envs/presets.py)",
    )


def at_least(flag: str, value, low) -> None:
    """Refuses `flag`'s `value` below `low`, naming the flag and the value."""
    if value < low:
        raise UsageError(f"{flag} must be >= {low}, got {value}")


def check_scene_seed(seed: int) -> None:
    """`--seed` naming a training scene (the show_* commands): one of the split's ids."""
    from envs.config import SPLIT_SEED_SPAN

    if not 0 <= seed < SPLIT_SEED_SPAN:
        raise UsageError(f"--seed must be a scene index in [0, {SPLIT_SEED_SPAN}), got {seed}")


def in_world(name: str, world: str) -> str:
    """A folder or label named for a task (or a study) in `world`: the name alone in the
    standard world, `NAME-WORLD` in another."""
    return name if world == "standard" else f"{name}-{world}"


# fields a NAME=VALUE flag may not set: another part of the command line sets them
SET_BY_COMMAND = {
    "AgentConfig": {"model": "the model is set by --model", "task": "the task is the command's"},
}


def add_fields(p: argparse.ArgumentParser, flag: str, config: str, what: str) -> None:
    """A repeatable `flag NAME=VALUE` setting fields of the dataclass named `config` (its
    dotted path, for the help), read with `field_overrides`; `what` opens the help."""
    help_ = f"{what} (a field of {config}); repeatable"
    p.add_argument(flag, action="append", default=[], metavar="NAME=VALUE", help=help_)


def field_overrides(pairs: list[str], cls, flag: str) -> dict:
    """["name=value", ...] -> {name: value} for the fields of dataclass `cls`, each value
    parsed as its field's default is typed (bool: true/false; a tuple of numbers: comma
    separated). A bad name or value raises UsageError naming `flag`."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    out = {}
    for pair in pairs:
        name, sep, text = pair.partition("=")
        if not sep or name not in fields:
            raise UsageError(f"{flag} takes NAME=VALUE with NAME one of {sorted(fields)}, got {pair!r}")
        default = fields[name].default
        numbers = isinstance(default, tuple) and default and all(isinstance(x, (int, float)) for x in default)
        if not (isinstance(default, (bool, int, float, str)) or numbers):
            raise UsageError(f"{flag} {name}: not settable from the command line")
        if name in SET_BY_COMMAND.get(cls.__name__, {}):
            raise UsageError(f"{flag} {name}: {SET_BY_COMMAND[cls.__name__][name]}")
        try:
            if isinstance(default, bool):
                if text.lower() not in ("true", "false"):
                    raise ValueError
                value = text.lower() == "true"
            elif numbers:
                value = tuple(type(default[0])(x) for x in text.split(","))
            else:
                value = type(default)(text)
        except ValueError:
            if numbers:
                allowed = f"a comma-separated list of {'integers' if isinstance(default[0], int) else 'numbers'}"
            else:
                allowed = {bool: "true or false", int: "an integer", float: "a number"}.get(type(default), "a string")
            raise UsageError(f"{flag} {name} must be {allowed}, got {text!r}") from None
        out[name] = value
    return out


def resolve_preset(args) -> str:
    chosen = args.preset or ("paper" if accelerator_present() else "cpu")
    how = "chosen" if args.preset else "default for this machine"
    import jax

    from spikenav_jax.training import distributed

    print(
        f"preset: {chosen} ({how}; backend {jax.default_backend()}, {distributed.describe()}: "
        f"{jax.devices()[0].device_kind})"
    )
    return chosen


def provenance() -> dict:
    """The code and machine a result comes from: the commit (with "+dirty" when tracked
    files differ from it), the device, JAX, the CPU count and the time."""
    import jax

    def git(*args):
        try:
            return subprocess.run(
                ["git", *args], capture_output=True, text=True, cwd=Path(__file__).parent, timeout=5
            ).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    commit = git("rev-parse", "--short", "HEAD")
    if commit and git("status", "--porcelain", "--untracked-files=no"):
        commit += "+dirty"
    dev = jax.devices()[0]
    return {
        "commit": commit or "unknown",
        "device": f"{dev.platform}:{dev.device_kind}",
        "devices": len(jax.devices()),
        "jax": jax.__version__,
        "cpus": os.cpu_count(),
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def write_json(path: Path, obj) -> None:
    """Writes whole or not at all (temp file + rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(to_jsonable(obj), indent=1) + "\n")
    tmp.replace(path)


def write_csv(path: Path, header: list[str], rows: list[list]) -> None:
    """A table, written whole or not at all."""
    import csv

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(rows)
    tmp.replace(path)


def default_out(name: str, *parts) -> Path:
    return Path("runs") / name / "_".join(str(p) for p in parts)


def finish(args, out: Path | None, config: dict, results: dict, log=print, started: dict | None = None) -> None:
    """Writes config.json and results.json into `out`, then the --json line (args None:
    a study's inner job, no line). `started`: the provenance taken when the job began
    (the code that trained; the tree may have moved on by the end), else taken now."""
    if out is not None:
        write_json(out / "config.json", {"config": config, "provenance": started or provenance()})
        write_json(out / "results.json", results)
        log(f"wrote {out}/config.json and {out}/results.json")
    if args is not None and args.json:
        print(json.dumps(to_jsonable(results), separators=(",", ":")))


def main_guard(fn):
    """Runs fn(); a ConfigError becomes one line on stderr and exit status 2."""
    try:
        fn()
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
