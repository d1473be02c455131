"""What every planner shares: the tree, the planner interface, result assembly."""

from __future__ import annotations

import functools
import math
import time
import typing
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from ptm_drake.geometry import _geometry_kernels as _kernels
from ptm_drake.problem import PlanResult, Problem, Progress, Status, TerminationCondition, path_length
from ptm_drake.space import CheckerError
from ptm_drake.validation import segments_valid

if _kernels is not None and not hasattr(_kernels, "nearest_node"):
    _kernels = None  # a build from before the compiled nearest node: numpy answers

__all__ = ["Tree", "Planner", "SearchOutcome", "steer", "UniformBatchSampler", "InvalidSolutionError",
           "RANGE_FRACTION", "resolve_range", "resolve_length", "check_length", "check_options", "coerce_option"]

RANGE_FRACTION = 0.2
"""The default range (step) of every planner: this fraction of the space's maximum extent,
the rule OMPL's planners use to configure themselves (``SelfConfig::configurePlannerRange``)."""


def resolve_range(value: float | None, space) -> float:
    """A planner's step or range: ``value`` when set, else ``RANGE_FRACTION`` x the space's
    maximum extent (the length of its diagonal)."""
    if value is not None:
        return float(value)
    extent = float(space.extent)
    if not (extent > 0 and math.isfinite(extent)):
        raise ValueError(f"the space's extent must be finite and > 0 to configure a range, got {extent}")
    return RANGE_FRACTION * extent


def resolve_length(value: float | None, paper_value: float, space) -> float:
    """A length option that follows the scene: ``value`` when set, else ``paper_value`` x the
    space's length unit (its maximum extent / the paper map's, ``ptm_drake.space.length_unit``):
    ``paper_value`` itself on the paper map (the unit is exactly 1 there), 1000 x it for that
    map written in millimetres."""
    if value is not None:
        return float(value)
    return paper_value * space.length_unit


def coerce_option(options_cls, key: str, raw, what: str):
    """``raw`` (a command-line string or a YAML value) as the type of field ``key`` of an
    options dataclass: bool, int, float, str, or one of them or None (``none``/``null``)."""
    hint = typing.get_type_hints(options_cls)[key]
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    optional = len(args) < len(typing.get_args(hint))
    kind = args[0] if args else hint
    if raw is None or (isinstance(raw, str) and raw.strip().lower() in ("none", "null")):
        if optional:
            return None
        raise ValueError(f"{what}: expected {kind.__name__}, got {raw!r}")
    if kind is bool:
        if isinstance(raw, bool):
            return raw
        text = str(raw).strip().lower()
        if text in ("1", "true", "yes", "on"):
            return True
        if text in ("0", "false", "no", "off"):
            return False
        raise ValueError(f"{what}: expected true/false, got {raw!r}")
    if isinstance(raw, bool):
        raise ValueError(f"{what}: expected {kind.__name__}, got {raw!r}")
    if kind is int:
        if isinstance(raw, int):
            return raw
        try:
            return int(str(raw).strip())
        except ValueError:
            raise ValueError(f"{what}: expected int, got {raw!r}") from None
    if kind is float:
        if isinstance(raw, (int, float)):
            return float(raw)
        try:
            return float(str(raw).strip())
        except ValueError:
            raise ValueError(f"{what}: expected float, got {raw!r}") from None
    if kind is str:
        return str(raw)
    raise ValueError(f"{what}: options of type {hint} cannot be set here")


_RULES = {
    "length": ("a finite number > 0", lambda v: _is_real(v) and math.isfinite(v) and v > 0),
    "nonnegative": ("a finite number >= 0", lambda v: _is_real(v) and math.isfinite(v) and v >= 0),
    "finite": ("a finite number", lambda v: _is_real(v) and math.isfinite(v)),
    "fraction": ("a number in [0, 1]", lambda v: _is_real(v) and 0.0 <= v <= 1.0),
    "count": ("an integer >= 1", lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 1),
    "count0": ("an integer >= 0", lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0),
    "flag": ("true or false", lambda v: isinstance(v, bool)),
}


