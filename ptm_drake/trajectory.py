"""A timed differential-drive (DDR) base trajectory along a planar curve (pure numpy).

:class:`BaseTrajectory` turns a planar curve, given as points (N, 2) (a
planner's polyline or the dense samples of a refined spline), into a
reference ``(x, y, theta, v, omega)`` of time that a differential-drive base
can follow:

* **Geometry.** The points are joined by straight segments; at each interior
  vertex with turning angle Delta the corner is replaced by a circular fillet
  tangent to both segments, whose distance from the vertex is at most
  ``max_deviation`` (tangent length c = min(l_prev / 2, l_next / 2,
  max_deviation / tan(|Delta| / 4)), radius c / tan(|Delta| / 2)). The curve
  is G1 (lines and arcs), arc-length parametrised, with exact heading
  theta(s) = the tangent direction and piecewise-constant curvature kappa(s).
  A vertex with ``max_deviation == 0`` (exact polyline following) or a turn
  of nearly pi becomes a *spin*: the base stops and turns in place.
* **Non-holonomic by construction.** The velocity is v (cos theta, sin theta)
  everywhere: the base moves along its heading, never sideways.
* **Speed profile.** Forward/backward passes over a grid in s (spacing at
  most ``ds``, plus every piece boundary) give the largest speed with
  |dv/dt| <= a_max and, pointwise, v <= :meth:`DdrLimits.speed_cap` (v_max,
  v^2 |kappa| <= a_lat_max, v |kappa| <= omega_max and the wheel speeds
  |v| (1 + |kappa| L / 2) <= r * wheel_speed_max); v^2 is linear in s between
  grid nodes (constant acceleration), so the limits hold exactly, not only at
  the nodes. It starts at ``start_speed`` (clipped to what the limits allow)
  and ends at rest. Spins run at the constant rate :attr:`DdrLimits.spin_rate`.
* **Start heading.** The curve starts along its first segment. When
  ``start_heading`` is given and differs from it by more than
  ``heading_tolerance``, the trajectory begins with a spin from
  ``start_heading`` to the tangent, and then starts from rest (the requested
  ``start_speed`` cannot be honoured: a DDR cannot move off its heading;
  :attr:`BaseTrajectory.start_speed` reports the speed actually used). The
  spline refinement (systems/spline_refinement.py) constrains the refined
  curve's start tangent to the start heading, so this only happens for an
  unrefined polyline.

theta is continuous (unwrapped), starting near ``start_heading`` when given.

This module also defines :class:`SurfaceQuery`, the obstacle interface of
the spline refinement, so obstacle representations in ``ptm_drake`` (e.g.
the occupancy-grid distance field) can implement it without pydrake.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

__all__ = ["DdrLimits", "BaseTrajectory", "DelayedTrajectory", "ReversedTrajectory", "SurfaceQuery"]


class SurfaceQuery(Protocol):
    """Obstacle features near points, for linearised clearance constraints.

    ``query(points)`` with points (N, d) returns ``(distances (N, M),
    surface_points (N, M, d), outward_normals (N, M, d))``: for each point and
    each of the M obstacle features (M may be 0; e.g. one per obstacle of an
    ObstacleSet, or M = 1 for a grid: the nearest occupied cell) the distance
    from the point to the feature's real (uninflated) surface, the closest
    surface point o and the unit outward normal n there, so that the
    half-plane n . (p - o) >= d keeps p at distance >= d from that feature
    (exactly for convex features). Distances are 0 (or negative) inside.
    """

    def __call__(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return value


@dataclass(frozen=True)
class DdrLimits:
    """Kinematic limits of a differential-drive base (SI units)."""

    v_max: float = 0.8
    """Largest forward speed, m/s."""
    a_max: float = 0.5
    """Largest tangential acceleration/deceleration, m/s^2."""
    a_lat_max: float = 0.5
    """Largest lateral (centripetal) acceleration v^2 |kappa|, m/s^2."""
    omega_max: float = 1.5
    """Largest yaw rate, rad/s."""
    wheel_speed_max: float = 10.0
    """Largest wheel spin rate, rad/s."""
    wheel_radius: float = 0.10
    """m."""
    track_width: float = 0.45
    """Distance between the wheel centres L, m."""

    def __post_init__(self):
        for name in ("v_max", "a_max", "a_lat_max", "omega_max", "wheel_speed_max", "wheel_radius", "track_width"):
            _positive(name, getattr(self, name))

    @property
    def spin_rate(self) -> float:
        """Yaw rate of a turn in place: omega_max, or less when the wheels limit it."""
        return min(self.omega_max, self.wheel_radius * self.wheel_speed_max / (0.5 * self.track_width))

    def speed_cap(self, kappa) -> np.ndarray:
        """Largest speed on a curve of curvature ``kappa`` (vectorised)."""
        k = np.abs(np.asarray(kappa, dtype=float))
        with np.errstate(divide="ignore"):
            cap = np.minimum(self.v_max, np.sqrt(self.a_lat_max / k))
            cap = np.minimum(cap, self.omega_max / k)
        wheel = self.wheel_radius * self.wheel_speed_max / (1.0 + 0.5 * self.track_width * k)
        return np.minimum(cap, wheel)

    def wheel_speeds(self, v, omega) -> tuple[np.ndarray, np.ndarray]:
        """Left and right wheel spin rates (rad/s) for body speed v and yaw rate omega."""
        v = np.asarray(v, dtype=float)
        omega = np.asarray(omega, dtype=float)
        half = 0.5 * self.track_width
        return (v - half * omega) / self.wheel_radius, (v + half * omega) / self.wheel_radius


def _wrap(a):
    return (np.asarray(a, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def _checked_trajectory_arguments(points, limits, start_speed, start_heading, max_deviation, heading_tolerance,
                                  ds):
    """(points array, start_speed, max_deviation, heading_tolerance, ds), or a ValueError naming the argument."""
    if not isinstance(limits, DdrLimits):
        raise ValueError(f"limits must be a DdrLimits, got {type(limits).__name__}")
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 1:
        raise ValueError(f"points must be an (N >= 1, 2) array, got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite")
    start_speed = float(start_speed)
    if not math.isfinite(start_speed) or start_speed < 0.0:
        raise ValueError(f"start_speed must be finite and >= 0, got {start_speed!r}")
    if start_heading is not None and not math.isfinite(float(start_heading)):
        raise ValueError(f"start_heading must be finite or None, got {start_heading!r}")
    max_deviation = float(max_deviation)
    if not math.isfinite(max_deviation) or max_deviation < 0.0:
        raise ValueError(f"max_deviation must be finite and >= 0, got {max_deviation!r}")
    heading_tolerance = float(heading_tolerance)
    if not heading_tolerance >= 0.0:
        raise ValueError(f"heading_tolerance must be >= 0, got {heading_tolerance!r}")
    return pts, start_speed, max_deviation, heading_tolerance, _positive("ds", ds)


def _fillet_tangents(ell, delta, n_points: int, max_deviation: float):
    """Fillet tangent lengths c at the vertices (0 at the ends) and the vertices that turn in place
    (a turn where no fillet fits within ``max_deviation`` of the corner)."""
    c = np.zeros(n_points)
    spin_at = np.zeros(n_points, dtype=bool)
    if len(ell) >= 2:
        d = np.abs(delta)
        turn = d >= 1e-12
        cj = np.zeros(len(d))
        if max_deviation > 0.0:
            ok = turn & (d < np.pi - 1e-3)
            with np.errstate(divide="ignore"):
                cj = np.where(ok, np.minimum(np.minimum(0.5 * ell[:-1], 0.5 * ell[1:]),
                                             max_deviation / np.tan(0.25 * np.maximum(d, 1e-300))), 0.0)
        spin_at[1:-1] = turn & (cj < 1e-9)
        c[1:-1] = np.where(turn & (cj >= 1e-9), cj, 0.0)
    return c, spin_at


def _nearest_nodes(node_s: np.ndarray, s) -> np.ndarray:
    """Index of the node nearest to each s. A spin lies on a piece boundary, which is a node, but
    its s (a running sum over all pieces) and the node's (the piece's start) can differ by
    rounding: the nearest node, not the next one, is the boundary."""
    s = np.asarray(s, dtype=float)
    if not s.size:
        return np.zeros(0, dtype=int)
    right = np.minimum(np.searchsorted(node_s, s), len(node_s) - 1)
    left = np.maximum(right - 1, 0)
    return np.where(np.abs(node_s[left] - s) < np.abs(node_s[right] - s), left, right)


class BaseTrajectory:
    """Timed DDR reference along the G1 curve through ``points`` (see the module docstring).

    ``at(t)`` is vectorised over t and holds the final pose with v = omega = 0
    after :attr:`duration`.
    """

    def __init__(self, points, limits: DdrLimits, *, start_speed: float = 0.0, start_heading: float | None = None,
                 max_deviation: float = 0.01, heading_tolerance: float = 0.05, ds: float = 0.05):
        pts, start_speed, max_deviation, heading_tolerance, ds = _checked_trajectory_arguments(
            points, limits, start_speed, start_heading, max_deviation, heading_tolerance, ds)
        self.limits = limits
        self.curve_points = pts.copy()
        self.max_deviation = max_deviation
        # Drop repeated points.
        keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9])
        q = pts[keep]
        seg = np.diff(q, axis=0)
        raw = np.arctan2(seg[:, 1], seg[:, 0])
        ref = float(start_heading) if start_heading is not None else (float(raw[0]) if len(raw) else 0.0)
        if len(raw):  # unwrap, the first heading relative to the start heading
            phi = (ref + _wrap(raw[0] - ref)) + np.concatenate([[0.0], np.cumsum(_wrap(np.diff(raw)))])
        else:
            phi = np.zeros(0)
        s_end, spin_at = self._build_pieces(q, seg, phi, max_deviation)
        # Spins: (s, theta_from, theta_to); at the start, then at vertices (after the line of segment j - 1).
        spins: list[tuple[float, float, float]] = []
        heading0 = float(phi[0]) if len(phi) else ref
        if start_heading is not None and abs(heading0 - ref) > heading_tolerance:
            spins.append((0.0, ref, heading0))
            start_speed = 0.0
        for j in np.nonzero(spin_at)[0]:
            spins.append((float(s_end[2 * (j - 1)]), float(phi[j - 1]), float(phi[j])))
        self._end_xy = q[-1].copy()
        self._end_theta = float(phi[-1]) if len(phi) else ref
        node_s, step_piece, spin_nodes, v = self._speed_profile(spins, start_speed, ds)
        self._build_timing(node_s, step_piece, spin_nodes, v, spins)

    def _build_pieces(self, q, seg, phi, max_deviation: float):
        """The curve's pieces (lines and fillet arcs, the empty ones dropped) into the piece tables;
        returns (s at the end of every line and arc piece, empty ones included; vertices that spin)."""
        ell = np.linalg.norm(seg, axis=1)
        unit = seg / np.maximum(ell, 1e-300)[:, None]
        delta = np.diff(phi)  # turning angle at interior vertex j = 1 .. n - 2 (delta[j - 1])
        n_seg = len(seg)
        c, spin_at = _fillet_tangents(ell, delta, len(q), max_deviation)
        # Pieces, interleaved: line of segment i, then the fillet arc at vertex i + 1.
        line_len = ell - c[:-1] - c[1:]
        line_xy = q[:-1] + c[:-1, None] * unit
        arc_len = np.zeros(n_seg)
        arc_k = np.zeros(n_seg)
        if n_seg >= 2:
            cv = c[1:-1]
            fil = cv > 0.0
            with np.errstate(divide="ignore", invalid="ignore"):
                radius = np.where(fil, cv / np.tan(0.5 * np.abs(delta)), 0.0)
            arc_len[:-1] = np.where(fil, radius * np.abs(delta), 0.0)
            arc_k[:-1] = np.where(fil, delta / np.where(fil, arc_len[:-1], 1.0), 0.0)
        arc_xy = q[1:] - c[1:, None] * unit
        all_len = np.maximum(np.column_stack([line_len, arc_len]).reshape(-1), 0.0)
        all_xy = np.stack([line_xy, arc_xy], axis=1).reshape(-1, 2)
        all_k = np.column_stack([np.zeros(n_seg), arc_k]).reshape(-1)
        s_end = np.cumsum(all_len)  # s at the end of each (possibly empty) piece
        real = all_len > 1e-12
        self._len = all_len[real]
        self._s0 = (s_end - all_len)[real]
        self._xy = all_xy[real].reshape(-1, 2)
        self._th = np.repeat(phi, 2)[real]
        self._k = all_k[real]
        self.length = float(s_end[-1]) if len(s_end) else 0.0
        return s_end, spin_at

    def _speed_profile(self, spins, start_speed: float, ds: float):
        """Grid nodes in s (every piece in >= 2 steps of <= ds, so a middle node has v > 0), the
        piece of each step, the node of each spin, and the node speeds (forward-backward pass)."""
        limits = self.limits
        n_steps = np.maximum(2, np.ceil(self._len / ds).astype(int)) if len(self._len) else np.zeros(0, dtype=int)
        step_piece = np.repeat(np.arange(len(self._len)), n_steps)
        first = np.concatenate([[0], np.cumsum(n_steps)[:-1]]) if len(n_steps) else np.zeros(0, dtype=int)
        local = np.arange(len(step_piece)) - np.repeat(first, n_steps)
        node_s = np.concatenate([self._s0[step_piece] + self._len[step_piece] * local / n_steps[step_piece],
                                 [self.length]])
        step_cap = limits.speed_cap(self._k)[step_piece]
        cap = np.empty(len(node_s))
        cap[:-1] = step_cap
        if len(step_cap) > 1:
            cap[1:-1] = np.minimum(cap[1:-1], step_cap[:-1])
        cap[-1] = 0.0  # end at rest
        spin_nodes = _nearest_nodes(node_s, [sp[0] for sp in spins])
        cap[spin_nodes] = 0.0
        v = cap.tolist()
        v[0] = min(start_speed, v[0])
        two_a_ds = (2.0 * limits.a_max * np.diff(node_s)).tolist()
        sqrt = math.sqrt
        for k in range(len(two_a_ds)):
            v[k + 1] = min(v[k + 1], sqrt(v[k] * v[k] + two_a_ds[k]))
        for k in range(len(two_a_ds) - 1, -1, -1):
            v[k] = min(v[k], sqrt(v[k + 1] * v[k + 1] + two_a_ds[k]))
        v = np.array(v)
        self.start_speed = float(v[0])
        return node_s, step_piece, spin_nodes, v

    def _build_timing(self, node_s, step_piece, spin_nodes, v, spins) -> None:
        """The time intervals: one move per grid step, spins at their nodes (before the move from there)."""
        dsn = np.diff(node_s)
        vk, vn = v[:-1], v[1:]
        n_move = len(dsn)
        rate = self.limits.spin_rate
        sp_th0 = np.array([sp[1] for sp in spins], dtype=float)
        sp_dth = np.array([sp[2] - sp[1] for sp in spins], dtype=float)
        turning = np.abs(sp_dth) > 1e-12
        sp_nodes, sp_th0, sp_dth = spin_nodes[turning], sp_th0[turning], sp_dth[turning]
        key = np.concatenate([2 * np.arange(n_move) + 1, 2 * sp_nodes])
        order = np.argsort(key, kind="stable")
        with np.errstate(divide="ignore", invalid="ignore"):
            move_dur = 2.0 * dsn / (vk + vn)  # vk + vn > 0: inner nodes of a piece have v > 0
            acc = (vn * vn - vk * vk) / (2.0 * dsn)
        self._kind = np.concatenate([np.zeros(n_move, dtype=int), np.ones(len(sp_nodes), dtype=int)])[order]
        dur = np.concatenate([move_dur, np.abs(sp_dth) / rate])[order]
        self._i_s0 = np.concatenate([node_s[:-1], node_s[sp_nodes]])[order]
        self._i_v0 = np.concatenate([vk, np.zeros(len(sp_nodes))])[order]
        self._i_acc = np.concatenate([acc, np.zeros(len(sp_nodes))])[order]
        self._i_piece = np.concatenate([step_piece, np.full(len(sp_nodes), -1)])[order]
        self._i_th0 = np.concatenate([np.zeros(n_move), sp_th0])[order]
        self._i_rate = np.concatenate([np.zeros(n_move), np.copysign(rate, sp_dth)])[order]
        self._t0 = np.concatenate([[0.0], np.cumsum(dur)[:-1]]) if len(dur) else np.zeros(0)
        self._dur = dur
        self.duration = float(dur.sum())
        self._node_s = node_s
        self._node_v = v
        self.spins = len(spins)

    # ------------------------------------------------------------------ geometry
    def pose_at_s(self, s):
        """(x, y, theta, kappa) at arc length(s) s (vectorised; clipped to [0, length])."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        if not len(self._s0):
            shape = s.shape
            return (np.full(shape, self._end_xy[0]), np.full(shape, self._end_xy[1]),
                    np.full(shape, self._end_theta), np.zeros(shape))
        p = np.clip(np.searchsorted(self._s0, s, side="right") - 1, 0, len(self._s0) - 1)
        return self._pose_in_piece(p, s)

    def _pose_in_piece(self, p, s):
        sigma = np.clip(s - self._s0[p], 0.0, self._len[p])
        k = self._k[p]
        th0 = self._th[p]
        half = 0.5 * k * sigma
        chord = sigma * np.sinc(half / np.pi)  # |p(s) - p0| on the arc, exact also for k = 0
        x = self._xy[p, 0] + chord * np.cos(th0 + half)
        y = self._xy[p, 1] + chord * np.sin(th0 + half)
        return x, y, th0 + k * sigma, k

    # ------------------------------------------------------------------ timing
    def _locate(self, t):
        t = np.asarray(t, dtype=float)
        i = np.clip(np.searchsorted(self._t0, t, side="right") - 1, 0, len(self._t0) - 1)
        tau = np.clip(t - self._t0[i], 0.0, self._dur[i])
        return t, i, tau

    def s_at(self, t) -> np.ndarray:
        """Arc length reached at time(s) t."""
        if not len(self._t0):
            return np.zeros(np.shape(t))
        t, i, tau = self._locate(t)
        s = self._i_s0[i] + self._i_v0[i] * tau + 0.5 * self._i_acc[i] * tau * tau
        s_next = np.where(i + 1 < len(self._t0), self._i_s0[np.minimum(i + 1, len(self._t0) - 1)], self.length)
        s = np.minimum(s, np.where(self._kind[i] == 0, s_next, self._i_s0[i]))
        return np.where(t >= self.duration, self.length, s)

    def __deepcopy__(self, memo):
        # Immutable once built (the scalar tables are a deterministic cache), so
        # copies - Drake copies abstract state at every unrestricted update - share it.
        return self

    def at_scalar(self, t: float) -> tuple[float, float, float, float, float]:
        """:meth:`at` for one time, in plain Python floats.

        A controller asks for the reference at every control period; the
        vectorised :meth:`at` costs ~0.4 ms per scalar call in numpy overhead,
        this ~20 us. Tests check that the two agree."""
        if not hasattr(self, "_scalar"):
            self._scalar = (list(self._t0), list(self._dur), list(self._i_s0), list(self._i_v0),
                            list(self._i_acc), list(self._kind), list(self._i_piece), list(self._i_th0),
                            list(self._i_rate), list(self._s0), list(self._len), list(self._k), list(self._th),
                            [tuple(r) for r in self._xy])
        t0, dur, i_s0, i_v0, i_acc, kind, i_piece, i_th0, i_rate, s0, ln, kk, th, xy = self._scalar
        t = float(t)
        if not t0:
            x, y, h, _ = self._pose_scalar(0.0)
            return x, y, h, 0.0, 0.0
        if t >= self.duration:
            return float(self._end_xy[0]), float(self._end_xy[1]), float(self._end_theta), 0.0, 0.0
        n = len(t0)
        i = min(max(bisect.bisect_right(t0, t) - 1, 0), n - 1)
        tau = min(max(t - t0[i], 0.0), dur[i])
        s = i_s0[i] + i_v0[i] * tau + 0.5 * i_acc[i] * tau * tau
        s_next = i_s0[i + 1] if i + 1 < n else self.length
        s = min(s, s_next if kind[i] == 0 else i_s0[i])
        if kind[i] == 0:
            if s0:
                x, y, h, k = self._piece_scalar(i_piece[i], s)
            else:
                x, y, h, k = float(self._end_xy[0]), float(self._end_xy[1]), 0.0, 0.0
            v = max(i_v0[i] + i_acc[i] * tau, 0.0)
            return x, y, h, v, v * k
        x, y, _, _ = self._pose_scalar(s)
        return x, y, i_th0[i] + i_rate[i] * tau, 0.0, i_rate[i]

    def _pose_scalar(self, s: float):
        s0 = self._scalar[9] if hasattr(self, "_scalar") else list(self._s0)
        s = min(max(float(s), 0.0), self.length)
        if not s0:
            return float(self._end_xy[0]), float(self._end_xy[1]), float(self._end_theta), 0.0
        p = min(max(bisect.bisect_right(s0, s) - 1, 0), len(s0) - 1)
        return self._piece_scalar(p, s)

    def _piece_scalar(self, p: int, s: float):
        _, _, _, _, _, _, _, _, _, s0, ln, kk, th, xy = self._scalar
        sigma = min(max(s - s0[p], 0.0), ln[p])
        k, th0 = kk[p], th[p]
        half = 0.5 * k * sigma
        chord = sigma * (math.sin(half) / half if half != 0.0 else 1.0)
        return (xy[p][0] + chord * math.cos(th0 + half), xy[p][1] + chord * math.sin(th0 + half),
                th0 + k * sigma, k)

    def at(self, t):
        """(x, y, theta, v, omega) at time(s) t; the final pose at rest after the end."""
        t_arr = np.asarray(t, dtype=float)
        if not len(self._t0):
            x, y, th, _ = self.pose_at_s(np.zeros(t_arr.shape))
            z = np.zeros(t_arr.shape)
            return x, y, th, z, z.copy()
        t_arr, i, tau = self._locate(t_arr)
        s = self.s_at(t_arr)
        move = self._kind[i] == 0
        piece = np.where(move, self._i_piece[i], 0)
        if len(self._s0):
            x, y, th, k = self._pose_in_piece(piece, s)
            xs, ys, _, _ = self.pose_at_s(s)  # the position during spins
            x, y = np.where(move, x, xs), np.where(move, y, ys)
        else:
            x = np.full(t_arr.shape, self._end_xy[0])
            y = np.full(t_arr.shape, self._end_xy[1])
            th = np.zeros(t_arr.shape)
            k = np.zeros(t_arr.shape)
        v = np.where(move, np.maximum(self._i_v0[i] + self._i_acc[i] * tau, 0.0), 0.0)
        omega = np.where(move, v * k, self._i_rate[i])
        th = np.where(move, th, self._i_th0[i] + self._i_rate[i] * tau)
        done = t_arr >= self.duration
        x = np.where(done, self._end_xy[0], x)
        y = np.where(done, self._end_xy[1], y)
        th = np.where(done, self._end_theta, th)
        v = np.where(done, 0.0, v)
        omega = np.where(done, 0.0, omega)
        return x, y, th, v, omega

    def points_after(self, t: float, spacing: float) -> np.ndarray:
        """The rest of the path from the position at time t to the end, (M >= 1, 2), points <= spacing apart.

        Piece boundaries (line/arc joints) are always included.
        """
        return self.sample(spacing, s_from=float(self.s_at(float(t))))[1]

    def sample(self, spacing: float, s_from: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Arc lengths (M,) and points (M, 2) from ``s_from`` to the end, <= ``spacing`` apart, joints included."""
        spacing = _positive("spacing", spacing)
        s_now = min(max(float(s_from), 0.0), self.length)
        n = max(1, int(math.ceil((self.length - s_now) / spacing)))
        grid = s_now + (self.length - s_now) * np.arange(n + 1) / n
        joints = self._s0[(self._s0 > s_now) & (self._s0 < self.length)]
        grid = np.unique(np.concatenate([grid, joints]))
        x, y, _, _ = self.pose_at_s(grid)
        return grid, np.column_stack([x, y])

    @property
    def max_curvature(self) -> float:
        """Largest |curvature| of the planar curve (its pieces are lines and circular arcs; 1/m)."""
        return float(np.abs(self._k).max(initial=0.0))

    def limit_maxima(self) -> dict[str, float]:
        """Exact maxima over the trajectory of |v|, |omega|, |a_tan|, a_lat and the wheel spin rates."""
        lim = self.limits
        move = self._kind == 0
        v0 = self._i_v0[move]
        v1 = np.maximum(v0 + self._i_acc[move] * self._dur[move], 0.0)
        vmax = np.maximum(v0, v1)
        k = np.abs(self._k[self._i_piece[move]]) if move.any() else np.zeros(0)
        half = 0.5 * lim.track_width
        wheel = np.concatenate([vmax * (1.0 + half * k), np.abs(self._i_rate[~move]) * half]) / lim.wheel_radius
        omega = np.concatenate([vmax * k, np.abs(self._i_rate[~move])])
        return {
            "v": float(vmax.max(initial=0.0)),
            "omega": float(omega.max(initial=0.0)),
            "a_tan": float(np.abs(self._i_acc[move]).max(initial=0.0)),
            "a_lat": float((vmax * vmax * k).max(initial=0.0)),
            "wheel_speed": float(wheel.max(initial=0.0)),
        }

    def within_limits(self, rtol: float = 1e-9) -> bool:
        """Whether :meth:`limit_maxima` respects :attr:`limits` (up to ``rtol``)."""
        m, lim = self.limit_maxima(), self.limits
        bounds = {"v": lim.v_max, "omega": lim.omega_max, "a_tan": lim.a_max, "a_lat": lim.a_lat_max,
                  "wheel_speed": lim.wheel_speed_max}
        return all(m[key] <= bounds[key] * (1.0 + rtol) + 1e-12 for key in bounds)


class DelayedTrajectory:
    """``trajectory`` started ``delay`` seconds late: the base stands at its start pose, at
    rest, until then. The path is the trajectory's, only the timing changes (a
    path-velocity decomposition's wait: the robot lets a moving obstacle pass before it
    drives the path). Geometry queries (:meth:`sample`, :attr:`length`, ...) are the
    trajectory's; time queries are shifted."""

    def __init__(self, trajectory: BaseTrajectory, delay: float):
        if not (math.isfinite(delay) and delay >= 0):
            raise ValueError(f"delay must be a finite number >= 0, got {delay!r}")
        self.trajectory = trajectory
        self.delay = float(delay)
        self.duration = self.delay + trajectory.duration

    def __deepcopy__(self, memo):
        return self  # immutable, as BaseTrajectory

    def __getattr__(self, name):
        if name == "trajectory":  # not set yet (copy/pickle): no recursion through __getattr__
            raise AttributeError(name)
        return getattr(self.trajectory, name)

    def s_at(self, t) -> np.ndarray:
        return self.trajectory.s_at(np.maximum(np.asarray(t, dtype=float) - self.delay, 0.0))

    def at(self, t):
        t = np.asarray(t, dtype=float)
        x, y, th, v, omega = self.trajectory.at(np.maximum(t - self.delay, 0.0))
        waiting = t < self.delay
        return x, y, th, np.where(waiting, 0.0, v), np.where(waiting, 0.0, omega)

    def at_scalar(self, t: float) -> tuple[float, float, float, float, float]:
        t = float(t)
        if t < self.delay:
            x, y, th, _, _ = self.trajectory.at_scalar(0.0)
            return x, y, th, 0.0, 0.0
        return self.trajectory.at_scalar(t - self.delay)

    def points_after(self, t: float, spacing: float) -> np.ndarray:
        return self.trajectory.points_after(max(float(t) - self.delay, 0.0), spacing)


