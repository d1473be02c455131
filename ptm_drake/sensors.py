"""Visual-sensor deployment, coverage map and dead zones (paper, Remark 4).

Coverage follows the paper: S(x) = max_l 1[|x - s_l| <= r_l] (no occlusion
model). A point with S = 0 is in a dead zone. Automatic deployment is greedy
maximum coverage of the free cells of an occupancy grid: each step puts the
next sensor on the free cell centre whose disc covers the most still-uncovered
free cells (ties: lowest cell index), which is the classic (1 - 1/e)
approximation of maximum coverage. It is deterministic.

Grids are sized from the scene and a cell budget, never from a fixed unit: an
automatic grid (``resolution=None``) has cells of the larger of the size that
tiles the bounds in at most ``GRID_CELLS[dim]`` cells and ``radius /
CELLS_PER_RADIUS`` (at most the longest extent / ``MIN_CELLS_PER_AXIS``), so a
map written in millimetres gets the same grid as the one in metres; an explicit
resolution that would need more than ``MAX_GRID_CELLS`` cells is refused with
:class:`GridBudgetError`. The deployment's work is bounded by the grid, not by
the number of sensors.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ptm_drake.geometry import _geometry_kernels
from ptm_drake.space import StateValidityChecker

_within_any = getattr(_geometry_kernels, "within_any", None)
"""The compiled one-point coverage test (None without the kernels, or with a stale build)."""
_covered_points = getattr(_geometry_kernels, "covered_points", None)
"""The compiled coverage test of many points (None without the kernels, or with a stale build)."""
_greedy_cover = getattr(_geometry_kernels, "greedy_cover", None)
"""The compiled greedy deployment loop (None without the kernels, or with a stale build)."""
COMPILED_DEPLOYMENT = True
"""Switch for tests and measurements: False deploys on the numpy route (FFT convolutions) and
answers coverage of many points with numpy."""

__all__ = ["SensorField", "OccupancyGrid", "occupancy_grid", "deploy_greedy", "rasterize_obstacles",
           "disc_cells", "sensed_map_update", "UNKNOWN", "FREE", "OCCUPIED", "GridBudgetError",
           "GRID_CELLS", "MAX_GRID_CELLS", "CELLS_PER_RADIUS", "MIN_CELLS_PER_AXIS", "grid_cells", "grid_shape",
           "auto_resolution", "grid_resolution"]

GRID_CELLS = {1: 1 << 12, 2: 1 << 16, 3: 1 << 18}
"""Most cells of an automatic grid, by dimension: 256 x 256 in 2D, 64 x 64 x 64 in 3D (a
higher dimension gets the 3D budget)."""
MAX_GRID_CELLS = 1 << 20
"""Most cells an explicit resolution may ask for (about 1000 x 1000 in 2D, 100^3 in 3D):
past it the grid and the deployment's convolutions would take hundreds of MiB."""
CELLS_PER_RADIUS = 5
"""An automatic grid's cells are at least ``radius / CELLS_PER_RADIUS`` wide: a sensor's disc
spans about 2 x 5 + 1 cells across, finer cells would not place sensors better."""
MIN_CELLS_PER_AXIS = 16
"""The radius tie never makes an automatic grid coarser than this many cells on its longest axis."""


class GridBudgetError(ValueError):
    """A grid's resolution would need more cells than its budget allows."""


def _extent(lower, upper) -> np.ndarray:
    lower = np.asarray(lower, float)
    upper = np.asarray(upper, float)
    with np.errstate(over="ignore", invalid="ignore"):
        ext = upper - lower
    if lower.shape != upper.shape or lower.ndim != 1 or not np.all(np.isfinite(ext)) or np.any(ext < 0):
        raise ValueError(f"bounds must be finite with lower <= upper, got {lower.tolist()} and {upper.tolist()}")
    return ext


