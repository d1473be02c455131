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
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem

from ptm_drake.geometry import ObstacleSet
from ptm_drake.obstacle_prediction import (
    ObstaclePrediction,
    ObstaclePredictionConfig,
    first_conflict,
    least_clearance,
    observe,
    standing_clearance,
    swept_footprints,
    update_tracks,
)
from ptm_drake.sensors import OCCUPIED, SensorField, rasterize_obstacles

__all__ = ["ObstacleTrackerSystem", "SweptStopSystem", "add_obstacle_tracker", "plan_against_prediction",
           "plan_around_prediction", "plan_or_wait", "predicted_conflict", "wait_option", "wait_stays_clear",
           "yield_trajectory", "yield_ended", "yield_age", "YIELD_DIRECTIONS", "YIELD_DISTANCES", "YIELD_LOOKAHEAD"]

YIELD_DIRECTIONS = 16
"""Headings (evenly spaced) of the candidate moves of a yield."""
YIELD_DISTANCES = (0.5, 1.0, 1.5)
"""Lengths (m) of the candidate moves of a yield."""
YIELD_LOOKAHEAD = 3.0
"""A yield is checked over this many horizons: the robot waits at its end, and a spot that is
clear for one horizon only (ahead of the obstacle, along its path) is a trap. With the
prediction reflecting off the walls (exact for the benchmark's crossers) three horizons
(4.5 s) gave the closed-loop benchmark's full system 42/50 with 1 collision, two 42/50 with
3 and four 41/50 with 2 (the same code otherwise; docs/simulation.md)."""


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
    ``bounds`` (lower, upper), the room's walls, make the prediction reflect off them
    when ``config.reflect_at_bounds``.
    """

    def __init__(self, *, sensors: SensorField, static_spheres: int, static_boxes: int, dim: int,
                 config: ObstaclePredictionConfig = ObstaclePredictionConfig(), period: float = 0.2,
                 onboard_radius: float = 0.0, z_band: tuple[float, float] | None = None, bounds=None):
        super().__init__()
        if not period > 0:
            raise ValueError("period must be > 0")
        self._sensors = sensors
        self._static = (int(static_spheres), int(static_boxes))
        self._config = config
        self._onboard_radius = float(onboard_radius)
        self._obstacles = self.DeclareAbstractInputPort("obstacles", AbstractValue.Make(ObstacleSet(dim)))
        self._position = (self.DeclareVectorInputPort("sensor_position", dim) if self._onboard_radius > 0 else None)
        walls = None
        if bounds is not None and config.reflect_at_bounds:
            walls = (tuple(map(float, bounds[0])), tuple(map(float, bounds[1])))
        initial = ObstaclePrediction(growth=config.growth, max_age=config.max_age,
                                     z_band=None if z_band is None else tuple(map(float, z_band)), bounds=walls)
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


class SweptStopSystem(LeafSystem):
    """Would a stop here wait for a moving obstacle? For the safety governor.

    .. pydrake_system::

        name: SweptStopSystem
        input_ports:
        - predicted_obstacles
        - position
        output_ports:
        - stop_swept

    ``stop_swept`` (1) is 1.0 when a robot standing at ``position`` (x, y) would
    come within ``clearance`` (the planner's inflation: robot disc plus d_safe)
    of a predicted footprint over the next ``horizon`` seconds
    (:func:`~ptm_drake.obstacle_prediction.standing_clearance` on the tracker's
    ``predicted_obstacles``), else 0.0. Direct feedthrough from both inputs."""

    def __init__(self, *, clearance: float, horizon: float, step: float, dim: int = 2):
        super().__init__()
        if not (clearance > 0 and horizon > 0 and step > 0):
            raise ValueError("clearance, horizon and step must be > 0")
        self._clearance, self._horizon, self._step = float(clearance), float(horizon), float(step)
        self._prediction = self.DeclareAbstractInputPort("predicted_obstacles", AbstractValue.Make(ObstaclePrediction()))
        self._position = self.DeclareVectorInputPort("position", dim)
        self.DeclareVectorOutputPort("stop_swept", 1, self._calc)

    def _calc(self, context, output):
        prediction: ObstaclePrediction = self._prediction.Eval(context)
        kept = standing_clearance(prediction, np.asarray(self._position.Eval(context))[:2], context.get_time(),
                                  self._horizon, self._step)
        output.SetAtIndex(0, 1.0 if kept < self._clearance else 0.0)


def predicted_conflict(config: ObstaclePredictionConfig, prediction: ObstaclePrediction, s, now: float,
                       inflation: float, *, t0: float | None = None) -> float | None:
    """When the planner's current trajectory (``s``, a PlannerState) first meets a predicted
    footprint, or None (also while the last plan is younger than ``replan_interval``: no
    replan storm while an obstacle stays in the way). Checked as a plan is before it is taken:
    until the robot has crossed the live tracks' lanes, at least ``horizon`` and at most
    ``WAIT_CROSSING`` s of the rest of it (:func:`_lane_window`); over the horizon alone a
    robot driving at 0.8 m/s saw a crosser 1.5 s ahead, already inside its lane. ``t0``: the
    time at which the trajectory's clock read 0 (default ``s.t0``; a governed clock runs
    slower, and the planner passes now minus its parameter)."""
    if s.trajectory is None or (s.events and now - s.events[-1].time < config.replan_interval - 1e-9):
        return None
    t0 = s.t0 if t0 is None else t0
    return _lane_conflict(prediction, config, s.trajectory, now, inflation, t0=t0, start=max(now - t0, 0.0))


def yield_age(s, now: float) -> float | None:
    """How long the robot has followed its yield (the last plan, status "yield"), or None."""
    last = s.events[-1] if s.events else None
    if s.trajectory is None or last is None or last.status != "yield":
        return None
    return now - last.time


def yield_ended(config: ObstaclePredictionConfig, s, now: float) -> bool:
    """Has the robot followed its yield for ``replan_interval``? Then it plans on to the goal
    (reason "resume"). Before that the map's "blocked" does not replan it: the yield was chosen
    on the moving obstacles' predicted motion, and the cells they cover now move onto it."""
    age = yield_age(s, now)
    return age is not None and age >= config.replan_interval - 1e-9


