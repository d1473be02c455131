"""LeafSystems of systems/safety.py: FixValue + Eval, and a short simulation."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from ptm_drake.markov import MarkovSafetyParams
from ptm_drake.systems.safety import MarkovSafetyMonitorSystem


def test_monitor_outputs_before_any_update():
    dut = MarkovSafetyMonitorSystem(params=MarkovSafetyParams(prior=1.0))
    context = dut.CreateDefaultContext()
    dut.GetInputPort("clearance").FixValue(context, [3.0])
    assert dut.GetOutputPort("safety_class").Eval(context)[0] == -1.0
    assert np.allclose(dut.GetOutputPort("transition_matrix").Eval(context), 1.0 / 3.0)
    assert dut.GetOutputPort("leave_probability").Eval(context)[0] == pytest.approx(1.0 / 3.0)


def test_monitor_in_a_simulation_learns_that_it_stays_safe():
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantVectorSource([2.5]))  # always absolutely stable
    monitor = builder.AddSystem(MarkovSafetyMonitorSystem(params=MarkovSafetyParams(prior=1.0, forgetting=1.0),
                                                          period=0.1))
    builder.Connect(source.get_output_port(), monitor.GetInputPort("clearance"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(2.0)
    context = monitor.GetMyContextFromRoot(simulator.get_context())
    assert monitor.GetOutputPort("safety_class").Eval(context)[0] == 0.0
    pr = np.asarray(monitor.GetOutputPort("transition_matrix").Eval(context)).reshape(3, 3)
    assert pr[0, 0] > 0.85 and np.allclose(pr.sum(axis=1), 1.0)
    assert monitor.GetOutputPort("leave_probability").Eval(context)[0] < 0.1


def test_monitor_safety_curve_outputs_hand_computed():
    dut = MarkovSafetyMonitorSystem(params=MarkovSafetyParams(safe_distance=0.5), goal=[10.0, 0.0])
    context = dut.CreateDefaultContext()
    dut.GetInputPort("clearance").FixValue(context, [3.0])
    dut.GetInputPort("position").FixValue(context, [0.0, 0.0])
    dut.GetInputPort("predicted_position").FixValue(context, [0.3, 0.4])
    # k_t = 2 * 0.5 * cos = 0.6; R = min(0.5 + 0.6, 3 - 0.5); the move 0.5 < 2.5 is certified.
    assert dut.GetOutputPort("equilibrium_error").Eval(context)[0] == pytest.approx(0.6)
    assert dut.GetOutputPort("safety_radius").Eval(context)[0] == pytest.approx(1.1)
    assert dut.GetOutputPort("predicted_safe").Eval(context)[0] == 1.0
    dut.GetInputPort("clearance").FixValue(context, [0.8])  # free radius 0.3 caps R
    assert dut.GetOutputPort("safety_radius").Eval(context)[0] == pytest.approx(0.3)
    assert dut.GetOutputPort("predicted_safe").Eval(context)[0] == 0.0
    dut.GetInputPort("predicted_position").FixValue(context, [-0.3, 0.4])  # deviates: k_t = -0.6
    assert dut.GetOutputPort("equilibrium_error").Eval(context)[0] == pytest.approx(-0.6)
    assert dut.GetOutputPort("safety_radius").Eval(context)[0] == 0.0


def test_monitor_3d_ports_and_which_inputs_each_output_needs():
    dut = MarkovSafetyMonitorSystem(goal=[0.0, 0.0, 5.0])
    assert dut.GetInputPort("position").size() == 3 and dut.GetInputPort("predicted_position").size() == 3
    for name in ("safety_radius", "equilibrium_error", "predicted_safe", "safety_class"):
        assert dut.GetOutputPort(name).size() == 1
    context = dut.CreateDefaultContext()
    # The Markov outputs are functions of the state: nothing needs to be connected.
    assert dut.GetOutputPort("safety_class").Eval(context)[0] == -1.0
    assert dut.GetOutputPort("transition_matrix").Eval(context).size == 9
    dut.GetInputPort("position").FixValue(context, [0.0, 0.0, 0.0])
    dut.GetInputPort("predicted_position").FixValue(context, [0.0, 0.0, 0.2])
    assert dut.GetOutputPort("equilibrium_error").Eval(context)[0] == pytest.approx(1.0)  # needs no clearance
    with pytest.raises(RuntimeError, match="clearance"):
        dut.GetOutputPort("safety_radius").Eval(context)
    # Feedthrough as declared: position reaches only the curve outputs.
    pos, clr = dut.GetInputPort("position").get_index(), dut.GetInputPort("clearance").get_index()
    assert not dut.HasDirectFeedthrough(pos, dut.GetOutputPort("safety_class").get_index())
    assert not dut.HasDirectFeedthrough(clr, dut.GetOutputPort("leave_probability").get_index())
    assert dut.HasDirectFeedthrough(pos, dut.GetOutputPort("safety_radius").get_index())
    assert not dut.HasDirectFeedthrough(clr, dut.GetOutputPort("equilibrium_error").get_index())


def test_monitor_without_goal_and_bad_dims():
    dut = MarkovSafetyMonitorSystem()
    assert dut.GetInputPort("position").size() == 2
    context = dut.CreateDefaultContext()
    dut.GetInputPort("clearance").FixValue(context, [3.0])
    dut.GetInputPort("position").FixValue(context, [1.0, 1.0])
    dut.GetInputPort("predicted_position").FixValue(context, [1.0, 1.2])
    assert dut.GetOutputPort("equilibrium_error").Eval(context)[0] == 0.0
    assert dut.GetOutputPort("safety_radius").Eval(context)[0] == pytest.approx(0.2)
    with pytest.raises(ValueError, match="goal"):
        MarkovSafetyMonitorSystem(goal=[1.0, 2.0, 3.0, 4.0])
    with pytest.raises(ValueError, match="dim"):
        MarkovSafetyMonitorSystem(goal=[1.0, 2.0], dim=3)
    with pytest.raises(ValueError, match="dim"):
        MarkovSafetyMonitorSystem(dim=4)


def test_monitor_curve_in_a_simulation():
    builder = DiagramBuilder()
    clearance = builder.AddSystem(ConstantVectorSource([1.0]))
    position = builder.AddSystem(ConstantVectorSource([2.0, 2.0]))
    predicted = builder.AddSystem(ConstantVectorSource([2.1, 2.0]))
    monitor = builder.AddSystem(MarkovSafetyMonitorSystem(params=MarkovSafetyParams(safe_distance=0.5, margin=1.0),
                                                          goal=[12.0, 2.0], period=0.1))
    builder.Connect(clearance.get_output_port(), monitor.GetInputPort("clearance"))
    builder.Connect(position.get_output_port(), monitor.GetInputPort("position"))
    builder.Connect(predicted.get_output_port(), monitor.GetInputPort("predicted_position"))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(0.55)
    context = monitor.GetMyContextFromRoot(simulator.get_context())
    assert monitor.GetOutputPort("safety_class").Eval(context)[0] == 1.0  # 0.5 < c <= 1.5
    # k_t = 1.0, R = min(0.1 + 1.0, 1.0 - 0.5) = 0.5; the move 0.1 < 0.5 is certified.
    assert monitor.GetOutputPort("safety_radius").Eval(context)[0] == pytest.approx(0.5)
    assert monitor.GetOutputPort("predicted_safe").Eval(context)[0] == 1.0


# --------------------------------------------------------------------------- the governor (systems/governor.py)


def _governor_inputs(dut, context, *, safety_class, leave, safe=1.0, radius=0.5, k=0.0, move=0.05):
    values = {"safety_class": [safety_class], "leave_probability": [leave], "predicted_safe": [safe],
              "safety_radius": [radius], "equilibrium_error": [k], "position": [0.0, 0.0],
              "predicted_position": [move, 0.0]}
    for name, value in values.items():
        dut.GetInputPort(name).FixValue(context, value)


def test_governor_outputs_before_any_update_read_no_input():
    from ptm_drake.systems.governor import SafetyGovernorSystem

    dut = SafetyGovernorSystem()
    context = dut.CreateDefaultContext()
    assert dut.GetOutputPort("speed_scale").Eval(context)[0] == 1.0
    assert dut.GetOutputPort("replan_request").Eval(context)[0] == 0.0
    assert dut.GetOutputPort("limit_scale").Eval(context)[0] == 1.0


def test_governor_speed_scale_falls_as_the_leave_probability_rises():
    from ptm_drake.governor import GovernorParams, leave_scale
    from ptm_drake.systems.governor import SafetyGovernorSystem

    dut = SafetyGovernorSystem(params=GovernorParams(ramp_rate=100.0))
    scales = []
    for leave in (0.05, 0.2, 0.4, 0.6, 0.9):
        context = dut.CreateDefaultContext()
        _governor_inputs(dut, context, safety_class=1, leave=leave)
        Simulator(dut, context).AdvanceTo(0.01)  # the update at t = 0
        scales.append(dut.GetOutputPort("speed_scale").Eval(context)[0])
        assert scales[-1] == pytest.approx(leave_scale(1, leave, GovernorParams()))
        assert dut.GetOutputPort("replan_request").Eval(context)[0] == 0.0
    assert all(a > b for a, b in zip(scales, scales[1:]))
    assert scales[0] < 1.0  # relatively stable: capped
    context = dut.CreateDefaultContext()
    _governor_inputs(dut, context, safety_class=0, leave=0.02)
    Simulator(dut, context).AdvanceTo(0.01)
    assert dut.GetOutputPort("speed_scale").Eval(context)[0] == 1.0  # absolutely stable, leaving unlikely


def test_governor_stops_and_requests_a_replan_when_it_predicts_unsafe():
    from ptm_drake.governor import GovernorParams
    from ptm_drake.systems.governor import SafetyGovernorSystem

    dut = SafetyGovernorSystem(params=GovernorParams(stop_hold=0.25, escape_scale=0.3), period=0.05)
    context = dut.CreateDefaultContext()
    _governor_inputs(dut, context, safety_class=0, leave=0.02)
    simulator = Simulator(dut, context)
    simulator.AdvanceTo(0.12)
    assert dut.GetOutputPort("speed_scale").Eval(context)[0] == 1.0
    _governor_inputs(dut, context, safety_class=1, leave=0.3, safe=0.0)  # the prediction leaves the safety set
    simulator.AdvanceTo(0.17)
    assert dut.GetOutputPort("speed_scale").Eval(context)[0] == 0.0
    assert dut.GetOutputPort("replan_request").Eval(context)[0] == 1.0
    simulator.AdvanceTo(0.37)  # still stopped within the hold, one request only
    assert dut.GetOutputPort("speed_scale").Eval(context)[0] == 0.0
    assert dut.GetOutputPort("replan_request").Eval(context)[0] == 1.0
    simulator.AdvanceTo(0.47)  # the hold is over: up (at ramp_rate 1 / s) to the escape scale
    assert 0.0 < dut.GetOutputPort("speed_scale").Eval(context)[0] < 0.3
    simulator.AdvanceTo(0.77)
    assert dut.GetOutputPort("speed_scale").Eval(context)[0] == pytest.approx(0.3)
    _governor_inputs(dut, context, safety_class=2, leave=0.5, safe=1.0)  # unstable class: same episode
    simulator.AdvanceTo(0.82)
    assert dut.GetOutputPort("replan_request").Eval(context)[0] == 1.0
    assert dut.governor_state(context).in_episode


def test_governor_limit_scale_follows_the_safety_boundary_curve():
    from ptm_drake.systems.governor import SafetyGovernorSystem

    dut = SafetyGovernorSystem()
    context = dut.CreateDefaultContext()
    # Requested reach |p_pred - p| + k_t = 0.1 + 0.3 = 0.4, the curve capped at R(t) = 0.2 by the clearance.
    _governor_inputs(dut, context, safety_class=1, leave=0.1, radius=0.2, k=0.3, move=0.1)
    simulator = Simulator(dut, context)
    simulator.AdvanceTo(0.01)
    assert dut.GetOutputPort("limit_scale").Eval(context)[0] == pytest.approx(0.5)
    _governor_inputs(dut, context, safety_class=1, leave=0.1, radius=0.0, k=0.0, move=0.0)  # at rest
    simulator.AdvanceTo(0.06)
    assert dut.GetOutputPort("limit_scale").Eval(context)[0] == 1.0  # nothing requested
