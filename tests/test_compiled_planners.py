"""The compiled search loops (ptm_drake/_planner_loops.pxi) give the Python loops' runs.

For the same seed and termination condition a planner gives the same status, iterations,
nodes, parents, path and counts with its compiled loop and with its Python loop
(``compiled.ENABLED = False``), on the paper's 2D and 3D maps, in first-solution runs and
under iteration limits (which end runs in the middle of a batch of samples)."""

from __future__ import annotations

import numpy as np
import pytest

from ptm_drake.geometry import compiled_kernels_loaded
from ptm_drake.planners import compiled, make_planner
from ptm_drake.problem import ExactSolution, IterationLimit, TimeLimit
from ptm_drake.scenario import build_problem, load_scenario

COMPILED = ["rrt", "goal_bias_rrt", "rrt_connect", "rrt_star", "dw_rrt", "bp_rrt_star"]

pytestmark = pytest.mark.skipif(not compiled_kernels_loaded(), reason="the compiled kernels are not built")


def _run(name, scenario, seed, termination, enabled, monkeypatch):
    monkeypatch.setattr(compiled, "ENABLED", enabled)
    r = make_planner(name, rng=np.random.default_rng(seed)).solve(build_problem(scenario), termination)
    return (r.status, r.iterations, r.expanded_nodes, r.collision_checks, r.clearance_queries,
            r.path.tolist(), r.tree_nodes.tolist(), r.tree_parents.tolist(),
            {k: v for k, v in r.extra.items() if not k.endswith("_s")})  # DW-RRT's counters and map, no timings


@pytest.mark.parametrize("scene", ["paper-2d", "paper-3d"])
@pytest.mark.parametrize("name", COMPILED)
def test_a_seed_gives_the_python_loops_run(name, scene, monkeypatch):
    scenario = load_scenario(scene)
    for seed in range(12):
        for termination in (TimeLimit(10.0) | ExactSolution(), IterationLimit(5 + 3 * seed)):
            python = _run(name, scenario, seed, termination, False, monkeypatch)
            fast = _run(name, scenario, seed, termination, True, monkeypatch)
            assert fast == python, f"{name} seed {seed} {termination}"


def test_the_compiled_loop_is_used_only_for_obstacle_validators(monkeypatch):
    problem = build_problem(load_scenario("paper-2d"))
    planner = make_planner("rrt", rng=0)
    assert compiled.usable(planner, problem, TimeLimit(1.0)) is not None

    class Custom(type(problem.motion)):
        pass

    problem.motion = Custom(problem.space, problem.motion.obstacles)
    assert compiled.usable(planner, problem, TimeLimit(1.0)) is None


def test_an_unknown_termination_condition_keeps_the_python_loop():
    problem = build_problem(load_scenario("paper-2d"))
    planner = make_planner("rrt", rng=0)

    class Never(TimeLimit):  # a subclass may stop on anything: not a time limit
        def __call__(self, progress):
            return False

    assert compiled.iteration_cap(IterationLimit(5) | TimeLimit(1.0) | ExactSolution()) == 5
    assert compiled.usable(planner, problem, TimeLimit(1.0) | ExactSolution()) is not None
    assert compiled.usable(planner, problem, Never(1.0)) is None
    assert compiled.usable(planner, problem, IterationLimit(3) | Never(1.0)) is None


def test_rrt_star_refining_after_its_first_solution_gives_the_python_loops_run(monkeypatch):
    # Rewiring after the first solution: costs propagate down rewired subtrees.
    from ptm_drake.planners.rrt_star import RRTStar, RRTStarOptions

    scenario = load_scenario("paper-2d")
    for seed in range(4):
        runs = []
        for enabled in (False, True):
            monkeypatch.setattr(compiled, "ENABLED", enabled)
            r = RRTStar(rng=np.random.default_rng(seed), options=RRTStarOptions(refine_iterations=200)).solve(
                build_problem(scenario), IterationLimit(1500))
            runs.append((r.status, r.iterations, r.expanded_nodes, r.collision_checks, r.path.tolist(),
                         r.tree_parents.tolist(), r.extra.keys()))
        assert runs[0][0].value == "exact_solution" and runs[1] == runs[0]


