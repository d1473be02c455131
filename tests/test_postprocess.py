import numpy as np
import pytest

from ptm_drake.geometry import Box, ObstacleSet, Sphere
from ptm_drake.postprocess import backtrack_marked, cut_corners, densify, refine, simplify_dead_zones
from ptm_drake.problem import path_length
from ptm_drake.space import ObstacleMotionValidator, RealVectorSpace


@pytest.fixture
def wall_world():
    # A wall from y = 0 to y = 6 at x in [4, 6]: paths must pass above y = 6.
    space = RealVectorSpace(np.zeros(2), np.array([10.0, 10.0]))
    obstacles = ObstacleSet(2, boxes=[Box((4.0, 0.0), (6.0, 6.0))], safe_distance=0.2)
    return ObstacleMotionValidator(space, obstacles), obstacles


def _valid(path, obstacles):
    pts = densify(path, 0.01)
    return bool((obstacles.clearance(pts) > 0).all())


def test_densify_spacing_and_endpoints():
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.5]])
    dut = densify(path, 0.3)
    assert np.allclose(dut[0], path[0]) and np.allclose(dut[-1], path[-1])
    assert np.linalg.norm(np.diff(dut, axis=0), axis=1).max() <= 0.3 + 1e-12
    assert path_length(dut) == pytest.approx(path_length(path))


def test_backtracking_jumps_only_from_marked_waypoints(wall_world):
    motion, _ = wall_world
    path = np.array([[1.0, 1.0], [1.0, 2.0], [1.0, 3.0], [1.0, 4.0], [1.0, 5.0]])
    marked = np.array([True, False, False, False, False])
    dut = backtrack_marked(path, marked, motion)
    assert np.array_equal(dut, path[[0, 4]])  # Fig. 8: 1 -> 4 -> 7 becomes 1 -> 7
    none = backtrack_marked(path, np.zeros(5, dtype=bool), motion)
    assert np.array_equal(none, path)


def test_backtracking_never_jumps_through_an_obstacle(wall_world):
    motion, obstacles = wall_world
    path = np.array([[2.0, 3.0], [2.0, 7.0], [8.0, 7.0], [8.0, 3.0]])
    dut = backtrack_marked(path, np.ones(4, dtype=bool), motion)
    assert _valid(dut, obstacles)
    assert len(dut) == 4  # each corner is needed: the wall blocks every shortcut


def test_dead_zone_runs_replaced_when_link_is_valid(wall_world):
    motion, _ = wall_world
    path = np.array([[1.0, 8.0], [2.0, 9.0], [3.0, 9.5], [4.0, 9.0], [9.0, 8.0]])
    dead = np.array([False, True, True, False, False])
    dut = simplify_dead_zones(path, dead, motion)
    assert np.array_equal(dut, path[[0, 3, 4]])


def test_dead_zone_run_kept_when_link_is_blocked(wall_world):
    motion, _ = wall_world
    path = np.array([[2.0, 3.0], [2.0, 7.0], [8.0, 7.0], [8.0, 3.0]])
    dead = np.array([False, True, True, False])
    dut = simplify_dead_zones(path, dead, motion)
    assert np.array_equal(dut, path)


def test_cut_corners_shortens_and_stays_valid(wall_world):
    motion, obstacles = wall_world
    path = np.array([[2.0, 3.0], [2.0, 9.0], [8.0, 9.0], [8.0, 3.0]])
    dut = cut_corners(path, np.ones(4, dtype=bool), motion)
    assert path_length(dut) < path_length(path)
    assert _valid(dut, obstacles)


