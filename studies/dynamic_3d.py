"""Closed-loop study on the paper's dynamic 3D map (Fig. 12): 20 x 20 x 10 m, 10 sensors, step 0.2.

The mobile manipulator drives its base from the scenario's start to its goal
(their x, y: a ground robot; docs/simulation.md) through the bundled
``paper-3d`` map, whose obstacles the 10 deployed sensors (and the robot's
onboard sensor) see in a 3D occupancy map; the planner avoids what occupies
the robot's height band. IRPA plans with step 0.2 (and backtracking step
0.2), the B-spline refinement smooths, the trackers drive the wheels and the
arm, all as one Drake Diagram.

Writes results/dynamic_3d/{runs.csv,summary.md,runs.png} and, with
``--record``, one self-contained Meshcat page per seed (seedN.html).

    python -m studies.dynamic_3d                 # 10 seeds
    python -m studies.dynamic_3d --seeds 0 --meshcat --record
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from ptm_drake.scenario import load_scenario
from studies.closed_loop_common import run_study
from ptm_drake.systems.closed_loop import SimulationConfig

OUT = Path(__file__).resolve().parents[1] / "results" / "dynamic_3d"


def study_config() -> SimulationConfig:
    base = SimulationConfig()
    planner = dataclasses.replace(
        base.planner, planner_options=(("step", 0.2), ("step_min", 0.2), ("backtrack_step", 0.2)))
    return dataclasses.replace(base, planner=planner, map_resolution=0.25, duration=90.0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--meshcat", action="store_true", help="watch live in Meshcat")
    ap.add_argument("--record", action="store_true", help="save each run as a static Meshcat page")
    args = ap.parse_args(argv)
    scenario = load_scenario("paper-3d")
    run_study(scenario=scenario, config=study_config(), seeds=args.seeds, out=args.out,
              title="Dynamic 3D map (paper-3d, 20 x 20 x 10 m), closed loop",
              notes=["command: `python -m studies.dynamic_3d" + (" --record" if args.record else "") + "`",
                     "planner: IRPA, step 0.2, backtracking step 0.2; 10 deployed sensors + onboard sensor",
                     "real-time factor = simulated time / wall-clock time of the whole run (planning included)"],
              meshcat_live=args.meshcat, record=args.record, snapshot_times=(0, 10, 20, 30))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