@pytest.mark.parametrize("scene", ["paper-2d", "paper-3d"])
def test_the_compiled_nearest_node_gives_irpas_runs(scene, monkeypatch):
    # Tree.nearest and Tree.min_sq_distance (IRPA's nearest node and barrier marks) in
    # compiled code against numpy's argmin and min of Tree.sq_distances.
    from ptm_drake.planners import base

    from ptm_drake.planners import irpa

    monkeypatch.setattr(irpa._Search, "_compiled_gated", lambda self: None)  # the Python loop asks Tree
    scenario = load_scenario(scene)
    kernels = base._kernels
    for seed in range(5):
        for termination in (TimeLimit(10.0) | ExactSolution(), IterationLimit(20 + 7 * seed)):
            runs = []
            for k in (None, kernels):
                monkeypatch.setattr(base, "_kernels", k)
                r = make_planner("irpa", rng=np.random.default_rng(seed)).solve(build_problem(scenario), termination)
                runs.append((r.status, r.iterations, r.expanded_nodes, r.collision_checks, r.clearance_queries,
                             r.path.tolist(), r.tree_nodes.tolist(), r.tree_parents.tolist()))
            assert runs[1] == runs[0], f"seed {seed} {termination}"


def test_tree_nearest_takes_any_vector():
    from ptm_drake.planners.base import Tree

    dut = Tree(2)
    for p in ([0.0, 0.0], [1.0, 1.0], [2.0, 0.0]):
        dut.add(np.array(p), -1, 0.0)
    assert dut.nearest(np.array([1.9, 0.2])) == 2
    assert dut.nearest([1, 1]) == 1                      # a list of ints: the numpy path
    strided = np.array([[0.0, 5.0], [0.1, 0.1]])[:, 1]  # (5.0, 0.1), a strided view
    assert dut.nearest(strided) == int(np.argmin(dut.sq_distances(strided))) == 2
    assert dut.min_sq_distance(np.array([1.0, 2.0])) == 1.0


def test_one_point_coverage_is_the_batch_answer():
    # SensorField.covered answers one point in compiled code (IRPA's dead zones), many with numpy.
    from ptm_drake.sensors import SensorField

    rng = np.random.default_rng(0)
    for dim in (2, 3):
        for _ in range(50):
            m = int(rng.integers(1, 30))
            dut = SensorField(rng.uniform(0, 10, (m, dim)), rng.uniform(0.1, 3, m))
            points = rng.uniform(0, 10, (40, dim))
            points[0] = dut.positions[0] + np.eye(dim)[0] * dut.radii[0]  # on a sensor's rim
            assert [bool(dut.covered(p)[0]) for p in points] == dut.covered(points).tolist()


@pytest.mark.parametrize("options", [{}, {"adaptive_step": False}, {"gating": False, "equilibrium_gain": 2.0}])
def test_irpas_compiled_move_gives_the_numpy_moves_runs(options, monkeypatch):
    from ptm_drake.planners import irpa

    monkeypatch.setattr(irpa._Search, "_compiled_gated", lambda self: None)  # the Python loop asks _irpa_move
    scenario = load_scenario("paper-2d")
    compiled_move = irpa._irpa_move
    assert compiled_move is not None
    for seed in range(4):
        runs = []
        for move in (None, compiled_move):
            monkeypatch.setattr(irpa, "_irpa_move", move)
            r = irpa.IRPA(rng=np.random.default_rng(seed), options=irpa.IRPAOptions(**options)).solve(
                build_problem(scenario), TimeLimit(10.0) | ExactSolution())
            runs.append((r.status, r.iterations, r.expanded_nodes, r.collision_checks, r.clearance_queries,
                         r.path.tolist(), r.tree_nodes.tolist()))
        assert runs[1] == runs[0], f"seed {seed}"


