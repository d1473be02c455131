"""Success rate, planning time, expanded nodes and path length of every planner.

Runs each planner of :data:`ptm_drake.planners.PLANNERS` on one scenario for
seeds 0..N-1 (a fresh problem per run, so counters start at zero), and, when
the ``ompl`` bindings are importable, OMPL's RRT, RRTConnect, RRTstar and
BITstar on the same problem through the project's own validity checker and
exact motion validator. Every returned path is re-checked segment by segment
with the problem's motion validator; a path that fails counts as a failure.
Prints one table, the reference shortest length (2D) and the IRPA targets.

    python -m benchmarks.plan_2d                      # 100 seeds, 2 s budget
    python -m benchmarks.plan_2d --seeds 10 --no-ompl --csv runs.csv
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from dataclasses import asdict, dataclass

import numpy as np
from tqdm import tqdm

from ptm_drake.planners import PLANNERS, make_planner
from ptm_drake.problem import Problem, TimeLimit, path_length
from ptm_drake.scenario import Scenario, build_problem, load_scenario
from ptm_drake.shortest_path import visibility_graph_shortest_path

try:
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    from ptm_drake.planners.ompl_planner import ExactMotionValidator, seed_ompl
except ImportError:
    ob = og = ou = None

OMPL_PLANNERS = {
    "ompl_rrt": "RRT",
    "ompl_rrtconnect": "RRTConnect",
    "ompl_rrtstar": "RRTstar",
    "ompl_bitstar": "BITstar",
}


@dataclass
class Run:
    """One planning run, as a CSV row."""

    scenario: str
    planner: str
    seed: int
    status: str
    reported_success: bool
    path_valid: bool
    success: bool
    planning_time_s: float
    expanded_nodes: int
    path_length: float


def path_is_valid(problem: Problem, path: np.ndarray) -> bool:
    """Independent check: starts at the start, ends in the goal region, every segment valid."""
    path = np.asarray(path, dtype=float)
    if path.ndim != 2 or len(path) < 2:
        return False
    if not np.allclose(path[0], problem.start) or not problem.reached(path[-1])[0]:
        return False
    return bool(np.all(problem.motion.check_motions(path[:-1], path[1:])))


def run_ours(scenario: Scenario, name: str, seed: int, time_limit: float) -> Run:
    problem = build_problem(scenario)
    planner = make_planner(name, rng=np.random.default_rng(seed))
    result = planner.solve(problem, TimeLimit(time_limit))
    valid = result.success and path_is_valid(problem, result.path)
    return Run(scenario.name, name, seed, result.status.value, result.success, valid, valid,
               result.planning_time_s, int(result.expanded_nodes), result.path_length)


def run_ompl(scenario: Scenario, label: str, seed: int, time_limit: float) -> Run:
    """One OMPL run; every OMPL object is built after seeding OMPL's RNG."""
    problem = build_problem(scenario)
    dim = problem.space.dim
    seed_ompl(seed + 1)  # OMPL refuses seed 0, so run k uses OMPL seed k + 1

    space = ob.RealVectorStateSpace(dim)
    bounds = ob.RealVectorBounds(dim)
    for i in range(dim):
        bounds.setLow(i, float(problem.space.lower[i]))
        bounds.setHigh(i, float(problem.space.upper[i]))
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    si = setup.getSpaceInformation()
    is_valid = problem.validity.is_valid

    def state_valid(state) -> bool:
        return bool(is_valid([state[i] for i in range(dim)])[0])

    setup.setStateValidityChecker(state_valid)
    si.setMotionValidator(ExactMotionValidator(si, problem))
    start, goal = space.allocState(), space.allocState()
    for i in range(dim):
        start[i] = float(problem.start[i])
        goal[i] = float(problem.goal[i])
    setup.setStartAndGoalStates(start, goal, problem.goal_tolerance)
    # Any finite cost satisfies an infinite threshold: RRTstar and BITstar stop
    # at their first exact solution, as RRT and RRTConnect do.
    objective = ob.PathLengthOptimizationObjective(si)
    objective.setCostThreshold(objective.infiniteCost())
    setup.setOptimizationObjective(objective)
    setup.setPlanner(getattr(og, OMPL_PLANNERS[label])(si))

    t0 = time.perf_counter()
    status = setup.solve(time_limit)  # includes SimpleSetup.setup()
    elapsed = time.perf_counter() - t0

    # (With BITstar, getPlannerData keeps the run's SpaceInformation alive: nanobind
    # reports those objects as leaked at exit. Harmless here, and not ours to fix.)
    data = ob.PlannerData(si)
    setup.getPlannerData(data)
    reported = bool(setup.haveExactSolutionPath())
    path = np.zeros((0, dim))
    if setup.haveSolutionPath():
        sol = setup.getSolutionPath()  # not simplified
        path = np.array([[sol.getState(k)[i] for i in range(dim)] for k in range(sol.getStateCount())])
    valid = reported and path_is_valid(problem, path)
    return Run(scenario.name, label, seed, str(status), reported, valid, valid,
               elapsed, int(data.numVertices()), path_length(path) if reported else 0.0)


