"""Scenario fuzzing: a seeded mutator of scenario YAML trees and the outcome of one case.

Used by tests/test_fuzz_scenarios.py (a few thousand cases) and
benchmarks/fuzz_scenarios.py (as many as asked). Every mutation starts from a
bundled scenario (``ptm_drake/scenarios/*.yaml``) or a suite scene
(``ptm_drake/bench/suite/*.yaml``) and changes its tree or its text; a case
passes when loading, building the problem and a short plan either succeed or
raise the documented error (:class:`ptm_drake.config.ConfigError` and its
subclasses), within a wall-time bound, and the plan stops within 0.1 s of its
time limit.
"""

from __future__ import annotations

import copy
import math
from typing import Any

__all__ = ["LENGTH_KEYS", "scale_tree"]

LENGTH_KEYS = frozenset({
    "bounds", "start", "goal", "goal_tolerance", "safe_distance", "center", "radius", "min", "max",
    "position", "velocity", "waypoints", "speed", "resolution",
})
"""Keys of a scenario tree whose numbers are lengths (or lengths per second): what a change of
unit multiplies. ``dim`` and ``sensors.count`` are not lengths."""


def _scale_numbers(value: Any, k: float) -> Any:
    if isinstance(value, bool):
        return value
    if isinstance(value, (int, float)):
        x = value * k
        return int(x) if isinstance(value, int) and float(x).is_integer() and math.isfinite(x) else x
    if isinstance(value, list):
        return [_scale_numbers(v, k) for v in value]
    return value


def scale_tree(tree: Any, k: float) -> Any:
    """A copy of a scenario YAML tree with every length multiplied by ``k`` (the file a user
    would write in another unit: ``k = 1000`` turns metres into millimetres)."""
    def walk(node: Any) -> Any:
        if isinstance(node, dict):
            return {key: (_scale_numbers(v, k) if key in LENGTH_KEYS else walk(v)) for key, v in node.items()}
        if isinstance(node, list):
            return [walk(v) for v in node]
        return node

    return walk(copy.deepcopy(tree))
