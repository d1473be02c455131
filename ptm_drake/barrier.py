"""The high-dimensional complex obstacle function and its penalty (paper,
"Complex barrier function").

The paper writes ch_q(q) = sum_i (d^2 - |q - q_i|^2) / d^2 with q_i the
position of obstacle i and d the safe distance, and adds the penalty
P(ch_q(q)) = P^k ch_q(q) I to the 6-DOF dynamics
M(q) qdd + C(q, qd) qd + G(q) + h(qd) + P = tau.

Our reading (docs/markov.md):

* Only obstacles closer than d contribute (each term is clipped at 0), so
  the function is 0 away from obstacles, grows as q approaches an obstacle
  and reaches its maximum 1 per obstacle at q = q_i, as the paper's
  "working mechanism" describes. Without the clip, far obstacles would make
  the sum negative and unbounded.
* The penalty is a generalised force, so it needs a direction: we take it
  along the gradient, P(q) = P^k grad ch_q(q). It points towards the
  obstacles, and as a term on the left-hand side of the dynamics it opposes
  motion towards them (qdd = M^-1 (tau - ... - P)).
"""

from __future__ import annotations

import numpy as np

__all__ = ["complex_obstacle_value", "complex_obstacle_gradient", "barrier_penalty"]


def _terms(q, obstacle_points, d):
    q = np.asarray(q, dtype=float)
    pts = np.asarray(obstacle_points, dtype=float).reshape(-1, q.shape[-1])
    if d <= 0:
        raise ValueError("the safe distance d must be > 0")
    diff = q[None, :] - pts  # (M, n)
    r2 = np.einsum("mn,mn->m", diff, diff)
    active = r2 < d * d
    return diff, r2, active


def complex_obstacle_value(q, obstacle_points, d: float) -> float:
    """ch_q(q) = sum over obstacles within d of (d^2 - |q - q_i|^2) / d^2."""
    _, r2, active = _terms(q, obstacle_points, d)
    return float(((d * d - r2[active]) / (d * d)).sum())


def complex_obstacle_gradient(q, obstacle_points, d: float) -> np.ndarray:
    """grad ch_q(q) = sum over obstacles within d of -2 (q - q_i) / d^2."""
    diff, _, active = _terms(q, obstacle_points, d)
    return (-2.0 / (d * d)) * diff[active].sum(axis=0)


def barrier_penalty(q, obstacle_points, d: float, gain: float) -> np.ndarray:
    """The penalty generalised force P^k grad ch_q(q) (same length as q)."""
    if gain < 0:
        raise ValueError("the penalty coefficient must be >= 0")
    return gain * complex_obstacle_gradient(q, obstacle_points, d)
