"""Obstacle tracking and prediction (ptm_drake/obstacle_prediction.py), the tracker LeafSystem and the
planner's predicted-conflict replanning (systems/obstacle_predictor.py, systems/irpa_planner.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from ptm_drake.environment import DynamicObstacle, Environment, LinearMotion
from ptm_drake.geometry import Box, ObstacleSet, Sphere
from ptm_drake.obstacle_prediction import (
    ObstaclePrediction,
    ObstaclePredictionConfig,
    Track,
    first_conflict,
    observe,
    prediction_errors,
    swept_footprints,
    update_tracks,
)
from ptm_drake.sensors import FREE, OccupancyGrid, SensorField
from ptm_drake.trajectory import BaseTrajectory, DdrLimits


def test_two_sightings_of_a_constant_velocity_obstacle_give_its_velocity():
    cfg = ObstaclePredictionConfig()
    tracks = update_tracks((), {0: Sphere((1.0, 2.0), 0.5)}, 0.0, cfg)
    assert tracks[0].velocity == (0.0, 0.0) and tracks[0].observations == 1
    tracks = update_tracks(tracks, {0: Sphere((1.2, 1.9), 0.5)}, 0.2, cfg)
    assert np.allclose(tracks[0].velocity, [1.0, -0.5])
    tracks = update_tracks(tracks, {0: Sphere((1.4, 1.8), 0.5)}, 0.4, cfg)
    assert np.allclose(tracks[0].velocity, [1.0, -0.5]) and tracks[0].observations == 3
    assert np.allclose(tracks[0].centre_at([1.4])[0], [2.4, 1.3])
    # Unseen: kept as it was; seen again after max_age: a new track at rest.
    assert update_tracks(tracks, {}, 0.6, cfg) == tracks
    again = update_tracks(tracks, {0: Sphere((5.0, 5.0), 0.5)}, 3.0, cfg)
    assert again[0].observations == 1 and again[0].velocity == (0.0, 0.0)


def test_the_constant_velocity_prediction_is_exact_until_a_bounce():
    env = Environment(np.zeros(2), np.array([20.0, 10.0]), ObstacleSet(2),
                      [DynamicObstacle(Sphere((2.0, 5.0), 0.5), LinearMotion((1.0, 0.0)))])
    errors = prediction_errors(env, np.arange(0.0, 10.0, 0.2), [1.0])[1.0]
    assert errors.size > 40 and np.max(errors) < 1e-6  # x from 2 to 12: never reaches the wall at 19.5
    straight = ObstaclePredictionConfig(reflect_at_bounds=False)
    errors = prediction_errors(env, np.arange(0.0, 60.0, 0.2), [3.0], straight)[3.0]
    assert np.max(errors) > 5.0 and np.mean(errors > 1e-6) > 0.1  # straight on through the walls
    # Reflected off the walls the prediction is exact but at the one update whose finite
    # difference spans a bounce (the velocity then comes out wrong for one period).
    errors = prediction_errors(env, np.arange(0.0, 60.0, 0.2), [3.0])[3.0]
    assert np.mean(errors > 1e-6) < 0.02 and np.median(errors) < 1e-9


def test_a_reflected_prediction_stays_inside_the_walls_with_the_shape():
    track = Track(0, Sphere((9.0, 5.0), 0.5), (9.0, 5.0), (1.0, -2.0), 0.0, 3)
    bounds = ((0.0, 0.0), (10.0, 10.0))
    c = track.centre_at([0.0, 0.5, 1.0, 3.0], bounds)
    # x bounces off 9.5 (wall at 10 minus the radius), y off 0.5.
    assert np.allclose(c, [[9.0, 5.0], [9.5, 4.0], [9.0, 3.0], [7.0, 2.0]])
    assert np.allclose(track.centre_at([3.0]), [[12.0, -1.0]])  # no bounds: straight on
    prediction = ObstaclePrediction(time=0.0, tracks=(track,), growth=0.0, bounds=bounds)
    assert prediction.footprint_clearance([[7.0, 2.0]], [3.0], 0.0)[0] == pytest.approx(-0.5)


def test_an_obstacle_is_seen_when_some_part_of_it_is_covered():
    shapes = [Sphere((5.0, 0.0), 1.0), Box((0.0, 3.2), (1.0, 4.0)), Sphere((10.0, 10.0), 0.5)]
    assert observe(shapes, [[0.0, 0.0]], [4.0]).tolist() == [True, True, False]
    assert observe(shapes, [[0.0, 0.0]], [3.5]).tolist() == [False, True, False]
    assert observe(shapes, [], []).tolist() == [False, False, False]


def test_a_sphere_above_the_robots_band_has_no_footprint():
    track = Track(0, Sphere((0.0, 0.0, 3.0), 1.0), (0.0, 0.0, 3.0), (0.0, 0.0, 0.0), 0.0, 2)
    low = dataclasses.replace(track, shape=Sphere((0.0, 0.0, 1.5), 1.0), position=(0.0, 0.0, 1.5))
    high = ObstaclePrediction(time=0.0, tracks=(track,), z_band=(0.0, 0.8), growth=0.0)
    assert np.isinf(high.footprint_clearance([[0.0, 0.0]], 0.0, 0.0)[0])
    near = ObstaclePrediction(time=0.0, tracks=(low,), z_band=(0.0, 0.8), growth=0.0)
    # dz = 0.7 below the centre: the cross-section's radius is sqrt(1 - 0.49).
    assert near.footprint_clearance([[2.0, 0.0]], 0.0, 0.0)[0] == pytest.approx(2.0 - np.sqrt(0.51))


def test_line_clearance_is_the_distance_off_a_moving_obstacles_track():
    """Distance to the line a track moves along (both ways) minus its half width across it; a
    track at rest, or one above the robot's band, has no track."""
    disc = Track(0, Sphere((2.0, 0.0), 0.5), (2.0, 0.0), (0.0, 1.0), 0.0, 2)
    box = Track(1, Box((0.0, 4.0), (2.0, 4.6)), (1.0, 4.3), (-0.8, 0.0), 0.0, 2)
    prediction = ObstaclePrediction(tracks=(disc, box), growth=0.0)
    points = np.array([[3.5, 100.0], [2.2, -50.0], [-40.0, 2.3], [-40.0, 4.5], [0.9, 1.8]])
    np.testing.assert_allclose(prediction.line_clearance(points, 0.0), [1.0, -0.3, 1.7, -0.1, 0.6])
    at_rest = dataclasses.replace(disc, velocity=(0.0, 0.01))
    assert np.isinf(ObstaclePrediction(tracks=(at_rest,)).line_clearance([[2.0, 0.0]], 0.0)[0])
    high = Track(0, Sphere((2.0, 0.0, 3.0), 0.5), (2.0, 0.0, 3.0), (0.0, 1.0, 0.0), 0.0, 2)
    above = ObstaclePrediction(tracks=(high,), z_band=(0.0, 1.0))
    assert np.isinf(above.line_clearance([[2.0, 0.0]], 0.0)[0])
    shelf = Track(1, Box((0.0, 4.0, 2.0), (2.0, 4.6, 2.2)), (1.0, 4.3, 2.1), (-0.8, 0.0, 0.0), 0.0, 2)
    assert np.isinf(ObstaclePrediction(tracks=(shelf,), z_band=(0.0, 1.0)).line_clearance([[1.0, 4.3]], 0.0)[0])
    stale = ObstaclePrediction(time=5.0, tracks=(disc,), max_age=1.0)
    assert np.isinf(stale.line_clearance([[2.0, 0.0]], 5.0)[0])


