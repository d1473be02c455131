"""IRPA's automatic sensor deployment on the suite's 3D scenes: CPU of the grid and of the greedy loop.

What every IRPA solve of a problem without sensors pays before it searches: the
occupancy grid (``occupancy_grid``: the cell centres' validity, one lattice query) and
``deploy_greedy`` (the compiled ``greedy_cover`` and its numpy set-up), with IRPA's default
count (12) and radius (5 u), each repeated and timed with ``time.thread_time``; the first
repetition warms up and is not counted.

    python -m benchmarks.deployment_time                 # 15 repetitions
    python -m benchmarks.deployment_time --repeat 31

Prints, per scene, the grid's shape and free share and the medians in ms of CPU.
Run it in two checkouts one after the other (or alternately) to compare them.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from ptm_drake.planners.base import resolve_length
from ptm_drake.planners.irpa import PAPER_LENGTHS, IRPAOptions
from ptm_drake.scenario import build_problem, load_scenario
from ptm_drake.sensors import deploy_greedy, occupancy_grid

SUITE = Path(__file__).resolve().parents[1] / "ptm_drake" / "bench" / "suite"
SCENES = ("clutter-3d-350", "window-3d", "window-3d-double")


def _cpu(fn) -> tuple[float, object]:
    t0 = time.thread_time()
    out = fn()
    return time.thread_time() - t0, out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=15)
    args = parser.parse_args(argv)
    count = IRPAOptions().auto_sensor_count
    for name in SCENES:
        problem = build_problem(load_scenario(SUITE / f"{name}.yaml"))
        radius = resolve_length(None, PAPER_LENGTHS["auto_sensor_radius"], problem.space)
        grid_times, deploy_times = [], []
        for _ in range(args.repeat + 1):
            t_grid, grid = _cpu(lambda: occupancy_grid(problem.validity, problem.space.lower, problem.space.upper,
                                                       radius=radius))
            t_deploy, _ = _cpu(lambda: deploy_greedy(grid, count, radius))
            grid_times.append(t_grid)
            deploy_times.append(t_deploy)
        print(f"{name}: grid {'x'.join(map(str, grid.shape))}, {grid.free.mean():.0%} free | CPU medians: "
              f"grid {np.median(grid_times[1:]) * 1e3:.2f} ms, deploy_greedy ({count} sensors) "
              f"{np.median(deploy_times[1:]) * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
