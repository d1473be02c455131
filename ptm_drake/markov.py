"""The Markov safety-set monitor (paper: "Higher-order Lipschitz vector field
theory based on Markov model", Remark 1).

Our reading (docs/markov.md): the robot's operating state is discretised
into the three classes of Remark 1 by its clearance c (distance to the
nearest obstacle surface) against the safe distance d_safe and the margin of
the safety limit curve:

* ``ABSOLUTELY_STABLE`` (0): c > d_safe + margin, inside the critical function;
* ``RELATIVELY_STABLE`` (1): d_safe < c <= d_safe + margin, between the
  critical function and the boundary of the safety set;
* ``UNSTABLE`` (2): c <= d_safe, outside the safety set S.

The state storage matrix PR is the transition matrix between these classes,
estimated online from the observed transitions with a Dirichlet prior and
exponential forgetting (the paper's "windowing": old periods weigh less).
The monitor reports the current class and the probability of leaving the
safety set at the next step, PR[class, UNSTABLE].

The safety boundary curve (:func:`safety_curve`) is the circle (a sphere in
3D) centred on the robot's position p with the real-time safety radius
R(t) = clip(|p_pred - p| + k_t, 0, (c - d_safe) / L): the circle through the
predicted next position p_pred, widened by the equilibrium error constant
k_t when the predicted move approaches the goal (k_t > 0) and narrowed when
it deviates (k_t < 0), never wider than the ball that the clearance c
certifies to lie in the safety set (L the clearance's Lipschitz constant).
k_t is IRPA's: gain * step * cos(angle between the move and the goal direction).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ABSOLUTELY_STABLE", "RELATIVELY_STABLE", "UNSTABLE", "CLASS_NAMES", "MarkovSafetyParams",
           "classify", "MarkovSafetyMonitor", "SafetyCurveParams", "SafetyCurve", "equilibrium_error",
           "safety_curve"]

ABSOLUTELY_STABLE, RELATIVELY_STABLE, UNSTABLE = 0, 1, 2
CLASS_NAMES = ("absolutely_stable", "relatively_stable", "unstable")


@dataclass(frozen=True)
class MarkovSafetyParams:
    safe_distance: float = 0.5
    """d_safe: the boundary of the safety set."""
    margin: float = 1.0
    """Width of the band between the critical function and the safety set's boundary."""
    prior: float = 1.0
    """Dirichlet pseudo-count added to every transition (the estimate before any data)."""
    forgetting: float = 0.98
    """Per-step weight of the past counts (1 = never forget; the "window" is ~1/(1 - forgetting))."""

    def __post_init__(self):
        if self.safe_distance < 0 or self.margin <= 0:
            raise ValueError("safe_distance must be >= 0 and margin > 0")
        if self.prior <= 0:
            raise ValueError("prior must be > 0")
        if not (0.0 < self.forgetting <= 1.0):
            raise ValueError("forgetting must be in (0, 1]")


def classify(clearance, params: MarkovSafetyParams) -> np.ndarray:
    """Remark-1 class (0, 1, 2) of each clearance."""
    c = np.asarray(clearance, dtype=float)
    out = np.full(c.shape, RELATIVELY_STABLE, dtype=np.int64)
    out[c > params.safe_distance + params.margin] = ABSOLUTELY_STABLE
    out[c <= params.safe_distance] = UNSTABLE
    return out


class MarkovSafetyMonitor:
    """Online estimate of the class transition matrix PR from a stream of clearances.

    The counts are plain numpy state returned by :meth:`state` and restored by
    :meth:`from_state`, so a Drake LeafSystem can keep them in its Context.
    """

    def __init__(self, params: MarkovSafetyParams = MarkovSafetyParams()):
        self.params = params
        self.counts = np.zeros((3, 3))
        self.current: int | None = None

    def update(self, clearance: float) -> int:
        """Observe the next clearance; returns its class."""
        k = int(classify(clearance, self.params))
        self.counts *= self.params.forgetting
        if self.current is not None:
            self.counts[self.current, k] += 1.0
        self.current = k
        return k

    @property
    def transition_matrix(self) -> np.ndarray:
        """PR (3, 3), rows sum to 1."""
        n = self.counts + self.params.prior
        return n / n.sum(axis=1, keepdims=True)

    def leave_probability(self) -> float:
        """P(next class is UNSTABLE | current class); the prior's value before any data."""
        row = ABSOLUTELY_STABLE if self.current is None else self.current
        return float(self.transition_matrix[row, UNSTABLE])

    def state(self) -> np.ndarray:
        """(10,) vector: the 9 counts row-major, then the current class (-1 for none)."""
        return np.concatenate([self.counts.ravel(), [-1.0 if self.current is None else float(self.current)]])

    @classmethod
    def from_state(cls, state, params: MarkovSafetyParams = MarkovSafetyParams()) -> "MarkovSafetyMonitor":
        s = np.asarray(state, dtype=float)
        if s.shape != (10,):
            raise ValueError(f"state must have shape (10,), got {s.shape}")
        m = cls(params)
        m.counts = s[:9].reshape(3, 3).copy()
        m.current = None if s[9] < 0 else int(s[9])
        return m


