"""Every planner on a 2D scene of 10^5 obstacles: does it honour its time limit, in bounded memory?

    python -m benchmarks.large_scenes                      # 10^5 circles, TimeLimit(1.0), seed 0
    python -m benchmarks.large_scenes --obstacles 20000 --time-limit 0.5

Each planner runs in a fresh subprocess (so its peak resident memory is its own) on the same
seeded random scene: small circles over a 1000 x 1000 square, start and goal in free space at
opposite corners. Printed per planner: status, planning_time_s, the overrun past the limit
(planning_time_s - limit, ms), the problem-building time and the peak RSS (MiB).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

PLANNERS = ["irpa", "rrt", "goal_bias_rrt", "rrt_star", "rrt_connect", "dw_rrt", "bp_rrt_star"]

_WORKER = r"""
import json, resource, sys, time
import numpy as np
from ptm_drake.geometry import ObstacleSet
from ptm_drake.planners import make_planner
from ptm_drake.problem import Problem, TimeLimit
from ptm_drake.space import ObstacleMotionValidator, ObstacleValidityChecker, RealVectorSpace

name, n, limit, seed = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
rng = np.random.default_rng(seed)
side = 1000.0
tic = time.perf_counter()
centers = rng.uniform(0.0, side, (n, 2))
radii = rng.uniform(0.2, 1.0, n)
start, goal = np.array([2.0, 2.0]), np.array([side - 2.0, side - 2.0])
keep = (np.linalg.norm(centers - start, axis=1) > radii + 3) & (np.linalg.norm(centers - goal, axis=1) > radii + 3)
obstacles = ObstacleSet.from_arrays(2, centers[keep], radii[keep], safe_distance=0.1)
space = RealVectorSpace([0.0, 0.0], [side, side])
problem = Problem(space, ObstacleValidityChecker(space, obstacles), ObstacleMotionValidator(space, obstacles),
                  start, goal, 1.0)
build = time.perf_counter() - tic
result = make_planner(name, rng=np.random.default_rng(seed)).solve(problem, TimeLimit(limit))
try:  # VmHWM: Linux carries ru_maxrss across fork and exec (the parent's size)
    rss = next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM")) / 1024.0
except OSError:
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
print(json.dumps({"planner": name, "status": str(result.status.value), "planning_time_s": result.planning_time_s,
                  "build_s": build, "rss_mib": rss, "obstacles": int(keep.sum())}))
"""


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--obstacles", type=int, default=100_000)
    ap.add_argument("--time-limit", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--planners", default=",".join(PLANNERS))
    args = ap.parse_args(argv)
    print("| planner | status | planning time (s) | overrun (ms) | scene build (s) | peak RSS (MiB) |")
    print("|---|---|---|---|---|---|")
    for name in args.planners.split(","):
        proc = subprocess.run([sys.executable, "-c", _WORKER, name, str(args.obstacles), str(args.time_limit),
                               str(args.seed)], capture_output=True, text=True)
        if proc.returncode:
            print(f"| {name} | worker failed: {proc.stderr.strip().splitlines()[-1] if proc.stderr else '?'} |")
            continue
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        over = 1000 * (r["planning_time_s"] - args.time_limit)
        print(f"| {name} | {r['status']} | {r['planning_time_s']:.3f} | {over:+.0f} | {r['build_s']:.2f} | "
              f"{r['rss_mib']:.0f} |")
    print(f"({r['obstacles'] if 'r' in locals() else args.obstacles} circles, TimeLimit({args.time_limit}), seed {args.seed})")


if __name__ == "__main__":
    main()
