import numpy as np
import pytest

from conftest import dense_path_valid
from ptm_drake.geometry import ObstacleSet
from ptm_drake.planners import make_planner
from ptm_drake.postprocess import densify
from ptm_drake.problem import TimeLimit
from ptm_drake.scenario import build_problem, load_scenario
from systems.spline_refinement import refine_path_with_spline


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
