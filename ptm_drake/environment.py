"""A workspace: bounds, static obstacles and obstacles that move with time.

Motion follows the scenario contract: an obstacle with a ``velocity`` moves
linearly and reflects off the bounds (its whole extent stays inside them); one
with ``waypoints`` moves along the looped polyline at ``speed``. A box with
waypoints keeps its size and its centre follows the waypoints.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ptm_drake.geometry import Box, ObstacleSet, Sphere

__all__ = ["LinearMotion", "WaypointMotion", "DynamicObstacle", "Environment"]


def reflect(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Fold x (..., dim) into [lo, hi] per axis as a point bouncing between two walls would be
    (an axis with lo == hi stays at lo)."""
    x = np.asarray(x, float)
    span = hi - lo
    moving = span > 0.0
    period = np.where(moving, 2.0 * span, 1.0)
    r = np.mod(x - lo, period)
    return np.where(moving, lo + np.where(r <= span, r, period - r), np.broadcast_to(lo, x.shape))


def half_extent(shape: Sphere | Box) -> np.ndarray:
    """Radius (per axis) or half sizes of ``shape``: how far it reaches from its centre."""
    if isinstance(shape, Sphere):
        return np.full(len(shape.center), float(shape.radius))
    return 0.5 * (np.asarray(shape.upper, float) - np.asarray(shape.lower, float))


@dataclass(frozen=True)
class LinearMotion:
    """Constant velocity, reflected off the bounds."""

    velocity: tuple[float, ...]


@dataclass(frozen=True)
class WaypointMotion:
    """Piecewise-linear motion along looped waypoints at constant speed."""

    waypoints: tuple[tuple[float, ...], ...]
    speed: float

    def position(self, t: float) -> np.ndarray:
        pts = np.asarray(self.waypoints, dtype=float)
        if len(pts) == 1 or self.speed == 0.0:
            return pts[0].copy()
        loop = np.vstack([pts, pts[:1]])
        seg = np.linalg.norm(np.diff(loop, axis=0), axis=1)
        total = seg.sum()
        if total == 0.0:
            return pts[0].copy()
        s = np.mod(self.speed * t, total)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        i = int(np.searchsorted(cum, s, side="right") - 1)
        i = min(i, len(seg) - 1)
        frac = 0.0 if seg[i] == 0.0 else (s - cum[i]) / seg[i]
        return loop[i] + frac * (loop[i + 1] - loop[i])


@dataclass(frozen=True)
class DynamicObstacle:
    """A sphere or box (its pose at t = 0) and how it moves."""

    shape: Sphere | Box
    motion: LinearMotion | WaypointMotion

    def _reference(self) -> tuple[np.ndarray, np.ndarray]:
        """(reference point, half extent): centre and radius/half-size."""
        if isinstance(self.shape, Sphere):
            centre = np.asarray(self.shape.center, float)
        else:
            centre = 0.5 * (np.asarray(self.shape.lower, float) + np.asarray(self.shape.upper, float))
        return centre, half_extent(self.shape)

    def center_at(self, t: float, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        c0, half = self._reference()
        if isinstance(self.motion, WaypointMotion):
            return self.motion.position(t)
        lo = np.minimum(lower + half, c0)
        hi = np.maximum(upper - half, c0)
        return reflect(c0 + np.asarray(self.motion.velocity, float) * t, lo, hi)

    def shape_at(self, t: float, lower: np.ndarray, upper: np.ndarray) -> Sphere | Box:
        c = self.center_at(t, lower, upper)
        if isinstance(self.shape, Sphere):
            return Sphere(tuple(map(float, c)), self.shape.radius)
        _, half = self._reference()
        return Box(tuple(map(float, c - half)), tuple(map(float, c + half)))


@dataclass
class Environment:
    """Bounds, static obstacles, dynamic obstacles and the safe distance."""

    lower: np.ndarray
    upper: np.ndarray
    static: ObstacleSet
    dynamic: list[DynamicObstacle] = field(default_factory=list)

    @property
    def dim(self) -> int:
        return int(len(self.lower))

    @property
    def safe_distance(self) -> float:
        return self.static.safe_distance

    @property
    def is_dynamic(self) -> bool:
        return bool(self.dynamic)

    def obstacles_at(self, t: float = 0.0) -> ObstacleSet:
        """All obstacles frozen at time t (static ones plus dynamic snapshots)."""
        if not self.dynamic:
            return self.static
        spheres = list(self.static.spheres)
        boxes = list(self.static.boxes)
        for d in self.dynamic:
            s = d.shape_at(t, self.lower, self.upper)
            (spheres if isinstance(s, Sphere) else boxes).append(s)
        return ObstacleSet(self.dim, spheres, boxes, self.static.safe_distance)

    def in_bounds(self, points) -> np.ndarray:
        p = np.atleast_2d(np.asarray(points, float))
        return np.all((p >= self.lower) & (p <= self.upper), axis=1)