def grid_cells(lower, upper, resolution: float) -> float:
    """Cells of the grid of ``resolution`` over the bounds, as a float (it may be huge or inf)."""
    ext = _extent(lower, upper)
    with np.errstate(over="ignore"):
        per_axis = np.maximum(1.0, np.ceil(ext / float(resolution) - 1e-9))
        return float(np.prod(per_axis))


def grid_shape(lower, upper, resolution: float) -> tuple[int, ...]:
    """Cells per axis of the grid of ``resolution`` over the bounds (the last cell may stick out)."""
    ext = _extent(lower, upper)
    return tuple(int(max(1, math.ceil(e / resolution - 1e-9))) for e in ext)


def auto_resolution(lower, upper, *, radius: float = 0.0, budget: int | None = None,
                    cells_per_radius: float = CELLS_PER_RADIUS) -> float:
    """The automatic cell size: the larger of the smallest size that tiles the bounds in at
    most ``budget`` cells (default ``GRID_CELLS[dim]``) and ``radius / cells_per_radius``
    (at most the longest extent / ``MIN_CELLS_PER_AXIS``)."""
    ext = _extent(lower, upper)
    dim = ext.size
    if not (math.isfinite(float(cells_per_radius)) and float(cells_per_radius) > 0):
        raise ValueError(f"cells_per_radius must be a finite number > 0, got {cells_per_radius!r}")
    budget = int(GRID_CELLS.get(dim, GRID_CELLS[3]) if budget is None else budget)
    if budget < 1:
        raise ValueError(f"budget must be >= 1, got {budget}")
    positive = ext[ext > 0]
    h = 0.0
    if positive.size:
        h = float(np.exp(np.log(positive).sum() / positive.size)) / budget ** (1.0 / positive.size)
        for _ in range(200):  # each round grows h by at least the cells' excess: a few rounds
            n = grid_cells(np.zeros(dim), ext, h)
            if n <= budget:
                break
            h *= (n / budget) ** (1.0 / positive.size) * (1.0 + 1e-9)
        else:
            h = float(positive.max())  # one cell on the longest axis, at most budget in all
    r = float(radius)
    if math.isfinite(r) and r > 0 and positive.size:
        # Tied to the radius, but never coarser than MIN_CELLS_PER_AXIS cells on the longest
        # axis (a disc larger than the map would otherwise make one cell, maybe not free).
        h = max(h, min(r / float(cells_per_radius), float(positive.max()) / MIN_CELLS_PER_AXIS))
    return h if h > 0 and math.isfinite(h) else 1.0  # bounds of no extent: one cell whatever h


def grid_resolution(lower, upper, resolution: float | None = None, *, radius: float = 0.0,
                    budget: int | None = None, max_cells: int = MAX_GRID_CELLS,
                    cells_per_radius: float = CELLS_PER_RADIUS) -> float:
    """``resolution`` checked against ``max_cells`` (:class:`GridBudgetError` past it), or
    the automatic one (:func:`auto_resolution`) when it is None."""
    if resolution is None:
        return auto_resolution(lower, upper, radius=radius, budget=budget, cells_per_radius=cells_per_radius)
    h = float(resolution)
    if not (h > 0 and math.isfinite(h)):
        raise ValueError(f"resolution must be a finite number > 0, got {resolution!r}")
    n = grid_cells(lower, upper, h)
    if n > max_cells:
        auto = auto_resolution(lower, upper, radius=radius, budget=budget, cells_per_radius=cells_per_radius)
        ext = _extent(lower, upper)
        per_axis = " x ".join(f"{max(1.0, math.ceil(e / h - 1e-9)):.4g}" for e in ext)
        raise GridBudgetError(
            f"resolution {h:g} asks for {n:.4g} cells ({per_axis}), more than the {max_cells} allowed; "
            f"leave it out for the automatic one ({auto:.4g} here) or give a coarser one")
    return h


