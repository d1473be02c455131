"""Scenario files: the bundled maps, every error kind of the contract, and fuzzing."""

from __future__ import annotations

import copy
import math
import textwrap

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ptm_drake.environment import LinearMotion, WaypointMotion
from ptm_drake.geometry import Box, Sphere
from ptm_drake.scenario import (
    AutoSensorSpec,
    Scenario,
    ScenarioError,
    SensorSpec,
    bundled_scenarios,
    load_scenario,
    parse_scenario,
)

# --------------------------------------------------------------------------
# The bundled scenarios.


def test_bundled_scenarios_are_listed():
    assert set(bundled_scenarios()) >= {"paper-2d", "paper-200", "paper-3d"}


def test_paper_2d_loads_with_the_papers_numbers():
    dut = load_scenario("paper-2d")

    assert dut.name == "paper-2d"
    assert dut.dim == 2
    np.testing.assert_array_equal(dut.bounds, [[0, 51], [0, 31]])
    np.testing.assert_array_equal(dut.start, [2, 2])
    np.testing.assert_array_equal(dut.goal, [49, 24])
    assert dut.safe_distance == 0.5
    assert dut.goal_tolerance == 0.5
    assert len(dut.obstacles) == 13
    assert dut.dynamic_obstacles == []
    boxes = [o for o in dut.obstacles if isinstance(o, Box)]
    circles = [o for o in dut.obstacles if isinstance(o, Sphere)]
    assert (len(boxes), len(circles)) == (8, 5)
    # The four boundary walls (x, y, w, h): [0,0,1,30] [0,30,50,1] [1,0,50,1] [50,1,1,30].
    walls = [Box((0.0, 0.0), (1.0, 30.0)), Box((0.0, 30.0), (50.0, 31.0)),
             Box((1.0, 0.0), (51.0, 1.0)), Box((50.0, 1.0), (51.0, 31.0))]
    assert all(w in boxes for w in walls)
    assert Box((14.0, 12.0), (22.0, 14.0)) in boxes
    assert Sphere((7.0, 12.0), 3.0) in circles
    # Start and goal are valid points of the map.
    env = dut.environment()
    assert np.all(env.static.clearance([dut.start, dut.goal]) > 0)


def test_paper_200_loads_with_the_papers_numbers():
    dut = load_scenario("paper-200")

    assert dut.dim == 2
    np.testing.assert_array_equal(dut.bounds, [[0, 200], [0, 200]])
    assert len(dut.obstacles) + len(dut.dynamic_obstacles) == 40
    assert len(dut.dynamic_obstacles) > 0
    np.testing.assert_array_equal(dut.start, [20, 20])
    np.testing.assert_array_equal(dut.goal, [180, 180])
    assert dut.sensors == AutoSensorSpec(count=30, radius=20.0, resolution=1.0)


def test_paper_3d_loads_with_the_papers_numbers():
    dut = load_scenario("paper-3d")

    assert dut.dim == 3
    np.testing.assert_array_equal(dut.bounds, [[0, 20], [0, 20], [0, 10]])
    assert isinstance(dut.sensors, AutoSensorSpec)
    assert dut.sensors.count == 10
    assert dut.dynamic_obstacles
    assert all(len(o.center if isinstance(o, Sphere) else o.lower) == 3 for o in dut.obstacles)


@pytest.mark.parametrize("name", ["paper-2d", "paper-200", "paper-3d"])
def test_bundled_scenario_loads_the_same_from_a_copied_file(name, tmp_path):
    from importlib import resources

    text = (resources.files("ptm_drake") / "scenarios" / f"{name}.yaml").read_text(encoding="utf-8")
    path = tmp_path / f"{name}.yaml"
    path.write_text(text, encoding="utf-8")

    dut = load_scenario(path)
    ref = load_scenario(name)

    assert dut.source == str(path)
    assert dut.name == ref.name
    np.testing.assert_array_equal(dut.bounds, ref.bounds)
    assert dut.obstacles == ref.obstacles
    assert dut.dynamic_obstacles == ref.dynamic_obstacles
    assert dut.sensors == ref.sensors


# --------------------------------------------------------------------------
# One test per error kind of the contract.

BASE = {
    "name": "t",
    "dim": 2,
    "bounds": [[0, 10], [0, 10]],
    "start": [1, 1],
    "goal": [9, 9],
    "safe_distance": 0.5,
    "obstacles": [
        {"type": "circle", "center": [5, 5], "radius": 1},
        {"type": "box", "min": [2, 6], "max": [3, 8]},
        {"type": "circle", "center": [7, 2], "radius": 1},
    ],
    "dynamic_obstacles": [
        {"type": "circle", "center": [5, 8], "radius": 0.5, "velocity": [1, 0]},
    ],
}


