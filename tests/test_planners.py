"""The shared suite: every planner in PLANNERS passes every test here."""

import time

import numpy as np
import pytest

from conftest import NoMotion, OnlyEndpointsValid, dense_path_valid
from ptm_drake.geometry import ObstacleSet
from ptm_drake.planners import PLANNERS, make_planner
from ptm_drake.problem import ExactSolution, IterationLimit, Problem, Status, TimeLimit, path_length
from ptm_drake.scenario import build_problem, load_scenario, parse_scenario
from ptm_drake.space import ObstacleMotionValidator, ObstacleValidityChecker, RealVectorSpace
from ptm_drake.validation import check_path

NAMES = sorted(PLANNERS)


def _empty_problem(dim=2):
    space = RealVectorSpace(np.zeros(dim), np.full(dim, 10.0))
    obstacles = ObstacleSet(dim)
    return Problem(space, ObstacleValidityChecker(space, obstacles), ObstacleMotionValidator(space, obstacles),
                   np.full(dim, 1.0), np.full(dim, 9.0), 0.5)





@pytest.mark.parametrize("name", NAMES)
def test_trivial_problem_solved_straight(name):
    problem = _empty_problem()
    dut = make_planner(name, rng=np.random.default_rng(0))
    result = dut.solve(problem, TimeLimit(5.0))
    assert result.status == Status.EXACT_SOLUTION and result.success
    assert np.allclose(result.path[0], problem.start)
    assert np.linalg.norm(result.path[-1] - problem.goal) <= problem.goal_tolerance
    # Nothing is in the way, so no planner should wander far from the straight line.
    assert result.path_length <= 1.5 * np.linalg.norm(problem.goal - problem.start)


@pytest.mark.parametrize("name", NAMES)
def test_trivial_problem_3d(name):
    problem = _empty_problem(dim=3)
    result = make_planner(name, rng=np.random.default_rng(1)).solve(problem, TimeLimit(5.0))
    assert result.success
    assert result.path.shape[1] == 3


@pytest.mark.parametrize("name", NAMES)
def test_never_valid_space_stops_within_budget(name):
    space = RealVectorSpace(np.zeros(2), np.full(2, 10.0))
    start, goal = np.array([1.0, 1.0]), np.array([9.0, 9.0])
    problem = Problem(space, OnlyEndpointsValid(start, goal), NoMotion(), start, goal, 0.5)
    dut = make_planner(name, rng=np.random.default_rng(0))
    budget = 0.3
    t0 = time.perf_counter()
    result = dut.solve(problem, TimeLimit(budget))
    wall = time.perf_counter() - t0
    assert result.status == Status.TIMEOUT
    assert not result.success and len(result.path) == 0
    assert wall <= budget + 0.1
    assert result.planning_time_s <= budget + 0.1


@pytest.mark.parametrize("name", NAMES)
def test_iteration_limit_is_respected(name):
    space = RealVectorSpace(np.zeros(2), np.full(2, 10.0))
    start, goal = np.array([1.0, 1.0]), np.array([9.0, 9.0])
    problem = Problem(space, OnlyEndpointsValid(start, goal), NoMotion(), start, goal, 0.5)
    result = make_planner(name, rng=np.random.default_rng(0)).solve(problem, IterationLimit(50) | TimeLimit(5.0))
    assert result.status == Status.TIMEOUT
    assert result.iterations == 50


@pytest.mark.parametrize("name", NAMES)
def test_invalid_start_and_goal_are_reported(name):
    problem = _empty_problem()
    blocked = ObstacleSet(2, boxes=[], spheres=[])
    from ptm_drake.geometry import Sphere

    blocked = ObstacleSet(2, spheres=[Sphere((1.0, 1.0), 0.5)])
    problem.validity = ObstacleValidityChecker(problem.space, blocked)
    result = make_planner(name, rng=np.random.default_rng(0)).solve(problem, TimeLimit(1.0))
    assert result.status == Status.INVALID_START
    blocked = ObstacleSet(2, spheres=[Sphere((9.0, 9.0), 0.5)])
    problem.validity = ObstacleValidityChecker(problem.space, blocked)
    result = make_planner(name, rng=np.random.default_rng(0)).solve(problem, TimeLimit(1.0))
    assert result.status == Status.INVALID_GOAL