def _straight(y=2.0, length=8.0):
    return BaseTrajectory(np.array([[0.0, y], [length, y]]), DdrLimits(), start_heading=0.0)


def test_a_trajectory_that_meets_a_crossing_obstacle_has_a_predicted_conflict():
    traj = _straight()
    # Where is the robot at t = 4 s? The obstacle comes down to exactly there at t = 4 s.
    x4 = float(traj.at(4.0)[0])
    crossing = Track(0, Sphere((x4, 6.0), 0.4), (x4, 6.0), (0.0, -1.0), 0.0, 2)
    prediction = ObstaclePrediction(time=0.0, tracks=(crossing,), growth=0.0)
    t = first_conflict(prediction, traj, 0.0, 0.0, horizon=6.0, step=0.1, inflation=0.6)
    assert t is not None and 2.5 < t <= 4.0
    assert first_conflict(prediction, traj, 0.0, 0.0, horizon=2.0, step=0.1, inflation=0.6) is None  # beyond
    away = dataclasses.replace(crossing, velocity=(0.0, 1.0))
    assert first_conflict(ObstaclePrediction(tracks=(away,)), traj, 0.0, 0.0, 6.0, 0.1, 0.6) is None
    stale = ObstaclePrediction(time=5.0, tracks=(crossing,), max_age=1.0)
    assert first_conflict(stale, traj, 0.0, 5.0, 6.0, 0.1, 0.6) is None  # not seen for 5 s: not predicted


