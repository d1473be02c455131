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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ptm_drake.bench.scenes import SceneSpec, resolve_scenes
from ptm_drake.config import ConfigError, parse_yaml
from ptm_drake.formats import EXPERIMENT, Context
from ptm_drake.planners import parse_options

__all__ = ["ExperimentError", "PlannerSpec", "Experiment", "load_experiment", "parse_experiment", "MODES",
           "options_dict"]

MODES = EXPERIMENT.keys["mode"].node.values
_MAX_FILE_BYTES = 1 << 20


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
    """Check an experiment's parsed YAML tree and resolve its scenes and planners.

    The keys, types and ranges are :data:`ptm_drake.formats.EXPERIMENT` (the definition the
    JSON Schema is written from); what follows it here needs more than the file: the
    scenes (files that exist and load), the planners' options (their dataclasses' checks),
    increasing instants within the time limit, unique scene names and labels.
    """
    def fail(key: str, reason: str):
        raise ExperimentError(source, key, reason)

    if not isinstance(data, dict):
        fail("", f"expected a mapping at the top level, got {type(data).__name__}")
    tree = EXPERIMENT.check(data, "", Context(fail))
    term = tree["termination"]
    time_limit, max_iterations = term.get("time_limit"), term.get("max_iterations")
    times: tuple[float, ...] = tuple(tree.get("times", ()))
    if any(b <= a for a, b in zip(times, times[1:])):
        fail("times", "the instants must increase")
    if times and time_limit is not None and times[-1] > time_limit:
        fail("times", f"the last instant {times[-1]:g} s exceeds the time limit {time_limit:g} s")

    scenes: list[SceneSpec] = []
    for i, entry in enumerate(data["scenarios"]):
        scenes.extend(resolve_scenes(entry, key=f"scenarios[{i}]", source=source, base=Path(base), fail=fail))
    seen: set[str] = set()
    for s in scenes:
        if s.name in seen:
            fail("scenarios", f"two scenes are named {s.name!r}: give one a different name")
        seen.add(s.name)

    planners = [_planner(fail, entry, f"planners[{i}]") for i, entry in enumerate(tree["planners"])]
    labels = [p.label for p in planners]
    for label in labels:
        if labels.count(label) > 1:
            fail("planners", f"the label {label!r} is used twice: labels must be unique")
    return Experiment(name=tree["name"].strip(), source=source, seed=tree["seed"], runs=tree["runs"],
                      mode=tree["mode"], times=times, time_limit=time_limit, max_iterations=max_iterations,
                      scenes=tuple(scenes), planners=tuple(planners), description=tree["description"])


def _planner(fail, entry: Any, key: str) -> PlannerSpec:
    """A checked planner entry (a name, or {name, label, options}) with its full options."""
    if isinstance(entry, str):
        entry = {"name": entry, "options": {}}
    name = entry["name"]
    label = entry.get("label", name)
    overrides = entry["options"]
    try:
        options = parse_options(name, {str(k): v for k, v in overrides.items()})
    except (ValueError, TypeError) as exc:
        fail(key, str(exc))
    return PlannerSpec(name=name, label=label.strip(), options=options_dict(options),
                       explicit=tuple(str(k) for k in overrides))