@pytest.mark.parametrize("name", NAMES)
def test_paper_2d_fixed_seeds_succeed_with_valid_paths(name, paper_2d):
    successes = 0
    for seed in range(5):
        problem = build_problem(paper_2d)
        result = make_planner(name, rng=np.random.default_rng(seed)).solve(problem, TimeLimit(10.0))
        if not result.success:
            continue
        successes += 1
        path = result.path
        assert np.allclose(path[0], paper_2d.start)
        assert np.linalg.norm(path[-1] - paper_2d.goal) <= paper_2d.goal_tolerance
        assert dense_path_valid(path, paper_2d), f"{name} seed {seed}: path fails the dense check"
        assert result.path_length == pytest.approx(path_length(path))
        assert result.expanded_nodes >= 1 and result.collision_checks > 0
        assert result.response_cycle_s > 0
    assert successes == 5


@pytest.mark.parametrize("name", NAMES)
def test_same_seed_same_result(name, paper_2d):
    runs = []
    for _ in range(2):
        problem = build_problem(paper_2d)
        runs.append(make_planner(name, rng=np.random.default_rng(7)).solve(problem, IterationLimit(400)))
    a, b = runs
    assert a.status == b.status
    assert a.expanded_nodes == b.expanded_nodes and a.iterations == b.iterations
    assert a.collision_checks == b.collision_checks
    assert np.array_equal(a.path, b.path)
    assert np.array_equal(a.tree_nodes, b.tree_nodes)


@pytest.mark.parametrize("name", NAMES)
def test_paths_valid_in_3d_scenario(name):
    scenario = load_scenario("paper-3d")
    problem = build_problem(scenario)
    result = make_planner(name, rng=np.random.default_rng(3)).solve(problem, TimeLimit(10.0))
    assert result.success
    # Dense independent check against the obstacles frozen at t = 0.
    obstacles = problem.validity.obstacles
    pts = np.vstack([a + np.linspace(0, 1, 200)[:, None] * (b - a) for a, b in zip(result.path[:-1], result.path[1:])])
    assert (obstacles.clearance(pts) > 0).all()


@pytest.mark.parametrize("name", NAMES)
def test_walled_in_goal_is_not_solved(name):
    # The goal sits in a closed ring of boxes: the planner must never claim success.
    text = {
        "name": "walled", "dim": 2, "bounds": [[0, 10], [0, 10]], "start": [1, 1], "goal": [7, 7],
        "obstacles": [
            {"type": "box", "min": [5, 5], "max": [9, 5.5]}, {"type": "box", "min": [5, 8.5], "max": [9, 9]},
            {"type": "box", "min": [5, 5], "max": [5.5, 9]}, {"type": "box", "min": [8.5, 5], "max": [9, 9]},
        ],
    }
    problem = build_problem(parse_scenario(text))
    result = make_planner(name, rng=np.random.default_rng(0)).solve(problem, TimeLimit(0.5))
    assert not result.success
    assert result.status == Status.TIMEOUT


@pytest.mark.parametrize("name", NAMES)
def test_bug_trap_is_escaped(name):
    # A U-shaped trap opening away from the goal: greedy goal-seeking gets stuck
    # against its back wall, so this checks that gating keeps completeness.
    text = {
        "name": "bug-trap", "dim": 2, "bounds": [[0, 20], [0, 20]], "start": [10, 10], "goal": [18, 10],
        "safe_distance": 0.2,
        "obstacles": [
            {"type": "box", "min": [7, 13], "max": [13, 13.5]},
            {"type": "box", "min": [7, 6.5], "max": [13, 7]},
            {"type": "box", "min": [13, 6.5], "max": [13.5, 13.5]},
        ],
    }
    scenario = parse_scenario(text)
    problem = build_problem(scenario)
    result = make_planner(name, rng=np.random.default_rng(2)).solve(problem, TimeLimit(10.0))
    assert result.success
    assert dense_path_valid(result.path, scenario)


class _BrokenChecker(OnlyEndpointsValid):
    """Raises once planning is under way, as a faulty user checker might."""

    def _is_valid(self, states):
        if self.state_checks > 2:
            raise RuntimeError("sensor offline")
        return super()._is_valid(states)


class _BrokenMotion(NoMotion):
    def _check_motions(self, a, b):
        raise RuntimeError("sensor offline")


