import importlib.util

import numpy as np
import pytest

from ptm_drake.scenario import build_problem, load_scenario
from ptm_drake.space import MotionValidator, StateValidityChecker


# A small room with a moving obstacle and two sensors: the closed-loop tests' scenario.
ROOM = {
    "name": "room", "dim": 2, "bounds": [[0, 10], [0, 6]], "start": [1, 1], "goal": [9, 5],
    "goal_tolerance": 0.3, "safe_distance": 0.1,
    "obstacles": [{"type": "circle", "center": [4, 3], "radius": 0.8},
                  {"type": "box", "min": [6.5, 0], "max": [7, 3]}],
    "dynamic_obstacles": [{"type": "circle", "center": [2, 5], "radius": 0.3, "velocity": [0.0, -0.25]}],
    "sensors": [{"position": [2, 2], "radius": 2.5}, {"position": [7, 4], "radius": 2.5}],
}

HAVE_TORCH = importlib.util.find_spec("torch") is not None
needs_torch = pytest.mark.skipif(not HAVE_TORCH, reason="needs PyTorch, the learning extra: pip install "
                                                        "'ptm-drake[learning]'")
"""Marks a test that runs the Classification LSTM (whole modules use ``pytest.importorskip("torch")``)."""


class OnlyEndpointsValid(StateValidityChecker):
    """Valid only within 0.1 of the start or the goal: nothing can be planned."""

    def __init__(self, start, goal):
        super().__init__()
        self.points = np.stack([start, goal])

    def _is_valid(self, states):
        d = np.linalg.norm(states[:, None, :] - self.points[None], axis=2)
        return d.min(axis=1) <= 0.1


class NoMotion(MotionValidator):
    """Every motion is invalid."""

    def _check_motions(self, a, b):
        return np.zeros(len(a), dtype=bool)


@pytest.fixture(scope="session")
def paper_2d():
    return load_scenario("paper-2d")


@pytest.fixture
def paper_2d_problem(paper_2d):
    # A fresh problem per test: check counters start at zero.
    return build_problem(paper_2d)


def independent_clearance(points: np.ndarray, scenario) -> np.ndarray:
    """Clearance computed from the scenario's raw obstacle list, not via ObstacleSet."""
    from ptm_drake.geometry import Box, Sphere

    out = np.full(len(points), np.inf)
    for ob in scenario.obstacles:
        if isinstance(ob, Sphere):
            d = np.linalg.norm(points - np.asarray(ob.center), axis=1) - ob.radius
        else:
            assert isinstance(ob, Box)
            lo, hi = np.asarray(ob.lower), np.asarray(ob.upper)
            gap = np.maximum(np.maximum(lo - points, points - hi), 0.0)
            d = np.linalg.norm(gap, axis=1)
        out = np.minimum(out, np.maximum(d, 0.0))
    return out - scenario.safe_distance


def dense_path_valid(path: np.ndarray, scenario, spacing: float = 0.01) -> bool:
    pts = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing)))
        t = (np.arange(1, n + 1) / n)[:, None]
        pts.append(a + t * (b - a))
    pts = np.vstack(pts)
    inside = np.all((pts >= scenario.lower) & (pts <= scenario.upper), axis=1)
    return bool(inside.all() and (independent_clearance(pts, scenario) > 0).all())
