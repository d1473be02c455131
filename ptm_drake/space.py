"""State space, validity checker and motion validator (OMPL's split, in Python).

Planners only talk to these interfaces, so the same planner runs on a toy
box-world (:class:`ObstacleValidityChecker`) and on a Drake collision checker
wrapped in the same two classes. Every query is vectorised and counted:
one state check per state, one motion check per segment.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np

from ptm_drake.environment import Environment
from ptm_drake.geometry import ObstacleSet

__all__ = [
    "CheckerError",
    "REFERENCE_EXTENT",
    "length_unit",
    "RealVectorSpace",
    "StateValidityChecker",
    "MotionValidator",
    "ClearanceOracle",
    "ObstacleValidityChecker",
    "ObstacleMotionValidator",
    "DiscreteMotionValidator",
    "TimeIndexedValidityChecker",
]


class CheckerError(RuntimeError):
    """A validity checker, motion validator or clearance oracle failed to answer (a sensor
    offline, a collision library error). Planners report it as status ``error``; any other
    exception raised while planning is a bug and propagates."""


def _ask(checker, query, *args):
    """``query(*args)``, a checker's implementation; what it raises comes back as a
    :class:`CheckerError` naming the checker. (A plain try/except costs nothing until it
    raises: a context manager would add a microsecond to every query.)"""
    try:
        return query(*args)
    except CheckerError:
        raise
    except Exception as exc:  # re-raised, typed: the caller learns a checker failed, and why
        raise CheckerError(f"{type(checker).__name__}: {type(exc).__name__}: {exc}") from exc


REFERENCE_EXTENT = float(np.linalg.norm(np.array([51.0, 31.0])))
"""The maximum extent (diagonal) of the paper's map, paper-2d, bounds [0, 51] x [0, 31]: 59.68.
Length defaults that follow the scene are ``value x length_unit(extent)``, the value they had on
that map, so they are unchanged there (to the bit: the unit is exactly 1) and scale with a map
written in other units (docs/benchmarking.md, "Ranges")."""


def length_unit(extent: float) -> float:
    """The scene's length unit: its maximum extent / :data:`REFERENCE_EXTENT` (exactly 1 on the
    paper map, 1000 for it written in millimetres). Scene-relative lengths and tolerances of the
    planners and the post-processing are multiples of it."""
    extent = float(extent)
    if not (extent > 0 and math.isfinite(extent)):
        raise ValueError(f"the space's extent must be finite and > 0 to scale a length, got {extent}")
    return extent / REFERENCE_EXTENT


class RealVectorSpace:
    """An axis-aligned box of R^d with the Euclidean metric.

    ``unit``, if given, is the space's length unit (:attr:`length_unit`) instead of the one its
    extent gives: for coordinates whose physical scale is known, such as a robot's metres and
    radians (docs/drake.md, "Lengths on the robot")."""

    def __init__(self, lower, upper, *, unit: float | None = None):
        self.lower = np.asarray(lower, dtype=float).copy()
        self.upper = np.asarray(upper, dtype=float).copy()
        if self.lower.shape != self.upper.shape or self.lower.ndim != 1:
            raise ValueError("lower and upper must be 1-D arrays of the same length")
        if np.any(self.lower > self.upper):
            raise ValueError(f"lower {self.lower} exceeds upper {self.upper}")
        if unit is not None and not (math.isfinite(unit) and unit > 0):
            raise ValueError(f"unit must be a finite number > 0, got {unit!r}")
        self.unit = None if unit is None else float(unit)

    @property
    def dim(self) -> int:
        return int(self.lower.size)

    @property
    def extent(self) -> float:
        """Length of the space's diagonal."""
        return float(np.linalg.norm(self.upper - self.lower))

    @property
    def length_unit(self) -> float:
        """``unit`` when given, else :func:`length_unit` of the extent: 1 on the paper map,
        scaling with the space."""
        return self.unit if self.unit is not None else length_unit(self.extent)

    def sample_uniform(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return rng.uniform(self.lower, self.upper, size=(n, self.dim))

    def contains(self, states) -> np.ndarray:
        s = np.atleast_2d(states)
        return np.all((s >= self.lower) & (s <= self.upper), axis=1)

    @staticmethod
    def distance(a, b) -> np.ndarray:
        return np.linalg.norm(np.asarray(b, float) - np.asarray(a, float), axis=-1)


class StateValidityChecker(ABC):
    """Answers "is this state valid" for many states at once."""

    def __init__(self):
        self.state_checks = 0

    def is_valid(self, states) -> np.ndarray:
        s = np.atleast_2d(np.asarray(states, dtype=float))
        self.state_checks += s.shape[0]
        return _ask(self, self._is_valid, s)

    @abstractmethod
    def _is_valid(self, states: np.ndarray) -> np.ndarray:
        """Bool array (N,) for states (N, d)."""


class MotionValidator(ABC):
    """Answers "is the straight motion a -> b valid" for many segments at once."""

    expensive = False
    """Declared capability (as OMPL's checkers declare theirs): True when one segment costs
    far more than a call (a robot collision checker sampling the segment). Callers that
    want only the farthest valid of many links then ask one link at a time, farthest first,
    instead of one batched query for all of them."""

    def __init__(self):
        self.motion_checks = 0

    def check_motions(self, a, b) -> np.ndarray:
        a = np.atleast_2d(np.asarray(a, dtype=float))
        b = np.atleast_2d(np.asarray(b, dtype=float))
        self.motion_checks += a.shape[0]
        return _ask(self, self._check_motions, a, b)

    def check_motion(self, a, b) -> bool:
        """One segment a -> b (the planners' inner loop: no batching overhead)."""
        a = np.asarray(a, dtype=float).reshape(1, -1)
        b = np.asarray(b, dtype=float).reshape(1, -1)
        self.motion_checks += 1
        return _ask(self, self._check_motion, a, b)

    def first_valid(self, a, b) -> int | None:
        """Index of the first segment a[k] -> b[k], in the given order, that the validator
        accepts, or None: what "the farthest valid of these links" asks (post-processing).

        Declared capability: the default asks one segment at a time, so the segments after
        the first valid one are never asked, and each one asked counts one motion check; a
        validator may answer with batched queries instead (Drake's checks cheap samples of
        several segments in one call first), with the same answer as the default.
        """
        a = np.atleast_2d(np.asarray(a, dtype=float))
        b = np.atleast_2d(np.asarray(b, dtype=float))
        return _ask(self, self._first_valid, a, b)

    def _first_valid(self, a: np.ndarray, b: np.ndarray) -> int | None:
        for k in range(a.shape[0]):
            self.motion_checks += 1
            if self._check_motion(a[k: k + 1], b[k: k + 1]):
                return k
        return None

    @abstractmethod
    def _check_motions(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Bool array (N,) for segments a (N, d) -> b (N, d)."""

    def _check_motion(self, a: np.ndarray, b: np.ndarray) -> bool:
        """One segment, a and b (1, d); a validator may answer it faster than a batch."""
        return bool(self._check_motions(a, b)[0])


class ClearanceOracle(ABC):
    """Optional: distances to obstacles, for planners that use them (IRPA, DW-RRT).

    Every query is counted in :attr:`clearance_queries` (one per state), as
    state and motion checks are: a benchmark compares planners by all the
    geometry they ask for. Subclasses implement ``_clearance`` and
    ``_obstacle_clearances``.
    """

    clearance_queries = 0

    def clearance(self, states) -> np.ndarray:
        """Distance to the nearest inflated obstacle, (N,); > 0 means valid."""
        s = np.atleast_2d(np.asarray(states, dtype=float))
        self.clearance_queries += s.shape[0]
        return _ask(self, self._clearance, s)

    def obstacle_clearances(self, states) -> np.ndarray:
        """Distance to each inflated obstacle's surface, (N, M)."""
        s = np.atleast_2d(np.asarray(states, dtype=float))
        self.clearance_queries += s.shape[0]
        return _ask(self, self._obstacle_clearances, s)

    def clearance_and_inhibition(self, states, band: float) -> tuple[np.ndarray, np.ndarray]:
        """(clearance (N,), inhibition (N,)) with inhibition = sum_j max(0, band - c_j) over
        the obstacles' clearances c_j: IRPA's safety radius and gating term in one query,
        which a checker may answer without the full (N, M) clearances."""
        s = np.atleast_2d(np.asarray(states, dtype=float))
        self.clearance_queries += s.shape[0]
        return _ask(self, self._clearance_and_inhibition, s, float(band))

    def _clearance_and_inhibition(self, states: np.ndarray, band: float) -> tuple[np.ndarray, np.ndarray]:
        c = self._obstacle_clearances(states)
        if c.shape[1] == 0:
            return np.full(c.shape[0], np.inf), np.zeros(c.shape[0])
        return c.min(axis=1), np.maximum(band - c, 0.0).sum(axis=1)

    @abstractmethod
    def _clearance(self, states: np.ndarray) -> np.ndarray:
        """(N,) for states (N, d)."""

    @abstractmethod
    def _obstacle_clearances(self, states: np.ndarray) -> np.ndarray:
        """(N, M) for states (N, d)."""


class ObstacleValidityChecker(StateValidityChecker, ClearanceOracle):
    """Valid = inside the bounds and farther than d_safe from every obstacle.

    With an :class:`Environment` that has dynamic obstacles, the checker sees
    the obstacles frozen at ``time``; :meth:`at_time` gives the checker for
    another instant (the time-indexed validity query).
    """

    def __init__(self, space: RealVectorSpace, obstacles: ObstacleSet):
        super().__init__()
        self.space = space
        self.obstacles = obstacles

    @classmethod
    def for_environment(cls, env: Environment, time: float = 0.0) -> "ObstacleValidityChecker":
        return cls(RealVectorSpace(env.lower, env.upper), env.obstacles_at(time))

    def _is_valid(self, states):
        return self.space.contains(states) & self.obstacles.points_free(states)

    def _clearance(self, states):
        return self.obstacles.clearance(states)

    def lattice_valid(self, axes) -> np.ndarray:
        """is_valid of every point of the lattice with coordinates ``axes[i]`` (increasing) on
        axis i, shape (len(axes[0]), ...), counted as that many state checks: the same answers
        as is_valid of the points, from one pass over each obstacle's neighbourhood."""
        axes = [np.asarray(a, dtype=float).reshape(-1) for a in axes]
        if type(self)._is_valid is not ObstacleValidityChecker._is_valid:
            # A subclass answers its own way (a counting or a stricter checker): its _is_valid.
            mesh = np.meshgrid(*axes, indexing="ij")
            return self.is_valid(np.stack([m.ravel() for m in mesh], axis=1)).reshape(tuple(a.size for a in axes))
        inside = [(a >= lo) & (a <= hi) for a, lo, hi in zip(axes, self.space.lower, self.space.upper)]
        self.state_checks += int(np.prod([a.size for a in axes]))
        free = _ask(self, self.obstacles.lattice_free, axes)
        for i, ok in enumerate(inside):
            free &= ok.reshape((-1,) + (1,) * (len(axes) - 1 - i))
        return free

    def _obstacle_clearances(self, states):
        return self.obstacles.distances(states) - self.obstacles.safe_distance

    def _clearance_and_inhibition(self, states, band):
        return self.obstacles.clearance_and_inhibition(states, band)


class TimeIndexedValidityChecker:
    """Validity of states at given times in an environment with moving obstacles.

    ``is_valid_at(states, times)`` answers for each state at its own time
    (times broadcast against the states); ``at_time(t)`` gives the static
    snapshot checker and motion validator that planners use for one instant.
    Snapshots are cached per time, so repeated queries at the same instants
    (e.g. a fixed control period) build each obstacle set once.
    """

    def __init__(self, env: Environment):
        self.env = env
        self.space = RealVectorSpace(env.lower, env.upper)
        self.state_checks = 0
        self._snapshots: dict[float, ObstacleSet] = {}

    def obstacles_at(self, t: float) -> ObstacleSet:
        key = float(t)
        if key not in self._snapshots:
            if len(self._snapshots) > 4096:
                self._snapshots.clear()
            self._snapshots[key] = self.env.obstacles_at(key)
        return self._snapshots[key]

    def is_valid_at(self, states, times) -> np.ndarray:
        s = np.atleast_2d(np.asarray(states, dtype=float))
        t = np.broadcast_to(np.asarray(times, dtype=float), (s.shape[0],))
        self.state_checks += s.shape[0]
        out = self.space.contains(s)
        for ti in np.unique(t):
            rows = np.nonzero((t == ti) & out)[0]
            if rows.size:
                out[rows] = self.obstacles_at(ti).clearance(s[rows]) > 0.0
        return out

    def at_time(self, t: float) -> tuple["ObstacleValidityChecker", "ObstacleMotionValidator"]:
        obstacles = self.obstacles_at(t)
        return ObstacleValidityChecker(self.space, obstacles), ObstacleMotionValidator(self.space, obstacles)


class ObstacleMotionValidator(MotionValidator):
    """Exact segment check against the inflated obstacles (no sampling)."""

    def __init__(self, space: RealVectorSpace, obstacles: ObstacleSet):
        super().__init__()
        self.space = space
        self.obstacles = obstacles

    def _check_motions(self, a, b):
        # The bounds are a box, so a segment is inside them iff both ends are.
        inside = np.all((np.minimum(a, b) >= self.space.lower) & (np.maximum(a, b) <= self.space.upper), axis=1)
        if inside.all():
            return self.obstacles.segments_free(a, b)
        out = np.zeros(a.shape[0], dtype=bool)
        rows = np.nonzero(inside)[0]
        if rows.size:
            out[rows] = self.obstacles.segments_free(a[rows], b[rows])
        return out

    def _check_motion(self, a, b):
        # Both ends inside the box bounds, compared on floats: a planner's inner loop,
        # where five numpy calls cost more than the segment test.
        lower, upper = self._bounds
        for lo, hi, x, y in zip(lower, upper, a[0].tolist(), b[0].tolist()):
            if not (lo <= x <= hi and lo <= y <= hi):
                return False
        return bool(self.obstacles.segments_free(a, b)[0])

    @property
    def _bounds(self):
        if self._bounds_lists is None:
            self._bounds_lists = (self.space.lower.tolist(), self.space.upper.tolist())
        return self._bounds_lists

    _bounds_lists = None


class DiscreteMotionValidator(MotionValidator):
    """Checks a segment at states spaced at most ``resolution`` apart.

    For validity checkers with no exact segment test (e.g. a user callable);
    like OMPL's DiscreteMotionValidator it can miss thin obstacles.
    """

    def __init__(self, validity: StateValidityChecker, resolution: float):
        super().__init__()
        if resolution <= 0:
            raise ValueError("resolution must be > 0")
        self.validity = validity
        self.resolution = float(resolution)

    def _check_motions(self, a, b):
        out = np.empty(a.shape[0], dtype=bool)
        for i in range(a.shape[0]):
            n = max(2, int(np.ceil(np.linalg.norm(b[i] - a[i]) / self.resolution)) + 1)
            t = np.linspace(0.0, 1.0, n)[:, None]
            out[i] = bool(np.all(self.validity.is_valid(a[i] + t * (b[i] - a[i]))))
        return out
