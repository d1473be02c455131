import numpy as np
import pytest

from ptm_drake.trajectory import BaseTrajectory, DdrLimits

LIMITS = DdrLimits(v_max=0.8, a_max=0.5, a_lat_max=0.4, omega_max=1.2, wheel_speed_max=9.0)


def _curves():
    th = np.linspace(0.0, 1.5 * np.pi, 800)
    spiral = np.column_stack([(2.0 + 0.3 * th) * np.cos(th), (2.0 + 0.3 * th) * np.sin(th)])
    x = np.linspace(0.0, 12.0, 1200)
    wave = np.column_stack([x, 0.8 * np.sin(1.3 * x)])
    poly = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [1.0, 5.0], [6.0, 5.5]])
    return {
        "spiral": (spiral, dict(start_speed=0.3)),
        "wave": (wave, dict()),
        "polyline_exact": (poly, dict(max_deviation=0.0)),
        "polyline_fillets": (poly, dict(max_deviation=0.05, start_heading=2.0)),
    }


@pytest.fixture(params=list(_curves()))
def case(request):
    pts, kw = _curves()[request.param]
    return pts, BaseTrajectory(pts, LIMITS, **kw)


def _grid(traj, dt=2e-3):
    t = np.arange(0.0, traj.duration + dt, dt)
    return t, traj.at(t)


def test_limits_hold_on_a_dense_time_grid(case):
    _, traj = case
    dt = 2e-3
    t, (x, y, th, v, w) = _grid(traj, dt)
    tol = 1e-6
    # Finite differences: mean speed, acceleration and yaw rate over each step.
    speed = np.hypot(np.diff(x), np.diff(y)) / dt
    assert speed.max() <= LIMITS.v_max * (1 + 1e-3)
    assert np.abs(np.diff(v) / dt).max() <= LIMITS.a_max * (1 + tol)
    assert np.abs(np.diff(th) / dt).max() <= LIMITS.omega_max * (1 + tol)
    # Pointwise: the reported v, omega agree with the motion and obey the limits.
    assert np.abs(speed - 0.5 * (v[1:] + v[:-1])).max() < 5e-3
    assert v.max() <= LIMITS.v_max * (1 + tol) and v.min() >= 0.0
    assert np.abs(w).max() <= LIMITS.omega_max * (1 + tol)
    assert np.abs(v * w).max() <= LIMITS.a_lat_max * (1 + tol)  # a_lat = v^2 |kappa| = v |omega|
    left, right = LIMITS.wheel_speeds(v, w)
    assert max(np.abs(left).max(), np.abs(right).max()) <= LIMITS.wheel_speed_max * (1 + tol)
    assert traj.within_limits()


def test_velocity_is_along_the_heading(case):
    _, traj = case
    dt = 1e-3
    t, (x, y, th, v, w) = _grid(traj, dt)
    d = np.column_stack([np.diff(x), np.diff(y)])
    mid = traj.at(t[:-1] + 0.5 * dt)[2]
    forward = d[:, 0] * np.cos(mid) + d[:, 1] * np.sin(mid)
    sideways = -d[:, 0] * np.sin(mid) + d[:, 1] * np.cos(mid)
    assert np.abs(sideways).max() / dt < 1e-4  # m/s: no sideways motion
    assert forward.min() > -1e-12  # never backwards


def test_ends_at_rest_at_the_goal_and_holds_it(case):
    pts, traj = case
    x, y, th, v, w = traj.at(np.array([traj.duration, traj.duration + 1.0, traj.duration + 100.0]))
    assert np.allclose(x, pts[-1, 0], atol=1e-9) and np.allclose(y, pts[-1, 1], atol=1e-9)
    assert np.all(v == 0.0) and np.all(w == 0.0)
    assert np.ptp(th) == 0.0
    assert traj.at(traj.duration - 1e-3)[3] < 0.01  # it decelerates into the goal


def test_progress_along_the_curve_is_monotone(case):
    pts, traj = case
    t = np.linspace(-1.0, traj.duration + 1.0, 20001)
    s = traj.s_at(t)
    assert np.all(np.diff(s) >= 0.0)
    assert s[0] == 0.0 and s[-1] == pytest.approx(traj.length)
    x, y, _, _ = traj.pose_at_s(s)
    x2, y2, _, _, _ = traj.at(t)
    assert np.allclose(x, x2) and np.allclose(y, y2)


