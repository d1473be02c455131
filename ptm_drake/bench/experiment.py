"""Experiment files: what ``ptm-drake bench`` runs, validated before any run starts.

The format is documented in docs/benchmarking.md ("The experiment file").
:func:`load_experiment` reads and checks the whole file, resolves every
scenario entry into its scenes (:mod:`ptm_drake.bench.scenes`) and every
planner entry into its full options, so a bad key, an unknown planner or
scenario, or a map that does not load is one :class:`ExperimentError` line
naming the file, the key and the reason, before any planning.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ptm_drake.bench.scenes import SceneSpec, resolve_scenes
from ptm_drake.config import ConfigError, parse_yaml, short
from ptm_drake.planners import parse_options

__all__ = ["ExperimentError", "PlannerSpec", "Experiment", "load_experiment", "parse_experiment", "MODES",
           "options_dict"]

MODES = ("first_solution", "anytime")
_TOP_KEYS = {"name", "seed", "runs", "mode", "times", "termination", "scenarios", "planners", "description"}
_MAX_FILE_BYTES = 1 << 20
_MAX_RUNS = 1_000_000


class ExperimentError(ConfigError):
    """An experiment file is malformed; the message says file, key and reason."""


@dataclass(frozen=True)
class PlannerSpec:
    """One planner entry: the planner's name, its label in the records and its full options."""

    name: str
    label: str
    options: dict[str, Any]
    """Every field of the options dataclass, defaults included (JSON-ready)."""
    explicit: tuple[str, ...] = ()
    """The option names the experiment set (the mode may adjust the others)."""


@dataclass(frozen=True)
class Experiment:
    name: str
    source: str
    seed: int
    runs: int
    mode: str
    times: tuple[float, ...]
    time_limit: float | None
    max_iterations: int | None
    scenes: tuple[SceneSpec, ...]
    planners: tuple[PlannerSpec, ...]
    description: str = ""

    @property
    def termination(self) -> dict:
        return {"time_limit": self.time_limit, "max_iterations": self.max_iterations}

    @property
    def total_runs(self) -> int:
        return self.runs * len(self.scenes) * len(self.planners)


def options_dict(options) -> dict[str, Any]:
    """All fields of an options dataclass as JSON-ready values."""
    out = {}
    for f in dataclasses.fields(options):
        v = getattr(options, f.name)
        out[f.name] = list(v) if isinstance(v, tuple) else v
    return out


def _short(value: Any, limit: int = 60) -> str:
    return short(value, limit)  # bounded work: a YAML alias bomb is not expanded


