"""IRPA's post-processing and automatic sensor deployment: the numpy routes against the compiled ones.

Both routes run in this process, interleaved per seed (the order alternating), so machine
load falls on both alike: the numpy routes are ``postprocess.COMPILED = False`` and
``sensors.COMPILED_DEPLOYMENT = False`` (the code before the compiled routes), the compiled
ones the defaults. Each run is a fresh problem and ``make_planner("irpa",
rng=np.random.default_rng(seed)).solve(problem, TimeLimit(5.0))``; the first of two passes
over the seeds warms up and is not counted.

    python -m benchmarks.irpa_postprocess_time                                     # paper-2d, seeds 0-39
    python -m benchmarks.irpa_postprocess_time --scenario ptm_drake/bench/suite/bugtrap-cup.yaml --seeds 20

Prints, per route, medians of: planning_time_s, search_time_s and their difference (wall
clock; the difference is the post-processing plus Planner.solve's re-check of the solution
and the result's arrays), and the CPU time (``time.thread_time``) of the whole solve, of
``refine`` and of ``IRPA._sensors`` (the deployment: 0 for a scenario whose sensors were
deployed when the problem was built, as paper-2d's), and the collision checks. Also checks
that both routes returned the same paths.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import ptm_drake.planners.irpa as irpa_module
from ptm_drake import postprocess, sensors
from ptm_drake.planners import make_planner
from ptm_drake.problem import TimeLimit
from ptm_drake.scenario import build_problem, load_scenario


class _Timed:
    """Wraps a function, recording the CPU time of each call in ``times``."""

    def __init__(self, fn):
        self.fn = fn
        self.times: list[float] = []

    def __call__(self, *args, **kwargs):
        t0 = time.thread_time()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.times.append(time.thread_time() - t0)


def _solve(scenario, seed: int, compiled: bool, refine: _Timed, deploy: _Timed):
    postprocess.COMPILED = sensors.COMPILED_DEPLOYMENT = compiled
    n_refine, n_deploy = len(refine.times), len(deploy.times)
    problem = build_problem(scenario)
    planner = make_planner("irpa", rng=np.random.default_rng(seed))
    t0 = time.thread_time()
    result = planner.solve(problem, TimeLimit(5.0))
    cpu = time.thread_time() - t0
    row = (result.planning_time_s, result.search_time_s, result.planning_time_s - result.search_time_s, cpu,
           sum(refine.times[n_refine:]), sum(deploy.times[n_deploy:]), result.collision_checks)
    return row, result.path


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="ptm_drake/scenarios/paper-2d.yaml")
    parser.add_argument("--seeds", type=int, default=40)
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario)
    refine = irpa_module.refine = _Timed(irpa_module.refine)
    deploy = _Timed(irpa_module.IRPA._sensors)
    irpa_module.IRPA._sensors = lambda self, *a, **k: deploy(self, *a, **k)  # a method: it gets the planner
    rows: dict[bool, list] = {False: [], True: []}
    different = 0
    try:
        for counted in (False, True):
            for seed in range(args.seeds):
                paths = {}
                for compiled in ((False, True) if seed % 2 == 0 else (True, False)):
                    row, paths[compiled] = _solve(scenario, seed, compiled, refine, deploy)
                    if counted:
                        rows[compiled].append(row)
                different += counted and not np.array_equal(paths[False], paths[True])
    finally:
        postprocess.COMPILED = sensors.COMPILED_DEPLOYMENT = True
        irpa_module.refine, irpa_module.IRPA._sensors = refine.fn, deploy.fn
    print(f"{args.scenario}, seeds 0-{args.seeds - 1}, medians; paths different between the routes: {different}")
    for compiled in (False, True):
        m = np.median(np.asarray(rows[compiled]), axis=0)
        print(f"{'compiled' if compiled else 'numpy':>8}: planning {m[0] * 1e3:.2f} ms, search {m[1] * 1e3:.2f} ms, "
              f"planning - search {m[2] * 1e3:.2f} ms | CPU: solve {m[3] * 1e3:.2f} ms, refine {m[4] * 1e3:.2f} ms, "
              f"deployment {m[5] * 1e3:.2f} ms | collision checks {m[6]:.0f}")


if __name__ == "__main__":
    main()