def plan_against_prediction(planner, config: ObstaclePredictionConfig, prediction: ObstaclePrediction, s, now,
                            pose, speed, occupancy, field_, grid2, reason, goal, *, clock: float | None = None,
                            **limits):
    """The planner's replan with the prediction (:func:`plan_or_wait`). ``speed``: the robot's
    along its heading, negative when it backs. ``clock``: the current trajectory's parameter
    (s); at a "resume" of a wait the wait is kept (:func:`wait_stays_clear`; a PlanEvent with
    reason "resume", status "yield" and label "kept", the trajectory and its clock running on)
    unless the new plan is conflict-free and reaches the goal ``WAIT_GAIN`` s sooner than the
    rest of the wait."""
    out = plan_or_wait(planner, config, prediction, s, now, pose, speed, occupancy, field_, grid2, reason, goal,
                       **limits)
    if reason != "resume" or clock is None or not wait_stays_clear(planner, config, prediction, s, now, pose, clock,
                                                                    occupancy, field_, grid2):
        return out
    rest = s.trajectory.duration - min(max(clock, 0.0), s.trajectory.duration)
    if _conflict_free_to_goal(out) and out.trajectory.duration + WAIT_GAIN <= rest:
        return out
    # The new plan was made (and timed) but not taken.
    spent = out.events[-1].planning_time_s if len(out.events) > len(s.events) else 0.0
    event = dataclasses.replace(s.events[-1], time=now, reason="resume", status="yield", planning_time_s=spent)
    return _tag(dataclasses.replace(s, events=s.events + (event,)), "kept", prediction, now, config.horizon)


