"""Running an experiment: every (scene, planner, run), local worker processes or Dask, resumable.

:func:`plan_runs` lists the runs in interleaved order (run index outermost,
then scenes, then planners), so machine load falls on all planners alike.
:func:`run_experiment` executes them and appends one JSON line per run to
``DIR/runs.jsonl``, written by this process alone and flushed as each run
ends. With ``resume=True`` the runs already recorded there are skipped; a
last line cut short by a kill is dropped (and that run done again), so a
sweep killed at any moment and resumed ends with exactly one record per
planned run. At the end ``DIR/<scene>.log`` holds each scene's runs in
OMPL's benchmark log format (:mod:`ptm_drake.bench.ompl_log`).
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing import get_context
from pathlib import Path

from ptm_drake.bench.experiment import Experiment
from ptm_drake.bench.runner import RunSpec, execute_run, run_key, run_seed

__all__ = ["BenchError", "plan_runs", "read_records", "run_experiment", "RUNS_FILE"]

log = logging.getLogger(__name__)

RUNS_FILE = "runs.jsonl"


class BenchError(ValueError):
    """A benchmark cannot start or resume: one line saying why."""


def plan_runs(experiment: Experiment) -> list[RunSpec]:
    """Every run of the experiment, interleaved across scenes and planners."""
    out = []
    for run in range(experiment.runs):
        for scene in experiment.scenes:
            for p in experiment.planners:
                out.append(RunSpec(
                    experiment=experiment.name, scene=scene, planner=p.name, label=p.label, options=p.options,
                    explicit=p.explicit, run=run, seed=run_seed(experiment.seed, scene.name, p.label, run),
                    mode=experiment.mode, time_limit=experiment.time_limit,
                    max_iterations=experiment.max_iterations, times=experiment.times))
    return out


def read_records(path: Path, *, repair: bool = False) -> list[dict]:
    """The records of a runs file. A last line without its newline (a write cut short by a
    kill) is dropped, and with ``repair`` cut from the file; any other bad line is an error."""
    path = Path(path)
    if not path.exists():
        return []
    data = path.read_bytes()
    records, good_end, start = [], 0, 0
    lines = data.split(b"\n")
    for number, line in enumerate(lines, 1):
        end = start + len(line) + 1
        last = number == len(lines)
        if last and not line:
            break
        if last:  # no newline after it: an interrupted write
            log.warning("%s: dropping an unfinished last line (%d bytes)", path, len(line))
            break
        try:
            rec = json.loads(line)
            if not isinstance(rec, dict) or not {"scenario", "planner", "run"} <= rec.keys():
                raise ValueError("not a run record")
        except ValueError as exc:
            raise BenchError(f"{path}: line {number} is not a run record ({exc}); move the file away or fix it") \
                from None
        records.append(rec)
        good_end = end
        start = end
    if repair and good_end < len(data):
        with open(path, "r+b") as f:
            f.truncate(good_end)
    return records


def _check_out_dir(out: Path, experiment: Experiment, resume: bool) -> list[dict]:
    if out.exists() and not out.is_dir():
        raise BenchError(f"--out {out}: exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BenchError(f"--out {out}: cannot create the directory ({exc.strerror or exc})") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise BenchError(f"--out {out}: the directory is not writable")
    runs = out / RUNS_FILE
    if runs.exists() and runs.stat().st_size and not resume:
        raise BenchError(f"--out {out}: {RUNS_FILE} already holds runs; pass --resume to continue that sweep, "
                         f"or choose another directory")
    records = read_records(runs, repair=True) if resume else []
    other = {r.get("experiment") for r in records} - {experiment.name}
    if other:
        raise BenchError(f"--out {out}: {RUNS_FILE} holds runs of another experiment ({sorted(map(str, other))[0]!r})")
    return records


TASKS_PER_WORKER = 200
"""With OMPL's BIT* in the sweep, local workers are replaced after this many runs: BIT* keeps
every run's samples alive until its process exits (a static set in OMPL), so memory must not
grow with the sweep. Without it workers live for the whole sweep (a new worker costs a
second or two of start-up)."""

_LEAKY_PLANNERS = ("ompl:BITstar",)


def _execute_local(specs: list[RunSpec], jobs: int) -> Iterator[dict]:
    # spawn: workers start clean (no forked Drake or BLAS threads); each imports the package once.
    # --jobs 1 uses one worker too, so every run executes the same way whatever the job count.
    recycle = TASKS_PER_WORKER if any(s.planner in _LEAKY_PLANNERS for s in specs) else None
    with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn"), max_tasks_per_child=recycle) as pool:
        pending, queue = set(), iter(specs)
        for spec in queue:
            pending.add(pool.submit(execute_run, spec))
            if len(pending) >= 2 * jobs:
                break
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                yield f.result()
                nxt = next(queue, None)
                if nxt is not None:
                    pending.add(pool.submit(execute_run, nxt))


def _execute_dask(specs: list[RunSpec], address: str, window: int) -> Iterator[dict]:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise BenchError("--scheduler needs dask.distributed: pip install 'ptm-drake[dask]'") from None
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise BenchError(f"--scheduler {address}: cannot connect ({exc})") from None
    try:
        queue = iter(specs)
        first = [client.submit(execute_run, s, pure=False) for s in (next(queue, None) for _ in range(window)) if s]
        stream = as_completed(first)
        for f in stream:
            yield f.result()
            nxt = next(queue, None)
            if nxt is not None:
                stream.add(client.submit(execute_run, nxt, pure=False))
    finally:
        client.close()


def run_experiment(experiment: Experiment, out, *, jobs: int | None = None, scheduler: str | None = None,
                   resume: bool = False, progress: bool = True) -> list[dict]:
    """Run (or finish) the experiment into ``out``; returns every record of the sweep."""
    out = Path(out)
    if jobs is None:
        jobs = os.cpu_count() or 1
    if jobs < 1:
        raise BenchError(f"--jobs must be >= 1, got {jobs}")
    records = _check_out_dir(out, experiment, resume)
    specs = plan_runs(experiment)
    planned = {s.key for s in specs}
    done = {run_key(r) for r in records}
    stray = done - planned
    if stray:
        raise BenchError(f"--out {out}: {RUNS_FILE} holds runs this experiment does not plan "
                         f"(e.g. {sorted(stray)[0]}): was the experiment file changed?")
    todo = [s for s in specs if s.key not in done]
    log.info("%s: %d runs planned, %d already recorded, %d to run", experiment.name, len(specs), len(done), len(todo))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(specs), initial=len(done), unit="run", desc=experiment.name, dynamic_ncols=True)
    stream = _execute_dask(todo, scheduler, 4 * max(jobs, 1)) if scheduler else _execute_local(todo, jobs)
    with open(out / RUNS_FILE, "a", encoding="utf-8") as f:
        for rec in stream:
            f.write(json.dumps(rec, allow_nan=False, default=_json_default) + "\n")
            f.flush()
            records.append(rec)
            if bar is not None:
                bar.set_postfix_str(f"{rec['scenario']} / {rec['planner']}", refresh=False)
                bar.update(1)
    if bar is not None:
        bar.close()
    write_logs(experiment, records, out)
    return records


def _json_default(value):
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def write_logs(experiment: Experiment, records: list[dict], out: Path) -> list[Path]:
    """``out/<scene>.log`` in OMPL's benchmark format for every scene with records."""
    from ptm_drake.bench.ompl_log import write_ompl_logs

    if not records:
        return []
    limit = experiment.time_limit
    if limit is None:  # iteration-limited: the longest run stands for the limit
        limit = max((float(r["planning_time_s"]) for r in records), default=1.0) or 1.0
    return write_ompl_logs(out, records, experiment=experiment.name, time_limit=limit,
                           runs_per_planner=experiment.runs, seed=experiment.seed)
