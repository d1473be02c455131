"""Visual-sensor deployment, coverage map and dead zones (paper, Remark 4).

Coverage follows the paper: S(x) = max_l 1[|x - s_l| <= r_l] (no occlusion
model). A point with S = 0 is in a dead zone. Automatic deployment is greedy
maximum coverage of the free cells of an occupancy grid: each step puts the
next sensor on the free cell centre whose disc covers the most still-uncovered
free cells (ties: lowest cell index), which is the classic (1 - 1/e)
approximation of maximum coverage. It is deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ptm_drake.space import StateValidityChecker

__all__ = ["SensorField", "OccupancyGrid", "occupancy_grid", "deploy_greedy", "rasterize_obstacles",
           "disc_cells", "sensed_map_update", "UNKNOWN", "FREE", "OCCUPIED"]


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


def occupancy_grid(validity: StateValidityChecker, lower, upper, resolution: float = 1.0) -> OccupancyGrid:
    lower = np.asarray(lower, float)
    upper = np.asarray(upper, float)
    shape = tuple(int(max(1, np.ceil((u - l) / resolution - 1e-9))) for l, u in zip(lower, upper))
    grid = OccupancyGrid(lower, float(resolution), shape, np.zeros(shape, dtype=bool))
    # A cell is free when its centre is a valid state: sensors are placed at
    # centres, so a partial last cell whose centre lies past ``upper`` is not
    # free (clipping the centre for the check put sensors outside the bounds).
    centers = grid.centers()
    free = validity.is_valid(centers).reshape(shape)
    return OccupancyGrid(lower, float(resolution), shape, free)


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

    def __len__(self) -> int:
        return int(self.radii.size)

    def covered(self, points) -> np.ndarray:
        """S(x) > 0: the point is seen by at least one sensor, (N,)."""
        p = np.atleast_2d(points)
        if self.axes is not None:
            p = p[:, self.axes]
        if len(self) == 0:
            return np.zeros(p.shape[0], dtype=bool)
        d2 = ((p[:, None, :] - self.positions[None]) ** 2).sum(axis=2)
        return np.any(d2 <= self.radii[None] ** 2, axis=1)

    def dead_zone(self, points) -> np.ndarray:
        return ~self.covered(points)

    def coverage_fraction(self, grid: OccupancyGrid) -> float:
        """Share of the grid's free cells that some sensor covers."""
        c = grid.centers()[grid.free.ravel()]
        return float(self.covered(c).mean()) if len(c) else 0.0


def _disc_kernel(radius: float, resolution: float, dim: int) -> np.ndarray:
    # Wide enough for every offset the disc test below accepts (its tolerance included): with
    # floor(radius / resolution) a radius just below a multiple of the resolution (6 - 1e-15 at
    # 2.0) lost the cells at exactly the radius that the coverage update counts as covered.
    r = int(np.floor(np.sqrt(radius * radius + 1e-9) / resolution))
    ax = np.arange(-r, r + 1) * resolution
    mesh = np.meshgrid(*([ax] * dim), indexing="ij")
    return (sum(m * m for m in mesh) <= radius * radius + 1e-9).astype(float)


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


class _SameConvolution:
    """``scipy.signal.fftconvolve(a, kernel, mode="same")`` for arrays of one shape, with numpy's
    FFT and the kernel's transform computed once.

    Not scipy.signal: importing it takes about half a second (it loads scipy.stats,
    scipy.interpolate, ...), and every ``ptm-drake plan`` of a scenario with automatic sensors
    deploys them (tests/test_cli_imports.py). The counts it gives are integers to well within
    0.5, so ``np.rint`` of either is the same (tests/test_sensors.py compares the two)."""

    def __init__(self, shape: tuple[int, ...], kernel: np.ndarray):
        self.shape = tuple(int(n) for n in shape)
        full = [n + int(k) - 1 for n, k in zip(self.shape, kernel.shape)]
        self.fft_shape = [_fast_length(n) for n in full]
        self.axes = tuple(range(len(self.shape)))
        self.kernel_fft = np.fft.rfftn(kernel, self.fft_shape, axes=self.axes)
        start = [(k - 1) // 2 for k in kernel.shape]  # the centre of the full result, as scipy's "same"
        self.window = tuple(slice(s, s + n) for s, n in zip(start, self.shape))

    def __call__(self, a: np.ndarray) -> np.ndarray:
        spectrum = np.fft.rfftn(a, self.fft_shape, axes=self.axes) * self.kernel_fft
        full = np.fft.irfftn(spectrum, self.fft_shape, axes=self.axes)
        return full[self.window]


def deploy_greedy(grid: OccupancyGrid, count: int, radius: float) -> SensorField:
    """Greedy max-coverage deployment of ``count`` sensors of ``radius``."""
    dim = len(grid.shape)
    centers = grid.centers()
    if count <= 0 or not grid.free.any():
        return SensorField(np.zeros((0, dim)), np.zeros(0))
    kernel = _disc_kernel(radius, grid.resolution, dim)
    convolve = _SameConvolution(grid.shape, kernel)
    uncovered = grid.free.astype(float)
    chosen: list[int] = []
    free_flat = grid.free.ravel()
    for _ in range(count):
        # gain[c] = uncovered free cells inside the disc around cell c.
        gain = np.rint(convolve(uncovered)).ravel()
        gain[~free_flat] = -1.0
        if chosen:
            gain[chosen] = -1.0
        best = int(np.argmax(gain))
        if gain[best] < 0:
            break
        chosen.append(best)
        d2 = ((centers - centers[best]) ** 2).sum(axis=1)
        uncovered.ravel()[d2 <= radius * radius + 1e-9] = 0.0
    return SensorField(centers[chosen], np.full(len(chosen), float(radius)))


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
