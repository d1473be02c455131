"""Planning on the occupancy map the sensors see (UNKNOWN / FREE / OCCUPIED cells).

The occupied region of a map is the union of the closed boxes of its
OCCUPIED cells (and of its UNKNOWN cells with ``unknown_is_occupied``);
everything else, including all of space outside the grid, is free.

:class:`OccupancyDistanceField` gives the Euclidean distance to that region,
**exact** up to a cap: ``distance(p) = min(f(p), max_distance)`` with f the
true distance, so it is a valid lower bound of f and 1-Lipschitz (the
minimum of two 1-Lipschitz functions). How it is computed, and why it is
exact:

1. Lattice EDT. Take the lattice of half-cell spacing s = h/2 over the grid
   box (cell centres, faces and corners). A lattice point is occupied iff it
   lies in a closed occupied box. ``scipy.ndimage.distance_transform_edt``
   with ``return_indices`` gives, for every lattice point q, the distance D(q)
   to the nearest occupied lattice point o(q). D(q) = f(q) exactly: the
   closest point of a box to q is clip(q, lo, hi), whose coordinates are
   lattice coordinates, so it is an occupied lattice point.
2. Bounds for a query p. With p' the projection of p on the grid box (the
   occupied region lies in it, so f(p)^2 >= |p - p'|^2 + f(p')^2) and q the
   lattice point nearest p': L0 = max(sqrt(|p - p'|^2 + max(D(q) - |p' - q|, 0)^2),
   D(q) - |p - q|) <= f(p) (Lipschitz) and U = |p - o(q)| >= f(p) (o(q) is occupied).
3. Exact minimum. Let c be p's (unclipped) cell and R = ceil(min(U, cap) / h).
   A cell at integer offset k from c is at distance >= h |max(|k| - 1, 0)|
   from every point of c, so all cells closer than min(U, cap) lie among the
   offsets with |max(|k| - 1, 0)| <= R; the minimum of the exact point-box
   distances over the occupied cells among them is f(p) when f(p) <= cap and
   exceeds cap otherwise. Points with L0 >= cap get cap directly, points with
   U - L0 <= 1e-12 max(1, h) get U (the bounds meet).

A map with no occupied cell has ``distance = +inf`` everywhere (no cap) and
:meth:`OccupancyDistanceField.surface_query` returns M = 0 columns.

:class:`GridValidityChecker` / :class:`GridMotionValidator` plan on the field
with an inflation (robot radius + d_safe): a state is valid iff it is in the
bounds and distance > inflation; a segment is checked by sphere tracing, and
where the clearance gets small (grazing contacts, where sphere tracing would
crawl) by an exact segment-box test of the next piece against the nearby
occupied cells. There is no sampling resolution: the answer is exact up to
rounding and never accepts a segment that touches the inflated region.
"""

from __future__ import annotations

import math

import numpy as np

from ptm_drake.geometry import _geometry_kernels, segment_box_distance_pairs
from ptm_drake.problem import Problem
from ptm_drake.sensors import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, SensorField
from ptm_drake.space import ClearanceOracle, MotionValidator, RealVectorSpace, StateValidityChecker

_window_min_kernel = getattr(_geometry_kernels, "window_min", None)
"""The compiled exact window search (None without the kernels, or with a stale build)."""
COMPILED_WINDOW = True
"""Switch for tests and measurements: False searches the windows on the numpy route."""


def _squares_in_axis_order(gap: np.ndarray) -> np.ndarray:
    """sum_j gap[..., j]^2, added in axis order (the compiled window search's order; einsum's
    depends on the SIMD width numpy picks at run time and differs in 3D in the last bit)."""
    out = gap[..., 0] * gap[..., 0]
    for j in range(1, gap.shape[-1]):
        out = out + gap[..., j] * gap[..., j]
    return out


__all__ = [
    "OccupancyDistanceField",
    "KnownObstacleField",
    "footprint_obstacles",
    "footprint_map",
    "GridValidityChecker",
    "GridMotionValidator",
    "make_grid_problem",
    "blocked_cell_boxes",
    "first_blocked_index",
]

_CHUNK = 1 << 17  # window elements per vectorised block
_MAX_WINDOW = 1 << 21  # cells in the largest search window
_EXACT_PIECE_CELLS = {2: 4, 3: 1}
"""Longest piece, in cells, that sphere tracing decides by one exact segment-box test where
the clearance is small (by dimension). Longer pieces mean fewer steps along a grazing segment
and a larger window per test: replaying IRPA's segment queries of arena-b12-0 and
random-32-32-20-b6-0 (suite seeds, 964 batches, 7089 segments; ``python -m
studies.grid_march_pieces``, two interleaved rounds, CPU medians on a busy machine) 1 cell
took 1.46 s, 2 1.39 s, 4 1.17 s, 8 1.24 s, 16 1.52 s (a quieter run: 1.40, 1.21, 1.07,
1.06, 1.35 s), with the same answer for every segment. 3D keeps 1 cell: its window grows
with the cube; not measured."""


def _check_map(occupancy, grid: OccupancyGrid, what: str = "occupancy") -> np.ndarray:
    if not isinstance(grid, OccupancyGrid):
        raise ValueError(f"grid must be an OccupancyGrid, got {type(grid).__name__}")
    occ = np.asarray(occupancy)
    if occ.ndim not in (2, 3):
        raise ValueError(f"{what} must be a 2D or 3D int8 map, got {occ.ndim} dimensions")
    if tuple(occ.shape) != tuple(grid.shape):
        raise ValueError(f"{what} has shape {occ.shape} but the grid has shape {tuple(grid.shape)}")
    if not np.issubdtype(occ.dtype, np.integer):
        raise ValueError(f"{what} must hold integers UNKNOWN/FREE/OCCUPIED, got dtype {occ.dtype}")
    bad = ~np.isin(occ, (UNKNOWN, FREE, OCCUPIED))
    if bad.any():
        raise ValueError(f"{what} holds {int(bad.sum())} values other than UNKNOWN(-1)/FREE(0)/OCCUPIED(1)")
    if not (grid.resolution > 0 and np.isfinite(grid.resolution)):
        raise ValueError(f"grid.resolution must be a positive number, got {grid.resolution}")
    if np.shape(grid.lower) != (occ.ndim,):
        raise ValueError(f"grid.lower must have shape ({occ.ndim},), got {np.shape(grid.lower)}")
    return occ


