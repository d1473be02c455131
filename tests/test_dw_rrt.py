"""DW-RRT: the dynamic weighted map and its ahead-of-time edge prediction."""

import time

import numpy as np
import pytest

from conftest import NoMotion, OnlyEndpointsValid
from ptm_drake.planners import DWRRT, DWRRTOptions, make_planner
from ptm_drake.planners.dw_rrt import WeightMap
from ptm_drake.problem import IterationLimit, Problem, TimeLimit
from ptm_drake.scenario import build_problem
from ptm_drake.space import MotionValidator, RealVectorSpace, StateValidityChecker


class _PlainValidity(StateValidityChecker):
    """The same validity without the ClearanceOracle interface."""

    def __init__(self, inner):
        super().__init__()
        self.inner = inner

    def _is_valid(self, states):
        return self.inner.is_valid(states)


class _RecordingMotion(MotionValidator):
    def __init__(self, inner):
        super().__init__()
        self.inner = inner
        self.failed = []

    def _check_motions(self, a, b):
        ok = self.inner.check_motions(a, b)
        self.failed.extend((x.copy(), y.copy()) for x, y, v in zip(a, b, ok) if not v)
        return ok





def _static_map(problem):
    dut = DWRRT(rng=np.random.default_rng(0))
    dut.solve(problem, IterationLimit(1))
    return dut.weight_map


@pytest.mark.parametrize("oracle", [True, False])
def test_weights_are_higher_near_obstacles(paper_2d, oracle):
    problem = build_problem(paper_2d)
    clearance = problem.validity.clearance
    if not oracle:
        problem.validity = _PlainValidity(problem.validity)
    wmap = _static_map(problem)
    c = clearance(wmap.centers())
    w = wmap.static
    assert ((w >= 0) & (w <= 1)).all()
    near, far, inside = (c > 0) & (c < 0.3), c > 2.0, c <= 0
    assert w[near].min() > 0.2 and w[far].max() == 0.0
    assert w[inside].min() >= 0.5
    assert w[near].mean() > w[(c > 0.7) & (c < 2.0)].mean() + 0.2
    # The map is kept for later studies, as an array of the grid's shape.
    assert wmap.shape == (102, 62)


def test_grid_fallback_agrees_with_the_clearance_map(paper_2d):
    exact = _static_map(build_problem(paper_2d)).static
    problem = build_problem(paper_2d)
    problem.validity = _PlainValidity(problem.validity)
    grid = _static_map(problem).static
    assert np.abs(exact - grid).max() <= 0.3
    assert np.abs(exact - grid).mean() < 0.02


def test_weights_rise_after_a_collision_and_decay_back():
    dut = WeightMap([0.0, 0.0], [10.0, 10.0], 0.5, 250_000, decay=0.01, rise=0.5)
    a, b = np.array([2.1, 2.1]), np.array([2.1, 3.9])
    end = dut.cell(b)
    dut.observe_collision(a, b, it=10)
    assert dut.weight_of(end, 10) == pytest.approx(0.5)
    assert dut.weight_of(dut.cell(a), 10) < 0.1  # the valid node's end is hardly blamed
    assert dut.edge_weight(a, b, 10) == pytest.approx(0.5)
    dut.observe_collision(a, b, it=10)
    assert dut.weight_of(end, 10) == pytest.approx(0.75)
    later = [dut.weight_of(end, it) for it in (10, 50, 100, 300, 1000)]
    assert all(x > y for x, y in zip(later, later[1:]))
    assert later[1] == pytest.approx(0.75 * 0.99 ** 40)
    assert later[-1] < 1e-3
    # A failed connection between two valid states blames its middle most.
    dut.observe_collision(np.array([6.1, 6.1]), np.array([6.1, 7.9]), it=0, both_ends_valid=True)
    mid, tip = dut.weight_of(dut.cell([6.1, 7.0]), 0), dut.weight_of(dut.cell([6.1, 7.9]), 0)
    assert mid > 0.4 and tip < mid


def test_planner_raises_the_cells_of_failed_motions(paper_2d):
    problem = build_problem(paper_2d)
    problem.motion = _RecordingMotion(problem.motion)
    dut = DWRRT(rng=np.random.default_rng(0), options=DWRRTOptions(decay=0.0))
    result = dut.solve(problem, TimeLimit(10.0))
    assert result.success
    assert result.extra["observed_collisions"] == len(problem.motion.failed) > 0
    wmap = dut.weight_map
    excess = dut.last_weight_map.ravel() - wmap.static
    assert (excess >= -1e-12).all()
    assert result.extra["raised_cells"] == np.count_nonzero(excess > 1e-3) > 0
    for a, b in problem.motion.failed:
        cells = wmap.segment_cells(a, b)[0]
        assert excess[cells].max() > 0.0
    # Summary numbers only in extra, so the result stays small.
    assert all(np.isscalar(v) for v in result.extra.values())


