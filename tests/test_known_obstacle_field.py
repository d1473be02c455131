"""KnownObstacleField: the map's cells with the known obstacles' exact footprints in place of
their rasterized cells; against brute force, and in the planner's problem."""

import numpy as np
import pytest

from ptm_drake.geometry import Box, ObstacleSet, Sphere
from ptm_drake.occupancy import (
    GridMotionValidator,
    KnownObstacleField,
    OccupancyDistanceField,
    first_blocked_index,
    footprint_obstacles,
    make_grid_problem,
)
from ptm_drake.sensors import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, rasterize_obstacles
from ptm_drake.space import RealVectorSpace

H = 0.25
SHAPE = (40, 24)
CAP = 3.0


def _scene(unknown=UNKNOWN):
    grid = OccupancyGrid(np.zeros(2), H, SHAPE, np.ones(SHAPE, dtype=bool))
    known = ObstacleSet(2, [Sphere((3.0, 3.0), 0.7)], [Box((5.1, 1.13), (6.37, 4.02)), Box((2.2, 4.5), (2.6, 5.9))])
    cells = rasterize_obstacles(known, grid, 0.5 * H * np.sqrt(2.0))
    occ = np.where(cells, OCCUPIED, unknown).astype(np.int8)
    occ[30:32, 10:14] = OCCUPIED  # a sensed obstacle nobody knew
    return grid, known, cells, occ


def _reference(points, grid, known, cells, occ, cap=CAP):
    rest = OccupancyDistanceField(np.where(cells, FREE, occ).astype(np.int8), grid, max_distance=CAP)
    return np.minimum(np.minimum(rest.distance(points), np.maximum(known.clearance(points), 0.0)), cap)


def test_distance_is_the_nearer_of_the_other_cells_and_the_exact_known_obstacles():
    grid, known, cells, occ = _scene()
    field = KnownObstacleField(occ, grid, known=known, known_cells=cells, max_distance=CAP)
    plain = OccupancyDistanceField(occ, grid, max_distance=CAP)
    rng = np.random.default_rng(0)
    p = rng.uniform([0.0, 0.0], [10.0, 6.0], size=(4000, 2))
    reference = _reference(p, grid, known, cells, occ)
    np.testing.assert_allclose(field.distance(p), reference, atol=1e-12)
    np.testing.assert_allclose(field.distance(p, cap=1.0), np.minimum(reference, 1.0), atol=1e-12)
    assert np.all(field.fast_lower_bound(p) <= field.distance(p) + 1e-12)
    # The rasterized cells reach beyond the obstacles: the exact field is never nearer, often farther.
    assert np.all(field.distance(p) >= plain.distance(p) - 1e-12)
    assert np.mean(field.distance(p) > plain.distance(p) + 0.05) > 0.1
    assert field.distance(np.array([[3.0, 3.0], [5.5, 2.0]])).tolist() == [0.0, 0.0]  # inside is 0


