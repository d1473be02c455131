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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ABSOLUTELY_STABLE", "RELATIVELY_STABLE", "UNSTABLE", "CLASS_NAMES", "MarkovSafetyParams",
           "classify", "MarkovSafetyMonitor"]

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
