"""CPU seconds per robot solve: IRPA and OMPL's RRTConnect through the same Drake checker.

The four problems of ``benchmarks/experiments/robot.yaml`` (base on paper-2d and paper-3d,
arm, all joints), seeds 0-9, the two planners interleaved per problem and seed, each run on
a fresh problem. Process time, not wall time: on a shared machine the wall time of a run
depends on what else runs, its CPU time much less. Prints per problem and planner the
solved runs, CPU seconds per solve, solved per CPU second and per wall second, and the
median path length.

    python -m benchmarks.robot_cpu [--seeds 10]
"""

from __future__ import annotations

import argparse
import collections
import time

import numpy as np

PROBLEMS = {
    "paper-2d, base": dict(scenario="paper-2d", joints="base"),
    "paper-3d, base": dict(scenario="paper-3d", joints="base"),
    "paper-2d, arm": dict(scenario="paper-2d", joints="arm", base_pose=[18.0, 11.5, 1.5707963],
                          start=[1.57, 1.3, 0.3, 0.0, 0.0, 0.0], goal=[-1.57, 1.3, 0.3, 0.0, 0.0, 0.0]),
    "paper-2d, all joints": dict(scenario="paper-2d", joints="all",
                                 start=[3.0, 8.0, 0.0, 1.57, 1.3, 0.3, 0.0, 0.0, 0.0],
                                 goal=[11.0, 16.0, 1.0, -1.57, 1.3, 0.3, 0.0, 0.0, 0.0]),
}
PLANNERS = ("irpa", "ompl:RRTConnect")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--time-limit", type=float, default=20.0)
    args = ap.parse_args(argv)

    from ptm_drake.planners import make_planner
    from ptm_drake.problem import ExactSolution, TimeLimit
    from ptm_drake.systems.scene import make_scenario_drake_problem

    cpu, wall, lengths = (collections.defaultdict(list) for _ in range(3))
    solved = collections.Counter()
    for seed in range(args.seeds):
        for name, kwargs in PROBLEMS.items():
            for planner in PLANNERS:
                problem = make_scenario_drake_problem(**kwargs)
                t0 = time.process_time()
                result = make_planner(planner, rng=np.random.default_rng(seed)).solve(
                    problem, TimeLimit(args.time_limit) | ExactSolution())
                cpu[name, planner].append(time.process_time() - t0)
                wall[name, planner].append(result.planning_time_s)
                solved[name, planner] += bool(result.success)
                if result.success:
                    lengths[name, planner].append(result.path_length)
    print(f"seeds 0-{args.seeds - 1}, time limit {args.time_limit:g} s")
    print(f"{'problem':22s} {'planner':16s} {'solved':>6s} {'cpu/solve':>9s} {'per cpu-s':>9s} "
          f"{'per wall-s':>10s} {'length':>7s}")
    for name in PROBLEMS:
        for planner in PLANNERS:
            k = (name, planner)
            length = float(np.median(lengths[k])) if lengths[k] else float("nan")
            print(f"{name:22s} {planner:16s} {solved[k]:6d} {np.mean(cpu[k]):9.3f} {solved[k] / sum(cpu[k]):9.2f} "
                  f"{solved[k] / sum(wall[k]):10.2f} {length:7.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
