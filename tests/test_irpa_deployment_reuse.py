"""IRPA reuses an automatic sensor deployment made for the same environment
(IRPAOptions.reuse_deployment; docs/irpa.md, "Visual-sensor deployment")."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import ptm_drake.planners.irpa as irpa_module
from ptm_drake.geometry import Box, ObstacleSet, Sphere
from ptm_drake.planners import IRPA, IRPAOptions
from ptm_drake.problem import Problem, TimeLimit
from ptm_drake.scenario import build_problem, load_scenario
from ptm_drake.space import ObstacleMotionValidator, ObstacleValidityChecker

SUITE = Path(__file__).resolve().parents[1] / "ptm_drake" / "bench" / "suite"


@pytest.fixture
def deployments(monkeypatch):
    """Counts IRPA's deployments (grids made); starts from an empty cache."""
    irpa_module._DEPLOYMENTS.clear()
    made = []
    original = irpa_module.occupancy_grid

    def counted(*args, **kwargs):
        made.append(1)
        return original(*args, **kwargs)

    monkeypatch.setattr(irpa_module, "occupancy_grid", counted)
    yield made
    irpa_module._DEPLOYMENTS.clear()


def _window_3d(checker=ObstacleValidityChecker, shift=0.0):
    """A fresh problem of the suite's window-3d scene, without sensors (one obstacle moved by ``shift``)."""
    base = build_problem(load_scenario(SUITE / "window-3d.yaml"))
    obstacles = base.validity.obstacles
    spheres = [Sphere(tuple(c), r) for c, r in zip(obstacles.centers.tolist(), obstacles.radii.tolist())]
    boxes = [Box(tuple(lo), tuple(hi)) for lo, hi in zip(obstacles.lowers.tolist(), obstacles.uppers.tolist())]
    boxes[0] = Box(tuple(np.add(boxes[0].lower, shift)), tuple(np.add(boxes[0].upper, shift)))
    obstacles = ObstacleSet(obstacles.dim, spheres, boxes, obstacles.safe_distance)
    assert base.sensors is None
    return Problem(base.space, checker(base.space, obstacles), ObstacleMotionValidator(base.space, obstacles),
                   base.start, base.goal, base.goal_tolerance)


def _solve(problem, seed=0, **options):
    planner = IRPA(rng=np.random.default_rng(seed), options=dataclasses.replace(IRPAOptions(), **options))
    return planner.solve(problem, TimeLimit(10.0))


def test_a_second_problem_of_the_same_environment_reuses_the_deployment(deployments):
    first = _solve(_window_3d())
    second = _solve(_window_3d())

    assert len(deployments) == 1
    assert first.success and second.success
    np.testing.assert_array_equal(second.path, first.path)
    # The reused deployment's grid is counted as if it had been made again.
    assert second.collision_checks == first.collision_checks
    assert second.extra["sensors"] == first.extra["sensors"] == IRPAOptions().auto_sensor_count


def test_without_reuse_every_solve_deploys_and_plans_the_same(deployments):
    reused = [_solve(_window_3d(), seed) for seed in (0, 0, 1)]
    fresh = [_solve(_window_3d(), seed, reuse_deployment=False) for seed in (0, 0, 1)]

    assert len(deployments) == 1 + 3
    for a, b in zip(reused, fresh):
        np.testing.assert_array_equal(a.path, b.path)
        assert a.collision_checks == b.collision_checks


def test_other_obstacles_or_options_deploy_anew(deployments):
    _solve(_window_3d())
    _solve(_window_3d(shift=0.5))  # one box moved
    _solve(_window_3d(), auto_sensor_count=5)
    _solve(_window_3d(), auto_sensor_radius=2.0)
    _solve(_window_3d(), auto_sensor_resolution=1.0)
    assert len(deployments) == 5
    _solve(_window_3d(shift=0.5))
    assert len(deployments) == 5


def test_a_checker_subclass_is_never_reused(deployments):
    class StricterChecker(ObstacleValidityChecker):
        def _is_valid(self, states):
            return super()._is_valid(states)

    _solve(_window_3d(StricterChecker))
    _solve(_window_3d(StricterChecker))
    assert len(deployments) == 2


def test_an_interrupted_deployment_is_not_kept(deployments):
    problem = _window_3d()
    planner = IRPA(rng=np.random.default_rng(0))
    assert planner._sensors(problem, should_stop=lambda: True) is False
    assert _solve(_window_3d()).success
    assert len(deployments) == 2


def test_the_cache_keeps_the_last_few_environments(deployments):
    for k in range(irpa_module._DEPLOYMENTS.size + 1):
        _solve(_window_3d(shift=0.1 * k))
    _solve(_window_3d(shift=0.1 * irpa_module._DEPLOYMENTS.size))  # the newest: kept
    assert len(deployments) == irpa_module._DEPLOYMENTS.size + 1
    _solve(_window_3d(shift=0.0))  # the oldest: dropped
    assert len(deployments) == irpa_module._DEPLOYMENTS.size + 2
