"""Planning problem, termination conditions and the plan result.

A :class:`Problem` bundles a space, a validity checker, a motion validator,
start, goal and goal tolerance (plus, optionally, the deployed sensors that
IRPA uses). A termination condition is a callable on :class:`Progress`;
:class:`PlanResult` carries the fields of the plan-result contract.
"""

from __future__ import annotations

import enum
import math
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ptm_drake.space import MotionValidator, RealVectorSpace, StateValidityChecker

if TYPE_CHECKING:
    from ptm_drake.sensors import SensorField

__all__ = [
    "Problem",
    "Progress",
    "TerminationCondition",
    "TimeLimit",
    "IterationLimit",
    "ExactSolution",
    "AnyOf",
    "Status",
    "PlanResult",
    "path_length",
    "in_chunks",
]


@dataclass
class Problem:
    space: RealVectorSpace
    validity: StateValidityChecker
    motion: MotionValidator
    start: np.ndarray
    goal: np.ndarray
    goal_tolerance: float = 0.5
    sensors: "SensorField | None" = None
    name: str = ""
    workspace_axes: tuple[int, ...] | None = None
    """The state coordinates that are a position in the workspace, what visual sensors see
    (a robot base planned in (x, y, theta): ``(0, 1)``). IRPA deploys its own sensors over
    these when the problem brings none. None: every coordinate of a 2D or 3D space, none
    of a joint space."""

    def __post_init__(self):
        self.start = np.asarray(self.start, dtype=float).copy()
        self.goal = np.asarray(self.goal, dtype=float).copy()
        for label, p in (("start", self.start), ("goal", self.goal)):
            if p.shape != (self.space.dim,):
                raise ValueError(f"{label} must have shape ({self.space.dim},), got {p.shape}")
        if self.goal_tolerance < 0:
            raise ValueError("goal_tolerance must be >= 0")
        if self.workspace_axes is not None:
            self.workspace_axes = _checked_axes(self.workspace_axes, self.space.dim)

    def reached(self, states) -> np.ndarray:
        return np.linalg.norm(np.atleast_2d(states) - self.goal, axis=1) <= self.goal_tolerance

    @property
    def checks(self) -> int:
        """State checks plus motion checks asked of the problem's checkers."""
        return self.validity.state_checks + self.motion.motion_checks

    @property
    def clearance_queries(self) -> int:
        """Distance queries asked of the validity checker, when it is a clearance oracle."""
        return int(getattr(self.validity, "clearance_queries", 0))


def _checked_axes(axes, dim: int) -> tuple[int, ...]:
    """``axes`` as a tuple of ints, or ValueError unless 1 to 3 distinct coordinates in 0..dim-1."""
    items = tuple(axes) if isinstance(axes, (tuple, list, np.ndarray)) else None
    if items is None or not (1 <= len(items) <= 3 and len(set(items)) == len(items) and all(
            isinstance(a, (int, np.integer)) and not isinstance(a, bool) and 0 <= a < dim for a in items)):
        raise ValueError(f"workspace_axes must be 1 to 3 distinct state coordinates in 0..{dim - 1}, got {axes!r}")
    return tuple(int(a) for a in items)


@dataclass
class Progress:
    """What a termination condition may look at."""

    start_time: float = field(default_factory=time.perf_counter)
    iterations: int = 0
    solved: bool = False
    best_length: float = math.inf
    """Length of the best exact solution found so far (inf: none yet); anytime planners
    lower it as they improve their solution, so observers can record it over time."""

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.start_time


class TerminationCondition(ABC):
    """Callable ``cond(progress) -> bool``: True means stop now."""

    @abstractmethod
    def __call__(self, progress: Progress) -> bool:
        """True when the planner must stop."""

    def __or__(self, other: "TerminationCondition") -> "AnyOf":
        return AnyOf(self, other)


@dataclass(frozen=True)
class TimeLimit(TerminationCondition):
    seconds: float

    def __call__(self, progress):
        return progress.elapsed >= self.seconds


