"""Tracking the moving obstacles the sensors see, and predicting where they will be.

No pydrake here: :class:`~ptm_drake.systems.obstacle_predictor.ObstacleTrackerSystem`
runs this in the closed loop, and the planner
(:class:`~ptm_drake.systems.irpa_planner.IrpaPlannerSystem`) checks its plans against
what :class:`ObstaclePrediction` says.

Our reading (docs/simulation.md, "Predicting the moving obstacles"):

* **What is observed.** A moving obstacle is *seen* at a sensor update when
  some part of it lies within a sensor's coverage (a fixed sensor or the
  robot's onboard one): the same rule by which the sensor map marks its
  cells. A seen obstacle's centre is measured exactly and its identity is
  known (the scenario's order): an object-level sensor with perfect
  association. We do not segment the sensor map's cells into objects (the
  0.25 m cells quantise a centre by up to a cell, and two obstacles that
  touch merge), so the tracker reads the obstacles' true poses restricted
  to what the sensors cover.
* **The model.** Constant velocity: an alpha-beta filter per obstacle
  (``position_gain`` alpha, ``velocity_gain`` beta; both 1 by default, since
  the measurement is exact: the velocity is the last finite difference). A track not seen for ``max_age`` seconds is
  dropped from the prediction (the sensor map keeps its last cells).
  Predicted shapes grow by ``growth`` metres per second of look-ahead (the
  obstacle may turn: a waypoint corner, another's path).
* **Walls.** With the room's bounds known (``reflect_at_bounds``, on), a
  predicted centre reflects off them as a body bouncing off a wall, its whole
  extent inside: an obstacle cannot go on through a wall, and the straight
  prediction put it there (and so missed it coming back). This is the
  simulated world's own motion rule for its linearly moving obstacles, so for
  them the prediction is exact; for obstacles that turn elsewhere (waypoint
  motion, people) it is only the wall.
* **For a ground robot** in a 3D map a predicted shape counts where it
  meets the robot's height band (``z_band``): a sphere's footprint is the
  disc of its cross-section nearest the band, a box's the rectangle of its
  (x, y) extent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ptm_drake.environment import half_extent, reflect
from ptm_drake.geometry import Box, ObstacleSet, Sphere

__all__ = ["ObstaclePredictionConfig", "Track", "ObstaclePrediction", "observe", "update_tracks",
           "first_conflict", "least_clearance", "standing_clearance", "swept_footprints", "prediction_errors"]


@dataclass(frozen=True)
class ObstaclePredictionConfig:
    """The tracker's filter and the planner's use of its prediction."""

    horizon: float = 1.5
    """Look-ahead (s) of the planner's time-indexed checks. 3 s made the robot shuttle beside a
    fast crosser's line without ever crossing it (docs/simulation.md, "Predicting the moving
    obstacles"); the constant-velocity error at 3 s is metres where the obstacles bounce."""
    check_step: float = 0.1
    """Time step (s) of those checks along the plan's time parametrisation."""
    position_gain: float = 1.0
    """alpha of the alpha-beta filter (1: the measurement is exact)."""
    velocity_gain: float = 1.0
    """beta of the alpha-beta filter (1: the velocity is the last finite difference). With exact
    measurements smoothing only slows the recovery after a bounce (docs/simulation.md: the
    3 s error's 90th percentile on crossing-fast is 5.8 m at 1.0, 5.9 at 0.7, 6.0 at 0.4)."""
    max_age: float = 1.0
    """A track not seen for this long (s) is not predicted."""
    growth: float = 0.05
    """Predicted shapes grow by this (m) per second of look-ahead."""
    replan_interval: float = 1.0
    """A predicted conflict triggers a replan at most this often (s) after the last plan."""
    swept_horizons: tuple[float, ...] = (1.5,)
    """A replan first plans around the obstacles' predicted sweep over each of these
    look-aheads (s) in turn, then, if none gives a conflict-free plan, on the sensor map
    alone (the reactive plan)."""
    reflect_at_bounds: bool = True
    """Predicted centres reflect off the room's bounds (module docstring, "Walls"); False:
    straight on through them."""

    def __post_init__(self):
        for name in ("horizon", "check_step", "max_age"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"ObstaclePredictionConfig.{name} must be a finite number > 0")
        if not (0 < self.position_gain <= 1 and 0 <= self.velocity_gain <= 2):
            raise ValueError("ObstaclePredictionConfig: position_gain in (0, 1], velocity_gain in [0, 2]")
        if self.growth < 0 or self.replan_interval < 0 or any(not h > 0 for h in self.swept_horizons):
            raise ValueError("ObstaclePredictionConfig: growth, replan_interval >= 0, swept_horizons > 0")


