"""Per-call time of the obstacle queries: the numpy reference against the compiled kernels.

For the bundled paper-2d scenario's obstacles (13, no grid) and for clutter
scenes of 10^4 and 10^5 obstacles (the bucket grid), times each ObstacleSet
query on one segment/point and on batches of 256, first with the numpy code
(the same set with its kernels switched off) and then compiled, in the same
run, and prints both and their ratio. Each figure is the median of --repeats
timed rounds; the machine may be shared, so read ratios, not the last digit.

    python -m benchmarks.geometry_kernels
    python -m benchmarks.geometry_kernels --sizes 10000 --dim 3 --repeats 9
"""

from __future__ import annotations

import argparse
import copy
import math
import statistics
import time

import numpy as np

from ptm_drake.geometry import Box, ObstacleSet, Sphere, compiled_kernels_loaded
from ptm_drake.scenario import build_problem, load_scenario

BATCH = 256
SEGMENT_BOX_PAIRS = 3_000_000
"""numpy's segment_clearance holds (pairs, 2d + 1, d) arrays: beyond this many
segment/box pairs (~1 GB of temporaries) its figure is left out."""


def clutter(n: int, dim: int = 2, seed: int = 0) -> tuple[ObstacleSet, np.ndarray, np.ndarray, float]:
    """n obstacles (half balls, half boxes) of about unit size covering ~20 % of a cube;
    its bounds and a typical planner step."""
    rng = np.random.default_rng(seed)
    side = (n / 0.2) ** (1 / dim)
    ns = n // 2
    centers = rng.uniform(0, side, (ns, dim))
    radii = rng.uniform(0.2, 0.6, ns)
    lowers = rng.uniform(0, side, (n - ns, dim))
    uppers = lowers + rng.uniform(0.2, 1.2, (n - ns, dim))
    obstacles = ObstacleSet(
        dim,
        [Sphere(tuple(c), float(r)) for c, r in zip(centers, radii)],
        [Box(tuple(lo), tuple(hi)) for lo, hi in zip(lowers, uppers)],
        safe_distance=0.1,
    )
    return obstacles, np.zeros(dim), np.full(dim, side), 1.0


def paper_2d() -> tuple[ObstacleSet, np.ndarray, np.ndarray, float]:
    scenario = load_scenario("paper-2d")
    return build_problem(scenario).motion.obstacles, np.asarray(scenario.lower), np.asarray(scenario.upper), 2.0


def per_call(fn, repeats: int, budget: float = 0.05) -> float:
    """Median seconds per call of fn() over `repeats` rounds of ~`budget` seconds each."""
    start = time.perf_counter()
    fn()
    calls = max(1, int(budget / max(time.perf_counter() - start, 1e-7)))
    rounds = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        rounds.append((time.perf_counter() - start) / calls)
    return statistics.median(rounds)


def queries(obstacles: ObstacleSet, a: np.ndarray, b: np.ndarray):
    yield "segments_free", lambda: obstacles.segments_free(a, b)
    yield "segment_clearance", lambda: obstacles.segment_clearance(a, b)
    yield "clearance", lambda: obstacles.clearance(a)
    yield "clearance_and_inhibition", lambda: obstacles.clearance_and_inhibition(a, 1.0)


def bench_scene(name: str, obstacles: ObstacleSet, lower, upper, step: float, repeats: int) -> list[tuple]:
    reference = copy.copy(obstacles)
    reference._kernels = None  # the same set, answered by the numpy code
    rng = np.random.default_rng(1)
    a = rng.uniform(lower, upper, (BATCH, len(lower)))
    b = a + rng.normal(0.0, step, a.shape)
    rows = []
    for n in (1, BATCH):
        compiled = dict(queries(obstacles, a[:n], b[:n]))
        for query, fn in queries(reference, a[:n], b[:n]):
            too_big = query == "segment_clearance" and n * len(obstacles.boxes) > SEGMENT_BOX_PAIRS
            slow = math.nan if too_big else per_call(fn, repeats)
            fast = per_call(compiled[query], repeats)
            rows.append((name, query, n, slow, fast))
    return rows


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="*", default=[10_000, 100_000], help="clutter scene sizes")
    parser.add_argument("--dim", type=int, default=2, help="dimension of the clutter scenes")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    if not compiled_kernels_loaded():
        raise SystemExit("ptm_drake._geometry_kernels is not built (pip install -e . or python setup.py build_ext --inplace)")

    scenes = [("paper-2d", *paper_2d())]
    for n in args.sizes:
        start = time.perf_counter()
        scene = clutter(n, args.dim)
        built = time.perf_counter() - start
        print(f"clutter-{n}: {n} obstacles in {args.dim}D, grid {scene[0]._kernels.grid_shape} "
              f"({scene[0]._kernels.grid_entries} entries), set built in {built:.2f} s")
        scenes.append((f"clutter-{n}", *scene))

    print(f"\n{'scene':<16}{'query':<26}{'batch':>6}{'numpy us':>12}{'compiled us':>13}{'speedup':>9}")
    for name, obstacles, lower, upper, step in scenes:
        for scene, query, n, slow, fast in bench_scene(name, obstacles, lower, upper, step, args.repeats):
            ratio = "-" if math.isnan(slow) else f"{slow / fast:.0f}x"
            print(f"{scene:<16}{query:<26}{n:>6}{slow * 1e6:>12.1f}{fast * 1e6:>13.2f}{ratio:>9}")


if __name__ == "__main__":
    main()
