"""Grids sized from the scene and a cell budget: a map in millimetres plans as in metres."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import yaml

from ptm_drake.bench.fuzz import scale_tree
from ptm_drake.config import ConfigError
from ptm_drake.geometry import Box, ObstacleSet
from ptm_drake.planners import make_planner
from ptm_drake.planners.irpa import IRPAOptions
from ptm_drake.problem import IterationLimit, Problem, TimeLimit
from ptm_drake.scenario import ScenarioError, build_problem, load_scenario, parse_scenario
from ptm_drake.sensors import (
    GRID_CELLS,
    MAX_GRID_CELLS,
    GridBudgetError,
    OccupancyGrid,
    SensorField,
    auto_resolution,
    deploy_greedy,
    grid_cells,
    occupancy_grid,
)
from ptm_drake.space import ObstacleMotionValidator, ObstacleValidityChecker, RealVectorSpace


def _paper_2d_tree() -> dict:
    from importlib import resources

    return yaml.safe_load((resources.files("ptm_drake") / "scenarios" / "paper-2d.yaml").read_text())


# --------------------------------------------------------------------------
# The automatic resolution.


@pytest.mark.parametrize("k", [1e-3, 1.0, 1000.0, 1e6])
def test_the_automatic_grid_is_the_same_in_any_unit(k):
    lower, upper = np.zeros(2), np.array([51.0, 31.0])
    metres = auto_resolution(lower, upper, radius=5.0)
    scaled = auto_resolution(k * lower, k * upper, radius=k * 5.0)

    assert scaled == pytest.approx(k * metres)
    assert metres == 1.0  # paper-2d: radius / 5, the 1 m grid its sensors were always placed on


@pytest.mark.parametrize("dim", [2, 3])
def test_the_automatic_grid_keeps_to_its_budget(dim):
    for upper in ([1e6] * dim, [1e6] + [1e-3] * (dim - 1), [3.0] * dim, [7e4, 2.0, 9.0][:dim]):
        lower = np.zeros(dim)
        h = auto_resolution(lower, upper, radius=0.0)
        assert grid_cells(lower, upper, h) <= GRID_CELLS[dim]
        # Not much coarser than it needs to be: a cell 10% smaller breaks the budget.
        assert grid_cells(lower, upper, 0.9 * h) > GRID_CELLS[dim] or h == max(upper)


def test_irpas_automatic_deployment_uses_4_cells_per_radius_in_3d_and_5_in_2d(monkeypatch):
    import ptm_drake.planners.irpa as irpa

    shapes = []
    real = irpa.deploy_greedy
    monkeypatch.setattr(irpa, "deploy_greedy", lambda grid, *a, **k: shapes.append(grid.shape) or real(grid, *a, **k))
    for dim, cells in ((2, 5), (3, 4)):
        lower, upper = np.zeros(dim), np.full(dim, 40.0)
        obstacles = ObstacleSet(dim, boxes=[Box(np.full(dim, 18.0), np.full(dim, 22.0))])
        space = RealVectorSpace(lower, upper)
        problem = Problem(space, ObstacleValidityChecker(space, obstacles), ObstacleMotionValidator(space, obstacles),
                          np.full(dim, 2.0), np.full(dim, 38.0), 0.5)
        sensors = irpa.auto_sensor_deployment(problem, IRPAOptions(auto_sensor_radius=5.0))
        assert shapes[-1] == (int(40 / (5.0 / cells)),) * dim
        assert len(sensors) == 12
        assert make_planner("irpa", rng=0, auto_sensor_radius=5.0).solve(problem, IterationLimit(20_000)).success
        assert shapes[-1] == (int(40 / (5.0 / cells)),) * dim  # the planner deploys on that grid too
    with pytest.raises(ValueError, match="cells_per_radius"):
        auto_resolution(np.zeros(2), np.ones(2), radius=1.0, cells_per_radius=0.0)


def test_bounds_of_no_extent_get_one_cell():
    assert auto_resolution([2.0, 2.0], [2.0, 2.0]) > 0
    assert grid_cells([2.0, 2.0], [2.0, 2.0], auto_resolution([2.0, 2.0], [2.0, 2.0])) == 1


def test_an_explicit_resolution_past_the_budget_is_refused_with_the_numbers():
    validity = ObstacleValidityChecker(RealVectorSpace([0, 0], [51000, 31000]), ObstacleSet(2))

    with pytest.raises(GridBudgetError, match=r"resolution 1 asks for 1\.581e\+09 cells \(5.1e\+04 x 3.1e\+04\), "
                                              rf"more than the {MAX_GRID_CELLS} allowed"):
        occupancy_grid(validity, [0, 0], [51000, 31000], 1.0)
    assert validity.state_checks == 0  # refused before any work


def test_a_scenario_resolution_past_the_budget_names_the_key_and_the_file():
    tree = scale_tree(_paper_2d_tree(), 1000.0)
    tree["sensors"]["resolution"] = 1  # one millimetre
    scenario = parse_scenario(tree, "mm.yaml")

    with pytest.raises(ScenarioError, match=r"^mm\.yaml: sensors\.resolution: resolution 1 asks for 1\.581e\+09 "
                                            rf"cells .* more than the {MAX_GRID_CELLS} allowed; leave it out"):
        build_problem(scenario)


def test_more_sensors_than_free_cells_is_refused():
    tree = _paper_2d_tree()
    tree["sensors"] = {"count": 100_000, "radius": 0}
    scenario = parse_scenario(tree, "many.yaml")

    with pytest.raises(ScenarioError, match=r"^many\.yaml: sensors\.count: 100000 sensors, but the deployment grid "
                                            r"\(\d+ x \d+ cells of .*\) has only \d+ free cells"):
        build_problem(scenario)


def test_ten_thousand_sensors_of_radius_zero_deploy_one_per_cell():
    tree = _paper_2d_tree()
    tree["sensors"] = {"count": 10_000, "radius": 0}

    sensors = build_problem(parse_scenario(tree, "many.yaml")).sensors  # used to take 28 s

    assert len(sensors) == 10_000 and len({tuple(p) for p in sensors.positions}) == 10_000


def test_irpa_refuses_an_auto_sensor_resolution_past_the_budget():
    space = RealVectorSpace([0, 0], [51000, 31000])
    obstacles = ObstacleSet(2, boxes=[Box((20000.0, 0.0), (21000.0, 25000.0))])
    problem = Problem(space, ObstacleValidityChecker(space, obstacles), ObstacleMotionValidator(space, obstacles),
                      [1000, 1000], [40000, 1000], 500)
    planner = make_planner("irpa", rng=0, options=dataclasses.replace(IRPAOptions(), auto_sensor_resolution=1.0))

    with pytest.raises(ConfigError, match=r"^IRPAOptions: auto_sensor_resolution: resolution 1 asks for"):
        planner.solve(problem, TimeLimit(5.0))
    # The automatic one deploys (with the default radius of 5 units: cells from the budget).
    result = make_planner("irpa", rng=0).solve(problem, TimeLimit(5.0))
    assert result.success and result.extra["sensors"] == 12


# --------------------------------------------------------------------------
# Deployment and coverage, bounded by the grid.


def test_radius_zero_sensors_take_the_free_cells_in_order():
    rng = np.random.default_rng(3)
    free = rng.random((256, 256)) > 0.3
    grid = OccupancyGrid(np.zeros(2), 1.0, free.shape, free)

    dut = deploy_greedy(grid, 10_000, 0.0)

    assert len(dut) == 10_000
    np.testing.assert_array_equal(dut.positions, grid.centers()[np.flatnonzero(free)[:10_000]])


def test_many_sensors_past_full_coverage_go_to_the_lowest_free_cells_left():
    free = np.ones((40, 30), dtype=bool)
    grid = OccupancyGrid(np.zeros(2), 1.0, free.shape, free)

    dut = deploy_greedy(grid, 500, 100.0)  # the first sensor covers everything

    assert len(dut) == 500 and dut.coverage_fraction(grid) == 1.0
    rest = [tuple(p) for p in dut.positions[1:]]
    assert len(set(rest)) == 499
    assert rest == sorted(rest)  # index order: C order of the cells


def test_deployment_stops_when_asked():
    free = np.ones((100, 100), dtype=bool)
    grid = OccupancyGrid(np.zeros(2), 1.0, free.shape, free)
    calls = []

    assert deploy_greedy(grid, 1000, 2.0, should_stop=lambda: calls.append(1) or len(calls) > 5) is None
    assert len(calls) == 6


@pytest.mark.parametrize("radii", ["equal", "few", "many"])
def test_coverage_with_many_sensors_matches_the_definition(radii):
    rng = np.random.default_rng(4)
    n = 3000
    positions = rng.uniform(0, 100, (n, 2))
    r = {"equal": np.full(n, 1.5), "few": rng.choice([0.5, 1.0, 2.5], n), "many": rng.uniform(0, 2, n)}[radii]
    dut = SensorField(positions, r)
    points = rng.uniform(0, 100, (2000, 2))
    points[:10] = positions[:10] + np.c_[r[:10], np.zeros(10)]  # on (or by rounding next to) a border

    want = (((points[:, None] - positions[None]) ** 2).sum(axis=2) <= r[None] ** 2).any(axis=1)

    np.testing.assert_array_equal(dut.covered(points), want)


# --------------------------------------------------------------------------
# The paper's map written in millimetres.

_MM_SCRIPT = textwrap.dedent("""
    import json, resource, sys
    import yaml
    from ptm_drake.bench.fuzz import scale_tree
    from ptm_drake.planners import make_planner
    from ptm_drake.problem import TimeLimit
    from ptm_drake.scenario import build_problem, load_scenario

    k, path, seeds = float(sys.argv[1]), sys.argv[2], range(int(sys.argv[3]))
    tree = yaml.safe_load(open(path))
    out = path + ".scaled.yaml"
    yaml.safe_dump(scale_tree(tree, k), open(out, "w"))
    problem = build_problem(load_scenario(out))
    runs = []
    for seed in seeds:
        r = make_planner("irpa", rng=seed).solve(problem, TimeLimit(10.0))
        runs.append({"success": r.success, "length": r.path_length / k, "time": r.planning_time_s})
    # VmHWM, not ru_maxrss: Linux carries ru_maxrss across fork and exec, so a child of a
    # large pytest process would report the parent's size.
    try:
        peak = next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM"))
    except OSError:
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"runs": runs, "sensors": len(problem.sensors), "maxrss_kib": peak}))
""")


def _irpa_in_unit(tmp_path, k: float, seeds: int) -> dict:
    from importlib import resources

    source = tmp_path / "paper-2d.yaml"
    source.write_text((resources.files("ptm_drake") / "scenarios" / "paper-2d.yaml").read_text())
    done = subprocess.run([sys.executable, "-c", _MM_SCRIPT, str(k), str(source), str(seeds)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_the_paper_map_in_millimetres_plans_as_in_metres_in_under_a_gib(tmp_path):
    seeds = 3
    metres = _irpa_in_unit(tmp_path, 1.0, seeds)
    millimetres = _irpa_in_unit(tmp_path, 1000.0, seeds)

    assert millimetres["maxrss_kib"] < 1024 * 1024, millimetres  # KiB
    assert millimetres["sensors"] == metres["sensors"] == 12
    assert all(run["success"] for run in metres["runs"] + millimetres["runs"])
    for m, mm in zip(metres["runs"], millimetres["runs"]):
        assert mm["length"] == pytest.approx(m["length"], rel=0.15)  # in metres both


def test_scaled_keeps_an_automatic_resolution_automatic():
    scenario = load_scenario("paper-2d")
    assert scenario.sensors.resolution is None
    assert scenario.scaled(1000.0).sensors.resolution is None
    a = build_problem(scenario).sensors
    b = build_problem(scenario.scaled(1000.0)).sensors
    np.testing.assert_allclose(b.positions, 1000.0 * a.positions)


def test_a_short_plan_on_the_millimetre_map_stops_in_time():
    problem = build_problem(parse_scenario(scale_tree(_paper_2d_tree(), 1000.0), "mm.yaml"))
    result = make_planner("irpa", rng=0).solve(problem, IterationLimit(50) | TimeLimit(0.2))
    assert result.planning_time_s < 0.2 + 0.1 + 0.5  # slack for a loaded machine