def _med(x) -> float:
    return float(np.median(x)) if len(x) else math.nan


def _p90(x) -> float:
    return float(np.percentile(x, 90)) if len(x) else math.nan


@dataclass
class Summary:
    planner: str
    runs: int
    success: int
    in_budget: int
    rejected: int
    time_med_ms: float
    time_p90_ms: float
    nodes_med: float
    nodes_p90: float
    length_med: float
    length_p90: float


def summarise(name: str, runs: list[Run], time_limit: float) -> Summary:
    ok = [r for r in runs if r.success]
    t = [1000.0 * r.planning_time_s for r in ok]
    n = [r.expanded_nodes for r in ok]
    length = [r.path_length for r in ok]
    return Summary(
        planner=name, runs=len(runs), success=len(ok),
        in_budget=sum(r.planning_time_s <= time_limit for r in ok),
        rejected=sum(r.reported_success and not r.path_valid for r in runs),
        time_med_ms=_med(t), time_p90_ms=_p90(t), nodes_med=_med(n), nodes_p90=_p90(n),
        length_med=_med(length), length_p90=_p90(length),
    )


def print_table(summaries: list[Summary], shortest: float) -> None:
    head = (f"{'planner':<16} {'success':>9} {'in budget':>9} {'rejected':>8} "
            f"{'t med ms':>9} {'t p90 ms':>9} {'nodes med':>9} {'nodes p90':>9} "
            f"{'len med':>8} {'len p90':>8} {'len/ref':>7}")
    print(head)
    print("-" * len(head))
    for s in summaries:
        ratio = s.length_med / shortest if math.isfinite(shortest) else math.nan
        print(f"{s.planner:<16} {f'{s.success}/{s.runs}':>9} {s.in_budget:>9} {s.rejected:>8} "
              f"{s.time_med_ms:>9.1f} {s.time_p90_ms:>9.1f} {s.nodes_med:>9.0f} {s.nodes_p90:>9.0f} "
              f"{s.length_med:>8.2f} {s.length_p90:>8.2f} {ratio:>7.3f}")


