"""Closed-loop study of the paper's sensor-deployment map (Fig. 9).

The bundled ``paper-200`` map (200 x 200 units, 40 obstacles of which 11
move, start (20, 20), goal (180, 180), 30 sensors of radius 20) is scaled
to a 40 x 40 m floor (0.2 m per unit: the map's resolution 1 becomes the
sensor map's 0.2 m cells; at 0.1 m per unit the gaps between obstacles are
about the robot's 0.9 m width and most replans time out) for the ddr_arm
robot. The moving obstacles move
continuously; the paper's "6 changes" are the 6 snapshots of the map the
figure shows (docs/simulation.md).

Writes results/sensor_deployment_200/{runs.csv,summary.md,runs.png} and,
with ``--record``, one Meshcat page per seed.

    python -m studies.sensor_deployment_200 --seeds 0 1 2
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from ptm_drake.scenario import load_scenario
from studies.closed_loop_common import run_study
from ptm_drake.systems.closed_loop import SimulationConfig

OUT = Path(__file__).resolve().parents[1] / "results" / "sensor_deployment_200"
METRES_PER_UNIT = 0.2


def study_config() -> SimulationConfig:
    base = SimulationConfig()
    return dataclasses.replace(base, metres_per_unit=METRES_PER_UNIT, map_resolution=0.2, duration=120.0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(5)))
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--meshcat", action="store_true")
    ap.add_argument("--record", action="store_true")
    args = ap.parse_args(argv)
    scenario = load_scenario("paper-200")  # scaled to metres by the config's metres_per_unit
    results = run_study(
        scenario=scenario, config=study_config(), seeds=args.seeds, out=args.out,
        title="Sensor-deployment map (paper-200 at 0.2 m per unit: 40 x 40 m), closed loop",
        notes=["command: `python -m studies.sensor_deployment_200" + (" --record" if args.record else "") + "`",
               "30 sensors of radius 4 m (20 units), greedy max-coverage deployment, + onboard sensor",
               "real-time factor = simulated time / wall-clock time of the whole run (planning included)"],
        meshcat_live=args.meshcat, record=args.record, snapshot_times=())
    horizon = max(r.sim_time for r in results)
    from ptm_drake.scenario import build_problem
    from studies.closed_loop_common import metric_scenario, plot_runs

    metric = metric_scenario(scenario, study_config())
    plot_runs(results, metric, args.out / "runs.png",
              "paper-200 (0.2 m per unit), the moving obstacles at 6 instants",
              snapshot_times=[k * horizon / 5 for k in range(6)], sensors=build_problem(metric).sensors)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