def _conflict_free_to_goal(s) -> bool:
    """Is the last plan of ``s`` a trajectory to the goal clear of the prediction ("clear",
    "swept@H" or "wait@D"; not a yield, a conflict, or no plan)?"""
    label = s.events[-1].prediction if s.events else ""
    return s.trajectory is not None and (label == "clear" or label.startswith(("swept@", "wait@")))


def plan_or_wait(planner, config: ObstaclePredictionConfig, prediction: ObstaclePrediction, s, now,
                 pose, speed, occupancy, field_, grid2, reason, goal, **limits):
    """The plan around the prediction (:func:`plan_around_prediction`), weighed, for a
    robot slower than ``WAIT_MAX_SPEED`` with a known static map, against waiting for the moving
    obstacles to pass (:func:`wait_option`): the wait is taken when it reaches the goal ``WAIT_GAIN`` s sooner than the plan's trajectory,
    or when the plan has no conflict-free trajectory (label "wait@D", D the wait in s)."""
    out = plan_around_prediction(planner, config, prediction, s, now, pose, speed, occupancy, field_, grid2,
                                 reason, goal, **limits)
    static = planner._static_footprint
    if static is None or abs(speed) > WAIT_MAX_SPEED or not prediction.live(now):
        return out
    planned = _conflict_free_to_goal(out)  # "clear" or "swept@H": plan_around_prediction makes no wait
    v_max = planner._config.limits.v_max if "limits" not in limits else limits["limits"].v_max
    if planned and out.trajectory.duration <= float(np.linalg.norm(goal - pose[:2])) / v_max + WAIT_GAIN:
        return out  # no wait can beat it
    wait = wait_option(planner, config, prediction, s, now, pose, occupancy, grid2, static, reason, goal,
                       **limits)
    if wait is None or (planned and wait[0].trajectory.duration + WAIT_GAIN > out.trajectory.duration):
        return out
    return _tag(wait[0], f"wait@{wait[1]:g}", prediction, now, config.horizon)


WAIT_MAX_SPEED = 0.35
"""m/s: a robot slower than this may wait where it stands (it stops within v^2 / (2 a_max),
0.12 m at the default limits; a yield's move is often still ending at its resume)."""
WAIT_MAX = 8.0
"""Longest wait (s) for the moving obstacles to pass that a replan considers."""
WAIT_STEP = 0.5
"""Waits tried: 0, WAIT_STEP, ..., WAIT_MAX (s)."""
WAIT_CROSSING = 6.0
"""s: a wait is checked against the prediction until the robot has crossed the moving obstacles'
lanes, but over at most this much of its driving."""
WAIT_GAIN = 1.0
"""A wait is taken over a conflict-free plan only when it reaches the goal this much (s) sooner."""


def wait_option(planner, config: ObstaclePredictionConfig, prediction: ObstaclePrediction, s, now, pose, occupancy,
                grid2, static, reason, goal, **limits):
    """Waiting where the robot stands for the moving obstacles to pass, then driving the plan
    made as if they were gone: (the planner state following it, the wait in s), or None.

    The pass plan is planned on the map with the cells the live tracks covered over the last
    half second set FREE, except the known static obstacles' (``static``, the footprint of the
    sensor map's prior); the wait is the shortest of 0, ``WAIT_STEP``, ... ``WAIT_MAX`` s after
    which standing, then driving it (a
    :class:`~ptm_drake.trajectory.DelayedTrajectory`), keeps the full inflation from every
    predicted footprint over the wait and until the robot has crossed the live tracks' lanes
    (at least ``horizon``, at most ``WAIT_CROSSING`` s of driving). Its status is "yield": the
    map's cells of the obstacles it waits for do not replan it, and after ``replan_interval``
    the next plan weighs it again."""
    from ptm_drake.trajectory import DelayedTrajectory

    cfg = planner._config
    occ = _without_tracks(config, prediction, now, occupancy, static, grid2)
    if occ is occupancy:
        return None  # the moving obstacles block nothing on the map: the plan is the pass plan
    passed = planner._plan(s, now, pose, 0.0, occ, planner._field_of(occ, grid2), grid2, reason, goal, **limits)
    if passed.trajectory is None or passed.inflation < cfg.inflation:
        return None
    # Checked over the wait and until the robot has crossed the moving obstacles' lanes (at least
    # the horizon, at most WAIT_CROSSING s of driving: the constant-velocity prediction decays).
    crossing = _lane_window(prediction, passed.trajectory, now, cfg.inflation, config)
    for delay in np.arange(0.0, WAIT_MAX + 1e-9, WAIT_STEP):
        delayed = DelayedTrajectory(passed.trajectory, float(delay))
        if least_clearance(prediction, delayed, now, now, delay + crossing, config.check_step) >= cfg.inflation:
            event = dataclasses.replace(passed.events[-1], status="yield")
            return dataclasses.replace(passed, trajectory=delayed, events=passed.events[:-1] + (event,)), float(delay)
    return None