def print_targets(by_name: dict[str, Summary], n_seeds: int, shortest: float) -> None:
    print("\nIRPA targets:")
    irpa = by_name.get("irpa")
    if irpa is None:
        print("  n/a: irpa was not run")
        return

    def verdict(label: str, met: bool | None, figures: str) -> None:
        word = "n/a    " if met is None else ("met    " if met else "NOT MET")
        print(f"  {word} {label}: {figures}")

    verdict(f"(1) solves {n_seeds}/{n_seeds} seeds within the time limit",
            irpa.in_budget == n_seeds, f"{irpa.in_budget}/{n_seeds}")
    gb = by_name.get("goal_bias_rrt")
    if gb is None or not gb.success or not irpa.success:
        verdict("(2) median nodes <= 0.2 x goal_bias_rrt", None, "goal_bias_rrt not run or no success")
        verdict("(3) median time <= 0.5 x goal_bias_rrt", None, "goal_bias_rrt not run or no success")
    else:
        verdict("(2) median nodes <= 0.2 x goal_bias_rrt", irpa.nodes_med <= 0.2 * gb.nodes_med,
                f"{irpa.nodes_med:.0f} vs {0.2 * gb.nodes_med:.1f} (= 0.2 x {gb.nodes_med:.0f}); "
                f"ratio {irpa.nodes_med / gb.nodes_med:.3f}")
        verdict("(3) median time <= 0.5 x goal_bias_rrt", irpa.time_med_ms <= 0.5 * gb.time_med_ms,
                f"{irpa.time_med_ms:.1f} ms vs {0.5 * gb.time_med_ms:.1f} ms (= 0.5 x {gb.time_med_ms:.1f}); "
                f"ratio {irpa.time_med_ms / gb.time_med_ms:.3f}")
    if math.isfinite(shortest) and irpa.success:
        verdict("(4) median length <= 1.05 x shortest", irpa.length_med <= 1.05 * shortest,
                f"{irpa.length_med:.2f} vs {1.05 * shortest:.2f} (= 1.05 x {shortest:.2f}); "
                f"ratio {irpa.length_med / shortest:.3f}")
    else:
        verdict("(4) median length <= 1.05 x shortest", None, "no reference (3D) or no success")
    rc = by_name.get("ompl_rrtconnect")
    if rc is None or not rc.success or not irpa.success:
        verdict("(5, stretch) median time <= OMPL RRTConnect", None, "OMPL not run or no success")
    else:
        verdict("(5, stretch) median time <= OMPL RRTConnect", irpa.time_med_ms <= rc.time_med_ms,
                f"{irpa.time_med_ms:.1f} ms vs {rc.time_med_ms:.1f} ms; "
                f"ratio {irpa.time_med_ms / rc.time_med_ms:.3f}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=100, help="seeds 0..N-1 (default 100)")
    parser.add_argument("--time-limit", type=float, default=2.0, help="seconds per run (default 2)")
    parser.add_argument("--planners", nargs="+", choices=list(PLANNERS), default=list(PLANNERS),
                        help="project planners to run (default: all)")
    parser.add_argument("--no-ompl", action="store_true", help="skip the OMPL baselines")
    parser.add_argument("--scenario", default="paper-2d", help="bundled name or YAML path (default paper-2d)")
    parser.add_argument("--csv", metavar="OUT", help="write one row per run to this CSV file")
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error("--seeds must be >= 1")

    scenario = load_scenario(args.scenario)
    seeds = range(args.seeds)
    t_start = time.perf_counter()
    runs: dict[str, list[Run]] = {}
    for name in args.planners:
        runs[name] = [run_ours(scenario, name, s, args.time_limit) for s in tqdm(seeds, desc=name)]

    use_ompl = not args.no_ompl and ob is not None
    if use_ompl:
        level = ou.getLogLevel()
        ou.setLogLevel(ou.LOG_WARN)
        try:
            for label in OMPL_PLANNERS:
                runs[label] = [run_ompl(scenario, label, s, args.time_limit) for s in tqdm(seeds, desc=label)]
        finally:
            ou.setLogLevel(level)

    shortest = math.inf
    if scenario.dim == 2:
        problem = build_problem(scenario)
        _, shortest = visibility_graph_shortest_path(
            problem.space, scenario.environment().obstacles_at(0.0), problem.start, problem.goal)
    wall = time.perf_counter() - t_start

    if args.csv:
        with open(args.csv, "w", newline="", encoding="utf-8") as f:
            writer = csv.DictWriter(f, fieldnames=list(Run.__dataclass_fields__))
            writer.writeheader()
            for rows in runs.values():
                writer.writerows(asdict(r) for r in rows)

    summaries = [summarise(name, rows, args.time_limit) for name, rows in runs.items()]
    print(f"\nscenario {scenario.name}: {args.seeds} seeds, time limit {args.time_limit:g} s, "
          f"benchmark wall time {wall:.0f} s")
    if scenario.dim == 2:
        print(f"reference shortest path (visibility graph, to the goal point): {shortest:.3f}")
    else:
        print("reference shortest path: n/a (the visibility graph is 2D only)")
    print("success = exact solution whose path passes the independent check (start, goal region, "
          "every segment by problem.motion.check_motions); rejected = reported solutions that failed it.")
    print("Medians / p90 over successful runs; in budget = successes with planning time <= the limit; "
          "len/ref = median length / shortest (paths may stop up to the goal tolerance short of the goal).")
    if use_ompl:
        print("OMPL: ompl.geometric planners with default settings, validity = problem.validity.is_valid, "
              "motion validator = a Python MotionValidator subclass calling problem.motion.check_motion "
              "(exact, no discretisation); RNG.setSeed(seed + 1) per run (OMPL refuses 0); "
              "an infinite cost threshold makes RRTstar/BITstar stop at their first exact solution; "
              "time = wall time of SimpleSetup.solve; nodes = PlannerData.numVertices() "
              "(for BITstar this includes its unconnected samples); paths not simplified.")
    elif not args.no_ompl:
        print("OMPL: not importable, baselines skipped.")
    print()
    print_table(summaries, shortest)
    print_targets({s.planner: s for s in summaries}, args.seeds, shortest)


if __name__ == "__main__":
    main()