def _write(tmp_path, data, name="scenario.yaml"):
    path = tmp_path / name
    text = data if isinstance(data, str) else yaml.safe_dump(data, default_flow_style=None, sort_keys=False)
    path.write_text(text, encoding="utf-8")
    return path


def _base():
    return copy.deepcopy(BASE)


def _expect_error(path, key, *reason_words):
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    err = info.value
    message = str(err)
    assert str(path) in message
    assert err.source == str(path)
    assert err.key == key
    assert key in message
    for word in reason_words:
        assert word in err.reason
        assert word in message
    return err


def test_the_base_scenario_is_valid(tmp_path):
    dut = load_scenario(_write(tmp_path, _base()))
    assert len(dut.obstacles) == 3 and len(dut.dynamic_obstacles) == 1


def test_error_unknown_top_level_key(tmp_path):
    data = _base()
    data["colour"] = "red"
    err = _expect_error(_write(tmp_path, data), "colour", "unknown key")
    assert "goal_tolerance" in err.reason  # says what is allowed


def test_error_unknown_obstacle_key(tmp_path):
    data = _base()
    data["obstacles"][1]["colour"] = "red"
    _expect_error(_write(tmp_path, data), "obstacles[1].colour", "unknown key")


def test_error_wrong_dimension_of_a_vector(tmp_path):
    data = _base()
    data["obstacles"][2]["center"] = [7, 2, 0]
    _expect_error(_write(tmp_path, data), "obstacles[2].center", "expected 2 coordinates", "got 3")


def test_error_negative_radius(tmp_path):
    data = _base()
    data["obstacles"][2]["radius"] = -1
    _expect_error(_write(tmp_path, data), "obstacles[2].radius", ">= 0", "-1")


def test_error_box_min_greater_than_max(tmp_path):
    data = _base()
    data["obstacles"][1]["min"] = [4, 6]
    _expect_error(_write(tmp_path, data), "obstacles[1].min[0]", "min > max", "4 > 3")


def test_error_bounds_min_greater_than_max(tmp_path):
    data = _base()
    data["bounds"][1] = [10, 0]
    _expect_error(_write(tmp_path, data), "bounds[1]", "min > max", "10 > 0")


def test_error_start_outside_bounds(tmp_path):
    data = _base()
    data["start"] = [-1, 1]
    _expect_error(_write(tmp_path, data), "start", "outside bounds")


def test_error_goal_outside_bounds(tmp_path):
    data = _base()
    data["goal"] = [9, 10.5]
    _expect_error(_write(tmp_path, data), "goal", "outside bounds")


def test_start_on_the_bounds_is_not_outside(tmp_path):
    data = _base()
    data["start"] = [0, 10]  # bounds are inclusive
    dut = load_scenario(_write(tmp_path, data))
    np.testing.assert_array_equal(dut.start, [0, 10])


def test_error_start_inside_an_inflated_obstacle(tmp_path):
    data = _base()
    data["start"] = [5, 6.3]  # 0.3 from the circle's surface, d_safe is 0.5
    _expect_error(_write(tmp_path, data), "start", "inside the inflated obstacle obstacles[0]")
    # Exactly d_safe away is not valid either (valid means distance > d_safe).
    data["start"] = [5, 6.5]
    _expect_error(_write(tmp_path, data, "exact.yaml"), "start", "inflated obstacle obstacles[0]")
    data["start"] = [5, 6.51]
    assert load_scenario(_write(tmp_path, data, "ok.yaml")).start[1] == 6.51


def test_error_goal_inside_an_inflated_dynamic_obstacle(tmp_path):
    data = _base()
    data["goal"] = [5, 8.8]  # 0.3 from the moving circle at t = 0
    _expect_error(_write(tmp_path, data), "goal", "inside the inflated obstacle dynamic_obstacles[0]")


def test_error_missing_required_key(tmp_path):
    data = _base()
    del data["start"]
    _expect_error(_write(tmp_path, data), "start", "missing required key")
    data = _base()
    del data["obstacles"][2]["radius"]
    _expect_error(_write(tmp_path, data, "nested.yaml"), "obstacles[2].radius", "missing required key")


def test_error_non_numeric_value(tmp_path):
    data = _base()
    data["obstacles"][2]["radius"] = "big"
    _expect_error(_write(tmp_path, data), "obstacles[2].radius", "expected a number", "'big'")
    data = _base()
    data["start"] = [1, "one"]
    _expect_error(_write(tmp_path, data, "vector.yaml"), "start[1]", "expected a number")
    data = _base()
    data["safe_distance"] = True  # a YAML boolean is not a number
    _expect_error(_write(tmp_path, data, "bool.yaml"), "safe_distance", "expected a number")


