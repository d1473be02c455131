"""How long a piece the grid motion validator should decide by one exact test.

Records every batch of segments IRPA asks GridMotionValidator on two MovingAI scenes of
the bundled suite, planned on the distance field (``map_problem(checker="field")``) (arena-b12-0, random-32-32-20-b6-0; the suite's seeds, 5 runs each),
then replays them through ptm_drake.occupancy._march with each piece length of
``--cells``, interleaved over ``--repeats`` rounds, and prints the CPU time per length and
whether every answer equals the 1-cell march's.

    python -m studies.grid_march_pieces
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from ptm_drake import occupancy
from ptm_drake.bench.experiment import load_experiment
from ptm_drake.bench.runner import RunSpec, _planner, _termination, run_seed
from ptm_drake.maps import load_movingai_map, map_problem

SUITE = Path(occupancy.__file__).parent / "bench" / "suite" / "suite.yaml"
SCENES = ("arena-b12-0", "random-32-32-20-b6-0")


def field_problem(scene):
    """The scene's map problem on the distance field (map_problem's checker="field"; the bench
    plans on the blocked cells as boxes, which never ask GridMotionValidator)."""
    q = scene.params
    return map_problem(load_movingai_map(q["map"]), start=q["start"], goal=q["goal"],
                       safe_distance=float(q["safe_distance"]), goal_tolerance=float(q["goal_tolerance"]),
                       name=scene.name, checker="field")


def recorded_queries(runs: int) -> list[tuple]:
    """(validator, a, b) of every GridMotionValidator batch IRPA asks on SCENES."""
    experiment = load_experiment(SUITE)
    irpa = next(p for p in experiment.planners if p.label == "irpa")
    calls = []
    original = occupancy.GridMotionValidator._check_motions

    def record(validator, a, b):
        calls.append((validator, a.copy(), b.copy()))
        return original(validator, a, b)

    occupancy.GridMotionValidator._check_motions = record
    try:
        for scene in (s for s in experiment.scenes if s.name in SCENES):
            for run in range(runs):
                spec = RunSpec(experiment.name, scene, irpa.name, irpa.label, irpa.options, irpa.explicit, run,
                               run_seed(experiment.seed, scene.name, irpa.label, run), experiment.mode,
                               experiment.time_limit, None)
                _planner(spec)[0].solve(field_problem(scene), _termination(spec))
    finally:
        occupancy.GridMotionValidator._check_motions = original
    return calls


def replay(calls, cells: int) -> tuple[list[np.ndarray], float]:
    saved = occupancy._EXACT_PIECE_CELLS
    occupancy._EXACT_PIECE_CELLS = {2: cells, 3: cells}
    try:
        t0 = time.process_time()
        answers = [occupancy._march(v.field, a, b, v.inflation, v.exact_below, v.max_steps) for v, a, b in calls]
        return answers, time.process_time() - t0
    finally:
        occupancy._EXACT_PIECE_CELLS = saved


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells", type=int, nargs="+", default=[1, 2, 4, 8, 16])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args(argv)
    calls = recorded_queries(args.runs)
    reference, _ = replay(calls, 1)
    times = {c: [] for c in args.cells}
    for _ in range(args.repeats):
        for c in args.cells:
            answers, seconds = replay(calls, c)
            same = all(np.array_equal(x, y) for x, y in zip(reference, answers))
            times[c].append(seconds)
            if not same:
                print(f"{c} cells: answers differ from the 1-cell march")
    print(f"{len(calls)} batches, {sum(len(a) for _, a, _ in calls)} segments")
    for c, t in times.items():
        print(f"{c:3d} cells: median {1e3 * float(np.median(t)):7.0f} ms CPU")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
