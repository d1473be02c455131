"""Refine a planner's path into a smooth B-spline with Drake's MathematicalProgram.

The paper smooths its waypoints P_0..P_n into a spline sum_i P_i b_i(t) and
keeps the robot inside the safety set. Our reading: the control points of a
clamped uniform B-spline (``degree`` 3) are the decision variables of a
convex quadratic program, solved repeatedly (sequential convex
programming):

* cost: squared second differences of the control points (smoothness) plus
  ``length_weight`` times squared first differences (a length proxy);
* the end control points are the path's start and end, and every control
  point stays in the bounds (so the curve does, by the convex-hull property);
* the safety-curve constraint, linearised: at each sample point of the
  current curve, each obstacle whose clearance there is below
  ``influence`` contributes the half-plane n . (p(s) - o) >= d_safe +
  ``margin``, where o is the obstacle's closest surface point and n the
  outward normal. The curve at the sample stays outside the extended area
  O'_i, on the side it is already on.

After each solve the curve is sampled densely and checked with the exact
segment validator; the first valid curve is returned. Sampled half-planes
do not constrain the curve between samples, so a curve can fail the check:
then the next round adds the violating samples' constraints (denser), and
after ``max_rounds`` the result says ``valid=False`` and the caller keeps
its polyline.

:func:`refine_base_trajectory` is the same program for a differential-drive
base, on any obstacle representation: obstacles are a
:class:`ptm_drake.trajectory.SurfaceQuery` (defined there, in pure numpy, so
``ptm_drake`` modules such as the occupancy grid can implement it;
:func:`obstacle_set_surface_query` adapts an ObstacleSet) plus a
:class:`ptm_drake.space.MotionValidator` for the dense final check. The
spline is timed over a fixed duration T, so linear constraints on its
derivative control points bound its velocity and acceleration (convex-hull
property), the start tangent can be fixed to the base's heading, and the
result is a :class:`ptm_drake.trajectory.BaseTrajectory` checked densely
(clearance, bounds, the motion validator, the DDR limits) before it is
called refined. See docs/refinement.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import math
import time
from dataclasses import field

import numpy as np
from pydrake.math import BsplineBasis, KnotVectorType
from pydrake.solvers import MathematicalProgram, Solve

from ptm_drake.geometry import ObstacleSet
from ptm_drake.postprocess import densify
from ptm_drake.problem import path_length
from ptm_drake.space import MotionValidator, ObstacleMotionValidator, RealVectorSpace
from ptm_drake.trajectory import BaseTrajectory, DdrLimits, SurfaceQuery

__all__ = [
    "SplineRefinement",
    "refine_path_with_spline",
    "SurfaceQuery",
    "obstacle_set_surface_query",
    "TrajectoryRefinement",
    "refine_base_trajectory",
    "bspline_basis_matrix",
]


@dataclass
class SplineRefinement:
    control_points: np.ndarray  # (K, d)
    samples: np.ndarray          # (S, d) the curve at uniform parameters
    valid: bool
    rounds: int
    length: float


def _closest_surface_points(p: np.ndarray, obstacles: ObstacleSet):
    """For points p (N, d): per obstacle the closest surface point (N, M, d) and the outward normal."""
    pts, normals = [], []
    if len(obstacles.spheres):
        diff = p[:, None, :] - obstacles.centers[None]
        norm = np.linalg.norm(diff, axis=2, keepdims=True)
        unit = np.where(norm > 1e-12, diff / np.maximum(norm, 1e-12), np.eye(p.shape[1])[0])
        pts.append(obstacles.centers[None] + obstacles.radii[None, :, None] * unit)
        normals.append(unit)
    if len(obstacles.boxes):
        lo, hi = obstacles.lowers[None], obstacles.uppers[None]
        q = np.clip(p[:, None, :], lo, hi)
        diff = p[:, None, :] - q
        norm = np.linalg.norm(diff, axis=2, keepdims=True)
        # Inside a box: push out through the nearest face.
        inside = norm[..., 0] <= 1e-12
        if inside.any():
            pp = np.broadcast_to(p[:, None, :], q.shape)
            gaps = np.concatenate([pp - lo, hi - pp], axis=2)  # (N, B, 2d)
            face = np.argmin(gaps, axis=2)
            d = p.shape[1]
            axis, side = face % d, face // d
            n_in = np.zeros_like(diff)
            np.put_along_axis(n_in, axis[..., None], np.where(side == 0, -1.0, 1.0)[..., None], axis=2)
            q_in = pp.copy()
            np.put_along_axis(q_in, axis[..., None],
                              np.where(side == 0, np.take_along_axis(np.broadcast_to(lo, q.shape), axis[..., None], 2)[..., 0],
                                       np.take_along_axis(np.broadcast_to(hi, q.shape), axis[..., None], 2)[..., 0])[..., None],
                              axis=2)
            q = np.where(inside[..., None], q_in, q)
            diff = np.where(inside[..., None], n_in, diff)
            norm = np.where(inside[..., None], 1.0, norm)
        pts.append(q)
        normals.append(diff / np.maximum(norm, 1e-12))
    return np.concatenate(pts, axis=1), np.concatenate(normals, axis=1)


def refine_path_with_spline(path, obstacles: ObstacleSet, *, lower, upper, num_control_points: int = 16,
                            degree: int = 3, samples: int = 200, margin: float = 0.02, influence: float = 1.5,
                            length_weight: float = 0.1, max_rounds: int = 6) -> SplineRefinement:
    """Smooth ``path`` (N, d) into a B-spline that stays outside the extended obstacle areas."""
    path = np.asarray(path, dtype=float)
    if path.ndim != 2 or len(path) < 2:
        raise ValueError("path must be an (N >= 2, d) array")
    dim = path.shape[1]
    k = max(int(num_control_points), degree + 1)
    basis = BsplineBasis(degree + 1, k, KnotVectorType.kClampedUniform, 0.0, 1.0)
    s = np.linspace(0.0, 1.0, samples)
    b = np.array([[basis.EvaluateBasisFunctionI(i, si) for i in range(k)] for si in s])  # (S, K)
    # Start from control points spread along the path by arc length.
    dense = densify(path, path_length(path) / (4 * k) + 1e-9)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    init = np.stack([np.interp(np.linspace(0, arc[-1], k), arc, dense[:, j]) for j in range(dim)], axis=1)
    space = RealVectorSpace(lower, upper)
    motion = ObstacleMotionValidator(space, obstacles)
    active: set[tuple[int, int]] = set()
    current = init
    for rounds in range(1, max_rounds + 1):
        p = b @ current
        if obstacles.count:
            dist = obstacles.distances(p) - obstacles.safe_distance
            rows, cols = np.nonzero(dist < influence)
            active |= set(zip(rows.tolist(), cols.tolist()))
        surf, normal = _closest_surface_points(p, obstacles) if obstacles.count else (None, None)
        prog = MathematicalProgram()
        cp = prog.NewContinuousVariables(k, dim, "P")
        with np.errstate(invalid="ignore"):  # numpy's float checks misfire on symbolic object arrays
            second = cp[2:] - 2 * cp[1:-1] + cp[:-2]
            first = cp[1:] - cp[:-1]
            cost = (second * second).sum() + length_weight * (first * first).sum()
        prog.AddQuadraticCost(cost, is_convex=True)
        for j in range(dim):
            prog.AddLinearEqualityConstraint(cp[0, j] == path[0, j])
            prog.AddLinearEqualityConstraint(cp[-1, j] == path[-1, j])
            prog.AddBoundingBoxConstraint(lower[j], upper[j], cp[:, j])
        if active:
            pairs = np.array(sorted(active))
            n = normal[pairs[:, 0], pairs[:, 1]]  # (A, d)
            # n . (sum_k b_ik P_k - o) >= d_safe + margin, linear in the control points;
            # the variables are cp flattened row-major (index k * dim + j).
            a_mat = (b[pairs[:, 0]][:, :, None] * n[:, None, :]).reshape(len(pairs), k * dim)
            lb = (n * surf[pairs[:, 0], pairs[:, 1]]).sum(axis=1) + obstacles.safe_distance + margin
            prog.AddLinearConstraint(a_mat, lb, np.full(len(pairs), np.inf), cp.flatten())
        result = Solve(prog)
        if not result.is_success():
            break
        current = result.GetSolution(cp)
        curve = b @ current
        fine = densify(curve, 0.05)
        if bool(np.all(motion.check_motions(fine[:-1], fine[1:]))):
            return SplineRefinement(current, curve, True, rounds, path_length(fine))
    curve = b @ current
    return SplineRefinement(current, curve, False, rounds, path_length(densify(curve, 0.05)))


# --------------------------------------------------------------------------- DDR base trajectories


def obstacle_set_surface_query(obstacles: ObstacleSet) -> SurfaceQuery:
    """A :class:`SurfaceQuery` over an ObstacleSet: one feature per obstacle (spheres first, then boxes)."""
    if not isinstance(obstacles, ObstacleSet):
        raise ValueError(f"obstacles must be an ObstacleSet, got {type(obstacles).__name__}")

    def query(points):
        p = np.atleast_2d(np.asarray(points, dtype=float))
        if obstacles.count == 0:
            n, d = p.shape
            return np.zeros((n, 0)), np.zeros((n, 0, d)), np.zeros((n, 0, d))
        surf, normal = _closest_surface_points(p, obstacles)
        return obstacles.distances(p), surf, normal

    return query


def bspline_basis_matrix(knots, degree: int, params) -> np.ndarray:
    """B-spline basis values (len(params), K) by Cox-de Boor, vectorised (K = len(knots) - degree - 1)."""
    t = np.asarray(knots, dtype=float)
    k = len(t) - degree - 1
    u = np.clip(np.asarray(params, dtype=float), t[degree], t[k])[:, None]
    n = ((t[:-1] <= u) & (u < t[1:])).astype(float)
    end = u[:, 0] >= t[k]
    n[end] = 0.0
    n[end, k - 1] = 1.0
    for d in range(1, degree + 1):
        left_den = t[d:-1] - t[:-d - 1]
        right_den = t[d + 1:] - t[1:-d]
        with np.errstate(divide="ignore", invalid="ignore"):
            left = np.where(left_den > 0, (u - t[:-d - 1]) / left_den, 0.0)
            right = np.where(right_den > 0, (t[d + 1:] - u) / right_den, 0.0)
        n = left * n[:, :-1] + right * n[:, 1:]
    return n


@dataclass(frozen=True)
class TrajectoryRefinement:
    """What :func:`refine_base_trajectory` returns.

    ``status`` is "refined" (the spline passed every check), or
    "unrefined_solver_failed" / "unrefined_invalid" (no program solved, or no
    solution passed the dense check): then ``trajectory`` and ``samples`` are
    the unrefined polyline followed exactly (stop and turn in place at its
    corners) and ``control_points`` is empty.
    """

    status: str
    trajectory: BaseTrajectory
    samples: np.ndarray
    """(S, 2) the curve the trajectory follows (the spline's samples, or the polyline)."""
    control_points: np.ndarray
    """(K, 2) of the refined spline, (0, 2) when unrefined."""
    polyline_length: float
    length: float
    """Length of the returned trajectory's curve."""
    min_clearance: float
    """Smallest distance to an obstacle feature along the returned curve (dense samples)."""
    rounds: int
    solve_time_s: float
    message: str
    spline_duration: float = float("nan")
    """The duration T the spline was timed with in the program (nan when unrefined)."""
    lengths: tuple = field(default=())
    """Length of every valid refined curve, round by round (the shortest is returned)."""

    @property
    def refined(self) -> bool:
        return self.status == "refined"


def _polygon_rows(d_mat: np.ndarray, sides: int) -> np.ndarray:
    """Rows u_j (x) D over flattened (K, 2) control points: u_j . (D P)_i for each side j and row i."""
    ang = 2.0 * np.pi * np.arange(sides) / sides
    u = np.column_stack([np.cos(ang), np.sin(ang)])
    return np.concatenate([np.kron(d_mat, u_j[None, :]) for u_j in u], axis=0)


def _dense_check(traj: BaseTrajectory, surface_query, motion_validator, lower, upper, safe_distance, spacing):
    """Clearance, bounds and motion validity along the trajectory's own curve: (ok, min_clearance, s, bad)."""
    s, pts = traj.sample(spacing)
    dist = surface_query(pts)[0]
    clear = dist.min(axis=1) if dist.shape[1] else np.full(len(pts), np.inf)
    bad = (clear < safe_distance) | ~np.all((pts >= lower) & (pts <= upper), axis=1)
    if len(pts) > 1:
        seg_ok = np.asarray(motion_validator.check_motions(pts[:-1], pts[1:]), dtype=bool)
        bad[:-1] |= ~seg_ok
        bad[1:] |= ~seg_ok
    return (not bad.any()), float(clear.min(initial=np.inf)), s, bad


def refine_base_trajectory(path, *, surface_query: SurfaceQuery, motion_validator: MotionValidator, lower, upper,
                           safe_distance: float, limits: DdrLimits, start_heading: float | None = None,
                           start_speed: float = 0.0, control_point_spacing: float = 2.0,
                           num_control_points: int | None = None, degree: int = 3, sample_spacing: float = 0.25,
                           margin: float = 0.02, influence: float = 1.5, length_weight: float = 0.1,
                           time_factor: float = 1.5, time_growth: float = 1.5, max_time_growths: int = 4,
                           start_tangent_min: float = 0.05, polygon_sides: int = 8, max_rounds: int = 8,
                           converge_tol: float = 1e-3, check_spacing: float = 0.02,
                           fillet_deviation: float = 0.005) -> TrajectoryRefinement:
    """Refine a planar ``path`` (N, 2) into a timed DDR trajectory that keeps clearance >= ``safe_distance``.

    The program (one per round of sequential convex programming; details in
    docs/refinement.md): the K control points P of a clamped uniform B-spline
    of ``degree`` over [0, T] minimise sum |P_{i+1} - 2 P_i + P_{i-1}|^2 +
    ``length_weight`` sum |P_{i+1} - P_i|^2 subject to P_0 = path[0],
    P_{K-1} = path[-1], ``lower`` <= P <= ``upper``, the linearised safety
    half-planes n . (p(u_s) - o) >= safe_distance + ``margin`` at the samples
    u_s for every obstacle feature within ``influence`` of the clearance, the
    velocity control points inside the regular ``polygon_sides``-gon inscribed
    in the disc of radius v_max and the acceleration control points inside the
    one of radius min(a_max, a_lat_max) (so the spline timed over T has
    |p'| <= v_max and |p''| <= min(a_max, a_lat_max) everywhere, by the convex
    hull property), and, with ``start_heading`` h, P_1 - P_0 = lam (cos h,
    sin h) with lam >= ``start_tangent_min``. T starts at ``time_factor`` *
    polyline length / v_max and grows by ``time_growth`` when the program is
    infeasible (at most ``max_time_growths`` times).

    Each solution is sampled uniformly in arc length, timed as a
    :class:`BaseTrajectory` (``fillet_deviation``) and checked densely
    (``check_spacing``): clearance >= safe_distance, inside the bounds, every
    segment accepted by ``motion_validator``, the DDR limits, no turn in place
    (so the start heading is honoured). Failing samples join the program's
    samples for the next round; valid curves are re-linearised until the
    length improves by less than ``converge_tol`` (relative) or after
    ``max_rounds``, and the shortest valid one is returned.
    """
    path = np.asarray(path, dtype=float)
    lower, upper, safe_distance = _checked_refinement_arguments(
        path, surface_query, motion_validator, lower, upper, safe_distance, limits, degree,
        control_point_spacing=control_point_spacing, sample_spacing=sample_spacing, time_factor=time_factor,
        check_spacing=check_spacing, time_growth=time_growth, polygon_sides=polygon_sides)
    poly_len = float(path_length(path))
    unrefined = BaseTrajectory(path, limits, start_speed=start_speed, start_heading=start_heading,
                               max_deviation=0.0)

    def fallback(status, rounds, solve_time, message):
        _, clear, _, _ = _dense_check(unrefined, surface_query, motion_validator, lower, upper, safe_distance,
                                      check_spacing)
        return TrajectoryRefinement(status, unrefined, path.copy(), np.zeros((0, 2)), poly_len, unrefined.length,
                                    clear, rounds, solve_time, message)

    if poly_len < 1e-9:
        return fallback("unrefined_invalid", 0, 0.0, "the path has zero length")
    k = int(num_control_points) if num_control_points is not None else \
        int(np.clip(math.ceil(poly_len / control_point_spacing) + degree, degree + 2, 120))
    if k < degree + 1:
        raise ValueError(f"num_control_points must be >= degree + 1 = {degree + 1}, got {k}")
    spline = _SplineProgram.make(k, degree, polygon_sides, length_weight, limits)
    n_samples = max(50, int(math.ceil(poly_len / sample_spacing)))
    params = np.linspace(0.0, 1.0, n_samples)
    basis = spline.basis_at(params)
    current = spline.initial_control_points(path, poly_len)
    duration = time_factor * poly_len / limits.v_max
    growths, rounds, solve_time = 0, 0, 0.0
    active: set[tuple[int, int]] = set()
    best = None  # (length, traj, samples, control points, clearance, T)
    lengths: list[float] = []
    message = ""
    solver_failed = False
    while rounds < max_rounds:
        rounds += 1
        p = basis @ current
        dist, surf, normal = surface_query(p)
        if dist.shape[1]:
            rows, cols = np.nonzero(dist - safe_distance < influence)
            active |= set(zip(rows.tolist(), cols.tolist()))
        safety = _safety_rows(basis, active, surf, normal, safe_distance, margin)
        result, cp, elapsed = spline.solve(path, lower, upper, duration, safety, start_heading, start_tangent_min)
        solve_time += elapsed
        if not result.is_success():
            if growths < max_time_growths:
                growths += 1
                duration *= time_growth
                rounds -= 1  # the same round again, with more time
                continue
            message = (f"round {rounds}: {result.get_solver_id().name()} returned "
                       f"{result.get_solution_result().name} (T = {duration:.3g} s after {growths} increases)")
            solver_failed = True
            break
        current = result.GetSolution(cp)
        curve, curve_u = spline.arc_length_samples(current, path, n_samples, check_spacing)
        traj = BaseTrajectory(curve, limits, start_speed=start_speed, start_heading=start_heading,
                              max_deviation=fillet_deviation)
        ok, clear, s_chk, bad = _dense_check(traj, surface_query, motion_validator, lower, upper, safe_distance,
                                             check_spacing)
        problems = _trajectory_problems(traj, ok, clear, bad)
        if problems:
            message = f"round {rounds}: " + "; ".join(problems)
            if bad.any():  # the failing places join the program's samples
                curve_arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(curve, axis=0), axis=1))])
                params = np.unique(np.concatenate([params, np.interp(s_chk[bad], curve_arc, curve_u)]))
                basis = spline.basis_at(params)
                active = set()  # sample indices changed; rebuilt from the current curve next round
            continue
        lengths.append(traj.length)
        if best is not None and traj.length >= best[0]:
            break
        previous = best[0] if best is not None else None
        best = (traj.length, traj, curve, current.copy(), clear, duration)
        if previous is not None and previous - traj.length < converge_tol * previous:
            break
    if best is None:
        status = "unrefined_solver_failed" if solver_failed else "unrefined_invalid"
        return fallback(status, rounds, solve_time, message or "no valid curve")
    length, traj, curve, ctrl, clear, dur = best
    return TrajectoryRefinement("refined", traj, curve, ctrl, poly_len, length, clear, rounds, solve_time,
                                f"refined in {rounds} round(s); length {poly_len:.4g} -> {length:.4g}",
                                spline_duration=dur, lengths=tuple(lengths))


