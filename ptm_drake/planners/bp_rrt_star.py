"""BP-RRT*: RRT* with sphere envelopes, a split adaptive sampling space and BP-sized stages.

J. Gao, F. Xu, Y. Guan et al., "Path planning algorithm of robot arm based
on improved RRT* and BP neural network algorithm", Journal of King Saud
University - Computer and Information Sciences 35(8), 101650 (2023). Cui et
al. 2024 (the PTM paper) compare IRPA against it in their Fig. 14.

Only the paper's outline survives in the project notes ("RRT* with
obstacles enveloped by spheres, an adaptive sampling probability from a
split sampling space and a distance weight function, stepwise sampling whose
per-stage sample count a BP network predicts"). This module is our reading of
each part:

* Obstacle envelopes (``envelopes``). When the problem's validity checker is
  an :class:`~ptm_drake.space.ObstacleValidityChecker` and its motion
  validator checks against the same obstacles (an
  :class:`~ptm_drake.space.ObstacleMotionValidator` on the same
  :class:`~ptm_drake.geometry.ObstacleSet`, or a
  :class:`~ptm_drake.space.DiscreteMotionValidator` over that checker), every
  obstacle is enveloped by spheres inflated by the safe distance: a sphere
  obstacle by itself, a box by the circumscribed spheres of a grid of nearly
  cubic cells (at most ``max_envelopes_per_box`` of them; an elongated wall
  would make one bounding sphere cover most of the map). The envelopes
  contain the extended areas O'_i, so a segment inside the bounds that misses
  every envelope is valid without the exact check; a segment that hits an
  envelope gets the exact motion check. Without obstacle information every
  segment goes to the problem's motion validator. Envelope-certified motions
  are not counted as collision checks; ``extra`` reports how many there were.
  The envelopes are built at once with numpy (milliseconds for thousands of
  obstacles) into an :class:`~ptm_drake.geometry.ObstacleSet` of spheres, so
  the pre-test runs on its compiled queries and bucket grid: a segment is
  tested against the envelopes near it only, never against all of them.
* Split sampling space. The bounds are cut into a grid of
  ``regions_per_axis`` cells per axis (fewer when the total would exceed
  ``max_regions``). A non-goal sample first picks a region, then a uniform
  point in it. The region probabilities are
  p_i = uniform_floor / k + (1 - uniform_floor) * w_i s_i / sum_j w_j s_j,
  with s_i = (v_i + 1) / (a_i + 2) the smoothed rate of valid expansions
  among the samples drawn from region i (a_i attempts, v_i valid, counts
  discounted by ``region_decay`` per stage, so the probabilities follow the
  growing tree), and w_i the distance weight at the cell centre. The uniform
  floor keeps every region reachable, so the planner stays probabilistically
  complete (bug traps are still escaped).
* Distance weight function: w(x) = weight_floor + (1 - weight_floor)
  exp(-d(x)^2 / (2 sigma^2)), d(x) the distance from x to the start-goal
  segment and sigma = weight_width times the diagonal of the bounds; it
  favours the corridor around the start-goal line.
* Stepwise sampling. Sampling runs in stages; the region probabilities are
  fixed within a stage and re-estimated at its end. The stage's sample count
  comes from a BP network (a one-hidden-layer tanh perceptron with a sigmoid
  output, in numpy, weights drawn from the planner's Generator): from the
  stage features (log tree size, best distance to the goal relative to the
  start's, the last stage's valid-expansion rate, the normalised entropy of
  the region probabilities, solved or not) it predicts the valid-expansion
  rate the coming stage will reach, and the stage gets
  stage_min + (stage_max - stage_min) * prediction samples: a stage expected
  to be productive keeps the current probabilities longer, an unproductive
  one is cut short so they re-adapt sooner. Training data: none is loaded;
  the network is fitted online, after every stage, by ``mlp_epochs``
  full-batch gradient steps on the (features, observed rate) pairs of the
  last ``mlp_memory`` stages of the current solve. Everything is
  deterministic for a seed.

The tree itself is :class:`~ptm_drake.planners.rrt_star.RRTStar`'s:
choose-parent, rewiring with cost propagation, and ``refine_iterations``
more iterations after the first solution (300 by default, against RRT*'s
1000, to keep the baseline's runs short).

An optional ``recorder`` (constructor keyword) sees the stages and the
expansion attempts: ``recorder.begin(problem)``, then at the start of every
stage ``recorder.stage(iteration, features, predicted_rate, size)`` (the
stage's first iteration, the BP network's input features, its predicted
valid-expansion rate and the resulting sample count), and per iteration
``recorder.attempt(iteration, valid)`` with the extension's collision-check
answer (a valid extension adds exactly one node). It draws no random
numbers, so the search is the same with or without it
(studies/data_prediction.py uses it).
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from ptm_drake.geometry import ObstacleSet
from ptm_drake.planners import compiled
from ptm_drake.planners.base import SearchOutcome, Tree, UniformBatchSampler, check_options, resolve_range, steer
from ptm_drake.planners.rrt_star import REWIRE_EPS, RRTStar, rewiring_radius_constants, rewiring_radius_rule
from ptm_drake.problem import Problem, Progress, Status, TerminationCondition
from ptm_drake.space import (
    DiscreteMotionValidator,
    MotionValidator,
    ObstacleMotionValidator,
    ObstacleValidityChecker,
)

__all__ = ["BPRRTStar", "BPRRTStarOptions", "SphereEnvelopes", "EnvelopedMotion", "SplitSampler",
           "StageSizeNetwork"]


@dataclass(frozen=True)
class BPRRTStarOptions:
    step: float | None = None
    """Extension length. None: 0.2 x the space's maximum extent, the range every planner
    gets by default (OMPL's self-configured range; docs/benchmarking.md)."""
    goal_bias: float = 0.1
    """Probability of sampling the goal."""
    gamma: float | None = None
    """Rewiring radius constant, as RRT*'s (None: OMPL's choice)."""
    max_radius: float | None = None
    """Upper bound of the neighbourhood radius."""
    refine_iterations: int | None = 300
    """Iterations spent improving the path after the first solution."""
    envelopes: bool = True
    """Sphere-envelope pre-test of motions (when the obstacles are known)."""
    max_envelopes_per_box: int = 32
    """At most this many envelope spheres per box obstacle."""
    regions_per_axis: int = 4
    """Grid cells per axis of the split sampling space."""
    max_regions: int = 256
    """Upper bound of the number of regions (fewer cells per axis in high dimension)."""
    region_decay: float = 0.7
    """Per-stage discount of the regions' attempt and success counts."""
    uniform_floor: float = 0.25
    """Share of the region probability mass spread uniformly over all regions."""
    weight_width: float = 0.2
    """sigma of the distance weight, as a fraction of the bounds' diagonal."""
    weight_floor: float = 0.2
    """Smallest distance weight, far from the start-goal line."""
    stage_min: int = 16
    """Fewest samples in a stage."""
    stage_max: int = 128
    """Most samples in a stage."""
    mlp_hidden: int = 8
    """Hidden units of the BP network."""
    mlp_learning_rate: float = 0.5
    """Gradient step of the BP network's online fit."""
    mlp_epochs: int = 20
    """Full-batch gradient steps after each stage."""
    mlp_memory: int = 32
    """Training pairs kept: the last this many stages."""

    def __post_init__(self):
        check_options(self, step="length", goal_bias="fraction", gamma="length", max_radius="length",
                      refine_iterations="count0", envelopes="flag", max_envelopes_per_box="count",
                      regions_per_axis="count", max_regions="count", region_decay="fraction",
                      uniform_floor="fraction", weight_width="length", weight_floor="fraction", stage_min="count",
                      stage_max="count", mlp_hidden="count", mlp_learning_rate="length", mlp_epochs="count",
                      mlp_memory="count")
        if not 1 <= self.stage_min <= self.stage_max:
            raise ValueError("need 1 <= stage_min <= stage_max")
        if self.regions_per_axis < 1 or self.max_regions < 1 or self.max_envelopes_per_box < 1:
            raise ValueError("regions_per_axis, max_regions and max_envelopes_per_box must be >= 1")
        if not 0.0 <= self.uniform_floor <= 1.0 or not 0.0 <= self.weight_floor <= 1.0:
            raise ValueError("uniform_floor and weight_floor must be in [0, 1]")
        if not 0.0 <= self.region_decay <= 1.0:
            raise ValueError("region_decay must be in [0, 1]")


class SphereEnvelopes:
    """Spheres that contain every obstacle inflated by the safe distance.

    :meth:`certify` is True only for segments that are certainly valid
    (inside the bounds and farther than d_safe from every obstacle); False
    means "unknown", not "invalid".

    The envelopes are an :class:`~ptm_drake.geometry.ObstacleSet` of spheres
    (made from arrays, without per-sphere objects), so a segment is tested with
    the set's compiled queries and, for a large set, its bucket grid: the work
    per segment follows the envelopes near it, not all of them, and building
    them is vectorised (milliseconds for thousands of obstacles).
    """

    def __init__(self, obstacles: ObstacleSet, lower, upper, max_per_box: int = 32):
        self.lower = np.asarray(lower, float)
        self.upper = np.asarray(upper, float)
        dim = obstacles.dim
        box_centers, box_radii = self._cover_boxes(obstacles.lowers, obstacles.uppers, max_per_box)
        self.centers = np.concatenate([obstacles.centers, box_centers]).reshape(-1, dim)
        # The slack sends segments that graze an envelope to the exact test; it grows with
        # the coordinates, whose rounding it must exceed (relative to them, so that a map in
        # millimetres or in kilometres sends the same segments to the exact test).
        scale = float(np.abs(np.concatenate([self.lower, self.upper])).max(initial=0.0)) or 1.0
        self.radii = np.concatenate([obstacles.radii, box_radii]) + obstacles.safe_distance + 1e-9 * scale
        self._set = ObstacleSet.from_arrays(dim, self.centers, self.radii)
        self.compiled = self._set._kernels
        """The set's compiled kernels (None without them), for the compiled BP-RRT* loop."""
        self._py_lower = self.lower.tolist()
        self._py_upper = self.upper.tolist()

    @property
    def count(self) -> int:
        return int(self.radii.size)

    @staticmethod
    def _cover_boxes(lowers, uppers, max_cells: int):
        """Circumscribed spheres of a grid of nearly cubic cells per box, all boxes at once:
        (centres (E, d), radii (E,)). A box's cells have the side of its shortest positive
        extent, grown by 1.25 until there are at most ``max_cells`` of them."""
        lowers = np.asarray(lowers, float)
        uppers = np.asarray(uppers, float)
        n, dim = lowers.shape
        if n == 0:
            return np.zeros((0, dim)), np.zeros(0)
        extent = np.maximum(uppers - lowers, 0.0)
        positive = np.where(extent > 0.0, extent, np.inf)
        side = positive.min(axis=1)
        side = np.where(np.isfinite(side), side, 1.0)
        while True:
            with np.errstate(over="ignore"):
                cells = np.maximum(1, np.ceil(extent / side[:, None] - 1e-9))
            too_many = cells.prod(axis=1) > max_cells
            if not too_many.any():
                break
            side[too_many] *= 1.25
        cells = cells.astype(np.int64)
        size = extent / cells
        radius = 0.5 * np.linalg.norm(size, axis=1)
        centers, radii = [], []
        # Boxes with the same cell counts share one set of unit offsets.
        shapes, group = np.unique(cells, axis=0, return_inverse=True)
        group = np.asarray(group).reshape(-1)
        for g, shape in enumerate(shapes):
            rows = np.nonzero(group == g)[0]
            unit = np.stack(np.meshgrid(*[np.arange(k) + 0.5 for k in shape], indexing="ij"), axis=-1).reshape(-1, dim)
            c = lowers[rows, None, :] + size[rows, None, :] * unit[None]  # (boxes, cells, d)
            centers.append(c.reshape(-1, dim))
            radii.append(np.repeat(radius[rows], len(unit)))
        return np.concatenate(centers), np.concatenate(radii)

    def certify_one(self, a, b) -> bool:
        """:meth:`certify` for one segment."""
        for x, y, lo, hi in zip(a.tolist(), b.tolist(), self._py_lower, self._py_upper):
            if not (lo <= x <= hi and lo <= y <= hi):
                return False
        return bool(self._set.segments_free(a, b)[0])

    def certify(self, a, b) -> np.ndarray:
        """Bool (N,): True where segment a -> b certainly misses every envelope."""
        a = np.atleast_2d(np.asarray(a, float))
        b = np.atleast_2d(np.asarray(b, float))
        ok = ((np.minimum(a, b) >= self.lower) & (np.maximum(a, b) <= self.upper)).all(axis=1)
        if self.count == 0 or a.shape[0] == 0:
            return ok
        rows = ok.nonzero()[0]
        if rows.size:
            ok[rows] = self._set.segments_free(a[rows], b[rows])
        return ok


class EnvelopedMotion:
    """Envelope pre-test in front of the problem's motion validator.

    Only segments the envelopes cannot certify reach ``exact`` (and its
    check counter).
    """

    def __init__(self, exact: MotionValidator, envelopes: SphereEnvelopes | None):
        self.exact = exact
        self.envelopes = envelopes
        self.certified = 0
        self.tested = 0

    def check_motions(self, a, b) -> np.ndarray:
        if self.envelopes is None:
            return self.exact.check_motions(a, b)
        a = np.atleast_2d(np.asarray(a, float))
        b = np.atleast_2d(np.asarray(b, float))
        self.tested += a.shape[0]
        ok = self.envelopes.certify(a, b)
        self.certified += int(ok.sum())
        rest = (~ok).nonzero()[0]
        if rest.size:
            ok[rest] = self.exact.check_motions(a[rest], b[rest])
        return ok

    def check_motion(self, a, b) -> bool:
        if self.envelopes is None:
            return self.exact.check_motion(a, b)
        self.tested += 1
        if self.envelopes.certify_one(np.asarray(a, float), np.asarray(b, float)):
            self.certified += 1
            return True
        return self.exact.check_motion(a, b)

    @classmethod
    def for_problem(cls, problem: Problem, max_per_box: int = 32, enabled: bool = True) -> "EnvelopedMotion":
        """Envelopes when the obstacles behind both validators are known to agree."""
        validity, motion = problem.validity, problem.motion
        envelopes = None
        if enabled and isinstance(validity, ObstacleValidityChecker):
            same = (isinstance(motion, ObstacleMotionValidator) and motion.obstacles is validity.obstacles) or (
                isinstance(motion, DiscreteMotionValidator) and motion.validity is validity)
            if same:
                envelopes = SphereEnvelopes(validity.obstacles, validity.space.lower, validity.space.upper,
                                            max_per_box)
        return cls(motion, envelopes)


def _segment_distance(points, a, b) -> np.ndarray:
    u = b - a
    uu = float(u @ u)
    if uu == 0.0:
        return np.linalg.norm(points - a, axis=1)
    t = np.clip((points - a) @ u / uu, 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * u), axis=1)


