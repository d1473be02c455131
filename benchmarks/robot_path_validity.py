"""Do the robot's claimed solutions hold? Planned paths re-checked densely.

Plans ddr_arm with Drake's collision checker
(``ptm_drake.systems.scene.make_scenario_drake_problem``) for each scene, planner and
seed, then re-checks every claimed solution independently of the planner:
every segment with the problem's own motion validator, and points every
``--spacing`` (planning-space units) along each segment with the problem's
validity checker (:func:`ptm_drake.validation.check_path`). Prints one line
per scene and planner: claimed solutions, how many fail the re-check, and
the planning time and checks.

    python -m benchmarks.robot_path_validity                  # paper-2d, paper-3d; irpa, rrt_connect; seeds 0-9
    python -m benchmarks.robot_path_validity --joints all --scenes paper-2d --seeds 3
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np
from tqdm import tqdm

from ptm_drake.planners import make_planner
from ptm_drake.problem import TimeLimit
from ptm_drake.validation import check_path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=["paper-2d", "paper-3d"])
    ap.add_argument("--planners", nargs="+", default=["irpa", "rrt_connect"])
    ap.add_argument("--joints", default="base", choices=["base", "arm", "all"])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--time-limit", type=float, default=20.0)
    ap.add_argument("--spacing", type=float, default=0.01)
    args = ap.parse_args(argv)

    from ptm_drake.systems.scene import make_scenario_drake_problem

    rows = []
    jobs = [(s, p, k) for s in args.scenes for p in args.planners for k in range(args.seeds)]
    runs: dict[tuple[str, str], list] = {}
    for scene, planner, seed in tqdm(jobs, desc="plan + re-check", unit="run"):
        problem = make_scenario_drake_problem(scene, joints=args.joints)
        result = make_planner(planner, rng=np.random.default_rng(seed)).solve(problem, TimeLimit(args.time_limit))
        check = check_path(result.path, problem.validity, problem.motion, spacing=args.spacing) if result.success else None
        runs.setdefault((scene, planner), []).append((result, check))
    print(f"joints={args.joints}, seeds 0-{args.seeds - 1}, time limit {args.time_limit:g} s, "
          f"dense spacing {args.spacing:g}")
    print(f"{'scene':10s} {'planner':12s} {'claimed':>7s} {'fail':>5s} {'seg-rej':>7s} {'pts-bad':>7s} "
          f"{'t med (s)':>9s} {'checks med':>10s}")
    total_claimed = total_fail = 0
    for (scene, planner), rs in runs.items():
        claimed = [(r, c) for r, c in rs if r.success]
        fail = [c for _, c in claimed if not c.valid]
        total_claimed += len(claimed)
        total_fail += len(fail)
        seg = sum(1 for c in fail if c.rejected_segments)
        pts = sum(c.invalid_points for c in fail)
        t = statistics.median(r.planning_time_s for r, _ in rs)
        n = statistics.median(r.collision_checks for r, _ in rs)
        rows.append((scene, planner, len(claimed), len(fail), seg, pts, t, n))
        print(f"{scene:10s} {planner:12s} {len(claimed):7d} {len(fail):5d} {seg:7d} {pts:7d} {t:9.3f} {n:10.0f}")
    print(f"total: {total_fail} of {total_claimed} claimed solutions fail the dense re-check")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