def _without_tracks(config: ObstaclePredictionConfig, prediction: ObstaclePrediction, now: float, occupancy,
                    static, grid2):
    """The footprint map with the cells the live tracks covered over the last half second set
    FREE, except the known static obstacles' (``static``): the map as if the moving obstacles
    were gone; ``occupancy`` itself when they cover no OCCUPIED cell."""
    from ptm_drake.sensors import FREE

    lag = 0.5  # s: the sensor map's cells of a moving obstacle trail it (its period, the cell margin)
    margin = 0.5 * grid2.resolution * np.sqrt(2.0)
    moving = rasterize_obstacles(swept_footprints(prediction, now - lag, lag, config.check_step), grid2, margin)
    clear = moving & ~static & (occupancy == OCCUPIED)
    return np.where(clear, FREE, occupancy).astype(np.int8) if clear.any() else occupancy


def wait_stays_clear(planner, config: ObstaclePredictionConfig, prediction: ObstaclePrediction, s, now: float,
                     pose, clock: float, occupancy, field_, grid2) -> bool:
    """Is the wait the robot follows (its last plan labelled "wait@D" or "kept") still clear,
    so that its "resume" may keep it? The rest of it, from its parameter ``clock`` on, must
    have no predicted conflict until the robot has crossed the live tracks' lanes (as when the
    wait was chosen: at least ``horizon``, at most ``WAIT_CROSSING`` s) and keep the inflation
    (less ``check_slack``, the replan check's) on the map without the moving obstacles' cells.
    Without it every resume replans, and a new plan, not checked for a wait when the robot
    already drives faster than ``WAIT_MAX_SPEED``, may cross the lane the wait had timed."""
    from ptm_drake.systems.irpa_planner import rest_blocked

    last = s.events[-1] if s.events else None
    static = planner._static_footprint
    if s.trajectory is None or last is None or static is None or not (
            last.prediction.startswith("wait@") or last.prediction == "kept"):
        return False
    cfg = planner._config
    clock = min(max(float(clock), 0.0), s.trajectory.duration)
    if _lane_conflict(prediction, config, s.trajectory, now, cfg.inflation, t0=now - clock, start=clock) is not None:
        return False
    occ = _without_tracks(config, prediction, now, occupancy, static, grid2)
    passed_field = field_ if occ is occupancy else planner._field_of(occ, grid2)
    here = float(passed_field.distance(np.asarray(pose, float)[None, :2])[0])
    return not rest_blocked(cfg, s, pose, clock, passed_field, here)