@pytest.mark.parametrize("name", NAMES)
def test_a_failing_checker_gives_status_error(name):
    space = RealVectorSpace(np.zeros(2), np.full(2, 10.0))
    start, goal = np.array([1.0, 1.0]), np.array([9.0, 9.0])
    problem = Problem(space, _BrokenChecker(start, goal), _BrokenMotion(), start, goal, 0.5)
    result = make_planner(name, rng=np.random.default_rng(0)).solve(problem, TimeLimit(1.0))
    assert result.status == Status.ERROR and not result.success
    assert "sensor offline" in result.extra["error"]
    assert result.to_json_dict()["status"] == "error"


# --------------------------------------------------------------------------- claimed solutions are valid paths
#
# The contract: a path is valid when every point of every segment is valid.
# Every solution a planner reports is re-checked here independently of the
# planner: each segment with the problem's own motion validator, and points
# every 0.01 along each segment with the problem's validity checker.


def _assert_claims_valid(runs):
    """runs: (label, problem, result); returns the number of claimed solutions."""
    claimed = 0
    for label, problem, result in runs:
        if not result.success:
            continue
        claimed += 1
        check = check_path(result.path, problem.validity, problem.motion, spacing=0.01)
        assert check.valid, (f"{label}: segments {check.rejected_segments} rejected by the motion validator, "
                             f"{check.invalid_points} of {check.points} dense points invalid")
    return claimed


@pytest.mark.parametrize("scene", ["paper-2d", "paper-3d"])
def test_robot_base_solutions_pass_the_dense_recheck(scene):
    # The 40 runs: IRPA and RRT-Connect planning ddr_arm's base with
    # Drake's collision checker, seeds 0-9, on each paper map (20 per map).
    from ptm_drake.systems.scene import make_scenario_drake_problem

    runs = []
    for name in ("irpa", "rrt_connect"):
        for seed in range(10):
            problem = make_scenario_drake_problem(scene, joints="base")
            result = make_planner(name, rng=np.random.default_rng(seed)).solve(
                problem, IterationLimit(5000) | TimeLimit(60.0))
            runs.append((f"{scene} {name} seed {seed}", problem, result))
    assert _assert_claims_valid(runs) >= 18


ARM_START = np.array([1.57, 1.3, 0.3, 0.0, 0.0, 0.0])
ARM_GOAL = np.array([-1.57, 1.3, 0.3, 0.0, 0.0, 0.0])


def _robot_problem(joints):
    from ptm_drake.systems.collision import make_drake_problem

    if joints == "base":
        return make_drake_problem(joints="base", start=[3.0, 8.0, 0.0], goal=[11.0, 16.0, 1.0])
    if joints == "arm":  # the base parked in front of box_1: the arm must lift over it
        return make_drake_problem(joints="arm", start=ARM_START, goal=ARM_GOAL, base_pose=(18.0, 11.5, np.pi / 2))
    return make_drake_problem(joints="all", start=np.r_[3.0, 8.0, 0.0, ARM_START],
                              goal=np.r_[11.0, 16.0, 1.0, ARM_GOAL])


@pytest.mark.parametrize("joints", ["base", "arm", "all"])
def test_robot_solutions_of_every_planner_pass_the_dense_recheck(joints):
    runs = []
    for name in NAMES:
        problem = _robot_problem(joints)
        result = make_planner(name, rng=np.random.default_rng(0)).solve(problem, IterationLimit(1500) | TimeLimit(3.0))
        runs.append((f"{joints} {name}", problem, result))
    # Most planners solve these; the check must not pass vacuously.
    assert _assert_claims_valid(runs) >= 4


def _scenario_problems():
    from ptm_drake.occupancy import make_grid_problem
    from ptm_drake.sensors import FREE, OCCUPIED, occupancy_grid

    yield "paper-2d", build_problem(load_scenario("paper-2d"))
    yield "paper-3d", build_problem(load_scenario("paper-3d"))
    # The occupancy-grid backend: paper-2d rasterised at 0.5, planned with an inflation.
    scenario = load_scenario("paper-2d")
    exact = build_problem(scenario)
    grid = occupancy_grid(exact.validity, scenario.lower, scenario.upper, 0.5)
    occupancy = np.where(grid.free, FREE, OCCUPIED).astype(np.int8)
    yield "paper-2d grid", make_grid_problem(occupancy, grid, start=scenario.start, goal=scenario.goal,
                                             inflation=0.3, goal_tolerance=0.5)