@dataclass(frozen=True)
class OccupancyGrid:
    """Cell centres of a regular grid over the bounds and which are free."""

    lower: np.ndarray
    resolution: float
    shape: tuple[int, ...]
    free: np.ndarray  # bool, shape

    def centers(self) -> np.ndarray:
        axes = [self.lower[i] + (np.arange(n) + 0.5) * self.resolution for i, n in enumerate(self.shape)]
        mesh = np.meshgrid(*axes, indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=1)

    def index_of(self, points) -> tuple[np.ndarray, ...]:
        p = np.atleast_2d(points)
        idx = np.floor((p - self.lower) / self.resolution).astype(int)
        idx = np.clip(idx, 0, np.asarray(self.shape) - 1)
        return tuple(idx.T)


def occupancy_grid(validity: StateValidityChecker, lower, upper, resolution: float | None = None, *,
                   radius: float = 0.0, budget: int | None = None, max_cells: int = MAX_GRID_CELLS,
                   cells_per_radius: float = CELLS_PER_RADIUS,
                   should_stop: Callable[[], bool] | None = None) -> OccupancyGrid | None:
    """The free cells (valid centres) of a grid over the bounds.

    ``resolution`` None: the automatic cell size of :func:`auto_resolution` (from the
    bounds, the cell ``budget`` and the sensor ``radius``); an explicit one needing more
    than ``max_cells`` cells raises :class:`GridBudgetError`. ``should_stop``, if given, is
    asked between chunks of centre queries (of about 10 ms each, see
    :func:`ptm_drake.problem.in_chunks`); None is returned when it says stop.
    """
    from ptm_drake.problem import in_chunks

    lower = np.asarray(lower, float)
    upper = np.asarray(upper, float)
    h = grid_resolution(lower, upper, resolution, radius=radius, budget=budget, max_cells=max_cells,
                        cells_per_radius=cells_per_radius)
    shape = grid_shape(lower, upper, h)
    grid = OccupancyGrid(lower, h, shape, np.zeros(shape, dtype=bool))
    # A cell is free when its centre is a valid state: sensors are placed at
    # centres, so a partial last cell whose centre lies past ``upper`` is not
    # free (clipping the centre for the check put sensors outside the bounds).
    lattice_valid = getattr(validity, "lattice_valid", None)
    if lattice_valid is not None:
        # The checker answers the whole lattice at once (ObstacleValidityChecker: each
        # obstacle over the centres inside its box; clutter-3d-350 5.9 -> 1.2 ms CPU).
        axes = [lower[i] + (np.arange(n) + 0.5) * h for i, n in enumerate(shape)]
        return OccupancyGrid(lower, h, shape, np.asarray(lattice_valid(axes), dtype=bool).reshape(shape))
    centers = grid.centers()
    free = np.empty(len(centers), dtype=bool)

    def work(a: int, b: int) -> None:
        free[a:b] = validity.is_valid(centers[a:b])

    if not in_chunks(work, len(centers), should_stop, first=len(centers) if should_stop is None else 64):
        return None
    return OccupancyGrid(lower, h, shape, free.reshape(shape))


class WorkspaceSlice:
    """A validity checker asked about workspace points: each point's coordinates go on
    ``axes`` of ``reference``, the other coordinates held at the reference's, so a grid
    over the workspace (a robot base's (x, y)) asks about full states. The checker counts
    its checks as always."""

    def __init__(self, validity: StateValidityChecker, axes: tuple[int, ...], reference):
        self.validity = validity
        self.axes = list(axes)
        self.reference = np.asarray(reference, dtype=float).reshape(-1)

    def is_valid(self, points) -> np.ndarray:
        p = np.atleast_2d(np.asarray(points, dtype=float))
        states = np.repeat(self.reference[None], p.shape[0], axis=0)
        states[:, self.axes] = p
        return self.validity.is_valid(states)


_BRUTE_FORCE = 256
"""Up to this many sensors, coverage compares every point with every sensor."""
_PAIRS = 1 << 18
"""Point-sensor pairs per chunk of a brute-force coverage query."""
_MAX_GROUPS = 16
"""More sensors than ``_BRUTE_FORCE`` in at most this many distinct radii: k-d trees."""


