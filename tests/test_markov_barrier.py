import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ptm_drake.barrier import barrier_penalty, complex_obstacle_gradient, complex_obstacle_value
from ptm_drake.markov import (
    ABSOLUTELY_STABLE,
    RELATIVELY_STABLE,
    UNSTABLE,
    MarkovSafetyMonitor,
    MarkovSafetyParams,
    classify,
)


def test_remark_1_classes():
    p = MarkovSafetyParams(safe_distance=0.5, margin=1.0)
    assert classify([2.0, 1.5, 1.0, 0.5, 0.1], p).tolist() == [
        ABSOLUTELY_STABLE, RELATIVELY_STABLE, RELATIVELY_STABLE, UNSTABLE, UNSTABLE]


def test_transition_matrix_learns_the_observed_chain():
    dut = MarkovSafetyMonitor(MarkovSafetyParams(prior=0.1, forgetting=1.0))
    assert np.allclose(dut.transition_matrix, 1.0 / 3.0)
    # Always: absolutely stable -> relatively stable -> unstable -> absolutely stable.
    for _ in range(50):
        for c in (3.0, 1.0, 0.2):
            dut.update(c)
    pr = dut.transition_matrix
    assert np.allclose(pr.sum(axis=1), 1.0)
    assert pr[ABSOLUTELY_STABLE, RELATIVELY_STABLE] > 0.95
    assert pr[RELATIVELY_STABLE, UNSTABLE] > 0.95
    assert dut.current == UNSTABLE
    dut.update(3.0)
    dut.update(1.0)
    assert dut.leave_probability() > 0.95  # from relatively stable the chain always left


def test_forgetting_windows_the_estimate():
    slow = MarkovSafetyMonitor(MarkovSafetyParams(forgetting=1.0))
    fast = MarkovSafetyMonitor(MarkovSafetyParams(forgetting=0.8))
    for m in (slow, fast):
        for _ in range(100):
            m.update(3.0)  # stays absolutely stable
        for _ in range(10):
            m.update(3.0)
            m.update(0.1)  # now it keeps dropping out of the safety set
    assert fast.transition_matrix[ABSOLUTELY_STABLE, UNSTABLE] > slow.transition_matrix[ABSOLUTELY_STABLE, UNSTABLE]


def test_monitor_state_round_trip():
    dut = MarkovSafetyMonitor()
    for c in (3.0, 1.0, 0.2, 1.2):
        dut.update(c)
    again = MarkovSafetyMonitor.from_state(dut.state(), dut.params)
    assert np.array_equal(again.counts, dut.counts) and again.current == dut.current
    with pytest.raises(ValueError):
        MarkovSafetyMonitor.from_state(np.zeros(3))
    with pytest.raises(ValueError):
        MarkovSafetyParams(forgetting=0.0)


def test_complex_obstacle_function_values():
    obstacles = np.array([[0.0, 0.0], [10.0, 0.0]])
    assert complex_obstacle_value([0.0, 0.0], obstacles, 1.0) == pytest.approx(1.0)
    assert complex_obstacle_value([0.5, 0.0], obstacles, 1.0) == pytest.approx(0.75)
    assert complex_obstacle_value([5.0, 0.0], obstacles, 1.0) == 0.0
    assert np.allclose(complex_obstacle_gradient([5.0, 0.0], obstacles, 1.0), 0.0)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-2, 2), min_size=3, max_size=3), st.floats(0.5, 3.0))
def test_gradient_matches_finite_differences(q, d):
    q = np.array(q)
    obstacles = np.array([[0.3, -0.2, 0.1], [1.0, 1.0, -1.0], [-1.5, 0.2, 0.4]])
    g = complex_obstacle_gradient(q, obstacles, d)
    eps = 1e-6
    r2 = ((q[None] - obstacles) ** 2).sum(axis=1)
    if np.any(np.abs(np.sqrt(r2) - d) < 1e-3):
        return  # the clip makes ch_q non-differentiable on the spheres |q - q_i| = d
    fd = np.array([(complex_obstacle_value(q + eps * e, obstacles, d) - complex_obstacle_value(q - eps * e, obstacles, d))
                   / (2 * eps) for e in np.eye(3)])
    assert np.allclose(g, fd, atol=1e-5)


def test_penalty_opposes_approach():
    obstacle = np.array([[0.0, 0.0]])
    q = np.array([0.4, 0.0])
    force = barrier_penalty(q, obstacle, d=1.0, gain=10.0)
    # It points towards the obstacle, so subtracting it in the dynamics pushes away.
    assert force[0] < 0 and force[1] == 0.0
    assert force[0] == pytest.approx(-10.0 * 2.0 * 0.4)  # P^k * (-2 (q - q_i) / d^2)
    with pytest.raises(ValueError):
        barrier_penalty(q, obstacle, d=1.0, gain=-1.0)
    with pytest.raises(ValueError):
        complex_obstacle_value(q, obstacle, d=0.0)