def _lane_exit_time(prediction: ObstaclePrediction, trajectory, now: float, inflation: float, step: float,
                    start: float = 0.0) -> float:
    """How long (s after its parameter ``start``) until ``trajectory`` last comes within
    ``inflation`` of a live track's line of motion (:meth:`ObstaclePrediction.line_clearance`);
    0 if never."""
    times = np.arange(start, trajectory.duration + step, step)
    x, y, *_ = trajectory.at(times)
    on = prediction.line_clearance(np.column_stack([x, y]), now) < inflation
    return float(times[on].max()) - start + step if on.any() else 0.0


def _lane_window(prediction: ObstaclePrediction, trajectory, now: float, inflation: float,
                 config: ObstaclePredictionConfig, start: float = 0.0) -> float:
    """How long (s) of ``trajectory`` from its parameter ``start`` a plan is checked against
    the prediction before it is taken (or kept): until the robot has crossed the live tracks'
    lanes (:func:`_lane_exit_time`), at least ``horizon`` and at most ``WAIT_CROSSING``."""
    exit_time = _lane_exit_time(prediction, trajectory, now, inflation, config.check_step, start=start)
    return min(max(config.horizon, exit_time), WAIT_CROSSING)


def _lane_conflict(prediction: ObstaclePrediction, config: ObstaclePredictionConfig, trajectory, now: float,
                   inflation: float, *, t0: float, start: float) -> float | None:
    """:func:`~ptm_drake.obstacle_prediction.first_conflict` of ``trajectory`` (its clock read
    0 at ``t0``, its parameter now ``start``) over its lane window (:func:`_lane_window`): how
    every plan is checked against the prediction, before it is taken, kept or driven on."""
    window = _lane_window(prediction, trajectory, now, inflation, config, start=start)
    return first_conflict(prediction, trajectory, t0, now, window, config.check_step, inflation)


def plan_around_prediction(planner, config: ObstaclePredictionConfig, prediction: ObstaclePrediction, s, now,
                           pose, speed, occupancy, field_, grid2, reason, goal, **limits):
    """Plan around the obstacles' predicted sweep (``swept_horizons`` in turn) and take the
    first plan that keeps the full inflation and has no predicted conflict over ``horizon``,
    checked along its time parametrisation; else the plan on the sensor map alone (the
    reactive plan), marked "conflict" when it has one, or a yield out of the sweep when that
    keeps more. The PlanEvent's ``prediction`` says which ("swept@H", "clear", "conflict",
    "yield"). ``limits``: the governor's scaled limits, passed to every plan as to the reactive one.
    ``speed`` is signed (negative backing): a plan starts forward, at least from rest; a yield
    backing on goes on at it."""
    cfg = planner._config
    ahead = max(float(speed), 0.0)
    live = prediction.live(now)
    margin = 0.5 * grid2.resolution * np.sqrt(2.0)
    for horizon in (config.swept_horizons if live else ()):
        swept = rasterize_obstacles(swept_footprints(prediction, now, horizon, config.check_step), grid2, margin)
        if not swept.any():
            continue
        occ = np.where(swept, OCCUPIED, occupancy).astype(np.int8)
        out = planner._plan(s, now, pose, ahead, occ, planner._field_of(occ, grid2, moving=swept), grid2, reason,
                            goal, moving=swept, **limits)
        if out.trajectory is None or out.inflation < cfg.inflation:
            continue
        if _lane_conflict(prediction, config, out.trajectory, now, cfg.inflation, t0=now, start=0.0) is None:
            return _tag(out, f"swept@{horizon:g}", prediction, now, config.horizon)
    out = planner._plan(s, now, pose, ahead, occupancy, field_, grid2, reason, goal, **limits)
    if out.trajectory is not None and _lane_conflict(prediction, config, out.trajectory, now, cfg.inflation,
                                                     t0=now, start=0.0) is None:
        return _tag(out, "clear", prediction, now, config.horizon)
    if live:
        # No conflict-free plan to the goal: get out of the predicted sweep and wait there (the
        # next plan, within replan_interval, goes on to the goal), if that keeps more than the plan.
        kept = -math.inf if out.trajectory is None else least_clearance(
            prediction, out.trajectory, now, now, YIELD_LOOKAHEAD * config.horizon, config.check_step)
        # At the robot's full limits: the governor's limit scale (slower near obstacles) would
        # hold it in the sweep, and the yield is checked against the prediction at its own timing.
        escape = yield_trajectory(planner, config, prediction, now, pose, speed, field_, grid2, goal,
                                  previous_end=_yield_end(s))
        if escape is not None and escape[1] > kept:
            return _tag(_yielded(s, now, reason, *escape[::2]), "yield", prediction, now, config.horizon)
    if out.trajectory is None:
        return out
    return _tag(out, "conflict", prediction, now, config.horizon)


