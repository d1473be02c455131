"""LeafSystem: the safety governor between the Markov monitor and the robot.

The rule is :mod:`ptm_drake.governor` (docs/markov.md, "The monitor acts").
Why a system of its own and not input ports on the monitor or the planner:
the rule (speed scale, stop-and-replan episodes, the limit scale of the
safety boundary curve) has state of its own (the episode, the stop's end,
the ramp), it is what the ablation switches off as one block, and the
planner only needs three numbers from it; the planner's side is the
trajectory clock that advances at the governed rate
(:class:`~ptm_drake.systems.irpa_planner.IrpaPlannerSystem` with ``clock_period``).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from ptm_drake.governor import GovernorParams, GovernorState, governor_step

__all__ = ["SafetyGovernorSystem"]


class SafetyGovernorSystem(LeafSystem):
    """Turns the monitor's class, leave probability and safety boundary curve into
    the robot's speed scale, a replan request and the limit scale of replans.

    .. pydrake_system::

        name: SafetyGovernorSystem
        input_ports:
        - safety_class
        - leave_probability
        - predicted_safe
        - safety_radius
        - equilibrium_error
        - position
        - predicted_position
        - stop_swept
        output_ports:
        - speed_scale
        - replan_request
        - limit_scale

    The inputs are the outputs of the same names of
    :class:`~ptm_drake.systems.safety.MarkovSafetyMonitorSystem` and that
    monitor's ``position`` and ``predicted_position`` (size ``dim``; their
    distance is the predicted move |p_pred - p|). Every ``period`` seconds
    (first at ``offset``) a discrete update applies
    :func:`ptm_drake.governor.governor_step`; the outputs are that discrete
    state (no direct feedthrough; they evaluate with no input connected):
    ``speed_scale`` (1) is s in [0, 1] (1 at start), ``replan_request`` (1)
    the number of replan requests made (a new request when it grows),
    ``limit_scale`` (1) sigma in [limit_floor, 1] (1 at start). ``stop_check``
    adds the input ``stop_swept`` (1; > 0.5: a moving obstacle's predicted sweep
    covers the robot's position, from
    :class:`~ptm_drake.systems.obstacle_predictor.SweptStopSystem`): the speed
    scale then stays at least ``params.swept_scale``.
    """

    def __init__(self, *, params: GovernorParams = GovernorParams(), period: float = 0.05, offset: float = 0.0,
                 dim: int = 2, stop_check: bool = False):
        super().__init__()
        if not period > 0 or not offset >= 0:
            raise ValueError("period must be > 0 and offset >= 0")
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim!r}")
        self._params = params
        self._class = self.DeclareVectorInputPort("safety_class", 1)
        self._leave = self.DeclareVectorInputPort("leave_probability", 1)
        self._safe = self.DeclareVectorInputPort("predicted_safe", 1)
        self._radius = self.DeclareVectorInputPort("safety_radius", 1)
        self._k = self.DeclareVectorInputPort("equilibrium_error", 1)
        self._position = self.DeclareVectorInputPort("position", dim)
        self._predicted = self.DeclareVectorInputPort("predicted_position", dim)
        # With obstacle prediction: 1 when a moving obstacle's predicted sweep covers the robot's position.
        self._stop_swept = self.DeclareVectorInputPort("stop_swept", 1) if stop_check else None
        self._state_index = self.DeclareDiscreteState(GovernorState().vector())
        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=period, offset_sec=offset, update=self._update)
        ticket = {self.discrete_state_ticket(self._state_index)}
        self.DeclareVectorOutputPort("speed_scale", 1, self._calc_speed, ticket)
        self.DeclareVectorOutputPort("replan_request", 1, self._calc_request, ticket)
        self.DeclareVectorOutputPort("limit_scale", 1, self._calc_limit, ticket)

    def governor_state(self, context) -> GovernorState:
        """The :class:`GovernorState` of ``context``."""
        return GovernorState.from_vector(context.get_discrete_state(self._state_index).get_value())

    def _update(self, context, discrete_state):
        move = float(np.linalg.norm(np.asarray(self._predicted.Eval(context))
                                    - np.asarray(self._position.Eval(context))))
        new = governor_step(
            self.governor_state(context), time=context.get_time(),
            safety_class=int(round(float(self._class.Eval(context)[0]))),
            leave_probability=float(self._leave.Eval(context)[0]),
            predicted_safe=float(self._safe.Eval(context)[0]) > 0.5,
            safety_radius=float(self._radius.Eval(context)[0]),
            equilibrium_error=float(self._k.Eval(context)[0]), move=move, params=self._params,
            stop_swept=self._stop_swept is not None and float(self._stop_swept.Eval(context)[0]) > 0.5)
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(new.vector())
        return EventStatus.Succeeded()

    def _calc_speed(self, context, output: BasicVector):
        output.SetAtIndex(0, self.governor_state(context).speed_scale)

    def _calc_request(self, context, output: BasicVector):
        output.SetAtIndex(0, float(self.governor_state(context).requests))

    def _calc_limit(self, context, output: BasicVector):
        output.SetAtIndex(0, self.governor_state(context).limit_scale)