# -- safety boundary curve ----------------------------------------------------------------------

from ptm_drake.markov import SafetyCurveParams, equilibrium_error, safety_curve  # noqa: E402


def test_safety_curve_hand_computed_cases():
    p, q = [0.0, 0.0], [0.3, 0.4]  # |q - p| = 0.5
    # Toward the goal: cos = 0.6, k_t = 2 * 0.5 * 0.6 = 0.6; R = min(0.5 + 0.6, 3 - 0.5).
    dut = safety_curve(p, q, 3.0, safe_distance=0.5, goal=[10.0, 0.0])
    assert dut.equilibrium_error == pytest.approx(0.6)
    assert dut.free_radius == pytest.approx(2.5)
    assert dut.safety_radius == pytest.approx(1.1)
    assert dut.predicted_safe
    # Away from the goal: k_t = -0.6, the radius 0.5 - 0.6 is clipped at 0.
    away = safety_curve(p, q, 3.0, safe_distance=0.5, goal=[-10.0, 0.0])
    assert away.equilibrium_error == pytest.approx(-0.6) and away.safety_radius == 0.0 and away.predicted_safe
    # Near an obstacle: the free radius 0.8 - 0.5 = 0.3 caps R, and the move of 0.5 is not certified.
    near = safety_curve(p, q, 0.8, safe_distance=0.5, goal=[10.0, 0.0])
    assert near.safety_radius == pytest.approx(0.3) and not near.predicted_safe
    # Lipschitz constant 2: free radius (2.5 - 0.5) / 2 = 1.0; certified iff 2 * 0.5 < c - 0.5.
    lip = SafetyCurveParams(lipschitz=2.0)
    assert safety_curve(p, q, 2.5, safe_distance=0.5, goal=[10.0, 0.0], params=lip).safety_radius == pytest.approx(1.0)
    assert safety_curve(p, q, 1.6, safe_distance=0.5, goal=[10.0, 0.0], params=lip).predicted_safe
    assert not safety_curve(p, q, 1.4, safe_distance=0.5, goal=[10.0, 0.0], params=lip).predicted_safe
    # Without a goal k_t = 0: the circle passes through the prediction.
    plain = safety_curve(p, q, 3.0, safe_distance=0.5)
    assert plain.equilibrium_error == 0.0 and plain.safety_radius == pytest.approx(0.5)
    # Inside the extended area (c <= d_safe) nothing is free.
    inside = safety_curve(p, q, 0.2, safe_distance=0.5, goal=[10.0, 0.0])
    assert inside.free_radius == 0.0 and inside.safety_radius == 0.0 and not inside.predicted_safe


def test_equilibrium_error_in_3d_and_degenerate_moves():
    params = SafetyCurveParams(equilibrium_gain=1.5, step=0.2)
    assert equilibrium_error([0, 0, 0], [0, 0, 1], [0, 0, 5], params) == pytest.approx(0.3)
    assert equilibrium_error([0, 0, 0], [1, 0, 0], [0, 0, 5], params) == pytest.approx(0.0)
    assert equilibrium_error([1, 1, 1], [1, 1, 1], [0, 0, 5], params) == 0.0  # no move
    assert equilibrium_error([0, 0, 5], [1, 1, 1], [0, 0, 5], params) == 0.0  # at the goal
    with pytest.raises(ValueError, match="one size"):
        equilibrium_error([0, 0], [0, 0, 1], [0, 0, 5])
    with pytest.raises(ValueError, match="lipschitz"):
        SafetyCurveParams(lipschitz=0.5)
    with pytest.raises(ValueError, match="step"):
        SafetyCurveParams(step=0.0)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-5, 5), min_size=8, max_size=8), st.floats(0.1, 2.0), st.floats(0.0, 1.0))
def test_safety_curve_properties_against_a_disc_obstacle(xs, r, d_safe):
    p, q, goal, obstacle = (np.array(xs[i:i + 2]) for i in range(0, 8, 2))
    c = float(np.linalg.norm(p - obstacle)) - r  # exact clearance to a disc obstacle
    dut = safety_curve(p, q, c, safe_distance=d_safe, goal=goal)
    assert 0.0 <= dut.safety_radius <= dut.free_radius + 1e-12
    progress = float((q - p) @ (goal - p))
    if abs(progress) > 1e-9:
        assert np.sign(dut.equilibrium_error) == np.sign(progress)
    if dut.predicted_safe:  # certified: the exact clearance at the prediction exceeds d_safe
        assert float(np.linalg.norm(q - obstacle)) - r > d_safe
    if dut.free_radius == 0.0:
        return  # p itself is outside the safety set: the curve is the point p
    # Every point of the safety circle is in the safety set (closure).
    for angle in np.linspace(0, 2 * np.pi, 8, endpoint=False):
        x = p + dut.safety_radius * np.array([np.cos(angle), np.sin(angle)])
        assert float(np.linalg.norm(x - obstacle)) - r >= d_safe - 1e-9


