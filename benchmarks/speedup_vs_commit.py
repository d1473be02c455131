"""Every planner's median first-solution time on a map: this checkout against an older commit.

The issue's target "every baseline at least 10x faster than today on the paper map" is a
ratio of two codes on one machine, so both run here, in one process tree, interleaved:
rounds alternate between a worker importing this checkout and one importing the other
commit's ``ptm_drake`` (a git worktree made for it), so machine load falls on both alike.
Each worker plans seeds 0..N-1 per planner with the benchmark protocol's defaults (the
planner's self-configured range, first-solution mode, a fresh problem per run) and reports
planning times.

    python -m benchmarks.speedup_vs_commit --old 3f0ce79             # paper-2d, 20 seeds x 3 rounds
    python -m benchmarks.speedup_vs_commit --old 3f0ce79 --scenario ptm_drake/bench/suite/maze-8x8.yaml
    python -m benchmarks.speedup_vs_commit --old 1eb0b85 --build    # an old commit with compiled kernels

Prints one row per planner: solved, median time old and new (ms), new / old; then the same
for the CPU time of the planning thread (``time.thread_time`` around ``solve``), which on a
shared, loaded machine does not count the time the run waited for a core.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from tqdm import tqdm

PLANNERS = ["irpa", "rrt", "goal_bias_rrt", "rrt_star", "rrt_connect", "dw_rrt", "bp_rrt_star"]
ROOT = Path(__file__).resolve().parents[1]

_WORKER = r"""
import json, sys, time
import numpy as np
from ptm_drake.planners import make_planner
from ptm_drake.problem import ExactSolution, TimeLimit
from ptm_drake.scenario import build_problem, load_scenario
scenario, planners, seeds, limit = sys.argv[1], sys.argv[2].split(","), int(sys.argv[3]), float(sys.argv[4])
sc = load_scenario(scenario)
out = {}
for name in planners:
    rows = []
    for seed in range(seeds):
        problem = build_problem(sc)
        planner = make_planner(name, rng=np.random.default_rng(seed))
        cpu = time.thread_time()
        result = planner.solve(problem, TimeLimit(limit) | ExactSolution())  # first-solution mode
        rows.append([bool(result.success), float(result.planning_time_s), time.thread_time() - cpu])
    out[name] = rows
print(json.dumps(out))
"""


def _worktree(commit: str, where: Path, build: bool) -> Path:
    path = where / f"old-{commit}"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-f", str(path), commit],
                   check=True, capture_output=True)
    if build and (path / "setup.py").exists():  # the old commit's compiled kernels, as its install would have them
        subprocess.run([sys.executable, "setup.py", "-q", "build_ext", "--inplace"], cwd=str(path), check=True,
                       capture_output=True)
    return path


def _run(tree: Path, args, planners) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-c", _WORKER, args.scenario, ",".join(planners), str(args.seeds),
                           str(args.time_limit)], env=env, cwd=str(tree), capture_output=True, text=True)
    if proc.returncode:
        raise SystemExit(f"worker in {tree} failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", required=True, help="the commit to compare against")
    ap.add_argument("--scenario", default="paper-2d")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--time-limit", type=float, default=5.0)
    ap.add_argument("--planners", default=",".join(PLANNERS))
    ap.add_argument("--build", action="store_true",
                    help="build the old commit's extension in its worktree (commits that have setup.py); "
                         "without it such a commit runs on its numpy fallback")
    args = ap.parse_args(argv)
    planners = args.planners.split(",")
    times = {side: {p: [] for p in planners} for side in ("old", "new")}
    cpu = {side: {p: [] for p in planners} for side in ("old", "new")}
    solved = {side: {p: 0 for p in planners} for side in ("old", "new")}
    with tempfile.TemporaryDirectory() as tmp:
        old_tree = _worktree(args.old, Path(tmp), args.build)
        try:
            for _ in tqdm(range(args.rounds), desc="rounds (old and new)"):
                for side, tree in (("old", old_tree), ("new", ROOT)):
                    for name, rows in _run(tree, args, planners).items():
                        times[side][name] += [t for _, t, _ in rows]
                        cpu[side][name] += [c for _, _, c in rows]
                        solved[side][name] += sum(ok for ok, _, _ in rows)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old_tree)],
                           capture_output=True)
    total = args.seeds * args.rounds
    print(f"{args.scenario}: median planning time (ms), seeds 0-{args.seeds - 1} x {args.rounds} rounds, "
          f"old = {args.old}, new = this checkout, interleaved")
    for label, table in (("planning time (wall clock)", times), ("CPU time of the planning thread", cpu)):
        print(f"\n{label}, median")
        print(f"| planner | solved old | solved new | old (ms) | new (ms) | new / old |")
        print("|---|---|---|---|---|---|")
        for name in planners:
            old, new = statistics.median(table["old"][name]), statistics.median(table["new"][name])
            print(f"| {name} | {solved['old'][name]}/{total} | {solved['new'][name]}/{total} | {1000 * old:.2f} | "
                  f"{1000 * new:.2f} | {new / old:.3f} |")


if __name__ == "__main__":
    main()
