"""Figures of the benchmark harness itself: per-run overhead, --jobs scaling, a 10,000-run sweep with a kill.

    python -m benchmarks.bench_harness                 # overhead and scaling (about 2 minutes)
    python -m benchmarks.bench_harness --sweep 10000   # also a 10,000-run sweep of the 2D suite, killed and resumed

1. Overhead: ``execute_run`` in process for runs of about 20 ms (rrt_connect
   on paper-2d at a 2.0 step), its wall time against the run's
   ``planning_time_s`` (problem set-up, the common simplifier, the record);
   then through the local worker pool with one worker: the median time
   between consecutive records in the steady state against a run's planning
   and simplifier time (what is left is set-up, record, transfer and write).
2. Scaling: the same 2N runs with one worker and with two, alternated three
   times, records per second in the steady state, side by side in one run.
3. ``--sweep N``: N runs over the 2D scenes of the bundled suite (short
   iteration limits, so a run takes milliseconds) in a ``ptm-drake bench``
   process killed with SIGKILL part-way, then resumed: runs lost and
   duplicated are counted.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from ptm_drake.bench.experiment import load_experiment
from ptm_drake.bench.runner import execute_run
from ptm_drake.bench.sweep import _execute_local, plan_runs, read_records


def _experiment(directory: Path, runs: int, name: str = "overhead") -> Path:
    path = directory / f"{name}-{runs}.yaml"
    path.write_text(yaml.safe_dump({
        "name": name, "seed": 0, "runs": runs, "termination": {"time_limit": 5.0, "max_iterations": 100000},
        "scenarios": ["paper-2d"], "planners": [{"name": "rrt_connect", "options": {"step": 2.0}}]}))
    return path


def overhead_and_scaling(n: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        small, large = _experiment(tmp, n), _experiment(tmp, 2 * n)  # large: the scaling runs
        specs = plan_runs(load_experiment(small))
        in_process = []
        for spec in specs[: min(n, 100)]:
            t0 = time.perf_counter()
            rec = execute_run(spec)
            in_process.append((time.perf_counter() - t0, rec["planning_time_s"], rec["simplifier_time_s"]))
        wall = statistics.median(w for w, _, _ in in_process)
        plan = statistics.median(p for _, p, _ in in_process)
        simp = statistics.median(s for _, _, s in in_process)
        rest = statistics.median(w - p - s for w, p, s in in_process)
        print(f"in process, {len(in_process)} runs (medians): wall {1e3 * wall:.2f} ms, planning {1e3 * plan:.2f} ms; "
              f"the common simplifier {1e3 * simp:.2f} ms ({100 * simp / plan:.1f} % of planning), the rest of the "
              f"harness (problem, record) {1e3 * rest:.2f} ms ({100 * rest / plan:.1f} %)")
        # Steady state: the median time between consecutive records once the workers run
        # (start-up excluded), job counts alternated three times: the machine is shared.
        gaps: dict[int, list[float]] = {1: [], 2: []}
        work: dict[int, list[float]] = {1: [], 2: []}
        specs_large = plan_runs(load_experiment(large))
        for _ in range(3):
            for jobs in (1, 2):
                t0, stamps = time.perf_counter(), []
                for rec in _execute_local(specs_large, jobs):
                    stamps.append(time.perf_counter() - t0)
                    work[jobs].append(rec["planning_time_s"] + rec["simplifier_time_s"])
                tail = stamps[len(stamps) // 4:]
                gaps[jobs].append(statistics.median(b - a for a, b in zip(tail, tail[1:])))
        for jobs in (1, 2):
            g = statistics.median(gaps[jobs])
            w = statistics.median(work[jobs])
            print(f"--jobs {jobs}: a record every {1e3 * g:.2f} ms in the steady state ({1 / g:.1f} runs/s; "
                  f"repetitions {', '.join(f'{1e3 * x:.1f}' for x in gaps[jobs])} ms); a run's planning + "
                  f"simplifier {1e3 * w:.2f} ms (median)"
                  + (f"; everything else the harness adds per run (set-up, record, transfer, write) "
                     f"{1e3 * (g - w):.2f} ms = {100 * (g - w) / w:.1f} %" if jobs == 1 else ""))
        ratios = [a / b for a, b in zip(gaps[1], gaps[2])]
        print(f"throughput --jobs 2 / --jobs 1: median {statistics.median(ratios):.2f}x over 3 alternating pairs "
              f"({', '.join(f'{r:.2f}' for r in ratios)}; target >= 1.8x)")


def kill_and_resume(total: int, jobs: int) -> None:
    from ptm_drake.cli import suite_experiment

    suite = yaml.safe_load(suite_experiment().read_text())
    base = suite_experiment().parent
    scenes = [s for s in suite["scenarios"] if isinstance(s, str) and "3d" not in s]
    planners = ["rrt_connect", {"name": "irpa", "label": "irpa-plain", "options": {"use_sensors": False}}]
    runs = max(1, -(-total // (len(scenes) * len(planners))))  # at least ``total``
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        path = tmp / "sweep.yaml"
        path.write_text(yaml.safe_dump({
            "name": "sweep", "seed": 0, "runs": runs, "termination": {"max_iterations": 300, "time_limit": 2.0},
            "scenarios": [str(base / s) if s.endswith(".yaml") else s for s in scenes], "planners": planners}))
        planned = load_experiment(path).total_runs
        out = tmp / "out"
        cmd = [sys.executable, "-m", "ptm_drake.cli", "bench", str(path), "--out", str(out), "--jobs", str(jobs),
               "--quiet"]
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        runs_file = out / "runs.jsonl"
        while proc.poll() is None and (not runs_file.exists() or runs_file.stat().st_size < 1):
            time.sleep(0.1)
        while proc.poll() is None and runs_file.read_text().count("\n") < planned // 2:
            time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        killed_at = len(read_records(runs_file))
        done = subprocess.run(cmd + ["--resume"], capture_output=True)
        wall = time.perf_counter() - t0
        records = read_records(runs_file)
        keys = [(r["scenario"], r["planner"], r["run"]) for r in records]
        expected = {(s.scene.name, s.label, s.run) for s in plan_runs(load_experiment(path))}
        print(f"sweep: {planned} runs planned over {len(scenes)} 2D suite scenes x {len(planners)} planners; "
              f"killed (SIGKILL) after {killed_at} records, resumed (exit {done.returncode}); {len(records)} records "
              f"in {wall:.0f} s: lost {len(expected - set(keys))}, duplicated {len(keys) - len(set(keys))}, "
              f"unplanned {len(set(keys) - expected)}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=150, help="N for the overhead and scaling figures")
    ap.add_argument("--sweep", type=int, default=0, help="also run a sweep of this many runs, killed and resumed")
    ap.add_argument("--jobs", type=int, default=2, help="workers of the killed sweep")
    args = ap.parse_args(argv)
    overhead_and_scaling(args.runs)
    if args.sweep:
        kill_and_resume(args.sweep, args.jobs)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