def test_the_replan_check_looks_ahead_until_the_robot_has_crossed_the_lanes_not_only_the_horizon():
    """The trajectory the robot follows meets a crosser in its lane 4 s ahead: beyond the
    1.5 s horizon, where the robot at speed is already inside the lane, but within the lane
    window that a plan is checked over before it is taken; the replan check sees it now."""
    from ptm_drake.systems.irpa_planner import PlannerState, PlanEvent
    from ptm_drake.systems.obstacle_predictor import predicted_conflict

    traj = _straight()
    x4 = float(traj.at(4.0)[0])
    crossing = Track(0, Sphere((x4, 6.0), 0.4), (x4, 6.0), (0.0, -1.0), 0.0, 2)
    prediction = ObstaclePrediction(time=0.0, tracks=(crossing,), growth=0.0)
    config = ObstaclePredictionConfig()
    assert config.horizon == 1.5
    assert first_conflict(prediction, traj, 0.0, 0.0, config.horizon, config.check_step, 0.6) is None
    old = PlanEvent(-5.0, "no_trajectory", "exact_solution", 0.0, "none", 8.0, 8.0, ())
    s = PlannerState(trajectory=traj, t0=0.0, inflation=0.6, events=(old,))
    t = predicted_conflict(config, prediction, s, 0.0, 0.6)
    assert t is not None and 2.5 < t <= 4.0
    # Once past the lane, nothing is predicted (the window ends where the lanes are crossed).
    assert predicted_conflict(config, prediction, s, 0.0, 0.6, t0=-6.0) is None
    away = ObstaclePrediction(time=0.0, tracks=(dataclasses.replace(crossing, velocity=(0.0, 1.0)),))
    assert predicted_conflict(config, away, s, 0.0, 0.6) is None

def test_the_sweep_covers_the_predicted_positions():
    track = Track(0, Sphere((1.0, 1.0), 0.5), (1.0, 1.0), (1.0, 0.0), 0.0, 2)
    swept = swept_footprints(ObstaclePrediction(tracks=(track,), growth=0.1), 0.0, 2.0, 0.5)
    assert len(swept.spheres) == 5
    assert swept.spheres[-1].center == (3.0, 1.0) and swept.spheres[-1].radius == pytest.approx(0.7)


def test_the_tracker_system_tracks_only_what_the_sensors_cover():
    from ptm_drake.systems.obstacle_predictor import ObstacleTrackerSystem

    dut = ObstacleTrackerSystem(sensors=SensorField([[0.0, 0.0]], [3.0]), static_spheres=1, static_boxes=0, dim=2,
                                period=0.2, onboard_radius=1.0)
    context = dut.CreateDefaultContext()
    static = Sphere((0.5, 0.5), 0.2)

    def world(t):  # a static disc; moving disc 0 near the fixed sensor, disc 1 far (seen only on board)
        return ObstacleSet(2, [static, Sphere((1.0 + t, 0.0), 0.3), Sphere((9.0, 9.0 - t), 0.3)])

    dut.GetInputPort("sensor_position").FixValue(context, [20.0, 20.0])
    simulator = Simulator(dut, context)
    for t in (0.0, 0.2, 0.4):
        dut.GetInputPort("obstacles").FixValue(context, world(t))
        simulator.AdvanceTo(t + 1e-6)
    out = dut.GetOutputPort("predicted_obstacles").Eval(context)
    assert [k.index for k in out.tracks] == [0]
    assert np.allclose(out.tracks[0].velocity, [1.0, 0.0])
    dut.GetInputPort("sensor_position").FixValue(context, [9.0, 8.0])  # the robot now sees disc 1
    dut.GetInputPort("obstacles").FixValue(context, world(0.6))
    simulator.AdvanceTo(0.6 + 1e-6)
    out = dut.GetOutputPort("predicted_obstacles").Eval(context)
    assert [k.index for k in out.tracks] == [0, 1]
    assert out.bounds is None  # no walls given: straight on


@pytest.mark.parametrize("reflect", [True, False])
def test_the_tracker_predicts_a_bounce_off_the_walls_it_is_given(reflect):
    from ptm_drake.systems.obstacle_predictor import ObstacleTrackerSystem

    dut = ObstacleTrackerSystem(sensors=SensorField([[5.0, 5.0]], [20.0]), static_spheres=0, static_boxes=0, dim=2,
                                period=0.2, bounds=([0.0, 0.0], [10.0, 10.0]),
                                config=ObstaclePredictionConfig(reflect_at_bounds=reflect))
    context = dut.CreateDefaultContext()
    simulator = Simulator(dut, context)
    for t in (0.0, 0.2):
        dut.GetInputPort("obstacles").FixValue(context, ObstacleSet(2, [Sphere((8.0 + t, 5.0), 0.5)]))
        simulator.AdvanceTo(t + 1e-6)
    out = dut.GetOutputPort("predicted_obstacles").Eval(context)
    # At 1 m/s from 8.2 it meets the wall (x = 9.5 for its centre) at t = 1.5 and comes back.
    x = out.centres(out.tracks[0], [3.0])[0, 0]
    assert x == pytest.approx(8.0 if reflect else 11.0)