@dataclass(frozen=True)
class IterationLimit(TerminationCondition):
    iterations: int

    def __call__(self, progress):
        return progress.iterations >= self.iterations


@dataclass(frozen=True)
class ExactSolution(TerminationCondition):
    """Stop as soon as an exact solution exists (matters for optimising planners)."""

    def __call__(self, progress):
        return progress.solved


class AnyOf(TerminationCondition):
    def __init__(self, *conditions: TerminationCondition):
        self.conditions = tuple(conditions)

    def __call__(self, progress):
        return any(c(progress) for c in self.conditions)

    def __repr__(self):
        return f"AnyOf{self.conditions!r}"


class Status(str, enum.Enum):
    EXACT_SOLUTION = "exact_solution"
    TIMEOUT = "timeout"
    INVALID_START = "invalid_start"
    INVALID_GOAL = "invalid_goal"
    NO_SOLUTION = "no_solution"
    ERROR = "error"


def in_chunks(work, n: int, should_stop=None, *, target_seconds: float = 0.01, first: int = 64,
              largest: int = 1 << 16) -> bool:
    """Call ``work(start, stop)`` on consecutive ranges covering ``range(n)``, asking
    ``should_stop()`` before each: False as soon as it says stop, True when all is done.

    The ranges grow or shrink so that each takes about ``target_seconds`` (from the time
    the previous ones took), so the stop is heard within about that long whatever one item
    costs (a clearance query against 20 obstacles or against 20,000 in one place).
    """
    start, size = 0, max(1, int(first))
    while start < n:
        if should_stop is not None and should_stop():
            return False
        stop = min(n, start + size)
        t = time.perf_counter()
        work(start, stop)
        spent = time.perf_counter() - t
        per_item = spent / (stop - start)
        size = int(min(largest, max(1, 4 * size if per_item <= 0 else target_seconds / per_item)))
        start = stop
    return True


def path_length(path) -> float:
    p = np.asarray(path, dtype=float)
    if p.ndim != 2 or len(p) < 2:
        return 0.0
    # What np.linalg.norm(np.diff(p, axis=0), axis=1).sum() computes, to the bit, without
    # norm's argument handling (a third of its time on a short path; refine asks every round).
    d = p[1:] - p[:-1]
    return float(np.sqrt((d * d).sum(axis=1)).sum())


@dataclass
class PlanResult:
    """One planning run; ``to_json_dict`` gives the result contract."""

    planner: str
    status: Status
    path: np.ndarray
    planning_time_s: float
    expanded_nodes: int
    iterations: int
    collision_checks: int
    search_time_s: float = 0.0
    scenario: str = ""
    seed: int | None = None
    clearance_queries: int = 0
    """Distance queries and the motions they certified without a motion check."""
    # Tree edges (parent, child) for plotting; not part of the JSON contract.
    tree_nodes: np.ndarray | None = None
    tree_parents: np.ndarray | None = None
    raw_path: np.ndarray | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.status == Status.EXACT_SOLUTION

    @property
    def path_length(self) -> float:
        return path_length(self.path)

    @property
    def response_cycle_s(self) -> float:
        """Mean search time per expanded node (the paper's T_cycle)."""
        return self.search_time_s / self.expanded_nodes if self.expanded_nodes else 0.0

    def to_json_dict(self) -> dict:
        return {
            "scenario": self.scenario,
            "planner": self.planner,
            "seed": self.seed,
            "success": self.success,
            "status": self.status.value,
            "path": [[float(v) for v in p] for p in np.asarray(self.path)],
            "path_length": self.path_length,
            "planning_time_s": self.planning_time_s,
            "expanded_nodes": int(self.expanded_nodes),
            "iterations": int(self.iterations),
            "collision_checks": int(self.collision_checks),
            "response_cycle_s": self.response_cycle_s,
            **({"extra": self.extra} if self.extra else {}),
        }