def test_refine_tightens_around_obstacles(wall_world):
    motion, obstacles = wall_world
    raw = np.array([[2.0, 3.0], [1.0, 8.0], [3.0, 9.5], [5.0, 9.0], [7.5, 9.5], [9.0, 8.0], [8.0, 3.0]])
    dut, lengths = refine(raw, motion, covered=lambda p: np.ones(len(p), dtype=bool))
    assert _valid(dut, obstacles)
    assert lengths == sorted(lengths, reverse=True)  # never lengthens
    # Shortest: around the inflated top corners of the wall, about 2*sqrt(2^2+3.2^2)+2.4+...
    taut = np.linalg.norm([4 - 0.2 - 2, 6 - 3]) + 2 + 0.4 + np.linalg.norm([8 - 6 - 0.2, 6 - 3])
    assert lengths[-1] < path_length(raw)
    assert lengths[-1] <= taut + 0.7


def test_refine_without_sensors_changes_nothing(wall_world):
    motion, _ = wall_world
    raw = np.array([[2.0, 7.0], [3.0, 9.0], [8.0, 7.0]])
    dut, _ = refine(raw, motion, covered=lambda p: np.zeros(len(p), dtype=bool), dead_zone_simplification=False)
    assert np.allclose(dut, raw)


@pytest.mark.parametrize("seed", range(12))
def test_refine_output_is_always_valid_on_random_worlds(seed):
    from ptm_drake.planners import make_planner
    from ptm_drake.problem import Problem, TimeLimit
    from ptm_drake.sensors import SensorField
    from ptm_drake.space import ObstacleValidityChecker

    rng = np.random.default_rng(100 + seed)
    space = RealVectorSpace(np.zeros(2), np.full(2, 20.0))
    spheres = [Sphere(tuple(rng.uniform(3, 17, 2)), float(rng.uniform(0.5, 2.0))) for _ in range(6)]
    boxes = []
    for _ in range(6):
        lo = rng.uniform(2, 16, 2)
        boxes.append(Box(tuple(lo), tuple(lo + rng.uniform(0.3, 4.0, 2))))
    obstacles = ObstacleSet(2, spheres, boxes, safe_distance=float(rng.uniform(0, 0.5)))
    start, goal = np.array([0.5, 0.5]), np.array([19.5, 19.5])
    problem = Problem(space, ObstacleValidityChecker(space, obstacles), ObstacleMotionValidator(space, obstacles),
                      start, goal, 0.1)
    result = make_planner("rrt_connect", rng=rng).solve(problem, TimeLimit(5.0))
    if not result.success:
        pytest.skip("no raw path to refine")
    sensors = SensorField(rng.uniform(0, 20, (5, 2)), rng.uniform(2, 6, 5))
    dut, lengths = refine(result.path, problem.motion, covered=sensors.covered)
    assert np.allclose(dut[0], start) and np.allclose(dut[-1], result.path[-1])
    assert _valid(dut, obstacles)
    assert lengths[-1] <= lengths[0] + 1e-9


class _Expensive(ObstacleMotionValidator):
    """The toy validator declaring itself expensive, counting the segments it is asked."""

    expensive = True


@pytest.mark.parametrize("seed", range(3))
def test_an_expensive_validator_is_asked_farthest_first_with_the_same_result(seed):
    from ptm_drake.planners import make_planner
    from ptm_drake.problem import Problem, TimeLimit
    from ptm_drake.sensors import SensorField
    from ptm_drake.space import ObstacleValidityChecker

    rng = np.random.default_rng(200 + seed)
    space = RealVectorSpace(np.zeros(2), np.full(2, 20.0))
    boxes = []
    for _ in range(8):
        lo = rng.uniform(2, 16, 2)
        boxes.append(Box(tuple(lo), tuple(lo + rng.uniform(0.3, 4.0, 2))))
    obstacles = ObstacleSet(2, [], boxes, safe_distance=0.2)
    problem = Problem(space, ObstacleValidityChecker(space, obstacles), ObstacleMotionValidator(space, obstacles),
                      np.array([0.5, 0.5]), np.array([19.5, 19.5]), 0.1)
    raw = make_planner("rrt_connect", rng=rng).solve(problem, TimeLimit(5.0)).path
    sensors = SensorField(rng.uniform(0, 20, (5, 2)), rng.uniform(2, 6, 5))
    cheap, expensive = ObstacleMotionValidator(space, obstacles), _Expensive(space, obstacles)
    path_cheap, _ = refine(raw, cheap, covered=sensors.covered)
    path_expensive, _ = refine(raw, expensive, covered=sensors.covered, min_gain=0.0)
    np.testing.assert_array_equal(path_cheap, path_expensive)
    assert expensive.motion_checks < cheap.motion_checks