def test_error_bad_obstacle_type(tmp_path):
    data = _base()
    data["obstacles"][1]["type"] = "triangle"
    _expect_error(_write(tmp_path, data), "obstacles[1].type", "unknown obstacle type", "'triangle'")


def test_error_dynamic_obstacle_with_both_velocity_and_waypoints(tmp_path):
    data = _base()
    data["dynamic_obstacles"][0]["waypoints"] = [[5, 8], [6, 8]]
    data["dynamic_obstacles"][0]["speed"] = 1
    del data["dynamic_obstacles"][0]["center"]
    _expect_error(_write(tmp_path, data), "dynamic_obstacles[0].velocity", "either velocity or waypoints")


@pytest.mark.parametrize("dim", [4, 1, 0, "two", True, 2.5, 2.0])
def test_error_dim_not_2_or_3(tmp_path, dim):
    data = _base()
    data["dim"] = dim
    _expect_error(_write(tmp_path, data), "dim", "must be 2 or 3")


def test_error_invalid_yaml_syntax(tmp_path):
    path = _write(tmp_path, "name: t\ndim: 2\nbounds: [[0, 10], [0, 10]\nstart: [1, 1]\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    err = info.value
    assert str(path) in str(err)
    assert err.key.startswith("line ")  # the key is where the syntax breaks
    assert "not valid YAML" in err.reason


def test_error_yaml_values_that_do_not_construct(tmp_path):
    # PyYAML raises ValueError (not YAMLError) for impossible dates.
    path = _write(tmp_path, "dim: 2\nbounds: [[0, 10], [0, 10]]\nstart: [2024-13-45, 1]\ngoal: [9, 9]\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(path) in str(info.value)
    assert "not valid YAML" in info.value.reason


def test_error_missing_file(tmp_path):
    path = tmp_path / "nope.yaml"
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.source == str(path)
    assert str(path) in str(info.value)
    assert "no such file" in info.value.reason
    with pytest.raises(ScenarioError, match="no such file or bundled scenario"):
        load_scenario("no-such-bundled-map")


def test_error_empty_file(tmp_path):
    for name, text in [("empty.yaml", ""), ("comments.yaml", "# nothing here\n")]:
        path = _write(tmp_path, text, name)
        with pytest.raises(ScenarioError) as info:
            load_scenario(path)
        assert str(path) in str(info.value)
        assert "empty" in info.value.reason


def test_error_file_is_not_a_mapping(tmp_path):
    path = _write(tmp_path, "- just\n- a list\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(path) in str(info.value)
    assert "expected a mapping" in info.value.reason


@pytest.mark.parametrize("key", ["obstacles", "dynamic_obstacles"])
@pytest.mark.parametrize("value", [0, 5, "none", {"type": "box"}, True])
def test_error_obstacle_list_that_is_not_a_list(tmp_path, key, value):
    data = _base()
    data[key] = value
    _expect_error(_write(tmp_path, data), key, "expected a list")


# --------------------------------------------------------------------------
# A file that uses every optional key loads unchanged.

FULL_2D = textwrap.dedent(
    """\
    name: every_key_2d
    description: every optional key, 'sphere' in 2D, explicit sensors
    dim: 2
    bounds: [[-5, 45], [0, 30.5]]
    start: [0, 1]
    goal: [40, 25]
    goal_tolerance: 0.75
    safe_distance: 0.25
    obstacles:
      - {type: sphere, center: [10, 10], radius: 2.5}
      - {type: circle, center: [20, 20], radius: 0}
      - {type: box, min: [25, 5], max: [30, 12.5]}
    dynamic_obstacles:
      - {type: sphere, center: [5, 20], radius: 1, velocity: [0.5, -0.25]}
      - {type: box, min: [30, 20], max: [32, 24], velocity: [0, -0.3]}
      - type: circle
        radius: 1.5
        waypoints: [[10, 25], [20, 25], [20, 15]]
        speed: 1.0
      - type: box
        min: [0, 0]
        max: [2, 1]
        waypoints: [[35, 5], [40, 5]]
        speed: 0.5
    sensors:
      - {position: [10, 10], radius: 5}
      - {position: [30.5, 20], radius: 7.5}
    """
)

FULL_3D = textwrap.dedent(
    """\
    name: every_key_3d
    description: the word circle in 3D, automatic sensors
    dim: 3
    bounds: [[0, 20], [0, 20], [0, 10]]
    start: [1, 1, 1]
    goal: [19, 19, 9]
    goal_tolerance: 0.3
    safe_distance: 0.2
    obstacles:
      - {type: circle, center: [10, 10, 5], radius: 2}
      - {type: box, min: [2, 12, 0], max: [4, 14, 8]}
    dynamic_obstacles:
      - {type: circle, center: [5, 5, 2], radius: 1, velocity: [0.5, 0, 0]}
      - {type: box, min: [8, 8, 0], max: [9, 12, 4], velocity: [0, -0.3, 0]}
      - type: sphere
        radius: 0.8
        waypoints: [[4, 10, 6], [16, 10, 6]]
        speed: 2
    sensors: {count: 7, radius: 4}
    """
)


def test_every_optional_key_in_2d_loads_unchanged(tmp_path):
    dut = load_scenario(_write(tmp_path, FULL_2D))

    assert dut.name == "every_key_2d"
    assert dut.description == "every optional key, 'sphere' in 2D, explicit sensors"
    assert dut.dim == 2
    np.testing.assert_array_equal(dut.bounds, [[-5, 45], [0, 30.5]])
    np.testing.assert_array_equal(dut.start, [0, 1])
    np.testing.assert_array_equal(dut.goal, [40, 25])
    assert dut.goal_tolerance == 0.75
    assert dut.safe_distance == 0.25
    assert dut.obstacles == [
        Sphere((10.0, 10.0), 2.5),
        Sphere((20.0, 20.0), 0.0),
        Box((25.0, 5.0), (30.0, 12.5)),
    ]
    d = dut.dynamic_obstacles
    assert len(d) == 4
    assert d[0].shape == Sphere((5.0, 20.0), 1.0)
    assert d[0].motion == LinearMotion((0.5, -0.25))
    assert d[1].shape == Box((30.0, 20.0), (32.0, 24.0))
    assert d[1].motion == LinearMotion((0.0, -0.3))
    # A waypoint obstacle starts at its first waypoint.
    assert d[2].shape == Sphere((10.0, 25.0), 1.5)
    assert d[2].motion == WaypointMotion(((10.0, 25.0), (20.0, 25.0), (20.0, 15.0)), 1.0)
    # A waypoint box keeps its size, centred on the first waypoint.
    assert d[3].shape == Box((34.0, 4.5), (36.0, 5.5))
    assert d[3].motion == WaypointMotion(((35.0, 5.0), (40.0, 5.0)), 0.5)
    assert dut.sensors == [SensorSpec((10.0, 10.0), 5.0), SensorSpec((30.5, 20.0), 7.5)]
    assert dut.source == str(tmp_path / "scenario.yaml")


def test_every_optional_key_in_3d_loads_unchanged(tmp_path):
    dut = load_scenario(_write(tmp_path, FULL_3D))

    assert dut.name == "every_key_3d"
    assert dut.description == "the word circle in 3D, automatic sensors"
    assert dut.dim == 3
    np.testing.assert_array_equal(dut.bounds, [[0, 20], [0, 20], [0, 10]])
    assert dut.goal_tolerance == 0.3
    assert dut.safe_distance == 0.2
    assert dut.obstacles == [Sphere((10.0, 10.0, 5.0), 2.0), Box((2.0, 12.0, 0.0), (4.0, 14.0, 8.0))]
    d = dut.dynamic_obstacles
    assert d[0].shape == Sphere((5.0, 5.0, 2.0), 1.0)
    assert d[0].motion == LinearMotion((0.5, 0.0, 0.0))
    assert d[1].shape == Box((8.0, 8.0, 0.0), (9.0, 12.0, 4.0))
    assert d[2].shape == Sphere((4.0, 10.0, 6.0), 0.8)
    assert d[2].motion == WaypointMotion(((4.0, 10.0, 6.0), (16.0, 10.0, 6.0)), 2.0)
    assert dut.sensors == AutoSensorSpec(count=7, radius=4.0)  # resolution: from the scene


def test_optional_keys_have_the_contract_defaults():
    dut = parse_scenario({"name": "m", "dim": 2, "bounds": [[0, 1], [0, 1]], "start": [0, 0], "goal": [1, 1]})

    assert dut.goal_tolerance == 0.5
    assert dut.safe_distance == 0.0
    assert dut.obstacles == [] and dut.dynamic_obstacles == []
    assert dut.sensors is None
    assert dut.description == ""


# --------------------------------------------------------------------------
# Property tests: well-formed dicts parse and round-trip; corruptions raise.


def _num(lo, hi):
    """Integers or floats in [lo, hi] (YAML keeps both kinds)."""
    return st.integers(math.ceil(lo), math.floor(hi)) | st.floats(lo, hi, allow_nan=False, allow_subnormal=False)


def _sphere_dist(p, c, r):
    return max(math.dist(p, c) - r, 0.0)


def _box_dist(p, lo, hi):
    return math.sqrt(sum(max(l - x, 0.0, x - h) ** 2 for x, l, h in zip(p, lo, hi)))


@st.composite
def scenario_dicts(draw):
    dim = draw(st.sampled_from([2, 3]))
    lower = [draw(_num(-50, 50)) for _ in range(dim)]
    upper = [lo + draw(_num(1, 100)) for lo in lower]

    def inside():
        return [draw(st.floats(float(lo), float(hi), allow_subnormal=False)) for lo, hi in zip(lower, upper)]

    start, goal = inside(), inside()
    safe = draw(_num(0, 2))
    data = {"name": draw(st.text("abcdefxyz_-0123456789", min_size=1, max_size=12)), "dim": dim,
            "bounds": [[lo, hi] for lo, hi in zip(lower, upper)], "start": start, "goal": goal}
    if draw(st.booleans()):
        data["safe_distance"] = safe
    else:
        safe = 0.0
    if draw(st.booleans()):
        data["goal_tolerance"] = draw(_num(0, 5))
    if draw(st.booleans()):
        data["description"] = draw(st.text(max_size=30))

    def clear_of_start_and_goal(shape_dist):
        return all(shape_dist(p) > safe + 1e-6 for p in (start, goal))

    obstacles = []
    for _ in range(draw(st.integers(0, 5))):
        if draw(st.booleans()):
            c, r = inside(), draw(_num(0, 10))
            if clear_of_start_and_goal(lambda p: _sphere_dist(p, c, r)):
                obstacles.append({"type": draw(st.sampled_from(["circle", "sphere"])), "center": c, "radius": r})
        else:
            lo = inside()
            hi = [x + draw(_num(0, 10)) for x in lo]
            if clear_of_start_and_goal(lambda p: _box_dist(p, lo, hi)):
                obstacles.append({"type": "box", "min": lo, "max": hi})
    if obstacles or draw(st.booleans()):
        data["obstacles"] = obstacles

    dynamic = []
    for _ in range(draw(st.integers(0, 3))):
        kind = draw(st.sampled_from(["circle", "sphere", "box"]))
        if draw(st.booleans()):
            motion = {"velocity": [draw(_num(-3, 3)) for _ in range(dim)]}
            if kind == "box":
                lo = inside()
                hi = [x + draw(_num(0, 5)) for x in lo]
                shape = {"min": lo, "max": hi}
            else:
                shape = {"center": inside(), "radius": draw(_num(0, 5))}
        else:
            wps = [inside() for _ in range(draw(st.integers(1, 4)))]
            motion = {"waypoints": wps, "speed": draw(_num(0, 3))}
            if kind == "box":
                lo = [0.0] * dim
                shape = {"min": lo, "max": [draw(_num(0, 5)) for _ in range(dim)]}
            else:
                shape = {"radius": draw(_num(0, 5))}
        item = {"type": kind, **shape, **motion}
        # The pose at t = 0 must not cover start or goal.
        if kind == "box":
            half = [(h - l) / 2 for l, h in zip(shape["min"], shape["max"])]
            c0 = motion["waypoints"][0] if "waypoints" in motion else [
                (l + h) / 2 for l, h in zip(shape["min"], shape["max"])]
            lo0 = [c - h for c, h in zip(c0, half)]
            hi0 = [c + h for c, h in zip(c0, half)]
            ok = clear_of_start_and_goal(lambda p: _box_dist(p, lo0, hi0))
        else:
            c0 = motion["waypoints"][0] if "waypoints" in motion else shape["center"]
            ok = clear_of_start_and_goal(lambda p: _sphere_dist(p, c0, shape["radius"]))
        if ok:
            dynamic.append(item)
    if dynamic:
        data["dynamic_obstacles"] = dynamic

    sensors = draw(st.sampled_from(["none", "list", "auto"]))
    if sensors == "list":
        data["sensors"] = [{"position": inside(), "radius": draw(_num(0, 20))} for _ in range(draw(st.integers(0, 3)))]
    elif sensors == "auto":
        data["sensors"] = {"count": draw(st.integers(0, 50)), "radius": draw(_num(0, 20))}
    return data


def _f(v):
    return tuple(float(x) for x in v)


def _check_round_trip(dut: Scenario, data: dict):
    dim = data["dim"]
    assert dut.dim == dim
    assert dut.name == data["name"]
    np.testing.assert_array_equal(dut.bounds, np.array(data["bounds"], dtype=float))
    assert _f(dut.start) == _f(data["start"])
    assert _f(dut.goal) == _f(data["goal"])
    assert dut.safe_distance == float(data.get("safe_distance", 0.0))
    assert dut.goal_tolerance == float(data.get("goal_tolerance", 0.5))
    assert dut.description == data.get("description", "")
    obstacles = data.get("obstacles", [])
    assert len(dut.obstacles) == len(obstacles)
    for got, want in zip(dut.obstacles, obstacles):
        if want["type"] == "box":
            assert got == Box(_f(want["min"]), _f(want["max"]))
        else:
            assert got == Sphere(_f(want["center"]), float(want["radius"]))
    dynamic = data.get("dynamic_obstacles", [])
    assert len(dut.dynamic_obstacles) == len(dynamic)
    for got, want in zip(dut.dynamic_obstacles, dynamic):
        if "velocity" in want:
            assert got.motion == LinearMotion(_f(want["velocity"]))
        else:
            assert got.motion == WaypointMotion(tuple(_f(w) for w in want["waypoints"]), float(want["speed"]))
        if want["type"] == "box":
            assert isinstance(got.shape, Box)
            np.testing.assert_allclose(np.subtract(got.shape.upper, got.shape.lower),
                                       np.subtract(want["max"], want["min"]), rtol=1e-12, atol=1e-12)
            if "velocity" in want:
                assert got.shape == Box(_f(want["min"]), _f(want["max"]))
        else:
            assert isinstance(got.shape, Sphere) and got.shape.radius == float(want["radius"])
            center = want["center"] if "velocity" in want else want["waypoints"][0]
            assert got.shape.center == _f(center)
    sensors = data.get("sensors")
    if sensors is None:
        assert dut.sensors is None
    elif isinstance(sensors, dict):
        assert dut.sensors == AutoSensorSpec(sensors["count"], float(sensors["radius"]))
    else:
        assert dut.sensors == [SensorSpec(_f(s["position"]), float(s["radius"])) for s in sensors]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=scenario_dicts())
def test_well_formed_scenarios_parse_and_round_trip(data, tmp_path_factory):
    dut = parse_scenario(copy.deepcopy(data), "mem.yaml")
    _check_round_trip(dut, data)

    path = tmp_path_factory.mktemp("rt") / "s.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    _check_round_trip(load_scenario(path), data)


def _corrupt(draw, data):
    """Apply one corruption that the contract says is an error; return its name."""
    dim = data["dim"]
    kinds = ["unknown_top", "missing", "dim", "vector_len", "non_numeric", "negative_radius",
             "box_min_gt_max", "bounds_reversed", "start_out", "goal_out", "bad_type",
             "unknown_obstacle_key", "both_motion", "start_in_obstacle", "goal_in_dynamic", "not_a_list"]
    kind = draw(st.sampled_from(kinds))
    junk = st.sampled_from(["x", "1.5", None, [], {}, True, False, float("nan"), float("inf"),
                            -float("inf"), 10**400, [1, 2]])
    far = [u + 1000 for _, u in data["bounds"]]  # outside bounds, so never near start/goal
    if kind == "unknown_top":
        data["extra_" + draw(st.text("abc", max_size=5))] = draw(junk | st.integers())
    elif kind == "missing":
        del data[draw(st.sampled_from(["dim", "bounds", "start", "goal"]))]
    elif kind == "dim":
        data["dim"] = draw(st.sampled_from([0, 1, 4, -2, 5 - dim, 2.5, 2.0, 3.0, "2", True, None, [2], 10**400]))
    elif kind == "vector_len":
        key = draw(st.sampled_from(["start", "goal", "bounds"]))
        if draw(st.booleans()):
            data[key] = data[key] + [data[key][-1]]
        else:
            data[key] = data[key][:-1]
    elif kind == "non_numeric":
        where = draw(st.sampled_from(["start", "goal", "bounds", "safe_distance", "goal_tolerance"]))
        bad = draw(junk)
        i = draw(st.integers(0, dim - 1))
        if where in ("start", "goal"):
            data[where][i] = bad
        elif where == "bounds":
            data["bounds"][i][draw(st.integers(0, 1))] = bad
        else:
            data[where] = bad
    elif kind == "negative_radius":
        r = -draw(st.floats(1e-6, 10))
        data.setdefault("obstacles", []).append({"type": "circle", "center": far, "radius": r})
    elif kind == "box_min_gt_max":
        i = draw(st.integers(0, dim - 1))
        hi = list(far)
        lo = list(far)
        lo[i] = hi[i] + draw(st.floats(1e-6, 10))
        data.setdefault("obstacles", []).append({"type": "box", "min": lo, "max": hi})
    elif kind == "bounds_reversed":
        i = draw(st.integers(0, dim - 1))
        data["bounds"][i] = data["bounds"][i][::-1]
    elif kind in ("start_out", "goal_out"):
        key = "start" if kind == "start_out" else "goal"
        i = draw(st.integers(0, dim - 1))
        lo, hi = data["bounds"][i]
        delta = draw(st.floats(1e-3, 100))
        data[key][i] = hi + delta if draw(st.booleans()) else lo - delta
    elif kind == "bad_type":
        word = draw(st.text(max_size=8).filter(lambda s: s not in ("circle", "sphere", "box")))
        data.setdefault("obstacles", []).append({"type": word, "center": far, "radius": 1})
    elif kind == "unknown_obstacle_key":
        data.setdefault("obstacles", []).append({"type": "box", "min": far, "max": far, "colour": "red"})
    elif kind == "both_motion":
        data.setdefault("dynamic_obstacles", []).append(
            {"type": "box", "min": far, "max": far, "velocity": [0] * dim, "waypoints": [far], "speed": 1})
    elif kind == "start_in_obstacle":
        data.setdefault("obstacles", []).append(
            {"type": "sphere", "center": list(data["start"]), "radius": draw(_num(0, 3))})
    elif kind == "goal_in_dynamic":
        data.setdefault("dynamic_obstacles", []).append(
            {"type": "circle", "center": list(data["goal"]), "radius": 0.5, "velocity": [1] * dim})
    elif kind == "not_a_list":
        data[draw(st.sampled_from(["obstacles", "dynamic_obstacles"]))] = draw(
            st.sampled_from([0, 1, "x", True, {"type": "box"}]))
    return kind


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=scenario_dicts(), pick=st.data())
def test_corrupted_scenarios_raise_scenario_error(data, pick):
    data = copy.deepcopy(data)
    kind = _corrupt(pick.draw, data)

    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, "bad.yaml")
    assert str(info.value).startswith("bad.yaml"), kind
    assert info.value.reason, kind


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


