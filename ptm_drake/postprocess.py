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
paper's iteration error Path_er and its 0.01 threshold). Given a path whose
segments the motion validator accepts, it returns one too: a round whose
result holds a segment the validator rejects is dropped, and refinement
stops with the previous round's path.

With an :class:`~ptm_drake.space.ObstacleMotionValidator` on compiled kernels (the toy
worlds) a round runs in compiled code (``refine_densify`` and ``refine_links`` of
``ptm_drake/_postprocess_loops.pxi``): the same path with fewer segment tests (see
:func:`refine`). Any other validator (Drake's collision checker, a subclass) runs the
numpy route below, which is the reference.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ptm_drake.geometry import _geometry_kernels
from ptm_drake.problem import path_length
from ptm_drake.space import MotionValidator, ObstacleMotionValidator

__all__ = ["densify", "backtrack_marked", "simplify_dead_zones", "shortcut", "refine"]

Mask = Callable[[np.ndarray], np.ndarray]

MAX_REFINE_POINTS = 2048
"""Most points a refinement round resamples the path into: past ``MAX_REFINE_POINTS x
backtrack_step`` of path the spacing grows (a map written in millimetres would otherwise
resample a 60 m path into 300,000 points every round)."""


EXPENSIVE_MIN_GAIN = 0.02
"""Least relative gain of a refinement round that makes another round worth it with an
expensive validator. On the robot (IRPA, seeds 0-7, CPU medians) a threshold of 0.02 instead
of 0.005 keeps about two rounds instead of three: paper-2d base 248 -> 203 ms per solve (path
55.42 -> 55.50), paper-3d base 159 -> 165 ms (noise; 27.50 -> 27.54), all joints 187 -> 127 ms
(14.24 -> 14.32); one round only would give 146 ms and 56.55 on paper-2d (docs/drake.md)."""


CORNER_FRACTIONS = (0.5, 0.25, 0.125, 0.0625, 0.03125)
"""The fractions of its edges at which :func:`cut_corners` tries to cut a corner, largest first."""

COMPILED = True
"""Switch for tests and measurements: False refines on the numpy route whatever the validator."""


def _compiled_loop(motion: MotionValidator):
    """A MotionLoop for ``motion`` when a round may run compiled, else None: exactly an
    ObstacleMotionValidator on compiled kernels of its dimension (as the planners' compiled
    loops decide, ptm_drake.planners.compiled.motion_loop). ``COMPILED`` alone switches it:
    ``compiled.ENABLED`` switches the search loops, whose runs with and without it are
    compared check for check after the same post-processing."""
    if not COMPILED or type(motion) is not ObstacleMotionValidator:
        return None
    if not hasattr(_geometry_kernels, "refine_links"):
        return None  # a build from before the compiled post-processing
    kernels = motion.obstacles._kernels
    if kernels is None or kernels.dim != motion.space.dim:
        return None
    return _geometry_kernels.MotionLoop(kernels, motion.space.lower, motion.space.upper)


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


def _farthest_valid(origin: np.ndarray, targets: np.ndarray, motion: MotionValidator) -> int | None:
    """Index of the farthest-indexed target whose link from ``origin`` is valid, or None.

    A cheap validator answers all links in one batched query. An expensive one
    (``motion.expensive``) is asked for the first valid link farthest first
    (``motion.first_valid``): the nearer valid links, each a fully sampled segment, are
    never certified. Both give the same index. (On the robot, paper-2d, base joints, seeds
    0-2, before ``first_valid``: one link per query sampled 13.4k-22.5k configurations per
    solve, 4 per query 15.8k-26.5k, 8 19.1k-29.0k, all at once 20.5k-30.1k: the same paths.)
    """
    n = len(targets)
    if not n:
        return None
    if getattr(motion, "expensive", False):
        k = motion.first_valid(np.repeat(origin[None], n, 0), targets[::-1])
        return None if k is None else n - 1 - k
    hits = np.nonzero(motion.check_motions(np.repeat(origin[None], n, 0), targets))[0]
    return int(hits[-1]) if hits.size else None


def _farthest_reachable(path: np.ndarray, i: int, motion: MotionValidator) -> int:
    k = _farthest_valid(path[i], path[i + 1:], motion)
    # The next waypoint is always reachable on a valid path.
    return i + 1 + k if k is not None else i + 1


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
    inner = dead.copy()
    inner[0] = inner[-1] = False  # the end points always stay
    if not inner.any():
        return np.arange(n)
    # Maximal runs [s, e] of dead interior waypoints; their links are independent.
    edges = np.diff(np.concatenate([[0], inner.astype(np.int8), [0]]))
    starts = np.nonzero(edges == 1)[0]
    ends = np.nonzero(edges == -1)[0] - 1
    ok = motion.check_motions(path[starts - 1], path[ends + 1])
    for s_, e_ in zip(starts[ok], ends[ok]):
        keep[s_:e_ + 1] = False
    return np.nonzero(keep)[0]


def cut_corners(path: np.ndarray, marked: np.ndarray, motion: MotionValidator,
                fractions: tuple[float, ...] = CORNER_FRACTIONS, min_gain: float = 0.0) -> np.ndarray:
    """Replace each marked interior corner V by two points on its edges.

    V's neighbours U and W give u = V + f (U - V) and w = V + f (W - V); the
    largest f in ``fractions`` whose link u -> w is valid replaces the corner
    at V, else V stays. Greedy backtracking only jumps between existing
    waypoints, so alone it stalls at kinks that are not yet tight around an
    obstacle; cutting corners moves the waypoints onto the obstacle boundary.
    With f <= 1/2 the new points of neighbouring corners never cross, so all
    corners are cut at once, with one batched motion query.

    With an expensive validator a corner whose best cut (the largest fraction: the others gain
    less) would shorten its two half-edges by less than ``min_gain`` of their length is not
    tried (robot, IRPA, seeds 0-9, min_gain 0.02: 19 % fewer samples on paper-2d base for
    paths 0.2-0.4 % longer; docs/drake.md).
    """
    n = len(path)
    if n < 3:
        return path
    k = np.nonzero(marked[1:-1])[0] + 1
    if not k.size:
        return path
    v, u_end, w_end = path[k], path[k - 1], path[k + 1]
    f = np.asarray(fractions, float)[:, None, None]  # (F, 1, 1)
    u = v[None] + f * (u_end - v)[None]
    w = v[None] + f * (w_end - v)[None]
    dim = path.shape[1]
    if getattr(motion, "expensive", False):
        # Largest fraction first, one link at a time: the same choice, fewer sampled segments.
        first = np.zeros(k.size, dtype=int)
        cut = np.zeros(k.size, dtype=bool)
        half_edges = np.linalg.norm(u[0] - v, axis=1) + np.linalg.norm(w[0] - v, axis=1)
        pays = half_edges - np.linalg.norm(w[0] - u[0], axis=1) >= min_gain * half_edges
        for j in np.flatnonzero(pays):
            fi = motion.first_valid(u[:, j], w[:, j])
            if fi is not None:
                first[j], cut[j] = fi, True
    else:
        ok = motion.check_motions(u.reshape(-1, dim), w.reshape(-1, dim)).reshape(len(fractions), k.size)
        first = np.argmax(ok, axis=0)
        cut = ok.any(axis=0)
    out = []
    j = 0
    for idx in range(n):
        if j < k.size and idx == k[j]:
            if cut[j]:
                out.append(u[first[j], j])
                out.append(w[first[j], j])
            else:
                out.append(path[idx])
            j += 1
        else:
            out.append(path[idx])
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
    max_points: int = MAX_REFINE_POINTS,
    should_stop: Callable[[], bool] | None = None,
    collinear_eps: float = 1e-9,
    min_gain: float | None = None,
) -> tuple[np.ndarray, list[float]]:
    """Iterate backtracking and dead-zone simplification to a fixed point.

    ``covered(points)`` says which points a sensor sees; None means no
    sensors: nothing is marked and everything is a dead zone. Returns the
    path and its length after each round. A round resamples the path every
    ``backtrack_step``, or every length / ``max_points`` when that is longer.
    ``should_stop``, if given, is asked before every round: when it says stop,
    the path of the last finished round is returned (a valid one). ``collinear_eps`` is the
    length by which a waypoint's detour may exceed its neighbours' link for it to be dropped as
    collinear: give it in the scene's units (IRPA passes 1e-9 x the scene's length unit), so a
    map written in millimetres drops the same waypoints as in metres.
    ``min_gain`` stops refining after a round that shortened the path by less than that
    fraction of its length; None: ``EXPENSIVE_MIN_GAIN`` for a validator that declares
    itself ``expensive`` (a round costs it thousands of sampled configurations), else 0
    (``tolerance`` alone decides).

    On both routes the round's final check skips the segments the round itself has just
    found valid (the validator is deterministic: the same answer with fewer checks). On the
    compiled route (an ObstacleMotionValidator on compiled kernels) a round gives the numpy
    route's path with fewer segment tests still, each counted in ``motion_checks``: the
    farthest valid link is searched farthest first and the search ends at the first valid
    one (the numpy route asks all of them in one batch), and the final check ends at the
    first rejected segment.
    """
    if min_gain is None:
        min_gain = EXPENSIVE_MIN_GAIN if getattr(motion, "expensive", False) else 0.0
    path = np.asarray(path, float)
    lengths = [path_length(path)]
    if not (backtracking or dead_zone_simplification) or len(path) < 3:
        return path, lengths
    loop = _compiled_loop(motion)
    for _ in range(max_rounds):
        if should_stop is not None and should_stop():
            break
        spacing = max(float(backtrack_step), lengths[-1] / max(int(max_points), 1))
        if loop is not None:
            new = _compiled_round(loop, path, spacing, covered, motion, backtracking, dead_zone_simplification,
                                  collinear_eps)
        else:
            new = _numpy_round(path, spacing, covered, _AcceptedLinks(motion), backtracking,
                               dead_zone_simplification, collinear_eps, min_gain)
        if new is None:
            break
        lengths.append(path_length(new))
        path = new
        if abs(lengths[-2] - lengths[-1]) < max(tolerance, min_gain * lengths[-2]):
            break
    return path, lengths


