"""IRPA's gated iteration compiled against its Python loop, interleaved in one process.

Both runs of a seed take the same path (tests/test_compiled_planners.py); the only
difference is where the gated iterations run (``_Search.gated_compiled`` or
``_Search.gated_iteration``); the escape is compiled in both. Each (seed, round) runs both
loops, in alternating order, first solution, TimeLimit(5 s), a fresh problem per run.

    python -m benchmarks.irpa_gated_loop                          # paper-2d, seeds 0-39 x 3 rounds
    python -m benchmarks.irpa_gated_loop --hard --seeds 5 --rounds 1   # the hard scenes

Prints per scene the median CPU time of ``solve`` (``time.process_time``: on a shared machine
it does not count the time a run waited for a core) and the median ``search_time_s`` (wall
clock, the search alone: no sensor deployment, no path refinement), for each loop.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from ptm_drake.planners import irpa
from ptm_drake.problem import ExactSolution, TimeLimit
from ptm_drake.scenario import build_problem, load_scenario

ROOT = Path(__file__).resolve().parents[1]
_COMPILED_GATED = irpa._Search._compiled_gated


def solve(scenario, seed: int, loop: str) -> tuple[float, float]:
    """(CPU time of solve, search_time_s) of one first-solution run with the given gated loop."""
    irpa._Search._compiled_gated = _COMPILED_GATED if loop == "compiled" else (lambda self: None)
    try:
        problem = build_problem(scenario)
        start = time.process_time()
        result = irpa.IRPA(rng=np.random.default_rng(seed)).solve(problem, TimeLimit(5.0) | ExactSolution())
        cpu = time.process_time() - start
    finally:
        irpa._Search._compiled_gated = _COMPILED_GATED
    if result.extra["gated_loop"] != loop:
        raise RuntimeError(f"asked for the {loop} gated loop, ran the {result.extra['gated_loop']} one")
    return cpu, result.search_time_s


def measure(scenario, seeds: int, rounds: int) -> dict[str, list[tuple[float, float]]]:
    runs: dict[str, list[tuple[float, float]]] = {"python": [], "compiled": []}
    solve(scenario, 0, "python"), solve(scenario, 0, "compiled")  # imports and caches
    for r in range(rounds):
        for seed in range(seeds):
            for loop in ("python", "compiled") if (seed + r) % 2 == 0 else ("compiled", "python"):
                runs[loop].append(solve(scenario, seed, loop))
    return runs


def hard_scenes() -> list[Path]:
    listing = ROOT / "benchmarks" / "experiments" / "hard-scenes.yaml"
    return [(listing.parent / line.strip()[2:]).resolve() for line in listing.read_text().splitlines()
            if line.strip().startswith("- ") and line.strip().endswith(".yaml")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper-2d")
    parser.add_argument("--hard", action="store_true", help="every scene of benchmarks/experiments/hard-scenes.yaml")
    parser.add_argument("--seeds", type=int, default=40)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    scenes = hard_scenes() if args.hard else [args.scenario]
    print(f"{'scene':20s} {'solve CPU ms: python':>21s} {'compiled':>9s} {'search ms: python':>18s} {'compiled':>9s}")
    for scene in scenes:
        runs = measure(load_scenario(str(scene)), args.seeds, args.rounds)
        med = {loop: [1e3 * statistics.median(r[k] for r in runs[loop]) for k in (0, 1)] for loop in runs}
        name = Path(str(scene)).stem
        print(f"{name:20s} {med['python'][0]:21.2f} {med['compiled'][0]:9.2f} {med['python'][1]:18.2f} "
              f"{med['compiled'][1]:9.2f}", flush=True)


if __name__ == "__main__":
    main()
