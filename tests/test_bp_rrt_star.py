"""Behaviour particular to BP-RRT* (the shared suite covers the rest)."""

import dataclasses

import numpy as np
import pytest

from conftest import dense_path_valid
from ptm_drake.geometry import Box, ObstacleSet
from ptm_drake.planners import BPRRTStar, BPRRTStarOptions, make_planner
from ptm_drake.planners.bp_rrt_star import EnvelopedMotion, SphereEnvelopes, SplitSampler, StageSizeNetwork
from ptm_drake.problem import ExactSolution, IterationLimit, Problem, TimeLimit
from ptm_drake.scenario import build_problem, load_scenario
from ptm_drake.space import DiscreteMotionValidator, StateValidityChecker


def _random_segments(rng, lower, upper, n, max_len):
    a = rng.uniform(lower, upper, size=(n, len(lower)))
    d = rng.normal(size=a.shape)
    d *= (rng.uniform(0, max_len, n) / np.linalg.norm(d, axis=1))[:, None]
    return a, a + d


@pytest.mark.parametrize("scenario", ["paper-2d", "paper-3d"])
def test_envelopes_never_certify_an_invalid_segment(scenario):
    problem = build_problem(load_scenario(scenario))
    obstacles = problem.validity.obstacles
    dut = SphereEnvelopes(obstacles, problem.space.lower, problem.space.upper)
    rng = np.random.default_rng(0)
    a, b = _random_segments(rng, problem.space.lower - 0.5, problem.space.upper + 0.5, 20000, 3.0)
    certified = dut.certify(a, b)
    exact = problem.motion.check_motions(a, b)
    assert not (certified & ~exact).any()
    # It must also be useful: most valid short segments need no exact check.
    assert certified.sum() >= 0.5 * exact.sum()


def test_box_envelopes_contain_the_inflated_box():
    box = Box((2.0, 3.0), (12.0, 3.5))  # a thin wall: many spheres, not one huge one
    obstacles = ObstacleSet(2, boxes=[box], safe_distance=0.3)
    dut = SphereEnvelopes(obstacles, (0, 0), (20, 20), max_per_box=8)
    assert dut.count <= 8 and dut.radii.max() < 1.5
    rng = np.random.default_rng(1)
    pts = rng.uniform((1.0, 2.0), (13.0, 4.5), size=(20000, 2))
    inflated = obstacles.clearance(pts) <= 0.0
    d = np.linalg.norm(pts[:, None] - dut.centers[None], axis=2)
    covered = (d <= dut.radii[None]).any(axis=1)
    assert inflated.any() and covered[inflated].all()


def test_envelopes_save_exact_checks_without_changing_the_search(paper_2d):
    runs = {}
    for envelopes in (True, False):
        options = dataclasses.replace(BPRRTStarOptions(), envelopes=envelopes)
        dut = BPRRTStar(rng=np.random.default_rng(5), options=options)
        runs[envelopes] = dut.solve(build_problem(paper_2d), TimeLimit(10.0))
    on, off = runs[True], runs[False]
    assert on.success and off.success
    # Envelopes only ever skip checks whose answer is "valid", so the tree is identical.
    assert np.array_equal(on.tree_nodes, off.tree_nodes) and np.array_equal(on.path, off.path)
    assert on.extra["envelope_certified"] > 0 and off.extra["envelope_certified"] == 0
    assert on.collision_checks < 0.5 * off.collision_checks


class _OpaqueValidity(StateValidityChecker):
    """Same obstacles, but hidden: not an ObstacleValidityChecker."""

    def __init__(self, inner):
        super().__init__()
        self.inner = inner

    def _is_valid(self, states):
        return self.inner.is_valid(states)


def test_without_obstacle_information_the_motion_validator_decides(paper_2d):
    base = build_problem(paper_2d)
    validity = _OpaqueValidity(base.validity)
    motion = DiscreteMotionValidator(validity, 0.05)
    problem = Problem(base.space, validity, motion, base.start, base.goal, base.goal_tolerance)
    assert EnvelopedMotion.for_problem(problem).envelopes is None
    result = make_planner("bp_rrt_star", rng=np.random.default_rng(0)).solve(problem, TimeLimit(10.0))
    assert result.success and result.extra["envelopes"] == 0 and result.extra["envelope_certified"] == 0
    assert dense_path_valid(result.path, paper_2d)


