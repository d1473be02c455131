"""Behaviour particular to single planners (the shared suite covers the rest)."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from ptm_drake.planners import ExtendedRRT, IRPA, IRPAOptions, RRTStar, make_planner, parse_options
from ptm_drake.planners.irpa import auto_sensor_deployment
from ptm_drake.problem import ExactSolution, IterationLimit, Problem, TimeLimit, path_length
from ptm_drake.scenario import build_problem, load_scenario
from ptm_drake.sensors import grid_resolution, grid_shape
from ptm_drake.space import DiscreteMotionValidator, RealVectorSpace, StateValidityChecker, TimeIndexedValidityChecker
from ptm_drake.validation import segments_valid

SUITE = Path(__file__).resolve().parents[1] / "ptm_drake" / "bench" / "suite"


def test_extended_rrt_keeps_its_waypoint_cache_across_replans(paper_2d):
    first, second = [], []
    for seed in range(8):
        dut = ExtendedRRT(rng=np.random.default_rng(seed))
        r1 = dut.solve(build_problem(paper_2d), TimeLimit(10.0))
        assert r1.success
        assert len(dut.waypoint_cache) == min(len(r1.path), dut.options.cache_size)
        r2 = dut.solve(build_problem(paper_2d), TimeLimit(10.0))
        assert r2.success
        first.append(r1.iterations)
        second.append(r2.iterations)
    # Sampling the cached waypoints makes the replan cheaper.
    assert np.mean(second) < 0.85 * np.mean(first)


def test_extended_rrt_cache_is_bounded(paper_2d):
    options = dataclasses.replace(ExtendedRRT.default_options(), cache_size=5)
    dut = ExtendedRRT(rng=np.random.default_rng(0), options=options)
    for _ in range(3):
        dut.solve(build_problem(paper_2d), TimeLimit(10.0))
    assert len(dut.waypoint_cache) == 5


def test_rrt_star_refines_after_the_first_solution(paper_2d):
    quick = make_planner("rrt_star", rng=np.random.default_rng(4))
    r_first = quick.solve(build_problem(paper_2d), TimeLimit(10.0) | ExactSolution())
    refined = make_planner("rrt_star", rng=np.random.default_rng(4))
    r_refined = refined.solve(build_problem(paper_2d), TimeLimit(10.0))
    assert r_first.success and r_refined.success
    assert r_refined.iterations == r_first.iterations + refined.options.refine_iterations
    assert r_refined.path_length <= r_first.path_length + 1e-9


def _irpa(options=None, seed=0, scenario="paper-2d"):
    problem = build_problem(load_scenario(scenario))
    return IRPA(rng=np.random.default_rng(seed), options=options).solve(problem, TimeLimit(10.0)), problem


def test_irpa_deploys_sensors_itself_when_the_problem_has_none():
    problem = build_problem(load_scenario("paper-2d"))
    problem.sensors = None
    options = dataclasses.replace(IRPAOptions(), auto_sensor_count=7)
    result = IRPA(rng=np.random.default_rng(0), options=options).solve(problem, TimeLimit(10.0))
    assert result.success and result.extra["sensors"] == 7


def test_irpa_deploys_no_sensors_for_a_free_straight_line():
    problem = build_problem(load_scenario("paper-2d"))
    problem.sensors = None
    problem.goal = problem.start + np.array([2.0, 0.0])  # a free straight segment
    assert problem.validity.is_valid(problem.goal)[0] and problem.motion.check_motion(problem.start, problem.goal)
    result = IRPA(rng=np.random.default_rng(0), options=IRPAOptions(auto_sensor_count=7)).solve(problem, TimeLimit(10.0))
    assert result.success and len(result.path) == 2 and result.extra["sensors"] == 0
    # start, goal, the segment and the solution's check: not the deployment's grid of checks
    assert result.collision_checks == 4


class _HeadingBlindChecker(StateValidityChecker):
    """Valid where (x, y) is outside a disc, whatever the other coordinates; keeps what it saw."""

    def __init__(self):
        super().__init__()
        self.seen = []

    def _is_valid(self, states):
        self.seen.append(states.copy())
        return np.hypot(states[:, 0] - 25.0, states[:, 1] - 15.0) > 4.0


def _heading_problem(dim=3, workspace_axes=(0, 1)):
    space = RealVectorSpace([0.0, 0.0] + [-3.0] * (dim - 2), [50.0, 30.0] + [3.0] * (dim - 2))
    validity = _HeadingBlindChecker()
    start = np.array([5.0, 5.0] + [0.7] * (dim - 2))
    return Problem(space, validity, DiscreteMotionValidator(validity, resolution=0.1), start,
                   np.array([45.0, 25.0] + [0.0] * (dim - 2)), 0.5, workspace_axes=workspace_axes)


def test_irpa_deploys_its_sensors_over_the_workspace_axes_the_other_coordinates_at_the_start():
    problem = _heading_problem()

    field = auto_sensor_deployment(problem, IRPAOptions())

    assert field.axes == (0, 1) and field.positions.shape == (12, 2)
    asked = np.vstack(problem.validity.seen)
    np.testing.assert_array_equal(asked[:, 2], 0.7)  # the start's heading
    # One check per cell of the (x, y) grid, not of an (x, y, theta) grid.
    radius = IRPAOptions().resolve(problem.space).auto_sensor_radius
    h = grid_resolution(problem.space.lower[:2], problem.space.upper[:2], radius=radius)
    assert len(asked) == problem.validity.state_checks == int(np.prod(grid_shape([0, 0], [50, 30], h)))
    seen_from = field.positions[0]
    assert field.covered(np.array([[*seen_from, 2.0], [*seen_from, -2.0]])).all()  # whatever the heading
    in_space = _heading_problem(workspace_axes=None)
    whole = auto_sensor_deployment(in_space, IRPAOptions())
    assert whole.axes is None and whole.positions.shape == (12, 3)
    h3 = grid_resolution(in_space.space.lower, in_space.space.upper, radius=radius, cells_per_radius=4)
    assert in_space.validity.state_checks == int(np.prod(grid_shape(in_space.space.lower, in_space.space.upper, h3)))
    assert in_space.validity.state_checks > 3 * problem.validity.state_checks


def test_irpa_deploys_sensors_on_a_joint_space_only_with_workspace_axes():
    with_workspace = _heading_problem(dim=5)
    joint_space = _heading_problem(dim=5, workspace_axes=None)
    planner = IRPA(rng=np.random.default_rng(0))

    field = planner._sensors(with_workspace)

    assert field.axes == (0, 1) and len(field) == 12
    assert planner._sensors(joint_space) is None and joint_space.validity.state_checks == 0
    result = IRPA(rng=np.random.default_rng(0)).solve(with_workspace, TimeLimit(10.0))
    assert result.success and result.extra["sensors"] == 12


@pytest.mark.parametrize("axes", [(0, 0), (3,), (), (0, 1, 2, 0), (True,), (-1,), (0.0,), 0, "01"])
def test_a_problem_refuses_workspace_axes_that_are_not_distinct_coordinates(axes):
    with pytest.raises(ValueError, match="workspace_axes must be 1 to 3 distinct state coordinates in 0..2"):
        _heading_problem(workspace_axes=axes)


def test_irpa_without_sensors_returns_the_tree_path():
    result, _ = _irpa(IRPAOptions(use_sensors=False))
    assert result.success
    assert np.array_equal(result.path, result.raw_path)
    assert "refine_lengths" not in result.extra


def test_irpa_sensor_strategies_shorten_the_tree_path():
    result, _ = _irpa()
    lengths = result.extra["refine_lengths"]
    dead_zone_lengths = result.extra["dead_zone_backtracking_lengths"]
    assert lengths[0] == pytest.approx(path_length(result.raw_path))
    # Dead-zone backtracking starts from the sensor strategies' path and ends with the result.
    assert dead_zone_lengths[0] == lengths[-1]
    assert result.path_length == pytest.approx(dead_zone_lengths[-1])
    assert result.path_length < 0.95 * path_length(result.raw_path)
    # Both iterations stop on the paper's 0.01 threshold (or the round cap).
    for rounds in (lengths, dead_zone_lengths):
        assert abs(rounds[-1] - rounds[-2]) < 0.01 or len(rounds) == IRPAOptions().max_refine_rounds + 1


def test_irpa_dead_zone_backtracking_shortens_where_no_sensor_sees_the_path():
    # bugtrap-u-wall: 12 sensors leave stretches of the path round the wall unseen; their
    # detours stay without it (seeds 0-5: 1.056x -> 1.013x the shortest path, medians of 10).
    scene = str(Path(__file__).resolve().parents[1] / "ptm_drake" / "bench" / "suite" / "bugtrap-u-wall.yaml")
    shorter = 0
    for seed in range(6):
        with_it, problem = _irpa(seed=seed, scenario=scene)
        without = _irpa(IRPAOptions(dead_zone_backtracking=False), seed=seed, scenario=scene)[0]
        assert "dead_zone_backtracking_lengths" not in without.extra
        assert np.array_equal(without.raw_path, with_it.raw_path)  # the same search
        assert with_it.path_length <= without.path_length + 1e-9
        assert segments_valid(with_it.path, problem.motion).all()
        shorter += with_it.path_length < 0.99 * without.path_length
    assert shorter >= 3


def test_irpa_components_are_measurably_switched():
    on, _ = _irpa()
    assert on.extra["gated_rejections"] > 0
    assert on.extra["certified_motions"] > 0
    # At the old baselines' fixed step of 0.5 the tree grows far more without them (at
    # the range every planner now gets, 0.2 x the extent, it does not: docs/benchmarking.md).
    off, _ = _irpa(IRPAOptions(gating=False, adaptive_step=False, barrier_marks=False, step=0.5))
    assert off.extra["gated_rejections"] == 0
    assert off.extra["barrier_rejections"] == 0
    assert off.expanded_nodes > 2 * on.expanded_nodes


def test_irpa_adaptive_step_stays_within_its_limits():
    result, _ = _irpa()
    nodes, parents = result.tree_nodes, result.tree_parents
    child = np.nonzero(parents >= 0)[0]
    steps = np.linalg.norm(nodes[child] - nodes[parents[child]], axis=1)
    o = IRPAOptions().resolve(build_problem(load_scenario("paper-2d")).space)
    assert steps.max() <= o.step_max + 1e-9
    assert steps.max() > 4 * o.step_min  # it does take long steps in open space


def test_irpa_rejects_an_unknown_potential_or_escape_at_construction():
    with pytest.raises(ValueError, match="IRPAOptions.potential"):
        IRPAOptions(potential="magic")
    with pytest.raises(ValueError, match="IRPAOptions.escape"):
        IRPAOptions(escape="jump")
    with pytest.raises(ValueError, match="IRPAOptions.stall_iterations"):
        IRPAOptions(stall_iterations=0)


def test_irpa_escapes_a_nested_bug_trap_its_gated_tree_stays_in():
    from ptm_drake.validation import check_path

    scenario = load_scenario(str(SUITE / "bugtrap-nested.yaml"))
    for seed in range(2):
        stuck = IRPA(rng=np.random.default_rng(seed), options=IRPAOptions(escape="off")).solve(
            build_problem(scenario), IterationLimit(6000))
        assert not stuck.success
        problem = build_problem(scenario)
        free = IRPA(rng=np.random.default_rng(seed)).solve(problem, IterationLimit(6000))
        assert free.success and 0 < free.extra["escape_iteration"] < free.iterations
        assert free.tree_nodes[free.tree_parents == -1].shape[0] == 2  # a start and a goal root
        assert check_path(free.path, problem.validity, problem.motion).valid


def test_irpa_escape_rounds_run_compiled_on_the_obstacle_set_and_in_python_elsewhere(monkeypatch):
    # The 15 x 15 maze: the escape's RRT-Connect rounds in compiled code solve it; the same
    # rounds in the Python loop (any other checker, here forced) on the nested bug trap.
    from ptm_drake.planners import compiled
    from ptm_drake.validation import check_path

    problem = build_problem(load_scenario(str(SUITE / "maze-15x15.yaml")))
    run = IRPA(rng=np.random.default_rng(0)).solve(problem, IterationLimit(400000))
    assert run.success and run.extra["escape_loop"] == "compiled"
    assert check_path(run.path, problem.validity, problem.motion).valid
    again = IRPA(rng=np.random.default_rng(0)).solve(build_problem(load_scenario(str(SUITE / "maze-15x15.yaml"))),
                                                      IterationLimit(400000))
    assert np.array_equal(run.path, again.path) and run.iterations == again.iterations
    monkeypatch.setattr(compiled, "ENABLED", False)
    problem = build_problem(load_scenario(str(SUITE / "bugtrap-nested.yaml")))
    run = IRPA(rng=np.random.default_rng(0)).solve(problem, IterationLimit(6000))
    assert run.success and run.extra["escape_loop"] == "python"


def test_irpa_escape_waits_for_a_stall():
    # On an easy map the gated tree keeps approaching the goal: the escape does not start,
    # and the run is the paper's single gated tree, seed for seed.
    for seed in range(3):
        runs = [IRPA(rng=np.random.default_rng(seed), options=IRPAOptions(escape=escape)).solve(
            build_problem(load_scenario("paper-2d")), IterationLimit(6000)) for escape in ("connect", "off")]
        assert "escape_iteration" not in runs[0].extra
        assert np.array_equal(runs[0].path, runs[1].path) and runs[0].iterations == runs[1].iterations


def test_planner_options_parse_with_clear_errors():
    assert parse_options("irpa", {"gating": "false", "step_max": "4"}).step_max == 4.0
    with pytest.raises(ValueError, match="no option 'bogus'"):
        parse_options("irpa", {"bogus": "1"})
    with pytest.raises(ValueError, match="expected float"):
        parse_options("rrt", {"step": "big"})
    with pytest.raises(ValueError, match="unknown planner"):
        make_planner("astar", rng=np.random.default_rng(0))


def test_planners_need_a_generator():
    with pytest.raises(TypeError):
        RRTStar(rng=0)


def test_time_indexed_validity_sees_moving_obstacles():
    scenario = load_scenario("paper-3d")
    dut = TimeIndexedValidityChecker(scenario.environment())
    mover = scenario.dynamic_obstacles[0]
    env = scenario.environment()
    c0 = mover.center_at(0.0, env.lower, env.upper)
    c5 = mover.center_at(5.0, env.lower, env.upper)
    assert not np.allclose(c0, c5)
    states = np.stack([c0, c0, c5, c5])
    valid = dut.is_valid_at(states, [0.0, 5.0, 0.0, 5.0])
    assert not valid[0] and not valid[3]
    checker, motion = dut.at_time(5.0)
    assert not checker.is_valid(c5)[0]
    assert not motion.check_motion(c5 - 0.01, c5 + 0.01)


def test_irpa_short_steps_near_obstacles_do_not_stall():
    """Regression: with step_min (0.2) below barrier_radius (0.25) every move of a node
    near obstacles (where the adaptive step is step_min) fell into its parent's barrier
    mark and IRPA ran to its time limit. The map is the paper-3d closed loop's footprint
    map at t = 15 s (seed 9), where 5 of 8 replans timed out."""
    from pathlib import Path

    from ptm_drake.occupancy import make_grid_problem
    from ptm_drake.sensors import OccupancyGrid, SensorField

    data = np.load(Path(__file__).parent / "data" / "paper3d_footprint_t15.npz")
    occ = data["occupancy"]
    grid = OccupancyGrid(data["lower"], float(data["resolution"]), occ.shape, np.ones(occ.shape, dtype=bool))
    r = 0.447
    lower = grid.lower + r
    upper = grid.lower + np.asarray(occ.shape) * grid.resolution - r
    problem = make_grid_problem(occ, grid, start=data["start"], goal=data["goal"], inflation=0.797,
                                goal_tolerance=0.2, bounds=np.column_stack([lower, upper]),
                                sensors=SensorField(data["sensor_positions"], data["sensor_radii"]))
    for k in range(4):
        planner = make_planner("irpa", rng=np.random.default_rng([9, k]), step=0.2, step_min=0.2,
                               backtrack_step=0.2)
        result = planner.solve(problem, IterationLimit(5000))
        assert result.success, (k, result.status, result.extra)


def test_irpa_options_resolve_follows_a_stated_length_unit():
    # A robot space states its unit (metres and radians): two spaces of the same extent, one
    # with the extent's unit and one with unit 1, must not share a cached resolve.
    from ptm_drake.space import RealVectorSpace

    by_extent, stated = RealVectorSpace([0, 0], [5.1, 3.1]), RealVectorSpace([0, 0], [5.1, 3.1], unit=1.0)
    options = IRPAOptions()
    for _ in range(2):
        assert options.resolve(by_extent).step_min == pytest.approx(0.5 * by_extent.length_unit)
        assert options.resolve(stated).step_min == 0.5


def test_irpa_options_resolve_follows_each_space_extent():
    # resolve is cached by the space's extent: two spaces, the paper map and it in
    # millimetres, in turns, each get their own lengths; explicit values stay as given.
    from ptm_drake.space import RealVectorSpace

    metres, millimetres = RealVectorSpace([0, 0], [51, 31]), RealVectorSpace([0, 0], [51000, 31000])
    options = IRPAOptions(backtrack_step=0.3)
    for _ in range(2):
        in_metres, in_millimetres = options.resolve(metres), options.resolve(millimetres)
        assert in_metres.step_min == 0.5 and in_millimetres.step_min == pytest.approx(500.0)
        assert in_metres.step_max == pytest.approx(0.2 * metres.extent)
        assert in_millimetres.step_max == pytest.approx(0.2 * millimetres.extent)
        assert in_metres.backtrack_step == in_millimetres.backtrack_step == 0.3
        assert in_metres.auto_sensor_resolution is None
