import numpy as np
from pydrake.systems.analysis import Simulator

from ptm_drake.geometry import ObstacleSet, Sphere
from ptm_drake.sensors import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, SensorField, sensed_map_update
from systems.sensor_map import SensorMapSystem


def _grid():
    return OccupancyGrid(np.zeros(2), 1.0, (20, 10), np.ones((20, 10), dtype=bool))


def test_sensed_map_update_keeps_dead_zones():
    prev = np.full((2, 2), UNKNOWN, dtype=np.int8)
    covered = np.array([[True, False], [True, False]])
    occ = np.array([[True, True], [False, True]])
    out = sensed_map_update(prev, covered, occ)
    assert out.tolist() == [[OCCUPIED, UNKNOWN], [FREE, UNKNOWN]]


def test_sensor_map_system_sees_only_what_is_covered():
    sensors = SensorField([[5.0, 5.0]], [4.0])  # covers the left part of the 20 x 10 map
    dut = SensorMapSystem(sensors=sensors, grid=_grid(), period=0.1)
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    seen_ball = Sphere((5.0, 5.0), 1.5)      # inside the coverage
    hidden_ball = Sphere((15.0, 5.0), 1.5)   # in the dead zone
    dut.GetInputPort("obstacles").FixValue(context, ObstacleSet(2, [seen_ball, hidden_ball]))
    simulator.AdvanceTo(0.05)  # the update at t = 0 has run
    m = dut.GetOutputPort("occupancy_map").Eval(context)
    assert m[5, 5] == OCCUPIED and m[5, 8] == FREE  # cell (5.5, 8.5) is covered and free
    assert m[15, 5] == UNKNOWN                        # the hidden ball is never seen
    assert set(np.unique(m[~dut.covered])) == {UNKNOWN}
    # The seen obstacle moves away: its cells turn free, the dead zone stays unknown.
    dut.GetInputPort("obstacles").FixValue(context, ObstacleSet(2, [Sphere((5.0, 20.0), 1.0), hidden_ball]))
    simulator.AdvanceTo(0.15)
    m2 = dut.GetOutputPort("occupancy_map").Eval(context)
    assert m2[5, 5] == FREE and m2[15, 5] == UNKNOWN
