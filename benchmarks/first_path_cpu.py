"""An experiment's runs in this process, the planners interleaved run by run: CPU and wall time per solve.

``ptm-drake bench`` records wall clock (``planning_time_s``), which on a shared machine
includes the time the process was preempted; this runs the same runs (the same seeds,
problems, options and termination as ``ptm_drake.bench.runner.execute_run``, without the
common simplifier and the record) and also takes the CPU time of each solve
(``time.thread_time``: the planning thread, OMPL's C++ included). For each run index the
planners solve one after the other, the order alternating, so load falls on them alike.

    python -m benchmarks.first_path_cpu EXPERIMENT.yaml
    python -m benchmarks.first_path_cpu EXPERIMENT.yaml --runs 10 --ratio irpa ompl:RRTConnect

Prints per scene and planner the medians of CPU and wall ms, and with ``--ratio A B`` the
ratio of A's median to B's for both.
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict

import numpy as np

from ptm_drake.bench.experiment import load_experiment
from ptm_drake.bench.runner import RunSpec, _planner, _termination, run_seed
from ptm_drake.bench.scenes import problem_for


def _solve(spec: RunSpec) -> tuple[float, float]:
    problem = problem_for(spec.scene)
    planner, _ = _planner(spec)
    t0 = time.thread_time()
    result = planner.solve(problem, _termination(spec))
    return time.thread_time() - t0, result.planning_time_s


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("experiment")
    parser.add_argument("--runs", type=int, default=None, help="runs per scene (default: the experiment's)")
    parser.add_argument("--ratio", nargs=2, metavar=("A", "B"), default=None)
    args = parser.parse_args(argv)
    exp = load_experiment(args.experiment)
    runs = exp.runs if args.runs is None else args.runs
    for scene in exp.scenes:
        times: dict[str, list] = defaultdict(list)
        for run in range(runs):
            planners = exp.planners if run % 2 == 0 else exp.planners[::-1]
            for p in planners:
                spec = RunSpec(exp.name, scene, p.name, p.label, p.options, p.explicit, run,
                               run_seed(exp.seed, scene.name, p.label, run), exp.mode, exp.time_limit,
                               exp.max_iterations)
                times[p.label].append(_solve(spec))
        medians = {label: np.median(np.asarray(v), axis=0) * 1e3 for label, v in times.items()}
        line = " | ".join(f"{label} CPU {m[0]:.2f} wall {m[1]:.2f}" for label, m in medians.items())
        if args.ratio:
            a, b = medians[args.ratio[0]], medians[args.ratio[1]]
            line += f" | {args.ratio[0]} / {args.ratio[1]}: CPU {a[0] / b[0]:.2f}, wall {a[1] / b[1]:.2f}"
        print(f"{scene.name} ({runs} runs, ms medians): {line}", flush=True)


if __name__ == "__main__":
    main()
