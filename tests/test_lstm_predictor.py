"""ClassificationLstmPredictor: FixValue + Eval, the buffer, a short simulation, and what the
shipped model says about synthetic robot histories (a transfer, measured, not validated)."""

import time

import numpy as np
import pytest

pytest.importorskip("torch", reason="needs PyTorch, the learning extra")
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from ptm_drake.learning.features import LABELS, expansion_features
from ptm_drake.learning.io import ModelFileError
from ptm_drake.sensors import SensorField
from ptm_drake.systems.lstm_predictor import ClassificationLstmPredictor

GOAL, LOWER, UPPER = [18.0, 10.0], [0.0, 0.0], [20.0, 20.0]


def make(**kw):
    args = dict(goal=GOAL, lower=LOWER, upper=UPPER, step_max=0.2)
    args.update(kw)
    return ClassificationLstmPredictor(**args)


@pytest.fixture(scope="module")
def dut():
    return make()


def step(dut, context, position, clearance):
    """One periodic update with these inputs."""
    dut.GetInputPort("position").FixValue(context, position)
    dut.GetInputPort("clearance").FixValue(context, [clearance])
    context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context))


def run_history(dut, positions, clearances):
    context = dut.CreateDefaultContext()
    out = []
    for p, c in zip(positions, clearances):
        step(dut, context, p, c)
        out.append(np.array(dut.GetOutputPort("class_probabilities").Eval(context)))
    return context, np.array(out)


def test_ports_sizes_and_no_feedthrough(dut):
    assert dut.GetInputPort("position").size() == 2 and dut.GetInputPort("clearance").size() == 1
    assert dut.GetOutputPort("class_probabilities").size() == 3
    assert dut.GetOutputPort("predicted_class").size() == 1
    assert dut.seq_len == 8
    for i in range(dut.num_input_ports()):
        for o in range(dut.num_output_ports()):
            assert not dut.HasDirectFeedthrough(i, o)
    three = make(goal=[1.0, 2.0, 3.0], lower=[0, 0, 0], upper=[5, 5, 5])
    assert three.GetInputPort("position").size() == 3


def test_outputs_before_any_update_need_no_input(dut):
    context = dut.CreateDefaultContext()
    assert np.allclose(dut.GetOutputPort("class_probabilities").Eval(context), 1.0 / 3.0)
    assert dut.GetOutputPort("predicted_class").Eval(context)[0] == -1.0
    assert not np.any(dut.buffer(context))


def test_buffer_holds_one_row_per_update_zero_padded_before(dut):
    context = dut.CreateDefaultContext()
    positions = [[2.0 + 0.2 * k, 10.0] for k in range(11)]
    clearances = [3.0 - 0.1 * k for k in range(11)]
    for k in range(4):
        step(dut, context, positions[k], clearances[k])
    buf = dut.buffer(context)
    assert dut.update_count(context) == 4
    assert not np.any(buf[:4]) and np.all(np.any(buf[4:] != 0, axis=1))
    # Row 4 is the first sample (a zero-length move, like the tree's root); the last is the move 2 -> 3.
    assert buf[4, 9] == 0.0 and buf[4, 4] == 0.0
    expected = expansion_features(np.array(positions[2]), np.array(positions[3]), np.array(GOAL), np.array(LOWER),
                                  np.array(UPPER), radius_near=clearances[2], clearances_new=np.array([clearances[3]]),
                                  covered=True, step_max=0.2, inhibition_band=1.0)
    assert np.array_equal(buf[-1], expected)
    # By hand: a 0.2 step straight at the goal is one step_max of progress; clearances 2.8 and 2.7 over 0.2 clip at 3.
    assert buf[-1, 9] == pytest.approx(1.0) and buf[-1, 4] == pytest.approx(1.0)
    assert buf[-1, 0] == pytest.approx(2.6 / 20) and buf[-1, 5] == 3.0 and buf[-1, 7] == 0.0
    # The ring buffer keeps the last seq_len rows, oldest first.
    for k in range(4, 11):
        step(dut, context, positions[k], clearances[k])
    buf = dut.buffer(context)
    assert np.all(np.any(buf != 0, axis=1))
    assert buf[-1, 0] == pytest.approx(4.0 / 20) and buf[0, 0] == pytest.approx(2.6 / 20)