@pytest.mark.parametrize("seed", range(3))
def test_an_expensive_validator_stops_refining_when_a_round_gains_little(seed):
    from ptm_drake.planners import make_planner
    from ptm_drake.postprocess import EXPENSIVE_MIN_GAIN
    from ptm_drake.problem import Problem, TimeLimit
    from ptm_drake.sensors import SensorField
    from ptm_drake.space import ObstacleValidityChecker

    rng = np.random.default_rng(300 + seed)
    space = RealVectorSpace(np.zeros(2), np.full(2, 20.0))
    boxes = []
    for _ in range(8):
        lo = rng.uniform(2, 16, 2)
        boxes.append(Box(tuple(lo), tuple(lo + rng.uniform(0.3, 4.0, 2))))
    obstacles = ObstacleSet(2, [], boxes, safe_distance=0.2)
    problem = Problem(space, ObstacleValidityChecker(space, obstacles), ObstacleMotionValidator(space, obstacles),
                      np.array([0.5, 0.5]), np.array([19.5, 19.5]), 0.1)
    raw = make_planner("rrt_connect", rng=rng).solve(problem, TimeLimit(5.0)).path
    sensors = SensorField(rng.uniform(0, 20, (5, 2)), rng.uniform(2, 6, 5))
    # min_gain also skips the steps of a round that cannot gain that much (a bisection, a corner
    # cut): fewer checks, and every round but the last gained at least EXPENSIVE_MIN_GAIN.
    motion, motion_all = _Expensive(space, obstacles), _Expensive(space, obstacles)
    dut, lengths = refine(raw, motion, covered=sensors.covered)
    _, lengths_all = refine(raw, motion_all, covered=sensors.covered, min_gain=0.0)
    assert _valid(dut, obstacles)
    assert len(lengths) <= len(lengths_all)
    assert motion.motion_checks < motion_all.motion_checks
    gains = -np.diff(lengths) / np.asarray(lengths[:-1])
    assert np.all(gains[:-1] >= EXPENSIVE_MIN_GAIN) and gains[-1] < EXPENSIVE_MIN_GAIN


def _random_world(rng, dim):
    space = RealVectorSpace(np.zeros(dim), np.full(dim, 20.0))
    spheres = [Sphere(tuple(rng.uniform(3, 17, dim)), float(rng.uniform(0.5, 2.0))) for _ in range(5)]
    boxes = []
    for _ in range(6):
        lo = rng.uniform(2, 16, dim)
        boxes.append(Box(tuple(lo), tuple(lo + rng.uniform(0.3, 4.0, dim))))
    return space, ObstacleSet(dim, spheres, boxes, safe_distance=float(rng.uniform(0, 0.5)))


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", range(8))
def test_compiled_rounds_give_the_numpy_routes_paths_with_fewer_checks(monkeypatch, dim, seed):
    from ptm_drake import postprocess
    from ptm_drake.geometry import compiled_kernels_loaded as kernels_loaded
    from ptm_drake.planners import make_planner
    from ptm_drake.problem import Problem, TimeLimit
    from ptm_drake.sensors import SensorField
    from ptm_drake.space import ObstacleValidityChecker

    if not kernels_loaded():
        pytest.skip("the compiled kernels are not built")
    rng = np.random.default_rng(400 + seed)
    space, obstacles = _random_world(rng, dim)
    start, goal = np.full(dim, 0.5), np.full(dim, 19.5)
    problem = Problem(space, ObstacleValidityChecker(space, obstacles), ObstacleMotionValidator(space, obstacles),
                      start, goal, 0.1)
    result = make_planner("rrt", rng=rng).solve(problem, TimeLimit(5.0))
    assert result.success
    sensors = SensorField(rng.uniform(0, 20, (6, dim)), rng.uniform(2, 6, 6))
    flags = [(True, True), (True, False), (False, True)][seed % 3]
    runs = []
    for compiled in (False, True):
        monkeypatch.setattr(postprocess, "COMPILED", compiled)
        motion = ObstacleMotionValidator(space, obstacles)
        assert (postprocess._compiled_loop(motion) is not None) == compiled
        path, lengths = refine(result.path, motion, covered=sensors.covered, backtracking=flags[0],
                               dead_zone_simplification=flags[1], backtrack_step=0.3 + 0.1 * (seed % 2))
        runs.append((path, lengths, motion.motion_checks))
    (numpy_path, numpy_lengths, numpy_checks), (path, lengths, checks) = runs
    np.testing.assert_array_equal(path, numpy_path)
    assert lengths == numpy_lengths
    assert 0 < checks <= numpy_checks
    assert _valid(path, obstacles)