class SensorField:
    """Deployed sensors: positions (S, d) and coverage radii (S,).

    ``axes``, if given, are the coordinates of a state the sensors see (for a
    robot planned in (x, y, theta), ``(0, 1)``: the sensors cover the workspace
    position, whatever the heading); positions then have ``len(axes)`` columns.
    """

    def __init__(self, positions, radii, *, axes: tuple[int, ...] | None = None):
        self.positions = np.asarray(positions, dtype=float)
        self.radii = np.asarray(radii, dtype=float).reshape(-1)
        if self.positions.ndim != 2 or self.positions.shape[0] != self.radii.shape[0]:
            raise ValueError("positions must be (S, d) and radii (S,)")
        self.axes = None if axes is None else tuple(int(a) for a in axes)
        if self.axes is not None and len(self.axes) != self.positions.shape[1]:
            raise ValueError(f"axes {self.axes} must name one state coordinate per position column "
                             f"({self.positions.shape[1]})")
        if len(self) > _BRUTE_FORCE:
            # The k-d trees (and scipy.spatial's import, ~0.3 s) now, with the problem, not in
            # the first planner's timed solve.
            self._groups()

    def __len__(self) -> int:
        return int(self.radii.size)

    def covered(self, points) -> np.ndarray:
        """S(x) > 0: the point is seen by at least one sensor, (N,).

        Memory stays bounded whatever the number of sensors: up to ``_BRUTE_FORCE``
        sensors every point is compared with every sensor (in chunks of points), past it
        each group of sensors of one radius answers from a k-d tree."""
        p = np.atleast_2d(np.asarray(points, dtype=float))
        if self.axes is not None:
            p = p[:, self.axes]
        if len(self) == 0:
            return np.zeros(p.shape[0], dtype=bool)
        if len(self) > _BRUTE_FORCE and self._groups() is not None:
            out = np.zeros(p.shape[0], dtype=bool)
            for radius, tree in self._groups():
                rest = np.nonzero(~out)[0]
                if not rest.size:
                    break
                d, _ = tree.query(p[rest], k=1)
                with np.errstate(over="ignore"):
                    out[rest] = d * d <= radius * radius
            return out
        if p.shape[0] == 1 and _within_any is not None:  # one point (IRPA's dead zones): no temporaries
            try:
                return np.array([_within_any(self.positions, self.radii, p[0])])
            except (TypeError, ValueError):  # not float64 arrays of the kernels' dimensions
                pass
        elif _covered_points is not None and COMPILED_DEPLOYMENT:  # a resampled path: no (N, S, d) temporaries
            try:
                return _covered_points(self.positions, self.radii, p)
            except (TypeError, ValueError):
                pass
        out = np.empty(p.shape[0], dtype=bool)
        rows = max(1, _PAIRS // len(self))
        with np.errstate(over="ignore", invalid="ignore"):  # a radius of 1e200 covers all: inf
            r2 = self.radii[None] ** 2
            for a in range(0, p.shape[0], rows):
                d2 = ((p[a:a + rows, None, :] - self.positions[None]) ** 2).sum(axis=2)
                out[a:a + rows] = np.any(d2 <= r2, axis=1)
        return out

    def _groups(self):
        """[(radius, k-d tree of its sensors)] when few distinct radii, else None (cached)."""
        if not hasattr(self, "_trees"):
            radii = np.unique(self.radii)
            self._trees = None
            if radii.size <= _MAX_GROUPS:
                from scipy.spatial import cKDTree  # here: a field of few sensors pays nothing

                self._trees = [(float(r), cKDTree(self.positions[self.radii == r])) for r in radii[::-1]]
        return self._trees

    def dead_zone(self, points) -> np.ndarray:
        return ~self.covered(points)

    def coverage_fraction(self, grid: OccupancyGrid) -> float:
        """Share of the grid's free cells that some sensor covers."""
        c = grid.centers()[grid.free.ravel()]
        return float(self.covered(c).mean()) if len(c) else 0.0


def _fast_length(n: int) -> int:
    """The least 5-smooth number >= n (2^a 3^b 5^c: a size the FFT handles quickly)."""
    best = 1 << max(0, (n - 1).bit_length())
    p5 = 1
    while p5 < best:
        p35 = p5
        while p35 < best:
            p = p35
            while p < n:
                p *= 2
            best = min(best, p)
            p35 *= 3
        p5 *= 5
    return best


def _fftconvolve(a: np.ndarray, kernel: np.ndarray, mode: str) -> np.ndarray:
    """What ``scipy.signal.fftconvolve(a, kernel, mode)`` gives for mode "full" or "same",
    with numpy's FFT.

    Not scipy.signal: importing it takes about half a second (it loads scipy.stats,
    scipy.interpolate, ...), and every ``ptm-drake plan`` of a scenario with automatic
    sensors deploys them (tests/test_cli_imports.py). The counts convolved here are integers
    to well within 0.5, so ``np.rint`` of either result is the same (tests/test_sensors.py)."""
    full_shape = [n + k - 1 for n, k in zip(a.shape, kernel.shape)]
    fft_shape = [_fast_length(n) for n in full_shape]
    axes = tuple(range(a.ndim))
    spectrum = np.fft.rfftn(a, fft_shape, axes=axes) * np.fft.rfftn(kernel, fft_shape, axes=axes)
    full = np.fft.irfftn(spectrum, fft_shape, axes=axes)
    if mode == "full":
        return full[tuple(slice(0, n) for n in full_shape)]
    start = [(k - 1) // 2 for k in kernel.shape]  # the centre of the full result, as scipy's "same"
    return full[tuple(slice(s, s + n) for s, n in zip(start, a.shape))]


def _disc_kernel(radius: float, resolution: float, dim: int, shape=None) -> np.ndarray:
    """1 where the cell offset's centre lies within ``radius``; at most ``shape - 1`` cells
    each side (a larger offset never meets the grid)."""
    # Wide enough for every offset the disc test below accepts (its tolerance included): with
    # floor(radius / resolution) a radius just below a multiple of the resolution (6 - 1e-15 at
    # 2.0) lost the cells at exactly the radius that the coverage update counts as covered.
    # The tolerance is relative (it was 1e-9 absolute: nothing at all for a radius in millimetres,
    # 4e-5 of the radius squared for one in kilometres).
    reach2 = radius * radius * (1.0 + 1e-10)
    r = int(min(np.floor(np.sqrt(reach2) / resolution), 1 << 30))
    rs = [r] * dim if shape is None else [min(r, int(n) - 1) for n in shape]
    axes = [np.arange(-k, k + 1) * resolution for k in rs]
    mesh = np.meshgrid(*axes, indexing="ij")
    return (sum(m * m for m in mesh) <= reach2).astype(float)


def deploy_greedy(grid: OccupancyGrid, count: int, radius: float, *,
                  should_stop: Callable[[], bool] | None = None,
                  axes: tuple[int, ...] | None = None) -> SensorField | None:
    """Greedy max-coverage deployment of ``count`` sensors of ``radius``.

    Each sensor goes to the free cell centre whose disc covers the most still-uncovered
    free cells (ties: the lowest cell index); once every free cell is covered, the rest go
    to the lowest-index free cells left. At most one sensor per free cell: a larger
    ``count`` gives one per free cell. A radius smaller than the cells covers one cell.

    The work is bounded by the grid, not by ``count``: the gains are one convolution, then
    each sensor updates them only around itself, the best cell is found from per-row
    maxima, and sensors past full coverage cost nothing. ``should_stop``, if given, is
    asked between sensors; None is returned when it says stop. ``axes``: the state
    coordinates the grid's axes are (``SensorField.axes``; None: all of them).
    """
    dim = len(grid.shape)
    count = int(count)
    if count <= 0 or not grid.free.any():
        return SensorField(np.zeros((0, dim)), np.zeros(0), axes=axes)
    kern, half, padded, strides, spans = _disc_layout(float(radius), float(grid.resolution), tuple(grid.shape))
    free0 = grid.free if dim > 1 else grid.free[None, :]
    shape = np.asarray(free0.shape, dtype=np.int64)
    inner = tuple(slice(int(k), int(k + n)) for k, n in zip(half, shape))
    free = np.zeros(padded, dtype=bool)
    free[inner] = free0
    if not (COMPILED_DEPLOYMENT and _greedy_cover is not None):
        spans = None
    if spans is not None:
        chosen = _greedy_cover(free.ravel().view(np.uint8), padded, tuple(int(k) for k in half), *spans,
                               count, should_stop)
        if chosen is None:
            return None
        return _field(chosen, padded, half, grid, dim, radius, axes)
    uncovered = free.ravel().copy()
    left = int(uncovered.sum())
    # score[c] = the uncovered free cells inside the disc around cell c while c is free and
    # has no sensor; far below 0 otherwise (so later decrements keep it there).
    unavailable = -(1 << 60)
    score_grid = np.full(padded, unavailable, dtype=np.int64)
    gains = np.rint(_fftconvolve(free0.astype(float), kern, "same")).astype(np.int64)
    score_grid[inner] = np.where(free0, gains, unavailable)
    score = score_grid.ravel()
    row_max = score_grid.max(axis=-1)  # the best cell is found row by row
    offsets = (np.argwhere(kern > 0) - half) @ strides  # flat offsets of the disc's cells
    n_disc = offsets.size
    fft_cells = int(np.prod(4 * half + 1))
    row_len = padded[-1]
    chosen: list[int] = []
    if n_disc == 1:  # a disc of one cell: every free cell gains 1, so they go in index order
        chosen = np.flatnonzero(score >= 0)[:count].tolist()
    while len(chosen) < count and n_disc > 1:
        if should_stop is not None and should_stop():
            return None
        if left == 0:  # every gain is 0: the lowest free indices left, in order
            rest = np.flatnonzero(score >= 0)[: count - len(chosen)]
            chosen.extend(rest.tolist())
            break
        row = int(np.argmax(row_max))  # first best row, then first best cell: the lowest index
        c = row * row_len + int(np.argmax(score[row * row_len:(row + 1) * row_len]))
        if score[c] < 0:
            break  # every free cell has a sensor
        chosen.append(c)
        score[c] = unavailable
        new = c + offsets
        new = new[uncovered[new]]
        centre = np.array(np.unravel_index(c, padded), dtype=np.int64)
        if new.size:
            left -= int(new.size)
            # The newly covered cells leave the gain of every cell whose disc holds them.
            if new.size * n_disc <= 4 * fft_cells:
                uncovered[new] = False
                np.subtract.at(score, (new[:, None] + offsets[None, :]).ravel(), 1)
            else:
                window = tuple(slice(int(k - r), int(k + r + 1)) for k, r in zip(centre, half))
                mask = np.zeros(padded, dtype=bool)  # the new cells, around the sensor
                mask.ravel()[new] = True
                uncovered[new] = False
                delta = np.rint(_fftconvolve(mask[window].astype(float), kern, "full")).astype(np.int64)
                first = centre - 2 * half  # padded index of delta[0, ...]
                dst, src = [], []
                for a in range(len(padded)):
                    g0, g1 = max(int(first[a]), 0), min(int(first[a]) + delta.shape[a], padded[a])
                    dst.append(slice(g0, g1))
                    src.append(slice(g0 - int(first[a]), g1 - int(first[a])))
                score_grid[tuple(dst)] -= delta[tuple(src)]
        # Every changed score lies within twice the kernel's half width of the sensor.
        rows = tuple(slice(max(int(k - 2 * r), 0), int(k + 2 * r + 1)) for k, r in zip(centre[:-1], half[:-1]))
        row_max[rows] = score_grid[rows].max(axis=-1)
    return _field(chosen, padded, half, grid, dim, radius, axes)


_LAYOUTS: dict[tuple, tuple] = {}
"""The last few disc layouts, by (radius, resolution, shape): every IRPA solve of a problem
without sensors deploys on the same grid, and the layout's numpy set-up was half the
deployment on small grids (arena-b12-0: 0.19 of 0.40 ms)."""
_LAYOUTS_KEPT = 8
_LAYOUT_CACHED_CELLS = 1 << 18
"""Layouts whose kernel has more cells than this are rebuilt each time (at most 2 MiB kept each)."""


def _disc_layout(radius: float, resolution: float, shape: tuple[int, ...]):
    """(kernel, half widths, padded shape, flat strides, spans) of the disc on a grid of
    ``shape`` for deploy_greedy, the kernel at least 2D (a 1D grid is one row) and the
    grid padded by the kernel's half width (a disc around any cell stays inside the array,
    so flat offsets never wrap); spans (``_disc_spans``) None past 3 axes. The arrays are
    read-only: a layout is kept for the next deployment on the same grid."""
    key = (float(radius), float(resolution), tuple(int(n) for n in shape))
    layout = _LAYOUTS.get(key)
    if layout is None:
        layout = _build_disc_layout(*key)
        if layout[0].size <= _LAYOUT_CACHED_CELLS:
            if len(_LAYOUTS) >= _LAYOUTS_KEPT:
                _LAYOUTS.pop(next(iter(_LAYOUTS)))
            _LAYOUTS[key] = layout
    return layout


def _build_disc_layout(radius: float, resolution: float, shape: tuple[int, ...]):
    dim = len(shape)
    kernel = _disc_kernel(radius, resolution, dim, shape)
    kern = kernel if dim > 1 else kernel[None, :]
    lifted = shape if dim > 1 else (1,) + shape
    half = (np.asarray(kern.shape, dtype=np.int64) - 1) // 2
    padded = tuple(int(n) for n in np.asarray(lifted, dtype=np.int64) + 2 * half)
    strides = np.array([math.prod(padded[a + 1:]) for a in range(len(padded))], dtype=np.int64)
    spans = _disc_spans(kern, half, padded)
    for a in (kern, half, strides, *(spans or ())):
        a.flags.writeable = False
    return kern, half, padded, strides, spans


def _field(chosen, padded, half, grid: OccupancyGrid, dim: int, radius: float, axes) -> SensorField:
    """The sensors on the ``chosen`` cells (flat indices into the padded grid)."""
    cells = np.stack(np.unravel_index(np.asarray(chosen, dtype=np.int64), padded), axis=1) - half
    if dim == 1:
        cells = cells[:, 1:]
    centers = grid.lower + (cells + 0.5) * float(grid.resolution)
    return SensorField(centers.reshape(-1, dim), np.full(len(chosen), float(radius)), axes=axes)


def _disc_spans(kern: np.ndarray, half: np.ndarray, padded: tuple[int, ...]):
    """(row offsets, half widths) of the disc's rows for the compiled loop (``greedy_cover``):
    the disc holds row ``r + offset`` from column ``x - width`` to ``x + width``. None when
    the grid has more than 3 axes (the compiled loop takes 2 or 3)."""
    if kern.ndim > 3:
        return None
    lead = kern.reshape(-1, kern.shape[-1]) > 0
    rows = np.nonzero(lead.any(axis=1))[0]
    widths = (lead[rows].sum(axis=1) - 1) // 2
    # A disc row is one centred run of cells (the disc is convex and symmetric).
    run = np.abs(np.arange(kern.shape[-1]) - half[-1])[None, :] <= widths[:, None]
    if not np.array_equal(run, lead[rows]):
        raise AssertionError("a disc row is not a centred run of cells")
    row_strides = np.array([math.prod(padded[a + 1:-1]) for a in range(kern.ndim - 1)], dtype=np.int64)
    offsets = (np.stack(np.unravel_index(rows, kern.shape[:-1]), axis=1) - half[:-1]) @ row_strides
    return np.ascontiguousarray(offsets, dtype=np.int64), np.ascontiguousarray(widths, dtype=np.int64)


UNKNOWN, FREE, OCCUPIED = -1, 0, 1


def sensed_map_update(previous: np.ndarray, covered: np.ndarray, observed_occupied: np.ndarray) -> np.ndarray:
    """The paper's m(t) = L(m(t-1), S, D(t)): covered cells take the sensors' data,
    dead-zone cells keep their previous state (UNKNOWN until first seen).

    ``previous`` int8 grid of UNKNOWN/FREE/OCCUPIED; ``covered`` and
    ``observed_occupied`` bool grids of the same shape.
    """
    previous = np.asarray(previous)
    if previous.shape != np.shape(covered) or previous.shape != np.shape(observed_occupied):
        raise ValueError(f"grids differ in shape: {previous.shape}, {np.shape(covered)}, {np.shape(observed_occupied)}")
    out = previous.astype(np.int8, copy=True)
    out[covered] = np.where(np.asarray(observed_occupied)[covered], OCCUPIED, FREE)
    return out


def _index_window(grid: OccupancyGrid, lo, hi) -> tuple[slice, ...] | None:
    """Index slices of the cells whose centres may lie in the box [lo, hi]; None when empty."""
    shape = np.asarray(grid.shape)
    first = np.ceil((np.asarray(lo, float) - grid.lower) / grid.resolution - 0.5).astype(int)
    last = np.floor((np.asarray(hi, float) - grid.lower) / grid.resolution - 0.5).astype(int)
    first = np.maximum(first, 0)
    last = np.minimum(last, shape - 1)
    if np.any(last < first):
        return None
    return tuple(slice(int(a), int(b) + 1) for a, b in zip(first, last))


def _window_centres(grid: OccupancyGrid, window: tuple[slice, ...]) -> np.ndarray:
    axes = [grid.lower[i] + (np.arange(w.start, w.stop) + 0.5) * grid.resolution for i, w in enumerate(window)]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


def rasterize_obstacles(obstacles, grid: OccupancyGrid, margin: float = 0.0) -> np.ndarray:
    """Bool grid: cells whose centre lies within ``margin`` of some obstacle.

    ``obstacles`` is a :class:`ptm_drake.geometry.ObstacleSet` (its own
    ``safe_distance`` is ignored: distances are to the real surfaces). With
    ``margin`` = half the cell diagonal, every cell that touches an obstacle
    is marked, so the marked cells' boxes cover every obstacle (a conservative
    map). Only the cells inside each obstacle's bounding box (plus margin) are
    tested, so the cost follows the obstacles' volume, not the map's.
    """
    out = np.zeros(grid.shape, dtype=bool)
    shapes = [(np.asarray(s.center, float) - s.radius, np.asarray(s.center, float) + s.radius, s)
              for s in obstacles.spheres]
    shapes += [(np.asarray(b.lower, float), np.asarray(b.upper, float), b) for b in obstacles.boxes]
    for lo, hi, shape in shapes:
        window = _index_window(grid, lo - margin, hi + margin)
        if window is None:
            continue
        c = _window_centres(grid, window)
        if hasattr(shape, "radius"):
            d = np.maximum(np.linalg.norm(c - np.asarray(shape.center, float), axis=1) - shape.radius, 0.0)
        else:
            gap = np.maximum(np.maximum(np.asarray(shape.lower, float) - c, c - np.asarray(shape.upper, float)), 0.0)
            d = np.linalg.norm(gap, axis=1)
        out[window] |= (d <= margin).reshape(out[window].shape)
    return out


def disc_cells(grid: OccupancyGrid, centre, radius: float) -> np.ndarray:
    """Bool grid: cells whose centre lies within ``radius`` of ``centre`` (a ball in 3D)."""
    out = np.zeros(grid.shape, dtype=bool)
    c0 = np.asarray(centre, float)
    window = _index_window(grid, c0 - radius, c0 + radius)
    if window is None:
        return out
    c = _window_centres(grid, window)
    out[window] = (np.linalg.norm(c - c0, axis=1) <= radius).reshape(out[window].shape)
    return out
