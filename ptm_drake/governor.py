"""The safety governor: how the Markov monitor's outputs drive the robot (docs/markov.md, "The monitor acts").

Pure numpy; :class:`ptm_drake.systems.governor.SafetyGovernorSystem` keeps
:class:`GovernorState` in a Drake Context and calls :func:`governor_step`.

* **Speed scale s in [0, 1]** (the rate at which the base trajectory's
  parameter advances, so the reference stays one consistent trajectory,
  only slower). With P the leave probability PR[class, unstable]:

  - unstable class (c <= d_safe), or the prediction is not certified in the
    safety set (``predicted_safe`` 0): an *unsafe episode* starts; s = 0
    (stop) and a replan is requested (``replan_request`` counts the
    requests). The stop holds ``stop_hold`` seconds (the planner's check
    period: the replan is made within it); after that, while the episode
    lasts, s = ``escape_scale``: the robot follows the new plan slowly out of
    the unsafe state (stopping for good would leave it in a moving
    obstacle's way). The episode ends at the first safe sample (class not
    unstable and prediction certified); the next unsafe sample starts a new
    one, with a new request.
  - otherwise s = cap(class) * ramp(P): ramp(P) = 1 for P <= ``free_leave``,
    falling linearly to ``min_scale`` at P >= ``stop_leave``; cap is 1 in the
    absolutely stable class (and before the first update), ``relative_scale``
    in the relatively stable class.
  - s falls at once; it rises at most ``ramp_rate`` per second.

* **Limit scale sigma in [limit_floor, 1]** from the safety boundary curve
  (R(t), k_t): the curve's requested reach is u = max(|p_pred - p| + k_t, 0)
  (the circle through the predicted position, widened or narrowed by k_t)
  and R(t) = min(u, free radius) is what the certified ball allows, so
  sigma = R(t) / u = min(1, free radius / u): 1 while the certificate does not
  bind, less when the robot wants to reach farther than its clearance
  certifies. When u is 0 (moving away from the goal by less than -k_t) or
  the robot is at rest (|p_pred - p| < ``rest_move``: the direction of a
  standing robot's move, and so k_t, is noise) nothing is requested and
  sigma = 1. On a replan the planner uses ``v_max * sigma`` as the
  trajectory's speed limit and ``clip(step_max * sigma, step_min,
  step_max)`` as IRPA's adaptive-step bound (:func:`scaled_limits`,
  :func:`scaled_step_max`), and it plans again (reason
  ``"restore_limits"``) once sigma is back at 1, so a slow plan made near an
  obstacle does not stay slow along its whole length.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ptm_drake.markov import ABSOLUTELY_STABLE, RELATIVELY_STABLE, UNSTABLE
from ptm_drake.trajectory import DdrLimits

__all__ = ["GovernorParams", "GovernorState", "leave_scale", "curve_scale", "governor_step", "scaled_limits",
           "scaled_step_max"]


@dataclass(frozen=True)
class GovernorParams:
    """The governor's rule (module docstring); defaults are ours, not the paper's."""

    free_leave: float = 0.1
    """Leave probability at or below which the speed is not reduced."""
    stop_leave: float = 0.7
    """Leave probability at or above which the speed is ``min_scale``."""
    min_scale: float = 0.2
    """Smallest speed scale outside an unsafe episode."""
    relative_scale: float = 0.7
    """Speed cap in the relatively stable class (between the critical function and the safety set's boundary)."""
    escape_scale: float = 0.3
    """Speed scale after the stop of an unsafe episode, while it lasts (following the replanned path)."""
    stop_hold: float = 0.25
    """Seconds the robot stays stopped at the start of an unsafe episode (at least the planner's period)."""
    ramp_rate: float = 1.0
    """Largest increase of the speed scale per second (decreases are immediate)."""
    limit_floor: float = 0.3
    """Smallest limit scale sigma (the speed limit and IRPA's step bound of a replan)."""
    rest_move: float = 1e-3
    """A predicted move shorter than this (m) is the robot at rest: sigma = 1."""
    swept_scale: float = 1.0
    """Least speed scale while a moving obstacle's predicted sweep covers the robot's position
    (the ``stop_swept`` input, with obstacle prediction): stopping or slowing there waits for
    the obstacle to arrive, so the robot follows its plan, which the planner checks against
    the same prediction (a yield out of the sweep when no plan to the goal is clear)."""

    def __post_init__(self):
        for name in ("min_scale", "relative_scale", "escape_scale", "limit_floor", "swept_scale"):
            v = getattr(self, name)
            if not (0.0 <= v <= 1.0):
                raise ValueError(f"GovernorParams.{name} must be in [0, 1], got {v!r}")
        if not (0.0 <= self.free_leave < self.stop_leave <= 1.0):
            raise ValueError("GovernorParams: need 0 <= free_leave < stop_leave <= 1")
        if not (math.isfinite(self.stop_hold) and self.stop_hold >= 0):
            raise ValueError("GovernorParams.stop_hold must be a finite number >= 0")
        if not (self.rest_move >= 0):
            raise ValueError("GovernorParams.rest_move must be >= 0")
        if not (self.ramp_rate > 0):
            raise ValueError("GovernorParams.ramp_rate must be > 0")


@dataclass(frozen=True)
class GovernorState:
    """What the governor keeps between updates (a (6,) vector in a Context: :meth:`vector`)."""

    speed_scale: float = 1.0
    limit_scale: float = 1.0
    requests: int = 0
    """Replan requests made so far (the ``replan_request`` output: the planner replans when it grows)."""
    in_episode: bool = False
    stop_until: float = -math.inf
    last_time: float = math.nan

    def vector(self) -> np.ndarray:
        return np.array([self.speed_scale, self.limit_scale, float(self.requests), float(self.in_episode),
                         self.stop_until, self.last_time])

    @classmethod
    def from_vector(cls, v) -> "GovernorState":
        v = np.asarray(v, dtype=float)
        if v.shape != (6,):
            raise ValueError(f"a governor state is a (6,) vector, got shape {v.shape}")
        return cls(float(v[0]), float(v[1]), int(round(v[2])), bool(v[3] > 0.5), float(v[4]), float(v[5]))


def leave_scale(safety_class: int, leave_probability: float, params: GovernorParams = GovernorParams()) -> float:
    """s outside an unsafe episode: cap(class) * ramp(leave probability) (module docstring)."""
    p = float(leave_probability)
    ramp = 1.0 - (1.0 - params.min_scale) * min(max((p - params.free_leave)
                                                     / (params.stop_leave - params.free_leave), 0.0), 1.0)
    cap = params.relative_scale if int(safety_class) == RELATIVELY_STABLE else 1.0
    return cap * ramp


def curve_scale(safety_radius: float, equilibrium_error: float, move: float,
                params: GovernorParams = GovernorParams()) -> float:
    """sigma = R(t) / max(move + k_t, 0), in [limit_floor, 1]; 1 at rest or when the reach is 0."""
    reach = float(move) + float(equilibrium_error)
    if float(move) < params.rest_move or not reach > 1e-9:
        return 1.0
    return min(max(float(safety_radius) / reach, params.limit_floor), 1.0)


def governor_step(state: GovernorState, *, time: float, safety_class: int, leave_probability: float,
                  predicted_safe: bool, safety_radius: float, equilibrium_error: float, move: float,
                  params: GovernorParams = GovernorParams(), stop_swept: bool = False) -> GovernorState:
    """The governor's state after the monitor's sample at ``time``. ``stop_swept``: a moving
    obstacle's predicted sweep covers the robot's position, so the speed scale is at least
    ``swept_scale`` (no stop there; an unsafe sample still asks for a replan)."""
    unsafe = int(safety_class) == UNSTABLE or not predicted_safe
    requests, in_episode, stop_until = state.requests, state.in_episode, state.stop_until
    if unsafe and not in_episode:  # a new unsafe episode: stop, and ask for a replan
        requests, in_episode, stop_until = requests + 1, True, time + params.stop_hold
    elif not unsafe:
        in_episode = False
    if in_episode:
        target = 0.0 if time < stop_until - 1e-9 else params.escape_scale
    else:
        target = leave_scale(ABSOLUTELY_STABLE if safety_class < 0 else safety_class, leave_probability, params)
    if stop_swept:
        target = max(target, params.swept_scale)
    s = target
    if target > state.speed_scale and math.isfinite(state.last_time) and not stop_swept:
        s = min(target, state.speed_scale + params.ramp_rate * max(time - state.last_time, 0.0))
    sigma = curve_scale(safety_radius, equilibrium_error, move, params)
    return GovernorState(speed_scale=s, limit_scale=sigma, requests=requests, in_episode=in_episode,
                         stop_until=stop_until, last_time=float(time))


def scaled_limits(limits: DdrLimits, sigma: float) -> DdrLimits:
    """The trajectory limits of a replan: ``v_max * sigma`` (the other limits unchanged)."""
    return dataclasses.replace(limits, v_max=limits.v_max * min(max(float(sigma), 1e-3), 1.0))


def scaled_step_max(step_max: float, step_min: float, sigma: float) -> float:
    """IRPA's adaptive-step bound of a replan: clip(step_max * sigma, step_min, step_max)."""
    return min(max(step_max * float(sigma), step_min), step_max)
