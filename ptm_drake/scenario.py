"""Scenario files (YAML, version 1 of ``docs/scenario-format.md``).

:func:`load_scenario` takes a path or the name of a bundled scenario
(``paper-2d``, ``paper-200``, ``paper-3d``) and returns a validated
:class:`Scenario`. Every problem with the file raises :class:`ScenarioError`
whose message names the file, the key (with list indices) and the reason.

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

_TOP_KEYS = {
    "name", "description", "dim", "bounds", "start", "goal", "goal_tolerance",
    "safe_distance", "obstacles", "dynamic_obstacles", "sensors",
}
_REQUIRED = ("dim", "bounds", "start", "goal")
_SPHERE_WORDS = ("circle", "sphere")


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


class _Reader:
    """Typed access to the YAML tree that reports errors with their key path."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, reason: str):
        raise ScenarioError(self.source, key, reason)

    def number(self, value: Any, key: str, *, positive=False, nonnegative=False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, f"expected a number, got {type(value).__name__} {short(value)}")
        try:
            x = float(value)
        except OverflowError:
            x = math.inf  # an integer too large for a float
        if not math.isfinite(x):
            self.fail(key, f"expected a finite number, got {short(value)}")
        if positive and x <= 0.0:
            self.fail(key, f"must be > 0, got {short(value)}")
        if nonnegative and x < 0.0:
            self.fail(key, f"must be >= 0, got {short(value)}")
        return x

    def vector(self, value: Any, key: str, dim: int) -> np.ndarray:
        if not isinstance(value, (list, tuple)):
            self.fail(key, f"expected a list of {dim} numbers, got {type(value).__name__}")
        if len(value) != dim:
            self.fail(key, f"expected {dim} coordinates (dim is {dim}), got {len(value)}")
        return np.array([self.number(v, f"{key}[{i}]") for i, v in enumerate(value)], dtype=float)

    def mapping(self, value: Any, key: str, allowed: set[str]) -> dict:
        if not isinstance(value, dict):
            self.fail(key, f"expected a mapping, got {type(value).__name__}")
        for k in value:
            if k not in allowed:
                self.fail(f"{key}.{k}" if key else str(k), f"unknown key (allowed: {', '.join(sorted(allowed))})")
        return value

    def required(self, m: dict, k: str, key: str):
        if k not in m:
            self.fail(f"{key}.{k}" if key else k, "missing required key")
        return m[k]


def _parse_shape(r: _Reader, item: Any, key: str, dim: int, dynamic: bool):
    if not isinstance(item, dict):
        r.fail(key, f"expected a mapping, got {type(item).__name__}")
    kind = r.required(item, "type", key)
    motion_keys = {"velocity", "waypoints", "speed"} if dynamic else set()
    if kind in _SPHERE_WORDS:
        r.mapping(item, key, {"type", "center", "radius"} | motion_keys)
        radius = r.number(r.required(item, "radius", key), f"{key}.radius", nonnegative=True)
        if dynamic and "waypoints" in item and "center" in item:
            r.fail(f"{key}.center", "give either center or waypoints, not both")
        if dynamic and "waypoints" in item:
            center = None
        else:
            center = r.vector(r.required(item, "center", key), f"{key}.center", dim)
        shape = ("sphere", center, radius)
    elif kind == "box":
        r.mapping(item, key, {"type", "min", "max"} | motion_keys)
        lo = r.vector(r.required(item, "min", key), f"{key}.min", dim)
        hi = r.vector(r.required(item, "max", key), f"{key}.max", dim)
        bad = np.nonzero(lo > hi)[0]
        if bad.size:
            i = int(bad[0])
            r.fail(f"{key}.min[{i}]", f"min > max ({lo[i]:g} > {hi[i]:g})")
        shape = ("box", lo, hi)
    else:
        r.fail(f"{key}.type", f"unknown obstacle type {short(kind)} (expected circle, sphere or box)")
    return shape


def _parse_motion(r: _Reader, item: dict, key: str, dim: int):
    has_v = "velocity" in item
    has_w = "waypoints" in item
    if has_v and has_w:
        r.fail(f"{key}.velocity", "give either velocity or waypoints, not both")
    if not has_v and not has_w:
        r.fail(key, "a dynamic obstacle needs velocity or waypoints")
    if has_v:
        if "speed" in item:
            r.fail(f"{key}.speed", "speed goes with waypoints, not with velocity")
        return LinearMotion(tuple(r.vector(item["velocity"], f"{key}.velocity", dim)))
    wps = item["waypoints"]
    if not isinstance(wps, list) or not wps:
        r.fail(f"{key}.waypoints", "expected a non-empty list of points")
    pts = tuple(tuple(r.vector(w, f"{key}.waypoints[{i}]", dim)) for i, w in enumerate(wps))
    speed = r.number(r.required(item, "speed", key), f"{key}.speed", nonnegative=True)
    return WaypointMotion(pts, speed)


def _build(shape, center_override=None):
    kind, a, b = shape
    if kind == "sphere":
        c = a if center_override is None else center_override
        return Sphere(tuple(map(float, c)), float(b))
    return Box(tuple(map(float, a)), tuple(map(float, b)))


