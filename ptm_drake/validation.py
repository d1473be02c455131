"""Independent re-checks of a planned path (the contract: every point of every segment valid).

:func:`check_path` asks the problem's own motion validator about every
segment and, independently of it, the validity checker about points spaced
at most ``spacing`` apart along every segment. A planner's reported solution
must pass both; the shared planner suite and ``benchmarks/robot_path_validity.py``
use it to measure that.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ptm_drake.space import MotionValidator, StateValidityChecker

__all__ = ["PathCheck", "check_path", "dense_points", "segments_valid"]


@dataclass(frozen=True)
class PathCheck:
    """What :func:`check_path` found."""

    segments: int
    rejected_segments: tuple[int, ...]
    """Indices k of the segments path[k] -> path[k+1] the motion validator rejects."""
    points: int
    invalid_points: int
    """Dense points (spacing apart along each segment) the validity checker rejects."""

    @property
    def valid(self) -> bool:
        return not self.rejected_segments and self.invalid_points == 0


def dense_points(path, spacing: float) -> np.ndarray:
    """The path's waypoints plus points at most ``spacing`` apart along every segment."""
    path = np.asarray(path, dtype=float)
    if not spacing > 0:
        raise ValueError(f"spacing must be > 0, got {spacing!r}")
    if len(path) < 2:
        return path.copy()
    pts = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing)))
        t = (np.arange(1, n + 1) / n)[:, None]
        pts.append(a + t * (b - a))
    return np.vstack(pts)


def segments_valid(path, motion: MotionValidator) -> np.ndarray:
    """Bool (len(path) - 1,): the motion validator's verdict on each segment, in one batched query."""
    path = np.asarray(path, dtype=float)
    if len(path) < 2:
        return np.ones(0, dtype=bool)
    return np.asarray(motion.check_motions(path[:-1], path[1:]), dtype=bool)


def check_path(path, validity: StateValidityChecker, motion: MotionValidator | None = None,
               *, spacing: float = 0.01) -> PathCheck:
    """Re-check a path: each segment with ``motion`` (if given), dense points with ``validity``.

    The queries are counted by the checkers as usual; callers that measure a
    planner's checks should re-check after reading them.
    """
    path = np.asarray(path, dtype=float)
    if path.ndim != 2 or len(path) == 0:
        raise ValueError("path must be a non-empty (N, d) array")
    rejected = () if motion is None else tuple(int(k) for k in np.nonzero(~segments_valid(path, motion))[0])
    pts = dense_points(path, spacing)
    ok = np.asarray(validity.is_valid(pts), dtype=bool)
    return PathCheck(segments=len(path) - 1, rejected_segments=rejected, points=len(pts),
                     invalid_points=int((~ok).sum()))