@dataclass(frozen=True)
class Track:
    """One moving obstacle as the tracker knows it."""

    index: int
    """Which moving obstacle (its place among the scenario's dynamic obstacles)."""
    shape: Sphere | Box
    """The obstacle's shape as last seen (its size; its place is ``position``)."""
    position: tuple[float, ...]
    """Filtered centre at ``time``."""
    velocity: tuple[float, ...]
    time: float
    """When it was last seen (s)."""
    observations: int = 1

    def centre_at(self, t, bounds=None) -> np.ndarray:
        """Predicted centres at times t (shape t.shape + (dim,)); with ``bounds`` (lower,
        upper) reflected off them, the shape's whole extent inside (as the environment's
        bouncing obstacles move)."""
        t = np.asarray(t, float)
        c0 = np.asarray(self.position, float)
        straight = c0[None, :] + np.asarray(self.velocity, float)[None, :] * (t.reshape(-1, 1) - self.time)
        if bounds is None:
            return straight
        # As the environment moves its bouncing obstacles (DynamicObstacle.center_at).
        half = half_extent(self.shape)
        lo = np.minimum(np.asarray(bounds[0], float) + half, c0)
        hi = np.maximum(np.asarray(bounds[1], float) - half, c0)
        return reflect(straight, lo, hi)


@dataclass(frozen=True)
class ObstaclePrediction:
    """What the tracker outputs: its tracks at ``time``, and how to read them."""

    time: float = 0.0
    tracks: tuple[Track, ...] = ()
    growth: float = 0.05
    max_age: float = 1.0
    z_band: tuple[float, float] | None = None
    """The ground robot's height band in a 3D map (None in 2D)."""
    bounds: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    """(lower, upper) of the room the obstacles move in: predicted centres reflect off its
    walls (None: they go straight on)."""

    def __deepcopy__(self, memo):
        return self  # frozen and immutable: Drake's copies of the abstract state may share it

    def centres(self, track: Track, t) -> np.ndarray:
        """``track``'s predicted centres at times t, reflected off ``bounds`` when known."""
        return track.centre_at(t, self.bounds)

    def live(self, now: float) -> tuple[Track, ...]:
        """The tracks seen within ``max_age`` of ``now``."""
        return tuple(k for k in self.tracks if now - k.time <= self.max_age + 1e-9)

    def footprint_clearance(self, points, times, now: float) -> np.ndarray:
        """Distance (N,) of each (x, y) point at its time to the nearest predicted footprint
        (inf without live tracks); the shapes grow by ``growth`` per second past ``now``."""
        p = np.atleast_2d(np.asarray(points, float))[:, :2]
        t = np.broadcast_to(np.asarray(times, float), (len(p),))
        out = np.full(len(p), np.inf)
        grow = self.growth * np.maximum(t - now, 0.0)
        for k in self.live(now):
            c = self.centres(k, t)
            footprint = _footprint(k.shape, c, self.z_band)
            if footprint is None:
                continue
            kind, centre, size = footprint
            if kind == "disc":
                d = np.linalg.norm(p - centre, axis=1) - size
            else:
                gap = np.maximum(np.abs(p - centre) - size, 0.0)
                d = np.linalg.norm(gap, axis=1)
            out = np.minimum(out, d - grow)
        return out

    def line_clearance(self, points, now: float, min_speed: float = 0.05) -> np.ndarray:
        """Distance (N,) of each (x, y) point to the nearest live track's line of motion (the
        line through its centre along its velocity, both ways: obstacles bounce back along
        it) minus the footprint's half width across that line; inf where no live track moves
        faster than ``min_speed`` (m/s). A point this far clear is off every moving obstacle's
        track: a robot may wait there however the obstacle goes on along it."""
        p = np.atleast_2d(np.asarray(points, float))[:, :2]
        out = np.full(len(p), np.inf)
        for k in self.live(now):
            v = np.asarray(k.velocity, float)[:2]
            speed = float(np.linalg.norm(v))
            if not speed > min_speed:
                continue
            kind, centre, size = _footprint(k.shape, np.asarray(k.position, float)[None, :], self.z_band)
            normal = np.array([-v[1], v[0]]) / speed
            half = float(size[0]) if kind == "disc" else float(size[0] @ np.abs(normal))
            # (_footprint marks a shape that misses the band with a radius -inf or half sizes -1e9.)
            if not half > -1e8:
                continue
            out = np.minimum(out, np.abs((p - centre[0]) @ normal) - half)
        return out


