"""LeafSystem: tracks the moving obstacles the sensors see and predicts their motion.

The algorithms (observation rule, constant-velocity alpha-beta filter,
footprints, time-indexed conflict checks) are in
:mod:`ptm_drake.obstacle_prediction`; docs/simulation.md, "Predicting the moving
obstacles", gives our reading. :func:`plan_against_prediction` is the
planner's replan when :class:`~ptm_drake.systems.irpa_planner.IrpaPlannerSystem` has a
``predicted_obstacles`` input.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem

from ptm_drake.geometry import ObstacleSet
from ptm_drake.obstacle_prediction import (
    ObstaclePrediction,
    ObstaclePredictionConfig,
    first_conflict,
    observe,
    swept_footprints,
    update_tracks,
)
from ptm_drake.sensors import OCCUPIED, SensorField, rasterize_obstacles

__all__ = ["ObstacleTrackerSystem", "add_obstacle_tracker", "plan_against_prediction", "predicted_conflict"]


class ObstacleTrackerSystem(LeafSystem):
    """Tracks the moving obstacles within sensor coverage; outputs their predicted motion.

    .. pydrake_system::

        name: ObstacleTrackerSystem
        input_ports:
        - obstacles
        - sensor_position
        output_ports:
        - predicted_obstacles

    ``obstacles`` is the true :class:`~ptm_drake.geometry.ObstacleSet` at the
    current time (:class:`~ptm_drake.systems.scene.DynamicObstacleGeometry`'s
    ``obstacles`` output): its first ``static_spheres`` spheres and
    ``static_boxes`` boxes are the static obstacles, the rest the moving ones in
    the scenario's order (their identities). Every ``period`` seconds each
    moving obstacle that some sensor covers (any part of it within a fixed
    sensor's radius, or within ``onboard_radius`` of ``sensor_position``) is
    observed and its track updated; the others are not looked at. The tracks
    are abstract state; ``predicted_obstacles`` is its state output port (an
    :class:`~ptm_drake.obstacle_prediction.ObstaclePrediction`; no direct
    feedthrough). ``sensor_position`` exists only when ``onboard_radius`` > 0.
    """

    def __init__(self, *, sensors: SensorField, static_spheres: int, static_boxes: int, dim: int,
                 config: ObstaclePredictionConfig = ObstaclePredictionConfig(), period: float = 0.2,
                 onboard_radius: float = 0.0, z_band: tuple[float, float] | None = None):
        super().__init__()
        if not period > 0:
            raise ValueError("period must be > 0")
        self._sensors = sensors
        self._static = (int(static_spheres), int(static_boxes))
        self._config = config
        self._onboard_radius = float(onboard_radius)
        self._obstacles = self.DeclareAbstractInputPort("obstacles", AbstractValue.Make(ObstacleSet(dim)))
        self._position = (self.DeclareVectorInputPort("sensor_position", dim) if self._onboard_radius > 0 else None)
        initial = ObstaclePrediction(growth=config.growth, max_age=config.max_age,
                                     z_band=None if z_band is None else tuple(map(float, z_band)))
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(initial))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_sec=period, offset_sec=0.0, update=self._update)
        self.DeclareStateOutputPort("predicted_obstacles", self._state_index)

    def _update(self, context, state):
        now = context.get_time()
        previous: ObstaclePrediction = context.get_abstract_state(self._state_index).get_value()
        obstacles: ObstacleSet = self._obstacles.Eval(context)
        moving = list(obstacles.spheres[self._static[0]:]) + list(obstacles.boxes[self._static[1]:])
        positions = [np.asarray(p, float) for p in self._sensors.positions]
        radii = list(np.asarray(self._sensors.radii, float))
        if self._position is not None:
            positions.append(np.asarray(self._position.Eval(context), float))
            radii.append(self._onboard_radius)
        seen = observe(moving, positions, radii) if moving else np.zeros(0, bool)
        tracks = update_tracks(previous.tracks, {k: moving[k] for k in np.flatnonzero(seen)}, now, self._config)
        state.get_mutable_abstract_state(self._state_index).set_value(
            dataclasses.replace(previous, time=float(now), tracks=tracks))
        return EventStatus.Succeeded()


def predicted_conflict(config: ObstaclePredictionConfig, prediction: ObstaclePrediction, s, now: float,
                       inflation: float, *, t0: float | None = None) -> float | None:
    """When the planner's current trajectory (``s``, a PlannerState) first meets a predicted
    footprint within the horizon, or None (also while the last plan is younger than
    ``replan_interval``: no replan storm while an obstacle stays in the way). ``t0``: the
    time at which the trajectory's clock read 0 (default ``s.t0``; a governed clock runs
    slower, and the planner passes now minus its parameter)."""
    if s.trajectory is None or (s.events and now - s.events[-1].time < config.replan_interval - 1e-9):
        return None
    return first_conflict(prediction, s.trajectory, s.t0 if t0 is None else t0, now, config.horizon,
                          config.check_step, inflation)


def plan_against_prediction(planner, config: ObstaclePredictionConfig, prediction: ObstaclePrediction, s, now,
                            pose, speed, occupancy, field_, grid2, reason, goal, **limits):
    """The planner's replan with the prediction: plan around the obstacles' predicted sweep
    (``swept_horizons`` in turn) and take the first plan that keeps the full inflation and
    has no predicted conflict over ``horizon``, checked along its time parametrisation;
    else the plan on the sensor map alone (the reactive plan), marked "conflict" when it
    has one. The PlanEvent's ``prediction`` says which ("swept@H", "clear", "conflict").
    ``limits``: the governor's scaled limits, passed to every plan as to the reactive one."""
    from ptm_drake.occupancy import OccupancyDistanceField

    cfg = planner._config
    live = prediction.live(now)
    margin = 0.5 * grid2.resolution * np.sqrt(2.0)
    for horizon in (config.swept_horizons if live else ()):
        swept = rasterize_obstacles(swept_footprints(prediction, now, horizon, config.check_step), grid2, margin)
        if not swept.any():
            continue
        occ = np.where(swept, OCCUPIED, occupancy).astype(np.int8)
        field2 = OccupancyDistanceField(occ, grid2, unknown_is_occupied=cfg.unknown_is_occupied,
                                        max_distance=field_.max_distance)
        out = planner._plan(s, now, pose, speed, occ, field2, grid2, reason, goal, **limits)
        if out.trajectory is None or out.inflation < cfg.inflation:
            continue
        if first_conflict(prediction, out.trajectory, now, now, config.horizon, config.check_step,
                          cfg.inflation) is None:
            return _tag(out, f"swept@{horizon:g}", prediction, now, config.horizon)
    out = planner._plan(s, now, pose, speed, occupancy, field_, grid2, reason, goal, **limits)
    if out.trajectory is None:
        return out
    clear = first_conflict(prediction, out.trajectory, now, now, config.horizon, config.check_step,
                           cfg.inflation) is None
    return _tag(out, "clear" if clear else "conflict", prediction, now, config.horizon)


