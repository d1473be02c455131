"""LeafSystems for the Markov safety-set monitor and the barrier penalty torque.

The algorithms are ``ptm_drake.markov`` and ``ptm_drake.barrier``
(docs/markov.md); these systems put them in a Drake Diagram, with all state
in the Context.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from ptm_drake.barrier import barrier_penalty
from ptm_drake.markov import MarkovSafetyMonitor, MarkovSafetyParams

__all__ = ["MarkovSafetyMonitorSystem", "BarrierPenaltySystem"]


class MarkovSafetyMonitorSystem(LeafSystem):
    """Classifies the robot's clearance every ``period`` seconds (Remark 1) and
    estimates the class transition matrix PR online.

    .. pydrake_system::

        name: MarkovSafetyMonitorSystem
        input_ports:
        - clearance
        output_ports:
        - safety_class
        - leave_probability
        - transition_matrix

    ``clearance`` (size 1) is the distance to the nearest obstacle surface.
    ``safety_class`` (size 1) is 0 absolutely stable, 1 relatively stable,
    2 unstable; ``leave_probability`` (size 1) is PR[class, unstable];
    ``transition_matrix`` (size 9) is PR row-major. The discrete state is the
    monitor's (10,) count vector (ptm_drake.markov.MarkovSafetyMonitor.state).
    """

    def __init__(self, *, params: MarkovSafetyParams = MarkovSafetyParams(), period: float = 0.1):
        super().__init__()
        if not period > 0:
            raise ValueError("period must be > 0")
        self._params = params
        self._clearance = self.DeclareVectorInputPort("clearance", 1)
        initial = MarkovSafetyMonitor(params).state()
        self._state_index = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=period, offset_sec=0.0, update=self._update)
        self.DeclareVectorOutputPort("safety_class", 1, self._calc_class)
        self.DeclareVectorOutputPort("leave_probability", 1, self._calc_leave)
        self.DeclareVectorOutputPort("transition_matrix", 9, self._calc_matrix)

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


class BarrierPenaltySystem(LeafSystem):
    """The penalty generalised force P^k grad ch_q(q) of the paper's complex
    obstacle function, for the dynamics M qdd + C qd + G + h + P = tau.

    .. pydrake_system::

        name: BarrierPenaltySystem
        input_ports:
        - configuration
        - obstacle_points
        output_ports:
        - penalty_force

    ``configuration`` (size n) is q; ``obstacle_points`` (size n m) holds m
    obstacle points q_i in the same coordinates, row-major; ``penalty_force``
    (size n) is P(q). Stateless: the output is a pure function of the inputs.
    """

    def __init__(self, *, num_positions: int, num_obstacles: int, safe_distance: float, gain: float):
        super().__init__()
        if num_positions < 1 or num_obstacles < 0:
            raise ValueError("num_positions must be >= 1 and num_obstacles >= 0")
        if not safe_distance > 0 or gain < 0:
            raise ValueError("safe_distance must be > 0 and gain >= 0")
        self._n, self._m = int(num_positions), int(num_obstacles)
        self._d, self._gain = float(safe_distance), float(gain)
        self._q = self.DeclareVectorInputPort("configuration", self._n)
        self._points = self.DeclareVectorInputPort("obstacle_points", max(1, self._n * self._m))
        self.DeclareVectorOutputPort("penalty_force", self._n, self._calc_force)

    def _calc_force(self, context, output: BasicVector):
        q = np.asarray(self._q.Eval(context))
        if self._m == 0:
            output.SetFromVector(np.zeros(self._n))
            return
        points = np.asarray(self._points.Eval(context)).reshape(self._m, self._n)
        output.SetFromVector(barrier_penalty(q, points, self._d, self._gain))