# -- The safety boundary curve ------------------------------------------------------------------

@dataclass(frozen=True)
class SafetyCurveParams:
    """Settings of the safety boundary curve (docs/markov.md, "Safety boundary curve").

    The defaults are IRPA's (``IRPAOptions.equilibrium_gain`` and ``step``), so
    the monitor's k_t is the planner's k_t for the same move.
    """

    equilibrium_gain: float = 2.0
    """k_t = equilibrium_gain * step * cos(angle between the predicted move and the goal direction)."""
    step: float = 0.5
    """The length scale of k_t (IRPA's nominal step); for a robot, about the distance it covers in one period."""
    lipschitz: float = 1.0
    """L: the clearance changes by at most L |dp| when the robot's position changes by dp
    (1 for a pure translation of a rigid robot; larger to cover rotation and arm motion)."""

    def __post_init__(self):
        if not (np.isfinite(self.equilibrium_gain) and self.equilibrium_gain >= 0):
            raise ValueError(f"equilibrium_gain must be a finite number >= 0, got {self.equilibrium_gain!r}")
        if not (np.isfinite(self.step) and self.step > 0):
            raise ValueError(f"step must be a finite number > 0, got {self.step!r}")
        if not (np.isfinite(self.lipschitz) and self.lipschitz >= 1.0):
            raise ValueError(f"lipschitz must be a finite number >= 1 (the clearance is at least "
                             f"1-Lipschitz in a translation), got {self.lipschitz!r}")


@dataclass(frozen=True)
class SafetyCurve:
    """The safety boundary curve at one instant: the circle (sphere in 3D) of radius
    ``safety_radius`` centred on the robot's position."""

    free_radius: float
    """(c - d_safe) / L, clipped at 0: every point of this ball around p is in the safety set (IRPA's R)."""
    equilibrium_error: float
    """k_t: > 0 when the predicted move approaches the goal, < 0 when it deviates, 0 without a goal or a move."""
    safety_radius: float
    """R(t) = clip(|p_pred - p| + k_t, 0, free_radius)."""
    predicted_safe: bool
    """L |p_pred - p| < c - d_safe: the clearance at the prediction certainly exceeds d_safe."""


def equilibrium_error(position, predicted, goal, params: SafetyCurveParams = SafetyCurveParams()) -> float:
    """k_t = gain * step * cos(angle between predicted - position and goal - position).

    IRPA's definition (ptm_drake/planners/irpa.py), with the robot's predicted
    move in place of the expansion; 0 when the move or the goal direction is zero.
    """
    p, q, g = (np.asarray(v, dtype=float) for v in (position, predicted, goal))
    if not (p.shape == q.shape == g.shape and p.ndim == 1):
        raise ValueError(f"position, predicted and goal must be vectors of one size, got shapes "
                         f"{p.shape}, {q.shape}, {g.shape}")
    move, to_goal = q - p, g - p
    n_move, n_goal = float(np.linalg.norm(move)), float(np.linalg.norm(to_goal))
    if n_move == 0.0 or n_goal == 0.0:
        return 0.0
    cos = float(move @ to_goal) / (n_move * n_goal)
    return params.equilibrium_gain * params.step * min(max(cos, -1.0), 1.0)


def safety_curve(position, predicted, clearance: float, *, safe_distance: float, goal=None,
                 params: SafetyCurveParams = SafetyCurveParams()) -> SafetyCurve:
    """The safety boundary curve centred on ``position`` (p) for the predicted next position.

    ``clearance`` is c, the robot's distance to the nearest obstacle surface at
    p; ``goal`` None gives k_t = 0. Our reading (docs/markov.md): the curve is
    the circle through the predicted position, widened by k_t when the move
    approaches the goal and narrowed when it deviates,
    R(t) = |p_pred - p| + k_t, and never wider than the free radius
    (c - d_safe) / L, so the whole disc lies in the safety set; R(t) >= 0.
    """
    p = np.asarray(position, dtype=float)
    q = np.asarray(predicted, dtype=float)
    if p.ndim != 1 or p.shape != q.shape:
        raise ValueError(f"position and predicted must be vectors of one size, got shapes {p.shape} and {q.shape}")
    c = float(clearance)
    if np.isnan(c):
        raise ValueError("clearance must not be NaN")
    k = 0.0 if goal is None else equilibrium_error(p, q, goal, params)
    move = float(np.linalg.norm(q - p))
    margin = c - safe_distance
    free = max(margin / params.lipschitz, 0.0)
    radius = min(max(move + k, 0.0), free)
    return SafetyCurve(free_radius=free, equilibrium_error=k, safety_radius=radius,
                       predicted_safe=bool(params.lipschitz * move < margin))