def _planner(prediction):
    from ptm_drake.systems.irpa_planner import IrpaPlannerConfig, IrpaPlannerSystem

    grid = OccupancyGrid(np.zeros(2), 0.1, (100, 60), np.ones((100, 60), dtype=bool))
    return IrpaPlannerSystem(grid=grid, goal=[9.0, 3.0], config=IrpaPlannerConfig(max_iterations=3000),
                             sensors=SensorField(np.zeros((0, 2)), np.zeros(0)), start_pose=(1.0, 3.0, 0.0),
                             prediction=prediction), grid


def test_without_a_prediction_config_the_planner_has_no_prediction_input():
    dut, _ = _planner(None)
    assert not dut.HasInputPort("predicted_obstacles")
    dut, _ = _planner(ObstaclePredictionConfig())
    assert dut.HasInputPort("predicted_obstacles")


def test_the_planner_replans_before_a_predicted_conflict_and_its_new_plan_is_clear():
    cfg = ObstaclePredictionConfig(horizon=3.0, swept_horizons=(3.0,), replan_interval=0.0)
    dut, grid = _planner(cfg)
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    dut.GetInputPort("occupancy_map").FixValue(context, np.full(grid.shape, FREE, dtype=np.int8))
    dut.GetInputPort("base_state").FixValue(context, [1.0, 3.0, 0.0, 0.0, 0.0, 0.0])
    dut.GetInputPort("predicted_obstacles").FixValue(context, ObstaclePrediction())
    simulator.AdvanceTo(0.1)
    state = dut.GetOutputPort("planner_state").Eval(context)
    assert state.replans == 1 and state.events[0].prediction == "clear"
    # A disc that will cross the plan: at the robot's position at t = 3.5 s, 3.5 s from now, coming down.
    traj = state.trajectory
    x, y = (float(v) for v in traj.at(3.5 - state.t0)[:2])
    crossing = Track(0, Sphere((x, y + 3.5 * 0.8), 0.4), (x, y + 3.5 * 0.8), (0.0, -0.8), 0.1, 3)
    prediction = ObstaclePrediction(time=0.1, tracks=(crossing,))
    assert first_conflict(prediction, traj, state.t0, 0.2, cfg.horizon + 1.0, cfg.check_step, 0.65) is not None
    dut.GetInputPort("predicted_obstacles").FixValue(context, prediction)
    simulator.AdvanceTo(0.3)
    state = dut.GetOutputPort("planner_state").Eval(context)
    assert state.replans == 2
    # A plan around the sweep is taken only if it has no predicted conflict until the robot has
    # crossed the disc's lane; else (as here, the disc coming down across every way round) a yield.
    from ptm_drake.systems.obstacle_predictor import _lane_window

    event = state.events[-1]
    assert event.reason == "predicted_conflict" and (
        event.prediction in ("yield", "clear") or event.prediction.startswith("swept@"))
    if event.prediction != "yield":
        window = _lane_window(prediction, state.trajectory, state.t0, dut._config, cfg)
        assert first_conflict(prediction, state.trajectory, state.t0, state.t0, window, cfg.check_step,
                              dut._config.inflation) is None
    assert len(state.events[-1].predicted_tracks) == 1  # what the Meshcat page draws: 0, 0.5, ..., 3 s ahead
    assert np.allclose(state.events[-1].predicted_tracks[0][-1], crossing.centre_at([state.events[-1].time + 3.0])[0], atol=1e-3)
    # The new plan, checked along its time parametrisation, keeps clear of the predicted disc.
    assert first_conflict(prediction, state.trajectory, state.t0, state.t0, cfg.horizon, cfg.check_step,
                          0.45 + 0.2) is None
    # The map is free: the reactive planner would have kept its plan.
    reactive, _ = _planner(None)
    sim = Simulator(reactive)
    c = sim.get_mutable_context()
    reactive.GetInputPort("occupancy_map").FixValue(c, np.full(grid.shape, FREE, dtype=np.int8))
    reactive.GetInputPort("base_state").FixValue(c, [1.0, 3.0, 0.0, 0.0, 0.0, 0.0])
    sim.AdvanceTo(0.3)
    assert reactive.GetOutputPort("replan_count").Eval(c)[0] == 1


def test_a_bad_prediction_config_is_refused():
    with pytest.raises(ValueError, match="horizon"):
        ObstaclePredictionConfig(horizon=0.0)
    with pytest.raises(ValueError, match="position_gain"):
        ObstaclePredictionConfig(position_gain=0.0)


