import numpy as np
from pydrake.systems.analysis import Simulator

from ptm_drake.geometry import ObstacleSet, Sphere
from ptm_drake.sensors import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, SensorField, sensed_map_update
from ptm_drake.systems.sensor_map import SensorMapSystem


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


def test_onboard_sensor_sees_around_the_robot_and_margin_covers_obstacles():
    grid = _grid()
    dut = SensorMapSystem(sensors=SensorField(np.zeros((0, 2)), np.zeros(0)), grid=grid, period=0.1,
                          cell_margin=0.5 * np.sqrt(2.0), onboard_radius=3.0)
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    ball = Sphere((15.3, 5.2), 0.4)  # touches cells whose centres lie outside it
    dut.GetInputPort("obstacles").FixValue(context, ObstacleSet(2, [ball]))
    dut.GetInputPort("sensor_position").FixValue(context, [3.0, 5.0])
    simulator.AdvanceTo(0.05)
    m = dut.GetOutputPort("occupancy_map").Eval(context)
    assert m[15, 5] == UNKNOWN and m[3, 5] == FREE and m[0, 9] == UNKNOWN  # only the disc around the robot
    dut.GetInputPort("sensor_position").FixValue(context, [14.0, 5.0])
    simulator.AdvanceTo(0.15)
    m = dut.GetOutputPort("occupancy_map").Eval(context)
    occupied = np.argwhere(m == OCCUPIED)
    # Every point of the ball lies in an occupied cell (conservative map).
    rng = np.random.default_rng(0)
    pts = np.asarray(ball.center) + ball.radius * np.sqrt(rng.random((500, 1))) * np.stack(
        [np.cos(a := rng.random(500) * 2 * np.pi), np.sin(a)], axis=1)
    cells = {tuple(c) for c in occupied.tolist()}
    assert all(tuple(np.floor(p).astype(int)) in cells for p in pts)
    assert m[3, 5] == FREE  # seen once, kept while in the dead zone


def test_rasterize_obstacles_matches_brute_force():
    from ptm_drake.geometry import Box
    from ptm_drake.sensors import rasterize_obstacles
    rng = np.random.default_rng(1)
    grid = OccupancyGrid(np.array([0.0, 0.0, 0.0]), 0.5, (20, 16, 8), np.ones((20, 16, 8), dtype=bool))
    spheres = [Sphere(tuple(rng.uniform(0, 8, 3)), float(rng.uniform(0.2, 2))) for _ in range(4)]
    boxes = []
    for _ in range(3):
        lo = rng.uniform(-1, 8, 3)
        boxes.append(Box(tuple(lo), tuple(lo + rng.uniform(0.1, 3, 3))))
    obstacles = ObstacleSet(3, spheres, boxes)
    for margin in (0.0, 0.25 * np.sqrt(3)):
        brute = (obstacles.distances(grid.centers()).min(axis=1) <= margin).reshape(grid.shape)
        assert np.array_equal(rasterize_obstacles(obstacles, grid, margin), brute)
