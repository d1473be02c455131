"""OMPL's planners behind the Planner interface (ptm_drake.planners.ompl_planner)."""

import math
import sys
import time

import numpy as np
import pytest

pytest.importorskip("ompl")

import ptm_drake.planners as planners  # noqa: E402
from conftest import NoMotion, OnlyEndpointsValid  # noqa: E402
from ptm_drake.geometry import ObstacleSet  # noqa: E402
from ptm_drake.planners import make_planner, parse_options  # noqa: E402
from ptm_drake.planners.ompl_planner import OMPL_PLANNERS, OmplOptions, OmplPlanner  # noqa: E402
from ptm_drake.problem import ExactSolution, IterationLimit, Problem, Status, TimeLimit  # noqa: E402
from ptm_drake.scenario import build_problem, load_scenario  # noqa: E402
from ptm_drake.space import (ObstacleMotionValidator, ObstacleValidityChecker, RealVectorSpace,  # noqa: E402
                             StateValidityChecker)
from ptm_drake.validation import check_path  # noqa: E402

CORE = ["ompl:RRTConnect", "ompl:RRT", "ompl:RRTstar", "ompl:BITstar"]
# PRM polls the termination condition from its own thread: the adapter's other path.
STOPPING = [*CORE, "ompl:PRM"]


def _empty_problem(dim=2):
    space = RealVectorSpace(np.zeros(dim), np.full(dim, 10.0))
    obstacles = ObstacleSet(dim)
    return Problem(space, ObstacleValidityChecker(space, obstacles), ObstacleMotionValidator(space, obstacles),
                   np.full(dim, 1.0), np.full(dim, 9.0), 0.5)


def _never_valid_problem():
    space = RealVectorSpace(np.zeros(2), np.full(2, 10.0))
    start, goal = np.array([1.0, 1.0]), np.array([9.0, 9.0])
    return Problem(space, OnlyEndpointsValid(start, goal), NoMotion(), start, goal, 0.5)


@pytest.fixture(scope="module")
def paper_2d_scenario():
    return load_scenario("paper-2d")


def test_supported_planners_are_listed():
    for name in ("RRT", "RRTConnect", "RRTstar", "BITstar", "PRM", "PRMstar", "KPIECE1", "InformedRRTstar"):
        assert name in OMPL_PLANNERS
    dut = make_planner("ompl:RRTConnect", rng=0)
    assert isinstance(dut, OmplPlanner) and dut.name == "ompl:RRTConnect"


@pytest.mark.parametrize("name", ["ompl:" + n for n in OMPL_PLANNERS])
def test_trivial_problem_solved(name):
    problem = _empty_problem()
    dut = make_planner(name, rng=np.random.default_rng(0))
    result = dut.solve(problem, TimeLimit(5.0) | ExactSolution())
    assert result.status == Status.EXACT_SOLUTION and result.success
    assert result.planner == name
    assert np.allclose(result.path[0], problem.start)
    assert np.linalg.norm(result.path[-1] - problem.goal) <= problem.goal_tolerance
    assert check_path(result.path, problem.validity, problem.motion).valid
    if name in STOPPING:  # KPIECE's first paths may wander; the core planners' must not
        assert result.path_length <= 2.0 * np.linalg.norm(problem.goal - problem.start)
    assert result.expanded_nodes >= 2 and result.collision_checks > 0
    assert result.iterations >= 1
    assert 1 <= result.extra["ompl_seed"] < 2**31


@pytest.mark.parametrize("name", STOPPING)
def test_never_valid_space_stops_within_budget(name):
    problem = _never_valid_problem()
    dut = make_planner(name, rng=np.random.default_rng(0))
    budget = 0.3
    t0 = time.perf_counter()
    result = dut.solve(problem, TimeLimit(budget))
    wall = time.perf_counter() - t0
    assert result.status == Status.TIMEOUT
    assert not result.success and len(result.path) == 0
    assert wall <= budget + 0.1
    assert result.planning_time_s <= budget + 0.1