def parse_scenario(data: Any, source: str = "<string>") -> Scenario:
    """Validate a parsed YAML tree and build a :class:`Scenario`."""
    r = _Reader(source)
    if data is None:
        r.fail("", "the file is empty")
    if not isinstance(data, dict):
        r.fail("", f"expected a mapping of the scenario's keys (dim, bounds, start, goal, ...), "
                   f"got {type(data).__name__} {short(data)}")
    r.mapping(data, "", _TOP_KEYS)
    for k in _REQUIRED:
        r.required(data, k, "")
    dim = data["dim"]
    if isinstance(dim, bool) or not isinstance(dim, int) or dim not in (2, 3):
        r.fail("dim", f"must be 2 or 3, got {short(dim)}")
    bounds = data["bounds"]
    if not isinstance(bounds, list) or len(bounds) != dim:
        r.fail("bounds", f"expected {dim} [min, max] pairs (dim is {dim})")
    lower = np.empty(dim)
    upper = np.empty(dim)
    for i, pair in enumerate(bounds):
        if not isinstance(pair, list) or len(pair) != 2:
            r.fail(f"bounds[{i}]", "expected a [min, max] pair")
        lower[i] = r.number(pair[0], f"bounds[{i}][0]")
        upper[i] = r.number(pair[1], f"bounds[{i}][1]")
        if lower[i] > upper[i]:
            r.fail(f"bounds[{i}]", f"min > max ({lower[i]:g} > {upper[i]:g})")
    with np.errstate(over="ignore", invalid="ignore"):
        diagonal = float(np.linalg.norm(upper - lower))
    if not math.isfinite(diagonal):
        r.fail("bounds", f"the bounds are too large: their diagonal overflows ({(upper - lower).tolist()} wide)")
    if diagonal == 0.0:
        r.fail("bounds", "the bounds enclose a single point (min == max on every axis): nothing to plan in")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        r.fail("name", "expected a non-empty string")
    description = data.get("description", "")
    if not isinstance(description, str):
        r.fail("description", "expected a string")
    start = r.vector(data["start"], "start", dim)
    goal = r.vector(data["goal"], "goal", dim)
    tol = r.number(data.get("goal_tolerance", 0.5), "goal_tolerance", nonnegative=True)
    safe = r.number(data.get("safe_distance", 0.0), "safe_distance", nonnegative=True)

    obstacles: list[Sphere | Box] = []
    raw = data.get("obstacles")
    raw = [] if raw is None else raw
    if not isinstance(raw, list):
        r.fail("obstacles", "expected a list")
    for i, item in enumerate(raw):
        obstacles.append(_build(_parse_shape(r, item, f"obstacles[{i}]", dim, dynamic=False)))

    dynamic: list[DynamicObstacle] = []
    raw = data.get("dynamic_obstacles")
    raw = [] if raw is None else raw
    if not isinstance(raw, list):
        r.fail("dynamic_obstacles", "expected a list")
    for i, item in enumerate(raw):
        key = f"dynamic_obstacles[{i}]"
        shape = _parse_shape(r, item, key, dim, dynamic=True)
        motion = _parse_motion(r, item, key, dim)
        override = None
        if isinstance(motion, WaypointMotion):
            override = np.asarray(motion.waypoints[0])
            if shape[0] == "box":
                lo, hi = shape[1], shape[2]
                half = 0.5 * (hi - lo)
                shape = ("box", override - half, override + half)
        dynamic.append(DynamicObstacle(_build(shape, override), motion))

    sensors = _parse_sensors(r, data.get("sensors"), dim)

    for label, point in (("start", start), ("goal", goal)):
        if np.any(point < lower) or np.any(point > upper):
            r.fail(label, f"{point.tolist()} lies outside bounds {np.stack([lower, upper], 1).tolist()}")
    sc = Scenario(
        name=name, dim=dim, lower=lower, upper=upper, start=start, goal=goal,
        goal_tolerance=tol, safe_distance=safe, obstacles=obstacles,
        dynamic_obstacles=dynamic, sensors=sensors, description=description, source=source,
    )
    named = [(f"obstacles[{i}]", o) for i, o in enumerate(obstacles)]
    named += [(f"dynamic_obstacles[{i}]", d.shape_at(0.0, lower, upper)) for i, d in enumerate(dynamic)]
    for label, point in (("start", start), ("goal", goal)):
        for key, shape in named:
            d = _shape_distance(point, shape)
            if d <= safe:
                r.fail(label, f"{point.tolist()} lies inside the inflated obstacle {key} "
                              f"(distance {d:.3g} <= safe_distance {safe:g})")
    return sc


def _shape_distance(point: np.ndarray, shape: Sphere | Box) -> float:
    p = point[None, :]
    if isinstance(shape, Sphere):
        return float(point_sphere_distance(p, np.array([shape.center]), np.array([shape.radius]))[0, 0])
    return float(point_box_distance(p, np.array([shape.lower]), np.array([shape.upper]))[0, 0])


def _parse_sensors(r: _Reader, raw: Any, dim: int):
    if raw is None:
        return None
    if isinstance(raw, dict):
        r.mapping(raw, "sensors", {"count", "radius", "resolution"})
        count = r.required(raw, "count", "sensors")
        if isinstance(count, bool) or not isinstance(count, int) or count < 0:
            r.fail("sensors.count", f"expected a non-negative integer, got {short(count)}")
        radius = r.number(r.required(raw, "radius", "sensors"), "sensors.radius", nonnegative=True)
        res = raw.get("resolution")
        if res is not None:
            res = r.number(res, "sensors.resolution", positive=True)
        return AutoSensorSpec(count, radius, res)
    if not isinstance(raw, list):
        r.fail("sensors", "expected a list of {position, radius} or a mapping {count, radius}")
    out = []
    for i, item in enumerate(raw):
        key = f"sensors[{i}]"
        r.mapping(item, key, {"position", "radius"})
        pos = r.vector(r.required(item, "position", key), f"{key}.position", dim)
        rad = r.number(r.required(item, "radius", key), f"{key}.radius", nonnegative=True)
        out.append(SensorSpec(tuple(map(float, pos)), rad))
    return out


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