def test_a_stop_in_a_crossing_obstacles_way_is_flagged_and_one_beside_it_is_not():
    from ptm_drake.obstacle_prediction import standing_clearance
    from ptm_drake.systems.obstacle_predictor import SweptStopSystem

    # A disc of 0.4 m coming down at 0.8 m/s towards (3, 2), 1 s away: a robot standing there meets it.
    coming = Track(0, Sphere((3.0, 2.8), 0.4), (3.0, 2.8), (0.0, -0.8), 0.0, 2)
    prediction = ObstaclePrediction(time=0.0, tracks=(coming,), growth=0.0)
    assert standing_clearance(prediction, (3.0, 2.0), 0.0, 1.5, 0.1) == pytest.approx(-0.4)
    assert standing_clearance(prediction, (5.0, 2.0), 0.0, 1.5, 0.1) > 1.0
    assert standing_clearance(ObstaclePrediction(), (3.0, 2.0), 0.0, 1.5, 0.1) == np.inf
    dut = SweptStopSystem(clearance=0.65, horizon=1.5, step=0.1)
    context = dut.CreateDefaultContext()
    dut.GetInputPort("predicted_obstacles").FixValue(context, prediction)
    for position, swept in (((3.0, 2.0), 1.0), ((5.0, 2.0), 0.0)):
        dut.GetInputPort("position").FixValue(context, position)
        assert dut.GetOutputPort("stop_swept").Eval(context)[0] == swept


def test_the_governor_does_not_stop_in_a_predicted_sweep_but_still_asks_for_a_replan():
    from ptm_drake.governor import GovernorParams, GovernorState, governor_step
    from ptm_drake.markov import UNSTABLE

    kw = dict(time=1.0, safety_class=UNSTABLE, leave_probability=0.9, predicted_safe=False, safety_radius=0.0,
              equilibrium_error=0.0, move=0.05)
    start = GovernorState(speed_scale=1.0, last_time=0.95)
    stopped = governor_step(start, **kw)
    assert stopped.speed_scale == 0.0 and stopped.requests == 1  # no prediction: stop and replan
    swept = governor_step(start, **kw, stop_swept=True)
    assert swept.speed_scale == GovernorParams().swept_scale == 1.0 and swept.requests == 1 and swept.in_episode
    with pytest.raises(ValueError, match="swept_scale"):
        GovernorParams(swept_scale=1.5)


def _first_plan(dut, occupancy, base_state, prediction, until: float):
    """Run ``dut`` on fixed inputs until ``until``: (context, simulator)."""
    context = dut.CreateDefaultContext()
    dut.GetInputPort("occupancy_map").FixValue(context, occupancy)
    dut.GetInputPort("base_state").FixValue(context, base_state)
    dut.GetInputPort("predicted_obstacles").FixValue(context, prediction)
    simulator = Simulator(dut, context)
    simulator.AdvanceTo(until)
    return context, simulator


def _yield_planner():
    cfg = ObstaclePredictionConfig(horizon=1.5, swept_horizons=(1.5,), replan_interval=1.0)
    dut, grid = _planner(cfg)
    # From x = 3 m on, the route to the goal (9, 3) runs in a corridor 2 m wide (y in [2, 4]).
    occupancy = np.full(grid.shape, FREE, dtype=np.int8)
    occupancy[30:, :20] = 1
    occupancy[30:, 40:] = 1
    return dut, grid, cfg, occupancy


def test_with_no_clear_plan_to_the_goal_the_robot_yields_out_of_the_predicted_sweep():
    from ptm_drake.occupancy import OccupancyDistanceField
    from ptm_drake.obstacle_prediction import least_clearance

    dut, grid, cfg, occupancy = _yield_planner()
    # A disc of 0.5 m coming out of the corridor at 0.5 m/s: every path to the goal meets it in
    # the corridor within the horizon; the robot can wait out of its way in front of the corridor.
    coming = Track(0, Sphere((3.4, 3.0), 0.5), (3.4, 3.0), (-0.5, 0.0), 0.0, 3)
    prediction = ObstaclePrediction(time=0.0, tracks=(coming,), growth=0.0)
    context, simulator = _first_plan(dut, occupancy, [1.0, 3.0, 0.0, 0.0, 0.0, 0.0], prediction, 0.1)
    state = dut.GetOutputPort("planner_state").Eval(context)
    event = state.events[-1]
    assert event.status == "yield" and event.prediction == "yield" and state.trajectory is not None
    # Clear of the disc over YIELD_LOOKAHEAD horizons (it waits at the yield's end: not ahead of it on its path).
    from ptm_drake.systems.obstacle_predictor import YIELD_LOOKAHEAD

    kept = least_clearance(prediction, state.trajectory, state.t0, state.t0, YIELD_LOOKAHEAD * cfg.horizon,
                           cfg.check_step)
    assert kept >= dut._config.inflation
    # No closer to the walls than the robot was.
    field = OccupancyDistanceField(occupancy, grid)
    _, points = state.trajectory.sample(0.05)
    # It waits off the disc's track, not just beside its sweep over the look-ahead.
    assert prediction.line_clearance(points[-1], 0.0)[0] >= dut._config.inflation
    assert field.distance(points).min() >= min(0.65, float(field.distance(np.array([[1.0, 3.0]]))[0])) - 0.03
    # The map's cells of the obstacle do not replan it ("blocked"); after replan_interval it goes on.
    blocked = occupancy.copy()
    i, j = (points[-1] / 0.1).astype(int)
    blocked[i - 2:i + 3, j - 2:j + 3] = 1  # the obstacle's cells, now at the yield's end
    dut.GetInputPort("occupancy_map").FixValue(context, blocked)
    simulator.AdvanceTo(0.9)
    assert len(dut.GetOutputPort("planner_state").Eval(context).events) == 1
    dut.GetInputPort("occupancy_map").FixValue(context, occupancy)
    dut.GetInputPort("predicted_obstacles").FixValue(context, ObstaclePrediction(time=1.2))
    simulator.AdvanceTo(1.3)
    state = dut.GetOutputPort("planner_state").Eval(context)
    assert state.events[-1].reason == "resume" and state.events[-1].status == "exact_solution"


