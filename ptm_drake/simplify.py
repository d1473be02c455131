"""The common path simplifier: one shortcutting procedure applied to every planner's path alike.

A benchmark compares planners by the path they return and by that path
after :func:`simplify_path`, the same for all (docs/benchmarking.md): a
planner's own post-processing (IRPA's backtracking) stays part of the
planner, and the comparison after simplification shows what is left.

Each round resamples the path every ``spacing`` (default 1 % of the
space's maximum extent), keeping its corners, and shortcuts greedily: from
the current point, jump to the farthest point that the motion validator
connects directly (the farthest reachable corner first, then the farthest
point on the segment after it, as :mod:`ptm_drake.postprocess` does), and
drop collinear points. Rounds repeat until the length improves by less than
``tolerance`` (relative) or after ``max_rounds``: one by default, since a
second round shortened RRT-Connect's paths on paper-2d by a median 0.1 % at
nearly twice the cost (the simplifier runs after every benchmarked solve). The result is checked
segment by segment with the motion validator; a path that fails is
reported as such (``valid=False``), never hidden.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ptm_drake.postprocess import _backtrack_indices, _densify_with_vertices, _drop_collinear
from ptm_drake.problem import path_length
from ptm_drake.space import MotionValidator, length_unit
from ptm_drake.validation import segments_valid

__all__ = ["SimplifiedPath", "simplify_path"]


@dataclass(frozen=True)
class SimplifiedPath:
    path: np.ndarray
    length: float
    valid: bool
    """Every segment accepted by the motion validator."""
    rounds: int
    motion_checks: int
    """Segments asked of the motion validator by the simplifier (not the planner's)."""


def simplify_path(path, motion: MotionValidator, *, extent: float | None = None, spacing: float | None = None,
                  tolerance: float = 1e-3, max_rounds: int = 1) -> SimplifiedPath:
    """Shortcut ``path`` (see the module docstring); ``extent`` (else the path's own span) sets
    the default spacing and the scale of the length tolerances (1e-9 and 1e-12 of the scene's
    length unit, ``ptm_drake.space.length_unit``), so a map in millimetres simplifies alike."""
    path = np.asarray(path, dtype=float)
    if path.ndim != 2 or len(path) == 0:
        raise ValueError("path must be a non-empty (N, d) array")
    checks0 = motion.motion_checks
    span = extent if extent is not None else float(np.linalg.norm(path.max(axis=0) - path.min(axis=0)))
    unit = length_unit(span) if span > 0 and np.isfinite(span) else 1.0
    if spacing is None:
        spacing = max(0.01 * span, 1e-9)
    if not spacing > 0:
        raise ValueError(f"spacing must be > 0, got {spacing!r}")
    current, length, rounds = path, path_length(path), 0
    while len(current) > 2 and rounds < max_rounds:
        rounds += 1
        dense, corners = _densify_with_vertices(current, spacing)
        keep = _backtrack_indices(dense, np.ones(len(dense), dtype=bool), motion, corners)
        candidate = _drop_collinear(dense[keep], motion, 1e-9 * unit)
        new_length = path_length(candidate)
        if new_length >= length - 1e-12 * unit or not segments_valid(candidate, motion).all():
            break
        improved = length - new_length
        current, length = candidate, new_length
        if improved < tolerance * length:
            break
    valid = bool(segments_valid(current, motion).all())
    return SimplifiedPath(current, float(length), valid, rounds, motion.motion_checks - checks0)