def test_start_state():
    pts, _ = _curves()["spiral"]
    traj = BaseTrajectory(pts, LIMITS, start_speed=0.3)
    x, y, th, v, w = traj.at(0.0)
    assert (float(x), float(y)) == pytest.approx(tuple(pts[0]))
    assert float(v) == pytest.approx(0.3) and traj.start_speed == pytest.approx(0.3)
    tangent = np.arctan2(*(pts[1] - pts[0])[::-1])
    assert float(th) == pytest.approx(tangent, abs=1e-9)
    # A start speed above the curve's cap is clipped to it.
    assert BaseTrajectory(pts, LIMITS, start_speed=5.0).start_speed == pytest.approx(LIMITS.v_max)


def test_a_start_heading_off_the_tangent_turns_in_place_first():
    pts = np.array([[0.0, 0.0], [5.0, 0.0]])
    traj = BaseTrajectory(pts, LIMITS, start_heading=np.pi / 2, start_speed=0.5)
    assert traj.spins == 1 and traj.start_speed == 0.0
    spin_time = (np.pi / 2) / LIMITS.spin_rate
    t = np.linspace(0.0, spin_time, 50)
    x, y, th, v, w = traj.at(t)
    assert np.allclose(x, 0.0) and np.allclose(y, 0.0) and np.all(v == 0.0)
    assert th[0] == pytest.approx(np.pi / 2) and th[-1] == pytest.approx(0.0, abs=1e-9)
    assert np.allclose(w[:-1], -LIMITS.spin_rate)
    # Within the tolerance the curve is simply followed from its tangent.
    near = BaseTrajectory(pts, LIMITS, start_heading=0.02, start_speed=0.5)
    assert near.spins == 0 and near.start_speed == pytest.approx(0.5)


def test_exact_polyline_following_stops_and_turns_at_corners():
    pts, kw = _curves()["polyline_exact"]
    traj = BaseTrajectory(pts, LIMITS, **kw)
    assert traj.spins == 3
    assert traj.length == pytest.approx(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    # Every point of the motion lies on the polyline.
    t, (x, y, *_) = _grid(traj, 5e-3)
    p = np.column_stack([x, y])
    a, b = pts[:-1], pts[1:]
    u = np.clip(np.einsum("nkd,kd->nk", p[:, None] - a[None], b - a) / ((b - a) ** 2).sum(1), 0, 1)
    dist = np.linalg.norm(p[:, None] - (a[None] + u[..., None] * (b - a)[None]), axis=2).min(axis=1)
    assert dist.max() < 1e-9
    # At each corner the base is at rest.
    for corner in pts[1:-1]:
        i = np.argmin(np.linalg.norm(p - corner, axis=1))
        assert traj.at(t[i])[3] < 0.05


def test_fillets_stay_within_max_deviation_of_the_polyline():
    pts, kw = _curves()["polyline_fillets"]
    traj = BaseTrajectory(pts, LIMITS, **kw)
    p = traj.points_after(0.0, 0.005)
    a, b = pts[:-1], pts[1:]
    u = np.clip(np.einsum("nkd,kd->nk", p[:, None] - a[None], b - a) / ((b - a) ** 2).sum(1), 0, 1)
    dist = np.linalg.norm(p[:, None] - (a[None] + u[..., None] * (b - a)[None]), axis=2).min(axis=1)
    assert dist.max() <= 0.05 + 1e-9
    assert traj.spins == 1  # only the start heading's turn


def test_points_after():
    pts, _ = _curves()["wave"]
    traj = BaseTrajectory(pts, LIMITS)
    t = 0.4 * traj.duration
    rest = traj.points_after(t, 0.1)
    x, y, *_ = traj.at(t)
    assert np.allclose(rest[0], [float(x), float(y)]) and np.allclose(rest[-1], pts[-1])
    assert np.linalg.norm(np.diff(rest, axis=0), axis=1).max() <= 0.1 + 1e-12
    assert len(traj.points_after(traj.duration + 1, 0.1)) == 1


def test_vectorised_shapes_and_degenerate_paths():
    pts, _ = _curves()["wave"]
    traj = BaseTrajectory(pts, LIMITS)
    out = traj.at(np.zeros((3, 4)))
    assert all(o.shape == (3, 4) for o in out)
    still = BaseTrajectory(np.array([[1.0, 2.0], [1.0, 2.0]]), LIMITS, start_heading=0.7)
    assert still.duration == 0.0 and still.length == 0.0
    assert np.allclose(np.array(still.at(3.0), dtype=float), [1.0, 2.0, 0.7, 0.0, 0.0])


def test_speed_caps():
    k = np.array([0.0, 0.5, 5.0])
    cap = LIMITS.speed_cap(k)
    assert cap[0] == LIMITS.v_max
    assert np.all(cap ** 2 * k <= LIMITS.a_lat_max + 1e-12) and np.all(cap * k <= LIMITS.omega_max + 1e-12)
    assert np.all(cap * (1 + k * LIMITS.track_width / 2) <= LIMITS.wheel_radius * LIMITS.wheel_speed_max + 1e-12)


@pytest.mark.parametrize("kwargs", [dict(v_max=0.0), dict(a_max=-1.0), dict(track_width=float("nan"))])
def test_bad_limits_are_rejected(kwargs):
    with pytest.raises(ValueError):
        DdrLimits(**kwargs)


@pytest.mark.parametrize("points,kwargs", [
    (np.zeros((0, 2)), {}), (np.zeros((3, 3)), {}), (np.array([[0.0, 0.0], [np.nan, 1.0]]), {}),
    (np.array([[0.0, 0.0], [1.0, 0.0]]), dict(start_speed=-1.0)),
    (np.array([[0.0, 0.0], [1.0, 0.0]]), dict(max_deviation=-0.1)),
])
def test_bad_trajectory_input_is_rejected(points, kwargs):
    with pytest.raises(ValueError):
        BaseTrajectory(points, LIMITS, **kwargs)


def test_at_scalar_matches_at():
    from ptm_drake.trajectory import BaseTrajectory, DdrLimits

    rng = np.random.default_rng(4)
    curves = [
        np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0], [0.0, 0.5]]),   # turns, one near pi
        np.column_stack([np.linspace(0, 6, 40), np.sin(np.linspace(0, 6, 40))]),  # smooth
        np.array([[1.0, 1.0]]),                                                    # a single point
    ]
    for pts in curves:
        for kw in ({}, {"start_heading": 2.5, "start_speed": 0.0}, {"max_deviation": 0.0}):
            dut = BaseTrajectory(pts, DdrLimits(), **kw)
            ts = np.concatenate([np.linspace(-0.1, dut.duration + 0.5, 400), rng.uniform(0, dut.duration, 50)])
            vec = np.stack(dut.at(ts), axis=1)
            sca = np.array([dut.at_scalar(t) for t in ts])
            assert np.allclose(vec, sca, atol=1e-9), (pts.shape, kw)