@pytest.mark.parametrize("name", NAMES)
def test_scenario_solutions_pass_the_dense_recheck(name):
    runs = []
    for seed in range(2):
        for label, problem in _scenario_problems():
            result = make_planner(name, rng=np.random.default_rng(seed)).solve(
                problem, IterationLimit(5000) | TimeLimit(10.0))
            runs.append((f"{label} {name} seed {seed}", problem, result))
    assert _assert_claims_valid(runs) >= 3


# --------------------------------------------------------------------------- one counting rule for every planner


class _CountingValidity(ObstacleValidityChecker):
    """Counts, independently of the checker's own counters, every state and clearance asked."""

    def __init__(self, space, obstacles):
        super().__init__(space, obstacles)
        self.seen_states = 0
        self.seen_clearances = 0

    def _is_valid(self, states):
        self.seen_states += len(states)
        return super()._is_valid(states)

    def _clearance(self, states):
        self.seen_clearances += len(states)
        return super()._clearance(states)

    def _obstacle_clearances(self, states):
        self.seen_clearances += len(states)
        return super()._obstacle_clearances(states)

    def _clearance_and_inhibition(self, states, band):
        self.seen_clearances += len(states)
        return super()._clearance_and_inhibition(states, band)


class _CountingMotion(ObstacleMotionValidator):
    def __init__(self, space, obstacles):
        super().__init__(space, obstacles)
        self.seen_segments = 0

    def _check_motions(self, a, b):
        self.seen_segments += len(a)
        return super()._check_motions(a, b)

    def _check_motion(self, a, b):
        self.seen_segments += 1
        return super()._check_motion(a, b)


def _with_ompl(names):
    try:
        import ompl  # noqa: F401
    except ImportError:
        return names
    return names + ["ompl:RRTConnect", "ompl:RRTstar"]


@pytest.mark.parametrize("name", _with_ompl(NAMES))
def test_every_query_is_counted_the_same_way(name, paper_2d):
    # collision_checks = every state and segment asked; clearance_queries = every
    # distance query plus the motions certified without a check.
    obstacles = build_problem(paper_2d).validity.obstacles
    space = RealVectorSpace(paper_2d.lower, paper_2d.upper)
    validity, motion = _CountingValidity(space, obstacles), _CountingMotion(space, obstacles)
    problem = Problem(space, validity, motion, paper_2d.start, paper_2d.goal, paper_2d.goal_tolerance)
    termination = IterationLimit(3000) | TimeLimit(20.0) | ExactSolution()
    result = make_planner(name, rng=np.random.default_rng(4)).solve(problem, termination)
    assert result.success
    assert result.collision_checks == validity.seen_states + motion.seen_segments > 0
    certified = result.clearance_queries - validity.seen_clearances
    assert certified >= 0
    if name == "irpa":
        assert certified == result.extra["certified_motions"] > 0
    elif name == "bp_rrt_star":
        assert certified == result.extra["envelope_certified"]
    else:
        assert certified == 0


def test_irpa_with_every_component_off_is_goal_bias_rrt(paper_2d):
    from ptm_drake.planners import GoalBiasRRTOptions, IRPAOptions

    off = IRPAOptions(adaptive_step=False, gating=False, barrier_marks=False, goal_connect=False, certify=False,
                      use_sensors=False, backtracking=False, dead_zone_simplification=False, escape="off",
                      goal_bias=0.05)
    assert GoalBiasRRTOptions().goal_bias == 0.05 and off.step is None and GoalBiasRRTOptions().step is None
    for seed in range(5):
        runs = []
        for name, options in (("irpa", off), ("goal_bias_rrt", None)):
            problem = build_problem(paper_2d)
            runs.append(make_planner(name, rng=np.random.default_rng(seed), options=options).solve(
                problem, IterationLimit(5000) | TimeLimit(20.0)))
        irpa, rrt = runs
        assert irpa.success and rrt.success
        assert np.array_equal(irpa.path, rrt.path)
        assert np.array_equal(irpa.tree_nodes, rrt.tree_nodes)
        assert (irpa.iterations, irpa.collision_checks, irpa.clearance_queries) == \
            (rrt.iterations, rrt.collision_checks, rrt.clearance_queries)
        assert irpa.clearance_queries == 0


def test_a_planner_bug_propagates_instead_of_becoming_a_status():
    problem = _empty_problem()
    dut = make_planner("rrt", rng=np.random.default_rng(0))

    def broken(*_args):
        raise ZeroDivisionError("a bug in the planner")

    dut._search = broken
    with pytest.raises(ZeroDivisionError):
        dut.solve(problem, TimeLimit(1.0))