class _Reader:
    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, reason: str):
        raise ExperimentError(self.source, key, reason)

    def integer(self, value, key: str, low: int, high: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(key, f"expected an integer, got {_short(value)}")
        if value < low or (high is not None and value > high):
            self.fail(key, f"must be in [{low}, {high if high is not None else 'inf'}], got {value}")
        return int(value)

    def seconds(self, value, key: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, f"expected a number of seconds, got {_short(value)}")
        if not (math.isfinite(value) and value > 0):
            self.fail(key, f"must be a finite number of seconds > 0, got {value}")
        return float(value)


def load_experiment(path) -> Experiment:
    """Read, check and resolve an experiment file (paths in it are relative to it)."""
    path = Path(path)
    source = str(path)
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise ExperimentError(source, "", f"cannot read the file ({exc.strerror or exc})") from None
    if path.is_dir():
        raise ExperimentError(source, "", "is a directory, not an experiment file")
    if size > _MAX_FILE_BYTES:
        raise ExperimentError(source, "", f"the file is {size} bytes; experiment files are at most {_MAX_FILE_BYTES}")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ExperimentError(source, "", f"cannot read the file ({exc})") from None
    data = parse_yaml(text, source, error=ExperimentError, max_bytes=_MAX_FILE_BYTES)  # depth-checked too
    return parse_experiment(data, source=source, base=path.parent)


def parse_experiment(data: Any, *, source: str = "<experiment>", base: Path | str = ".") -> Experiment:
    r = _Reader(source)
    if not isinstance(data, dict):
        r.fail("", f"expected a mapping at the top level, got {type(data).__name__}")
    unknown = sorted(set(map(str, data)) - _TOP_KEYS)
    if unknown:
        r.fail(unknown[0], f"unknown key (keys: {', '.join(sorted(_TOP_KEYS))})")
    for key in ("name", "seed", "runs", "scenarios", "planners"):
        if key not in data:
            r.fail(key, "required key is missing")
    name = data["name"]
    if not isinstance(name, str) or not name.strip() or len(name) > 200:
        r.fail("name", f"expected a non-empty string of at most 200 characters, got {_short(name)}")
    seed = r.integer(data["seed"], "seed", 0, 2**63 - 1)
    runs = r.integer(data["runs"], "runs", 1, _MAX_RUNS)
    mode = data.get("mode", "first_solution")
    if mode not in MODES:
        r.fail("mode", f"must be one of {', '.join(MODES)}, got {_short(mode)}")

    term = data.get("termination")
    if not isinstance(term, dict) or not term:
        r.fail("termination", "required: a mapping with time_limit (s) and/or max_iterations")
    bad = sorted(set(map(str, term)) - {"time_limit", "max_iterations"})
    if bad:
        r.fail(f"termination.{bad[0]}", "unknown key (keys: time_limit, max_iterations)")
    time_limit = r.seconds(term["time_limit"], "termination.time_limit") if "time_limit" in term else None
    max_iterations = (r.integer(term["max_iterations"], "termination.max_iterations", 1, 10**12)
                      if "max_iterations" in term else None)
    if time_limit is None and max_iterations is None:
        r.fail("termination", "needs time_limit and/or max_iterations")

    times: tuple[float, ...] = ()
    if mode == "anytime":
        raw = data.get("times")
        if not isinstance(raw, list) or not raw or len(raw) > 100:
            r.fail("times", "anytime mode needs a list of 1 to 100 instants (s)")
        times = tuple(r.seconds(t, f"times[{i}]") for i, t in enumerate(raw))
        if any(b <= a for a, b in zip(times, times[1:])):
            r.fail("times", "the instants must increase")
        if time_limit is not None and times[-1] > time_limit:
            r.fail("times", f"the last instant {times[-1]:g} s exceeds the time limit {time_limit:g} s")
    elif "times" in data:
        r.fail("times", "only anytime mode records lengths at fixed times")

    scen = data["scenarios"]
    if not isinstance(scen, list) or not scen:
        r.fail("scenarios", "expected a non-empty list")
    scenes: list[SceneSpec] = []
    for i, entry in enumerate(scen):
        scenes.extend(resolve_scenes(entry, key=f"scenarios[{i}]", source=source, base=Path(base),
                                     fail=r.fail))
    seen: dict[str, int] = {}
    for s in scenes:
        if s.name in seen:
            r.fail("scenarios", f"two scenes are named {s.name!r}: give one a different name")
        seen[s.name] = 1

    plans = data["planners"]
    if not isinstance(plans, list) or not plans:
        r.fail("planners", "expected a non-empty list")
    planners = [_planner(r, entry, f"planners[{i}]") for i, entry in enumerate(plans)]
    labels = [p.label for p in planners]
    for label in labels:
        if labels.count(label) > 1:
            r.fail("planners", f"the label {label!r} is used twice: labels must be unique")
    description = data.get("description", "")
    if not isinstance(description, str):
        r.fail("description", "expected a string")
    return Experiment(name=name.strip(), source=source, seed=seed, runs=runs, mode=mode, times=times,
                      time_limit=time_limit, max_iterations=max_iterations, scenes=tuple(scenes),
                      planners=tuple(planners), description=description)


def _planner(r: _Reader, entry: Any, key: str) -> PlannerSpec:
    if isinstance(entry, str):
        name, label, overrides = entry, entry, {}
    elif isinstance(entry, dict):
        bad = sorted(set(map(str, entry)) - {"name", "label", "options"})
        if bad:
            r.fail(f"{key}.{bad[0]}", "unknown key (keys: name, label, options)")
        if "name" not in entry:
            r.fail(f"{key}.name", "required key is missing")
        name = entry["name"]
        label = entry.get("label", name)
        overrides = entry.get("options", {}) or {}
        if not isinstance(overrides, dict):
            r.fail(f"{key}.options", f"expected a mapping of option names to values, got {_short(overrides)}")
    else:
        r.fail(key, f"expected a planner name or a mapping with name, label, options; got {_short(entry)}")
    if not isinstance(name, str) or not name:
        r.fail(f"{key}.name", f"expected a planner name, got {_short(name)}")
    if not isinstance(label, str) or not label.strip() or len(label) > 100 or "\n" in label:
        r.fail(f"{key}.label", f"expected a one-line label of at most 100 characters, got {_short(label)}")
    try:
        options = parse_options(name, {str(k): v for k, v in overrides.items()})
    except (ValueError, TypeError) as exc:
        r.fail(key, str(exc))
    return PlannerSpec(name=name, label=label.strip(), options=options_dict(options),
                       explicit=tuple(str(k) for k in overrides))
