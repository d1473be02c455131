"""LeafSystems of systems/safety.py: FixValue + Eval, and a short simulation."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from ptm_drake.barrier import barrier_penalty
from ptm_drake.markov import MarkovSafetyParams
from systems.safety import BarrierPenaltySystem, MarkovSafetyMonitorSystem


def test_barrier_penalty_system_matches_the_algorithm():
    dut = BarrierPenaltySystem(num_positions=2, num_obstacles=2, safe_distance=1.0, gain=5.0)
    context = dut.CreateDefaultContext()
    points = np.array([[0.0, 0.0], [3.0, 3.0]])
    q = np.array([0.3, -0.4])
    dut.GetInputPort("configuration").FixValue(context, q)
    dut.GetInputPort("obstacle_points").FixValue(context, points.ravel())
    force = dut.GetOutputPort("penalty_force").Eval(context)
    assert np.allclose(force, barrier_penalty(q, points, 1.0, 5.0))
    assert np.allclose(force, 5.0 * -2.0 * q)


def test_barrier_penalty_system_rejects_bad_arguments():
    with pytest.raises(ValueError):
        BarrierPenaltySystem(num_positions=2, num_obstacles=1, safe_distance=0.0, gain=1.0)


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