def test_only_an_obstacle_motion_validator_on_compiled_kernels_refines_compiled(wall_world):
    from ptm_drake import postprocess
    from ptm_drake.geometry import compiled_kernels_loaded as kernels_loaded

    motion, obstacles = wall_world
    assert (postprocess._compiled_loop(motion) is not None) == kernels_loaded()
    assert postprocess._compiled_loop(_Expensive(motion.space, obstacles)) is None  # a subclass: numpy route
    assert postprocess._compiled_loop(_ReverseRejecting(motion.space, obstacles)) is None


class _ReverseRejecting(ObstacleMotionValidator):
    """Rejects every segment whose end has the smaller x: a validator the compiled route
    must never stand in for (its answers are not the segment test's)."""

    def _check_motions(self, a, b):
        return super()._check_motions(a, b) & (b[:, 0] >= a[:, 0])


@pytest.mark.parametrize("scenario", ["paper-2d", "paper-3d"])
def test_irpa_returns_the_numpy_routes_path_on_the_paper_maps(monkeypatch, scenario):
    from pathlib import Path

    from ptm_drake import postprocess, sensors
    from ptm_drake.geometry import compiled_kernels_loaded as kernels_loaded
    from ptm_drake.planners import make_planner
    from ptm_drake.problem import TimeLimit
    from ptm_drake.scenario import build_problem, load_scenario

    if not kernels_loaded():
        pytest.skip("the compiled kernels are not built")
    scen = load_scenario(Path(postprocess.__file__).parent / "scenarios" / f"{scenario}.yaml")
    for seed in range(6):
        runs = []
        for compiled in (False, True):
            monkeypatch.setattr(postprocess, "COMPILED", compiled)
            monkeypatch.setattr(sensors, "COMPILED_DEPLOYMENT", compiled)
            result = make_planner("irpa", rng=np.random.default_rng(seed)).solve(build_problem(scen), TimeLimit(10.0))
            assert result.success
            runs.append(result)
        numpy_route, dut = runs
        np.testing.assert_array_equal(dut.path, numpy_route.path)
        np.testing.assert_array_equal(dut.raw_path, numpy_route.raw_path)
        assert dut.extra["refine_lengths"] == numpy_route.extra["refine_lengths"]
        assert dut.iterations == numpy_route.iterations
        assert dut.collision_checks <= numpy_route.collision_checks


def test_path_length_is_the_sum_of_numpys_segment_norms_to_the_bit():
    rng = np.random.default_rng(7)
    for n in range(2, 300, 7):
        for dim in (1, 2, 3, 6):
            path = rng.normal(size=(n, dim)) * rng.uniform(1e-3, 1e3)
            assert path_length(path) == float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    assert path_length(np.zeros((1, 2))) == 0.0


