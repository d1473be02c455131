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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.math import BsplineBasis, KnotVectorType
from pydrake.solvers import MathematicalProgram, Solve

from ptm_drake.geometry import ObstacleSet
from ptm_drake.postprocess import densify
from ptm_drake.problem import path_length
from ptm_drake.space import ObstacleMotionValidator, RealVectorSpace

__all__ = ["SplineRefinement", "refine_path_with_spline"]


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
