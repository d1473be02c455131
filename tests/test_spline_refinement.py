import numpy as np
import pytest

from conftest import dense_path_valid
from ptm_drake.geometry import ObstacleSet
from ptm_drake.planners import make_planner
from ptm_drake.postprocess import densify
from ptm_drake.problem import TimeLimit
from ptm_drake.scenario import build_problem, load_scenario
from ptm_drake.systems.spline_refinement import refine_path_with_spline


def _max_turn(points):
    d = np.diff(points, axis=0)
    d = d[np.linalg.norm(d, axis=1) > 1e-9]
    u = d / np.linalg.norm(d, axis=1, keepdims=True)
    return float(np.max(np.arccos(np.clip((u[1:] * u[:-1]).sum(axis=1), -1, 1))))


@pytest.mark.parametrize("seed", [0, 3])
def test_irpa_path_becomes_a_valid_smooth_spline(seed):
    scenario = load_scenario("paper-2d")
    problem = build_problem(scenario)
    path = make_planner("irpa", rng=np.random.default_rng(seed)).solve(problem, TimeLimit(10.0)).path
    dut = refine_path_with_spline(path, problem.validity.obstacles, lower=scenario.lower, upper=scenario.upper)
    assert dut.valid
    assert np.allclose(dut.samples[0], path[0]) and np.allclose(dut.samples[-1], path[-1])
    assert dense_path_valid(densify(dut.samples, 0.05), scenario)
    poly_len = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
    assert dut.length <= 1.05 * poly_len
    # Corners are gone: the sharpest turn between fine samples is far below the polyline's.
    assert _max_turn(densify(dut.samples, 0.05)) < 0.5 * _max_turn(path)


def test_free_space_gives_a_straight_spline():
    path = np.array([[0.0, 0.0], [3.0, 4.0], [6.0, 0.0], [10.0, 0.0]])
    dut = refine_path_with_spline(path, ObstacleSet(2), lower=np.zeros(2) - 5, upper=np.full(2, 15.0))
    assert dut.valid
    assert dut.length == pytest.approx(10.0, rel=1e-3)


def test_bad_path_is_rejected():
    with pytest.raises(ValueError):
        refine_path_with_spline(np.zeros((1, 2)), ObstacleSet(2), lower=np.zeros(2), upper=np.ones(2))


# --------------------------------------------------------------------------- refine_base_trajectory

from pydrake.math import BsplineBasis, KnotVectorType  # noqa: E402

from conftest import NoMotion, independent_clearance  # noqa: E402
from ptm_drake.space import ObstacleMotionValidator, RealVectorSpace  # noqa: E402
from ptm_drake.trajectory import DdrLimits  # noqa: E402
from ptm_drake.systems.spline_refinement import (  # noqa: E402
    bspline_basis_matrix,
    obstacle_set_surface_query,
    refine_base_trajectory,
)

LIMITS = DdrLimits()


@pytest.fixture(scope="module")
def paper():
    scenario = load_scenario("paper-2d")
    problem = build_problem(scenario)
    obstacles = problem.validity.obstacles
    paths = {
        "post": make_planner("irpa", rng=np.random.default_rng(0)).solve(problem, TimeLimit(10.0)).path,
        "raw": make_planner("irpa", rng=np.random.default_rng(1), backtracking=False,
                            dead_zone_simplification=False).solve(problem, TimeLimit(10.0)).path,
    }
    return scenario, obstacles, paths


def _refine(paper, which, **kw):
    scenario, obstacles, paths = paper
    kw.setdefault("motion_validator", ObstacleMotionValidator(RealVectorSpace(scenario.lower, scenario.upper),
                                                              obstacles))
    kw.setdefault("surface_query", obstacle_set_surface_query(obstacles))
    kw.setdefault("lower", scenario.lower)
    kw.setdefault("upper", scenario.upper)
    return refine_base_trajectory(paths[which], safe_distance=scenario.safe_distance, limits=LIMITS, **kw)


