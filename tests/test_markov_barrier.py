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