class SplitSampler:
    """The split sampling space: a grid of regions with adaptive probabilities.

    ``sample(unit_point, coin)`` maps a coin to a region by the current
    probabilities and a unit-cube point into that region. ``record`` counts an
    expansion attempt from a region; ``update`` (once per stage) discounts the
    counts and recomputes the probabilities.
    """

    def __init__(self, lower, upper, start, goal, *, regions_per_axis: int = 4, max_regions: int = 256,
                 decay: float = 0.7, uniform_floor: float = 0.25, weight_width: float = 0.2,
                 weight_floor: float = 0.2):
        self.lower = np.asarray(lower, float)
        self.upper = np.asarray(upper, float)
        dim = self.lower.size
        per_axis = max(1, min(regions_per_axis, int(math.floor(max_regions ** (1.0 / dim) + 1e-9))))
        self.per_axis = per_axis
        self.cell = (self.upper - self.lower) / per_axis
        idx = np.stack(np.meshgrid(*[np.arange(per_axis)] * dim, indexing="ij"), axis=-1).reshape(-1, dim)
        self.cell_lower = self.lower + idx * self.cell
        centers = self.cell_lower + 0.5 * self.cell
        sigma = max(weight_width * float(np.linalg.norm(self.upper - self.lower)), 1e-12)
        d = _segment_distance(centers, np.asarray(start, float), np.asarray(goal, float))
        self.weights = weight_floor + (1.0 - weight_floor) * np.exp(-0.5 * (d / sigma) ** 2)
        self.decay = decay
        self.uniform_floor = uniform_floor
        k = len(centers)
        self.attempts = np.zeros(k)
        self.valid = np.zeros(k)
        self._stage_attempts = np.zeros(k)
        self._stage_valid = np.zeros(k)
        self.probabilities = np.empty(k)
        self._recompute()

    @property
    def count(self) -> int:
        return int(self.weights.size)

    def _recompute(self) -> None:
        s = (self.valid + 1.0) / (self.attempts + 2.0)
        ws = self.weights * s
        self.probabilities = self.uniform_floor / self.count + (1.0 - self.uniform_floor) * ws / ws.sum()
        self._cumulative = np.cumsum(self.probabilities)
        self._cumulative[-1] = 1.0

    def sample(self, unit_point: np.ndarray, coin: float) -> tuple[np.ndarray, int]:
        i = min(int(np.searchsorted(self._cumulative, coin, side="right")), self.count - 1)
        return self.cell_lower[i] + unit_point * self.cell, i

    def record(self, region: int, valid: bool) -> None:
        self._stage_attempts[region] += 1.0
        if valid:
            self._stage_valid[region] += 1.0

    def update(self) -> None:
        self.attempts = self.decay * self.attempts + self._stage_attempts
        self.valid = self.decay * self.valid + self._stage_valid
        self._stage_attempts[:] = 0.0
        self._stage_valid[:] = 0.0
        self._recompute()

    def entropy(self) -> float:
        """Entropy of the region probabilities over its maximum, in [0, 1]."""
        if self.count == 1:
            return 1.0
        p = self.probabilities
        return float(-(p * np.log(p)).sum() / math.log(self.count))


