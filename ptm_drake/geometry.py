"""Obstacles, distances and the complex obstacle function, vectorised with numpy.

Every query takes many points (or segments) at once. Distances are Euclidean
distances to the solid obstacle (0 inside), exactly as the scenario contract
defines them; segment queries are exact (the minimum over the whole segment),
never sampled.

The paper (Cui et al. 2024, "Complex barrier function") inflates each
obstacle O_i by the safe distance d_safe into an extended area O'_i and
defines ch(x) = inf inside any O'_i, 0 otherwise; :meth:`ObstacleSet.
complex_obstacle_function` is that function.

The numpy functions here are the reference implementation. ObstacleSet answers
its queries with the compiled kernels of :mod:`ptm_drake._geometry_kernels`
(ports of the same arithmetic, plus a bucket grid for large sets; see
docs/performance.md) when that extension is built, else with the numpy code.
"""

from __future__ import annotations

import copy
import logging
from dataclasses import dataclass

import numpy as np

try:
    from ptm_drake import _geometry_kernels
except ImportError:  # e.g. a checkout where the extension was never built
    _geometry_kernels = None
    logging.getLogger(__name__).info(
        "ptm_drake._geometry_kernels is not built: obstacle queries run on the slower numpy code"
    )

INDEX_MIN_OBSTACLES = 64
"""Sets with more obstacles than this get the kernels' bucket grid (read at construction)."""

__all__ = [
    "Sphere",
    "Box",
    "ObstacleSet",
    "point_sphere_distance",
    "point_box_distance",
    "segment_sphere_distance",
    "segment_box_distance",
    "compiled_kernels_loaded",
]


def compiled_kernels_loaded() -> bool:
    """True when ObstacleSet queries run on the compiled kernels."""
    return _geometry_kernels is not None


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
    """Exact minimum distance (N, B) from segments a->b (N, d) to solid boxes."""
    n, dim = a.shape
    nb = lowers.shape[0]
    pa = np.broadcast_to(a[:, None, :], (n, nb, dim)).reshape(-1, dim)
    pb = np.broadcast_to(b[:, None, :], (n, nb, dim)).reshape(-1, dim)
    lo = np.broadcast_to(lowers[None], (n, nb, dim)).reshape(-1, dim)
    hi = np.broadcast_to(uppers[None], (n, nb, dim)).reshape(-1, dim)
    return segment_box_distance_pairs(pa, pb, lo, hi).reshape(n, nb)


def segment_box_distance_pairs(a, b, lo, hi):
    """Exact minimum distance (P,) from each segment a[k]->b[k] to box [lo[k], hi[k]].

    Along p(t) = a + t (b - a) the squared distance to a box is a convex,
    piecewise-quadratic function of t whose pieces change where a coordinate
    crosses a face plane. We split [0, 1] at those crossings and minimise
    each quadratic in closed form on its piece.
    """
    u = b - a  # (P, d)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        cuts = np.concatenate([(lo - a) / u, (hi - a) / u], axis=1)  # (P, 2d)
    cuts = np.where(np.isfinite(cuts), np.clip(cuts, 0.0, 1.0), 0.0)
    cuts.sort(axis=1)
    p = a.shape[0]
    knots = np.concatenate([np.zeros((p, 1)), cuts, np.ones((p, 1))], axis=1)
    t0 = knots[:, :-1]  # (P, K)
    t1 = knots[:, 1:]
    tm = 0.5 * (t0 + t1)
    # Coordinates at each piece's midpoint decide which face term is active.
    a3, u3, lo3, hi3 = a[:, None, :], u[:, None, :], lo[:, None, :], hi[:, None, :]
    pm = a3 + tm[..., None] * u3  # (P, K, d)
    below = pm < lo3
    above = pm > hi3
    # Active coordinate term: (a_i - ref_i + t u_i)^2 = A t^2 + B t + C.
    c0 = np.where(below, a3 - lo3, np.where(above, a3 - hi3, 0.0))
    c1 = np.where(below | above, u3, 0.0)
    qa = np.einsum("pkd,pkd->pk", c1, c1)
    qb = 2.0 * np.einsum("pkd,pkd->pk", c0, c1)
    with np.errstate(invalid="ignore", divide="ignore"):
        t_star = np.where(qa > 0.0, -qb / (2.0 * qa), t0)
    t_star = np.minimum(np.maximum(t_star, t0), t1)
    # Evaluate the distance at the minimiser itself: the expanded quadratic
    # loses ~sqrt(eps) (up to 1e-7) where the segment grazes the box. The
    # (1 - t) a + t b form is exact at the endpoints.
    ts = t_star[..., None]
    ps = (1.0 - ts) * a3 + ts * b[:, None, :]
    gap = np.maximum(np.maximum(lo3 - ps, ps - hi3), 0.0)
    d2 = np.einsum("pkd,pkd->pk", gap, gap)
    # A piece whose midpoint lies in the box runs through it: distance exactly 0 (its
    # minimiser, the piece's end on a face, can round to a point 1e-16 outside).
    d2 = np.where((below | above).any(axis=2), d2, 0.0)
    return np.sqrt(d2.min(axis=1))


