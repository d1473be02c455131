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