@pytest.mark.parametrize("name", ["rrt_star", "bp_rrt_star", "dw_rrt"])
def test_a_seed_gives_the_python_loops_run_on_the_map_in_millimetres(name, monkeypatch):
    # The length-unit-scaled options (RRT*'s rewiring threshold, DW-RRT's cells) reach the loops.
    scenario = load_scenario("paper-2d").scaled(1000.0)
    for seed in range(4):
        for termination in (TimeLimit(10.0) | ExactSolution(), IterationLimit(200)):
            python = _run(name, scenario, seed, termination, False, monkeypatch)
            fast = _run(name, scenario, seed, termination, True, monkeypatch)
            assert fast == python, f"{name} seed {seed} {termination}"


# IRPA's gated iteration (irpa._Search.gated_compiled). Its escape runs compiled whenever the
# gated loop does and is not a port of the Python escape rounds (docs/irpa.md), so full runs
# compare the gated loop alone, both with the compiled escape; runs that never escape
# compare compiled.ENABLED on and off.

IRPA_SWITCHES = [{}, {"adaptive_step": False}, {"gating": False}, {"certify": False}, {"barrier_marks": False},
                 {"goal_connect": False}, {"use_sensors": False}, {"backtracking": False},
                 {"dead_zone_simplification": False}, {"escape": "off"},
                 {"adaptive_step": False, "gating": False, "barrier_marks": False, "goal_connect": False,
                  "certify": False, "use_sensors": False, "backtracking": False, "dead_zone_simplification": False,
                  "escape": "off"}]


def _irpa_run(problem, seed, termination, options, gated_compiled, monkeypatch):
    from ptm_drake.planners import irpa

    monkeypatch.setattr(irpa._Search, "_compiled_gated",
                        _COMPILED_GATED if gated_compiled else (lambda self: None))
    r = irpa.IRPA(rng=np.random.default_rng(seed), options=irpa.IRPAOptions(**options)).solve(problem, termination)
    extra = {k: v for k, v in r.extra.items() if not k.endswith("_s") and k not in ("gated_loop", "escape_loop")}
    return (r.status, r.iterations, r.expanded_nodes, r.collision_checks, r.clearance_queries, r.path.tolist(),
            r.raw_path.tolist() if r.raw_path is not None else None, r.tree_nodes.tolist(),
            r.tree_parents.tolist(), extra), r.extra["gated_loop"]


def _compare_gated_loops(problem_of, seeds, options, terminations, monkeypatch):
    for seed in seeds:
        for termination in terminations(seed):
            python, loop = _irpa_run(problem_of(), seed, termination, options, False, monkeypatch)
            fast, fast_loop = _irpa_run(problem_of(), seed, termination, options, True, monkeypatch)
            assert (loop, fast_loop) == ("python", "compiled")
            assert fast == python, f"seed {seed} {termination} {options}"


from ptm_drake.planners.irpa import _Search as _IRPASearch  # noqa: E402

_COMPILED_GATED = _IRPASearch._compiled_gated


def _first_and_limited(seed):
    return (TimeLimit(20.0) | ExactSolution(), IterationLimit(20 + 37 * seed))


@pytest.mark.parametrize("scene", ["paper-2d", "paper-3d"])
@pytest.mark.parametrize("options", IRPA_SWITCHES, ids=lambda o: ",".join(o) or "default")
def test_irpas_compiled_gated_loop_gives_the_python_loops_run(scene, options, monkeypatch):
    scenario = load_scenario(scene)
    _compare_gated_loops(lambda: build_problem(scenario), range(8), options, _first_and_limited, monkeypatch)


HARD = ["bugtrap-cup", "bugtrap-nested", "maze-8x8", "narrow-gap-0.6", "clutter-100", "window-3d-double",
        "clutter-3d-350"]


