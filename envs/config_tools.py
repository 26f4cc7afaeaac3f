"""The tools every frozen config of the project is built with, the world's and the agents'.

    require([(cfg.lr > 0, "lr", "> 0")])                     # ConfigError("lr must be > 0")
    cfg = from_preset(PRESETS, "cpu", {"severity": 3}, "evaluation")
    identity(dataclasses.asdict(cfg), added_off)             # as it enters a fingerprint

The bottom of the project's layers: it imports nothing of the project.
"""

from __future__ import annotations

import dataclasses


class ConfigError(ValueError):
    """A configuration value is unknown or out of range (the message names it)."""


def identity(fields: dict, added_off: dict) -> dict:
    """A config's `fields` as they enter a run's fingerprint: a field added after runs were
    kept is left out while it holds the value that leaves things as they were
    (`added_off`: name -> that value), so the runs kept before it stay loadable."""
    return {k: v for k, v in fields.items() if not (k in added_off and v == added_off[k])}


def from_preset(presets: dict, preset: str, overrides: dict, what: str):
    """`presets[preset]` (a frozen dataclass) with `overrides` applied; an unknown preset
    or field raises `ConfigError` naming it (`what`: "evaluation", "pretraining", ...)."""
    if preset not in presets:
        raise ConfigError(f"preset must be one of {tuple(presets)}, got {preset!r}")
    base = presets[preset]
    names = {f.name for f in dataclasses.fields(base)}
    bad = sorted(set(overrides) - names)
    if bad:
        raise ConfigError(f"unknown {what} option {bad[0]!r}; allowed: {sorted(names)}")
    return dataclasses.replace(base, **overrides)


def require(rules: list[tuple[bool, str, str]]) -> None:
    """Raises `ConfigError("NAME must be ALLOWED")` for the first (ok, NAME, ALLOWED) not ok."""
    for ok, name, allowed in rules:
        if not ok:
            raise ConfigError(f"{name} must be {allowed}")
