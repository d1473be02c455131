"""The shared suite: every planner in PLANNERS passes every test here."""

import time

import numpy as np
import pytest

from conftest import NoMotion, OnlyEndpointsValid, dense_path_valid
from ptm_drake.geometry import ObstacleSet
from ptm_drake.planners import PLANNERS, make_planner
from ptm_drake.problem import IterationLimit, Problem, Status, TimeLimit, path_length
from ptm_drake.scenario import build_problem, load_scenario, parse_scenario
from ptm_drake.space import ObstacleMotionValidator, ObstacleValidityChecker, RealVectorSpace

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