@pytest.mark.parametrize("name", STOPPING)
def test_iteration_limit_is_respected(name):
    problem = _never_valid_problem()
    dut = make_planner(name, rng=np.random.default_rng(0))
    result = dut.solve(problem, IterationLimit(50) | TimeLimit(5.0))
    assert result.status == Status.TIMEOUT
    assert result.iterations == 50
    assert result.planning_time_s < 2.0


@pytest.mark.parametrize("name", CORE)
def test_same_seed_same_run(name, paper_2d_scenario):
    runs = []
    for _ in range(2):
        problem = build_problem(paper_2d_scenario)
        dut = make_planner(name, rng=np.random.default_rng(7))
        r = dut.solve(problem, IterationLimit(300) | TimeLimit(10.0))
        runs.append(r)
    a, b = runs
    assert a.status == b.status
    assert np.array_equal(a.path, b.path)
    assert (a.iterations, a.collision_checks, a.expanded_nodes) == (b.iterations, b.collision_checks, b.expanded_nodes)
    assert a.extra["ompl_seed"] == b.extra["ompl_seed"]
    # The anytime planners ran to the limit; RRT and RRTConnect stopped at their solution.
    assert a.iterations == 300 or a.status == Status.EXACT_SOLUTION


def test_different_seeds_differ(paper_2d_scenario):
    paths = []
    for seed in (1, 2):
        problem = build_problem(paper_2d_scenario)
        dut = make_planner("ompl:RRTConnect", rng=seed)
        paths.append(dut.solve(problem, TimeLimit(2.0)).path)
    assert not (paths[0].shape == paths[1].shape and np.array_equal(paths[0], paths[1]))


def test_rrt_connect_solves_paper_2d(paper_2d_scenario):
    for seed in range(5):
        problem = build_problem(paper_2d_scenario)
        dut = make_planner("ompl:RRTConnect", rng=np.random.default_rng(seed))
        result = dut.solve(problem, TimeLimit(2.0))
        assert result.success, (seed, result.status)
        assert np.allclose(result.path[0], problem.start)
        assert problem.reached(result.path[-1:])[0]
        check = check_path(result.path, problem.validity, problem.motion)
        assert check.valid, (seed, check)


def test_rrt_star_stops_at_first_solution(paper_2d_scenario):
    problem = build_problem(paper_2d_scenario)
    seen = []
    dut = make_planner("ompl:RRTstar", rng=np.random.default_rng(0))
    result = dut.solve(problem, TimeLimit(2.0) | ExactSolution(),
                       observer=lambda progress, trees: seen.append(progress.best_length))
    assert result.success
    assert result.planning_time_s < 0.5
    finite = [v for v in seen if math.isfinite(v)]
    assert finite and len(set(finite)) == 1  # one solution, never improved
    assert result.path_length == pytest.approx(finite[0], rel=1e-9)


def test_rrt_star_improves_until_time_limit(paper_2d_scenario):
    problem = build_problem(paper_2d_scenario)
    seen = []
    dut = make_planner("ompl:RRTstar", rng=np.random.default_rng(0))
    result = dut.solve(problem, TimeLimit(1.0),
                       observer=lambda progress, trees: seen.append((progress.elapsed, progress.best_length)))
    assert result.success
    # It plans until the limit (an optimizing planner) and then stops: the upper bound leaves room
    # for a loaded machine (1.32 s was seen with two simulations beside the suite), not for a run
    # that ignores the limit.
    assert 0.95 <= result.planning_time_s <= 3.0
    lengths = [v for _, v in seen if math.isfinite(v)]
    assert len(lengths) >= 3
    assert all(b <= a for a, b in zip(lengths, lengths[1:]))
    assert lengths[-1] < lengths[0]
    times = [t for t, v in seen if math.isfinite(v)]
    assert times[-1] > times[0]
    assert result.path_length == pytest.approx(lengths[-1], rel=1e-9)
    assert check_path(result.path, problem.validity, problem.motion).valid


def test_range_option_bounds_the_motions():
    problem = _empty_problem()
    dut = make_planner("ompl:RRTConnect", rng=np.random.default_rng(0), range=1.0)
    assert dut.options == OmplOptions(range=1.0)
    result = dut.solve(problem, TimeLimit(5.0))
    assert result.success
    assert np.all(np.linalg.norm(np.diff(result.path, axis=0), axis=1) <= 1.0 + 1e-9)


