"""The closed loop's sensor-map resolution: sized from the scene and a cell budget."""

import pytest

from ptm_drake.scenario import load_scenario
from ptm_drake.sensors import GRID_CELLS, MAX_GRID_CELLS, GridBudgetError, grid_cells
from ptm_drake.systems.closed_loop import MAP_RESOLUTION, SimulationConfig, build_closed_loop, map_resolution


def test_the_default_is_none_and_keeps_a_quarter_metre_on_the_bundled_closed_loop_scenarios():
    assert SimulationConfig().map_resolution is None
    for name in ("paper-2d", "paper-3d"):
        assert map_resolution(load_scenario(name)) == MAP_RESOLUTION == 0.25


def test_a_scene_too_large_for_a_quarter_metre_gets_cells_within_its_budget():
    scenario = load_scenario("paper-200")  # 200 x 200 units, read as metres: 640,000 cells of 0.25 m
    dut = map_resolution(scenario)
    assert dut > MAP_RESOLUTION
    assert grid_cells(scenario.lower, scenario.upper, dut) <= GRID_CELLS[2]
    # The same map in millimetres, brought to metres, gets the quarter metre back.
    assert map_resolution(load_scenario("paper-2d").scaled(1000.0).scaled(0.001)) == 0.25


def test_an_explicit_resolution_is_kept_and_one_past_the_budget_is_refused_in_one_line():
    scenario = load_scenario("paper-2d")
    assert map_resolution(scenario, 0.1) == 0.1
    with pytest.raises(GridBudgetError, match=r"map_resolution 0\.001 m asks for 1\.581e\+09 sensor-map cells") as info:
        map_resolution(scenario, 0.001)
    message = str(info.value)
    assert "\n" not in message and str(MAX_GRID_CELLS) in message and "(0.25 m here)" in message
    # build_closed_loop refuses it before building anything.
    with pytest.raises(GridBudgetError, match="map_resolution"):
        build_closed_loop(scenario, config=SimulationConfig(map_resolution=0.001, predictor=False))


def test_the_sensor_map_grid_uses_the_resolved_resolution():
    loop = build_closed_loop(load_scenario("paper-2d"), config=SimulationConfig(predictor=False))
    assert loop.sensor_map.grid.resolution == 0.25
    assert loop.sensor_map.grid.shape == (204, 124)
