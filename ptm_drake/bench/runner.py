"""One benchmark run: a picklable :class:`RunSpec` in, one JSON-ready record out.

:func:`execute_run` is what every worker executes, in a local process or
on a Dask worker, so a record depends only on its spec: the run's seed is
derived from (experiment seed, scene, planner label, run index) by
:func:`run_seed`, never from the order of execution. The protocol
(docs/benchmarking.md) is applied here, the same for every planner:

* termination: the experiment's time and/or iteration limit; in
  ``first_solution`` mode also :class:`~ptm_drake.problem.ExactSolution`,
  so anytime planners stop at their first exact solution like every other;
  in ``anytime`` mode the planners whose options bound their refinement
  (``refine_iterations``) refine until terminated, unless the experiment set
  that option, and the best length is recorded at the experiment's times;
* the path as returned (``path_length``), the raw search path
  (``path_length_raw``), and the path after the common simplifier
  (``path_length_simplified``, :func:`ptm_drake.simplify.simplify_path`),
  re-checked (``simplified_valid``);
* every geometric query counted (``collision_checks``,
  ``clearance_queries``); the simplifier's own checks are not the planner's
  and are reported apart (``simplifier_checks``).
"""

from __future__ import annotations

import hashlib
import math
import platform
import socket
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from typing import Any

import numpy as np

from ptm_drake.bench.scenes import SceneSpec, problem_for

__all__ = ["RunSpec", "run_seed", "execute_run", "run_key", "package_versions"]


@dataclass(frozen=True)
class RunSpec:
    experiment: str
    scene: SceneSpec
    planner: str
    """The planner's name (``make_planner``)."""
    label: str
    options: dict[str, Any]
    explicit: tuple[str, ...]
    run: int
    seed: int
    mode: str
    time_limit: float | None
    max_iterations: int | None
    times: tuple[float, ...] = field(default=())

    @property
    def key(self) -> tuple[str, str, int]:
        return (self.scene.name, self.label, self.run)


def _stable_int(text: str) -> int:
    return int.from_bytes(hashlib.sha256(text.encode("utf-8")).digest()[:8], "little")


def run_seed(experiment_seed: int, scene: str, label: str, run: int) -> int:
    """The run's seed: a function of (experiment seed, scene, planner label, run index) only."""
    seq = np.random.SeedSequence([int(experiment_seed), _stable_int(scene), _stable_int(label), int(run)])
    return int(seq.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


def run_key(record: dict) -> tuple[str, str, int]:
    return (record["scenario"], record["planner"], int(record["run"]))


def package_versions() -> dict[str, str | None]:
    """ptm_drake, numpy, drake and ompl versions (None when not installed): the records' ``versions``."""
    from ptm_drake.provenance import package_versions as versions

    return versions()


_VERSIONS: dict | None = None
_HOST: str | None = None


def _finite(x) -> float | None:
    return float(x) if x is not None and math.isfinite(float(x)) else None


def _termination(spec: RunSpec):
    from ptm_drake.problem import ExactSolution, IterationLimit, TimeLimit

    parts = []
    if spec.time_limit is not None:
        parts.append(TimeLimit(spec.time_limit))
    if spec.max_iterations is not None:
        parts.append(IterationLimit(spec.max_iterations))
    if spec.mode == "first_solution":
        parts.append(ExactSolution())
    term = parts[0]
    for p in parts[1:]:
        term = term | p
    return term


def _planner(spec: RunSpec):
    import dataclasses

    from ptm_drake.planners import make_planner, parse_options

    options = parse_options(spec.planner, {})
    values = {k: (tuple(v) if isinstance(v, list) else v) for k, v in spec.options.items()}
    options = dataclasses.replace(options, **values)
    if spec.mode == "anytime" and hasattr(options, "refine_iterations") and "refine_iterations" not in spec.explicit:
        options = dataclasses.replace(options, refine_iterations=None)
    return make_planner(spec.planner, rng=np.random.default_rng(spec.seed), options=options), options


class _BestLengthRecorder:
    """Observer: the best exact solution length known at each of the given instants."""

    def __init__(self, times: tuple[float, ...]):
        self.times = times
        self.values: list[float | None] = []

    def __call__(self, progress, trees) -> None:
        while len(self.values) < len(self.times) and progress.elapsed >= self.times[len(self.values)]:
            self.values.append(_finite(progress.best_length))

    def finish(self, elapsed: float, final_length: float | None) -> list[list]:
        # After the planner returned, its answer stands for the remaining instants.
        while len(self.values) < len(self.times):
            t = self.times[len(self.values)]
            self.values.append(final_length if t >= elapsed else None)
        return [[t, v] for t, v in zip(self.times, self.values)]


def _single_threaded() -> None:
    """One run, one core: BLAS thread pools limited to one thread in the process that runs
    benchmarks (OpenBLAS starts one thread per core, so N workers would oversubscribe N cores)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return
    threadpool_limits(limits=1)


def execute_run(spec: RunSpec) -> dict:
    """Plan once under the protocol and return the run's record (see docs/benchmarking.md)."""
    global _VERSIONS, _HOST
    from ptm_drake.problem import path_length
    from ptm_drake.simplify import simplify_path

    if _VERSIONS is None:
        _VERSIONS, _HOST = package_versions(), socket.gethostname()
        _single_threaded()
    problem = problem_for(spec.scene)
    planner, options = _planner(spec)
    observer = _BestLengthRecorder(spec.times) if spec.mode == "anytime" else None
    result = planner.solve(problem, _termination(spec), observer=observer)
    result.seed = spec.seed
    record = result.to_json_dict()
    record["scenario"] = spec.scene.name
    record["planner"] = spec.label
    raw = result.raw_path if result.raw_path is not None else result.path
    simplified_length = simplified_valid = None
    simplifier_checks = 0
    simplifier_time = 0.0
    if result.success:
        t0 = time.perf_counter()
        simplified = simplify_path(result.path, problem.motion, extent=problem.space.extent)
        simplifier_time = time.perf_counter() - t0
        simplified_length, simplified_valid = simplified.length, simplified.valid
        simplifier_checks = simplified.motion_checks
    from ptm_drake.bench.experiment import options_dict

    record.update({
        "experiment": spec.experiment,
        "run": spec.run,
        "planner_name": spec.planner,
        "options": options_dict(options),
        "termination": {"time_limit": spec.time_limit, "max_iterations": spec.max_iterations},
        "mode": spec.mode,
        "path_length_raw": path_length(raw) if result.success else None,
        "path_length_simplified": simplified_length,
        "simplified_valid": simplified_valid,
        "simplifier_checks": simplifier_checks,
        "simplifier_time_s": simplifier_time,
        "clearance_queries": int(result.clearance_queries),
        "search_time_s": float(result.search_time_s),
        "reference_length": spec.scene.reference_length,
        "versions": _VERSIONS,
        "host": _HOST,
        "python": platform.python_version(),
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    })
    if observer is not None:
        record["best_lengths"] = observer.finish(result.planning_time_s,
                                                 result.path_length if result.success else None)
    return _json_ready(record)


def _json_ready(value):
    """Plain JSON values: numpy scalars and arrays converted, non-finite floats as None."""
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_ready(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def timed_execute(spec: RunSpec) -> tuple[dict, float]:
    """:func:`execute_run` and the wall-clock time it took (for the harness-overhead figure)."""
    t0 = time.perf_counter()
    record = execute_run(spec)
    return record, time.perf_counter() - t0