def test_a_yield_that_stays_clear_is_driven_on_not_swapped():
    """At the next replan a robot on its way to a yield's end that is still clear and off the
    obstacle's track drives on to it; without it the replan takes another end, nearer the goal."""
    from ptm_drake.occupancy import OccupancyDistanceField
    from ptm_drake.systems.obstacle_predictor import yield_trajectory

    dut, grid, cfg, occupancy = _yield_planner()
    field = OccupancyDistanceField(occupancy, grid)
    coming = Track(0, Sphere((3.4, 3.0), 0.5), (3.4, 3.0), (-0.5, 0.0), 0.0, 3)
    prediction = ObstaclePrediction(time=0.0, tracks=(coming,), growth=0.0)
    pose, goal, previous = np.array([1.0, 3.4, 0.5 * np.pi]), np.array([9.0, 3.0]), np.array([1.0, 4.5])

    def end(**kw):
        trajectory = yield_trajectory(dut, cfg, prediction, 0.0, pose, 0.3, field, grid, goal, **kw)[0]
        return np.asarray(trajectory.at_scalar(trajectory.duration)[:2])

    assert np.allclose(end(previous_end=previous), previous)
    swapped = end()
    assert not np.allclose(swapped, previous) and np.linalg.norm(swapped - goal) < np.linalg.norm(previous - goal)


def test_a_yield_behind_the_robot_is_backed_into_not_turned_to():
    """In a corridor with a disc coming head-on, the only way out of its sweep is back: the
    robot backs (a ReversedTrajectory, facing the way it faced), braking first when it moves,
    and gets clear sooner than turning round and driving would."""
    from ptm_drake.occupancy import OccupancyDistanceField
    from ptm_drake.obstacle_prediction import least_clearance
    from ptm_drake.systems.obstacle_predictor import yield_trajectory
    from ptm_drake.trajectory import ReversedTrajectory

    cfg = ObstaclePredictionConfig(horizon=1.5, swept_horizons=(1.5,), replan_interval=1.0)
    dut, grid = _planner(cfg)
    occupancy = np.full(grid.shape, FREE, dtype=np.int8)
    occupancy[:, :20] = 1  # a corridor y in [2, 4] along the whole map
    occupancy[:, 40:] = 1
    field = OccupancyDistanceField(occupancy, grid)
    coming = Track(0, Sphere((7.5, 3.0), 0.5), (7.5, 3.0), (-0.8, 0.0), 0.0, 3)
    prediction = ObstaclePrediction(time=0.0, tracks=(coming,), growth=0.0)
    for speed in (0.0, 0.5):
        pose = np.array([5.0, 3.0, 0.0])
        best = yield_trajectory(dut, cfg, prediction, 0.0, pose, speed, field, grid, np.array([9.0, 3.0]))
        trajectory, kept, _ = best
        assert isinstance(trajectory, ReversedTrajectory)
        x, y, th, v, _ = trajectory.at(np.linspace(0.0, trajectory.duration, 200))
        assert x[-1] < pose[0] - 0.4 and np.abs(th).max() < 0.05 and v.min() < 0.0
        # Turning round and driving to the same end keeps less from the disc.
        turned = BaseTrajectory(np.array([pose[:2], [x[-1], y[-1]]]), dut._config.limits, start_speed=speed,
                                start_heading=0.0, max_deviation=0.0)
        assert turned.duration > trajectory.duration
        assert least_clearance(prediction, turned, 0.0, 0.0, 2 * cfg.horizon, cfg.check_step) < kept