_anything = st.recursive(
    st.none() | st.booleans() | st.integers() | st.integers(10**300, 10**400) | st.floats()
    | st.text(max_size=6) | st.sampled_from(["circle", "sphere", "box"]),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6) | st.sampled_from(
        ["type", "center", "radius", "min", "max", "velocity", "waypoints", "speed", "count", "position"]),
        inner, max_size=4),
    max_leaves=8,
)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=scenario_dicts(), pick=st.data())
def test_arbitrary_replacements_never_raise_another_exception_type(data, pick):
    data = copy.deepcopy(data)
    path = pick.draw(st.sampled_from(list(_paths(data))[1:]))
    value = pick.draw(_anything)
    node = data
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value

    try:
        dut = parse_scenario(data, "fuzz.yaml")
    except ScenarioError as err:
        assert str(err).startswith("fuzz.yaml")
    else:
        assert isinstance(dut, Scenario)


_yaml_tokens = st.sampled_from([
    "2024-13-45", "2001-02-30", "2024-01-01", "1e400", "1.0e+400", ".nan", ".inf", "-.inf", "0x1F", "0o17",
    "!!binary xyz", "*undefined", "[1, 2", "{a: 1", "'unterminated", "~", "yes", "- a", ": :", "!!python/none",
    "&a [*a]", "1_000", "\t", "%", "@", "`", "!!float abc", "!!int x1", "!!bool maybe", "!!timestamp x",
    "[" * 3000,
])


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=scenario_dicts(), pick=st.data())
def test_corrupted_yaml_text_raises_only_scenario_error(data, pick, tmp_path_factory):
    lines = yaml.safe_dump(data, default_flow_style=None, sort_keys=False).splitlines()
    i = pick.draw(st.integers(0, len(lines) - 1))
    token = pick.draw(_yaml_tokens | st.text(max_size=8))
    line = lines[i]
    cut = pick.draw(st.integers(0, len(line)))
    lines[i] = line[:cut] + token + line[cut + pick.draw(st.integers(0, 6)):]
    path = tmp_path_factory.mktemp("yaml") / "bad.yaml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")

    try:
        dut = load_scenario(path)
    except ScenarioError as err:
        assert str(path) in str(err)
    else:
        assert isinstance(dut, Scenario)


