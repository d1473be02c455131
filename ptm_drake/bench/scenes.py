"""Benchmark scenes: picklable descriptions that any worker process turns into a fresh Problem.

A :class:`SceneSpec` names a scene and says how to build its
:class:`~ptm_drake.problem.Problem`: a scenario (file or bundled name), a
MovingAI query, a ROS map with a start and goal, or a kind registered by a
plugin (``ptm_drake.systems`` registers ``robot``: ddr_arm planned with Drake's
collision checker; this package never imports ``ptm_drake.systems``). Specs hold plain
data only, so they travel to local worker processes and to Dask workers;
:func:`problem_for` builds a new Problem per run (fresh query counters)
from a per-process cache of what is expensive to load.
"""

from __future__ import annotations

import functools
import importlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

__all__ = ["SceneSpec", "resolve_scenes", "problem_for", "register_scene_kind", "SCENE_KINDS",
           "reference_length_2d", "reference_sides", "MAX_REFERENCE_OBSTACLES"]

SCENE_KINDS: dict[str, str] = {}
"""Plugin scene kinds: the entry key (e.g. ``robot``) -> "module:function" building the Problem
from the spec's params (called in the worker; the module is imported there)."""

MAX_REFERENCE_OBSTACLES = 400
"""2D scenes with more obstacles get no visibility-graph reference (its graph grows quadratically)."""