class StageSizeNetwork:
    """The BP network: features -> predicted valid-expansion rate in (0, 1).

    One tanh hidden layer, a sigmoid output, squared-error loss, plain
    full-batch gradient descent (back-propagation). Weights come from ``rng``.
    """

    def __init__(self, rng: np.random.Generator, n_inputs: int, hidden: int = 8, learning_rate: float = 0.5,
                 epochs: int = 20, memory: int = 32):
        self.w1 = rng.normal(0.0, 1.0 / math.sqrt(n_inputs), (n_inputs, hidden))
        self.b1 = np.zeros(hidden)
        self.w2 = rng.normal(0.0, 1.0 / math.sqrt(hidden), hidden)
        self.b2 = 0.0
        self.learning_rate = learning_rate
        self.epochs = epochs
        self.memory = memory
        self._x: list[np.ndarray] = []
        self._y: list[float] = []

    def predict(self, x) -> float:
        h = np.tanh(np.asarray(x, float) @ self.w1 + self.b1)
        return float(1.0 / (1.0 + math.exp(-float(h @ self.w2 + self.b2))))

    def observe(self, x, y: float) -> None:
        """Add a (features, target) pair and refit on the remembered pairs."""
        self._x.append(np.asarray(x, float))
        self._y.append(float(y))
        if len(self._x) > self.memory:
            del self._x[0], self._y[0]
        X = np.stack(self._x)
        Y = np.asarray(self._y)
        n = len(Y)
        for _ in range(self.epochs):
            h = np.tanh(X @ self.w1 + self.b1)
            out = 1.0 / (1.0 + np.exp(-(h @ self.w2 + self.b2)))
            g_out = (out - Y) * out * (1.0 - out) / n  # d(0.5 mse)/d(logit)
            g_h = np.outer(g_out, self.w2) * (1.0 - h * h)
            self.w2 -= self.learning_rate * (h.T @ g_out)
            self.b2 -= self.learning_rate * float(g_out.sum())
            self.w1 -= self.learning_rate * (X.T @ g_h)
            self.b1 -= self.learning_rate * g_h.sum(axis=0)