# --------------------------------------------------------------------------
# Scenario.scaled: every length times the factor; validity is preserved.


def _valid_at(scenario: Scenario, points, t: float) -> tuple[np.ndarray, np.ndarray]:
    """(valid, margin): the contract's validity at time t and how far from deciding otherwise."""
    env = scenario.environment()
    obstacles = env.obstacles_at(t)
    p = np.atleast_2d(points)
    clearance = obstacles.clearance(p)
    to_bounds = np.minimum(p - env.lower, env.upper - p).min(axis=1)
    valid = env.in_bounds(p) & (clearance > 0.0)
    return valid, np.minimum(np.abs(clearance), np.abs(to_bounds))


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=scenario_dicts(), factor=st.floats(1e-3, 1e3), t=st.floats(0.0, 50.0),
       fractions=st.lists(st.lists(st.floats(-0.1, 1.1), min_size=3, max_size=3), min_size=1, max_size=8))
def test_scaling_preserves_the_validity_of_scaled_points(data, factor, t, fractions):
    original = parse_scenario(copy.deepcopy(data), "mem.yaml")
    dut = original.scaled(factor)
    f = np.asarray(fractions)[:, : original.dim]
    points = original.lower + f * (original.upper - original.lower)
    # Also points near every obstacle's inflated surface at time t, inside and outside it.
    snap = original.environment().obstacles_at(t)
    d = original.safe_distance
    direction = f[0] - 0.5 + 1e-3
    direction /= np.linalg.norm(direction)
    near = [c + (r + s * max(d, 0.1)) * direction for c, r in zip(snap.centers, snap.radii) for s in f[:, 0] * 2]
    near += [hi + s * max(d, 0.1) * direction for hi in snap.uppers for s in f[:, 0] * 2]
    if near:
        points = np.vstack([points, near])

    valid, margin = _valid_at(original, points, t)
    valid_scaled, _ = _valid_at(dut, factor * points, t)

    scale = 1.0 + float(np.abs(original.bounds).max()) + 3.0 * t  # velocities are at most 3
    decided = margin > 1e-9 * scale  # leave out points on a boundary, where rounding decides
    np.testing.assert_array_equal(valid_scaled[decided], valid[decided])


