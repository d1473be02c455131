"""Scenario files (YAML, version 1 of ``docs/scenario-format.md``).

:func:`load_scenario` takes a path or the name of a bundled scenario
(``paper-2d``, ``paper-200``, ``paper-3d``) and returns a validated
:class:`Scenario`. Every problem with the file raises :class:`ScenarioError`
whose message names the file, the key (with list indices) and the reason.
The keys, types, lengths and ranges are :data:`ptm_drake.formats.SCENARIO`, the
definition ``ptm-drake schema scenario`` writes the JSON Schema from; this
module adds the checks a schema cannot make (geometry, start and goal).

Extensions to the contract (all optional, so every valid file stays valid):
``sensors.resolution`` (grid cell size for automatic deployment; default: from
the scene, see :func:`ptm_drake.sensors.auto_resolution`, so a map written in
millimetres deploys as the one in metres; an explicit one needing more than
:data:`ptm_drake.sensors.MAX_GRID_CELLS` cells is refused).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ptm_drake.config import ConfigError, parse_yaml, read_yaml_file, short
from ptm_drake.environment import DynamicObstacle, Environment, LinearMotion, WaypointMotion
from ptm_drake.formats import SCENARIO, Context
from ptm_drake.geometry import Box, ObstacleSet, Sphere, point_box_distance, point_sphere_distance

log = logging.getLogger(__name__)

__all__ = [
    "ScenarioError",
    "Scenario",
    "SensorSpec",
    "AutoSensorSpec",
    "load_scenario",
    "parse_scenario",
    "bundled_scenarios",
]



class ScenarioError(ConfigError):
    """A scenario file is malformed; the message says file, key and reason."""


@dataclass(frozen=True)
class SensorSpec:
    """One visual sensor: position and coverage radius."""

    position: tuple[float, ...]
    radius: float


@dataclass(frozen=True)
class AutoSensorSpec:
    """Automatic deployment: ``count`` sensors of ``radius`` on a grid."""

    count: int
    radius: float
    resolution: float | None = None
    """Cell size of the deployment grid; None: from the scene (the larger of the size that
    tiles the bounds in ``ptm_drake.sensors.GRID_CELLS`` cells and radius / 5, at most 1/16 of the longest extent)."""


@dataclass
class Scenario:
    """A validated scenario. Arrays are float numpy arrays."""

    name: str
    dim: int
    lower: np.ndarray
    upper: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    goal_tolerance: float = 0.5
    safe_distance: float = 0.0
    obstacles: list[Sphere | Box] = field(default_factory=list)
    dynamic_obstacles: list[DynamicObstacle] = field(default_factory=list)
    sensors: list[SensorSpec] | AutoSensorSpec | None = None
    description: str = ""
    source: str = "<string>"

    @property
    def bounds(self) -> np.ndarray:
        return np.stack([self.lower, self.upper], axis=1)

    def environment(self) -> Environment:
        spheres = [o for o in self.obstacles if isinstance(o, Sphere)]
        boxes = [o for o in self.obstacles if isinstance(o, Box)]
        static = ObstacleSet(self.dim, spheres, boxes, self.safe_distance)
        return Environment(self.lower.copy(), self.upper.copy(), static, list(self.dynamic_obstacles))

    def scaled(self, metres_per_unit: float) -> "Scenario":
        """A copy with every length multiplied by ``metres_per_unit`` (e.g. units to metres).

        Scaled: bounds, start, goal, goal tolerance, safe distance, obstacle
        centres, radii and corners, dynamic obstacles' velocities, waypoints
        and speeds, sensor positions and radii (and an automatic deployment's
        radius and grid resolution). Unchanged: name, description, source,
        sensor count and time. A point p is valid at time t in this scenario
        exactly when ``metres_per_unit * p`` is valid at t in the copy (up to
        rounding).
        """
        k = metres_per_unit
        if isinstance(k, bool) or not isinstance(k, (int, float, np.floating, np.integer)):
            raise ValueError(f"metres_per_unit must be a number, got {type(k).__name__} {k!r}")
        k = float(k)
        if not (math.isfinite(k) and k > 0.0):
            raise ValueError(f"metres_per_unit must be a positive finite number, got {metres_per_unit!r}")

        def vec(v) -> tuple[float, ...]:
            return tuple(float(k * x) for x in v)

        def shape(o: Sphere | Box) -> Sphere | Box:
            if isinstance(o, Sphere):
                return Sphere(vec(o.center), k * float(o.radius))
            return Box(vec(o.lower), vec(o.upper))

        def motion(m: LinearMotion | WaypointMotion) -> LinearMotion | WaypointMotion:
            if isinstance(m, LinearMotion):
                return LinearMotion(vec(m.velocity))
            return WaypointMotion(tuple(vec(w) for w in m.waypoints), k * float(m.speed))

        sensors = self.sensors
        if isinstance(sensors, AutoSensorSpec):
            res = None if sensors.resolution is None else k * sensors.resolution
            sensors = AutoSensorSpec(sensors.count, k * sensors.radius, res)
        elif sensors is not None:
            sensors = [SensorSpec(vec(s.position), k * s.radius) for s in sensors]
        return Scenario(
            name=self.name, dim=self.dim, lower=k * self.lower, upper=k * self.upper,
            start=k * self.start, goal=k * self.goal, goal_tolerance=k * self.goal_tolerance,
            safe_distance=k * self.safe_distance, obstacles=[shape(o) for o in self.obstacles],
            dynamic_obstacles=[DynamicObstacle(shape(d.shape), motion(d.motion)) for d in self.dynamic_obstacles],
            sensors=sensors, description=self.description, source=self.source,
        )


def _build(shape: dict, center=None) -> Sphere | Box:
    """A checked obstacle mapping as a shape (a sphere at ``center`` when given)."""
    if "radius" in shape:
        c = shape["center"] if center is None else center
        return Sphere(tuple(map(float, c)), float(shape["radius"]))
    return Box(tuple(map(float, shape["min"])), tuple(map(float, shape["max"])))


def _check_box(fail, shape: dict, key: str) -> None:
    if "min" in shape:
        bad = np.nonzero(shape["min"] > shape["max"])[0]
        if bad.size:
            i = int(bad[0])
            fail(f"{key}.min[{i}]", f"min > max ({shape['min'][i]:g} > {shape['max'][i]:g})")


def parse_scenario(data: Any, source: str = "<string>") -> Scenario:
    """Validate a parsed YAML tree and build a :class:`Scenario`.

    The keys, types, lengths and ranges are :data:`ptm_drake.formats.SCENARIO` (the definition
    the JSON Schema is written from); what follows it here is what a schema cannot say:
    boxes' min <= max, bounds that span something, start and goal inside the bounds and
    outside every inflated obstacle.
    """
    def fail(key: str, reason: str):
        raise ScenarioError(source, key, reason)

    if data is None:
        fail("", "the file is empty")
    if not isinstance(data, dict):
        fail("", f"expected a mapping of the scenario's keys (dim, bounds, start, goal, ...), "
                 f"got {type(data).__name__} {short(data)}")
    tree = SCENARIO.check(data, "", Context(fail))
    dim = tree["dim"]
    lower, upper = tree["bounds"][:, 0].copy(), tree["bounds"][:, 1].copy()
    with np.errstate(over="ignore", invalid="ignore"):
        diagonal = float(np.linalg.norm(upper - lower))
    if not math.isfinite(diagonal):
        fail("bounds", f"the bounds are too large: their diagonal overflows ({(upper - lower).tolist()} wide)")
    if diagonal == 0.0:
        fail("bounds", "the bounds enclose a single point (min == max on every axis): nothing to plan in")
    name = tree.get("name", Path(source).stem)
    start, goal = tree["start"], tree["goal"]
    safe = tree["safe_distance"]

    obstacles: list[Sphere | Box] = []
    for i, item in enumerate(tree["obstacles"]):
        _check_box(fail, item, f"obstacles[{i}]")
        obstacles.append(_build(item))

    dynamic: list[DynamicObstacle] = []
    for i, item in enumerate(tree["dynamic_obstacles"]):
        _check_box(fail, item, f"dynamic_obstacles[{i}]")
        if "velocity" in item:
            dynamic.append(DynamicObstacle(_build(item), LinearMotion(tuple(item["velocity"]))))
            continue
        motion = WaypointMotion(tuple(tuple(w) for w in item["waypoints"]), item["speed"])
        first = np.asarray(motion.waypoints[0])
        if "min" in item:  # a box keeps its size, centred on the first waypoint
            half = 0.5 * (item["max"] - item["min"])
            item = {"min": first - half, "max": first + half}
        dynamic.append(DynamicObstacle(_build(item, first), motion))

    sensors = _sensors(tree.get("sensors"))

    for label, point in (("start", start), ("goal", goal)):
        if np.any(point < lower) or np.any(point > upper):
            fail(label, f"{point.tolist()} lies outside bounds {np.stack([lower, upper], 1).tolist()}")
    sc = Scenario(
        name=name, dim=dim, lower=lower, upper=upper, start=start, goal=goal,
        goal_tolerance=tree["goal_tolerance"], safe_distance=safe, obstacles=obstacles,
        dynamic_obstacles=dynamic, sensors=sensors, description=tree["description"], source=source,
    )
    named = [(f"obstacles[{i}]", o) for i, o in enumerate(obstacles)]
    named += [(f"dynamic_obstacles[{i}]", d.shape_at(0.0, lower, upper)) for i, d in enumerate(dynamic)]
    for label, point in (("start", start), ("goal", goal)):
        for key, shape in named:
            d = _shape_distance(point, shape)
            if d <= safe:
                fail(label, f"{point.tolist()} lies inside the inflated obstacle {key} "
                            f"(distance {d:.3g} <= safe_distance {safe:g})")
    return sc


def _shape_distance(point: np.ndarray, shape: Sphere | Box) -> float:
    p = point[None, :]
    if isinstance(shape, Sphere):
        return float(point_sphere_distance(p, np.array([shape.center]), np.array([shape.radius]))[0, 0])
    return float(point_box_distance(p, np.array([shape.lower]), np.array([shape.upper]))[0, 0])


def _sensors(spec):
    if spec is None:
        return None
    if isinstance(spec, dict):
        return AutoSensorSpec(spec["count"], spec["radius"], spec.get("resolution"))
    return [SensorSpec(tuple(map(float, s["position"])), s["radius"]) for s in spec]


def bundled_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package."""
    root = resources.files("ptm_drake") / "scenarios"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".yaml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a scenario from a YAML file, or a bundled one by name."""
    path = Path(name_or_path)
    if path.is_file():
        source = str(path)
        # At most MAX_YAML_BYTES, nested at most MAX_YAML_DEPTH levels: else one ScenarioError line.
        data = read_yaml_file(path, source, error=ScenarioError)
    elif str(name_or_path) in bundled_scenarios():
        res = resources.files("ptm_drake") / "scenarios" / f"{name_or_path}.yaml"
        source = f"{name_or_path} (bundled)"
        data = parse_yaml(res.read_text(encoding="utf-8"), source, error=ScenarioError)
    else:
        if path.suffix in (".yaml", ".yml") or path.parent != Path("."):
            raise ScenarioError(str(path), "", "no such file")
        raise ScenarioError(str(name_or_path), "", f"no such file or bundled scenario "
                            f"(bundled: {', '.join(bundled_scenarios())})")
    scenario = parse_scenario(data, source)
    log.debug("scenario %s from %s: dim %d, %d obstacles, %d moving", scenario.name, source, scenario.dim,
              len(scenario.obstacles), len(scenario.dynamic_obstacles))
    return scenario