@pytest.mark.parametrize("seed", range(40))
def test_every_turn_in_place_happens_at_a_vertex_and_the_duration_is_finite(seed):
    # Short zigzags where the running sum of piece lengths and a piece's start differ by rounding:
    # a spin once landed on the next piece's middle node, which could then hold v = 0 at both ends
    # of a grid step (an infinite duration).
    rng = np.random.default_rng(seed)
    pts = np.cumsum(rng.normal(size=(int(rng.integers(3, 9)), 2)) * rng.choice([0.01, 1.0]), axis=0)
    traj = BaseTrajectory(pts, LIMITS, start_speed=float(rng.choice([0.0, 2.0])), max_deviation=0.0, ds=0.2)
    assert np.isfinite(traj.duration)
    spin_starts = traj._t0[traj._kind == 1]
    x, y, _, _, _ = traj.at(spin_starts)
    for p in np.column_stack([x, y]):
        assert np.linalg.norm(pts - p, axis=1).min() < 1e-9


def test_a_delayed_trajectory_stands_at_its_start_then_runs_the_trajectory_late():
    from ptm_drake.trajectory import DelayedTrajectory

    base = BaseTrajectory([[0.0, 0.0], [2.0, 0.0], [2.0, 1.5]], DdrLimits(), start_heading=0.5)
    late = DelayedTrajectory(base, 2.5)
    assert late.duration == pytest.approx(2.5 + base.duration)
    assert late.length == base.length and late.max_curvature == base.max_curvature  # the same path
    waiting = np.linspace(0.0, 2.5, 11, endpoint=False)
    x, y, th, v, omega = late.at(waiting)
    start = base.at(0.0)
    assert np.allclose(x, start[0]) and np.allclose(y, start[1]) and np.allclose(th, start[2])
    assert not v.any() and not omega.any()  # at rest while it waits (the base's spin comes after)
    t = np.linspace(0.0, base.duration + 1.0, 57)
    for got, want in zip(late.at(t + 2.5), base.at(t)):
        assert np.allclose(got, want)
    for tt in (0.3, 2.5, 3.7, 2.5 + base.duration + 0.5):
        assert np.allclose(late.at_scalar(tt), [c[0] for c in late.at(np.array([tt]))])
    assert np.allclose(late.s_at(np.array([1.0, 2.5 + 1.0])), [0.0, base.s_at(1.0)])
    assert np.allclose(late.points_after(1.0, 0.1), base.points_after(0.0, 0.1))
    assert np.allclose(late.points_after(3.5, 0.1), base.points_after(1.0, 0.1))
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="delay"):
            DelayedTrajectory(base, bad)