@pytest.mark.parametrize("seed", range(4))
def test_the_numpy_rounds_final_check_skips_accepted_links_with_the_same_path(monkeypatch, seed):
    from ptm_drake import postprocess
    from ptm_drake.planners import make_planner
    from ptm_drake.problem import Problem, TimeLimit
    from ptm_drake.sensors import SensorField
    from ptm_drake.space import ObstacleValidityChecker

    rng = np.random.default_rng(500 + seed)
    space, obstacles = _random_world(rng, 2)
    problem = Problem(space, ObstacleValidityChecker(space, obstacles), ObstacleMotionValidator(space, obstacles),
                      np.full(2, 0.5), np.full(2, 19.5), 0.1)
    result = make_planner("rrt", rng=rng).solve(problem, TimeLimit(5.0))
    assert result.success
    sensors = SensorField(rng.uniform(0, 20, (6, 2)), rng.uniform(2, 6, 6))
    monkeypatch.setattr(postprocess, "COMPILED", False)

    def ask_every_segment(links, path):
        return bool(np.all(links.motion.check_motions(path[:-1], path[1:])))

    runs = []
    for final_check in (ask_every_segment, postprocess._AcceptedLinks.all_valid):
        monkeypatch.setattr(postprocess._AcceptedLinks, "all_valid", final_check)
        motion = ObstacleMotionValidator(space, obstacles)
        path, lengths = refine(result.path, motion, covered=sensors.covered)
        runs.append((path, lengths, motion.motion_checks))
    (every_path, every_lengths, every_checks), (path, lengths, checks) = runs
    np.testing.assert_array_equal(path, every_path)
    assert lengths == every_lengths and len(lengths) > 1
    assert 0 < checks < every_checks


def test_an_expensive_validator_skips_a_bisection_that_cannot_pay():
    # From o the farthest reachable corner is c (just past the wall's top corner) and the next
    # one is hidden behind it; o, c and the next corner are nearly collinear, so no point of the
    # segment after c can shorten the path through c by min_gain of the jump |o c|: the jump
    # ends at c. Without min_gain the bisection finds a farther point on that segment.
    from ptm_drake.postprocess import _backtrack_indices, _densify_with_vertices

    space = RealVectorSpace(np.zeros(2), np.array([30.0, 10.0]))
    obstacles = ObstacleSet(2, boxes=[Box((4.0, 0.0), (6.0, 6.0))], safe_distance=0.2)
    path = np.array([[1.0, 6.5], [6.3, 6.3], [25.0, 5.0]])
    dense, vertex_idx = _densify_with_vertices(path, 0.5)
    marked = np.ones(len(dense), dtype=bool)
    motion = _Expensive(space, obstacles)
    assert motion.check_motion(path[0], path[1]) and not motion.check_motion(path[0], path[2])
    skipped = _backtrack_indices(dense, marked, motion, vertex_idx, min_gain=0.02)
    bisected = _backtrack_indices(dense, marked, motion, vertex_idx, min_gain=0.0)
    assert skipped[1] == vertex_idx[1]
    assert vertex_idx[1] < bisected[1] < vertex_idx[2]
    for keep in (skipped, bisected):
        assert _valid(dense[keep], obstacles)


def test_an_expensive_validator_cuts_only_corners_that_can_pay(wall_world):
    # A nearly straight corner in free space: its best cut shortens its half-edges by far less
    # than min_gain of their length, so with min_gain it is not tried (no motion check); the
    # sharp corner next to it is cut either way.
    _, obstacles = wall_world
    motion = _Expensive(RealVectorSpace(np.zeros(2), np.array([10.0, 10.0])), obstacles)
    path = np.array([[1.0, 8.0], [5.0, 8.05], [9.0, 8.0], [9.0, 9.5]])
    marked = np.ones(len(path), dtype=bool)
    dut = cut_corners(path, marked, motion, min_gain=0.02)
    checks = motion.motion_checks
    assert np.array_equal(dut[:2], path[:2]) and len(dut) == len(path) + 1  # only (9, 8) is cut
    assert checks == 1
    assert len(cut_corners(path, marked, motion)) == len(path) + 2  # both cut without min_gain
    assert _valid(dut, obstacles)