def reference_sides(obstacles: int) -> int:
    """Polygon sides per obstacle outline for the reference: 96 up to 50 obstacles, fewer beyond
    (about 4800 vertices in all, at least 16 sides: a circle's outline is then at most 2 % of
    its radius longer, so the reference stays within a fraction of a percent)."""
    return 96 if obstacles <= 50 else max(16, 4800 // obstacles)


def register_scene_kind(key: str, factory: str) -> None:
    """Let experiment entries ``{scenario: ..., KEY: {...}}`` build problems with ``factory``,
    "module:function" called as ``function(scenario=..., **params) -> Problem``."""
    if ":" not in factory:
        raise ValueError(f"factory must be 'module:function', got {factory!r}")
    SCENE_KINDS[key] = factory


@dataclass(frozen=True)
class SceneSpec:
    name: str
    kind: str
    """"scenario", "movingai", "ros_map", or a registered plugin kind."""
    params: dict[str, Any] = field(default_factory=dict)
    reference_length: float | None = None
    """Length of a reference path (visibility-graph shortest path in 2D, the .scen optimum), or None."""
    dim: int = 2
    factory: str = ""
    """For plugin kinds: "module:function" building the Problem (carried along, so workers
    need no registration of their own)."""


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


# --------------------------------------------------------------------------- resolving entries


def resolve_scenes(entry: Any, *, key: str, source: str, base: Path, fail: Callable) -> list[SceneSpec]:
    """The scenes of one ``scenarios`` entry (see docs/benchmarking.md), an entry the experiment
    format (:data:`ptm_drake.formats.EXPERIMENT`) has checked: its keys, types and ranges. Here:
    files and bundled names that exist and load, buckets that have queries, starts and goals in
    free space, plugin kinds that are registered. ``fail(key, reason)`` raises."""
    if isinstance(entry, str):
        return [_scenario_scene(entry, key=key, base=base, fail=fail)]
    if "movingai" in entry:
        return _movingai_scenes(entry, key=key, base=base, fail=fail)
    if "ros_map" in entry:
        return [_ros_scene(entry, key=key, base=base, fail=fail)]
    if "scenario" in entry:
        plugins = [k for k in entry if k in SCENE_KINDS]
        allowed = {"scenario", "name", *SCENE_KINDS}
        bad = sorted(set(map(str, entry)) - allowed)
        if bad:
            hint = " (robot scenes need the Drake system: run through the ptm-drake command)" \
                if bad[0] == "robot" else ""
            fail(f"{key}.{bad[0]}", f"unknown key{hint}")
        base_scene = _scenario_scene(entry["scenario"], key=f"{key}.scenario", base=base, fail=fail)
        if not plugins:
            if "name" in entry:
                return [SceneSpec(_name(entry["name"], f"{key}.name", fail), base_scene.kind, base_scene.params,
                                  base_scene.reference_length, base_scene.dim)]
            return [base_scene]
        kind = plugins[0]
        params = entry[kind] if entry[kind] is not None else {}
        if not isinstance(params, dict):
            fail(f"{key}.{kind}", f"expected a mapping, got {_short(params)}")
        return [_plugin_scene(kind, base_scene, params, entry.get("name"), key=f"{key}.{kind}", fail=fail)]
    fail(key, "expected one of the keys scenario, movingai, ros_map")


def _name(value, key, fail) -> str:
    if not isinstance(value, str) or not value.strip() or len(value) > 120 or "\n" in value:
        fail(key, f"expected a one-line name of at most 120 characters, got {_short(value)}")
    return value.strip()


def _scenario_ref(value: Any, *, key: str, base: Path, fail: Callable) -> str:
    """A scenario file (absolute path) or a bundled name."""
    from ptm_drake.scenario import bundled_scenarios

    if not isinstance(value, str) or not value:
        fail(key, f"expected a scenario file or bundled name, got {_short(value)}")
    if value.endswith((".yaml", ".yml")) or "/" in value:
        path = (base / value).resolve()
        if not path.is_file():
            fail(key, f"no such scenario file: {path}")
        return str(path)
    if value not in bundled_scenarios():
        fail(key, f"no bundled scenario {value!r} (bundled: {', '.join(bundled_scenarios())}; "
                  f"files must end in .yaml)")
    return value


def _scenario_scene(value: Any, *, key: str, base: Path, fail: Callable) -> SceneSpec:
    from ptm_drake.scenario import ScenarioError

    ref = _scenario_ref(value, key=key, base=base, fail=fail)
    try:
        scenario = _load_scenario(ref)
    except ScenarioError as exc:
        fail(key, str(exc))
    reference = reference_length_2d(ref) if scenario.dim == 2 else None
    return SceneSpec(scenario.name, "scenario", {"scenario": ref}, reference, scenario.dim)


def _plugin_scene(kind: str, base_scene: SceneSpec, params: dict, name, *, key: str, fail: Callable) -> SceneSpec:
    validate = _import(SCENE_KINDS[kind] + "_check") if _has(SCENE_KINDS[kind] + "_check") else None
    params = {str(k): v for k, v in params.items()}
    if validate is not None:
        try:
            label, dim = validate(scenario=base_scene.params["scenario"], **params)
        except (ValueError, TypeError) as exc:
            fail(key, str(exc))
    else:
        label, dim = f"{base_scene.name}/{kind}", base_scene.dim
    scene_name = _name(name, f"{key}.name", fail) if name is not None else label
    return SceneSpec(scene_name, kind, {"scenario": base_scene.params["scenario"], **params}, None, dim,
                     factory=SCENE_KINDS[kind])


def _movingai_scenes(entry: dict, *, key: str, base: Path, fail: Callable) -> list[SceneSpec]:
    from ptm_drake.maps import MapError, load_movingai_map, load_movingai_scen, query_problem

    map_path = (base / entry["movingai"]).resolve()
    scen_path = (base / entry["scen"]).resolve()
    safe = float(entry.get("safe_distance", 0.0))
    tol = float(entry.get("goal_tolerance", 0.5))
    per_bucket = entry.get("per_bucket", 1)
    try:
        grid_map = load_movingai_map(map_path)
        queries = load_movingai_scen(scen_path)
    except MapError as exc:
        fail(key, str(exc))
    buckets_present = sorted({q.bucket for q in queries})
    buckets = entry.get("buckets", buckets_present)
    scenes = []
    for b in buckets:
        chosen = [q for q in queries if q.bucket == b][:per_bucket]
        if not chosen:
            fail(f"{key}.buckets", f"bucket {b} has no queries in {scen_path.name} "
                                   f"(buckets: {buckets_present[0]}-{buckets_present[-1]})")
        for i, q in enumerate(chosen):
            name = f"{grid_map.name}-b{b}-{i}"
            try:
                query_problem(grid_map, q, safe_distance=safe, goal_tolerance=tol, name=name)
            except MapError as exc:
                fail(f"{key}.buckets", f"bucket {b} query {i}: {exc}")
            scenes.append(SceneSpec(name, "movingai", {
                "map": str(map_path), "start": list(q.start), "goal": list(q.goal), "safe_distance": safe,
                "goal_tolerance": tol}, float(q.optimal_length), 2))
    return scenes


def _ros_scene(entry: dict, *, key: str, base: Path, fail: Callable) -> SceneSpec:
    from ptm_drake.maps import MapError, load_ros_map, map_problem

    path = (base / entry["ros_map"]).resolve()
    safe = float(entry.get("safe_distance", 0.0))
    tol = float(entry.get("goal_tolerance", 0.5))
    try:
        grid_map = load_ros_map(path)
        name = _name(entry["name"], f"{key}.name", fail) if "name" in entry else grid_map.name
        map_problem(grid_map, start=entry["start"], goal=entry["goal"], safe_distance=safe, goal_tolerance=tol,
                    name=name)
    except MapError as exc:
        fail(key, str(exc))
    return SceneSpec(name, "ros_map", {"map": str(path), "start": [float(x) for x in entry["start"]],
                                       "goal": [float(x) for x in entry["goal"]], "safe_distance": safe,
                                       "goal_tolerance": tol}, None, 2)


# --------------------------------------------------------------------------- building problems


@functools.lru_cache(maxsize=64)
def _load_scenario(ref: str):
    from ptm_drake.scenario import load_scenario

    return load_scenario(ref)


@functools.lru_cache(maxsize=64)
def _scenario_problem(ref: str):
    from ptm_drake.scenario import build_problem

    return build_problem(_load_scenario(ref))


@functools.lru_cache(maxsize=256)
def reference_length_2d(ref: str) -> float | None:
    """The visibility-graph shortest length of a 2D scenario's static map (None when it has
    too many obstacles for the graph, or no path)."""
    from ptm_drake.shortest_path import visibility_graph_shortest_path

    problem = _scenario_problem(ref)
    obstacles = problem.validity.obstacles
    if problem.space.dim != 2 or obstacles.count > MAX_REFERENCE_OBSTACLES:
        return None
    _, length = visibility_graph_shortest_path(problem.space, obstacles, problem.start, problem.goal,
                                               sides=reference_sides(obstacles.count))
    return float(length) if math.isfinite(length) else None


@functools.lru_cache(maxsize=64)
def _map_problem(kind: str, path: str, start: tuple, goal: tuple, safe: float, tol: float):
    from ptm_drake.maps import load_movingai_map, load_ros_map, map_problem

    grid_map = load_movingai_map(path) if kind == "movingai" else load_ros_map(path)
    return map_problem(grid_map, start=start, goal=goal, safe_distance=safe, goal_tolerance=tol)


def _has(target: str) -> bool:
    module, _, name = target.partition(":")
    try:
        return hasattr(importlib.import_module(module), name)
    except ImportError:
        return False


def _import(target: str):
    module, _, name = target.partition(":")
    return getattr(importlib.import_module(module), name)


def problem_for(spec: SceneSpec):
    """A new Problem for one run of the scene (query counters at zero)."""
    from ptm_drake.occupancy import GridMotionValidator, GridValidityChecker
    from ptm_drake.problem import Problem
    from ptm_drake.space import ObstacleMotionValidator, ObstacleValidityChecker

    if spec.kind == "scenario":
        p = _scenario_problem(spec.params["scenario"])
        obstacles = p.validity.obstacles
        return Problem(p.space, ObstacleValidityChecker(p.space, obstacles), ObstacleMotionValidator(p.space, obstacles),
                       p.start, p.goal, p.goal_tolerance, sensors=p.sensors, name=spec.name)
    if spec.kind in ("movingai", "ros_map"):
        q = spec.params
        p = _map_problem(spec.kind, q["map"], tuple(q["start"]), tuple(q["goal"]), float(q["safe_distance"]),
                         float(q["goal_tolerance"]))
        if isinstance(p.validity, ObstacleValidityChecker):
            validity = ObstacleValidityChecker(p.space, p.validity.obstacles)
            motion = ObstacleMotionValidator(p.space, p.validity.obstacles)
        else:
            field_, inflation = p.validity.field, p.validity.inflation
            validity = GridValidityChecker(field_, p.space, inflation=inflation)
            motion = GridMotionValidator(field_, p.space, inflation=inflation)
        return Problem(p.space, validity, motion, p.start, p.goal, p.goal_tolerance, sensors=p.sensors,
                       name=spec.name)
    if spec.factory:
        return _import(spec.factory)(name=spec.name, **spec.params)
    raise ValueError(f"scene {spec.name!r}: unknown kind {spec.kind!r}")
