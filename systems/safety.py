"""LeafSystem for the Markov safety-set monitor.

The algorithm is ``ptm_drake.markov`` (docs/markov.md); this system puts it
in a Drake Diagram, with all state in the Context. (The barrier penalty's
system is :class:`ptm_drake.systems.barrier_torque.BarrierPenaltyTorque`,
on the robot's real geometry; the configuration-space penalty
``ptm_drake.barrier.barrier_penalty`` has no system of its own.) The monitor also gives the safety boundary curve
(ptm_drake.markov.safety_curve) of the robot's predicted next position.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem, NumericParameterIndex, ValueProducer

from ptm_drake.markov import (MarkovSafetyMonitor, MarkovSafetyParams, SafetyCurveParams, equilibrium_error,
                              safety_curve)

__all__ = ["MarkovSafetyMonitorSystem"]


class MarkovSafetyMonitorSystem(LeafSystem):
    """Classifies the robot's clearance every ``period`` seconds (Remark 1),
    estimates the class transition matrix PR online, and gives the safety
    boundary curve of the robot's predicted next position.

    .. pydrake_system::

        name: MarkovSafetyMonitorSystem
        input_ports:
        - clearance
        - position
        - predicted_position
        output_ports:
        - safety_class
        - leave_probability
        - transition_matrix
        - safety_radius
        - equilibrium_error
        - predicted_safe

    ``clearance`` (size 1) is the distance to the nearest obstacle surface.
    ``safety_class`` (size 1) is 0 absolutely stable, 1 relatively stable,
    2 unstable, -1 before the first update; ``leave_probability`` (size 1) is
    PR[class, unstable]; ``transition_matrix`` (size 9) is PR row-major. These
    three are functions of the discrete state alone (the monitor's (10,) count
    vector, ptm_drake.markov.MarkovSafetyMonitor.state), which the periodic
    update fills from ``clearance``: they evaluate with no input connected,
    and a simulation needs ``clearance`` connected.

    The safety boundary curve (ptm_drake.markov.safety_curve, docs/markov.md)
    is computed from the current inputs (direct feedthrough, no state):
    ``position`` and ``predicted_position`` (size ``dim``, 2 or 3) are the
    robot's position p and its predicted next position p_pred;
    ``safety_radius`` (size 1) is R(t) = clip(|p_pred - p| + k_t, 0,
    (c - d_safe) / L) and needs ``clearance``, ``position`` and
    ``predicted_position``; ``equilibrium_error`` (size 1) is k_t and needs
    ``position`` and ``predicted_position`` (without a ``goal`` it is the
    constant 0 and needs nothing); ``predicted_safe`` (size 1) is 1.0 when
    L |p_pred - p| < c - d_safe (the clearance at the prediction is certainly
    above d_safe), else 0.0, and needs all three inputs. Evaluating one of
    these with a needed input unconnected raises Drake's error naming the
    port. ``safety_radius`` and ``predicted_safe`` share one cached
    evaluation of the curve; the ``goal`` is a numeric parameter of the
    Context (default the constructor's).
    """

    def __init__(self, *, params: MarkovSafetyParams = MarkovSafetyParams(), period: float = 0.1,
                 goal=None, dim: int | None = None, curve: SafetyCurveParams = SafetyCurveParams()):
        """``goal`` (size 2 or 3) sets ``dim``; without it ``dim`` (default 2) sizes the position ports."""
        super().__init__()
        if not period > 0:
            raise ValueError("period must be > 0")
        if goal is not None:
            goal = np.asarray(goal, dtype=float)
            if goal.ndim != 1 or goal.size not in (2, 3) or not np.all(np.isfinite(goal)):
                raise ValueError(f"goal must be a finite vector of size 2 or 3, got {goal.tolist()!r}")
            if dim is not None and dim != goal.size:
                raise ValueError(f"dim ({dim}) does not match the goal's size ({goal.size})")
            dim = goal.size
        dim = 2 if dim is None else dim
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim!r}")
        self._params, self._curve_params, self._goal, self._dim = params, curve, goal, int(dim)
        self._clearance = self.DeclareVectorInputPort("clearance", 1)
        self._position = self.DeclareVectorInputPort("position", self._dim)
        self._predicted = self.DeclareVectorInputPort("predicted_position", self._dim)
        initial = MarkovSafetyMonitor(params).state()
        self._state_index = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=period, offset_sec=0.0, update=self._update)
        state_only = {self.discrete_state_ticket(self._state_index)}
        self.DeclareVectorOutputPort("safety_class", 1, self._calc_class, state_only)
        self.DeclareVectorOutputPort("leave_probability", 1, self._calc_leave, state_only)
        self.DeclareVectorOutputPort("transition_matrix", 9, self._calc_matrix, state_only)
        c, p, q = (self.input_port_ticket(port.get_index())
                   for port in (self._clearance, self._position, self._predicted))
        self._goal_index = None
        goal_ticket = set()
        if goal is not None:
            self._goal_index = self.DeclareNumericParameter(BasicVector(goal))
            goal_ticket = {self.numeric_parameter_ticket(NumericParameterIndex(self._goal_index))}
        self._curve_cache = self.DeclareCacheEntry(
            "safety boundary curve",
            ValueProducer(allocate=lambda: AbstractValue.Make(None), calc=self._calc_curve),
            prerequisites_of_calc={c, p, q} | goal_ticket)
        self.DeclareVectorOutputPort("safety_radius", 1, self._calc_radius, {self._curve_cache.ticket()})
        self.DeclareVectorOutputPort("equilibrium_error", 1, self._calc_equilibrium,
                                     {p, q} | goal_ticket if goal is not None else {self.nothing_ticket()})
        self.DeclareVectorOutputPort("predicted_safe", 1, self._calc_safe, {self._curve_cache.ticket()})

    def _monitor(self, context) -> MarkovSafetyMonitor:
        state = context.get_discrete_state(self._state_index).get_value()
        return MarkovSafetyMonitor.from_state(state, self._params)

    def _update(self, context, discrete_state):
        monitor = self._monitor(context)
        monitor.update(float(self._clearance.Eval(context)[0]))
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(monitor.state())
        return EventStatus.Succeeded()

    def _calc_class(self, context, output: BasicVector):
        current = self._monitor(context).current
        output.SetAtIndex(0, -1.0 if current is None else float(current))

    def _calc_leave(self, context, output: BasicVector):
        output.SetAtIndex(0, self._monitor(context).leave_probability())

    def _calc_matrix(self, context, output: BasicVector):
        output.SetFromVector(self._monitor(context).transition_matrix.ravel())

    def _goal_of(self, context):
        """The goal of ``context`` (a numeric parameter), or None."""
        if self._goal_index is None:
            return None
        return np.array(context.get_numeric_parameter(self._goal_index).get_value())

    def _calc_curve(self, context, value):
        value.set_value(safety_curve(self._position.Eval(context), self._predicted.Eval(context),
                                     float(self._clearance.Eval(context)[0]),
                                     safe_distance=self._params.safe_distance, goal=self._goal_of(context),
                                     params=self._curve_params))

    def _calc_radius(self, context, output: BasicVector):
        output.SetAtIndex(0, self._curve_cache.Eval(context).safety_radius)

    def _calc_equilibrium(self, context, output: BasicVector):
        goal = self._goal_of(context)
        k = 0.0 if goal is None else equilibrium_error(
            self._position.Eval(context), self._predicted.Eval(context), goal, self._curve_params)
        output.SetAtIndex(0, k)

    def _calc_safe(self, context, output: BasicVector):
        output.SetAtIndex(0, 1.0 if self._curve_cache.Eval(context).predicted_safe else 0.0)