def _numpy_round(path, spacing, covered, links: _AcceptedLinks, backtracking, dead_zone_simplification, eps,
                 min_gain=0.0):
    """One round of :func:`refine` on the numpy route: its path, or None when the round is dropped."""
    dense, vertex_idx = _densify_with_vertices(path, spacing)
    seen = covered(dense) if covered is not None else np.zeros(len(dense), dtype=bool)
    if backtracking:
        keep_idx = _backtrack_indices(dense, seen, links, vertex_idx, min_gain)
        dense, seen = dense[keep_idx], seen[keep_idx]
    if dead_zone_simplification:
        keep_idx = _dead_zone_indices(dense, ~seen, links)
        dense, seen = dense[keep_idx], seen[keep_idx]
    if backtracking:
        dense = cut_corners(dense, seen, links, min_gain=min_gain)
    new = _drop_collinear(dense, links, eps)
    # A round's pieces of earlier segments were never asked about as such: a round is kept
    # only when the motion validator accepts every segment of its result.
    return new if links.all_valid(new) else None


class _AcceptedLinks:
    """A motion validator's stand-in for one refinement round that remembers the links it
    accepted, so the round's final check asks only the other segments of its result (as the
    compiled route's does). The validator is deterministic, so the answer, and the path, are
    the same as re-asking them all; each link actually asked is counted by the validator."""

    def __init__(self, motion: MotionValidator):
        self.motion = motion
        self.expensive = getattr(motion, "expensive", False)
        self._accepted: set[bytes] = set()

    def _remember(self, a: np.ndarray, b: np.ndarray) -> None:
        self._accepted.add(np.concatenate([a, b]).tobytes())

    def check_motions(self, a, b) -> np.ndarray:
        a, b = np.atleast_2d(np.asarray(a, float)), np.atleast_2d(np.asarray(b, float))
        ok = np.asarray(self.motion.check_motions(a, b), dtype=bool)
        for k in np.nonzero(ok)[0]:
            self._remember(a[k], b[k])
        return ok

    def check_motion(self, a, b) -> bool:
        ok = bool(self.motion.check_motion(a, b))
        if ok:
            self._remember(np.asarray(a, float).ravel(), np.asarray(b, float).ravel())
        return ok

    def first_valid(self, a, b) -> int | None:
        a, b = np.atleast_2d(np.asarray(a, float)), np.atleast_2d(np.asarray(b, float))
        k = self.motion.first_valid(a, b)
        if k is not None:
            self._remember(a[k], b[k])
        return k

    def all_valid(self, path: np.ndarray) -> bool:
        """Whether the validator accepts every segment of ``path``, asking only the segments
        this round has not accepted already."""
        if len(path) < 2:
            return True
        ends = np.concatenate([path[:-1], path[1:]], axis=1)
        ask = np.array([row.tobytes() not in self._accepted for row in ends], dtype=bool)
        return not ask.any() or bool(np.all(self.motion.check_motions(path[:-1][ask], path[1:][ask])))