def test_scaled_scales_every_length_and_keeps_the_rest():
    original = load_scenario("paper-3d")
    dut = original.scaled(0.5)

    assert dut.name == original.name and dut.dim == 3 and dut.description == original.description
    np.testing.assert_allclose(dut.bounds, 0.5 * original.bounds)
    np.testing.assert_allclose(dut.start, 0.5 * original.start)
    np.testing.assert_allclose(dut.goal, 0.5 * original.goal)
    assert dut.goal_tolerance == pytest.approx(0.5 * original.goal_tolerance)
    assert dut.safe_distance == pytest.approx(0.5 * original.safe_distance)
    assert dut.sensors == AutoSensorSpec(original.sensors.count, 0.5 * original.sensors.radius,
                                         0.5 * original.sensors.resolution)
    for got, want in zip(dut.obstacles, original.obstacles, strict=True):
        if isinstance(want, Sphere):
            assert got == Sphere(tuple(0.5 * np.array(want.center)), 0.5 * want.radius)
        else:
            assert got == Box(tuple(0.5 * np.array(want.lower)), tuple(0.5 * np.array(want.upper)))
    for got, want in zip(dut.dynamic_obstacles, original.dynamic_obstacles, strict=True):
        if isinstance(want.motion, LinearMotion):
            np.testing.assert_allclose(got.motion.velocity, 0.5 * np.array(want.motion.velocity))
        else:
            np.testing.assert_allclose(got.motion.waypoints, 0.5 * np.array(want.motion.waypoints))
            assert got.motion.speed == pytest.approx(0.5 * want.motion.speed)
    # Moving obstacles move the same way, scaled: positions at t scale too.
    for t in (0.0, 3.7, 41.0):
        a = original.environment().obstacles_at(t)
        b = dut.environment().obstacles_at(t)
        np.testing.assert_allclose(b.centers, 0.5 * a.centers, atol=1e-12)
        np.testing.assert_allclose(b.radii, 0.5 * a.radii)
        np.testing.assert_allclose(b.lowers, 0.5 * a.lowers, atol=1e-12)
        np.testing.assert_allclose(b.uppers, 0.5 * a.uppers, atol=1e-12)
    # The original is untouched.
    np.testing.assert_array_equal(original.bounds, load_scenario("paper-3d").bounds)


def test_scaled_scales_an_explicit_sensor_list():
    data = {"dim": 2, "bounds": [[0, 10], [0, 10]], "start": [1, 1], "goal": [9, 9],
            "sensors": [{"position": [2, 3], "radius": 4}]}
    dut = parse_scenario(data, "mem.yaml").scaled(2.0)
    assert dut.sensors == [SensorSpec((4.0, 6.0), 8.0)]


@pytest.mark.parametrize("factor", [0.0, -1.0, math.inf, math.nan, True, "2"])
def test_scaled_rejects_a_factor_that_is_not_positive_and_finite(factor):
    with pytest.raises(ValueError, match="metres_per_unit"):
        load_scenario("paper-2d").scaled(factor)
