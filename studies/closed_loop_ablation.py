"""What each part of the closed loop is worth, on the paper's dynamic 3D map.

Runs studies/dynamic_3d.py's configuration with one part changed at a time
(seeds 0-4 by default) and writes results/closed_loop_ablation/summary.md:
time to goal, replans, least signed distance and real-time factor per
variant.

    python -m studies.closed_loop_ablation
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
from pathlib import Path

import numpy as np

from ptm_drake.scenario import load_scenario
from studies.dynamic_3d import study_config
from ptm_drake.systems.closed_loop import build_closed_loop, simulate

OUT = Path(__file__).resolve().parents[1] / "results" / "closed_loop_ablation"


def variants():
    base = study_config()
    p = base.planner
    return {
        "default (IRPA, refined, onboard sensor, plan margin 0.15 m)": base,
        "no B-spline refinement (filleted polylines)": dataclasses.replace(base, planner=dataclasses.replace(
            p, refine=False)),
        "no plan margin": dataclasses.replace(base, planner=dataclasses.replace(p, plan_margin=0.0)),
        "no onboard sensor (the 10 fixed sensors only)": dataclasses.replace(base, onboard_sensor_radius=0.0),
        "no barrier torque": dataclasses.replace(base, barrier_gain=0.0),
        "rrt_connect instead of IRPA": dataclasses.replace(base, planner=dataclasses.replace(
            p, planner="rrt_connect", planner_options=())),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(5)))
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    scenario = load_scenario("paper-3d")
    lines = ["# Closed-loop ablation on paper-3d", "",
             f"Seeds {', '.join(map(str, args.seeds))}; `python -m studies.closed_loop_ablation`. Medians over "
             "the seeds (time to goal over the runs that reached it).", "",
             "| variant | reached | time to goal (s) | replans | least signed distance (m) | real-time factor |",
             "|---|---|---|---|---|---|"]
    args.out.mkdir(parents=True, exist_ok=True)
    for name, cfg in variants().items():
        runs = [simulate(build_closed_loop(scenario, config=dataclasses.replace(cfg, seed=s)), progress=False)
                for s in args.seeds]
        reached = [r for r in runs if r.reached]
        t_goal = float(np.median([r.time_to_goal for r in reached])) if reached else math.nan
        row = (f"| {name} | {len(reached)}/{len(runs)} | {t_goal:.1f} | "
               f"{np.median([r.replans for r in runs]):.0f} | {min(r.min_signed_distance for r in runs):.3f} | "
               f"{np.median([r.real_time_factor for r in runs]):.2f} |")
        print(row, flush=True)
        lines.append(row)
        tmp = args.out / ".summary.md.tmp"
        try:
            tmp.write_text("\n".join(lines) + "\n")
            os.replace(tmp, args.out / "summary.md")  # after every variant: nothing lost
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