def _compiled_round(loop, path, spacing, covered, motion, backtracking, dead_zone_simplification, eps):
    """One round of :func:`refine` in compiled code: its path, or None when the round is dropped."""
    dense, vertex_idx = _geometry_kernels.refine_densify(np.ascontiguousarray(path, dtype=float), spacing)
    seen = covered(dense) if covered is not None else np.zeros(len(dense), dtype=bool)
    seen = np.ascontiguousarray(seen, dtype=bool).view(np.uint8)
    try:
        return _geometry_kernels.refine_links(loop, dense, seen, vertex_idx, backtracking, dead_zone_simplification,
                                              float(eps), np.asarray(CORNER_FRACTIONS, dtype=float))
    finally:
        motion.motion_checks += loop.take_checks()


def _backtrack_indices(path: np.ndarray, marked: np.ndarray, motion: MotionValidator,
                       vertex_idx: np.ndarray | None = None, min_gain: float = 0.0) -> list[int]:
    """Indices kept by backtracking; with ``vertex_idx`` (the resampled path's
    original corners) the farthest reachable point is searched in two stages:
    the farthest reachable corner, then the farthest reachable point on the
    segment after it. That checks a few dozen links per jump instead of every
    later point, and finds the same point unless visibility is lost and
    regained within one segment. ``min_gain``: see :func:`_farthest_reachable_two_stage`."""
    keep = [0]
    i = 0
    n = len(path)
    while i < n - 1:
        if not marked[i]:
            i += 1
        elif vertex_idx is None:
            i = _farthest_reachable(path, i, motion)
        else:
            i = _farthest_reachable_two_stage(path, i, motion, vertex_idx, min_gain)
        keep.append(i)
    return keep