def test_clearance_features_use_safe_distance_and_sensors():
    sensors = SensorField([[2.0, 10.0]], [0.5])
    dut = make(safe_distance=0.5, inhibition_band=1.0, sensors=sensors, step_max=1.0)
    context = dut.CreateDefaultContext()
    step(dut, context, [2.0, 10.0], 1.0)
    step(dut, context, [3.0, 10.0], 0.8)
    first, last = dut.buffer(context)[-2], dut.buffer(context)[-1]
    assert first[8] == 1.0 and last[8] == 0.0  # covered at (2, 10), a dead zone at (3, 10)
    assert last[5] == pytest.approx(0.3) and last[6] == pytest.approx(0.5)  # (c - d_safe) / step_max
    assert last[7] == pytest.approx(0.7)  # (rho - 0.3) / rho


def test_probabilities_sum_to_one_and_are_deterministic(dut):
    positions = [[4.0 + 0.2 * k, 10.0 + 0.05 * k] for k in range(10)]
    clearances = [2.0] * 10
    _, first = run_history(dut, positions, clearances)
    _, again = run_history(make(), positions, clearances)  # a second system, the same history
    assert np.allclose(first.sum(axis=1), 1.0) and np.all((first >= 0) & (first <= 1))
    assert np.array_equal(first, again)


def test_theta_gates_the_decision():
    positions, clearances = [[4.0 + 0.2 * k, 10.0] for k in range(5)], [2.0] * 5
    strict, loose = make(theta=1.0), make(theta=0.0)
    c_strict, p = run_history(strict, positions, clearances)
    c_loose, _ = run_history(loose, positions, clearances)
    assert p[-1].max() < 1.0
    assert strict.GetOutputPort("predicted_class").Eval(c_strict)[0] == -1.0
    assert loose.GetOutputPort("predicted_class").Eval(c_loose)[0] == float(np.argmax(p[-1]))


def test_bad_model_path_and_bad_arguments(tmp_path):
    with pytest.raises(ModelFileError, match="nowhere.json: model file not found"):
        make(model=tmp_path / "nowhere")
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(ModelFileError, match="broken.json: not valid JSON"):
        make(model=str(tmp_path / "broken"))
    with pytest.raises(ValueError, match="goal must be a finite vector of size 2 or 3"):
        make(goal=[1.0, 2.0, 3.0, 4.0], lower=[0] * 4, upper=[1] * 4)
    with pytest.raises(ValueError, match="lower has size 3, expected 2"):
        make(lower=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="upper must exceed lower"):
        make(upper=[20.0, 0.0])
    with pytest.raises(ValueError, match="step_max"):
        make(step_max=0.0)
    with pytest.raises(ValueError, match="theta"):
        make(theta=1.5)
    with pytest.raises(ValueError, match="sensors are 3-dimensional"):
        make(sensors=SensorField([[1.0, 1.0, 1.0]], [1.0]))


def test_in_a_simulation_one_update_per_period():
    period, speed = 0.2, 1.0
    times = np.array([0.0, 2.0])
    path = PiecewisePolynomial.FirstOrderHold(times, np.array([[4.0, 4.0 + speed * 2.0], [10.0, 10.0]]))
    builder = DiagramBuilder()
    source = builder.AddSystem(TrajectorySource(path))
    clearance = builder.AddSystem(ConstantVectorSource([3.0]))
    dut = builder.AddSystem(make(period=period, step_max=speed * period))
    builder.Connect(source.get_output_port(), dut.GetInputPort("position"))
    builder.Connect(clearance.get_output_port(), dut.GetInputPort("clearance"))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(3 * period + 1e-3)  # updates at t = 0, 0.2, 0.4, 0.6
    context = dut.GetMyContextFromRoot(simulator.get_context())
    assert dut.update_count(context) == 4
    buf = dut.buffer(context)
    assert not np.any(buf[:4])
    assert np.allclose(buf[5:, 9], 1.0) and np.allclose(buf[5:, 0], (4.0 + speed * np.array([0.2, 0.4, 0.6])) / 20)
    assert np.sum(dut.GetOutputPort("class_probabilities").Eval(context)) == pytest.approx(1.0)


