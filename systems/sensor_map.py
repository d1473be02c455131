"""LeafSystem: the occupancy map as the deployed visual sensors see it."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem

from ptm_drake.geometry import ObstacleSet
from ptm_drake.sensors import UNKNOWN, OccupancyGrid, SensorField, sensed_map_update

__all__ = ["SensorMapSystem"]


class SensorMapSystem(LeafSystem):
    """Occupancy map seen by the deployed visual sensors (paper, Remark 4).

    .. pydrake_system::

        name: SensorMapSystem
        input_ports:
        - obstacles
        output_ports:
        - occupancy_map

    ``obstacles`` is an abstract ``ptm_drake.geometry.ObstacleSet`` (the
    world at the current time, e.g. ``Environment.obstacles_at(t)``). Every
    ``period`` seconds the cells whose centres a sensor covers take the
    observed state (OCCUPIED where the centre lies inside an obstacle, FREE
    otherwise); dead-zone cells keep their last state, UNKNOWN (-1) until
    first seen. The map (an int8 numpy array of the grid's shape) is abstract
    state in the Context; ``occupancy_map`` outputs a copy of it.
    """

    def __init__(self, *, sensors: SensorField, grid: OccupancyGrid, period: float = 0.1):
        super().__init__()
        if not period > 0:
            raise ValueError("period must be > 0")
        self._grid = grid
        centers = grid.centers()
        self._centers = centers
        self._covered = sensors.covered(centers).reshape(grid.shape)
        self._obstacles = self.DeclareAbstractInputPort("obstacles", AbstractValue.Make(ObstacleSet(len(grid.shape))))
        self._map_index = self.DeclareAbstractState(AbstractValue.Make(np.full(grid.shape, UNKNOWN, dtype=np.int8)))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_sec=period, offset_sec=0.0, update=self._update)
        self.DeclareAbstractOutputPort(
            "occupancy_map", lambda: AbstractValue.Make(np.full(grid.shape, UNKNOWN, dtype=np.int8)), self._calc_map)

    @property
    def covered(self) -> np.ndarray:
        """Bool grid of the cells some sensor covers (False: dead zone)."""
        return self._covered.copy()

    def _update(self, context, state):
        obstacles: ObstacleSet = self._obstacles.Eval(context)
        previous = context.get_abstract_state(self._map_index).get_value()
        inside = np.zeros(self._grid.shape, dtype=bool)
        if obstacles.count:
            inside = (obstacles.distances(self._centers).min(axis=1) <= 0.0).reshape(self._grid.shape)
        state.get_mutable_abstract_state(self._map_index).set_value(
            sensed_map_update(previous, self._covered, inside))
        return EventStatus.Succeeded()

    def _calc_map(self, context, output):
        output.set_value(context.get_abstract_state(self._map_index).get_value().copy())