@pytest.mark.parametrize("scene", HARD)
def test_irpas_compiled_gated_loop_gives_the_python_loops_run_on_hard_scenes(scene, monkeypatch):
    from pathlib import Path

    import ptm_drake

    scenario = load_scenario(str(Path(ptm_drake.__file__).parent / "bench" / "suite" / f"{scene}.yaml"))
    _compare_gated_loops(lambda: build_problem(scenario), range(3), {}, _first_and_limited, monkeypatch)


@pytest.mark.parametrize("scene", ["paper-2d", "paper-3d"])
def test_irpa_without_an_escape_gives_the_python_loops_run(scene, monkeypatch):
    # Runs that never escape: everything compiled against everything in Python.
    scenario = load_scenario(scene)
    for options, terminations in (({"escape": "off"}, _first_and_limited),
                                  ({}, lambda seed: (IterationLimit(5 + 9 * seed),))):
        for seed in range(10):
            for termination in terminations(seed):
                runs = []
                for enabled in (False, True):
                    monkeypatch.setattr(compiled, "ENABLED", enabled)
                    runs.append(_irpa_run(build_problem(scenario), seed, termination, options, True, monkeypatch))
                assert [loop for _, loop in runs] == ["python", "compiled"]
                assert runs[1][0] == runs[0][0], f"seed {seed} {termination} {options}"


def test_irpas_records_grow_the_same_way_in_both_loops(monkeypatch):
    # Records of 3 entries: both loops double them many times during a search.
    from ptm_drake.planners import irpa

    monkeypatch.setattr(irpa._NodeRecords, "CAPACITY", 3)
    scenario = load_scenario("paper-2d")
    _compare_gated_loops(lambda: build_problem(scenario), range(4), {}, _first_and_limited, monkeypatch)


def test_irpas_compiled_dead_zones_follow_the_sensor_field(monkeypatch):
    # Sensors seeing two of three coordinates (axes), and a field with no sensor (all dead zone).
    from ptm_drake.sensors import SensorField

    scenario = load_scenario("paper-3d")
    rng = np.random.default_rng(3)
    probe = build_problem(scenario)
    lower, upper = probe.space.lower[:2], probe.space.upper[:2]
    fields = [SensorField(rng.uniform(lower, upper, (9, 2)), rng.uniform(2.0, 6.0, 9), axes=(0, 2)),
              SensorField(np.zeros((0, 3)), np.zeros(0))]
    for field in fields:
        def problem_of():
            problem = build_problem(scenario)
            problem.sensors = field
            return problem
        _compare_gated_loops(problem_of, range(5), {}, _first_and_limited, monkeypatch)


def test_irpa_keeps_the_python_gated_loop_where_the_compiled_one_does_not_apply(monkeypatch):
    from ptm_drake.planners import irpa
    from ptm_drake.sensors import SensorField

    scenario = load_scenario("paper-2d")

    def loop_of(problem, **options):
        r = irpa.IRPA(rng=np.random.default_rng(0), options=irpa.IRPAOptions(**options)).solve(
            problem, IterationLimit(30))
        return r.extra["gated_loop"]

    assert loop_of(build_problem(scenario)) == "compiled"
    assert loop_of(build_problem(scenario), potential="ratio") == "python"
    many = build_problem(scenario)
    many.sensors = SensorField(np.random.default_rng(0).uniform(0, 30, (300, 2)), np.full(300, 1.0))
    assert loop_of(many) == "python"  # k-d trees answer SensorField.covered
    assert loop_of(many, dead_zone_simplification=False) == "compiled"  # no dead zones asked
    other_oracle = build_problem(scenario)

    class Validity(type(other_oracle.validity)):
        pass

    other_oracle.validity = Validity(other_oracle.validity.space, other_oracle.validity.obstacles)
    assert loop_of(other_oracle) == "python"
    monkeypatch.setattr(compiled, "ENABLED", False)
    assert loop_of(build_problem(scenario)) == "python"