def _tag(s, label: str, prediction: ObstaclePrediction, now: float, horizon: float):
    times = now + np.arange(0.0, horizon + 1e-9, 0.5)
    tracks = tuple(tuple((round(float(x), 3), round(float(y), 3)) for x, y in k.centre_at(times)[:, :2])
                   for k in prediction.live(now))
    event = dataclasses.replace(s.events[-1], prediction=label, predicted_tracks=tracks)
    return dataclasses.replace(s, events=s.events[:-1] + (event,))


def add_obstacle_tracker(builder, *, scenario, sensors: SensorField | None, obstacles, planner, config,
                         sensor_position_port=None, onboard_radius: float = 0.0, period: float = 0.2,
                         z_band=None) -> ObstacleTrackerSystem:
    """Add an :class:`ObstacleTrackerSystem` for ``scenario`` to ``builder``: its obstacles from
    ``obstacles`` (a DynamicObstacleGeometry), the onboard sensor's position from
    ``sensor_position_port`` (when ``onboard_radius`` > 0), its prediction into ``planner``'s
    ``predicted_obstacles``."""
    static = scenario.environment().static
    dim = scenario.dim
    fixed = sensors if sensors is not None else SensorField(np.zeros((0, dim)), np.zeros(0))
    onboard = onboard_radius if sensor_position_port is not None else 0.0
    tracker = builder.AddNamedSystem("obstacle_tracker", ObstacleTrackerSystem(
        sensors=fixed, static_spheres=len(static.spheres), static_boxes=len(static.boxes), dim=dim, config=config,
        period=period, onboard_radius=onboard, z_band=z_band if dim == 3 else None))
    builder.Connect(obstacles.GetOutputPort("obstacles"), tracker.GetInputPort("obstacles"))
    if onboard > 0:
        builder.Connect(sensor_position_port, tracker.GetInputPort("sensor_position"))
    builder.Connect(tracker.GetOutputPort("predicted_obstacles"), planner.GetInputPort("predicted_obstacles"))
    return tracker