def _yield_end(s):
    """Where the yield the robot follows ends (x, y), or None when it follows no yield."""
    last = s.events[-1] if s.events else None
    if s.trajectory is None or last is None or last.prediction != "yield":
        return None
    return np.asarray(s.trajectory.at_scalar(s.trajectory.duration)[:2], dtype=float)


def yield_trajectory(planner, config: ObstaclePredictionConfig, prediction: ObstaclePrediction, now: float, pose,
                     speed: float, field_, grid2, goal, limits=None, previous_end=None):
    """The robot's best short move out of the predicted sweep: (trajectory, the least predicted
    clearance it keeps over the horizon, the least map distance it keeps), or None. ``speed``
    is the robot's along its heading (negative: it backs).

    Candidates: braking to a stand along the current heading, and straight moves of
    ``YIELD_DISTANCES`` along ``YIELD_DIRECTIONS`` headings (a DDR turns in place first; the
    trajectory's timing includes the turn; a move behind the robot it backs into, braking
    first if it moves: a :class:`~ptm_drake.trajectory.ReversedTrajectory`, with the shorter
    turn), each staying inside
    the planning bounds and nowhere nearer the map's occupied cells than min(inflation, the
    robot's distance now) (it may not drive into a static obstacle, and may leave the cells a
    moving obstacle covers now). Of those that keep the full inflation from every predicted
    footprint over ``YIELD_LOOKAHEAD`` horizons (waiting at their end), those ending off every
    moving obstacle's track first (:meth:`ObstaclePrediction.line_clearance` at least the
    inflation: a robot waiting there is clear however long the obstacle goes on, where a wait
    beside the predicted sweep is clear only for the look-ahead), then the one ending nearest
    the goal; if none keeps the inflation, the one keeping the most. ``previous_end``, the end of
    the yield the robot follows, is a candidate too, and among the moves as good (clear and
    off-track alike) it comes first: a yield that stays clear is driven on, not swapped every
    ``replan_interval`` for another that needs a turn first (the robot then turned in place
    from one to the next and never got out of the sweep)."""
    cfg = planner._config
    limits = cfg.limits if limits is None else limits
    here = float(field_.distance(pose[None, :2])[0])
    need = min(cfg.inflation, here - 0.02)
    lower = grid2.lower + cfg.robot_radius
    upper = grid2.lower + np.asarray(grid2.shape) * grid2.resolution - cfg.robot_radius
    best, best_key = None, None
    angles = 2.0 * math.pi * np.arange(YIELD_DIRECTIONS) / YIELD_DIRECTIONS
    # Braking along the way it moves (to a stand within 5 cm when at rest) is one candidate.
    braking = max(0.05, speed * speed / (2.0 * limits.a_max))
    moves = [(braking, float(pose[2]) + (math.pi if speed < 0 else 0.0), False)]
    moves += [(length, float(a), False) for length in YIELD_DISTANCES for a in angles]
    if previous_end is not None:
        offset = np.asarray(previous_end, float) - pose[:2]
        if float(np.hypot(*offset)) > 0.05:
            moves.append((float(np.hypot(*offset)), math.atan2(offset[1], offset[0]), True))
    for length, a, previous in moves:
        end = pose[:2] + length * np.array([math.cos(a), math.sin(a)])
        if np.any(end < lower) or np.any(end > upper):
            continue
        trajectory = _yield_move(pose, end, length, a, speed, limits, field_, need, cfg.inflation + field_.resolution)
        if trajectory is None:
            continue
        kept = least_clearance(prediction, trajectory, now, now, YIELD_LOOKAHEAD * config.horizon, config.check_step)
        clear = kept >= cfg.inflation
        off_track = bool(prediction.line_clearance(end, now)[0] >= cfg.inflation)
        key = (clear, off_track, previous, -float(np.linalg.norm(end - goal))) if clear else (clear, kept)
        if best_key is None or key > best_key:
            best, best_key = (trajectory, kept, max(need, 1e-3)), key
    return best