def test_region_probabilities_follow_valid_expansions():
    dut = SplitSampler((0, 0), (10, 10), (1, 1), (9, 9), regions_per_axis=2, weight_floor=1.0)
    p0 = dut.probabilities.copy()
    assert np.allclose(p0, 0.25)
    for _ in range(40):
        dut.record(0, True)
        dut.record(3, False)
        dut.record(1, True)
        dut.record(1, False)
    dut.update()
    p = dut.probabilities
    assert p.sum() == pytest.approx(1.0)
    assert p[0] > p[1] > p[3] and p[0] > p0[0] and p[3] < p0[3]
    # The uniform floor keeps every region reachable.
    assert p.min() >= dut.uniform_floor / dut.count - 1e-12
    # Samples land in the chosen region.
    x, i = dut.sample(np.array([0.5, 0.5]), 0.0)
    assert i == 0 and np.all((x >= 0) & (x <= 5))


def test_distance_weight_favours_the_start_goal_corridor():
    dut = SplitSampler((0, 0), (10, 10), (0.5, 0.5), (9.5, 9.5), regions_per_axis=4, uniform_floor=0.0)
    # Grid index (i, j) -> i * 4 + j; the diagonal cells lie on the start-goal line.
    assert dut.probabilities[0] > dut.probabilities[3]
    assert dut.probabilities[5] > dut.probabilities[12]


def test_stage_network_is_deterministic_and_learns():
    a = StageSizeNetwork(np.random.default_rng(3), 5)
    b = StageSizeNetwork(np.random.default_rng(3), 5)
    x = np.array([0.3, 0.8, 0.5, 0.9, 0.0])
    assert a.predict(x) == b.predict(x)
    for _ in range(40):
        a.observe(x, 0.9)
    assert abs(a.predict(x) - 0.9) < 0.05
    assert abs(a.predict(x) - 0.9) < abs(b.predict(x) - 0.9)


def test_stage_sizes_are_deterministic_and_within_bounds(paper_2d):
    options = dataclasses.replace(BPRRTStarOptions(), stage_min=5, stage_max=9)
    runs = [BPRRTStar(rng=np.random.default_rng(11), options=options).solve(build_problem(paper_2d),
                                                                             IterationLimit(600))
            for _ in range(2)]
    a, b = runs
    sizes = a.extra["stage_sizes"]
    assert sizes == b.extra["stage_sizes"] and a.extra["stages"] == b.extra["stages"]
    assert 0 < len(sizes) <= BPRRTStar.MAX_REPORTED_STAGES
    assert all(isinstance(n, int) and 5 <= n <= 9 for n in sizes)
    # Stages partition the iterations: the last one may be cut short.
    assert a.extra["stages"] >= 600 / 9
    assert np.array_equal(a.path, b.path) and a.collision_checks == b.collision_checks
    other = BPRRTStar(rng=np.random.default_rng(12), options=options).solve(build_problem(paper_2d),
                                                                            IterationLimit(600))
    assert not np.array_equal(other.tree_nodes, a.tree_nodes)


def test_refinement_does_not_worsen_the_first_solution(paper_2d):
    for seed in (0, 4):
        first = make_planner("bp_rrt_star", rng=np.random.default_rng(seed)).solve(
            build_problem(paper_2d), TimeLimit(10.0) | ExactSolution())
        refined_dut = make_planner("bp_rrt_star", rng=np.random.default_rng(seed))
        refined = refined_dut.solve(build_problem(paper_2d), TimeLimit(10.0))
        assert first.success and refined.success
        assert refined.iterations == first.iterations + refined_dut.options.refine_iterations
        assert refined.path_length <= first.path_length + 1e-9


def test_bad_options_are_rejected():
    with pytest.raises(ValueError):
        BPRRTStarOptions(stage_min=10, stage_max=5)
    with pytest.raises(ValueError):
        BPRRTStarOptions(uniform_floor=1.5)
