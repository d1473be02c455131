"""OMPL benchmark log files from ptm-drake benchmark records.

A log holds one scenario (every planner that ran on it) in the layout of
``ompl::tools::Benchmark::saveResultsToStream`` (OMPL 1.6 and 2.x), so that
OMPL's ``ompl_benchmark_statistics`` turns it into the SQLite database that
Planner Arena reads::

    ptm-drake version 0.1.0
    Experiment <scenario>
    3 experiment properties
    max_iterations INTEGER = 100000
    mode TEXT = first_solution
    ptm_drake_experiment TEXT = <experiment>
    Running on <host>
    Starting at 2026-05-09 07:35:25
    <<<|
    <setup text>
    |>>>
    <<<|
    |>>>
    <seed> is the random seed
    <T> seconds per run
    <M> MB per run
    <R> runs per planner
    <C> seconds spent to collect the data
    1 enum type
    status|Unknown status|Invalid start|...
    <P> planners
    geometric_<label>
    <K> common properties          (the planner's options, "key = value")
    <N> properties for each run    (one "name TYPE" line each, sorted)
    <n> runs
    v1; v2; ...; vN;               (one line per run, each value followed by "; "; empty = NULL)
    2 progress properties for each run   (anytime mode only)
    best cost REAL
    time REAL
    <n> runs
    b,t,;b,t,;...                  (one line per run)
    .

:data:`RUN_PROPERTIES` maps record keys to the properties (OMPL's names where
OMPL has one); docs/benchmarking.md, "OMPL logs and Planner Arena", explains
the mapping, missing values and planner names.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Iterable
from datetime import datetime, timezone
from pathlib import Path

import ptm_drake

LIBRARY_NAME = "ptm-drake"
PLANNER_PREFIX = "geometric_"

STATUS_DESCRIPTIONS = (
    "Unknown status", "Invalid start", "Invalid goal", "Unrecognized goal type", "Timeout",
    "Approximate solution", "Exact solution", "Crash", "Abort", "Infeasible",
)
"""``ompl::base::PlannerStatus::StatusType`` in index order, as ``asString()`` names them
(OMPL 2.0.1 prints "Unknown status" for ABORT and INFEASIBLE; we name them)."""

STATUS_INDEX = {
    "invalid_start": 1,   # INVALID_START
    "invalid_goal": 2,    # INVALID_GOAL
    "timeout": 4,         # TIMEOUT
    "exact_solution": 6,  # EXACT_SOLUTION
    "error": 7,           # CRASH
    "no_solution": 8,     # ABORT: "did not find a solution for some other reason"
}
"""Our ``status`` -> the value of OMPL's ``status ENUM`` property."""

PROGRESS_PROPERTIES = ("best cost REAL", "time REAL")
"""Progress properties of anytime runs, in OMPL's (sorted) order; best cost = best path length."""


def _is_number(value) -> bool:
    return value is not None and not isinstance(value, bool) and math.isfinite(float(value))


def _real(value) -> str:
    """A REAL field: ``repr`` of the float (round-trips); empty (NULL) for None, NaN and inf."""
    return repr(float(value)) if _is_number(value) else ""


def _integer(value) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    return str(int(value))


def _boolean(value) -> str:
    """A BOOLEAN field as OMPL writes it (``std::to_string(bool)``): 1 or 0; empty for None."""
    return "" if value is None else str(int(bool(value)))


def _solved(record: dict) -> bool:
    return bool(record.get("success"))


def _if_solved(fmt: Callable, key: str) -> Callable[[dict], str]:
    """A solution property: written for solved runs only, as OMPL does."""
    return lambda r: fmt(r.get(key)) if _solved(r) else ""


def _status_index(record: dict) -> str:
    status = record.get("status")
    if status not in STATUS_INDEX:
        raise ValueError(f"planner {record.get('planner')!r}, run {record.get('run')!r}: "
                         f"unknown status {status!r} (expected one of {sorted(STATUS_INDEX)})")
    return str(STATUS_INDEX[status])


RUN_PROPERTIES: dict[str, Callable[[dict], str]] = {
    # OMPL's own properties (Benchmark.cpp)
    "time REAL": lambda r: _real(r.get("planning_time_s")),
    "solved BOOLEAN": lambda r: _boolean(r.get("success")),
    "status ENUM": _status_index,
    "approximate solution BOOLEAN": lambda r: "0" if _solved(r) else "",
    "solution length REAL": _if_solved(_real, "path_length"),
    # a reported solution passed the problem's motion validator (Planner._check_solution),
    # which is what OMPL's PathGeometric::check() tells
    "correct solution BOOLEAN": lambda r: "1" if _solved(r) else "",
    "simplified solution length REAL": _if_solved(_real, "path_length_simplified"),
    "simplified correct solution BOOLEAN": _if_solved(_boolean, "simplified_valid"),
    "graph states INTEGER": lambda r: _integer(r.get("expanded_nodes")),
    # ours
    "raw solution length REAL": _if_solved(_real, "path_length_raw"),
    "search time REAL": lambda r: _real(r.get("search_time_s")),
    "iterations INTEGER": lambda r: _integer(r.get("iterations")),
    "collision checks INTEGER": lambda r: _integer(r.get("collision_checks")),
    "clearance queries INTEGER": lambda r: _integer(r.get("clearance_queries")),
    "reference length REAL": lambda r: _real(r.get("reference_length")),
    "seed INTEGER": lambda r: _integer(r.get("seed")),
    "run index INTEGER": lambda r: _integer(r.get("run")),
}
"""Run property ("name TYPE", as in the log) -> its value (a string, empty for NULL) from a record."""


