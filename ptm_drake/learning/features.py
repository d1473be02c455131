"""The ten input features of one expansion step, and the decision classes.

An expansion step is a candidate move x_near -> x_new that survived IRPA's
gating. Its features (the paper's input dimension 10; our choice of which,
docs/learning.md) are dimensionless so one model serves maps of any size:

    x, y, z           x_new in the unit box of the bounds (z = 0 in 2D)
    goal_distance     |x_new - goal| / diagonal of the bounds
    goal_progress     (|x_near - goal| - |x_new - goal|) / step_max
    clearance_new     clearance of x_new / step_max, clipped to [-1, 3]
    clearance_near    clearance of x_near (the safety radius R) / step_max, clipped
    inhibition        sum_j max(0, rho - c_j(x_new)) / rho, clipped to [0, 5]
    sensor_coverage   1 when a sensor covers x_new, else 0
    step              |x_new - x_near| / step_max

A candidate's input sequence is the features of the expansions that built
its branch (the last ``seq_len - 1`` ancestors, oldest first, zero-padded)
followed by its own.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["FEATURE_NAMES", "N_FEATURES", "LABELS", "N_CLASSES", "expansion_features", "branch_sequence"]

FEATURE_NAMES = (
    "x", "y", "z", "goal_distance", "goal_progress", "clearance_new", "clearance_near",
    "inhibition", "sensor_coverage", "step",
)
N_FEATURES = len(FEATURE_NAMES)
LABELS = ("toward_goal", "dead_end", "collision")
N_CLASSES = len(LABELS)


def expansion_features(x_near, x_new, goal, lower, upper, *, radius_near: float, clearances_new,
                       covered: bool, step_max: float, inhibition_band: float) -> np.ndarray:
    """Features (10,) of the move x_near -> x_new; ``clearances_new`` per obstacle or None."""
    span = np.asarray(upper, float) - np.asarray(lower, float)
    unit = (np.asarray(x_new, float) - lower) / np.where(span > 0, span, 1.0)
    out = np.zeros(N_FEATURES, dtype=np.float32)
    out[: min(3, unit.size)] = unit[:3]
    diag = float(np.linalg.norm(span)) or 1.0
    d_new = math.dist(x_new, goal)
    d_near = math.dist(x_near, goal)
    out[3] = d_new / diag
    out[4] = (d_near - d_new) / step_max
    if clearances_new is not None and len(clearances_new):
        c_min = float(np.min(clearances_new))
        out[5] = min(max(c_min / step_max, -1.0), 3.0)
        out[7] = min(float(np.maximum(inhibition_band - clearances_new, 0.0).sum()) / inhibition_band, 5.0)
    else:
        out[5] = 3.0
    out[6] = min(max((radius_near if math.isfinite(radius_near) else 3.0 * step_max) / step_max, -1.0), 3.0)
    out[8] = 1.0 if covered else 0.0
    out[9] = math.dist(x_near, x_new) / step_max
    return out


def branch_sequence(node_features: list[np.ndarray], parents, i_near: int, candidate: np.ndarray,
                    seq_len: int) -> np.ndarray:
    """(seq_len, 10) input: ancestors of the candidate (oldest first, zero-padded), then it."""
    seq = np.zeros((seq_len, N_FEATURES), dtype=np.float32)
    seq[-1] = candidate
    i, k = i_near, seq_len - 2
    while i >= 0 and k >= 0:
        seq[k] = node_features[i]
        i = int(parents[i])
        k -= 1
    return seq
