"""LeafSystem: the occupancy map as the deployed visual sensors see it."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem, ValueProducer

from ptm_drake.geometry import ObstacleSet
from ptm_drake.sensors import UNKNOWN, OccupancyGrid, SensorField, disc_cells, rasterize_obstacles, sensed_map_update

__all__ = ["SensorMapSystem"]


class _RasterMemo:
    """The value of the sensor map's raster cache entry: the cells the obstacles cover, and a
    memo of each obstacle's cells (static obstacles come back unchanged at every update)."""

    __slots__ = ("inside", "cells")

    def __init__(self, shape):
        self.inside = np.zeros(shape, dtype=bool)
        self.cells: dict = {}


class SensorMapSystem(LeafSystem):
    """Occupancy map seen by the deployed visual sensors (paper, Remark 4).

    .. pydrake_system::

        name: SensorMapSystem
        input_ports:
        - obstacles
        - sensor_position
        output_ports:
        - occupancy_map

    ``obstacles`` is an abstract ``ptm_drake.geometry.ObstacleSet`` (the
    world at the current time, e.g. ``Environment.obstacles_at(t)``). Every
    ``period`` seconds the cells a sensor covers take the observed state:
    OCCUPIED where the cell centre lies within ``cell_margin`` of an obstacle
    (0: the centre is inside; half the cell diagonal: the cell touches it, so
    the occupied cells cover every seen obstacle), FREE otherwise; dead-zone
    cells keep their last state, UNKNOWN (-1) until first seen. The map (an
    int8 numpy array of the grid's shape) is abstract state in the Context;
    ``occupancy_map`` is its state output port (a copy of it, no direct
    feedthrough: only the update reads the inputs). The obstacles' cells are
    a cache entry on ``obstacles`` (with a per-Context memo of each
    obstacle's cells).

    ``onboard_radius`` > 0 adds a sensor carried by the robot (our addition to
    the paper's fixed deployment: a robot that only trusted fixed sensors
    would drive blind through the dead zones); its position is the
    ``sensor_position`` input (the map's dimension; a ground robot in a 3D map
    passes its position at sensor height); without it (``onboard_radius`` 0)
    the system has no ``sensor_position`` port.

    ``prior``, if given, is the map before any sensor has looked (e.g. the
    scenario's static obstacles as OCCUPIED cells, the rest UNKNOWN): the
    sensors then overwrite what they cover, and what they never cover keeps
    its prior state.
    """

    def __init__(self, *, sensors: SensorField, grid: OccupancyGrid, period: float = 0.1,
                 cell_margin: float = 0.0, onboard_radius: float = 0.0, prior: np.ndarray | None = None):
        super().__init__()
        if not period > 0:
            raise ValueError("period must be > 0")
        if cell_margin < 0 or onboard_radius < 0:
            raise ValueError("cell_margin and onboard_radius must be >= 0")
        self._grid = grid
        self._margin = float(cell_margin)
        self._onboard_radius = float(onboard_radius)
        self._covered = sensors.covered(grid.centers()).reshape(grid.shape)
        dim = len(grid.shape)
        self._obstacles = self.DeclareAbstractInputPort("obstacles", AbstractValue.Make(ObstacleSet(dim)))
        self._position = (self.DeclareVectorInputPort("sensor_position", dim)
                          if self._onboard_radius > 0 else None)
        initial = np.full(grid.shape, UNKNOWN, dtype=np.int8)
        if prior is not None:  # what the robot knows before any sensor sees the map
            prior = np.asarray(prior)
            if prior.shape != tuple(grid.shape) or not np.isin(prior, (UNKNOWN, 0, 1)).all():
                raise ValueError(f"prior must be an int8 map of the grid's shape {tuple(grid.shape)} holding "
                                 f"UNKNOWN/FREE/OCCUPIED, got shape {prior.shape}")
            initial = prior.astype(np.int8)
        self._map_index = self.DeclareAbstractState(AbstractValue.Make(initial))
        self._raster = self.DeclareCacheEntry(
            "cells covered by the obstacles",
            ValueProducer(allocate=lambda: AbstractValue.Make(_RasterMemo(grid.shape)), calc=self._calc_raster),
            prerequisites_of_calc={self.input_port_ticket(self._obstacles.get_index())})
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_sec=period, offset_sec=0.0, update=self._update)
        self.DeclareStateOutputPort("occupancy_map", self._map_index)

    @property
    def grid(self) -> OccupancyGrid:
        return self._grid

    @property
    def covered(self) -> np.ndarray:
        """Bool grid of the cells some fixed sensor covers (False: dead zone)."""
        return self._covered.copy()

    def _update(self, context, state):
        previous = context.get_abstract_state(self._map_index).get_value()
        covered = self._covered
        if self._position is not None:
            covered = covered | disc_cells(self._grid, np.asarray(self._position.Eval(context)), self._onboard_radius)
        inside = self._raster.Eval(context).inside
        state.get_mutable_abstract_state(self._map_index).set_value(sensed_map_update(previous, covered, inside))
        return EventStatus.Succeeded()

    def _calc_raster(self, context, value):
        memo: _RasterMemo = value.get_mutable_value()
        memo.inside = self._rasterize(self._obstacles.Eval(context), memo.cells)

    def _rasterize(self, obstacles: ObstacleSet, cache: dict) -> np.ndarray:
        """:func:`rasterize_obstacles`, one obstacle at a time, memoised per obstacle in ``cache``.

        Static obstacles come back unchanged at every update: their cells are
        computed once (a cache of pure results, not state; bounded)."""
        out = np.zeros(self._grid.shape, dtype=bool)
        for shape in (*obstacles.spheres, *obstacles.boxes):
            cells = cache.get(shape)
            if cells is None:
                if len(cache) > 4096:
                    cache.clear()
                single = ObstacleSet(len(self._grid.shape), [shape] if hasattr(shape, "radius") else [],
                                     [] if hasattr(shape, "radius") else [shape])
                cells = np.flatnonzero(rasterize_obstacles(single, self._grid, self._margin))
                cache[shape] = cells
            out.ravel()[cells] = True
        return out