def _is_real(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


@functools.cache
def _type_hints(cls) -> dict:
    """typing.get_type_hints of an options class, once per class: it evaluates every string
    annotation (``from __future__ import annotations``), ~0.3 ms, and IRPA resolves its
    options (a new instance, checked) in every solve."""
    return typing.get_type_hints(cls)


def check_options(options, **rules: str) -> None:
    """Range checks of an options dataclass, for its ``__post_init__``: ``field=rule`` with a
    rule of ``_RULES`` (length, nonnegative, finite, fraction, count, count0, flag). A field
    annotated ``... | None`` may also be None. Raises ValueError naming the class and field."""
    hints = _type_hints(type(options))
    for name, rule in rules.items():
        value = getattr(options, name)
        optional = type(None) in typing.get_args(hints[name])
        if value is None and optional:
            continue
        what, ok = _RULES[rule]
        if not ok(value):
            text = repr(value)
            text = text if len(text) <= 40 else text[:37] + "..."
            raise ValueError(f"{type(options).__name__}.{name} must be {what}{' or None' if optional else ''}, "
                             f"got {text}")


def check_length(owner: str, name: str, value, *, allow_none: bool = True) -> None:
    """Range check of a length option: a finite number > 0 (or None when allowed)."""
    if value is None and allow_none:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
        raise ValueError(f"{owner}.{name} must be a finite number > 0{' or None' if allow_none else ''}, "
                         f"got {value!r}")


class InvalidSolutionError(RuntimeError):
    """A planner produced a solution that is not a valid path: a bug, never a status."""


class Tree:
    """Nodes in a growable array with parent links and cost-to-come.

    Nearest-neighbour queries are a vectorised linear scan: for the few
    thousand nodes these planners grow that beats a k-d tree rebuilt per insert.
    """

    def __init__(self, dim: int, capacity: int = 1024):
        self.dim = dim
        self._nodes = np.empty((capacity, dim))
        self._parents = np.empty(capacity, dtype=np.int64)
        self._costs = np.empty(capacity)
        self.size = 0

    def grow(self) -> None:
        """Double the capacity (the compiled loops call it when the arrays are full)."""
        grow = self._nodes.shape[0]
        self._nodes = np.concatenate([self._nodes, np.empty((grow, self.dim))])
        self._parents = np.concatenate([self._parents, np.empty(grow, dtype=np.int64)])
        self._costs = np.concatenate([self._costs, np.empty(grow)])

    def add(self, point, parent: int, cost: float) -> int:
        if self.size == self._nodes.shape[0]:
            self.grow()
        i = self.size
        self._nodes[i] = point
        self._parents[i] = parent
        self._costs[i] = cost
        self.size += 1
        return i

    @property
    def nodes(self) -> np.ndarray:
        return self._nodes[: self.size]

    @property
    def parents(self) -> np.ndarray:
        return self._parents[: self.size]

    @property
    def costs(self) -> np.ndarray:
        return self._costs[: self.size]

    def sq_distances(self, x) -> np.ndarray:
        d = self._nodes[: self.size] - x
        return np.einsum("nd,nd->n", d, d)

    def nearest(self, x) -> int:
        """The first node of least squared distance to x."""
        if _kernels is not None and self.dim <= _kernels.MAX_DIM and self.size:
            try:  # the same sums as sq_distances, without the (N, d) temporaries
                return _kernels.nearest_node(self._nodes, self.size, x)
            except (TypeError, ValueError):  # not a float64 vector of the tree's dimension
                pass
        return int(np.argmin(self.sq_distances(x)))

    def min_sq_distance(self, x) -> float:
        """min of :meth:`sq_distances` (inf for an empty tree)."""
        if _kernels is not None and self.dim <= _kernels.MAX_DIM:
            try:
                return _kernels.min_sq_distance(self._nodes, self.size, x)
            except (TypeError, ValueError):
                pass
        d2 = self.sq_distances(x)
        return float(d2.min()) if d2.size else math.inf

    def near(self, x, radius: float) -> np.ndarray:
        return np.nonzero(self.sq_distances(x) <= radius * radius)[0]

    def path_to(self, i: int) -> np.ndarray:
        idx = []
        while i >= 0:
            idx.append(i)
            i = int(self._parents[i])
        return self._nodes[idx[::-1]].copy()


def steer(x_near: np.ndarray, x_rand: np.ndarray, step: float) -> np.ndarray:
    """Point at most ``step`` from x_near towards x_rand."""
    d = x_rand - x_near
    n = float(np.sqrt(d @ d))
    if n <= step:
        return x_rand.copy()
    return x_near + d * (step / n)


class UniformBatchSampler:
    """Uniform samples and coin flips drawn from the Generator in batches.

    Batching keeps per-iteration overhead low; the stream depends only on the
    Generator's seed, so runs are reproducible.
    """

    def __init__(self, rng: np.random.Generator, lower, upper, batch: int = 256):
        self.rng = rng
        self.lower = np.asarray(lower, float)
        self.span = np.asarray(upper, float) - self.lower
        self.batch = batch
        self._u = np.empty((0, self.lower.size))
        self._coins = np.empty(0)
        self._i = 0
        self._j = 0

    def refill_uniform(self) -> None:
        """The next batch of uniform states (when the current one is used up)."""
        self._u = self.lower + self.span * self.rng.random((self.batch, self.lower.size))
        self._i = 0

    def refill_coins(self) -> None:
        """The next batch of coin flips (when the current one is used up)."""
        self._coins = self.rng.random(self.batch)
        self._j = 0

    def uniform(self) -> np.ndarray:
        if self._i >= len(self._u):
            self.refill_uniform()
        x = self._u[self._i]
        self._i += 1
        return x

    def coin(self) -> float:
        if self._j >= len(self._coins):
            self.refill_coins()
        c = self._coins[self._j]
        self._j += 1
        return float(c)


@dataclass
class SearchOutcome:
    """What a planner's search returns to :meth:`Planner.solve`."""

    status: Status
    path: np.ndarray
    trees: list[Tree]
    search_time_s: float
    raw_path: np.ndarray | None = None
    extra: dict = field(default_factory=dict)
    certified_motions: int = 0
    """Motions accepted without a motion check, certified by clearances or envelopes
    (counted in the result's ``clearance_queries``)."""


class Planner(ABC):
    """``solve(problem, termination) -> PlanResult``; randomness from ``rng`` only."""

    name = "planner"

    def __init__(self, *, rng: np.random.Generator, options=None):
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator")
        self.rng = rng
        self.options = options if options is not None else self.default_options()

    @classmethod
    @abstractmethod
    def default_options(cls):
        """The planner's frozen options dataclass with its defaults."""

    def solve(self, problem: Problem, termination: TerminationCondition, *, observer=None) -> PlanResult:
        """Plan; ``observer(progress, trees)``, if given, is called after every iteration."""
        self._observer = observer
        t0 = time.perf_counter()
        checks0 = problem.checks
        clearance0 = problem.clearance_queries
        progress = Progress(start_time=t0)
        dim = problem.space.dim
        empty = np.zeros((0, dim))
        status = None
        if not problem.validity.is_valid(problem.start)[0]:
            status = Status.INVALID_START
        elif not problem.validity.is_valid(problem.goal)[0]:
            status = Status.INVALID_GOAL
        if status is not None:
            return PlanResult(self.name, status, empty, time.perf_counter() - t0, 0, 0,
                              problem.checks - checks0, scenario=problem.name)
        try:
            out = self._search(problem, termination, progress)
        except CheckerError as exc:  # a checker failed: reported; a planner bug propagates
            return PlanResult(self.name, Status.ERROR, empty, time.perf_counter() - t0, 0, progress.iterations,
                              problem.checks - checks0, scenario=problem.name,
                              extra={"error": f"{type(exc).__name__}: {exc}"})
        if progress.iterations:
            self._notify(progress, out.trees)
        if out.status == Status.EXACT_SOLUTION:
            self._check_solution(problem, out.path)
            progress.best_length = min(progress.best_length, path_length(out.path))
        elapsed = time.perf_counter() - t0
        nodes = sum(t.size for t in out.trees)
        tree_nodes = np.concatenate([t.nodes for t in out.trees]) if out.trees else empty
        offsets = np.cumsum([0] + [t.size for t in out.trees])[:-1]
        tree_parents = (
            np.concatenate([np.where(t.parents >= 0, t.parents + o, -1) for t, o in zip(out.trees, offsets)])
            if out.trees else np.zeros(0, dtype=np.int64)
        )
        return PlanResult(
            planner=self.name,
            status=out.status,
            path=out.path if out.status == Status.EXACT_SOLUTION else empty,
            planning_time_s=elapsed,
            expanded_nodes=nodes,
            iterations=progress.iterations,
            collision_checks=problem.checks - checks0,
            clearance_queries=problem.clearance_queries - clearance0 + int(out.certified_motions),
            search_time_s=out.search_time_s,
            scenario=problem.name,
            tree_nodes=tree_nodes,
            tree_parents=tree_parents,
            raw_path=out.raw_path,
            extra=out.extra,
        )

    _observer = None

    def _check_solution(self, problem: Problem, path: np.ndarray) -> None:
        """The contract's guarantee: every segment of a reported solution passes the problem's
        motion validator (one batched query; validators that cache, like Drake's, answer
        segments they already accepted without new geometry). A failure is a planner bug."""
        path = np.asarray(path, dtype=float)
        if path.ndim != 2 or len(path) < 1 or not np.allclose(path[0], problem.start):
            raise InvalidSolutionError(f"{self.name} returned a solution that does not start at the start state")
        if not problem.reached(path[-1:])[0]:
            raise InvalidSolutionError(f"{self.name} returned a solution that does not end in the goal region")
        bad = np.nonzero(~segments_valid(path, problem.motion))[0]
        if bad.size:
            raise InvalidSolutionError(
                f"{self.name} returned a solution whose segment {int(bad[0])} of {len(path) - 1} "
                f"({path[bad[0]].tolist()} -> {path[bad[0] + 1].tolist()}) fails the problem's motion validator")

    def _notify(self, progress: Progress, trees: list[Tree]) -> None:
        if self._observer is not None:
            self._observer(progress, trees)

    @abstractmethod
    def _search(self, problem: Problem, termination: TerminationCondition, progress: Progress) -> SearchOutcome:
        """Grow the tree(s) until solved or told to stop."""