def _checked_refinement_arguments(path, surface_query, motion_validator, lower, upper, safe_distance, limits,
                                  degree, *, time_growth, polygon_sides, **positive):
    """(lower, upper, safe_distance) as arrays and a float, or a ValueError naming the argument."""
    if path.ndim != 2 or path.shape[1] != 2 or len(path) < 2:
        raise ValueError(f"path must be an (N >= 2, 2) array, got shape {path.shape}")
    if not np.all(np.isfinite(path)):
        raise ValueError("path must be finite")
    if not isinstance(limits, DdrLimits):
        raise ValueError(f"limits must be a DdrLimits, got {type(limits).__name__}")
    if not isinstance(motion_validator, MotionValidator):
        raise ValueError(f"motion_validator must be a ptm_drake.space.MotionValidator, got "
                         f"{type(motion_validator).__name__}")
    if not callable(surface_query):
        raise ValueError("surface_query must be callable: points (N, 2) -> (distances, surface_points, normals)")
    lower = np.asarray(lower, dtype=float).reshape(-1)
    upper = np.asarray(upper, dtype=float).reshape(-1)
    if lower.shape != (2,) or upper.shape != (2,):
        raise ValueError(f"lower and upper must have 2 entries, got {lower.shape} and {upper.shape}")
    safe_distance = float(safe_distance)
    if not math.isfinite(safe_distance) or safe_distance < 0:
        raise ValueError(f"safe_distance must be finite and >= 0, got {safe_distance!r}")
    if degree < 2:
        raise ValueError(f"degree must be >= 2 (acceleration bounds need it), got {degree}")
    for name, value in positive.items():
        if not value > 0:
            raise ValueError(f"{name} must be > 0, got {value!r}")
    if time_growth <= 1.0:
        raise ValueError(f"time_growth must be > 1, got {time_growth!r}")
    if polygon_sides < 3:
        raise ValueError(f"polygon_sides must be >= 3, got {polygon_sides}")
    return lower, upper, safe_distance


