"""DW-RRT: RRT over a dynamically weighted map (a baseline of the paper's Fig. 14).

B. Zhao et al., "Research on hybrid navigation algorithm and multi-objective
cooperative planning method for electric inspection robot", Energy Reports 9,
805-813 (2023). Cui et al. 2024 describe it only as an RRT over a dynamically
weighted map that predicts collision-prone paths ahead of time; no further
detail survives, so this is our reading:

* The map is a grid over the space's bounds (cell size ``resolution``,
  coarsened until it has at most ``max_cells`` cells, so 3D and large maps
  stay cheap; the cells tile the bounds exactly). Each cell has a weight in
  [0, 1], the predicted collision-proneness.
* Static weights come from obstacle proximity, read as a prior collision
  probability: 1/2 for a cell whose centre lies on the surface of an
  (inflated) obstacle, falling linearly to 0 at clearance D outside and
  rising to 1 at depth D inside, D = max(``influence_distance``, cell size).
  With a :class:`~ptm_drake.space.ClearanceOracle`, a valid centre's
  clearance c gives w = 1/2 - c / (2 D). Without one, and inside obstacles in
  both cases (the clearance is 0 there), the distance is estimated on the
  grid as (r - 1/2) h: r is the Chebyshev cell distance from the centre to
  the nearest centre of the other kind (valid / invalid), h the cell size.
  The map is built inside ``solve``; the termination condition is polled
  between chunks of cell-centre queries.
* Observed collisions raise weights: when a motion fails its collision check,
  every cell along it gets w <- w + f * ``collision_rise`` * (1 - w), where the
  profile f is the position along the motion (0 at the valid node, 1 at the
  new state) for an extension, and a tent (1 in the middle, 0 at both valid
  ends) for a failed goal connection.
* Weights decay with time: each iteration a cell's excess over its static
  weight shrinks by the factor (1 - ``decay``), so the map returns to the
  static proximity weights. (Evaluated lazily per cell, so an iteration costs
  nothing per cell.)
* Sampling is biased by the map: a uniform sample is kept with probability
  1 - w(cell); after ``max_sample_tries`` refusals the last sample is used, so
  sampling never hangs. The goal is sampled with probability ``goal_bias``.
* Ahead-of-time prediction: an extension whose maximum weight over the cells
  it crosses (all but the cell of the tree node it starts from, which is
  known valid) exceeds ``prereject_threshold`` is rejected without a
  collision check. After ``max_prerejections`` such rejections in a row the
  next one is checked anyway, so the planner stays probabilistically
  complete. A threshold of 1.0 never pre-rejects.

Otherwise it is :mod:`ptm_drake.planners.rrt`: fixed ``step``, a new node
within ``step`` of the goal tries to connect to it, the first connection ends
the search. The map of the last solve stays readable as
:attr:`DWRRT.last_weight_map` (and :attr:`DWRRT.weight_map` during a solve).

An optional ``recorder`` (constructor keyword) sees every extension decision:
``recorder.begin(problem)`` once the map is built, then per extension
``recorder.attempt(iteration, w_max, checked, valid)`` with ``w_max`` the
edge's maximum cell weight (computed even when ``prereject_threshold`` is 1),
``checked`` False for a pre-rejected edge (then ``valid`` is False: no node)
and ``valid`` the collision check's answer otherwise. A successful goal
connection adds the goal as one more node in the same iteration; it is not
reported. The recorder draws no random numbers, so the search is the same
with or without it (studies/data_prediction.py uses it).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ptm_drake.planners import compiled
from ptm_drake.planners.base import Planner, SearchOutcome, Tree, UniformBatchSampler, resolve_length, resolve_range, steer, check_options
from ptm_drake.problem import Problem, Progress, Status, TerminationCondition, in_chunks
from ptm_drake.space import ClearanceOracle, StateValidityChecker

__all__ = ["DWRRT", "DWRRTOptions", "WeightMap"]

PAPER_LENGTHS = {"resolution": 0.5, "influence_distance": 1.0}
"""DW-RRT's length options as they were on the paper map: their defaults there; elsewhere these
values times the scene's length unit."""