def test_synthetic_histories_report_and_cost(capsys):
    """What the shipped model says about robot motion (printed; run with -s). The model was trained
    on planner expansions, so this measures a transfer. Asserted: only the one effect that is there."""
    n, v = 16, 0.2
    obstacle, radius = np.array([10.0, 10.0]), 1.0
    into = np.array([[6.5 + v * k, 10.0] for k in range(n)])
    histories = {
        "to goal, free space": (np.array([[4.0 + v * k, 10.0] for k in range(n)]), np.full(n, 5.0)),
        "into an obstacle": (into, np.linalg.norm(into - obstacle, axis=1) - radius),
        "away from the goal": (np.array([[14.0 - v * k, 10.0] for k in range(n)]), np.full(n, 5.0)),
    }
    results = {}
    for step_max in (0.2, 1.0):
        dut = make(step_max=step_max)
        for name, (positions, clearances) in histories.items():
            _, proba = run_history(dut, positions, clearances)
            results[step_max, name] = proba
    with capsys.disabled():
        print("\nshipped Classification LSTM on synthetic robot histories (P " + " / ".join(LABELS) + ")")
        for (step_max, name), proba in results.items():
            cl = histories[name][1]
            print(f"  step_max {step_max}: {name:20s} after 4 moves {np.round(proba[4], 3)}, "
                  f"after {n - 1} {np.round(proba[-1], 3)} (clearance {cl[-1]:+.2f})")
    for step_max in (0.2, 1.0):
        # Collision gets weight only once the clearance is negative (in contact), none in free space.
        assert results[step_max, "to goal, free space"][:, 2].max() < 0.05
        assert results[step_max, "into an obstacle"][-1, 2] > 0.3

    dut = make()
    context = dut.CreateDefaultContext()
    update, evaluate = [], []
    for k in range(60):
        dut.GetInputPort("position").FixValue(context, [4.0 + v * k % 12, 10.0])
        dut.GetInputPort("clearance").FixValue(context, [3.0])
        t0 = time.perf_counter()
        context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context))
        t1 = time.perf_counter()
        dut.GetOutputPort("class_probabilities").Eval(context)
        dut.GetOutputPort("predicted_class").Eval(context)
        t2 = time.perf_counter()
        update.append(t1 - t0)
        evaluate.append(t2 - t1)
    with capsys.disabled():
        print(f"  cost per period: update {1e3 * np.median(update):.2f} ms, both outputs (one model call) "
              f"{1e3 * np.median(evaluate):.2f} ms (medians of 60)")
    assert np.median(evaluate) < 0.25  # seconds; one 4 x 100 LSTM call is about 2 ms on an idle core


def test_the_next_position_follows_the_lstm_decision_and_counts_the_fallback():
    from ptm_drake.next_position import next_position
    from ptm_drake.systems.lstm_predictor import RobotNextPosition

    state = [1.0, 2.0, 0.0, 0.5, 0.0, 0.0]
    reference = [1.1, 2.0, np.pi / 2, 1.0, 0.0]
    assert np.allclose(next_position(0, state, reference, 0.1)[0], [1.1, 2.1])  # on the plan
    assert np.allclose(next_position(1, state, reference, 0.1)[0], [1.05, 2.0])  # its own motion
    assert np.allclose(next_position(2, state, reference, 0.1)[0], [1.0, 2.0])  # stays
    p, source = next_position(-1, state, reference, 0.1)
    assert np.allclose(p, [1.05, 2.0]) and source == 3  # fallback: constant velocity
    dut = RobotNextPosition(dt=0.1, period=0.05)
    context = dut.CreateDefaultContext()
    dut.GetInputPort("base_state").FixValue(context, state)
    dut.GetInputPort("base_reference").FixValue(context, reference)
    dut.GetInputPort("predicted_class").FixValue(context, [-1.0])
    simulator = Simulator(dut, context)
    simulator.AdvanceTo(0.12)  # updates at 0, 0.05, 0.1
    dut.GetInputPort("predicted_class").FixValue(context, [0.0])
    assert np.allclose(dut.GetOutputPort("predicted_position").Eval(context), [1.1, 2.1])
    simulator.AdvanceTo(0.16)
    assert dut.GetOutputPort("source_counts").Eval(context).tolist() == [1.0, 0.0, 0.0, 3.0]


def test_in_the_closed_loop_the_monitor_predicts_from_the_lstm():
    import dataclasses

    from conftest import ROOM
    from ptm_drake.scenario import parse_scenario
    from ptm_drake.systems.closed_loop import SimulationConfig, build_closed_loop, simulate

    config = dataclasses.replace(SimulationConfig(), duration=2.0, map_resolution=0.1)
    result = simulate(build_closed_loop(parse_scenario(ROOM, "room"), config=config), progress=False)
    counts = result.next_position_sources
    assert set(counts) == {"toward_goal", "dead_end", "collision", "fallback"}
    assert sum(counts.values()) == round(2.0 / config.monitor_period)  # one per monitor period (not t = 2 s)