def _wall_with_two_gaps():
    """A 10 x 10 m map, 0.1 m cells: a wall at x in [4, 4.4] with a gap at y in [2, 4] (the
    direct route from (2.6, 3) to the goal (9, 3)) and one at y in [8, 10] (a detour)."""
    grid = OccupancyGrid(np.zeros(2), 0.1, (100, 100), np.ones((100, 100), dtype=bool))
    static = np.full(grid.shape, FREE, dtype=np.int8)
    static[40:44, :20] = 1
    static[40:44, 40:80] = 1
    return grid, static


def _plan_with_a_disc_in_the_gap(static_map):
    from ptm_drake.systems.irpa_planner import IrpaPlannerConfig, IrpaPlannerSystem

    grid, static = _wall_with_two_gaps()
    cfg = ObstaclePredictionConfig()
    dut = IrpaPlannerSystem(grid=grid, goal=[9.0, 3.0], config=IrpaPlannerConfig(max_iterations=5000),
                            sensors=SensorField(np.zeros((0, 2)), np.zeros(0)), start_pose=(2.6, 3.0, 0.0),
                            prediction=cfg, static_map=static if static_map else None)
    # A disc of 0.5 m in the direct gap, leaving it upwards at 0.4 m/s; the map has its cells.
    disc = Track(0, Sphere((4.2, 3.0), 0.5), (4.2, 3.0), (0.0, 0.4), 0.0, 3)
    prediction = ObstaclePrediction(time=0.0, tracks=(disc,), growth=0.0)
    occupancy = static.copy()
    centres = grid.centers().reshape(*grid.shape, 2)
    occupancy[np.linalg.norm(centres - [4.2, 3.0], axis=-1) <= 0.5 + 0.08] = 1
    context, _ = _first_plan(dut, occupancy, [2.6, 3.0, 0.0, 0.0, 0.0, 0.0], prediction, 0.05)
    return dut, cfg, prediction, dut.GetOutputPort("planner_state").Eval(context)


def test_the_robot_waits_for_a_moving_obstacle_to_leave_the_gap_rather_than_detour():
    from ptm_drake.obstacle_prediction import least_clearance
    from ptm_drake.systems.obstacle_predictor import WAIT_GAIN

    dut, cfg, prediction, waited = _plan_with_a_disc_in_the_gap(static_map=True)
    event = waited.events[-1]
    assert event.prediction.startswith("wait@") and event.status == "yield"
    delay = waited.trajectory.delay
    assert delay == float(event.prediction[len("wait@"):]) and delay > 0
    route = np.asarray(event.route)
    assert route[:, 1].max() < 4.0  # through the direct gap
    x, y, _, v, _ = waited.trajectory.at(np.linspace(0.0, delay, 5, endpoint=False))
    assert np.allclose(x, 2.6) and np.allclose(y, 3.0) and not v.any()  # standing while it waits
    # Clear of the disc until the robot is through its lane, not only over the horizon.
    kept = least_clearance(prediction, waited.trajectory, waited.t0, waited.t0, waited.trajectory.duration,
                           cfg.check_step)
    assert kept >= dut._config.inflation
    # Without knowing which cells are static the planner cannot tell the disc's from the wall's:
    # it detours through the far gap, which the wait beats by more than WAIT_GAIN.
    _, _, _, detoured = _plan_with_a_disc_in_the_gap(static_map=False)
    assert not detoured.events[-1].prediction.startswith("wait@")
    assert np.asarray(detoured.events[-1].route)[:, 1].max() > 7.5
    assert waited.trajectory.duration + WAIT_GAIN <= detoured.trajectory.duration


def test_a_static_map_of_the_wrong_shape_is_refused():
    from ptm_drake.systems.irpa_planner import IrpaPlannerSystem

    grid, static = _wall_with_two_gaps()
    with pytest.raises(ValueError, match="static_map"):
        IrpaPlannerSystem(grid=grid, goal=[9.0, 3.0], static_map=static[:50])