@dataclass(frozen=True)
class DWRRTOptions:
    step: float | None = None
    """Extension length. None: 0.2 x the space's maximum extent, the range every planner
    gets by default (OMPL's self-configured range; docs/benchmarking.md)."""
    goal_bias: float = 0.05
    """Probability of sampling the goal (as goal_bias_rrt, so the map is the only difference)."""
    resolution: float | None = None
    """Requested cell size of the weight map (coarsened to respect ``max_cells``). None: 0.5 u,
    u the scene's length unit (the space's maximum extent / 59.68, the paper map's;
    ``ptm_drake.space.length_unit``): 0.5 on the paper map."""
    max_cells: int = 250_000
    """Upper bound on the number of map cells."""
    influence_distance: float | None = None
    """D: obstacles raise static weights within this clearance (at least one cell). None: 1.0 u
    (1 on the paper map)."""
    collision_rise: float = 0.5
    """Share of the gap to 1 that an observed collision adds to a cell's weight."""
    decay: float = 0.01
    """Per-iteration decay of a cell's excess weight towards its static weight."""
    prereject_threshold: float = 0.9
    """An extension whose max cell weight exceeds this is rejected unchecked (1.0: never)."""
    max_prerejections: int = 10
    """K: after this many pre-rejections in a row the next edge is checked anyway."""
    max_sample_tries: int = 10
    """Uniform samples drawn per iteration before the map's refusal is overridden."""

    def __post_init__(self):
        check_options(self, step="length", goal_bias="fraction", resolution="length", max_cells="count", influence_distance="length", collision_rise="nonnegative", decay="fraction", prereject_threshold="fraction", max_prerejections="count0", max_sample_tries="count")


