"""Predictive against reactive replanning on scenes where moving obstacles cross the robot's route.

Three 2D scenes in metres (``SCENES``): moving discs and boxes that cross the
straight line from start to goal at about the time the robot gets there. Each
runs the closed loop (systems/closed_loop.py) with
``SimulationConfig.predict_obstacles`` off (the reactive loop) and on, over
the seeds, and writes results/predictive_crossing/summary.md and runs.csv:
goal reached, collisions (least signed distance robot-obstacles < 0), the
least signed distance, replans (and how many were predicted conflicts), time
to goal.

    python -m studies.predictive_crossing [--seeds 0 1 2] [--scenes crossing-disc ...]
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
from pathlib import Path

import numpy as np

from ptm_drake.scenario import parse_scenario

OUT = Path(__file__).resolve().parents[1] / "results" / "predictive_crossing"

_SENSORS = [{"position": [4, 2], "radius": 4.0}, {"position": [8, 6], "radius": 4.0},
            {"position": [12, 2], "radius": 4.0}]

SCENES = {
    # One disc crossing the route downwards at x = 6, reaching it about when the robot does.
    "crossing-disc": {
        "dim": 2, "bounds": [[0, 16], [0, 8]], "start": [1, 4], "goal": [15, 4], "goal_tolerance": 0.3,
        "safe_distance": 0.1,
        "dynamic_obstacles": [{"type": "circle", "center": [6, 7.3], "radius": 0.6, "velocity": [0.0, -0.7]}],
        "sensors": _SENSORS,
    },
    # Two discs crossing in opposite directions at x = 5 and x = 10.
    "crossing-two": {
        "dim": 2, "bounds": [[0, 16], [0, 8]], "start": [1, 4], "goal": [15, 4], "goal_tolerance": 0.3,
        "safe_distance": 0.1,
        "dynamic_obstacles": [
            {"type": "circle", "center": [5, 7.2], "radius": 0.5, "velocity": [0.0, -0.8]},
            {"type": "circle", "center": [10, 0.8], "radius": 0.5, "velocity": [0.0, 0.6]}],
        "sensors": _SENSORS,
    },
    # A faster disc (1.2 m/s, faster than the robot's 1 m/s) crossing at x = 7.
    "crossing-fast": {
        "dim": 2, "bounds": [[0, 16], [0, 8]], "start": [1, 4], "goal": [15, 4], "goal_tolerance": 0.3,
        "safe_distance": 0.1,
        "dynamic_obstacles": [{"type": "circle", "center": [7, 0.6], "radius": 0.5, "velocity": [0.0, 1.2]}],
        "sensors": _SENSORS,
    },
    # A box shuttling across a gap between two static walls, and a disc crossing diagonally.
    "crossing-gap": {
        "dim": 2, "bounds": [[0, 16], [0, 8]], "start": [1, 4], "goal": [15, 4], "goal_tolerance": 0.3,
        "safe_distance": 0.1,
        "obstacles": [{"type": "box", "min": [7.5, 0], "max": [8.5, 1.5]},
                      {"type": "box", "min": [7.5, 6.5], "max": [8.5, 8]}],
        "dynamic_obstacles": [
            {"type": "box", "min": [9.2, 1.7], "max": [10.2, 2.7], "waypoints": [[9.7, 2.2], [9.7, 5.8]],
             "speed": 0.6},
            {"type": "circle", "center": [3.5, 7.0], "radius": 0.5, "velocity": [0.35, -0.6]}],
        "sensors": _SENSORS,
    },
}


def scene(name: str):
    return parse_scenario(dict(SCENES[name], name=name), f"{name}.yaml")


LOOPS = ("reactive", "predictive", "predictive-3s")
"""reactive: predict_obstacles off; predictive: on, the defaults (1.5 s horizon); predictive-3s:
on with a 3 s horizon and sweeps of 3 s then 1.5 s (the first version's defaults)."""


def run(name: str, seed: int, predictive: bool | str, duration: float = 40.0):
    from ptm_drake.obstacle_prediction import ObstaclePredictionConfig
    from ptm_drake.systems.closed_loop import SimulationConfig, build_closed_loop, simulate

    loop = predictive if isinstance(predictive, str) else ("predictive" if predictive else "reactive")
    prediction = (ObstaclePredictionConfig(horizon=3.0, swept_horizons=(3.0, 1.5)) if loop == "predictive-3s"
                  else ObstaclePredictionConfig())
    config = dataclasses.replace(SimulationConfig(), seed=seed, duration=duration, predictor=False,
                                 predict_obstacles=loop != "reactive", obstacle_prediction=prediction)
    return simulate(build_closed_loop(scene(name), config=config), progress=False)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--scenes", nargs="+", default=list(SCENES), choices=list(SCENES))
    ap.add_argument("--loops", nargs="+", default=["reactive", "predictive"], choices=LOOPS)
    ap.add_argument("--rows-from", type=Path, nargs="*", default=[],
                    help="runs.csv files of earlier runs of this study to include (the runs are deterministic)")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for path in args.rows_from:
        with open(path, newline="") as f:
            for r in csv.DictReader(f):
                r.update(seed=int(r["seed"]), reached=r["reached"] == "True", collided=r["collided"] == "True",
                         min_signed_distance=float(r["min_signed_distance"]), replans=int(r["replans"]),
                         predicted_conflict_replans=int(r["predicted_conflict_replans"]),
                         blocked_replans=int(r["blocked_replans"]), time_to_goal=float(r["time_to_goal"]),
                         rtf=float(r["rtf"]))
                if r["loop"] == "predictive" and "swept@3" in r["plan_labels"]:
                    r["loop"] = "predictive-3s"  # the first version's runs
                if r["scene"] in args.scenes and r["seed"] in args.seeds:
                    rows.append(r)
    for name in args.scenes:
        for seed in args.seeds:
            for loop in args.loops:
                if any(r["scene"] == name and r["seed"] == seed and r["loop"] == loop for r in rows):
                    continue
                r = run(name, seed, loop)
                reasons = [e.reason for e in r.events]
                row = {"scene": name, "seed": seed, "loop": loop,
                       "reached": r.reached, "collided": r.min_signed_distance < 0,
                       "min_signed_distance": round(r.min_signed_distance, 3), "replans": r.replans,
                       "predicted_conflict_replans": reasons.count("predicted_conflict"),
                       "blocked_replans": reasons.count("blocked"),
                       "time_to_goal": round(r.time_to_goal, 2), "rtf": round(r.real_time_factor, 2),
                       "plan_labels": " ".join(e.prediction for e in r.events if e.prediction)}
                rows.append(row)
                print(row, flush=True)
    with open(args.out / "runs.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = ["# Predictive against reactive replanning, crossing obstacles", "",
             f"`python -m studies.predictive_crossing --seeds {' '.join(map(str, args.seeds))} --loops "
             f"{' '.join(sorted({r['loop'] for r in rows}))}`; "
             "per scene and loop: reached, collided (least signed distance < 0), the least signed distance "
             "over the runs, median replans (of them predicted conflicts, blocked), median time to goal over "
             "the runs that reached it.", "",
             "| scene | loop | reached | collided | least signed distance (m) | replans | predicted / blocked |"
             " time to goal (s) |", "|---|---|---|---|---|---|---|---|"]
    for name in args.scenes:
        for loop in LOOPS:
            rs = [r for r in rows if r["scene"] == name and r["loop"] == loop]
            if not rs:
                continue
            t = [r["time_to_goal"] for r in rs if r["reached"]]
            lines.append(
                f"| {name} | {loop} | {sum(r['reached'] for r in rs)}/{len(rs)} | "
                f"{sum(r['collided'] for r in rs)}/{len(rs)} | {min(r['min_signed_distance'] for r in rs):.3f} | "
                f"{np.median([r['replans'] for r in rs]):g} | "
                f"{np.median([r['predicted_conflict_replans'] for r in rs]):g} / "
                f"{np.median([r['blocked_replans'] for r in rs]):g} | "
                f"{(np.median(t) if t else math.nan):.1f} |")
    (args.out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