def _farthest_reachable_two_stage(path, i, motion, vertex_idx, min_gain: float = 0.0) -> int:
    """The farthest reachable corner k from point i, then the farthest reachable point on the
    segment after it. With an expensive validator that second stage bisects, and is skipped when
    it cannot pay: any point p of the segment c_k -> c_k+1 shortens the path through c_k by at
    most |i c_k| + |c_k c_k+1| - |i c_k+1| (the triangle inequality), and when that is less than
    ``min_gain`` of the jump |i c_k| (refine's least worthwhile gain, ``EXPENSIVE_MIN_GAIN``)
    the jump ends at c_k (robot, IRPA, seeds 0-9: 13 % fewer samples on paper-2d base, median
    path 55.61 -> 55.56, mean 56.61 -> 56.60; docs/drake.md)."""
    corners = vertex_idx[vertex_idx > i]
    k = _farthest_valid(path[i], path[corners], motion)
    if k is None:
        return i + 1
    best = int(corners[k])
    if k + 1 < len(corners):
        if getattr(motion, "expensive", False):
            o, c, c_next = path[i], path[best], path[int(corners[k + 1])]
            jump = math.dist(o, c)
            if jump + math.dist(c, c_next) - math.dist(o, c_next) < min_gain * jump:
                return best
            # The link to corner k is valid and the one to corner k + 1 is not: bisect the
            # points between them (log2 of their number links instead of up to all of them).
            # The same point as the farthest-first scan unless visibility is lost and regained
            # along this one segment; either way a link the validator accepted.
            lo, hi = best, int(corners[k + 1])
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if motion.check_motion(path[i], path[mid]):
                    lo = mid
                else:
                    hi = mid
            return lo
        cand = np.arange(best + 1, int(corners[k + 1]))
        h = _farthest_valid(path[i], path[cand], motion)
        if h is not None:
            best = int(cand[h])
    return best


def _densify_with_vertices(path: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    counts = [max(1, int(np.ceil(np.linalg.norm(b - a) / spacing))) for a, b in zip(path[:-1], path[1:])]
    vertex_idx = np.concatenate([[0], np.cumsum(counts)]).astype(int)
    return densify(path, spacing), vertex_idx


def _drop_collinear(path: np.ndarray, motion: MotionValidator, eps: float = 1e-9) -> np.ndarray:
    """Remove interior waypoints lying on the segment between their neighbours.

    Sequential, against the last *kept* waypoint: deciding all points at once
    would drop both copies of a duplicated point and skip a corner. "On the
    segment" holds only up to rounding, so each merged link is re-checked and
    the dropped points are restored where it fails.
    """
    if len(path) < 3:
        return path
    pts = path.tolist()  # math.dist on lists is ~20x faster than np.linalg.norm per point
    keep = [0]
    for i in range(1, len(pts) - 1):
        a, b, c = pts[keep[-1]], pts[i], pts[i + 1]
        if math.dist(a, b) + math.dist(b, c) - math.dist(a, c) > eps:
            keep.append(i)
    keep.append(len(path) - 1)
    keep = np.asarray(keep)
    merged = np.nonzero(np.diff(keep) > 1)[0]
    if merged.size:
        ok = motion.check_motions(path[keep[merged]], path[keep[merged + 1]])
        restore = [np.arange(keep[m] + 1, keep[m + 1]) for m in merged[~ok]]
        if restore:
            keep = np.union1d(keep, np.concatenate(restore))
    return path[keep]