# --------------------------------------------------------------------------- the governor's rule (ptm_drake.governor)


def test_leave_scale_falls_with_the_leave_probability_and_the_class():
    from ptm_drake.governor import GovernorParams, leave_scale

    params = GovernorParams(free_leave=0.1, stop_leave=0.7, min_scale=0.2, relative_scale=0.5)
    probabilities = np.linspace(0.0, 1.0, 21)
    s = np.array([leave_scale(0, p, params) for p in probabilities])
    assert np.all(np.diff(s) <= 1e-12) and s[0] == 1.0 and s[-1] == pytest.approx(0.2)
    assert leave_scale(0, 0.4, params) == pytest.approx(1.0 - 0.8 * 0.5)  # halfway down the ramp
    assert leave_scale(1, 0.05, params) == pytest.approx(0.5)  # the relatively stable cap


def test_governor_step_stops_requests_once_then_escapes_and_recovers():
    from ptm_drake.governor import GovernorParams, GovernorState, governor_step

    params = GovernorParams(stop_hold=0.25, escape_scale=0.3, ramp_rate=100.0)
    sample = dict(leave_probability=0.02, safety_radius=0.5, equilibrium_error=0.0, move=0.05, params=params)
    state = governor_step(GovernorState(), time=0.0, safety_class=0, predicted_safe=True, **sample)
    assert state.speed_scale == 1.0 and state.requests == 0
    # The prediction leaves the safety set: stop and one request, however long it lasts.
    for k, t in enumerate((0.05, 0.10, 0.15, 0.20)):
        state = governor_step(state, time=t, safety_class=1, predicted_safe=False, **sample)
        assert state.speed_scale == 0.0 and state.requests == 1 and state.in_episode
    # After the hold, still unsafe: follow the new plan at the escape scale, no new request.
    state = governor_step(state, time=0.30, safety_class=2, predicted_safe=False, **sample)
    assert state.speed_scale == pytest.approx(0.3) and state.requests == 1
    # Safe again: the episode ends, the scale rises at most ramp_rate per second.
    slow = governor_step(state, time=0.35, safety_class=0, predicted_safe=True,
                         **{**sample, "params": dataclasses.replace(params, ramp_rate=1.0)})
    assert not slow.in_episode and slow.speed_scale == pytest.approx(0.35)
    state = governor_step(state, time=0.35, safety_class=0, predicted_safe=True, **sample)
    assert not state.in_episode and state.speed_scale == 1.0
    # A second unsafe sample is a new episode: a new request.
    state = governor_step(state, time=0.40, safety_class=2, predicted_safe=True, **sample)
    assert state.speed_scale == 0.0 and state.requests == 2
    assert GovernorState.from_vector(state.vector()) == state


def test_curve_scale_is_one_unless_the_free_radius_binds():
    from ptm_drake.governor import GovernorParams, curve_scale, scaled_limits, scaled_step_max
    from ptm_drake.markov import safety_curve
    from ptm_drake.trajectory import DdrLimits

    params = GovernorParams(limit_floor=0.3)
    p, goal = np.zeros(2), np.array([10.0, 0.0])
    # Straight at the goal, a move of 0.1: k_t = 2 * 0.5 * 1 = 1, the requested reach 1.1.
    for clearance, want in ((5.0, 1.0), (0.2 + 0.55, 0.5), (0.2 + 0.01, 0.3)):
        curve = safety_curve(p, [0.1, 0.0], clearance, safe_distance=0.2, goal=goal)
        assert curve.equilibrium_error == pytest.approx(1.0)
        got = curve_scale(curve.safety_radius, curve.equilibrium_error, 0.1, params)
        assert got == pytest.approx(want)
    assert curve_scale(0.0, 0.0, 0.0, params) == 1.0  # at rest: nothing requested
    assert curve_scale(0.0, -0.3, 0.1, params) == 1.0  # away from the goal, u = 0: nothing requested
    assert curve_scale(0.0, 0.3, 1e-4, params) == 1.0  # a standing robot's noise
    limits = scaled_limits(DdrLimits(v_max=1.0, a_max=0.8), 0.5)
    assert limits.v_max == 0.5 and limits.a_max == 0.8
    assert scaled_step_max(4.0, 0.2, 0.5) == 2.0 and scaled_step_max(4.0, 0.2, 0.01) == 0.2