class OccupancyDistanceField:
    """Exact (capped) Euclidean distance to the occupied cells of an int8 map.

    Args:
        occupancy: int8 map of UNKNOWN/FREE/OCCUPIED, shape ``grid.shape`` (2D or 3D).
        grid: the :class:`~ptm_drake.sensors.OccupancyGrid` the map lives on
            (cell i spans ``lower + i * resolution`` to ``lower + (i + 1) * resolution``).
        unknown_is_occupied: count UNKNOWN cells as occupied (default: free).
        max_distance: the cap (see the module docstring); default
            ``32 * resolution`` in 2D, ``10 * resolution`` in 3D. Larger caps
            cost larger search windows (at most 2**21 cells, else ValueError).

    Attributes: ``occupied`` (bool map), ``lower``, ``upper``, ``resolution``,
    ``dim``, ``max_distance``, ``empty`` (no occupied cell).
    """

    def __init__(self, occupancy, grid: OccupancyGrid, *, unknown_is_occupied: bool = False,
                 max_distance: float | None = None):
        occ = _check_map(occupancy, grid)
        self.grid = grid
        self.dim = occ.ndim
        self.shape = tuple(int(n) for n in occ.shape)
        self.resolution = h = float(grid.resolution)
        self.lower = np.asarray(grid.lower, dtype=float).copy()
        self.upper = self.lower + h * np.asarray(self.shape, dtype=float)
        cap = (32.0 if occ.ndim == 2 else 10.0) * h if max_distance is None else float(max_distance)
        if not (cap > 0 and np.isfinite(cap)):
            raise ValueError(f"max_distance must be a positive finite number, got {max_distance}")
        self.max_distance = cap
        occupied = occ == OCCUPIED
        if unknown_is_occupied:
            occupied |= occ == UNKNOWN
        self.occupied = occupied
        self.empty = not occupied.any()
        self._spacing = h / 2.0
        self._lattice_shape = tuple(2 * n + 1 for n in self.shape)
        self._lattice_strides = np.cumprod((1,) + self._lattice_shape[:0:-1])[::-1].astype(np.int64)
        self._r_cap = r_cap = int(math.ceil(cap / h))
        self._pad = 2 * r_cap + 6
        pad_shape = tuple(n + 2 * self._pad for n in self.shape)
        self._pad_strides = np.cumprod((1,) + pad_shape[:0:-1])[::-1].astype(np.int64)
        self._cell_min = np.full(self.dim, -(r_cap + 2), dtype=np.int64)
        self._cell_max = np.asarray(self.shape, dtype=np.int64) + r_cap + 2
        if (2 * r_cap + 3) ** self.dim > _MAX_WINDOW:
            raise ValueError(f"max_distance {cap} is {r_cap} cells: the search window would exceed "
                             f"{_MAX_WINDOW} cells in {self.dim}D; use a smaller max_distance")
        self._built_radius = -1
        self._free_side = None  # lazily: free-box search structures for points inside the region
        if self.empty:
            return
        self._edt, self._nearest = self._edt_of(self._lattice_of(occupied, outside_closed=False))
        self._occ_pad = np.pad(occupied, self._pad, constant_values=False).ravel()

    # -- construction helpers -------------------------------------------------
    def _lattice_of(self, cells: np.ndarray, outside_closed: bool) -> np.ndarray:
        """Lattice points (spacing h/2) in a closed box of ``cells`` (and on the grid boundary)."""
        # scipy.ndimage is imported where a field is built, not with the module: ptm-drake plan
        # imports this module (through ptm_drake.maps) for every target, a map or not.
        from scipy.ndimage import binary_dilation

        centres = np.zeros(self._lattice_shape, dtype=bool)
        centres[tuple(slice(1, None, 2) for _ in range(self.dim))] = cells
        lattice = binary_dilation(centres, structure=np.ones((3,) * self.dim, dtype=bool))
        if outside_closed:  # the outside is free, so the grid boundary is in its closure
            for ax in range(self.dim):
                idx = [slice(None)] * self.dim
                idx[ax] = [0, -1]
                lattice[tuple(idx)] = True
        return lattice

    def _edt_of(self, target: np.ndarray):
        """Flat distances to the target lattice points and the nearest one's lattice coordinates."""
        from scipy.ndimage import distance_transform_edt

        index_type = np.int16 if max(self._lattice_shape) < 2 ** 15 else np.int32
        dist, ind = distance_transform_edt(~target, sampling=self._spacing, return_indices=True)
        nearest = np.stack([i.ravel().astype(index_type) for i in ind], axis=1)
        return dist.ravel(), nearest

    def _points(self, points) -> np.ndarray:
        p = np.asarray(points, dtype=float)
        if p.ndim == 1:
            p = p[None]
        if p.ndim != 2 or p.shape[1] != self.dim:
            raise ValueError(f"points must have shape (N, {self.dim}), got {np.shape(points)}")
        if not np.isfinite(p).all():
            raise ValueError("points must be finite")
        return p

    # -- bounds from the lattice ----------------------------------------------
    def _lattice_bounds(self, p: np.ndarray, edt: np.ndarray, nearest: np.ndarray):
        """(L0, U, o): lower and upper bounds of the distance to the target and the target point o."""
        s, lower = self._spacing, self.lower
        pc = np.minimum(np.maximum(p, lower), self.upper)
        j = np.rint((pc - lower) / s).astype(np.int64)
        flat = j @ self._lattice_strides
        q = lower + j * s
        e = edt[flat]
        dq = pc - q
        inner = np.maximum(e - np.sqrt(np.einsum("nd,nd->n", dq, dq)), 0.0)
        out = p - pc
        dp = p - q
        lo = np.maximum(np.sqrt(np.einsum("nd,nd->n", out, out) + inner * inner),
                        e - np.sqrt(np.einsum("nd,nd->n", dp, dp)))
        o = lower + nearest[flat] * s
        do = p - o
        return lo, np.sqrt(np.einsum("nd,nd->n", do, do)), o

    def fast_lower_bound(self, points) -> np.ndarray:
        """A cheap valid lower bound on the distance (one lattice lookup), (N,).

        Never above :meth:`distance`; inside the grid box at most
        ``resolution * sqrt(dim) / 2`` below it (the lattice point used is
        within a quarter cell diagonal)."""
        p = self._points(points)
        if self.empty:
            return np.full(p.shape[0], np.inf)
        return np.minimum(self._lattice_bounds(p, self._edt, self._nearest)[0], self.max_distance)

    # -- exact windowed minimum ------------------------------------------------
    def _build_offsets(self, radius: int) -> None:
        """Offsets k (up to ``radius`` cells) sorted by the lower bound |max(|k| - 1, 0)| (in
        cells) on the distance from any point of a cell to the cell k away."""
        radius = min(self._r_cap + 1, max(radius, 2 * self._built_radius, 8))
        ax = np.arange(-(radius + 1), radius + 2)
        k = np.stack(np.meshgrid(*([ax] * self.dim), indexing="ij"), axis=-1).reshape(-1, self.dim)
        lb = np.sqrt((np.maximum(np.abs(k) - 1, 0) ** 2).sum(axis=1))
        keep = lb <= radius
        order = np.argsort(lb[keep], kind="stable")
        k, lb = k[keep][order], lb[keep][order]
        self._offs_lo = k * self.resolution      # (W, d) box lower corners relative to the cell's
        self._offs_flat = k @ self._pad_strides  # (W,) flat offsets in the padded maps
        self._offs_lb2 = (lb * self.resolution) ** 2  # (W,) least squared distance to the cell k away
        self._count_for_radius = np.searchsorted(lb, np.arange(radius + 1) + 1e-9, side="right").astype(np.int64)
        self._built_radius = radius

    def _window_min(self, p: np.ndarray, radii: np.ndarray, mask_pad: np.ndarray):
        """Exact min point-box distance over the ``mask_pad`` cells that may lie within
        ``radii * resolution`` of each point, and the argmin cell."""
        h = self.resolution
        n = p.shape[0]
        best = np.full(n, np.inf)
        best_cell = np.zeros((n, self.dim), dtype=np.int64)
        cell = np.minimum(np.maximum(np.floor((p - self.lower) / h).astype(np.int64), self._cell_min), self._cell_max)
        rel = p - (self.lower + cell * h)  # the point inside its cell, [0, h)^d
        base = (cell + self._pad) @ self._pad_strides
        if int(radii.max()) > self._built_radius:
            self._build_offsets(int(radii.max()))
        if COMPILED_WINDOW and _window_min_kernel is not None:
            # Nearest offsets first, stopping once none can be nearer (10 % of a closed-loop
            # benchmark run was this search on the numpy route, which visits the whole window).
            best, arg = _window_min_kernel(rel, base, np.ascontiguousarray(radii, dtype=np.int64), mask_pad.view(np.uint8),
                                           self._offs_lo, self._offs_flat, self._offs_lb2, self._count_for_radius, h)
            return best, cell + np.rint(self._offs_lo[arg] / h).astype(np.int64)
        groups = [(radii[0], np.arange(n))] if n == 1 else [(r, np.nonzero(radii == r)[0]) for r in np.unique(radii)]
        for radius, rows in groups:
            w = int(self._count_for_radius[radius])
            offs_lo = self._offs_lo[:w]
            step = max(1, _CHUNK // w)
            for k0 in range(0, rows.size, step):
                r = rows[k0:k0 + step]
                hit = mask_pad[base[r, None] + self._offs_flat[None, :w]]  # (n, W)
                pr = rel[r, None, :]
                gap = np.maximum(np.maximum(offs_lo[None] - pr, pr - (offs_lo[None] + h)), 0.0)
                d2 = np.where(hit, _squares_in_axis_order(gap), np.inf)
                arg = np.argmin(d2, axis=1)
                best[r] = np.sqrt(d2[np.arange(r.size), arg])
                best_cell[r] = cell[r] + np.rint(self._offs_lo[arg] / h).astype(np.int64)
        return best, best_cell

    def _exact(self, p: np.ndarray, edt, nearest, mask_pad, cap: float | None = None):
        """(distance capped at max_distance (or the smaller ``cap``), a target cell per row,
        whether that cell was found, the target point from the lattice)."""
        return self._exact_within(p, self._lattice_bounds(p, edt, nearest), mask_pad, cap)

    def _exact_within(self, p: np.ndarray, bounds, mask_pad, cap: float | None = None):
        """:meth:`_exact` given p's lattice bounds (L0, U, o) (sphere tracing has them already)."""
        h = self.resolution
        cap = self.max_distance if cap is None else min(float(cap), self.max_distance)
        lo, up, o = bounds
        dist = np.minimum(up, cap)
        far = lo >= cap
        dist[far] = cap
        rows = np.nonzero(~(far | (up - lo <= 1e-12 * max(1.0, h))))[0]
        cell = np.zeros((p.shape[0], self.dim), dtype=np.int64)
        found = np.zeros(p.shape[0], dtype=bool)
        if rows.size:
            radii = np.ceil(np.minimum(up[rows], cap) / h).astype(np.int64)
            w, wc = self._window_min(p[rows], radii, mask_pad)
            dist[rows] = np.minimum(w, cap)
            hit = np.isfinite(w)
            cell[rows[hit]] = wc[hit]
            found[rows[hit]] = True
        return dist, cell, found, o

    def distance(self, points, *, cap: float | None = None) -> np.ndarray:
        """min(distance to the occupied region, max_distance) for points (N, d), (N,); 0 inside.

        ``cap`` lowers the cap for this call: a caller that only asks "farther
        than r?" passes a cap a little above r, and the exact search around
        each point then covers r / resolution cells instead of max_distance's
        (the cost of a far point falls with the square (2D) or cube (3D) of
        that ratio). +inf everywhere for a map with no occupied cell."""
        p = self._points(points)
        if self.empty:
            return np.full(p.shape[0], np.inf)
        if cap is not None and not cap > 0:
            raise ValueError(f"cap must be > 0, got {cap}")
        return self._exact(p, self._edt, self._nearest, self._occ_pad, cap)[0]

    def segments_clear(self, a, b, inflation: float) -> np.ndarray:
        """Exact: True where the whole segment a -> b (N, d) is farther than ``inflation`` from
        the occupied region. Meant for short segments (cost grows with length / resolution):
        it checks every occupied cell that may lie within inflation + length of a."""
        a, b = self._points(a), self._points(b)
        if self.empty or a.shape[0] == 0:
            return np.ones(a.shape[0], dtype=bool)
        return self._segments_clear(a, b, inflation)

    def _segments_clear(self, a: np.ndarray, b: np.ndarray, inflation: float) -> np.ndarray:
        """:meth:`segments_clear` for checked points on a map with occupied cells."""
        n = a.shape[0]
        h = self.resolution
        length = np.sqrt(np.einsum("nd,nd->n", b - a, b - a))
        radii = np.ceil((inflation + length) / h).astype(np.int64)
        if int(radii.max()) > self._r_cap + 1:
            raise ValueError(f"segments longer than max_distance - inflation ({self.max_distance - inflation}): "
                             "check them in pieces")
        if int(radii.max()) > self._built_radius:
            self._build_offsets(int(radii.max()))
        cell = np.minimum(np.maximum(np.floor((a - self.lower) / h).astype(np.int64), self._cell_min), self._cell_max)
        base = (cell + self._pad) @ self._pad_strides
        w = int(self._count_for_radius[int(radii.max())])
        hit = self._occ_pad[base[:, None] + self._offs_flat[None, :w]]  # (n, W)
        rows, cols = np.nonzero(hit)
        clear = np.ones(n, dtype=bool)
        if rows.size:
            lo = self.lower + cell[rows] * h + self._offs_lo[cols]
            dist = segment_box_distance_pairs(a[rows], b[rows], lo, lo + h)
            clear[rows[dist <= inflation]] = False
        return clear

    def _step_clearances(self, x: np.ndarray, inflation: float, cheap_ok: float, near_cap: float) -> np.ndarray:
        """Sphere tracing's step at points x: the cheap lattice bound minus ``inflation`` where that
        is at least ``cheap_ok``, else the exact distance (capped at ``near_cap``) minus it.

        For points the march made itself (finite, (n, d)) on a map with occupied cells; gives the
        exact distance the lattice bounds computed for the cheap one: the same values as
        fast_lower_bound / distance, without their checks and a second lattice lookup (most steps
        march one segment, where those dominate)."""
        lo, up, o = self._lattice_bounds(x, self._edt, self._nearest)
        c = np.minimum(lo, self.max_distance) - inflation
        near = c < cheap_ok
        if near.any():
            bounds = (lo[near], up[near], o[near])
            c[near] = self._exact_within(x[near], bounds, self._occ_pad, near_cap)[0] - inflation
        return c

    # -- surface points and normals ---------------------------------------------
    def _free_structures(self):
        if self._free_side is None:
            free = ~self.occupied
            lattice = self._lattice_of(free, outside_closed=True)
            edt, nearest = self._edt_of(lattice)
            self._free_side = (edt, nearest, np.pad(free, self._pad, constant_values=True).ravel())
        return self._free_side

    def _closest_on_cells(self, p, cell, found, fallback):
        """Closest point of each row's cell box to p (``fallback`` where no cell was found)."""
        lo = self.lower + cell * self.resolution
        return np.where(found[:, None], np.clip(p, lo, lo + self.resolution), fallback)

    def _boundary_normals(self, p: np.ndarray) -> np.ndarray:
        """For points on the region's boundary: the unit mean of the directions from the point
        to the centres of the free cells whose boxes hold it (outside counts as free) where a
        small step along it leaves the region, else the direction to the first such centre."""
        h = self.resolution
        u = (p - self.lower) / h
        lo_k = np.ceil(u - 1e-9).astype(np.int64) - 1  # the cell below when u is (nearly) an integer
        hi_k = np.floor(u + 1e-9).astype(np.int64)
        corners = np.array(np.meshgrid(*([[0, 1]] * self.dim), indexing="ij")).reshape(self.dim, -1).T
        cand = np.where(corners[None].astype(bool), hi_k[:, None, :], lo_k[:, None, :])  # (n, 2^d, d)
        cand = np.minimum(np.maximum(cand, self._cell_min), self._cell_max)
        free = ~self._occ_pad[(cand + self._pad) @ self._pad_strides]  # (n, 2^d)
        to_centre = self.lower + (cand + 0.5) * h - p[:, None, :]
        mean = np.where(free[..., None], to_centre, 0.0).sum(axis=1)
        first = to_centre[np.arange(p.shape[0]), np.argmax(free, axis=1)]
        mean = mean / np.maximum(np.linalg.norm(mean, axis=1, keepdims=True), 1e-300)
        first = first / np.linalg.norm(first, axis=1, keepdims=True)
        # The first free cell's centre is always a way out (its open box misses every
        # occupied box); the mean is nicer (a face normal on faces) where it leads out too.
        leaves = self.distance(p + 1e-6 * h * mean) > 0.0
        return np.where(leaves[:, None], mean, first)

    def surface_query(self, points, *, cap: float | None = None):
        """Nearest surface point of the occupied region and the outward normal there.

        Returns ``(distances (N, 1), surface_points (N, 1, d), outward_normals (N, 1, d))``:
        distances as :meth:`distance`; for a point outside the region, the
        closest point on the nearest occupied cell box (exact below the cap;
        beyond it, some point of the occupied region) and the unit vector from
        it to the point; for a point inside, the closest point of the region's
        boundary (below the cap) and the unit vector from the point towards it
        (out of the region); on the boundary itself, the point and a unit
        vector into the free cells that hold it. M = 0 columns for an empty map.
        ``cap`` lowers the cap for this call, as in :meth:`distance` (points
        farther than it get the cap as distance and some occupied point).
        """
        p = self._points(points)
        n, d = p.shape
        if self.empty:
            return np.zeros((n, 0)), np.zeros((n, 0, d)), np.zeros((n, 0, d))
        if cap is not None and not cap > 0:
            raise ValueError(f"cap must be > 0, got {cap}")
        dist, cell, found, o = self._exact(p, self._edt, self._nearest, self._occ_pad, cap)
        surf = self._closest_on_cells(p, cell, found, o)
        diff = p - surf
        norm = np.linalg.norm(diff, axis=1, keepdims=True)
        normal = diff / np.maximum(norm, 1e-300)
        inside = (dist <= 0.0) | (norm[:, 0] <= 1e-12 * self.resolution)  # in the closed region
        if inside.any():
            rows = np.nonzero(inside)[0]
            pi = p[rows]
            edt, nearest, free_pad = self._free_structures()
            _, fcell, ffound, fo = self._exact(pi, edt, nearest, free_pad)
            fsurf = self._closest_on_cells(pi, fcell, ffound, fo)
            out = fsurf - pi
            onorm = np.linalg.norm(out, axis=1, keepdims=True)
            surf[rows] = np.where(onorm > 0, fsurf, pi)
            normal[rows] = out / np.maximum(onorm, 1e-300)
            on = onorm[:, 0] <= 0
            if on.any():
                normal[rows[on]] = self._boundary_normals(pi[on])
        return dist[:, None], surf[:, None, :], normal[:, None, :]


class KnownObstacleField(OccupancyDistanceField):
    """The distance to a map's occupied region where some obstacles are known exactly.

    The robot's map holds the sensed cells; the obstacles it knows before it looks (the
    scenario's static ones, the sensor map's prior) are ``known``, an
    :class:`~ptm_drake.geometry.ObstacleSet` in the map's dimension (its ``safe_distance`` is
    ignored). Their rasterized cells (``known_cells``, a bool map of the grid's shape: the
    prior's OCCUPIED cells) are set FREE, and the distance is the smaller of the distance to
    the remaining occupied cells and the exact distance to ``known``. A rasterized obstacle
    reaches up to a cell diagonal beyond its surface (a cell it touches counts whole), which
    closes passages the robot fits through; the exact footprints do not. The cells a moving
    obstacle covers inside ``known_cells`` are freed with them (it is still on the map where
    it leaves the known obstacles' cells).

    The same interface and guarantees as :class:`OccupancyDistanceField` (a capped exact
    distance, 0 inside, 1-Lipschitz); ``occupied`` and ``empty`` describe the cells left,
    ``known`` the exact part.
    """

    def __init__(self, occupancy, grid: OccupancyGrid, *, known, known_cells, unknown_is_occupied: bool = False,
                 max_distance: float | None = None):
        from ptm_drake.geometry import ObstacleSet

        occ = _without_known_cells(_check_map(occupancy, grid), known_cells)
        if known.dim != occ.ndim:
            raise ValueError(f"known obstacles must have the map's dimension {occ.ndim}, got {known.dim}")
        super().__init__(occ, grid, unknown_is_occupied=unknown_is_occupied, max_distance=max_distance)
        self.known = ObstacleSet.from_arrays(known.dim, known.centers, known.radii, known.lowers, known.uppers)
        self._cells_empty = self.empty
        self.empty = self.empty and self.known.count == 0

    def _known_distance(self, p: np.ndarray) -> np.ndarray:
        return np.maximum(self.known.clearance(p), 0.0)  # +inf without known obstacles

    def distance(self, points, *, cap: float | None = None) -> np.ndarray:
        p = self._points(points)
        if cap is not None and not cap > 0:
            raise ValueError(f"cap must be > 0, got {cap}")
        if self.empty:
            return np.full(p.shape[0], np.inf)
        limit = self.max_distance if cap is None else min(float(cap), self.max_distance)
        known = np.minimum(self._known_distance(p), limit)
        return known if self._cells_empty else np.minimum(super().distance(p, cap=cap), known)

    def fast_lower_bound(self, points) -> np.ndarray:
        p = self._points(points)
        if self.empty:
            return np.full(p.shape[0], np.inf)
        known = np.minimum(self._known_distance(p), self.max_distance)
        return known if self._cells_empty else np.minimum(super().fast_lower_bound(p), known)

    def _step_clearances(self, x, inflation, cheap_ok, near_cap):
        known = np.minimum(self._known_distance(x), self.max_distance) - inflation
        if self._cells_empty:
            return known
        return np.minimum(super()._step_clearances(x, inflation, cheap_ok, near_cap), known)

    def _segments_clear(self, a, b, inflation):
        clear = np.ones(a.shape[0], dtype=bool) if self._cells_empty else super()._segments_clear(a, b, inflation)
        if self.known.count:
            clear &= self.known.segment_clearance(a, b) > inflation
        return clear

    def surface_query(self, points, *, cap: float | None = None):
        p = self._points(points)
        n, d = p.shape
        if self.empty:
            return np.zeros((n, 0)), np.zeros((n, 0, d)), np.zeros((n, 0, d))
        if not self.known.count:
            return super().surface_query(p, cap=cap)
        limit = self.max_distance if cap is None else min(float(cap), self.max_distance)
        dist, surf, normal = _known_surface(self.known, p)
        dist = np.minimum(dist, limit)
        if self._cells_empty:
            return dist[:, None], surf[:, None, :], normal[:, None, :]
        cd, cs, cn = super().surface_query(p, cap=cap)
        nearer = dist < cd[:, 0]
        cd[nearer, 0], cs[nearer, 0], cn[nearer, 0] = dist[nearer], surf[nearer], normal[nearer]
        return cd, cs, cn


def _without_known_cells(occ: np.ndarray, known_cells) -> np.ndarray:
    """A copy of the map ``occ`` with the cells of ``known_cells`` (a bool map) FREE."""
    known_cells = np.asarray(known_cells, dtype=bool)
    if known_cells.shape != occ.shape:
        raise ValueError(f"known_cells must have the map's shape {occ.shape}, got {known_cells.shape}")
    return np.where(known_cells, FREE, occ).astype(np.int8)


def _known_surface(obstacles, p: np.ndarray):
    """(distance (N,), nearest surface point (N, d), outward unit normal (N, d)) of the union
    of ``obstacles``' solids, for :meth:`KnownObstacleField.surface_query`: outside, the
    closest point of the nearest obstacle and the unit vector from it to p; inside one, the
    closest point of that obstacle's boundary and the unit vector from p towards it."""
    n, d = p.shape
    best = np.full(n, np.inf)
    surf, normal = np.zeros((n, d)), np.zeros((n, d))
    depth = np.full(n, -np.inf)  # inside: the least depth to a boundary (the region's surface nearest p)
    for c, r in zip(obstacles.centers, obstacles.radii):
        off = p - c
        norm = np.linalg.norm(off, axis=1)
        u = np.where(norm[:, None] > 0, off / np.maximum(norm, 1e-300)[:, None], np.eye(d)[0])
        dist = np.maximum(norm - r, 0.0)
        _take(best, surf, normal, depth, dist, c + r * u, u, norm - r)
    for lo, hi in zip(obstacles.lowers, obstacles.uppers):
        q = np.clip(p, lo, hi)
        off = p - q
        dist = np.linalg.norm(off, axis=1)
        u = off / np.maximum(dist, 1e-300)[:, None]
        # Inside: out through the nearest face.
        gaps = np.concatenate([p - lo, hi - p], axis=1)
        face = np.argmin(gaps, axis=1)
        axis, upper = face % d, face >= d
        rows = np.arange(n)
        inner = p.copy()
        inner[rows, axis] = np.where(upper, hi[axis], lo[axis])
        out = np.zeros((n, d))
        out[rows, axis] = np.where(upper, 1.0, -1.0)
        inside = dist <= 0.0
        surf_b = np.where(inside[:, None], inner, q)
        u = np.where(inside[:, None], out, u)
        _take(best, surf, normal, depth, dist, surf_b, u, np.where(inside, -gaps[rows, face], dist))
    return best, surf, normal


def _take(best, surf, normal, depth, dist, point, unit, signed):
    """Keep, per row, the obstacle nearest (outside: the least distance; inside any: the one
    whose boundary is nearest, the least negative signed distance)."""
    inside = signed <= 0.0
    take = np.where(inside, (best > 0.0) | (signed > depth), (best > 0.0) & (dist < best))
    best[take] = dist[take]
    surf[take], normal[take] = point[take], unit[take]
    depth[take & inside] = signed[take & inside]


def footprint_map(occupancy3d, grid3d: OccupancyGrid, *, z_min: float, z_max: float):
    """Project a 3D map's height band [z_min, z_max] onto the ground plane.

    A column is OCCUPIED if any cell of the band is, FREE if all are FREE,
    else UNKNOWN. The band holds every cell whose z-interval overlaps
    (z_min, z_max) (a cell touching the band only at a face is out); a band
    narrower than a cell still holds the cell(s) it lies in.
    Returns ``(occupancy2d, OccupancyGrid 2D)``; the grid's ``free`` marks the FREE columns.
    """
    occ = _check_map(occupancy3d, grid3d, "occupancy3d")
    if occ.ndim != 3:
        raise ValueError(f"occupancy3d must be a 3D map, got {occ.ndim} dimensions")
    z_min, z_max = float(z_min), float(z_max)
    if not (z_max >= z_min):
        raise ValueError(f"z_max ({z_max}) must be >= z_min ({z_min})")
    h = float(grid3d.resolution)
    lz = float(grid3d.lower[2])
    k = np.arange(occ.shape[2])
    c_lo, c_hi = lz + k * h, lz + (k + 1) * h
    band = (c_hi > z_min) & (c_lo < z_max) if z_max > z_min else (c_lo <= z_min) & (c_hi >= z_min)
    if not band.any():
        raise ValueError(f"the band [{z_min}, {z_max}] misses the grid's z range [{lz}, {lz + occ.shape[2] * h}]")
    sub = occ[:, :, band]
    out = np.full(occ.shape[:2], UNKNOWN, dtype=np.int8)
    out[np.all(sub == FREE, axis=2)] = FREE
    out[np.any(sub == OCCUPIED, axis=2)] = OCCUPIED
    grid2d = OccupancyGrid(np.asarray(grid3d.lower, float)[:2].copy(), h, tuple(occ.shape[:2]), out == FREE)
    return out, grid2d


def footprint_obstacles(obstacles, *, z_min: float, z_max: float):
    """The ground-plane footprint of a 3D :class:`~ptm_drake.geometry.ObstacleSet` in the
    height band [z_min, z_max] (as :func:`footprint_map` projects a map): each box whose
    z-interval meets the band as its x-y rectangle, each sphere as the disc of its widest
    cross-section in the band; a 2D ObstacleSet (safe distance 0)."""
    from ptm_drake.geometry import ObstacleSet

    if obstacles.dim != 3:
        raise ValueError(f"footprint_obstacles needs a 3D obstacle set, got {obstacles.dim}D")
    z_min, z_max = float(z_min), float(z_max)
    if not (z_max >= z_min):
        raise ValueError(f"z_max ({z_max}) must be >= z_min ({z_min})")
    lo, hi = obstacles.lowers, obstacles.uppers
    boxes = (hi[:, 2] >= z_min) & (lo[:, 2] <= z_max)
    c, r = obstacles.centers, obstacles.radii
    dz = np.maximum(np.maximum(z_min - c[:, 2], c[:, 2] - z_max), 0.0)
    discs = dz < r
    return ObstacleSet.from_arrays(2, centers=c[discs, :2], radii=np.sqrt(r[discs] ** 2 - dz[discs] ** 2),
                                   lowers=lo[boxes, :2], uppers=hi[boxes, :2])


def _check_inflation(field: OccupancyDistanceField, inflation) -> float:
    inflation = float(inflation)
    if not (inflation >= 0 and np.isfinite(inflation)):
        raise ValueError(f"inflation must be a finite number >= 0, got {inflation}")
    if inflation >= field.max_distance:
        raise ValueError(f"inflation {inflation} must be below the field's max_distance {field.max_distance}")
    return inflation


def _check_field(field) -> None:
    if not isinstance(field, OccupancyDistanceField):
        raise ValueError(f"field must be an OccupancyDistanceField, got {type(field).__name__}")


def _checked_setup(field, space: RealVectorSpace, inflation: float):
    """(field, space, inflation) of a grid checker, validated."""
    _check_field(field)
    if space.dim != field.dim:
        raise ValueError(f"space has dimension {space.dim} but the field {field.dim}")
    return field, space, _check_inflation(field, inflation)


class GridValidityChecker(StateValidityChecker, ClearanceOracle):
    """Valid = inside the bounds and farther than ``inflation`` from the occupied cells.

    ``clearance`` = distance - inflation (> 0 iff the state is clear of the
    inflated region; the bounds are not part of it, as for
    :class:`~ptm_drake.space.ObstacleValidityChecker`); it is a lower bound of
    the true clearance, so IRPA's safety circles stay sound.
    ``obstacle_clearances`` has one column (the occupied region as one
    obstacle), or none for an empty map.
    """

    def __init__(self, field: OccupancyDistanceField, space: RealVectorSpace, *, inflation: float):
        super().__init__()
        self.field, self.space, self.inflation = _checked_setup(field, space, inflation)

    def _is_valid(self, states):
        out = self.space.contains(states)
        if out.any():
            out[out] = self.field.distance(states[out], cap=self.inflation + self.field.resolution) > self.inflation
        return out

    def _clearance(self, states):
        return self.field.distance(np.atleast_2d(np.asarray(states, float))) - self.inflation

    def _obstacle_clearances(self, states):
        s = np.atleast_2d(np.asarray(states, float))
        if self.field.empty:
            return np.zeros((s.shape[0], 0))
        return self._clearance(s)[:, None]


def _march(field: OccupancyDistanceField, a: np.ndarray, b: np.ndarray, inflation: float,
           exact_below: float, max_steps: int) -> np.ndarray:
    """Sphere tracing: True where every point of a -> b is farther than ``inflation``.

    At a point x with clearance c = distance(x) - inflation > 0 the open ball
    of radius c about x is clear (distance is a lower bound of the 1-Lipschitz
    true distance), so the march advances by c; the end b is checked itself.
    Where c < ``exact_below`` (near a grazing contact, where sphere tracing would
    crawl) the next piece, up to ``_EXACT_PIECE_CELLS`` cells long (and within the field's
    cap), is decided exactly by :meth:`OccupancyDistanceField.segments_clear`: an exact test
    of the same predicate, so the piece length changes the cost, not the answer (up to
    rounding at a contact). Clearance <= 0 rejects;
    so does running out of ``max_steps`` (each step advances by at least
    min(exact_below, resolution), so this only guards against misuse): the
    answer errs only towards "invalid".
    """
    n = a.shape[0]
    ok = np.ones(n, dtype=bool)
    if field.empty or n == 0:
        return ok
    h = field.resolution
    length = np.sqrt(np.einsum("nd,nd->n", b - a, b - a))
    u = np.where(length[:, None] > 0, (b - a) / np.maximum(length, 1e-300)[:, None], 0.0)
    t = np.zeros(n)
    # The cheap lattice bound is within resolution * sqrt(d) / 2 of the truth:
    # use it where it already gives a long step, the exact distance elsewhere.
    cheap_ok = max(h * math.sqrt(field.dim), exact_below)
    near_cap = inflation + cheap_ok + h
    # An exact piece's test window must stay within the field's cap (segments_clear).
    piece_max = max(h, min(_EXACT_PIECE_CELLS.get(field.dim, 1) * h, field.max_distance - inflation))
    # The ends b and the first step's points a in one query: b is clear iff its step
    # clearance is > 0 (the cheap bound, or the exact distance below near_cap).
    first = field._step_clearances(np.concatenate([b, a]), inflation, cheap_ok, near_cap)
    ok &= first[:n] > 0.0
    active = np.nonzero(ok & (length > 0))[0]
    for step in range(max_steps):
        if active.size == 0:
            return ok
        x = a[active] + t[active, None] * u[active]
        c = first[n + active] if step == 0 else field._step_clearances(x, inflation, cheap_ok, near_cap)
        blocked = c <= 0.0
        ok[active[blocked]] = False
        local = (c < exact_below) & ~blocked
        if local.any():
            rows = active[local]
            piece = np.minimum(length[rows] - t[rows], piece_max)
            clear = field._segments_clear(x[local], x[local] + piece[:, None] * u[rows], inflation)
            ok[rows[~clear]] = False
            c[local] = np.where(clear, piece, 0.0)
            blocked[local] = ~clear
        t[active] += c
        done = blocked | (t[active] >= length[active])
        active = active[~done]
    ok[active] = False
    return ok


class GridMotionValidator(MotionValidator):
    """Exact-conservative segment check on the field by sphere tracing.

    A segment is valid iff both ends are in the (box) bounds and every point
    of it is farther than ``inflation`` from the occupied region: sphere
    tracing in the open, and where the clearance drops below ``exact_below``
    (default ``resolution / 2``) an exact segment-box test of the next piece
    (a few cells long) against the nearby occupied cells. It never
    accepts a segment that touches the inflated region and, up to rounding,
    rejects only those that do (or that need more than ``max_steps`` steps;
    each advances at least min(exact_below, resolution)). No sampling
    resolution: thin obstacles are not missed.
    """

    def __init__(self, field: OccupancyDistanceField, space: RealVectorSpace, *, inflation: float,
                 exact_below: float | None = None, max_steps: int = 100_000):
        super().__init__()
        self.field, self.space, self.inflation = _checked_setup(field, space, inflation)
        self.exact_below = 0.5 * field.resolution if exact_below is None else float(exact_below)
        if not (self.exact_below > 0 and np.isfinite(self.exact_below)):
            raise ValueError(f"exact_below must be a positive number, got {exact_below}")
        if int(max_steps) < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        self.max_steps = int(max_steps)

    def _check_motions(self, a, b):
        inside = np.all((np.minimum(a, b) >= self.space.lower) & (np.maximum(a, b) <= self.space.upper), axis=1)
        out = np.zeros(a.shape[0], dtype=bool)
        rows = np.nonzero(inside)[0]
        if rows.size:
            out[rows] = _march(self.field, a[rows], b[rows], self.inflation, self.exact_below, self.max_steps)
        return out


MAP_CHECKERS = ("boxes", "field")
"""How a problem on a map answers validity (:func:`make_grid_problem`,
:func:`ptm_drake.maps.map_problem`): ``"boxes"`` (the blocked cells merged into boxes,
:func:`cell_obstacle_set`: an ObstacleValidityChecker and ObstacleMotionValidator on the
compiled obstacle kernels) or ``"field"`` (the exact distance field's GridValidityChecker and
GridMotionValidator)."""


def make_grid_problem(occupancy, grid: OccupancyGrid, *, start, goal, inflation: float,
                      goal_tolerance: float = 0.5, bounds=None, sensors: SensorField | None = None,
                      unknown_is_occupied: bool = False, name: str = "grid",
                      max_distance: float | None = None, checker: str = "field", known=None,
                      known_cells=None) -> Problem:
    """A :class:`Problem` on the occupancy map.

    ``bounds``: None (the grid box), a RealVectorSpace, or a (d, 2) array of
    [low, high] rows. ``inflation`` = robot radius + d_safe.

    ``checker``: ``"field"`` plans on the map's :class:`OccupancyDistanceField`
    (:class:`GridValidityChecker`, :class:`GridMotionValidator`; distances
    beyond ``max_distance`` reported as ``max_distance``); ``"boxes"`` on the
    occupied cells merged into boxes (:func:`cell_obstacle_set`), answered by
    the compiled obstacle kernels that the planners' compiled loops call: the
    same valid states and segments up to rounding, exact clearances with no
    cap (``max_distance`` is then unused), 20-200x cheaper per segment.

    ``known`` (an ObstacleSet in the map's dimension) and ``known_cells`` (a bool map): the
    obstacles known exactly, whose rasterized cells ``known_cells`` are replaced by them
    (:class:`KnownObstacleField`; with ``"boxes"`` the remaining cells' boxes and ``known``'s
    shapes, each inflated).
    """
    if (known is None) != (known_cells is None):
        raise ValueError("known and known_cells go together")
    if checker not in MAP_CHECKERS:
        raise ValueError(f"checker must be one of {', '.join(MAP_CHECKERS)}, got {checker!r}")
    occ = _check_map(occupancy, grid)
    if bounds is None:
        space = RealVectorSpace(grid.lower, grid.lower + np.asarray(grid.shape) * grid.resolution)
    elif isinstance(bounds, RealVectorSpace):
        space = bounds
    else:
        b = np.asarray(bounds, dtype=float)
        if b.shape != (occ.ndim, 2):
            raise ValueError(f"bounds must be a RealVectorSpace or a ({occ.ndim}, 2) array, got shape {b.shape}")
        space = RealVectorSpace(b[:, 0], b[:, 1])
    if checker == "boxes":
        from ptm_drake.space import ObstacleMotionValidator, ObstacleValidityChecker

        if known is not None:
            occ = _without_known_cells(occ, known_cells)
        obstacles = cell_obstacle_set(occ, grid, inflation=inflation, unknown_is_occupied=unknown_is_occupied)
        if known is not None and known.count:
            from ptm_drake.geometry import ObstacleSet

            obstacles = ObstacleSet.from_arrays(
                occ.ndim, centers=known.centers, radii=known.radii,
                lowers=np.concatenate([obstacles.lowers, known.lowers]),
                uppers=np.concatenate([obstacles.uppers, known.uppers]), safe_distance=float(inflation))
        validity, motion = ObstacleValidityChecker(space, obstacles), ObstacleMotionValidator(space, obstacles)
    elif known is not None:
        field = KnownObstacleField(occ, grid, known=known, known_cells=known_cells,
                                   unknown_is_occupied=unknown_is_occupied, max_distance=max_distance)
        validity = GridValidityChecker(field, space, inflation=inflation)
        motion = GridMotionValidator(field, space, inflation=inflation)
    else:
        field = OccupancyDistanceField(occ, grid, unknown_is_occupied=unknown_is_occupied,
                                       max_distance=max_distance)
        validity = GridValidityChecker(field, space, inflation=inflation)
        motion = GridMotionValidator(field, space, inflation=inflation)
    return Problem(space, validity, motion, start, goal, goal_tolerance, sensors=sensors, name=name)


def blocked_cell_boxes(blocked) -> tuple[np.ndarray, np.ndarray]:
    """The blocked cells of a bool map as few disjoint axis-aligned boxes of cells:
    (lo, hi) int64 arrays (B, d), box b covering the cells lo[b] <= i < hi[b].

    Their union is exactly the blocked cells. Runs along the last axis are made first,
    then boxes equal in every other axis and adjacent along the next axis are merged,
    axis by axis towards the first (a deterministic greedy, not the fewest boxes:
    random-32-32-20's 205 blocked cells give 142 boxes, room-32-32-4's 342 give 134,
    arena's 347 give 48).
    """
    b = np.asarray(blocked, dtype=bool)
    d = b.ndim
    if not b.any():
        return np.zeros((0, d), np.int64), np.zeros((0, d), np.int64)
    # Runs along the last axis: a run starts where a blocked cell follows a free one.
    pad = np.pad(b, [(0, 0)] * (d - 1) + [(1, 1)]).astype(np.int8)
    edge = np.diff(pad, axis=-1)
    starts, ends = np.argwhere(edge == 1), np.argwhere(edge == -1)  # both in C order: pair up
    lo = starts.astype(np.int64)
    hi = starts.astype(np.int64) + 1
    hi[:, -1] = ends[:, -1]
    for axis in range(d - 2, -1, -1):
        others = [k for k in range(d) if k != axis]
        keys = [lo[:, k] for k in others] + [hi[:, k] for k in others]
        order = np.lexsort([lo[:, axis]] + keys[::-1])
        lo, hi = lo[order], hi[order]
        same = np.all(lo[1:, others] == lo[:-1, others], axis=1) & np.all(hi[1:, others] == hi[:-1, others], axis=1)
        joins = same & (lo[1:, axis] == hi[:-1, axis])
        first = np.concatenate([[True], ~joins])
        last = np.concatenate([~joins, [True]])
        new_lo, new_hi = lo[first].copy(), hi[last].copy()
        new_hi[:, others] = hi[first][:, others]
        lo, hi = new_lo, new_hi
    return lo, hi


def cell_obstacle_set(occupancy, grid: OccupancyGrid, *, inflation: float, unknown_is_occupied: bool = False):
    """The occupied region of a map (as :class:`OccupancyDistanceField` defines it: the union of
    the closed boxes of the OCCUPIED cells, and of the UNKNOWN ones with
    ``unknown_is_occupied``) as an :class:`~ptm_drake.geometry.ObstacleSet` of boxes with
    safe distance ``inflation``: the same valid states and segments as the grid checkers
    (both exact), answered by the compiled obstacle kernels, which the planners' compiled
    loops can call (docs/benchmarking.md, "Map import")."""
    from ptm_drake.geometry import ObstacleSet

    occ = _check_map(occupancy, grid)
    infl = float(inflation)
    if not (infl >= 0 and math.isfinite(infl)):
        raise ValueError(f"inflation must be a finite number >= 0, got {inflation}")
    blocked = occ == OCCUPIED
    if unknown_is_occupied:
        blocked |= occ == UNKNOWN
    lo, hi = blocked_cell_boxes(blocked)
    lower, h = np.asarray(grid.lower, dtype=float), float(grid.resolution)
    return ObstacleSet.from_arrays(occ.ndim, lowers=lower + lo * h, uppers=lower + hi * h, safe_distance=infl)


def first_blocked_index(points, field: OccupancyDistanceField, inflation: float, *,
                        exact_below: float | None = None) -> int | None:
    """First index i of a polyline whose point, or whose segment from point i - 1,
    comes within ``inflation`` of the occupied region; None when all is clear.

    Points are checked with distance <= inflation; segments by the same
    sphere tracing as :class:`GridMotionValidator` (no bounds).
    """
    _check_field(field)
    inflation = _check_inflation(field, inflation)
    p = field._points(points)
    if p.shape[0] == 0:
        return None
    step = 0.5 * field.resolution if exact_below is None else float(exact_below)
    blocked = field.distance(p, cap=inflation + field.resolution) <= inflation
    if p.shape[0] > 1:
        seg_ok = _march(field, p[:-1], p[1:], inflation, step, 100_000)
        blocked[1:] |= ~seg_ok
    hits = np.nonzero(blocked)[0]
    return int(hits[0]) if hits.size else None
