"""Path post-processing: path-marking backtracking and dead-zone simplification.

Both are the paper's sensor-deployment strategies (Theorem 2, Fig. 8 and
Table 2) in our reading (see docs/irpa.md):

* **Path-marking backtracking**: a waypoint seen by a sensor is *marked*;
  from a marked waypoint the path backtracks, i.e. links directly to the
  farthest later waypoint that the motion validator accepts, and the waypoints
  in between are dropped ("backtracked in the final path and not walked").
* **Dead-zone simplification**: a maximal run of waypoints in dead-zone cells
  (no sensor covers them) is replaced by the direct link between the waypoints
  around it, when that link is valid.

:func:`refine` iterates both on the path resampled every ``backtrack_step``
until the length changes by less than ``tolerance`` between rounds (the
paper's iteration error Path_er and its 0.01 threshold).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ptm_drake.problem import path_length
from ptm_drake.space import MotionValidator

__all__ = ["densify", "backtrack_marked", "simplify_dead_zones", "shortcut", "refine"]

Mask = Callable[[np.ndarray], np.ndarray]


def densify(path: np.ndarray, spacing: float) -> np.ndarray:
    """Insert points so consecutive waypoints are at most ``spacing`` apart."""
    path = np.asarray(path, float)
    if len(path) < 2:
        return path.copy()
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing)))
        t = (np.arange(1, n + 1) / n)[:, None]
        out.append(a + t * (b - a))
    return np.vstack(out)


def _farthest_reachable(path: np.ndarray, i: int, motion: MotionValidator) -> int:
    later = path[i + 1:]
    ok = motion.check_motions(np.repeat(path[i][None], len(later), 0), later)
    hits = np.nonzero(ok)[0]
    # The next waypoint is always reachable on a valid path.
    return i + 1 + int(hits[-1]) if hits.size else i + 1


def backtrack_marked(path: np.ndarray, marked: np.ndarray, motion: MotionValidator) -> np.ndarray:
    """From each marked waypoint jump to the farthest directly reachable one."""
    return path[_backtrack_indices(path, marked, motion)]


def shortcut(path: np.ndarray, motion: MotionValidator) -> np.ndarray:
    """Greedy farthest-visible shortcutting from every waypoint."""
    return backtrack_marked(path, np.ones(len(path), dtype=bool), motion)


def simplify_dead_zones(path: np.ndarray, dead: np.ndarray, motion: MotionValidator) -> np.ndarray:
    """Replace runs of dead-zone waypoints by a direct link when it is valid."""
    return path[_dead_zone_indices(path, dead, motion)]


def _dead_zone_indices(path: np.ndarray, dead: np.ndarray, motion: MotionValidator) -> np.ndarray:
    n = len(path)
    keep = np.ones(n, dtype=bool)
    i = 1
    while i < n - 1:
        if not dead[i]:
            i += 1
            continue
        j = i
        while j + 1 < n - 1 and dead[j + 1]:
            j += 1
        if motion.check_motion(path[i - 1], path[j + 1]):
            keep[i:j + 1] = False
        i = j + 1
    return np.nonzero(keep)[0]


def cut_corners(path: np.ndarray, marked: np.ndarray, motion: MotionValidator, fraction: float = 0.5) -> np.ndarray:
    """Replace each marked interior vertex V by two points on its edges.

    V's neighbours U and W give u = V + f (U - V) and w = V + f (W - V); when
    the link u -> w is valid it replaces the corner at V (f halves down to
    1/8 before V is kept). Greedy backtracking only jumps between existing
    waypoints, so alone it stalls at kinks that are not yet tight around an
    obstacle; cutting corners moves the waypoints onto the obstacle boundary.
    """
    if len(path) < 3:
        return path
    out = [path[0]]
    for k in range(1, len(path) - 1):
        v = path[k]
        if not marked[k]:
            out.append(v)
            continue
        u_end, w_end = out[-1], path[k + 1]
        f = fraction
        while f >= 0.125:
            u = v + f * (u_end - v)
            w = v + f * (w_end - v)
            if motion.check_motion(u, w):
                out.extend([u, w])
                break
            f *= 0.5
        else:
            out.append(v)
    out.append(path[-1])
    return np.asarray(out)


def refine(
    path: np.ndarray,
    motion: MotionValidator,
    *,
    covered: Mask | None,
    backtracking: bool = True,
    dead_zone_simplification: bool = True,
    backtrack_step: float = 0.2,
    tolerance: float = 0.01,
    max_rounds: int = 20,
) -> tuple[np.ndarray, list[float]]:
    """Iterate backtracking and dead-zone simplification to a fixed point.

    ``covered(points)`` says which points a sensor sees (None: every point
    counts as covered, so backtracking becomes plain shortcutting and there
    are no dead zones). Returns the path and its length after each round.
    """
    path = np.asarray(path, float)
    lengths = [path_length(path)]
    if not (backtracking or dead_zone_simplification) or len(path) < 3:
        return path, lengths
    for _ in range(max_rounds):
        dense = densify(path, backtrack_step)
        seen = covered(dense) if covered is not None else np.ones(len(dense), dtype=bool)
        if backtracking:
            keep_idx = _backtrack_indices(dense, seen, motion)
            dense, seen = dense[keep_idx], seen[keep_idx]
        if dead_zone_simplification:
            keep_idx = _dead_zone_indices(dense, ~seen, motion)
            dense, seen = dense[keep_idx], seen[keep_idx]
        if backtracking:
            dense = cut_corners(dense, seen, motion)
        new = _drop_collinear(dense)
        lengths.append(path_length(new))
        path = new
        if abs(lengths[-2] - lengths[-1]) < tolerance:
            break
    return path, lengths


def _backtrack_indices(path: np.ndarray, marked: np.ndarray, motion: MotionValidator) -> list[int]:
    keep = [0]
    i = 0
    while i < len(path) - 1:
        i = _farthest_reachable(path, i, motion) if marked[i] else i + 1
        keep.append(i)
    return keep


def _drop_collinear(path: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    """Remove interior waypoints that lie on the segment of their neighbours."""
    if len(path) < 3:
        return path
    a, b, c = path[:-2], path[1:-1], path[2:]
    ab = np.linalg.norm(b - a, axis=1)
    bc = np.linalg.norm(c - b, axis=1)
    ac = np.linalg.norm(c - a, axis=1)
    keep = np.concatenate([[True], ab + bc - ac > eps, [True]])
    return path[keep]