class BPRRTStar(RRTStar):
    name = "bp_rrt_star"

    MAX_REPORTED_STAGES = 20
    """``extra["stage_sizes"]`` lists at most this many (the first) stages."""

    @classmethod
    def default_options(cls):
        return BPRRTStarOptions()

    def __init__(self, *, rng: np.random.Generator, options=None, recorder=None):
        """``recorder``, if given, sees every stage and attempt (module docstring)."""
        super().__init__(rng=rng, options=options)
        self.recorder = recorder

    def _stage_features(self, tree: Tree, best_goal: float, start_goal: float, rate: float,
                        regions: SplitSampler, solved: bool) -> np.ndarray:
        return np.array([
            math.log1p(tree.size) / math.log1p(1e4),
            min(best_goal / max(start_goal, 1e-12), 1.0),
            rate,
            regions.entropy(),
            1.0 if solved else 0.0,
        ])

    def _search(self, problem: Problem, termination: TerminationCondition, progress: Progress) -> SearchOutcome:
        o = self.options
        dim = problem.space.dim
        goal = problem.goal
        step = resolve_range(o.step, problem.space)
        self._radius_rule = rewiring_radius_rule(o.gamma, o.max_radius, step, problem.space)
        self._rewire_eps = REWIRE_EPS * problem.space.length_unit
        motion = EnvelopedMotion.for_problem(problem, o.max_envelopes_per_box, o.envelopes)
        regions = SplitSampler(problem.space.lower, problem.space.upper, problem.start, goal,
                               regions_per_axis=o.regions_per_axis, max_regions=o.max_regions,
                               decay=o.region_decay, uniform_floor=o.uniform_floor,
                               weight_width=o.weight_width, weight_floor=o.weight_floor)
        network = StageSizeNetwork(self.rng, 5, o.mlp_hidden, o.mlp_learning_rate, o.mlp_epochs, o.mlp_memory)
        unit = UniformBatchSampler(self.rng, np.zeros(dim), np.ones(dim))

        tree = Tree(dim)
        tree.add(problem.start, -1, 0.0)
        children: dict[int, list[int]] = defaultdict(list)
        start_goal = float(np.linalg.norm(goal - problem.start))
        best_goal = start_goal
        goal_nodes: list[int] = []
        solved_at = None
        first_solution_s = 0.0
        stages = _Stages(self, network, regions, start_goal)
        recorder = self.recorder
        if recorder is not None:
            recorder.begin(problem)
        fast = compiled.usable(self, problem, termination) if recorder is None else None
        if fast is not None and (motion.envelopes is None or motion.envelopes.compiled is not None):
            return self._search_compiled(problem, termination, progress, tree, motion, regions, unit, stages,
                                         step, *fast)

        while not termination(progress):
            if solved_at is not None and o.refine_iterations is not None \
                    and progress.iterations - solved_at >= o.refine_iterations:
                break
            if progress.iterations:
                self._notify(progress, [tree])
            stages.begin_if_due(tree, best_goal, solved_at is not None, progress.iterations, recorder)
            stages.left -= 1
            progress.iterations += 1

            region = -1
            if o.goal_bias > 0 and unit.coin() < o.goal_bias:
                x_rand = goal
            else:
                x_rand, region = regions.sample(unit.uniform(), unit.coin())
            i_near = tree.nearest(x_rand)
            x_near = tree.nodes[i_near]
            x_new = steer(x_near, x_rand, step)
            valid = motion.check_motion(x_near, x_new)
            if recorder is not None:
                recorder.attempt(progress.iterations, valid)
            if region >= 0:
                regions.record(region, valid)
            if not valid:
                continue
            stages.valid += 1
            cost, i_new = self._insert(tree, children, motion, i_near, x_new)
            d_goal = float(np.linalg.norm(goal - x_new))
            best_goal = min(best_goal, d_goal)
            if d_goal <= step and motion.check_motion(x_new, goal):
                goal_nodes.append(i_new)
                if solved_at is None:
                    solved_at = progress.iterations
                    first_solution_s = progress.elapsed
                    progress.solved = True
            if goal_nodes:
                progress.best_length = self._best_goal_cost(tree, goal_nodes, goal)
        return self._bp_outcome(problem, tree, goal_nodes, first_solution_s, progress, stages, regions, motion)

    def _bp_outcome(self, problem, tree, goal_nodes, first_solution_s, progress, stages, regions,
                    motion) -> SearchOutcome:
        extra = {
            "stages": len(stages.sizes),
            "stage_sizes": stages.sizes[: self.MAX_REPORTED_STAGES],
            "regions": regions.count,
            "envelopes": motion.envelopes.count if motion.envelopes is not None else 0,
            "envelope_tested": motion.tested,
            "envelope_certified": motion.certified,
        }
        if not goal_nodes:
            return SearchOutcome(Status.TIMEOUT, np.zeros((0, problem.space.dim)), [tree], progress.elapsed,
                                 extra=extra, certified_motions=motion.certified)
        path = self._goal_path(tree, goal_nodes, problem.goal)
        extra["first_solution_s"] = first_solution_s
        return SearchOutcome(Status.EXACT_SOLUTION, path, [tree], progress.elapsed, extra=extra,
                             certified_motions=motion.certified)

    def _search_compiled(self, problem, termination, progress, tree, motion, regions, unit, stages, step, loop,
                         cap) -> SearchOutcome:
        """The loop of :meth:`_search` in compiled code, a stage at most per call, without a
        recorder (same samples, stages, nodes, path and counts)."""
        o, kernels = self.options, compiled._kernels
        if motion.envelopes is not None:
            loop.set_envelopes(motion.envelopes.compiled, motion.envelopes.lower, motion.envelopes.upper)
        gamma, radius_cap = rewiring_radius_constants(o.gamma, o.max_radius, step, problem.space)
        view, stream, children = kernels.TreeView(tree), kernels.SampleStream(), kernels.ChildLists()
        stream.bind(unit)
        state = np.array([stages.start_goal, 0.0])  # the best goal distance, the stage's valid expansions
        goal_nodes: list[int] = []
        solved_at, first_solution_s = None, 0.0
        chunks = compiled.Chunks(cap)
        while not termination(progress):
            n = chunks.next(progress.iterations)
            if solved_at is not None and o.refine_iterations is not None:
                n = min(n, solved_at + o.refine_iterations - progress.iterations)
                if n <= 0:
                    break
            stages.begin_if_due(tree, float(state[0]), solved_at is not None, progress.iterations, None)
            state[1] = stages.valid
            n = min(n, stages.left)
            code, done, i_goal = kernels.bp_rrt_star_iterations(
                loop, view, children, stream, problem.goal, o.goal_bias, step, gamma, radius_cap,
                1.0 / problem.space.dim, regions._cumulative, regions.cell_lower, regions.cell,
                regions._stage_attempts, regions._stage_valid, state, self._rewire_eps, n)
            chunks.done(done)
            stream.store()
            stages.left -= done
            stages.valid = int(state[1])
            progress.iterations += done
            problem.motion.motion_checks += loop.take_checks()
            tested, certified = loop.take_envelope_counts()
            motion.tested += tested
            motion.certified += certified
            if code == compiled.SOLVED:
                goal_nodes.append(i_goal)
                if solved_at is None:
                    solved_at, first_solution_s = progress.iterations, progress.elapsed
                    progress.solved = True
            if goal_nodes:
                progress.best_length = self._best_goal_cost(tree, goal_nodes, problem.goal)
        return self._bp_outcome(problem, tree, goal_nodes, first_solution_s, progress, stages, regions, motion)