def _footprint(shape, centres: np.ndarray, z_band):
    """("disc", (N, 2) centres, (N,) radii) or ("rect", (N, 2) centres, (N, 2) half sizes) of the
    shape placed at ``centres`` (N, dim), or None where it misses the band everywhere.
    Placements that miss the band get radius -inf (never near)."""
    c = np.asarray(centres, float)
    if isinstance(shape, Sphere):
        r = np.full(len(c), float(shape.radius))
        if c.shape[1] == 3 and z_band is not None:
            dz = np.maximum(0.0, np.maximum(z_band[0] - c[:, 2], c[:, 2] - z_band[1]))
            r = np.where(dz < r, np.sqrt(np.maximum(r * r - dz * dz, 0.0)), -np.inf)
        return "disc", c[:, :2], r
    half = 0.5 * (np.asarray(shape.upper, float) - np.asarray(shape.lower, float))
    size = np.broadcast_to(half[:2], (len(c), 2)).copy()
    if c.shape[1] == 3 and z_band is not None:
        misses = (c[:, 2] + half[2] <= z_band[0]) | (c[:, 2] - half[2] >= z_band[1])
        size[misses] = -1e9  # the gap is huge: never near
    return "rect", c[:, :2], size


def _centre(shape) -> np.ndarray:
    if isinstance(shape, Sphere):
        return np.asarray(shape.center, float)
    return 0.5 * (np.asarray(shape.lower, float) + np.asarray(shape.upper, float))


def _shape_distance(shape, point: np.ndarray) -> float:
    if isinstance(shape, Sphere):
        return max(float(np.linalg.norm(point - np.asarray(shape.center, float))) - shape.radius, 0.0)
    gap = np.maximum(np.maximum(np.asarray(shape.lower, float) - point, point - np.asarray(shape.upper, float)), 0.0)
    return float(np.linalg.norm(gap))


def observe(shapes, sensor_positions, sensor_radii) -> np.ndarray:
    """Bool (K,): is some part of shape k within some sensor's coverage disc (ball)?"""
    pos = np.atleast_2d(np.asarray(sensor_positions, float)) if len(sensor_positions) else np.zeros((0, 1))
    radii = np.asarray(sensor_radii, float).reshape(-1)
    seen = np.zeros(len(shapes), dtype=bool)
    for k, shape in enumerate(shapes):
        for s, r in zip(pos, radii):
            if _shape_distance(shape, s[:len(_centre(shape))]) <= r:
                seen[k] = True
                break
    return seen


def update_tracks(tracks: tuple[Track, ...], seen: dict, now: float,
                  config: ObstaclePredictionConfig) -> tuple[Track, ...]:
    """The tracks after the observations ``seen`` ({index: shape}) at time ``now``.

    Constant-velocity alpha-beta filter: predict each seen track to ``now``,
    correct its position by alpha and its velocity by beta / dt times the
    residual; a new track starts at rest (its velocity unknown until the
    second sighting). Unseen tracks are kept as they were."""
    by_index = {k.index: k for k in tracks}
    for index, shape in seen.items():
        z = _centre(shape)
        old = by_index.get(index)
        if old is None or now - old.time > config.max_age + 1e-9:
            by_index[index] = Track(index, shape, tuple(map(float, z)), (0.0,) * len(z), float(now), 1)
            continue
        dt = now - old.time
        if dt <= 0:
            continue
        p0, v0 = np.asarray(old.position), np.asarray(old.velocity)
        predicted = p0 + v0 * dt
        residual = z - predicted
        if old.observations == 1:  # second sighting: the finite difference
            v = (z - p0) / dt
            p = z
        else:
            p = predicted + config.position_gain * residual
            v = v0 + config.velocity_gain * residual / dt
        by_index[index] = Track(index, shape, tuple(map(float, p)), tuple(map(float, v)), float(now),
                                old.observations + 1)
    return tuple(by_index[i] for i in sorted(by_index))


