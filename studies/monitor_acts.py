"""The monitor acts, measured: the closed-loop studies' scenes with the governor on and off.

Runs the configuration of studies/dynamic_3d.py (paper-3d), with
``--scene paper-200`` that of studies/sensor_deployment_200.py, and with
``--scene crossing-slow`` / ``crossing-fast`` a 10 x 6 m room where one
moving obstacle (radius 0.4 m) crosses the straight route from (1, 3) to
(9, 3) at x = 4 (from y = 5 at 0.3 m/s, or from y = 6 at 0.5 m/s; the
scene of tests/test_closed_loop.py; 0.1 m map, no LSTM, 30 s), once with
``SimulationConfig.monitor_acts`` True (the Markov monitor's governor
time-scales the trajectory, stops and replans when it predicts unsafe, and
scales the replans' limits by the safety boundary curve; docs/markov.md) and
once False (the monitor only logs), on the same seeds. Writes
results/monitor_acts/<scene>.md: per run and per variant, goal reached, time
to goal, least signed distance, replans (and how many the monitor asked
for), the mean speed scale and the share of samples stopped.

    python -m studies.monitor_acts --seeds 0 1 2
    python -m studies.monitor_acts --scene paper-200 --seeds 0 1
    python -m studies.monitor_acts --scene crossing-fast --seeds 0 1 2
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path

import numpy as np

from ptm_drake.scenario import load_scenario
from ptm_drake.systems.closed_loop import build_closed_loop, simulate
from studies.closed_loop_common import _atomic_write

OUT = Path(__file__).resolve().parents[1] / "results" / "monitor_acts"


def crossing(y0: float, vy: float) -> dict:
    """The room with one obstacle crossing the route at x = 4 (as tests/test_closed_loop.py's CROSSING)."""
    return {"name": f"crossing-{y0:g}-{-vy:g}", "dim": 2, "bounds": [[0, 10], [0, 6]], "start": [1, 3],
            "goal": [9, 3], "goal_tolerance": 0.3, "safe_distance": 0.1, "obstacles": [],
            "dynamic_obstacles": [{"type": "circle", "center": [4.0, y0], "radius": 0.4, "velocity": [0.0, vy]}],
            "sensors": [{"position": [5, 3], "radius": 1.0}]}


CROSSINGS = {"crossing-slow": (5.0, -0.3), "crossing-fast": (6.0, -0.5)}


def load_scene(scene: str):
    if scene in CROSSINGS:
        from ptm_drake.scenario import parse_scenario

        return parse_scenario(crossing(*CROSSINGS[scene]), scene)
    return load_scenario(scene)


def scene_config(scene: str):
    if scene in CROSSINGS:
        from ptm_drake.systems.closed_loop import SimulationConfig

        return dataclasses.replace(SimulationConfig(), duration=30.0, map_resolution=0.1, predictor=False)
    if scene == "paper-3d":
        from studies.dynamic_3d import study_config
    elif scene == "paper-200":
        from studies.sensor_deployment_200 import study_config
    else:
        raise ValueError(f"unknown scene {scene!r}")
    return study_config()


def _row(variant: str, r) -> str:
    t = f"{r.time_to_goal:.1f}" if r.reached else "-"
    s = "-" if math.isnan(r.mean_speed_scale) else f"{r.mean_speed_scale:.2f}"
    stop = "-" if math.isnan(r.stopped_share) else f"{r.stopped_share:.1%}"
    return (f"| {variant} | {r.seed} | {'yes' if r.reached else 'no'} | {t} | {r.min_signed_distance:.3f} | "
            f"{r.replans} | {r.monitor_replans} | {s} | {stop} | {r.real_time_factor:.2f} |")


def _medians(variant: str, runs) -> str:
    reached = [r for r in runs if r.reached]
    t = f"{np.median([r.time_to_goal for r in reached]):.1f}" if reached else "-"
    return (f"| {variant} | {len(reached)}/{len(runs)} | {t} | {min(r.min_signed_distance for r in runs):.3f} | "
            f"{np.median([r.min_signed_distance for r in runs]):.3f} | {np.median([r.replans for r in runs]):.0f} | "
            f"{np.median([r.monitor_replans for r in runs]):.0f} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="paper-3d", choices=("paper-3d", "paper-200", *CROSSINGS))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    scenario = load_scene(args.scene)
    base = scene_config(args.scene)
    runs = {True: [], False: []}
    head = ["| monitor | seed | reached | time to goal (s) | least signed distance (m) | replans | "
            "of them asked by the monitor | mean speed scale | stopped | real-time factor |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    rows = []
    args.out.mkdir(parents=True, exist_ok=True)
    for seed in args.seeds:
        for acts in (True, False):
            cfg = dataclasses.replace(base, seed=int(seed), monitor_acts=acts)
            r = simulate(build_closed_loop(scenario, config=cfg), progress=False)
            runs[acts].append(r)
            rows.append(_row("acts" if acts else "logs only", r))
            print(rows[-1], flush=True)
            summary = ["| monitor | reached | time to goal, median (s) | least signed distance, min (m) | "
                       "least signed distance, median (m) | replans, median | asked by the monitor, median |",
                       "|---|---|---|---|---|---|---|"]
            summary += [_medians("acts" if a else "logs only", runs[a]) for a in (True, False) if runs[a]]
            text = "\n".join([f"# The monitor acts: {args.scene}, on and off", "",
                              f"`python -m studies.monitor_acts --scene {args.scene} --seeds "
                              f"{' '.join(map(str, args.seeds))}`", ""] + summary + [""] + head + rows) + "\n"
            _atomic_write(args.out / f"{args.scene}.md", text)  # after every run: nothing lost
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