def _independent_check(traj, scenario, spacing=0.01):
    pts = traj.points_after(0.0, spacing)
    return dense_path_valid(pts, scenario), float((independent_clearance(pts, scenario)).min())


@pytest.mark.parametrize("which", ["post", "raw"])
def test_irpa_path_becomes_a_valid_timed_trajectory(paper, which):
    scenario, _, paths = paper
    path = paths[which]
    out = _refine(paper, which)
    assert out.status == "refined", out.message
    valid, clearance = _independent_check(out.trajectory, scenario)
    assert valid and clearance >= 0.0  # distance >= d_safe along the whole followed curve
    assert out.min_clearance >= scenario.safe_distance
    assert out.min_clearance - scenario.safe_distance == pytest.approx(clearance, abs=0.02)
    x, y, _, v, _ = out.trajectory.at(np.array([0.0, out.trajectory.duration]))
    assert np.allclose([x[0], y[0]], path[0], atol=1e-12) and np.allclose([x[1], y[1]], path[-1], atol=1e-12)
    assert np.allclose(out.samples[0], path[0]) and np.allclose(out.samples[-1], path[-1])
    assert v[1] == 0.0 and out.trajectory.within_limits()
    assert out.polyline_length == pytest.approx(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    assert out.length == pytest.approx(out.trajectory.length)
    if which == "raw":  # the raw tree path zigzags: the refinement shortens it markedly
        assert out.length < 0.95 * out.polyline_length
    else:
        assert out.length < 1.02 * out.polyline_length


def test_the_spline_obeys_the_velocity_and_acceleration_bounds_over_its_duration(paper):
    out = _refine(paper, "raw")
    k = len(out.control_points)
    basis = BsplineBasis(4, k, KnotVectorType.kClampedUniform, 0.0, out.spline_duration)
    t = np.linspace(0.0, out.spline_duration, 20001)
    p = np.array([[basis.EvaluateBasisFunctionI(i, ti) for i in range(k)] for ti in t[::10]]) @ out.control_points
    dt = t[10] - t[0]
    vel = np.diff(p, axis=0) / dt
    acc = np.diff(vel, axis=0) / dt
    assert np.linalg.norm(vel, axis=1).max() <= LIMITS.v_max * (1 + 1e-3)
    assert np.linalg.norm(acc, axis=1).max() <= min(LIMITS.a_max, LIMITS.a_lat_max) * (1 + 1e-2)


def test_start_heading_and_speed_are_honoured(paper):
    _, _, paths = paper
    d = paths["raw"][1] - paths["raw"][0]
    heading = float(np.arctan2(d[1], d[0])) + 0.6  # off the polyline's first segment
    out = _refine(paper, "raw", start_heading=heading, start_speed=0.3)
    assert out.status == "refined", out.message
    assert out.trajectory.spins == 0 and out.trajectory.start_speed == pytest.approx(0.3)
    t = np.linspace(0.0, 0.2, 21)
    x, y, th, v, _ = out.trajectory.at(t)
    assert np.abs(th - heading).max() < 0.06  # sets off along its heading, no turn in place
    step = np.array([x[1] - x[0], y[1] - y[0]])
    assert np.dot(step, [np.cos(heading), np.sin(heading)]) > 0.99 * np.linalg.norm(step)
    c = out.control_points
    e = c[1] - c[0]
    cross = e[0] * np.sin(heading) - e[1] * np.cos(heading)
    assert abs(cross) < 1e-6 and np.dot(c[1] - c[0], [np.cos(heading), np.sin(heading)]) > 0


def test_infeasible_program_keeps_the_polyline(paper):
    scenario, _, paths = paper
    path = paths["post"]
    # Bounds that exclude the goal: the fixed end control point cannot satisfy them.
    out = _refine(paper, "post", upper=np.array([scenario.upper[0], path[-1, 1] - 1.0]),
                  motion_validator=ObstacleMotionValidator(RealVectorSpace(scenario.lower, scenario.upper),
                                                           paper[1]), max_time_growths=1)
    assert out.status == "unrefined_solver_failed" and not out.refined
    assert np.array_equal(out.samples, path) and out.control_points.shape == (0, 2)
    assert out.length == pytest.approx(out.polyline_length)
    assert "round 1" in out.message
    valid, _ = _independent_check(out.trajectory, scenario)
    assert valid  # the planner's valid polyline, followed exactly
    seg = np.diff(path, axis=0)
    turns = np.abs(np.diff(np.unwrap(np.arctan2(seg[:, 1], seg[:, 0])))) > 1e-9
    assert out.trajectory.spins == int(turns.sum())  # stops and turns in place at every corner


def test_curves_that_fail_the_dense_check_are_not_returned(paper):
    scenario, _, paths = paper
    out = _refine(paper, "post", motion_validator=NoMotion(), max_rounds=2)
    assert out.status == "unrefined_invalid" and out.rounds == 2
    assert np.array_equal(out.samples, paths["post"])


def test_refinement_is_deterministic(paper):
    a = _refine(paper, "raw")
    b = _refine(paper, "raw")
    assert np.array_equal(a.control_points, b.control_points) and a.lengths == b.lengths


def test_a_nearest_feature_query_works_like_a_grid_distance_field(paper):
    """M = 1 (only the nearest obstacle, as an occupancy grid reports it) is enough."""
    scenario, obstacles, _ = paper
    full = obstacle_set_surface_query(obstacles)

    def nearest_only(points):
        dist, surf, normal = full(points)
        i = np.argmin(dist, axis=1)[:, None]
        return (np.take_along_axis(dist, i, 1), np.take_along_axis(surf, i[..., None], 1),
                np.take_along_axis(normal, i[..., None], 1))

    out = _refine(paper, "raw", surface_query=nearest_only)
    assert out.status == "refined", out.message
    assert _independent_check(out.trajectory, scenario)[0]


def test_obstacle_set_surface_query_geometry(paper):
    scenario, obstacles, _ = paper
    pts = np.random.default_rng(0).uniform(scenario.lower, scenario.upper, size=(300, 2))
    dist, surf, normal = obstacle_set_surface_query(obstacles)(pts)
    assert dist.shape == (300, obstacles.count) and surf.shape == normal.shape == (300, obstacles.count, 2)
    outside = dist > 1e-9
    assert np.allclose(np.linalg.norm(pts[:, None] - surf, axis=2)[outside], dist[outside])
    assert np.allclose(np.linalg.norm(normal, axis=2), 1.0)
    # n . (p - o) = distance: the half-plane is tight at the linearisation point.
    assert np.allclose(np.einsum("nmd,nmd->nm", normal, pts[:, None] - surf)[outside], dist[outside])
    empty = obstacle_set_surface_query(ObstacleSet(2))(pts)
    assert empty[0].shape == (300, 0)


def test_basis_matrix_matches_drake():
    basis = BsplineBasis(4, 11, KnotVectorType.kClampedUniform, 0.0, 1.0)
    u = np.linspace(0.0, 1.0, 97)
    ref = np.array([[basis.EvaluateBasisFunctionI(i, x) for i in range(11)] for x in u])
    assert np.allclose(bspline_basis_matrix(np.array(basis.knots()), 3, u), ref, atol=1e-14)


def test_bad_refinement_input_is_rejected(paper):
    scenario, obstacles, paths = paper
    with pytest.raises(ValueError, match="path"):
        refine_base_trajectory(np.zeros((1, 2)), surface_query=obstacle_set_surface_query(obstacles),
                               motion_validator=NoMotion(), lower=scenario.lower, upper=scenario.upper,
                               safe_distance=0.5, limits=LIMITS)
    with pytest.raises(ValueError, match="motion_validator"):
        _refine(paper, "post", motion_validator=object())
    with pytest.raises(ValueError, match="limits"):
        refine_base_trajectory(paths["post"], surface_query=obstacle_set_surface_query(obstacles),
                               motion_validator=NoMotion(), lower=scenario.lower, upper=scenario.upper,
                               safe_distance=0.5, limits=None)
