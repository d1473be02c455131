"""Training data for the Classification LSTM from the closed loop: the robot's own motion.

The shipped model was trained on IRPA's expansion steps and, on the robot's
motion, almost never passes its threshold (docs/simulation.md). This module
turns a closed-loop run's logs into samples of the same form as the
closed loop's predictor reads (systems/lstm_predictor.py): every ``period`` the
move since the previous sample, featurised by
:func:`~ptm_drake.learning.features.expansion_features` exactly as
``ClassificationLstmPredictor.features`` does, the last ``seq_len`` rows
oldest first (zero rows before the first sample). Labels, our reading of the
three classes for a robot, from what happens in the next ``horizon`` seconds:

* ``collision`` (2): the least signed distance robot-obstacles falls to
  d_safe or below (Remark 1's unstable class);
* ``dead_end`` (1): otherwise, the planner replans (any reason: the route it
  was following stopped being followable);
* ``toward_goal`` (0): neither.

No pydrake here: the runs themselves are made by
``ptm_drake.systems.closed_loop`` (``ptm-drake dataset --source closed-loop``).
"""

from __future__ import annotations

import numpy as np

from ptm_drake.learning.features import N_FEATURES, expansion_features

__all__ = ["robot_motion_samples"]


def robot_motion_samples(base_log: np.ndarray, distance_log: np.ndarray, replan_times, *, goal, lower, upper,
                         safe_distance: float, step_max: float, period: float = 0.2, seq_len: int = 8,
                         horizon: float = 1.0, sensors=None, inhibition_band: float = 1.0):
    """(sequences (N, seq_len, 10) float32, labels (N,) int64, sample times (N,)) of one run.

    ``base_log`` (T, >= 3): t, x, y, ...; ``distance_log`` (M, 2): t, least signed
    distance; ``replan_times``: when the planner planned (its PlanEvents' times,
    the first plan included; it is excluded from the labels since it is not a
    reaction). Samples whose horizon runs past the end of the logs are dropped.
    """
    base = np.asarray(base_log, float)
    dist = np.asarray(distance_log, float)
    if len(base) < 2 or len(dist) < 1:
        return np.zeros((0, seq_len, N_FEATURES), np.float32), np.zeros(0, np.int64), np.zeros(0)
    t_end = min(base[-1, 0], dist[-1, 0])
    times = np.arange(base[0, 0], t_end - horizon + 1e-9, period)
    xy = np.column_stack([np.interp(times, base[:, 0], base[:, 1]), np.interp(times, base[:, 0], base[:, 2])])
    clearance = np.interp(times, dist[:, 0], dist[:, 1])
    replans = np.sort(np.asarray(replan_times, float))
    replans = replans[replans > base[0, 0] + 1e-9]
    goal, lower, upper = (np.asarray(v, float)[:2] for v in (goal, lower, upper))
    rows = []
    for k in range(len(times)):
        j = max(k - 1, 0)
        covered = True if sensors is None else bool(sensors.covered(xy[k])[0])
        rows.append(expansion_features(
            xy[j], xy[k], goal, lower, upper, radius_near=float(clearance[j]) - safe_distance,
            clearances_new=np.array([float(clearance[k]) - safe_distance]), covered=covered, step_max=step_max,
            inhibition_band=inhibition_band))
    rows = np.asarray(rows, np.float32).reshape(-1, N_FEATURES)
    sequences = np.zeros((len(times), seq_len, N_FEATURES), np.float32)
    labels = np.zeros(len(times), np.int64)
    for k, t in enumerate(times):
        window = rows[max(0, k - seq_len + 1):k + 1]
        sequences[k, seq_len - len(window):] = window
        ahead = dist[(dist[:, 0] > t + 1e-9) & (dist[:, 0] <= t + horizon + 1e-9), 1]
        if ahead.size and ahead.min() <= safe_distance:
            labels[k] = 2
        elif np.any((replans > t + 1e-9) & (replans <= t + horizon + 1e-9)):
            labels[k] = 1
    return sequences, labels, times
