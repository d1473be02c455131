"""The closed loop (systems/closed_loop.py) and the IRPA planner system, on small scenarios."""

import dataclasses

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from conftest import ROOM, needs_torch
from ptm_drake.scenario import parse_scenario
from ptm_drake.sensors import FREE, OCCUPIED, OccupancyGrid, SensorField
from ptm_drake.systems.closed_loop import SimulationConfig, build_closed_loop, simulate
from ptm_drake.systems.irpa_planner import IrpaPlannerConfig, IrpaPlannerSystem



def _config(**kw):
    return dataclasses.replace(SimulationConfig(), **{"duration": 30.0, "map_resolution": 0.1, **kw})


@needs_torch  # the default SimulationConfig runs the LSTM predictor
def test_closed_loop_reaches_the_goal_without_touching_anything():
    scenario = parse_scenario(ROOM, "room")
    dut = build_closed_loop(scenario, config=_config())
    result = simulate(dut, progress=False)
    assert result.reached and result.final_distance_to_goal <= 0.3 + 0.05
    assert result.min_signed_distance > 0.0
    assert result.replans >= 1 and result.sim_time < 30.0
    # The base moved along its heading (the DDR constraint, through the traction model).
    log = result.base_log
    moving = np.hypot(log[:, 4], log[:, 5]) > 0.2
    lateral = -np.sin(log[moving, 3]) * log[moving, 4] + np.cos(log[moving, 3]) * log[moving, 5]
    assert np.abs(lateral).max() < 0.02
    # The measured clearance log and the running minimum agree.
    assert result.distance_log[:, 1].min() >= result.min_signed_distance - 1e-9
    assert abs(sum(result.safety_class_share) - 1.0) < 1e-9


@needs_torch
def test_same_seed_same_run():
    scenario = parse_scenario(ROOM, "room")
    runs = [simulate(build_closed_loop(scenario, config=_config(duration=4.0, seed=3)), progress=False)
            for _ in range(2)]
    assert np.array_equal(runs[0].base_log, runs[1].base_log)
    assert [e.path_length for e in runs[0].events] == [e.path_length for e in runs[1].events]


def _planner(**kw):
    grid = OccupancyGrid(np.zeros(2), 0.1, (80, 60), np.ones((80, 60), dtype=bool))
    cfg = IrpaPlannerConfig(**kw)
    dut = IrpaPlannerSystem(grid=grid, goal=[7.0, 4.5], config=cfg,
                            sensors=SensorField(np.zeros((0, 2)), np.zeros(0)), start_pose=(1.0, 1.0, 0.0))
    return dut, grid


