"""Meshcat playback: IRPA's path on paper-2d, driven by the DDR + arm robot.

Plans with IRPA on the paper-2d scenario, smooths the path with the
B-spline refinement (systems/spline_refinement.py), gives the base the
heading of the path, plays it back in Meshcat and writes a self-contained
HTML page (about 3 MB; open it in a browser, press play).

    python -m studies.playback_2d --seed 0 --out results/playback_2d.html   # from the repository root
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat

from ptm_drake.planners import make_planner
from ptm_drake.problem import TimeLimit
from ptm_drake.scenario import build_problem, load_scenario
from ptm_drake.systems.playback import record_base_path
from ptm_drake.systems.spline_refinement import refine_path_with_spline


def base_poses(xy: np.ndarray) -> np.ndarray:
    """(N, 3) poses: the points with the heading of the path (last heading repeated)."""
    d = np.diff(xy, axis=0)
    theta = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    theta = np.concatenate([theta, theta[-1:]])
    return np.column_stack([xy, theta])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--speed", type=float, default=5.0, help="map units per second of playback")
    ap.add_argument("--out", type=Path, default=Path("results/playback_2d.html"))
    args = ap.parse_args(argv)
    scenario = load_scenario("paper-2d")
    problem = build_problem(scenario)
    result = make_planner("irpa", rng=np.random.default_rng(args.seed)).solve(problem, TimeLimit(10.0))
    if not result.success:
        raise SystemExit(f"IRPA found no path for seed {args.seed}: {result.status.value}")
    spline = refine_path_with_spline(result.path, problem.validity.obstacles, lower=scenario.lower,
                                     upper=scenario.upper)
    xy = spline.samples if spline.valid else result.path
    meshcat = Meshcat()
    duration = record_base_path(base_poses(xy), meshcat=meshcat, speed=args.speed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(meshcat.StaticHtml(), encoding="utf-8")
    print(f"IRPA path {result.path_length:.2f} -> {'spline' if spline.valid else 'polyline'} "
          f"{spline.length:.2f}; {duration:.1f} s of playback -> {args.out}")


if __name__ == "__main__":
    main()