def test_planner_map_decays_back_to_static(paper_2d):
    dut = DWRRT(rng=np.random.default_rng(1))
    result = dut.solve(build_problem(paper_2d), TimeLimit(10.0))
    wmap = dut.weight_map
    assert result.extra["raised_cells"] > 0
    assert np.allclose(dut.last_weight_map, wmap.weights(result.iterations))
    assert np.abs(wmap.weights(result.iterations + 2000).ravel() - wmap.static).max() < 1e-6


def test_prerejection_saves_collision_checks(paper_2d):
    totals = {}
    for threshold in (DWRRTOptions().prereject_threshold, 1.0):
        checks = collisions = prerejected = 0
        for seed in range(5):
            problem = build_problem(paper_2d)
            result = make_planner("dw_rrt", rng=np.random.default_rng(seed),
                                  prereject_threshold=threshold).solve(problem, TimeLimit(10.0))
            assert result.success
            checks += problem.motion.motion_checks
            collisions += result.extra["observed_collisions"]
            prerejected += result.extra["prerejected_edges"]
        totals[threshold] = checks, collisions, prerejected
    (checks, collisions, prerejected), (checks_1, collisions_1, prerejected_1) = totals.values()
    assert prerejected > 0 and prerejected_1 == 0
    assert checks < 0.95 * checks_1
    assert collisions < 0.8 * collisions_1


def test_forced_check_after_k_prerejections_in_a_row():
    space = RealVectorSpace(np.zeros(2), np.full(2, 10.0))
    start, goal = np.array([1.0, 1.0]), np.array([9.0, 9.0])
    problem = Problem(space, OnlyEndpointsValid(start, goal), NoMotion(), start, goal, 0.5)
    # Cells of 0.25: every step of 0.5 leaves the start's cell for cells of weight 1.
    dut = DWRRT(rng=np.random.default_rng(0), options=DWRRTOptions(max_prerejections=4, resolution=0.25))
    result = dut.solve(problem, IterationLimit(50))
    assert np.all(dut.last_weight_map == 1.0)
    assert result.extra["forced_checks"] == 10 and result.extra["prerejected_edges"] == 40
    assert problem.motion.motion_checks == 10
    assert result.extra["sample_refusals"] > 0  # every sample refused, yet no hang


def test_map_is_coarsened_to_the_cell_cap_and_respects_the_budget():
    dut = WeightMap([0.0] * 3, [100.0] * 3, 0.1, 250_000, decay=0.01, rise=0.5)
    assert dut.size <= 250_000 and dut.resolution > 0.1
    assert np.allclose(np.array(dut.shape) * dut.cell_size, 100.0)
    space = RealVectorSpace(np.zeros(3), np.full(3, 100.0))

    class _Slow(StateValidityChecker):
        def _is_valid(self, states):
            time.sleep(0.02)
            return np.ones(len(states), dtype=bool)

    problem = Problem(space, _Slow(), NoMotion(), np.full(3, 1.0), np.full(3, 99.0), 0.5)
    t0 = time.perf_counter()
    result = make_planner("dw_rrt", rng=np.random.default_rng(0)).solve(problem, TimeLimit(0.1))
    assert time.perf_counter() - t0 < 0.25
    assert not result.success and result.iterations == 0


def test_same_seed_same_map(paper_2d):
    runs = []
    for _ in range(2):
        dut = DWRRT(rng=np.random.default_rng(5))
        result = dut.solve(build_problem(paper_2d), IterationLimit(600))
        runs.append((result, dut.last_weight_map))
    (a, wa), (b, wb) = runs
    assert np.array_equal(a.tree_nodes, b.tree_nodes) and np.array_equal(a.path, b.path)
    assert np.array_equal(wa, wb)
    drop = {"map_build_s"}
    assert {k: v for k, v in a.extra.items() if k not in drop} == {k: v for k, v in b.extra.items() if k not in drop}
    other = DWRRT(rng=np.random.default_rng(6)).solve(build_problem(paper_2d), IterationLimit(600))
    assert not np.array_equal(other.tree_nodes, a.tree_nodes)