def first_conflict(prediction: ObstaclePrediction, trajectory, t0: float, now: float, horizon: float,
                   step: float, inflation: float) -> float | None:
    """The first time in [now, now + horizon] at which ``trajectory`` (started at ``t0``,
    a :class:`~ptm_drake.trajectory.BaseTrajectory`; after its end the robot waits at its
    last pose) comes within ``inflation`` of a predicted footprint, or None."""
    if not prediction.live(now):
        return None
    times = now + np.arange(0.0, horizon + 1e-9, step)
    x, y, *_ = trajectory.at(times - t0)
    clearance = prediction.footprint_clearance(np.column_stack([x, y]), times, now)
    bad = np.nonzero(clearance < inflation)[0]
    return float(times[bad[0]]) if bad.size else None


def least_clearance(prediction: ObstaclePrediction, trajectory, t0: float, now: float, horizon: float,
                    step: float) -> float:
    """The least distance over [now, now + horizon] (every ``step``) between ``trajectory``'s
    point (started at ``t0``; after its end the robot waits at its last pose) and the predicted
    footprints at the same instant; inf without live tracks."""
    if not prediction.live(now):
        return math.inf
    times = now + np.arange(0.0, horizon + 1e-9, step)
    x, y, *_ = trajectory.at(times - t0)
    return float(prediction.footprint_clearance(np.column_stack([x, y]), times, now).min())


def standing_clearance(prediction: ObstaclePrediction, position, now: float, horizon: float, step: float) -> float:
    """The least distance over [now, now + horizon] between a robot standing at ``position``
    (x, y) and the predicted footprints: what a stop there would keep; inf without live tracks."""
    if not prediction.live(now):
        return math.inf
    times = now + np.arange(0.0, horizon + 1e-9, step)
    points = np.repeat(np.asarray(position, float)[None, :2], len(times), axis=0)
    return float(prediction.footprint_clearance(points, times, now).min())


def swept_footprints(prediction: ObstaclePrediction, now: float, horizon: float, step: float) -> ObstacleSet:
    """2D obstacles covering each live track's predicted footprint at now, now + step, ...,
    now + horizon (each grown as the prediction says), for planning around the sweep."""
    times = now + np.arange(0.0, horizon + 1e-9, step)
    spheres, boxes = [], []
    grow = prediction.growth * (times - now)
    for k in prediction.live(now):
        kind, centre, size = _footprint(k.shape, prediction.centres(k, times), prediction.z_band)
        for i in range(len(times)):
            if kind == "disc":
                if np.isfinite(size[i]) and size[i] > 0:
                    spheres.append(Sphere(tuple(map(float, centre[i])), float(size[i] + grow[i])))
            elif np.all(size[i] >= 0):
                h = size[i] + grow[i]
                boxes.append(Box(tuple(map(float, centre[i] - h)), tuple(map(float, centre[i] + h))))
    return ObstacleSet(2, spheres, boxes)


def prediction_errors(environment, times, lookaheads, config: ObstaclePredictionConfig = ObstaclePredictionConfig(),
                      period: float = 0.2) -> dict:
    """Offline check of the constant-velocity tracker on an environment's true motion.

    Every moving obstacle is observed every ``period`` over ``times`` (seen
    everywhere: the model's error, not the coverage's); at each update the
    prediction ``lookaheads`` seconds ahead is compared with the truth (reflected off the
    environment's bounds with ``config.reflect_at_bounds``, as in the closed loop).
    Returns {lookahead: array of centre errors (m)}.
    """
    tracks: tuple[Track, ...] = ()
    errors = {h: [] for h in lookaheads}
    lo, hi = np.asarray(environment.lower, float), np.asarray(environment.upper, float)
    bounds = (tuple(lo), tuple(hi)) if config.reflect_at_bounds else None
    for now in times:
        seen = {i: d.shape_at(now, lo, hi) for i, d in enumerate(environment.dynamic)}
        tracks = update_tracks(tracks, seen, float(now), config)
        for h in lookaheads:
            for k in tracks:
                if k.observations < 2:
                    continue
                truth = environment.dynamic[k.index].center_at(now + h, lo, hi)
                errors[h].append(float(np.linalg.norm(k.centre_at([now + h], bounds)[0] - truth)))
    return {h: np.asarray(v) for h, v in errors.items()}