class ReversedTrajectory:
    """The base backing along ``points`` (N >= 2; the first is where it stands or, moving, where
    it brakes from): the curve and timing of a :class:`BaseTrajectory` for a base whose heading
    were ``start_heading + pi``, with the heading turned back by pi and v negated (omega is the
    same: the heading turns alike). ``start_speed`` is the base's speed along its heading: a
    base moving forward (> 0) first brakes to a stand along its heading (the braking distance
    v^2 / (2 a_max), a BaseTrajectory of its own), then backs from there to the second point
    and on; one already backing (< 0) backs on from that speed. A DDR backs away as it drives forward; a yield that needs the
    base behind it gets there without a spin of up to pi first (a spin at the default limits
    takes about 2 s). Arc length runs along the braking and then the backing."""

    def __init__(self, points, limits: DdrLimits, *, start_heading: float, start_speed: float = 0.0,
                 max_deviation: float = 0.0):
        heading, speed = float(start_heading), float(start_speed)
        if not math.isfinite(heading):
            raise ValueError(f"start_heading must be finite, got {start_heading!r}")
        if not math.isfinite(speed):
            raise ValueError(f"start_speed must be finite, got {start_speed!r}")
        pts = np.array(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ValueError(f"points must be (N >= 2, 2), got shape {pts.shape}")
        self.braking = None
        speed = min(max(speed, -limits.v_max), limits.v_max)
        if speed > 1e-9:
            stop = pts[0] + speed * speed / (2.0 * limits.a_max) * np.array([math.cos(heading), math.sin(heading)])
            self.braking = BaseTrajectory(np.vstack([pts[0], stop]), limits, start_speed=speed, start_heading=heading,
                                          max_deviation=0.0)
            pts = np.vstack([stop, pts[1:]])  # backing from where it stands, straight to the next point
        self.backing = BaseTrajectory(pts, limits, start_speed=max(-speed, 0.0), start_heading=heading + math.pi,
                                      max_deviation=max_deviation)
        self._t_brake = 0.0 if self.braking is None else self.braking.duration
        self._s_brake = 0.0 if self.braking is None else self.braking.length
        self.duration = self._t_brake + self.backing.duration
        self.length = self._s_brake + self.backing.length
        self.limits = limits
        self.start_speed = speed
        self.curve_points = pts if self.braking is None else np.vstack([self.braking.curve_points[:1], pts])

    def __deepcopy__(self, memo):
        return self  # immutable, as BaseTrajectory

    @property
    def max_curvature(self) -> float:
        return max(self.backing.max_curvature, 0.0 if self.braking is None else self.braking.max_curvature)

    def s_at(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        back = self._s_brake + self.backing.s_at(np.maximum(t - self._t_brake, 0.0))
        if self.braking is None:
            return back
        return np.where(t < self._t_brake, self.braking.s_at(np.minimum(t, self._t_brake)), back)

    def at(self, t):
        t = np.asarray(t, dtype=float)
        x, y, th, v, omega = self.backing.at(np.maximum(t - self._t_brake, 0.0))
        out = (x, y, th - math.pi, -v, omega)
        if self.braking is None:
            return out
        first = self.braking.at(np.minimum(t, self._t_brake))
        braking = t < self._t_brake
        return tuple(np.where(braking, a, b) for a, b in zip(first, out))

    def at_scalar(self, t: float) -> tuple[float, float, float, float, float]:
        t = float(t)
        if t < self._t_brake:
            return self.braking.at_scalar(t)
        x, y, th, v, omega = self.backing.at_scalar(t - self._t_brake)
        return x, y, th - math.pi, -v, omega

    def sample(self, spacing: float, s_from: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Arc lengths and points from ``s_from`` to the end (the braking, then the backing)."""
        s_from = float(s_from)
        s_back, p_back = self.backing.sample(spacing, max(s_from - self._s_brake, 0.0))
        if self.braking is None or s_from >= self._s_brake:
            return s_back + self._s_brake, p_back
        s_first, p_first = self.braking.sample(spacing, s_from)
        return (np.concatenate([s_first, s_back[1:] + self._s_brake]), np.vstack([p_first, p_back[1:]]))

    def points_after(self, t: float, spacing: float) -> np.ndarray:
        return self.sample(spacing, s_from=float(self.s_at(float(t))))[1]