def test_a_plan_clear_over_the_horizon_that_meets_the_obstacle_in_its_lane_later_is_not_taken():
    from ptm_drake.obstacle_prediction import least_clearance
    from ptm_drake.trajectory import BaseTrajectory

    cfg = ObstaclePredictionConfig()  # horizon 1.5 s
    dut, grid = _planner(cfg)
    straight = BaseTrajectory(np.array([[1.0, 3.0], [9.0, 3.0]]), dut._config.limits, start_heading=0.0)
    # A disc coming down the lane x = 3, on the straight route when the robot gets there (~3.2 s).
    t_cross = float(np.interp(3.0, straight.at(np.linspace(0, 6, 601))[0], np.linspace(0, 6, 601)))
    disc = Track(0, Sphere((3.0, 3.0 + 0.8 * t_cross), 0.4), (3.0, 3.0 + 0.8 * t_cross), (0.0, -0.8), 0.0, 3)
    prediction = ObstaclePrediction(time=0.0, tracks=(disc,), growth=0.0)
    inflation = dut._config.inflation
    # The straight route is clear over the horizon (what the check alone accepted), not through the lane.
    assert first_conflict(prediction, straight, 0.0, 0.0, cfg.horizon, cfg.check_step, inflation) is None
    assert first_conflict(prediction, straight, 0.0, 0.0, 6.0, cfg.check_step, inflation) is not None
    context, _ = _first_plan(dut, np.full(grid.shape, FREE, dtype=np.int8), [1.0, 3.0, 0.0, 0.0, 0.0, 0.0],
                             prediction, 0.05)
    state = dut.GetOutputPort("planner_state").Eval(context)
    event = state.events[-1]
    if event.prediction == "yield":
        assert least_clearance(prediction, state.trajectory, state.t0, state.t0, 2 * cfg.horizon,
                               cfg.check_step) >= inflation
    else:  # a plan: clear of the disc until it is past the lane (6 s covers it at the robot's speed)
        assert event.prediction == "clear" or event.prediction.startswith("swept@")
        assert first_conflict(prediction, state.trajectory, state.t0, state.t0, 6.0, cfg.check_step,
                              inflation) is None


def _disc_in_the_gap_at(t: float) -> Track:
    """The disc of :func:`_plan_with_a_disc_in_the_gap`, seen at time ``t``."""
    return Track(0, Sphere((4.2, 3.0 + 0.4 * t), 0.5), (4.2, 3.0 + 0.4 * t), (0.0, 0.4), t, 3)


def test_a_wait_that_stays_clear_is_kept_at_its_resume_and_its_clock_runs_on():
    """At the resume after replan_interval the wait is kept (label "kept", no plan made, the
    same trajectory and start time); a second disc that will cross the rest of its route ends
    it: the resume then plans anew."""
    dut, cfg, prediction, _ = _plan_with_a_disc_in_the_gap(static_map=True)
    grid, static = _wall_with_two_gaps()
    centres = grid.centers().reshape(*grid.shape, 2)

    def seen(t: float):  # the map with the disc's cells where it is at t
        occupancy = static.copy()
        occupancy[np.linalg.norm(centres - [4.2, 3.0 + 0.4 * t], axis=-1) <= 0.5 + 0.08] = 1
        return occupancy

    context, simulator = _first_plan(dut, seen(0.0), [2.6, 3.0, 0.0, 0.0, 0.0, 0.0], prediction, 0.05)
    first = dut.GetOutputPort("planner_state").Eval(context)
    assert first.events[-1].prediction.startswith("wait@")

    def run_to(until: float, tracks):  # the base where the wait has it at the resume (0.05 s before until - 0.2)
        t = until - 0.25
        x, y, th, v, omega = first.trajectory.at_scalar(t - first.t0)
        dut.GetInputPort("base_state").FixValue(context, [x, y, th, v * np.cos(th), v * np.sin(th), omega])
        dut.GetInputPort("occupancy_map").FixValue(context, seen(t))
        dut.GetInputPort("predicted_obstacles").FixValue(context, ObstaclePrediction(time=t - 0.05, tracks=tracks,
                                                                                     growth=0.0))
        simulator.AdvanceTo(until)
        return dut.GetOutputPort("planner_state").Eval(context)

    state = run_to(1.3, (_disc_in_the_gap_at(1.0),))  # one resume, at 1.05 s
    assert len(state.events) == len(first.events) + 1
    event = state.events[-1]
    assert (event.reason, event.status, event.prediction) == ("resume", "yield", "kept")
    assert state.replans == first.replans and state.t0 == first.t0
    assert state.trajectory.delay == first.trajectory.delay and state.trajectory.duration == first.trajectory.duration
    # A second disc coming down the lane x = 6 onto the route when the robot gets there.
    times = np.linspace(0.0, first.trajectory.duration, 2001)
    t_lane = float(times[np.argmax(first.trajectory.at(times)[0] >= 6.0)]) + first.t0
    second = Track(1, Sphere((6.0, 3.0 + 0.8 * (t_lane - 2.0)), 0.5), (6.0, 3.0 + 0.8 * (t_lane - 2.0)),
                   (0.0, -0.8), 2.0, 3)
    state = run_to(2.3, (_disc_in_the_gap_at(2.0), second))  # the next resume, at 2.05 s
    assert state.events[-1].reason == "resume" and state.events[-1].prediction != "kept"