def _token(text, default: str) -> str:
    """One whitespace-free token (the parser keeps only the last token of these lines)."""
    token = re.sub(r"\s+", "_", str(text if text is not None else "").strip())
    return token or default


def _one_line(text) -> str:
    return re.sub(r"[\x00-\x1f\x7f]+", " ", str(text)).strip()


def _block(text: str) -> str:
    """Text for a ``<<<|`` ... ``|>>>`` block: newline-terminated, no line opening with ``|>>>``."""
    lines = str(text).replace("\r\n", "\n").replace("\r", "\n").split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    return "".join((" " + line if line.startswith("|>>>") else line) + "\n" for line in lines)


def planner_log_name(label: str) -> str:
    """The planner's name in a log: ``geometric_<label>``, whitespace and control characters
    replaced by ``_`` (the name is one line; ``:`` and ``-`` are kept)."""
    return PLANNER_PREFIX + re.sub(r"[\s\x00-\x1f\x7f]", "_", str(label))


def log_file_name(scenario: str) -> str:
    """``<scenario>.log`` with every character outside ``[A-Za-z0-9._-]`` replaced by ``_``
    (and no leading ``.`` or ``-``, so the name is neither hidden nor read as an option)."""
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", str(scenario)).lstrip(".-")
    return (stem or "scenario") + ".log"


def _start_time(date: str | None, records: list[dict]) -> str:
    """OMPL's ``time::as_string`` layout, ``YYYY-MM-DD HH:MM:SS`` (UTC when the ISO string has an offset)."""
    if date is None:
        dates = [r["date"] for r in records if r.get("date")]
        if not dates:
            return datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S")
        date = min(dates, key=lambda d: _parse_date(d) or datetime.max)
    parsed = _parse_date(date)
    return parsed.strftime("%Y-%m-%d %H:%M:%S") if parsed else _one_line(date)


def _parse_date(text: str) -> datetime | None:
    try:
        parsed = datetime.fromisoformat(str(text))
    except ValueError:
        return None
    if parsed.tzinfo is not None:
        parsed = parsed.astimezone(timezone.utc).replace(tzinfo=None)
    return parsed


def _first(records: Iterable[dict], key: str, default=None):
    return next((r[key] for r in records if r.get(key) is not None), default)


def _group_by_planner(records: list[dict]) -> dict[str, list[dict]]:
    planners: dict[str, list[dict]] = {}
    for record in records:
        planners.setdefault(str(record["planner"]), []).append(record)
    names: dict[str, str] = {}
    for label, runs in planners.items():
        name = planner_log_name(label)
        if name in names:
            raise ValueError(f"planner labels {names[name]!r} and {label!r} both become {name!r} in the log")
        names[name] = label
        options = runs[0].get("options") or {}
        for r in runs[1:]:
            if (r.get("options") or {}) != options:
                raise ValueError(f"planner {label!r}: runs {runs[0].get('run')!r} and {r.get('run')!r} "
                                 f"have different options")
        runs.sort(key=lambda r: (r.get("run") if r.get("run") is not None else -1, r.get("seed") or 0))
    return planners


def _default_setup(experiment: str, scenario: str, records: list[dict], labels: Iterable[str]) -> str:
    versions = _first(records, "versions", {}) or {}
    lines = [
        f"{LIBRARY_NAME} benchmark: experiment {experiment}, scenario {scenario}",
        f"mode: {_first(records, 'mode', 'first_solution')}",
        f"termination: {json.dumps(_first(records, 'termination', {}), sort_keys=True)}",
        f"versions: {json.dumps(versions, sort_keys=True)}",
        "planners (label -> name in this log):",
    ]
    lines = [_one_line(line) for line in lines]
    lines += [f"  {_one_line(label)} -> {planner_log_name(label)}" for label in labels]
    return "\n".join(lines) + "\n"


def _option_value(value) -> str:
    return value if isinstance(value, str) else json.dumps(value, sort_keys=True, separators=(",", ":"))