class WeightMap:
    """The dynamic weighted map: static proximity weights plus decaying excess.

    Cells are indexed in C order over ``shape``; ``cell_size`` is per axis.
    Time is the planner's iteration count: a cell's weight at iteration ``it``
    is ``static + excess * (1 - decay) ** (it - stamp)``.
    """

    def __init__(self, lower, upper, resolution: float, max_cells: int, decay: float, rise: float):
        self.lower = np.asarray(lower, float)
        self.upper = np.asarray(upper, float)
        extent = self.upper - self.lower
        dim = self.lower.size
        res = float(resolution)
        if res <= 0:
            raise ValueError("resolution must be > 0")
        while True:
            shape = np.maximum(1, np.ceil(extent / res - 1e-9)).astype(np.int64)
            cells = int(np.prod(shape))
            if cells <= max_cells:
                break
            res *= (cells / max_cells) ** (1.0 / dim) * (1.0 + 1e-6)
        self.resolution = res
        self.shape = tuple(int(n) for n in shape)
        self.cell_size = np.where(extent > 0, extent / shape, res)
        self.strides = np.array([int(np.prod(shape[i + 1:])) for i in range(dim)], dtype=np.int64)
        self.size = cells
        self.static = np.zeros(cells)
        self.excess = np.zeros(cells)
        self.stamp = np.zeros(cells, dtype=np.int64)
        self.keep = 1.0 - float(decay)
        self.rise = float(rise)
        self._half_min_size = 0.5 * float(self.cell_size.min())
        self._l = self.lower.tolist()
        self._inv = (1.0 / self.cell_size).tolist()
        self._hi = [n - 1 for n in self.shape]
        self._st = self.strides.tolist()

    def centers(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Centres of the cells with flat indices in [start, stop), (N, d)."""
        flat = np.arange(start, self.size if stop is None else stop)
        idx = np.stack(np.unravel_index(flat, self.shape), axis=1)
        return self.lower + (idx + 0.5) * self.cell_size

    def cell(self, x) -> int:
        """Flat index of the cell holding x (clipped into the grid)."""
        if isinstance(x, np.ndarray):
            x = x.tolist()
        c = 0
        for xi, li, inv, hi, st in zip(x, self._l, self._inv, self._hi, self._st):
            k = int((xi - li) * inv)
            c += (0 if k < 0 else hi if k > hi else k) * st
        return c

    def weight_of(self, c: int, it: int) -> float:
        e = self.excess[c]
        if e == 0.0:
            return float(self.static[c])
        return float(self.static[c] + e * self.keep ** (it - self.stamp[c]))

    def weights(self, it: int) -> np.ndarray:
        """The whole map at iteration ``it``, shaped ``shape``."""
        w = self.static + self.excess * self.keep ** (it - self.stamp).astype(float)
        return np.clip(w, 0.0, 1.0).reshape(self.shape)

    def segment_cells(self, a, b) -> tuple[list[int], list[float], list[float]]:
        """Distinct cells at points at most half a cell apart along a -> b (the
        cell of a first), with the first and last position t in [0, 1] at
        which each is met."""
        a = a.tolist() if isinstance(a, np.ndarray) else list(a)
        b = b.tolist() if isinstance(b, np.ndarray) else list(b)
        n = max(1, math.ceil(math.dist(a, b) / self._half_min_size))
        d = [bi - ai for ai, bi in zip(a, b)]
        cells: list[int] = []
        t_lo: list[float] = []
        t_hi: list[float] = []
        for k in range(n + 1):
            t = k / n
            c = self.cell([ai + t * di for ai, di in zip(a, d)])
            if cells and c == cells[-1]:
                t_hi[-1] = t
            elif c in cells:  # a corner clipped between two samples
                t_hi[cells.index(c)] = t
            else:
                cells.append(c)
                t_lo.append(t)
                t_hi.append(t)
        return cells, t_lo, t_hi

    def edge_weight(self, a, b, it: int) -> float:
        """Max weight over the cells a -> b crosses, except the cell of a."""
        cells = self.segment_cells(a, b)[0]
        w = 0.0
        for c in cells[1:]:
            v = self.weight_of(c, it)
            if v > w:
                w = v
        return w

    def observe_collision(self, a, b, it: int, *, both_ends_valid: bool = False) -> None:
        """Raise the cells along a failed motion a -> b by the profile f of the
        module docstring (a cell takes the largest f over its stretch)."""
        for c, lo, hi in zip(*self.segment_cells(a, b)):
            if both_ends_valid:
                f = 1.0 if lo <= 0.5 <= hi else max(1.0 - abs(2.0 * lo - 1.0), 1.0 - abs(2.0 * hi - 1.0))
            else:
                f = hi
            if f <= 0.0:
                continue
            cur = self.weight_of(c, it)
            new = cur + f * self.rise * (1.0 - cur)
            self.excess[c] = new - self.static[c]
            self.stamp[c] = it


def _static_weights(dut: WeightMap, validity: StateValidityChecker, influence: float,
                    termination: TerminationCondition, progress: Progress) -> bool:
    """Fill ``dut.static``; False when the termination condition fired first (it is polled
    between chunks of cell-centre queries of about 10 ms each, whatever a query costs)."""
    oracle = validity if isinstance(validity, ClearanceOracle) else None
    values = np.empty(dut.size)

    def work(start: int, stop: int) -> None:
        centers = dut.centers(start, stop)
        if oracle is not None:
            values[start:stop] = oracle.clearance(centers)
        else:
            values[start:stop] = validity.is_valid(centers)

    if not in_chunks(work, dut.size, lambda: termination(progress)):
        return False
    # Imported here, not with the module: the planner registry imports every planner, and
    # scipy.ndimage costs ``ptm-drake plan`` a quarter of a second even when DW-RRT never runs.
    from scipy.ndimage import distance_transform_cdt

    valid = (values > 0.0).reshape(dut.shape)
    half_per_cell = 0.5 * float(dut.cell_size.max()) / influence
    if oracle is not None:
        outside = 0.5 - values.reshape(dut.shape) / (2.0 * influence)
    elif valid.all():
        outside = np.zeros(dut.shape)
    else:
        outside = 0.5 - (distance_transform_cdt(valid, metric="chessboard") - 0.5) * half_per_cell
    if valid.any():
        inside = 0.5 + (distance_transform_cdt(~valid, metric="chessboard") - 0.5) * half_per_cell
    else:
        inside = np.ones(dut.shape)
    dut.static[:] = np.clip(np.where(valid, outside, inside), 0.0, 1.0).ravel()
    return True


class DWRRT(Planner):
    """RRT over a dynamic weighted map (our reading: see the module docstring).

    Attributes:
        weight_map: the :class:`WeightMap` of the current (or last) solve;
            observers may read it during the search.
        last_weight_map: the final weights of the last solve as a numpy
            array of shape ``weight_map.shape`` (C order over the axes of
            the space; cell ``i`` spans ``lower + i * cell_size`` to
            ``lower + (i + 1) * cell_size``), or None before the first solve
            or when the time ran out while the map was being built.
    """

    name = "dw_rrt"

    weight_map: WeightMap | None = None
    last_weight_map: np.ndarray | None = None

    @classmethod
    def default_options(cls):
        return DWRRTOptions()

    def __init__(self, *, rng: np.random.Generator, options=None, recorder=None):
        """``recorder``, if given, sees every extension decision (module docstring)."""
        super().__init__(rng=rng, options=options)
        self.recorder = recorder
        o = self.options
        if not 0.0 <= o.decay <= 1.0 or not 0.0 <= o.collision_rise <= 1.0:
            raise ValueError("DWRRTOptions.decay and collision_rise must lie in [0, 1]")
        if o.max_sample_tries < 1 or o.max_prerejections < 0 or o.max_cells < 1:
            raise ValueError("DWRRTOptions: max_sample_tries >= 1, max_prerejections >= 0, max_cells >= 1")

    def _search(self, problem: Problem, termination: TerminationCondition, progress: Progress) -> SearchOutcome:
        o = self.options
        space = problem.space
        dim = space.dim
        tree = Tree(dim)
        tree.add(problem.start, -1, 0.0)
        extra = {"prerejected_edges": 0, "forced_checks": 0, "observed_collisions": 0, "sample_refusals": 0}
        self.last_weight_map = None
        t_map = time.perf_counter()
        resolution = resolve_length(o.resolution, PAPER_LENGTHS["resolution"], space)
        wmap = WeightMap(space.lower, space.upper, resolution, o.max_cells, o.decay, o.collision_rise)
        self.weight_map = wmap
        extra["map_cells"] = wmap.size
        extra["map_resolution"] = wmap.resolution
        influence = max(resolve_length(o.influence_distance, PAPER_LENGTHS["influence_distance"], space),
                        float(wmap.cell_size.max()))
        if not _static_weights(wmap, problem.validity, influence, termination, progress):
            extra["map_build_s"] = time.perf_counter() - t_map
            return SearchOutcome(Status.TIMEOUT, np.zeros((0, dim)), [tree], progress.elapsed, extra=extra)
        extra["map_build_s"] = time.perf_counter() - t_map

        step = resolve_range(o.step, space)
        goal = problem.goal
        motion = problem.motion
        sampler = UniformBatchSampler(self.rng, space.lower, space.upper)
        threshold = o.prereject_threshold
        in_a_row = 0
        recorder = self.recorder
        if recorder is not None:
            recorder.begin(problem)

        def done(status: Status, path: np.ndarray) -> SearchOutcome:
            it = progress.iterations
            w = wmap.weights(it)
            self.last_weight_map = w
            extra["weight_mean"] = float(w.mean())
            extra["weight_max"] = float(w.max())
            extra["static_weight_mean"] = float(wmap.static.mean())
            extra["raised_cells"] = int(np.count_nonzero(w.ravel() > wmap.static + 1e-3))
            return SearchOutcome(status, path, [tree], progress.elapsed, extra=extra)

        fast = compiled.usable(self, problem, termination) if recorder is None else None
        if fast is not None:
            return self._search_compiled(problem, termination, progress, tree, wmap, sampler, step, extra, done,
                                         *fast)
        while not termination(progress):
            if progress.iterations:
                self._notify(progress, [tree])
            progress.iterations += 1
            it = progress.iterations
            if o.goal_bias > 0.0 and sampler.coin() < o.goal_bias:
                x_rand = goal
            else:
                for _ in range(o.max_sample_tries):
                    x_rand = sampler.uniform()
                    if sampler.coin() < 1.0 - wmap.weight_of(wmap.cell(x_rand), it):
                        break
                    extra["sample_refusals"] += 1
            i_near = tree.nearest(x_rand)
            x_near = tree.nodes[i_near]
            x_new = steer(x_near, x_rand, step)
            w_max = wmap.edge_weight(x_near, x_new, it) if threshold < 1.0 or recorder is not None else 0.0
            if threshold < 1.0 and w_max > threshold:
                if in_a_row < o.max_prerejections:
                    in_a_row += 1
                    extra["prerejected_edges"] += 1
                    if recorder is not None:
                        recorder.attempt(it, w_max, False, False)
                    continue
                extra["forced_checks"] += 1
            in_a_row = 0
            valid = motion.check_motion(x_near, x_new)
            if recorder is not None:
                recorder.attempt(it, w_max, True, valid)
            if not valid:
                extra["observed_collisions"] += 1
                wmap.observe_collision(x_near, x_new, it)
                continue
            d_new = float(np.linalg.norm(x_new - x_near))
            i_new = tree.add(x_new, i_near, tree.costs[i_near] + d_new)
            d_goal = float(np.linalg.norm(goal - x_new))
            if d_goal <= problem.goal_tolerance:
                path = tree.path_to(i_new)
            elif d_goal <= step:
                if not motion.check_motion(x_new, goal):
                    extra["observed_collisions"] += 1
                    wmap.observe_collision(x_new, goal, it, both_ends_valid=True)
                    continue
                i_goal = tree.add(goal, i_new, tree.costs[i_new] + d_goal)
                path = tree.path_to(i_goal)
            else:
                continue
            progress.solved = True
            return done(Status.EXACT_SOLUTION, path)
        return done(Status.TIMEOUT, np.zeros((0, dim)))

    def _search_compiled(self, problem, termination, progress, tree, wmap, sampler, step, extra, done, loop,
                         cap) -> SearchOutcome:
        """The loop of :meth:`_search` in compiled code, without a recorder (same samples, map,
        nodes, path and counts)."""
        o, kernels = self.options, compiled._kernels
        view, cells, stream = kernels.TreeView(tree), kernels.WeightCells(wmap), kernels.SampleStream()
        stream.bind(sampler)
        names = ("prerejected_edges", "forced_checks", "observed_collisions", "sample_refusals")
        counters = np.zeros(len(names) + 1, dtype=np.int64)  # and the pre-rejections in a row
        chunks = compiled.Chunks(cap)
        code, i_end = 0, -1
        while code != compiled.SOLVED and not termination(progress):
            n = chunks.next(progress.iterations)
            code, ran, i_end = kernels.dw_rrt_iterations(
                loop, view, cells, stream, problem.goal, o.goal_bias, problem.goal_tolerance, step,
                o.prereject_threshold, o.max_prerejections, o.max_sample_tries, counters, progress.iterations, n)
            chunks.done(ran)
            stream.store()
            progress.iterations += ran
            problem.motion.motion_checks += loop.take_checks()
        for name, count in zip(names, counters.tolist()):
            extra[name] += count
        if code != compiled.SOLVED:
            return done(Status.TIMEOUT, np.zeros((0, problem.space.dim)))
        progress.solved = True
        return done(Status.EXACT_SOLUTION, tree.path_to(i_end))