def _safety_rows(basis, active, surf, normal, safe_distance, margin):
    """The linearised safety half-planes n . p(u_s) >= n . o + d_safe + margin of the ``active`` (sample, feature)
    pairs, as (A, lb) over the flattened control points; None when no pair is active."""
    if not active:
        return None
    pairs = np.array(sorted(active))
    n = normal[pairs[:, 0], pairs[:, 1]]
    a_mat = (basis[pairs[:, 0]][:, :, None] * n[:, None, :]).reshape(len(pairs), -1)
    return a_mat, (n * surf[pairs[:, 0], pairs[:, 1]]).sum(axis=1) + safe_distance + margin


def _trajectory_problems(traj: BaseTrajectory, ok: bool, clear: float, bad: np.ndarray) -> list[str]:
    """Why a refined trajectory is refused (empty when it passes)."""
    problems = []
    if not ok:
        problems.append(f"{int(bad.sum())} of {len(bad)} dense points invalid (min clearance {clear:.4g})")
    if not traj.within_limits():
        problems.append(f"limits exceeded {traj.limit_maxima()}")
    if traj.spins:
        problems.append(f"{traj.spins} turn(s) in place")
    return problems


@dataclass(frozen=True)
class _SplineProgram:
    """What every round's program shares: the knots, the derivative polygons and the cost."""

    knots: np.ndarray
    degree: int
    vel_rows: np.ndarray
    """Velocity control points (V = Dv P, velocity / T) inside the inscribed polygon: rows over P."""
    acc_rows: np.ndarray
    """The same for the acceleration control points (A = Da P, acceleration / T^2)."""
    shrink: float
    """The inscribed polygon's apothem / radius."""
    hessian: np.ndarray
    """Cost 0.5 x' H x over x = P flattened row-major (index i * 2 + j)."""
    v_max: float
    a_bound: float

    @classmethod
    def make(cls, k: int, degree: int, sides: int, length_weight: float, limits: DdrLimits) -> "_SplineProgram":
        knots = np.array(BsplineBasis(degree + 1, k, KnotVectorType.kClampedUniform, 0.0, 1.0).knots())
        dv = np.zeros((k - 1, k))
        for i in range(k - 1):
            alpha = degree / (knots[i + degree + 1] - knots[i + 1])
            dv[i, i], dv[i, i + 1] = -alpha, alpha
        dd = np.zeros((k - 2, k - 1))
        for i in range(k - 2):
            beta = (degree - 1) / (knots[i + degree + 1] - knots[i + 2])
            dd[i, i], dd[i, i + 1] = -beta, beta
        d2 = np.diff(np.eye(k), n=2, axis=0)
        d1 = np.diff(np.eye(k), n=1, axis=0)
        return cls(knots=knots, degree=degree, vel_rows=_polygon_rows(dv, sides),
                   acc_rows=_polygon_rows(dd @ dv, sides), shrink=math.cos(math.pi / sides),
                   hessian=np.kron(2.0 * (d2.T @ d2 + length_weight * d1.T @ d1), np.eye(2)),
                   v_max=limits.v_max, a_bound=min(limits.a_max, limits.a_lat_max))

    @property
    def k(self) -> int:
        return len(self.knots) - self.degree - 1

    def basis_at(self, params) -> np.ndarray:
        return bspline_basis_matrix(self.knots, self.degree, params)

    def initial_control_points(self, path, poly_len: float) -> np.ndarray:
        """The polyline at the Greville abscissae by arc length (a uniform-speed spline)."""
        k, degree = self.k, self.degree
        dense = densify(path, poly_len / (8 * k) + 1e-9)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
        greville = np.array([self.knots[i + 1:i + degree + 1].mean() for i in range(k)])
        return np.column_stack([np.interp(greville * arc[-1], arc, dense[:, j]) for j in range(2)])

    def solve(self, path, lower, upper, duration: float, safety, start_heading, start_tangent_min):
        """One round's program over [0, ``duration``]: (result, control-point variables, solve seconds)."""
        k = self.k
        prog = MathematicalProgram()
        cp = prog.NewContinuousVariables(k, 2, "P")
        x = cp.flatten()
        prog.AddQuadraticCost(self.hessian, np.zeros(2 * k), x, is_convex=True)
        for j in range(2):
            prog.AddLinearEqualityConstraint(cp[0, j] == path[0, j])
            prog.AddLinearEqualityConstraint(cp[-1, j] == path[-1, j])
        prog.AddBoundingBoxConstraint(np.tile(lower, k), np.tile(upper, k), x)
        prog.AddLinearConstraint(self.vel_rows, np.full(len(self.vel_rows), -np.inf),
                                 np.full(len(self.vel_rows), self.v_max * duration * self.shrink), x)
        prog.AddLinearConstraint(self.acc_rows, np.full(len(self.acc_rows), -np.inf),
                                 np.full(len(self.acc_rows), self.a_bound * duration ** 2 * self.shrink), x)
        if start_heading is not None:
            u = np.array([math.cos(start_heading), math.sin(start_heading)])
            # (P1 - P0) x u = 0 and (P1 - P0) . u >= start_tangent_min.
            prog.AddLinearEqualityConstraint(-u[1] * (cp[1, 0] - cp[0, 0]) + u[0] * (cp[1, 1] - cp[0, 1]) == 0.0)
            prog.AddLinearConstraint(u[0] * (cp[1, 0] - cp[0, 0]) + u[1] * (cp[1, 1] - cp[0, 1]) >= start_tangent_min)
        if safety is not None:
            a_mat, lb = safety
            prog.AddLinearConstraint(a_mat, lb, np.full(len(lb), np.inf), x)
        tic = time.perf_counter()
        result = Solve(prog)
        return result, cp, time.perf_counter() - tic

    def arc_length_samples(self, control_points, path, n_samples: int, spacing: float):
        """The spline sampled uniformly in arc length, ``spacing`` apart, its ends exactly the path's:
        (points, their spline parameters)."""
        fine_u = np.linspace(0.0, 1.0, 20 * n_samples)
        fine = self.basis_at(fine_u) @ control_points
        fine_arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(fine, axis=0), axis=1))])
        m = max(2, int(math.ceil(fine_arc[-1] / spacing)) + 1)
        curve_u = np.interp(np.linspace(0.0, fine_arc[-1], m), fine_arc, fine_u)
        curve = self.basis_at(curve_u) @ control_points
        curve[0], curve[-1] = path[0], path[-1]
        return curve, curve_u