def _planner_section(label: str, runs: list[dict]) -> list[str]:
    options = runs[0].get("options") or {}
    lines = [planner_log_name(label), f"{len(options)} common properties"]
    lines += [f"{_one_line(k)} = {_one_line(_option_value(options[k]))}" for k in sorted(options)]
    values = [{name: fn(r) for name, fn in RUN_PROPERTIES.items()} for r in runs]
    # like OMPL: the properties any run of this planner has, sorted by name
    properties = sorted(name for name in RUN_PROPERTIES if any(v[name] for v in values))
    lines.append(f"{len(properties)} properties for each run")
    lines += properties
    lines.append(f"{len(runs)} runs")
    lines += ["".join(f"{v[name]}; " for name in properties) for v in values]
    if any(r.get("best_lengths") is not None for r in runs):
        lines.append(f"{len(PROGRESS_PROPERTIES)} progress properties for each run")
        lines += PROGRESS_PROPERTIES
        lines.append(f"{len(runs)} runs")
        for r in runs:
            samples = [(t, best) for t, best in (r.get("best_lengths") or []) if _is_number(t)]
            lines.append("".join(f"{_real(best)},{_real(t)},;" for t, best in samples))
    lines.append(".")
    return lines


def write_ompl_log(path, records: list[dict], *, experiment: str, scenario: str, time_limit: float,
                   memory_limit_mb: float = 4096.0, runs_per_planner: int | None = None, seed: int = 0,
                   host: str | None = None, date: str | None = None, setup: str = "") -> None:
    """Write one OMPL benchmark log with the runs of ``scenario`` in ``experiment``.

    ``records`` may hold other scenarios and experiments: only matching records are written.
    Planners appear in the order of their first record, runs in ``run`` order. ``host`` defaults
    to the records' host, ``date`` to their earliest date, ``runs_per_planner`` to the largest
    run count, ``setup`` (the setup block) to a summary of mode, termination, versions and
    planner names. Raises ValueError when no record matches, a status is unknown, two labels
    map to one planner name, or one label's runs have different options.
    """
    selected = [r for r in records if r.get("scenario") == scenario and r.get("experiment") == experiment]
    if not selected:
        raise ValueError(f"no records for experiment {experiment!r}, scenario {scenario!r}")
    if not float(time_limit) > 0:
        raise ValueError(f"time_limit must be > 0, got {time_limit!r}")
    planners = _group_by_planner(selected)
    termination = _first(selected, "termination", {}) or {}
    properties = {
        "mode TEXT": _first(selected, "mode", "first_solution"),
        "ptm_drake_experiment TEXT": experiment,
    }
    if termination.get("max_iterations") is not None:
        properties["max_iterations INTEGER"] = int(termination["max_iterations"])
    version = (_first(selected, "versions", {}) or {}).get("ptm_drake") or ptm_drake.__version__
    total_time = math.fsum(float(r["planning_time_s"]) for r in selected if _is_number(r.get("planning_time_s")))
    lines = [
        f"{LIBRARY_NAME} version {_token(version, '0.0.0')}",
        f"Experiment {_token(scenario, 'NO_NAME')}",
        f"{len(properties)} experiment properties",
        *(f"{name} = {_token(properties[name], '-')}" for name in sorted(properties)),
        f"Running on {_token(host if host is not None else _first(selected, 'host'), 'UNKNOWN')}",
        f"Starting at {_start_time(date, selected)}",
        "<<<|",
        _block(setup or _default_setup(experiment, scenario, selected, planners)) + "|>>>",
        "<<<|",
        "|>>>",
        f"{int(seed)} is the random seed",
        f"{float(time_limit)!r} seconds per run",
        f"{float(memory_limit_mb)!r} MB per run",
        f"{runs_per_planner if runs_per_planner is not None else max(map(len, planners.values()))} runs per planner",
        f"{total_time!r} seconds spent to collect the data",
        "1 enum type",
        "|".join(("status", *STATUS_DESCRIPTIONS)),
        f"{len(planners)} planners",
    ]
    for label, runs in planners.items():
        lines += _planner_section(label, runs)
    with open(path, "w", encoding="utf-8", newline="\n") as f:
        f.write("\n".join(lines) + "\n")


def write_ompl_logs(directory, records: list[dict], *, experiment: str, time_limit: float,
                    memory_limit_mb: float = 4096.0, runs_per_planner: int | None = None, seed: int = 0,
                    host: str | None = None, date: str | None = None, setup: str = "") -> list[Path]:
    """Write ``<directory>/<scenario>.log`` (see :func:`log_file_name`) for every scenario of
    ``experiment`` in ``records``, in order of first appearance; return the paths."""
    scenarios = list(dict.fromkeys(r["scenario"] for r in records if r.get("experiment") == experiment))
    if not scenarios:
        raise ValueError(f"no records for experiment {experiment!r}")
    files: dict[str, str] = {}
    for scenario in scenarios:
        name = log_file_name(scenario)
        if name in files:
            raise ValueError(f"scenarios {files[name]!r} and {scenario!r} both map to the log file {name!r}")
        files[name] = scenario
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, scenario in files.items():
        path = directory / name
        write_ompl_log(path, records, experiment=experiment, scenario=scenario, time_limit=time_limit,
                       memory_limit_mb=memory_limit_mb, runs_per_planner=runs_per_planner, seed=seed,
                       host=host, date=date, setup=setup)
        paths.append(path)
    return paths
