"""Dynamic obstacles: reflected linear motion, looped waypoint motion, snapshots."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ptm_drake.environment import DynamicObstacle, Environment, LinearMotion, WaypointMotion
from ptm_drake.geometry import Box, ObstacleSet, Sphere
from ptm_drake.scenario import load_scenario
from ptm_drake.space import ObstacleValidityChecker

LO2 = np.array([0.0, 0.0])
HI2 = np.array([10.0, 10.0])


# --------------------------------------------------------------------------
# Linear motion, reflected off the bounds.


@pytest.mark.parametrize(
    "t, x",
    [
        (0.0, 2.0),
        (3.0, 5.0),
        (7.0, 9.0),  # the circle touches the right wall (x + r = 10)
        (8.0, 8.0),  # and comes back
        (12.5, 3.5),
        (15.0, 1.0),  # touches the left wall
        (16.0, 2.0),  # one period: 2 * (9 - 1) / 1
        (19.0, 5.0),
        (16.0 * 7 + 8.0, 8.0),
    ],
)
def test_linear_sphere_reflects_off_the_bounds_by_hand(t, x):
    # Radius 1 in [0, 10]: the centre bounces between 1 and 9.
    dut = DynamicObstacle(Sphere((2.0, 5.0), 1.0), LinearMotion((1.0, 0.0)))

    shape = dut.shape_at(t, LO2, HI2)

    assert isinstance(shape, Sphere) and shape.radius == 1.0
    np.testing.assert_allclose(shape.center, [x, 5.0], atol=1e-12)
    np.testing.assert_allclose(dut.center_at(t, LO2, HI2), [x, 5.0], atol=1e-12)


@pytest.mark.parametrize("t, x", [(1.0, 3.0), (2.0, 1.0), (3.0, 3.0), (6.0, 9.0), (7.0, 7.0), (8.0, 5.0)])
def test_linear_sphere_with_negative_velocity_by_hand(t, x):
    dut = DynamicObstacle(Sphere((5.0, 5.0), 1.0), LinearMotion((-2.0, 0.0)))
    np.testing.assert_allclose(dut.center_at(t, LO2, HI2), [x, 5.0], atol=1e-12)


@pytest.mark.parametrize(
    "t, lower, upper",
    [
        (0.0, (0.0, 0.0), (2.0, 1.0)),
        (2.0, (2.0, 2.0), (4.0, 3.0)),
        (5.0, (5.0, 3.0), (7.0, 4.0)),  # y: 0.5 + 5 = 5.5 folds back from 4.5 to 3.5
        (10.0, (6.0, 2.0), (8.0, 3.0)),  # x: 11 folds back from 9 to 7; y: period 8, 2.5
        (16.0, (0.0, 0.0), (2.0, 1.0)),  # both periods (16 and 8) divide 16
    ],
)
def test_linear_box_reflects_with_its_whole_extent_inside_by_hand(t, lower, upper):
    # A 2 x 1 box in [0, 10] x [0, 5]: centre x in [1, 9], y in [0.5, 4.5].
    dut = DynamicObstacle(Box((0.0, 0.0), (2.0, 1.0)), LinearMotion((1.0, 1.0)))

    shape = dut.shape_at(t, LO2, np.array([10.0, 5.0]))

    np.testing.assert_allclose(shape.lower, lower, atol=1e-12)
    np.testing.assert_allclose(shape.upper, upper, atol=1e-12)


def test_linear_motion_with_zero_velocity_stays_put():
    dut = DynamicObstacle(Box((1.0, 2.0, 3.0), (2.0, 3.0, 4.0)), LinearMotion((0.0, 0.0, 0.0)))
    lo, hi = np.zeros(3), np.full(3, 10.0)
    for t in (0.0, 1.0, 123.4):
        assert dut.shape_at(t, lo, hi) == Box((1.0, 2.0, 3.0), (2.0, 3.0, 4.0))


@st.composite
def linear_obstacles(draw):
    dim = draw(st.sampled_from([2, 3]))
    num = st.floats(-20, 20, allow_nan=False, allow_subnormal=False)
    lower = np.array([draw(num) for _ in range(dim)])
    upper = lower + np.array([draw(st.floats(2.0, 30.0)) for _ in range(dim)])
    if draw(st.booleans()):
        r = draw(st.floats(0.0, 0.99))
        c = np.array([draw(st.floats(lo + r, hi - r)) for lo, hi in zip(lower, upper)])
        shape = Sphere(tuple(c), r)
    else:
        size = np.array([draw(st.floats(0.0, 1.9)) for _ in range(dim)])
        lo = np.array([draw(st.floats(lo, hi - s)) for lo, hi, s in zip(lower, upper, size)])
        shape = Box(tuple(lo), tuple(lo + size))
    v = tuple(draw(st.floats(-5, 5, allow_subnormal=False)) for _ in range(dim))
    return DynamicObstacle(shape, LinearMotion(v)), lower, upper


def _extent(shape):
    if isinstance(shape, Sphere):
        c = np.asarray(shape.center)
        return c - shape.radius, c + shape.radius
    return np.asarray(shape.lower), np.asarray(shape.upper)


@settings(max_examples=300, deadline=None)
@given(linear_obstacles(), st.floats(0.0, 1000.0))
def test_linear_motion_keeps_the_whole_extent_inside_and_is_periodic(case, t):
    dut, lower, upper = case
    lo, hi = _extent(dut.shape)
    half = 0.5 * (hi - lo)
    v = np.asarray(dut.motion.velocity)
    tol = 1e-9 * (1.0 + np.abs(lower).max() + np.abs(upper).max() + np.abs(v).max() * t)

    shape = dut.shape_at(t, lower, upper)

    slo, shi = _extent(shape)
    assert np.all(slo >= lower - tol) and np.all(shi <= upper + tol)
    np.testing.assert_allclose(shi - slo, hi - lo, atol=1e-9)  # the shape keeps its size
    c = dut.center_at(t, lower, upper)
    # Per axis, the centre repeats after 2 * (travel span) / |v|.
    span = (upper - half) - (lower + half)
    for i in np.nonzero(np.abs(v) > 1e-3)[0]:
        period = 2.0 * span[i] / abs(v[i])
        later = dut.center_at(t + period, lower, upper)
        assert later[i] == pytest.approx(c[i], abs=10 * tol + 1e-6)
    # Between reflections it moves at |v| per axis: never faster.
    dt = 1e-3
    step = np.abs(dut.center_at(t + dt, lower, upper) - c)
    assert np.all(step <= np.abs(v) * dt + tol + 1e-9)


# --------------------------------------------------------------------------
# Waypoint motion, looped at the given speed.

# (0,0) -> (4,0) -> (4,3) -> back to (0,0): legs of 4, 3 and 5, loop length 12.
TRIANGLE = ((0.0, 0.0), (4.0, 0.0), (4.0, 3.0))


@pytest.mark.parametrize(
    "t, p",
    [
        (0.0, (0.0, 0.0)),
        (2.0, (2.0, 0.0)),
        (4.0, (4.0, 0.0)),
        (5.5, (4.0, 1.5)),
        (7.0, (4.0, 3.0)),
        (9.5, (2.0, 1.5)),  # halfway down the closing leg (4,3) -> (0,0)
        (12.0, (0.0, 0.0)),  # one loop
        (14.0, (2.0, 0.0)),
        (12.0 * 10 + 5.5, (4.0, 1.5)),
    ],
)
def test_waypoint_motion_loops_at_speed_by_hand(t, p):
    dut = WaypointMotion(TRIANGLE, 1.0)
    np.testing.assert_allclose(dut.position(t), p, atol=1e-12)


@pytest.mark.parametrize("t, p", [(1.0, (2.0, 0.0)), (2.75, (4.0, 1.5)), (6.0, (0.0, 0.0)), (7.0, (2.0, 0.0))])
def test_waypoint_motion_twice_as_fast(t, p):
    dut = WaypointMotion(TRIANGLE, 2.0)
    np.testing.assert_allclose(dut.position(t), p, atol=1e-12)


def test_waypoint_motion_degenerate_cases_stay_put():
    assert WaypointMotion(((3.0, 4.0),), 1.0).position(7.0).tolist() == [3.0, 4.0]
    assert WaypointMotion(TRIANGLE, 0.0).position(7.0).tolist() == [0.0, 0.0]
    assert WaypointMotion(((1.0, 1.0), (1.0, 1.0)), 2.0).position(7.0).tolist() == [1.0, 1.0]


def test_waypoint_motion_skips_repeated_waypoints():
    # A zero-length leg (the repeated (4, 0)) takes no time.
    dut = WaypointMotion(((0.0, 0.0), (4.0, 0.0), (4.0, 0.0), (4.0, 3.0)), 1.0)
    for t, p in [(4.0, (4.0, 0.0)), (5.5, (4.0, 1.5)), (9.5, (2.0, 1.5))]:
        np.testing.assert_allclose(dut.position(t), p, atol=1e-12)


def test_waypoint_box_keeps_its_size_and_follows_with_its_centre():
    dut = DynamicObstacle(Box((-1.0, -0.5), (1.0, 0.5)), WaypointMotion(TRIANGLE, 1.0))

    assert dut.shape_at(5.5, LO2, HI2) == Box((3.0, 1.0), (5.0, 2.0))
    assert dut.shape_at(0.0, LO2, HI2) == Box((-1.0, -0.5), (1.0, 0.5))  # waypoints ignore the bounds


def test_waypoint_sphere_from_a_scenario_file(tmp_path):
    path = tmp_path / "w.yaml"
    path.write_text(
        "dim: 2\nbounds: [[0, 20], [0, 20]]\nstart: [19, 19]\ngoal: [19, 1]\n"
        "dynamic_obstacles:\n"
        "  - {type: circle, radius: 1, waypoints: [[2, 2], [6, 2], [6, 5]], speed: 0.5}\n",
        encoding="utf-8",
    )
    env = load_scenario(path).environment()

    # Speed 0.5 on the 12-long loop: t = 11 is 5.5 along it.
    dut = env.obstacles_at(11.0)

    assert dut.spheres == (Sphere((6.0, 3.5), 1.0),)
    assert env.obstacles_at(24.0).spheres == (Sphere((2.0, 2.0), 1.0),)


# --------------------------------------------------------------------------
# The environment's snapshots and the time-indexed validity checker.


def _env(safe=0.5):
    static = ObstacleSet(2, [Sphere((8.0, 8.0), 1.0)], [Box((0.0, 0.0), (1.0, 1.0))], safe_distance=safe)
    dynamic = [
        DynamicObstacle(Sphere((2.0, 5.0), 1.0), LinearMotion((1.0, 0.0))),
        DynamicObstacle(Box((4.0, 0.0), (5.0, 1.0)), WaypointMotion(((4.5, 0.5), (4.5, 4.5)), 1.0)),
    ]
    return Environment(LO2.copy(), HI2.copy(), static, dynamic)


def test_obstacles_at_includes_static_and_dynamic():
    env = _env()

    dut = env.obstacles_at(3.0)

    assert dut.count == 4
    assert dut.safe_distance == 0.5
    assert Sphere((8.0, 8.0), 1.0) in dut.spheres
    assert Sphere((5.0, 5.0), 1.0) in dut.spheres
    assert Box((0.0, 0.0), (1.0, 1.0)) in dut.boxes
    assert Box((4.0, 3.0), (5.0, 4.0)) in dut.boxes
    # The static set itself is not changed by taking snapshots.
    assert env.static.count == 2


def test_properties_and_bounds():
    env = _env(safe=0.25)
    assert env.dim == 2
    assert env.is_dynamic
    assert env.safe_distance == 0.25
    np.testing.assert_array_equal(env.in_bounds([[0, 0], [10, 10], [-0.1, 5], [5, 10.1]]), [True, True, False, False])
    static_only = Environment(LO2, HI2, env.static)
    assert not static_only.is_dynamic
    assert static_only.obstacles_at(99.0) is static_only.static


def test_validity_checker_for_environment_depends_on_time():
    env = _env()
    point = [5.0, 5.0]  # the moving circle's centre passes here at t = 3, 11, 19, ...

    before = ObstacleValidityChecker.for_environment(env, 0.0)
    during = ObstacleValidityChecker.for_environment(env, 3.0)
    after = ObstacleValidityChecker.for_environment(env, 6.0)

    assert before.is_valid(point)[0]
    assert not during.is_valid(point)[0]
    assert after.is_valid(point)[0]
    assert not ObstacleValidityChecker.for_environment(env, 11.0).is_valid(point)[0]
    assert ObstacleValidityChecker.for_environment(env, 13.0).is_valid(point)[0]  # centre at x = 3
    # Clearance follows the circle: 3 - 1 - 0.5 at t = 0; inside it (0 - 0.5) at t = 3.
    assert before.clearance(point)[0] == pytest.approx(1.5)
    assert during.clearance(point)[0] == pytest.approx(-0.5)
    # The checker still knows the bounds.
    assert not during.is_valid([11.0, 5.0])[0]


def test_bundled_dynamic_obstacles_stay_inside_the_bounds():
    for name in ("paper-200", "paper-3d"):
        sc = load_scenario(name)
        env = sc.environment()
        for d in sc.dynamic_obstacles:
            if not isinstance(d.motion, LinearMotion):
                continue
            for t in np.linspace(0.0, 500.0, 101):
                lo, hi = _extent(d.shape_at(t, env.lower, env.upper))
                assert np.all(lo >= env.lower - 1e-9) and np.all(hi <= env.upper + 1e-9), (name, t)