def _yield_move(pose, end, length: float, heading: float, speed: float, limits, field_, need: float, cap: float):
    """The straight move of ``length`` from ``pose`` to ``end`` (along ``heading``): backed into when it lies
    more than 90 degrees off the robot's heading (the shorter turn), else driven forward; None
    when a point of it, the braking stretch of a backing move included, is nearer the map's
    occupied cells than ``need``."""
    from ptm_drake.trajectory import BaseTrajectory, ReversedTrajectory

    points = np.vstack([pose[:2], end])
    if abs(math.remainder(heading - float(pose[2]), 2.0 * math.pi)) > 0.5 * math.pi:
        trajectory = ReversedTrajectory(points, limits, start_heading=float(pose[2]), start_speed=speed)
        return None if np.any(field_.distance(trajectory.sample(0.05)[1], cap=cap) < need) else trajectory
    samples = pose[:2] + np.linspace(0.0, 1.0, int(math.ceil(length / 0.05)) + 1)[:, None] * (end - pose[:2])
    if np.any(field_.distance(samples, cap=cap) < need):
        return None
    return BaseTrajectory(points, limits, start_speed=max(speed, 0.0), start_heading=float(pose[2]), max_deviation=0.0)


def _yielded(s, now: float, reason: str, trajectory, inflation: float):
    """The planner state following the yield ``trajectory`` (keeping ``inflation`` on the map) from ``now``."""
    from ptm_drake.systems.irpa_planner import ROUTE_SPACING, PlanEvent

    route = tuple((round(x, 3), round(y, 3)) for x, y in trajectory.sample(ROUTE_SPACING)[1].tolist())
    event = PlanEvent(now, reason, "yield", 0.0, "none", trajectory.length, trajectory.length, route)
    return dataclasses.replace(s, trajectory=trajectory, t0=now, hold=None, inflation=inflation,
                               replans=s.replans + 1, events=s.events + (event,))


def _tag(s, label: str, prediction: ObstaclePrediction, now: float, horizon: float):
    times = now + np.arange(0.0, horizon + 1e-9, 0.5)
    tracks = tuple(tuple((round(float(x), 3), round(float(y), 3)) for x, y in prediction.centres(k, times)[:, :2])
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
    environment = scenario.environment()
    static = environment.static
    dim = scenario.dim
    fixed = sensors if sensors is not None else SensorField(np.zeros((0, dim)), np.zeros(0))
    onboard = onboard_radius if sensor_position_port is not None else 0.0
    tracker = builder.AddNamedSystem("obstacle_tracker", ObstacleTrackerSystem(
        sensors=fixed, static_spheres=len(static.spheres), static_boxes=len(static.boxes), dim=dim, config=config,
        period=period, onboard_radius=onboard, z_band=z_band if dim == 3 else None,
        bounds=(environment.lower, environment.upper)))
    builder.Connect(obstacles.GetOutputPort("obstacles"), tracker.GetInputPort("obstacles"))
    if onboard > 0:
        builder.Connect(sensor_position_port, tracker.GetInputPort("sensor_position"))
    builder.Connect(tracker.GetOutputPort("predicted_obstacles"), planner.GetInputPort("predicted_obstacles"))
    return tracker
