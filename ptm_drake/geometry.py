"""Obstacles, distances and the complex obstacle function, vectorised with numpy.

Every query takes many points (or segments) at once. Distances are Euclidean
distances to the solid obstacle (0 inside), exactly as the scenario contract
defines them; segment queries are exact (the minimum over the whole segment),
never sampled.

The paper (Cui et al. 2024, "Complex barrier function") inflates each
obstacle O_i by the safe distance d_safe into an extended area O'_i and
defines ch(x) = inf inside any O'_i, 0 otherwise; :meth:`ObstacleSet.
complex_obstacle_function` is that function.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "Sphere",
    "Box",
    "ObstacleSet",
    "point_sphere_distance",
    "point_box_distance",
    "segment_sphere_distance",
    "segment_box_distance",
]


@dataclass(frozen=True)
class Sphere:
    """A ball (a circle in 2D) with ``center`` and ``radius``."""

    center: tuple[float, ...]
    radius: float


@dataclass(frozen=True)
class Box:
    """An axis-aligned box from corner ``lower`` to corner ``upper``."""

    lower: tuple[float, ...]
    upper: tuple[float, ...]


def point_sphere_distance(points, centers, radii):
    """Distances (N, S) from points (N, d) to solid balls, 0 inside."""
    diff = points[:, None, :] - centers[None, :, :]
    return np.maximum(np.sqrt(np.einsum("nsd,nsd->ns", diff, diff)) - radii[None, :], 0.0)


def point_box_distance(points, lowers, uppers):
    """Distances (N, B) from points (N, d) to solid boxes, 0 inside."""
    p = points[:, None, :]
    gap = np.maximum(np.maximum(lowers[None] - p, p - uppers[None]), 0.0)
    return np.sqrt(np.einsum("nbd,nbd->nb", gap, gap))


def segment_sphere_distance(a, b, centers, radii):
    """Exact minimum distance (N, S) from segments a->b (N, d) to solid balls."""
    u = b - a
    uu = np.einsum("nd,nd->n", u, u)
    w = centers[None, :, :] - a[:, None, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.einsum("nsd,nd->ns", w, u) / uu[:, None]
    t = np.where(uu[:, None] > 0.0, np.clip(t, 0.0, 1.0), 0.0)
    closest = a[:, None, :] + t[..., None] * u[:, None, :]
    diff = closest - centers[None, :, :]
    return np.maximum(np.sqrt(np.einsum("nsd,nsd->ns", diff, diff)) - radii[None, :], 0.0)


def segment_box_distance(a, b, lowers, uppers):
    """Exact minimum distance (N, B) from segments a->b (N, d) to solid boxes.

    Along p(t) = a + t (b - a) the squared distance to a box is a convex,
    piecewise-quadratic function of t whose pieces change where a coordinate
    crosses a face plane. We split [0, 1] at those crossings and minimise
    each quadratic in closed form on its piece.
    """
    n, dim = a.shape
    u = (b - a)[:, None, :]  # (N, 1, d)
    a3 = a[:, None, :]
    lo = lowers[None]
    hi = uppers[None]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        t_lo = (lo - a3) / u
        t_hi = (hi - a3) / u
    cuts = np.concatenate([t_lo, t_hi], axis=2)  # (N, B, 2d)
    cuts = np.where(np.isfinite(cuts), np.clip(cuts, 0.0, 1.0), 0.0)
    nb = lowers.shape[0]
    knots = np.concatenate([np.zeros((n, nb, 1)), np.sort(cuts, axis=2), np.ones((n, nb, 1))], axis=2)
    t0 = knots[..., :-1]  # (N, B, K)
    t1 = knots[..., 1:]
    tm = 0.5 * (t0 + t1)
    # Coordinates at each piece's midpoint decide which face term is active.
    pm = a3[..., None, :] + tm[..., None] * u[..., None, :]  # (N, B, K, d)
    below = pm < lo[..., None, :]
    above = pm > hi[..., None, :]
    ref = np.where(below, lo[..., None, :], np.where(above, hi[..., None, :], 0.0))
    active = below | above
    # Active coordinate term: (a_i - ref_i + t u_i)^2 = A t^2 + B t + C.
    c0 = np.where(active, a3[..., None, :] - ref, 0.0)
    c1 = np.where(active, np.broadcast_to(u[..., None, :], c0.shape), 0.0)
    qa = np.sum(c1 * c1, axis=-1)
    qb = 2.0 * np.sum(c0 * c1, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        t_star = np.where(qa > 0.0, -qb / (2.0 * qa), t0)
    t_star = np.clip(t_star, t0, t1)
    # Evaluate the distance at the minimiser itself: the expanded quadratic
    # loses ~sqrt(eps) (up to 1e-7) where the segment grazes the box. The
    # (1 - t) a + t b form is exact at the endpoints.
    ts = t_star[..., None]
    ps = (1.0 - ts) * a3[..., None, :] + ts * b[:, None, None, :]
    gap = np.maximum(np.maximum(lo[..., None, :] - ps, ps - hi[..., None, :]), 0.0)
    d2 = np.einsum("nbkd,nbkd->nbk", gap, gap)
    return np.sqrt(d2.min(axis=2))


class ObstacleSet:
    """Spheres and boxes in R^d, each inflated by ``safe_distance``.

    ``distances`` are to the real (uninflated) surfaces; ``clearance`` is the
    smallest distance minus ``safe_distance``, so a point is valid exactly when
    its clearance is positive (the scenario contract's rule).
    """

    def __init__(self, dim: int, spheres=(), boxes=(), safe_distance: float = 0.0):
        self.dim = int(dim)
        self.safe_distance = float(safe_distance)
        self.spheres = tuple(spheres)
        self.boxes = tuple(boxes)
        self.centers = np.array([s.center for s in self.spheres], dtype=float).reshape(-1, self.dim)
        self.radii = np.array([s.radius for s in self.spheres], dtype=float).reshape(-1)
        self.lowers = np.array([b.lower for b in self.boxes], dtype=float).reshape(-1, self.dim)
        self.uppers = np.array([b.upper for b in self.boxes], dtype=float).reshape(-1, self.dim)
        # Cached for the Lipschitz pre-filter of segment checks.
        self._box_centers = 0.5 * (self.lowers + self.uppers)
        self._box_half = 0.5 * (self.uppers - self.lowers)

    @property
    def count(self) -> int:
        return len(self.spheres) + len(self.boxes)

    def _as_points(self, points) -> np.ndarray:
        p = np.asarray(points, dtype=float)
        if p.ndim == 1:
            p = p[None, :]
        if p.shape[-1] != self.dim:
            raise ValueError(f"expected points of dimension {self.dim}, got shape {p.shape}")
        return p

    def distances(self, points) -> np.ndarray:
        """Distances (N, M) from each point to each obstacle (spheres first)."""
        p = self._as_points(points)
        return np.concatenate(
            [
                point_sphere_distance(p, self.centers, self.radii),
                point_box_distance(p, self.lowers, self.uppers),
            ],
            axis=1,
        )

    def clearance(self, points) -> np.ndarray:
        """min_i dist(point, O_i) - d_safe, (N,); +inf when there is no obstacle."""
        p = self._as_points(points)
        if self.count == 0:
            return np.full(p.shape[0], np.inf)
        return self.distances(p).min(axis=1) - self.safe_distance

    def complex_obstacle_function(self, points) -> np.ndarray:
        """The paper's ch(x): +inf inside any extended area O'_i, else 0."""
        return np.where(self.clearance(points) > 0.0, 0.0, np.inf)

    def segment_clearance(self, a, b) -> np.ndarray:
        """Exact min over each segment of the clearance, (N,)."""
        a = self._as_points(a)
        b = self._as_points(b)
        if self.count == 0:
            return np.full(a.shape[0], np.inf)
        parts = []
        if len(self.spheres):
            parts.append(segment_sphere_distance(a, b, self.centers, self.radii))
        if len(self.boxes):
            parts.append(segment_box_distance(a, b, self.lowers, self.uppers))
        return np.concatenate(parts, axis=1).min(axis=1) - self.safe_distance

    def segments_free(self, a, b) -> np.ndarray:
        """True where the whole segment keeps clearance > 0, (N,).

        Distance is 1-Lipschitz, so a segment whose midpoint is farther than
        half its length (plus d_safe) from an obstacle cannot touch it; only
        the remaining segment/obstacle pairs get the exact test.
        """
        a = self._as_points(a)
        b = self._as_points(b)
        n = a.shape[0]
        if self.count == 0:
            return np.ones(n, dtype=bool)
        mid = 0.5 * (a + b)
        half = 0.5 * np.linalg.norm(b - a, axis=1)
        free = np.ones(n, dtype=bool)
        margin = half + self.safe_distance
        if len(self.spheres):
            near = point_sphere_distance(mid, self.centers, self.radii) <= margin[:, None]
            rows = np.nonzero(near.any(axis=1))[0]
            if rows.size:
                d = segment_sphere_distance(a[rows], b[rows], self.centers, self.radii)
                hit = (d <= self.safe_distance) & near[rows]
                free[rows[hit.any(axis=1)]] = False
        if len(self.boxes):
            near = point_box_distance(mid, self.lowers, self.uppers) <= margin[:, None]
            rows = np.nonzero(near.any(axis=1) & free)[0]
            if rows.size:
                cols = np.nonzero(near[rows].any(axis=0))[0]
                d = segment_box_distance(a[rows], b[rows], self.lowers[cols], self.uppers[cols])
                hit = (d <= self.safe_distance) & near[np.ix_(rows, cols)]
                free[rows[hit.any(axis=1)]] = False
        return free

    def translated(self, sphere_centers=None, box_offsets=None) -> "ObstacleSet":
        """A copy with sphere centres replaced and boxes shifted (used for dynamic snapshots)."""
        spheres = self.spheres
        if sphere_centers is not None:
            spheres = [Sphere(tuple(map(float, c)), s.radius) for c, s in zip(sphere_centers, self.spheres)]
        boxes = self.boxes
        if box_offsets is not None:
            boxes = [
                Box(tuple(map(float, np.add(bx.lower, o))), tuple(map(float, np.add(bx.upper, o))))
                for bx, o in zip(self.boxes, box_offsets)
            ]
        return ObstacleSet(self.dim, spheres, boxes, self.safe_distance)

    @staticmethod
    def union(sets: list["ObstacleSet"]) -> "ObstacleSet":
        if not sets:
            raise ValueError("union of no obstacle sets")
        dim = sets[0].dim
        spheres = [s for o in sets for s in o.spheres]
        boxes = [b for o in sets for b in o.boxes]
        return ObstacleSet(dim, spheres, boxes, sets[0].safe_distance)