def test_surface_query_gives_the_nearest_point_and_outward_normal_of_either_part():
    grid, known, cells, occ = _scene()
    field = KnownObstacleField(occ, grid, known=known, known_cells=cells, max_distance=CAP)
    rng = np.random.default_rng(1)
    p = rng.uniform([0.0, 0.0], [10.0, 6.0], size=(3000, 2))
    d, surface, normal = field.surface_query(p)
    reference = _reference(p, grid, known, cells, occ)
    np.testing.assert_allclose(d[:, 0], reference, atol=1e-12)
    outside = (reference > 0) & (reference < CAP - 1e-9)
    gap = p - surface[:, 0]
    np.testing.assert_allclose(np.linalg.norm(gap, axis=1)[outside], reference[outside], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(normal[:, 0], axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(normal[outside, 0], gap[outside] / reference[outside, None], atol=1e-9)
    # Inside a known box: the nearest face, and the normal out through it.
    d, surface, normal = field.surface_query(np.array([[5.2, 2.0]]))
    assert d[0, 0] == 0.0
    np.testing.assert_allclose(surface[0, 0], [5.1, 2.0])
    np.testing.assert_allclose(normal[0, 0], [-1.0, 0.0])


@pytest.mark.parametrize("unknown", [UNKNOWN, FREE])
def test_segments_are_checked_exactly_against_both_parts(unknown):
    grid, known, cells, occ = _scene(unknown)
    field = KnownObstacleField(occ, grid, known=known, known_cells=cells, max_distance=CAP)
    rng = np.random.default_rng(2)
    a = rng.uniform([0.0, 0.0], [10.0, 6.0], size=(3000, 2))
    b = np.clip(a + rng.normal(size=a.shape), [0.0, 0.0], [10.0, 6.0])
    inflation = 0.5
    verdicts = GridMotionValidator(field, RealVectorSpace([0.0, 0.0], [10.0, 6.0]), inflation=inflation).check_motions(a, b)
    t = np.linspace(0.0, 1.0, 400)[:, None, None]
    dense = (_reference(((1 - t) * a[None] + t * b[None]).reshape(-1, 2), grid, known, cells, occ)
             .reshape(400, -1) > inflation).all(axis=0)
    assert not np.any(verdicts & ~dense)  # never accepts a segment a dense check blocks
    assert np.mean(verdicts == dense) > 0.995  # and rejects only those grazing between samples
    assert verdicts.sum() > 300 and (~verdicts).sum() > 300
    short = np.linalg.norm(b - a, axis=1) < 0.5
    np.testing.assert_array_equal(field.segments_clear(a[short], b[short], inflation), verdicts[short])
    assert first_blocked_index(np.array([[1.0, 1.0], [1.0, 5.5], [4.5, 5.5]]), field, inflation) == 2


def test_a_passage_the_cells_close_is_open_with_the_exact_obstacles():
    """Two boxes 1.6 m apart leave a corridor for a robot needing 0.7 m on each side; their
    cells (every cell within half a diagonal of a box) close it; the grid problem with the
    known obstacles, in both checkers, finds the corridor and agrees with the field."""
    grid = OccupancyGrid(np.zeros(2), H, SHAPE, np.ones(SHAPE, dtype=bool))
    known = ObstacleSet(2, [], [Box((4.0, 0.0), (5.0, 2.2)), Box((4.0, 3.8), (5.0, 6.0))])
    cells = rasterize_obstacles(known, grid, 0.5 * H * np.sqrt(2.0))
    occ = np.where(cells, OCCUPIED, UNKNOWN).astype(np.int8)
    kwargs = dict(start=(1.0, 3.0), goal=(9.0, 3.0), inflation=0.7)
    closed = make_grid_problem(occ, grid, **kwargs)
    assert not closed.motion.check_motions(np.array([[1.0, 3.0]]), np.array([[9.0, 3.0]]))[0]
    for checker in ("field", "boxes"):
        problem = make_grid_problem(occ, grid, checker=checker, known=known, known_cells=cells, **kwargs)
        assert problem.motion.check_motions(np.array([[1.0, 3.0]]), np.array([[9.0, 3.0]]))[0]
        assert not problem.motion.check_motions(np.array([[1.0, 2.5]]), np.array([[9.0, 2.5]]))[0]
        assert not problem.validity.is_valid(np.array([[4.5, 2.85]]))[0]
        assert problem.validity.is_valid(np.array([[4.5, 2.95]]))[0]
    with pytest.raises(ValueError, match="known and known_cells go together"):
        make_grid_problem(occ, grid, known=known, **kwargs)
    with pytest.raises(ValueError, match="known_cells must have the map's shape"):
        KnownObstacleField(occ, grid, known=known, known_cells=cells[:-1])


def test_footprint_obstacles_keeps_what_meets_the_height_band():
    obstacles = ObstacleSet(3, [Sphere((1.0, 1.0, 2.0), 1.5), Sphere((5.0, 5.0, 3.0), 0.5)],
                            [Box((0.0, 0.0, 0.0), (1.0, 1.0, 1.0)), Box((2.0, 2.0, 1.5), (3.0, 3.0, 1.7)),
                             Box((4.0, 4.0, 0.7), (6.0, 5.0, 0.8))])
    footprint = footprint_obstacles(obstacles, z_min=0.0, z_max=1.12)
    assert footprint.dim == 2
    np.testing.assert_allclose(footprint.lowers, [[0.0, 0.0], [4.0, 4.0]])  # the beam above the band is out
    np.testing.assert_allclose(footprint.uppers, [[1.0, 1.0], [6.0, 5.0]])
    # The low sphere's widest section in the band is at its top, 0.88 m below the centre.
    np.testing.assert_allclose(footprint.centers, [[1.0, 1.0]])
    np.testing.assert_allclose(footprint.radii, [np.sqrt(1.5 ** 2 - 0.88 ** 2)])
    with pytest.raises(ValueError, match="needs a 3D obstacle set"):
        footprint_obstacles(footprint, z_min=0.0, z_max=1.0)


def _first_plan(known: bool):
    """The planner system's first plan from (1, 3) to (9, 3) past two known boxes 1.6 m apart
    (the default config needs 0.45 + 0.2 m on each side), with or without their exact footprints."""
    from pydrake.systems.analysis import Simulator

    from ptm_drake.systems.irpa_planner import IrpaPlannerConfig, IrpaPlannerSystem
    from ptm_drake.sensors import SensorField

    grid = OccupancyGrid(np.zeros(2), H, SHAPE, np.ones(SHAPE, dtype=bool))
    obstacles = ObstacleSet(2, [], [Box((4.0, 0.0), (5.0, 2.2)), Box((4.0, 3.8), (5.0, 6.0))])
    prior = np.where(rasterize_obstacles(obstacles, grid, 0.5 * H * np.sqrt(2.0)), OCCUPIED, UNKNOWN).astype(np.int8)
    dut = IrpaPlannerSystem(grid=grid, goal=[9.0, 3.0], config=IrpaPlannerConfig(seed=1, plan_margin=0.0),
                            sensors=SensorField(np.zeros((0, 2)), np.zeros(0)), start_pose=(1.0, 3.0, 0.0),
                            static_map=prior, known_obstacles=obstacles if known else None)
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    dut.GetInputPort("occupancy_map").FixValue(context, prior)
    dut.GetInputPort("base_state").FixValue(context, [1.0, 3.0, 0.0, 0.0, 0.0, 0.0])
    simulator.AdvanceTo(0.1)
    return dut.GetOutputPort("planner_state").Eval(context), obstacles


def test_the_planner_plans_through_a_passage_only_the_exact_footprints_leave_open():
    closed, _ = _first_plan(known=False)
    assert closed.trajectory is None and closed.events[-1].status == "no_corridor"
    opened, obstacles = _first_plan(known=True)
    assert opened.events[-1].status == "exact_solution"
    points = opened.trajectory.points_after(0.0, 0.02)
    assert np.linalg.norm(points[-1] - [9.0, 3.0]) < 0.5
    assert np.maximum(obstacles.clearance(points), 0.0).min() > 0.65 - 1e-6  # robot radius + d_safe, exactly


def test_known_obstacles_need_the_static_map_that_shows_them():
    from ptm_drake.systems.irpa_planner import IrpaPlannerSystem

    grid = OccupancyGrid(np.zeros(2), H, SHAPE, np.ones(SHAPE, dtype=bool))
    with pytest.raises(ValueError, match="known_obstacles needs the static_map"):
        IrpaPlannerSystem(grid=grid, goal=[9.0, 3.0], known_obstacles=ObstacleSet(2))


def test_known_obstacles_exact_is_a_closed_loop_switch():
    """A wall with a 1.2 m door (the robot needs 0.45 + 0.1 m on each side): with the known
    obstacles' exact footprints the first plan goes through the door; on the sensor map's
    0.25 m cells the door is closed and there is no plan."""
    from ptm_drake.scenario import parse_scenario
    from ptm_drake.systems.closed_loop import SimulationConfig, build_closed_loop, simulate

    door = {"name": "door", "dim": 2, "bounds": [[0, 10], [0, 6]], "start": [1, 3], "goal": [9, 3],
            "goal_tolerance": 0.3, "safe_distance": 0.1,
            "obstacles": [{"type": "box", "min": [4.3, 0.0], "max": [4.7, 2.4]},
                          {"type": "box", "min": [4.3, 3.6], "max": [4.7, 6.0]}],
            "sensors": [{"position": [5, 3], "radius": 1.0}]}
    scenario = parse_scenario(door, "door")
    first = {}
    for exact in (True, False):
        config = SimulationConfig(duration=0.3, map_resolution=0.25, predictor=False, known_obstacles_exact=exact)
        result = simulate(build_closed_loop(scenario, config=config), progress=False)
        first[exact] = result.events[0]
    assert first[True].status == "exact_solution"
    assert first[True].path_length == pytest.approx(8.0, abs=0.05)
    assert first[False].status == "no_corridor"