@pytest.mark.parametrize("kwargs, field", [
    ({"range": 0.0}, "range"), ({"range": -1.0}, "range"), ({"range": math.inf}, "range"),
    ({"range": math.nan}, "range"), ({"goal_bias": 1.5}, "goal_bias"), ({"goal_bias": -0.1}, "goal_bias"),
])
def test_options_are_range_checked(kwargs, field):
    with pytest.raises(ValueError, match=field):
        OmplOptions(**kwargs)


def test_options_the_planner_lacks_are_refused():
    with pytest.raises(ValueError, match="range"):
        make_planner("ompl:BITstar", rng=0, range=1.0)
    with pytest.raises(ValueError, match="goal_bias"):
        make_planner("ompl:RRTConnect", rng=0, goal_bias=0.1)
    assert make_planner("ompl:RRT", rng=0, goal_bias=0.1, range=2.0).options == OmplOptions(range=2.0, goal_bias=0.1)


def test_parse_options():
    assert parse_options("ompl:RRTConnect", {}) == OmplOptions()
    assert parse_options("ompl:RRTstar", {"range": "2.5", "goal_bias": 0.1}) == OmplOptions(range=2.5, goal_bias=0.1)
    assert parse_options("ompl:RRT", {"range": "none"}) == OmplOptions()
    with pytest.raises(ValueError, match="simplify"):
        parse_options("ompl:RRTConnect", {"simplify": True})
    with pytest.raises(ValueError, match="range"):
        parse_options("ompl:RRTConnect", {"range": "far"})


def test_unknown_and_unsupported_names():
    with pytest.raises(ValueError, match="ompl:Nope") as info:
        make_planner("ompl:Nope", rng=0)
    assert "\n" not in str(info.value) and "ompl:RRTConnect" in str(info.value)
    with pytest.raises(ValueError, match="ompl:Nope"):
        parse_options("ompl:Nope", {})
    with pytest.raises(ValueError, match="not supported"):
        make_planner("ompl:LBKPIECE1", rng=0)


def test_missing_ompl_is_a_value_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ompl", None)  # "import ompl" now fails
    monkeypatch.delitem(sys.modules, "ptm_drake.planners.ompl_planner")
    monkeypatch.delattr(planners, "ompl_planner")
    with pytest.raises(ValueError, match=r"pip install '\.\[ompl\]'") as info:
        make_planner("ompl:RRTConnect", rng=0)
    assert "\n" not in str(info.value)
    with pytest.raises(ValueError, match="not installed"):
        parse_options("ompl:RRTConnect", {})


class _Always(StateValidityChecker):
    def _is_valid(self, states):
        return np.ones(len(states), dtype=bool)


class _Failing(StateValidityChecker):
    """Raises after a few queries, as a broken collision checker would."""

    def _is_valid(self, states):
        if self.state_checks > 20:
            raise RuntimeError("checker exploded")
        return np.ones(len(states), dtype=bool)


def test_start_outside_the_bounds_is_invalid_start():
    space = RealVectorSpace(np.zeros(2), np.full(2, 10.0))
    problem = Problem(space, _Always(), NoMotion(), np.array([-1.0, 1.0]), np.array([9.0, 9.0]), 0.5)
    dut = make_planner("ompl:RRTConnect", rng=0)
    result = dut.solve(problem, TimeLimit(1.0))
    assert result.status == Status.INVALID_START


@pytest.mark.parametrize("name", ["ompl:RRTConnect", "ompl:PRM"])
def test_checker_exception_is_reported_not_swallowed(name):
    space = RealVectorSpace(np.zeros(2), np.full(2, 10.0))
    problem = Problem(space, _Failing(), NoMotion(), np.array([1.0, 1.0]), np.array([9.0, 9.0]), 0.5)
    dut = make_planner(name, rng=0)
    result = dut.solve(problem, TimeLimit(2.0))
    assert result.status == Status.ERROR
    assert "checker exploded" in result.extra["error"]
    assert result.planning_time_s < 1.0