def test_planner_system_plans_then_replans_when_the_map_blocks_its_path():
    dut, grid = _planner()
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    free = np.full(grid.shape, FREE, dtype=np.int8)
    dut.GetInputPort("occupancy_map").FixValue(context, free)
    dut.GetInputPort("base_state").FixValue(context, [1.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    ref0 = dut.GetOutputPort("base_reference").Eval(context)
    assert np.allclose(ref0, [1, 1, 0, 0, 0])  # the held start pose before the first plan
    simulator.AdvanceTo(0.1)
    assert dut.GetOutputPort("replan_count").Eval(context)[0] == 1
    state = dut.GetOutputPort("planner_state").Eval(context)
    first = state.trajectory
    mid = np.array([a for a in first.at(0.5 * first.duration)][:2]).ravel()
    # A wall appears across the middle of the current trajectory: the next check replans around it.
    blocked = free.copy()
    i, j = (mid / 0.1).astype(int)
    blocked[max(0, i - 3):i + 4, max(0, j - 12):j + 13] = OCCUPIED
    dut.GetInputPort("occupancy_map").FixValue(context, blocked)
    simulator.AdvanceTo(0.3)
    state = dut.GetOutputPort("planner_state").Eval(context)
    assert dut.GetOutputPort("replan_count").Eval(context)[0] == 2
    assert state.events[-1].reason == "blocked"
    from ptm_drake.occupancy import OccupancyDistanceField

    field = OccupancyDistanceField(blocked, grid)
    pts = state.trajectory.points_after(0.0, 0.05)
    assert field.distance(pts).min() > 0.45 + 0.2  # robot radius + d_safe of the default config
    assert np.allclose(dut.GetOutputPort("arm_reference").Eval(context), [0.0, -1.0, 2.6, 0.0, 0.0, 0.0])


def _first_plan_length(**kw) -> float:
    dut, grid = _planner(**kw)
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    free = np.full(grid.shape, FREE, dtype=np.int8)
    free[30:40, 0:45] = OCCUPIED  # a wall with a gap at the top: the raw RRT-Connect path zigzags
    dut.GetInputPort("occupancy_map").FixValue(context, free)
    dut.GetInputPort("base_state").FixValue(context, [1.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    simulator.AdvanceTo(0.1)
    (event,) = dut.GetOutputPort("planner_state").Eval(context).events
    assert event.status == "exact_solution"
    return event.path_length


def test_the_common_simplifier_shortens_a_baseline_path_in_the_loop():
    raw = _first_plan_length(planner="rrt_connect", seed=4)
    simplified = _first_plan_length(planner="rrt_connect", seed=4, simplify=True)
    assert simplified < 0.95 * raw


def test_planner_system_holds_when_the_goal_is_walled_off():
    dut, grid = _planner(max_iterations=400)
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    walled = np.full(grid.shape, FREE, dtype=np.int8)
    walled[55:, 35:] = OCCUPIED
    walled[65:75, 45:55] = FREE
    walled[70, 50] = FREE
    dut.GetInputPort("occupancy_map").FixValue(context, walled)
    dut.GetInputPort("base_state").FixValue(context, [1.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    simulator.AdvanceTo(0.1)
    state = dut.GetOutputPort("planner_state").Eval(context)
    assert state.trajectory is None and state.failures == 1 and state.replans == 0
    assert np.allclose(dut.GetOutputPort("base_reference").Eval(context), [1, 1, 0, 0, 0])


def test_bad_config_is_rejected_with_the_field_named():
    with pytest.raises(ValueError, match="period"):
        IrpaPlannerConfig(period=0.0)
    with pytest.raises(ValueError, match="max_iterations"):
        IrpaPlannerConfig(max_iterations=0)
    with pytest.raises(ValueError, match="time_limit"):
        IrpaPlannerConfig(time_limit=float("inf"))
    with pytest.raises(ValueError, match="no option"):
        IrpaPlannerConfig(planner_options=(("stepp", 0.2),))
    with pytest.raises(ValueError, match="map_checker must be one of boxes, field, got 'grid'"):
        IrpaPlannerConfig(map_checker="grid")
    with pytest.raises(ValueError, match="map_resolution"):
        SimulationConfig(map_resolution=-1.0)


def test_a_plan_that_starts_near_an_obstacle_is_kept_and_later_restored():
    """The start is closer to a wall than the inflation: the plan uses the smaller
    inflation, is not rejected by the next check, and is replanned with the full
    inflation once the base is clear (moved there by hand: no deviation replans)."""
    dut, grid = _planner(deviation_limit=100.0)
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    occ = np.full(grid.shape, FREE, dtype=np.int8)
    occ[:, :4] = OCCUPIED  # a wall along y in [0, 0.4]: the start (1, 1) is 0.6 m from it
    dut.GetInputPort("occupancy_map").FixValue(context, occ)
    dut.GetInputPort("base_state").FixValue(context, [1.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    simulator.AdvanceTo(0.5)  # checks at 0.002, 0.202, 0.402
    state = dut.GetOutputPort("planner_state").Eval(context)
    assert state.replans == 1 and state.inflation < IrpaPlannerConfig().inflation
    dut.GetInputPort("base_state").FixValue(context, [2.0, 3.0, 0.8, 0.0, 0.0, 0.0])  # clear of the wall
    simulator.AdvanceTo(0.7)
    state = dut.GetOutputPort("planner_state").Eval(context)
    assert state.replans == 2 and state.events[-1].reason == "restore_inflation"
    assert state.inflation > IrpaPlannerConfig().inflation


@pytest.mark.parametrize("refine", [True, False])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_an_accepted_plan_keeps_its_inflation_on_the_map_it_was_planned_on(refine, seed):
    # Clutter around the route, and a start near a wall (the reduced-inflation case).
    from ptm_drake.occupancy import OccupancyDistanceField

    rng = np.random.default_rng(seed)
    dut, grid = _planner(refine=refine, seed=seed, deviation_limit=100.0)
    occ = np.full(grid.shape, FREE, dtype=np.int8)
    occ[:, :4] = OCCUPIED
    for _ in range(4):
        i, j = rng.integers(20, 60), rng.integers(15, 50)
        occ[i:i + rng.integers(2, 5), j:j + rng.integers(2, 5)] = OCCUPIED
    occ[5:15, 5:15] = FREE  # the start (1, 1) and its surroundings
    occ[65:75, 40:50] = FREE  # the goal (7, 4.5)
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    dut.GetInputPort("occupancy_map").FixValue(context, occ)
    dut.GetInputPort("base_state").FixValue(context, [1.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    simulator.AdvanceTo(0.1)
    state = dut.GetOutputPort("planner_state").Eval(context)
    assert state.trajectory is not None, state.events
    field = OccupancyDistanceField(occ, grid)
    # Independent of the acceptance check: points 2 mm apart along the driven curve.
    _, pts = state.trajectory.sample(0.002)
    assert field.distance(pts).min() > state.inflation - 1e-9


def test_fillets_that_would_cut_into_the_inflation_give_way_to_close_fillets_then_the_polyline():
    # A polyline that passes over a box's corner just outside the inflation and turns
    # down by 0.3 rad there: a fillet at that corner cuts towards the box.
    from ptm_drake.occupancy import OccupancyDistanceField
    from ptm_drake.systems.irpa_planner import FILLET_TOLERANCE
    from ptm_drake.trajectory import BaseTrajectory

    dut, grid = _planner(refine=False, plan_margin=0.0)
    occ = np.full(grid.shape, FREE, dtype=np.int8)
    occ[30:41, 20:31] = OCCUPIED  # the box [3.0, 4.1] x [2.0, 3.1]
    field = OccupancyDistanceField(occ, grid)
    inflation = 0.5
    lower, upper = np.full(2, 0.45), np.array([7.55, 5.55])

    def corner_path(phi):
        # The two legs are tangent to the circle of radius r0 about the corner C: the
        # first one horizontal, the second turned down by phi; they meet at the vertex.
        corner, r0 = np.array([4.1, 3.1]), inflation + 0.001
        vertex = corner + r0 / np.cos(phi / 2) * np.array([np.sin(phi / 2), np.cos(phi / 2)])
        return np.vstack([[1.5, corner[1] + r0], vertex, vertex + 2.0 * np.array([np.cos(phi), -np.sin(phi)])])

    path = corner_path(0.3)
    traj, keep, status, _ = dut._trajectory(path, np.r_[path[0], 0.0], 0.0, field, None, inflation, lower, upper)
    # The quarter-margin fillet cuts in; one within FILLET_TOLERANCE keeps that much less.
    assert status == "off_close_fillets"
    assert keep == pytest.approx(inflation - FILLET_TOLERANCE)
    _, pts = traj.sample(0.002)
    assert field.distance(pts).min() > keep - 1e-9
    filleted = BaseTrajectory(path, IrpaPlannerConfig().limits, start_heading=0.0, max_deviation=0.01)
    assert field.distance(filleted.sample(0.002)[1]).min() < inflation
    # It drives through the corner; the polyline stops there to turn.
    polyline = BaseTrajectory(path, IrpaPlannerConfig().limits, start_heading=0.0, max_deviation=0.0)
    assert traj.duration < polyline.duration - 0.5
    # A hairpin round the corner: a fillet within the tolerance is too tight for the check's
    # samples (its sagitta bound), and the polyline is taken, keeping the inflation.
    path = corner_path(2.8)
    traj, keep, status, _ = dut._trajectory(path, np.r_[path[0], 0.0], 0.0, field, None, inflation, lower, upper)
    assert status == "off_polyline" and keep == pytest.approx(inflation)
    assert field.distance(traj.sample(0.002)[1]).min() > keep - 1e-9


@needs_torch
def test_same_seed_same_run_on_a_busy_machine():
    # Replans are bounded by iterations, not by the clock: two processes burning both
    # cores change the wall-clock time of the second run, and nothing else.
    import subprocess
    import sys

    scenario = parse_scenario(ROOM, "room")
    idle = simulate(build_closed_loop(scenario, config=_config(duration=4.0, seed=5)), progress=False)
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        busy = simulate(build_closed_loop(scenario, config=_config(duration=4.0, seed=5)), progress=False)
    finally:
        for p in burners:
            p.kill()
            p.wait()
    assert idle.replans >= 1
    assert np.array_equal(idle.base_log, busy.base_log)
    assert [(e.reason, e.status, e.path_length, e.refined_length) for e in idle.events] == \
        [(e.reason, e.status, e.path_length, e.refined_length) for e in busy.events]


def test_a_known_map_makes_the_first_plan_a_real_plan():
    # Start and goal on either side of the circle at (4, 3): with the static obstacles known
    # the first plan goes round it; knowing nothing, it is the straight line through it.
    room = {**ROOM, "start": [1, 3], "goal": [9, 5], "sensors": [{"position": [9, 5], "radius": 1.0}]}
    scenario = parse_scenario(room, "room")
    plans = {}
    for known in (True, False):
        loop = build_closed_loop(scenario, config=_config(known_map=known, duration=0.5, predictor=False,
                                                          onboard_sensor_radius=0.0))
        context = loop.diagram.CreateDefaultContext()
        initial = loop.sensor_map.GetOutputPort("occupancy_map").Eval(loop.sensor_map.GetMyContextFromRoot(context))
        centre = loop.sensor_map.grid.index_of(np.array([4.0, 3.0]))
        assert (initial[centre] == OCCUPIED) == known
        plans[known] = simulate(loop, progress=False).planned_length
    straight = float(np.hypot(8.0, 2.0))
    assert plans[False] == pytest.approx(straight, abs=1e-3)  # the start is the base pose, as simulated
    assert plans[True] > straight + 0.1


# A moving obstacle crosses the straight route from (1, 3) to (9, 3) at x = 4 (downwards at 0.3 m/s).
CROSSING = {"name": "crossing", "dim": 2, "bounds": [[0, 10], [0, 6]], "start": [1, 3], "goal": [9, 3],
            "goal_tolerance": 0.3, "safe_distance": 0.1, "obstacles": [],
            "dynamic_obstacles": [{"type": "circle", "center": [4.0, 5.0], "radius": 0.4, "velocity": [0.0, -0.3]}],
            "sensors": [{"position": [5, 3], "radius": 1.0}]}


def test_the_monitor_acting_slows_the_robot_and_keeps_it_farther_from_a_crossing_obstacle():
    # One scene, where it helps (docs/markov.md, "The monitor acts, measured": with a faster
    # obstacle that comes at the robot, its stop makes things worse). The test shows that the
    # switch changes what the robot does, in the direction the design intends here.
    scenario = parse_scenario(CROSSING, "crossing")
    runs = {acts: simulate(build_closed_loop(scenario, config=_config(duration=7.0, predictor=False,
                                                                      monitor_acts=acts)), progress=False)
            for acts in (True, False)}
    on, off = runs[True], runs[False]
    # Off: the monitor only logs (no governor, no speed scale); on: it slowed the robot down.
    assert np.isnan(off.mean_speed_scale) and off.monitor_replans == 0
    assert on.mean_speed_scale < 0.95
    assert on.driven_length < off.driven_length - 0.5
    assert on.min_signed_distance > off.min_signed_distance + 0.02
    assert not np.array_equal(on.base_log[:, 1:3], off.base_log[: len(on.base_log), 1:3])


def test_the_governed_planner_follows_its_trajectory_at_the_speed_scale():
    # The trajectory's parameter advances at the speed_scale input's rate: at s = 0.5 the reference
    # at time t is the ungoverned reference at t / 2, with half its speed.
    dut, grid = _planner()
    governed = IrpaPlannerSystem(grid=grid, goal=[7.0, 4.5], config=IrpaPlannerConfig(),
                                 sensors=SensorField(np.zeros((0, 2)), np.zeros(0)), start_pose=(1.0, 1.0, 0.0),
                                 clock_period=0.05)
    free = np.full(grid.shape, FREE, dtype=np.int8)
    refs = {}
    for name, system, extra in (("wall", dut, {}), ("half", governed, {"speed_scale": [0.5], "replan_request": [0.0],
                                                                      "limit_scale": [1.0]})):
        simulator = Simulator(system)
        context = simulator.get_mutable_context()
        system.GetInputPort("occupancy_map").FixValue(context, free)
        system.GetInputPort("base_state").FixValue(context, [1.0, 1.0, 0.0, 0.0, 0.0, 0.0])
        for port, value in extra.items():
            system.GetInputPort(port).FixValue(context, value)
        simulator.AdvanceTo(1.05)  # the clock reads s = 0.5 at t = 0, the first plan is made at 0.002
        refs[name] = (system.GetOutputPort("base_reference").Eval(context),
                      system.GetOutputPort("planner_state").Eval(context))
    ref_half, state_half = refs["half"]
    trajectory = state_half.trajectory
    assert refs["wall"][1].trajectory.length == pytest.approx(trajectory.length)  # the same plan
    tau = 0.5 * (1.05 - 0.002)
    want = np.array(trajectory.at_scalar(tau))
    assert np.allclose(ref_half[:3], want[:3]) and np.allclose(ref_half[3:], 0.5 * want[3:])
    # A replan request: the next check replans with the reason "monitor", once.
    context = governed.CreateDefaultContext()
    governed.GetInputPort("occupancy_map").FixValue(context, free)
    governed.GetInputPort("base_state").FixValue(context, [1.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    governed.GetInputPort("speed_scale").FixValue(context, [0.0])
    governed.GetInputPort("limit_scale").FixValue(context, [0.5])
    governed.GetInputPort("replan_request").FixValue(context, [0.0])
    simulator = Simulator(governed, context)
    simulator.AdvanceTo(0.1)
    governed.GetInputPort("replan_request").FixValue(context, [1.0])
    simulator.AdvanceTo(0.7)
    state = governed.GetOutputPort("planner_state").Eval(context)
    assert [e.reason for e in state.events] == ["no_trajectory", "monitor"]
    # The monitor's limit scale halved the replan's speed limit.
    assert state.trajectory.limit_maxima()["v"] <= 0.5 * IrpaPlannerConfig().limits.v_max + 1e-9


def _governed_planner(grid):
    return IrpaPlannerSystem(grid=grid, goal=[7.0, 4.5], config=IrpaPlannerConfig(),
                             sensors=SensorField(np.zeros((0, 2)), np.zeros(0)), start_pose=(1.0, 1.0, 0.0),
                             clock_period=0.05)


def test_a_slow_plan_is_planned_again_when_the_limit_scale_is_back_and_a_failed_monitor_replan_keeps_the_plan():
    _, grid = _planner()
    dut = _governed_planner(grid)
    context = dut.CreateDefaultContext()
    free = np.full(grid.shape, FREE, dtype=np.int8)
    inputs = {"occupancy_map": free, "base_state": [1.0, 1.0, 0.0, 0.0, 0.0, 0.0], "speed_scale": [1.0],
              "replan_request": [0.0], "limit_scale": [0.5]}
    for port, value in inputs.items():
        dut.GetInputPort(port).FixValue(context, value)
    simulator = Simulator(dut, context)
    simulator.AdvanceTo(0.1)
    slow = dut.GetOutputPort("planner_state").Eval(context).trajectory
    assert slow.limit_maxima()["v"] <= 0.5 * IrpaPlannerConfig().limits.v_max + 1e-9
    dut.GetInputPort("limit_scale").FixValue(context, [1.0])
    simulator.AdvanceTo(0.3)
    state = dut.GetOutputPort("planner_state").Eval(context)
    assert [e.reason for e in state.events] == ["no_trajectory", "restore_limits"]
    assert state.trajectory.limit_maxima()["v"] > 0.5 * IrpaPlannerConfig().limits.v_max + 0.1
    simulator.AdvanceTo(0.5)  # restored: no more replans
    assert len(dut.GetOutputPort("planner_state").Eval(context).events) == 2
    # An obstacle right next to the robot: the monitor's replan cannot start, the plan is kept.
    kept = dut.GetOutputPort("planner_state").Eval(context).trajectory
    boxed = free.copy()
    boxed[11:14, 8:13] = OCCUPIED  # x in [1.1, 1.4], y in [0.8, 1.3]: 0.1 m from the base's centre
    dut.GetInputPort("occupancy_map").FixValue(context, boxed)
    dut.GetInputPort("replan_request").FixValue(context, [1.0])
    simulator.AdvanceTo(0.65)
    state = dut.GetOutputPort("planner_state").Eval(context)
    assert state.events[-1].reason == "monitor" and state.events[-1].status == "invalid_start"
    assert state.trajectory is kept and state.failures == 1


def test_the_predictive_loop_reaches_the_goal_and_plans_with_the_prediction():
    scenario = parse_scenario(ROOM, "room")
    result = simulate(build_closed_loop(scenario, config=_config(predictor=False, predict_obstacles=True)),
                      progress=False)
    assert result.reached and result.min_signed_distance > 0.0
    # Every plan went through the time-indexed check (its label says what it found).
    assert result.events and all(e.prediction for e in result.events if e.status == "exact_solution")


def test_predict_obstacles_is_a_config_switch(tmp_path):
    path = tmp_path / "sim.yaml"
    path.write_text("predict_obstacles: true\nobstacle_prediction: {horizon: 2.0, swept_horizons: [2.0]}\n")
    config = SimulationConfig.load(path)
    assert config.predict_obstacles and config.obstacle_prediction.horizon == 2.0
    assert config.obstacle_prediction.swept_horizons == (2.0,)
    assert not SimulationConfig().predict_obstacles  # the reactive loop by default


def test_a_passage_narrower_than_the_plan_margin_is_planned_through_at_the_bare_inflation():
    from ptm_drake.occupancy import OccupancyDistanceField
    from ptm_drake.systems.irpa_planner import corridor_open

    dut, grid = _planner(max_iterations=3000)
    # A wall across the room with a 1.5 m gap (y in [2.0, 3.5]): wider than 2 x the inflation
    # (0.65 m), narrower than 2 x (inflation + plan margin) (0.8 m).
    occupancy = np.full(grid.shape, FREE, dtype=np.int8)
    occupancy[38:42, :20] = OCCUPIED
    occupancy[38:42, 35:] = OCCUPIED
    field = OccupancyDistanceField(occupancy, grid)
    lower, upper = np.array([0.45, 0.45]), np.array([7.55, 5.55])
    args = (np.array([1.0, 1.0]), np.array([7.0, 4.5]))
    assert corridor_open(field, *args, 0.65, 0.2, lower, upper)
    assert not corridor_open(field, *args, 0.8, 0.2, lower, upper)
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    dut.GetInputPort("occupancy_map").FixValue(context, occupancy)
    dut.GetInputPort("base_state").FixValue(context, [1.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    simulator.AdvanceTo(0.1)
    state = dut.GetOutputPort("planner_state").Eval(context)
    assert state.events[-1].status == "exact_solution" and state.inflation >= dut._config.inflation
    # Walled off: no planner call at all (and no 3000-iteration timeout).
    occupancy[38:42, :] = OCCUPIED
    dut2, _ = _planner(max_iterations=3000)
    sim2 = Simulator(dut2)
    c2 = sim2.get_mutable_context()
    dut2.GetInputPort("occupancy_map").FixValue(c2, occupancy)
    dut2.GetInputPort("base_state").FixValue(c2, [1.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    sim2.AdvanceTo(0.1)
    assert dut2.GetOutputPort("planner_state").Eval(c2).events[-1].status == "no_corridor"