def _integrated_positions(traj, t):
    """x, y integrated from the trajectory's own v and theta (trapezoidal): what a base driving
    the reference's velocities would reach."""
    _, _, th, v, _ = traj.at(t)
    vx, vy = v * np.cos(th), v * np.sin(th)
    dt = np.diff(t)
    x = np.concatenate([[0.0], np.cumsum(0.5 * (vx[1:] + vx[:-1]) * dt)])
    y = np.concatenate([[0.0], np.cumsum(0.5 * (vy[1:] + vy[:-1]) * dt)])
    return x, y


@pytest.mark.parametrize("start_speed", [0.0, 0.6, -0.5])
def test_a_reversed_trajectory_backs_along_its_points_facing_forward(start_speed):
    from ptm_drake.trajectory import ReversedTrajectory

    limits = DdrLimits()
    heading = 0.3
    behind = np.array([-1.2 * np.cos(heading), -1.2 * np.sin(heading)]) + np.array([0.0, 0.05])
    back = ReversedTrajectory([[0.0, 0.0], behind], limits, start_heading=heading, start_speed=start_speed)
    t = np.linspace(0.0, back.duration + 0.5, 4001)
    x, y, th, v, omega = back.at(t)
    # It faces the way it faced (a small turn to the segment's direction, never a half turn),
    # moves against its heading once it has braked, and ends at the last point, at rest.
    assert np.abs(th - heading).max() < 0.1
    braked = t >= (0.0 if back.braking is None else back.braking.duration)
    assert (v[braked] <= 1e-12).all() and v.min() < -0.3
    assert np.allclose([x[-1], y[-1], v[-1], omega[-1]], [behind[0], behind[1], 0.0, 0.0], atol=1e-9)
    # The velocities drive the pose: v (cos th, sin th) integrates to the positions.
    xi, yi = _integrated_positions(back, t)
    assert np.abs(xi - x).max() < 2e-3 and np.abs(yi - y).max() < 2e-3
    if start_speed < 0:
        assert v[0] == pytest.approx(start_speed)  # backing already: on from that speed
        assert back.length == pytest.approx(np.linalg.norm(behind)) and back.braking is None
    if start_speed > 0:
        # Moving, it first brakes forward over v^2 / (2 a_max), at most a_max.
        stop = start_speed ** 2 / (2.0 * limits.a_max)
        assert x.max() == pytest.approx(stop * np.cos(heading), rel=1e-6)
        stop_point = stop * np.array([np.cos(heading), np.sin(heading)])
        assert v[0] == pytest.approx(start_speed)
        assert back.length == pytest.approx(stop + np.linalg.norm(behind - stop_point))
    assert np.all(np.abs(np.diff(v)) / np.diff(t) <= limits.a_max * (1 + 1e-6) + 1e-9)
    # Arc length and the geometry queries agree with the timing.
    s = back.s_at(t)
    assert np.all(np.diff(s) >= -1e-12) and s[-1] == pytest.approx(back.length)
    for tt in (0.0, 0.4, 0.5 * back.duration, back.duration):
        assert np.allclose(back.at_scalar(tt), [c[0] for c in back.at(np.array([tt]))])
        rest = back.points_after(tt, 0.05)
        assert np.allclose(rest[0], back.at_scalar(tt)[:2], atol=1e-9) and np.allclose(rest[-1], behind)
    arc, points = back.sample(0.05)
    assert arc[0] == 0.0 and arc[-1] == pytest.approx(back.length) and np.all(np.diff(arc) <= 0.05 + 1e-12)
    with pytest.raises(ValueError, match="start_speed"):
        ReversedTrajectory([[0.0, 0.0], [-1.0, 0.0]], limits, start_heading=0.0, start_speed=float("nan"))
    with pytest.raises(ValueError, match="points"):
        ReversedTrajectory([[0.0, 0.0]], limits, start_heading=0.0)