def build_problem(scenario: Scenario, time: float = 0.0):
    """The :class:`~ptm_drake.problem.Problem` of a scenario, obstacles frozen at ``time``.

    Sensors given explicitly are used as they are; an automatic deployment
    (``sensors: {count, radius}``) is computed here, greedily, on the
    occupancy grid of the obstacles at ``time`` (its cell size from the scene, or
    ``sensors.resolution``). A resolution needing more cells than the budget, or more
    sensors than the grid has free cells, raises :class:`ScenarioError`.
    """
    from ptm_drake.problem import Problem
    from ptm_drake.sensors import GridBudgetError, SensorField, deploy_greedy, occupancy_grid
    from ptm_drake.space import TimeIndexedValidityChecker

    env = scenario.environment()
    validity, motion = TimeIndexedValidityChecker(env).at_time(time)
    sensors = None
    spec = scenario.sensors
    if isinstance(spec, AutoSensorSpec):
        try:
            grid = occupancy_grid(validity, env.lower, env.upper, spec.resolution, radius=spec.radius)
        except GridBudgetError as exc:
            raise ScenarioError(scenario.source, "sensors.resolution", str(exc)) from None
        n_free = int(grid.free.sum())
        if spec.count > n_free:
            raise ScenarioError(scenario.source, "sensors.count",
                                f"{spec.count} sensors, but the deployment grid ({' x '.join(map(str, grid.shape))} "
                                f"cells of {grid.resolution:.4g}) has only {n_free} free cells, one sensor each; "
                                f"give fewer sensors or a finer sensors.resolution")
        sensors = deploy_greedy(grid, spec.count, spec.radius)
        validity.state_checks = 0
    elif spec:
        sensors = SensorField([s.position for s in spec], [s.radius for s in spec])
    return Problem(validity.space, validity, motion, scenario.start, scenario.goal,
                   scenario.goal_tolerance, sensors=sensors, name=scenario.name)
