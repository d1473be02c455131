"""The robot's predicted next position for the safety boundary curve (docs/markov.md), from the
Classification LSTM's decision.

The Classification LSTM (docs/learning.md) does not output a position: its
Gaussian mixture gives posteriors over three decision classes learnt on
IRPA's expansion steps (``toward_goal``: the move lies on the path found,
``dead_end``: valid but off it, ``collision``: it failed its collision
check), and ``predicted_class`` is the top class when its posterior reaches
theta (0.9), else -1. Our reading of "the predicted next position" the
paper's safety boundary curve passes through, one ``dt`` ahead:

=============  =============================================================
class          predicted next position
=============  =============================================================
toward_goal    the planner's reference one ``dt`` ahead (x_ref + v_ref dt
               (cos th_ref, sin th_ref)): the robot keeps to its path
dead_end       the robot's own constant-velocity extrapolation p + v dt: it
               keeps the motion it has, which is leaving the path
collision      the current position p: the move is not expected to be made
-1 (fallback)  p + v dt, the constant-velocity extrapolation the loop used
               before (explicit, and counted by the system that uses this)
=============  =============================================================
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["SOURCES", "next_position"]

SOURCES = ("toward_goal", "dead_end", "collision", "fallback")
"""Where a predicted position came from, in the order of the counts."""


def next_position(predicted_class: float, base_state, base_reference, dt: float) -> tuple[np.ndarray, int]:
    """(predicted (x, y), index into SOURCES) for the LSTM's ``predicted_class`` (0, 1, 2, or -1),
    the base state (x, y, theta, xdot, ydot, thetadot) and reference (x, y, theta, v, omega)."""
    s = np.asarray(base_state, float)
    p, v = s[:2], s[3:5]
    label = int(round(float(predicted_class))) if math.isfinite(float(predicted_class)) else -1
    if label == 0:
        r = np.asarray(base_reference, float)
        return r[:2] + r[3] * dt * np.array([math.cos(r[2]), math.sin(r[2])]), 0
    if label == 1:
        return p + v * dt, 1
    if label == 2:
        return p.copy(), 2
    return p + v * dt, 3