class _Stages:
    """The stepwise sampling's stages: the BP network sizes each from the stage features,
    learns from the rate the last one reached, and the regions re-adapt between them."""

    def __init__(self, planner: BPRRTStar, network: StageSizeNetwork, regions: SplitSampler, start_goal: float):
        self.planner, self.network, self.regions, self.start_goal = planner, network, regions, start_goal
        self.sizes: list[int] = []
        self.left = 0
        self.size = 0
        self.valid = 0
        self.features = None
        self.rate = 0.5  # no stage yet: an uninformative valid-expansion rate

    def begin_if_due(self, tree: Tree, best_goal: float, solved: bool, iteration: int, recorder) -> None:
        """Start the next stage when the current one is used up."""
        if self.left:
            return
        o = self.planner.options
        if self.features is not None:
            self.rate = self.valid / self.size
            self.network.observe(self.features, self.rate)
            self.regions.update()
        self.features = self.planner._stage_features(tree, best_goal, self.start_goal, self.rate, self.regions,
                                                     solved)
        y = self.network.predict(self.features)
        self.size = int(round(o.stage_min + (o.stage_max - o.stage_min) * y))
        self.sizes.append(self.size)
        self.left = self.size
        self.valid = 0
        if recorder is not None:
            recorder.stage(iteration + 1, self.features, y, self.size)