def segment_sphere_distance_pairs(a, b, centers, radii):
    """Exact minimum distance (P,) from each segment a[k]->b[k] to ball k."""
    u = b - a
    uu = np.einsum("pd,pd->p", u, u)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.einsum("pd,pd->p", centers - a, u) / uu
    t = np.where(uu > 0.0, np.clip(t, 0.0, 1.0), 0.0)
    diff = a + t[:, None] * u - centers
    return np.maximum(np.sqrt(np.einsum("pd,pd->p", diff, diff)) - radii, 0.0)


class ObstacleSet:
    """Spheres and boxes in R^d, each inflated by ``safe_distance``.

    ``distances`` are to the real (uninflated) surfaces; ``clearance`` is the
    smallest distance minus ``safe_distance``, so a point is valid exactly when
    its clearance is positive (the scenario contract's rule).
    """

    def __init__(self, dim: int, spheres=(), boxes=(), safe_distance: float = 0.0):
        self.dim = int(dim)
        self.safe_distance = float(safe_distance)
        self._spheres = tuple(spheres)
        self._boxes = tuple(boxes)
        self.centers = np.array([s.center for s in self._spheres], dtype=float).reshape(-1, self.dim)
        self.radii = np.array([s.radius for s in self._spheres], dtype=float).reshape(-1)
        self.lowers = np.array([b.lower for b in self._boxes], dtype=float).reshape(-1, self.dim)
        self.uppers = np.array([b.upper for b in self._boxes], dtype=float).reshape(-1, self.dim)
        self._derive()

    @classmethod
    def from_arrays(cls, dim: int, centers=None, radii=None, lowers=None, uppers=None,
                    safe_distance: float = 0.0) -> "ObstacleSet":
        """The set of spheres (``centers`` (S, d), ``radii`` (S,)) and boxes (``lowers``,
        ``uppers`` (B, d)) given as arrays: no :class:`Sphere` or :class:`Box` is made until
        :attr:`spheres` or :attr:`boxes` is read (for large generated sets)."""
        self = object.__new__(cls)
        self.dim = int(dim)
        self.safe_distance = float(safe_distance)
        self._spheres = self._boxes = None
        empty = np.zeros((0, self.dim))
        self.centers = np.array(empty if centers is None else centers, dtype=float).reshape(-1, self.dim)
        self.radii = np.array(np.zeros(0) if radii is None else radii, dtype=float).reshape(-1)
        self.lowers = np.array(empty if lowers is None else lowers, dtype=float).reshape(-1, self.dim)
        self.uppers = np.array(empty if uppers is None else uppers, dtype=float).reshape(-1, self.dim)
        if len(self.centers) != len(self.radii) or self.lowers.shape != self.uppers.shape:
            raise ValueError("centers and radii, lowers and uppers must have matching lengths")
        self._derive()
        return self

    @property
    def spheres(self) -> tuple[Sphere, ...]:
        if self._spheres is None:
            self._spheres = tuple(Sphere(tuple(c), r) for c, r in zip(self.centers.tolist(), self.radii.tolist()))
        return self._spheres

    @property
    def boxes(self) -> tuple[Box, ...]:
        if self._boxes is None:
            self._boxes = tuple(Box(tuple(lo), tuple(hi)) for lo, hi in zip(self.lowers.tolist(), self.uppers.tolist()))
        return self._boxes

    def _derive(self) -> None:
        # Inflated bounding boxes, for the pre-filter of segment checks. The
        # 1e-9 slack sends pairs that nearly touch to the exact test, so the
        # filter never disagrees with segment_clearance through rounding.
        reach = (self.radii + self.safe_distance + 1e-9)[:, None]
        self._sphere_lo = (self.centers - reach)[None]
        self._sphere_hi = (self.centers + reach)[None]
        self._box_lo = (self.lowers - self.safe_distance - 1e-9)[None]
        self._box_hi = (self.uppers + self.safe_distance + 1e-9)[None]
        self._kernels = self._build_kernels()

    def _build_kernels(self):
        """The compiled queries for this set, or None (then the numpy code answers)."""
        if _geometry_kernels is None or not 1 <= self.dim <= _geometry_kernels.MAX_DIM:
            return None
        return _geometry_kernels.Kernels(
            self.centers, self.radii, self.lowers, self.uppers,
            self._sphere_lo, self._sphere_hi, self._box_lo, self._box_hi,
            self.safe_distance, self.count > INDEX_MIN_OBSTACLES,
        )

    # The kernels (C memory) are rebuilt on unpickling, where the extension
    # may differ, and shared by deep copies: they never change once built.
    def __getstate__(self):
        return {k: v for k, v in self.__dict__.items() if k != "_kernels"}

    def __setstate__(self, state):
        for name in ("spheres", "boxes"):  # pickled before they became lazy
            if name in state:
                state["_" + name] = state.pop(name)
        self.__dict__.update(state)
        self._kernels = self._build_kernels()

    def __deepcopy__(self, memo):
        new = object.__new__(type(self))
        memo[id(self)] = new
        for key, value in self.__dict__.items():
            setattr(new, key, value if key == "_kernels" else copy.deepcopy(value, memo))
        return new

    @property
    def count(self) -> int:
        return len(self.radii) + len(self.lowers)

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
        if self._kernels is not None:
            return self._kernels.distances(p)
        return self._distances_numpy(p)

    def clearance(self, points) -> np.ndarray:
        """min_i dist(point, O_i) - d_safe, (N,); +inf when there is no obstacle."""
        p = self._as_points(points)
        if self._kernels is not None:
            return self._kernels.clearance(p)
        return self._clearance_numpy(p)

    def points_free(self, points) -> np.ndarray:
        """clearance(points) > 0, (N,). Compiled, only the obstacles whose inflated box holds a
        point are measured and the first within d_safe decides (ObstacleValidityChecker.is_valid:
        clutter-3d-350, 50,000 random states, 350 spheres: 23.8 -> 6.8 ms CPU)."""
        p = self._as_points(points)
        if self._kernels is not None and hasattr(self._kernels, "points_free"):
            return self._kernels.points_free(p)
        return self.clearance(p) > 0.0

    def lattice_free(self, axes) -> np.ndarray:
        """points_free of every point of the lattice with coordinates ``axes[i]`` (increasing)
        on axis i, shape (len(axes[0]), ...). Compiled, each obstacle is measured only at the
        lattice points inside its inflated box (the occupancy grid of IRPA's deployment:
        clutter-3d-350, 35^3 centres, 350 spheres: 5.9 -> 1.2 ms CPU with the bounds test)."""
        if len(axes) != self.dim:
            raise ValueError(f"expected {self.dim} axes, got {len(axes)}")
        if self._kernels is not None and hasattr(self._kernels, "lattice_free"):
            return self._kernels.lattice_free(axes)
        mesh = np.meshgrid(*[np.asarray(a, float) for a in axes], indexing="ij")
        points = np.stack([m.ravel() for m in mesh], axis=1)
        return self.points_free(points).reshape(tuple(len(a) for a in axes))

    def clearance_and_inhibition(self, points, band: float) -> tuple[np.ndarray, np.ndarray]:
        """(min_j c_j, sum_j max(0, band - c_j)), each (N,), with c_j = dist(point, O_j) - d_safe.

        IRPA's gating needs both: its inhibition counts the obstacles closer
        than ``band``. With no obstacle: (+inf, 0).
        """
        p = self._as_points(points)
        if self._kernels is not None:
            return self._kernels.clearance_and_inhibition(p, float(band))
        return self._clearance_and_inhibition_numpy(p, float(band))

    def complex_obstacle_function(self, points) -> np.ndarray:
        """The paper's ch(x): +inf inside any extended area O'_i, else 0."""
        return np.where(self.clearance(points) > 0.0, 0.0, np.inf)

    def segment_clearance(self, a, b) -> np.ndarray:
        """Exact min over each segment of the clearance, (N,)."""
        a = self._as_points(a)
        b = self._as_points(b)
        if self._kernels is not None and a.shape == b.shape:
            return self._kernels.segment_clearance(a, b)
        return self._segment_clearance_numpy(a, b)

    def segments_free(self, a, b) -> np.ndarray:
        """True where the whole segment keeps clearance > 0, (N,).

        A segment whose bounding box misses an obstacle's inflated bounding
        box cannot come within d_safe of it; only the remaining
        segment/obstacle pairs get the exact distance.
        """
        a = self._as_points(a)
        b = self._as_points(b)
        if self._kernels is not None and a.shape == b.shape:
            return self._kernels.segments_free(a, b)
        return self._segments_free_numpy(a, b)

    # ----------------------------------------------------------------------
    # The numpy reference of each query (points already through _as_points).

    def _distances_numpy(self, p: np.ndarray) -> np.ndarray:
        return np.concatenate(
            [
                point_sphere_distance(p, self.centers, self.radii),
                point_box_distance(p, self.lowers, self.uppers),
            ],
            axis=1,
        )

    def _clearance_numpy(self, p: np.ndarray) -> np.ndarray:
        if self.count == 0:
            return np.full(p.shape[0], np.inf)
        return self._distances_numpy(p).min(axis=1) - self.safe_distance

    def _clearance_and_inhibition_numpy(self, p: np.ndarray, band: float) -> tuple[np.ndarray, np.ndarray]:
        if self.count == 0:
            return np.full(p.shape[0], np.inf), np.zeros(p.shape[0])
        c = self._distances_numpy(p) - self.safe_distance
        return c.min(axis=1), np.maximum(band - c, 0.0).sum(axis=1)

    def _segment_clearance_numpy(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        if self.count == 0:
            return np.full(a.shape[0], np.inf)
        parts = []
        if len(self.radii):
            parts.append(segment_sphere_distance(a, b, self.centers, self.radii))
        if len(self.lowers):
            parts.append(segment_box_distance(a, b, self.lowers, self.uppers))
        return np.concatenate(parts, axis=1).min(axis=1) - self.safe_distance

    def _segments_free_numpy(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        n = a.shape[0]
        free = np.ones(n, dtype=bool)
        if self.count == 0:
            return free
        seg_lo = np.minimum(a, b)[:, None, :]
        seg_hi = np.maximum(a, b)[:, None, :]
        d = self.safe_distance
        if len(self.radii):
            rows, cols = np.nonzero(np.all((seg_lo <= self._sphere_hi) & (seg_hi >= self._sphere_lo), axis=2))
            if rows.size:
                dist = segment_sphere_distance_pairs(a[rows], b[rows], self.centers[cols], self.radii[cols])
                free[rows[dist <= d]] = False
        if len(self.lowers):
            overlap = np.all((seg_lo <= self._box_hi) & (seg_hi >= self._box_lo), axis=2)
            overlap &= free[:, None]
            rows, cols = np.nonzero(overlap)
            if rows.size:
                dist = segment_box_distance_pairs(a[rows], b[rows], self.lowers[cols], self.uppers[cols])
                free[rows[dist <= d]] = False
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
