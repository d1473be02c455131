"""The planners, one per module, and a registry by contract name."""

from __future__ import annotations

import dataclasses

import numpy as np

from ptm_drake.planners.base import Planner, coerce_option
from ptm_drake.planners.bp_rrt_star import BPRRTStar, BPRRTStarOptions
from ptm_drake.planners.dw_rrt import DWRRT, DWRRTOptions
from ptm_drake.planners.extended_rrt import ExtendedRRT, ExtendedRRTOptions
from ptm_drake.planners.goal_bias_rrt import GoalBiasRRT, GoalBiasRRTOptions
from ptm_drake.planners.irpa import IRPA, IRPAOptions
from ptm_drake.planners.rrt import RRT, RRTOptions
from ptm_drake.planners.rrt_connect import RRTConnect, RRTConnectOptions
from ptm_drake.planners.rrt_star import RRTStar, RRTStarOptions

__all__ = [
    "Planner", "PLANNERS", "make_planner", "parse_options",
    "RRT", "RRTOptions", "GoalBiasRRT", "GoalBiasRRTOptions", "ExtendedRRT", "ExtendedRRTOptions",
    "RRTStar", "RRTStarOptions", "RRTConnect", "RRTConnectOptions", "IRPA", "IRPAOptions",
    "DWRRT", "DWRRTOptions",
    "BPRRTStar", "BPRRTStarOptions",
]

PLANNERS: dict[str, type[Planner]] = {
    cls.name: cls for cls in (RRT, GoalBiasRRT, ExtendedRRT, RRTStar, RRTConnect, IRPA, DWRRT, BPRRTStar)
}

_OMPL_PREFIX = "ompl:"


def _ompl_planners(name: str):
    """The OMPL adapter module, imported on first use so the package works without ompl."""
    try:
        from ptm_drake.planners import ompl_planner
    except ImportError as exc:
        if not (exc.name or "").startswith("ompl"):
            raise
        raise ValueError(f"planner {name!r} needs the ompl Python bindings, which are not installed "
                         f"(pip install '.[ompl]')") from None
    return ompl_planner


def parse_options(planner: str, overrides: dict[str, object]):
    """The planner's options with ``overrides`` applied; clear errors for bad keys/values."""
    if planner.startswith(_OMPL_PREFIX):
        return _ompl_planners(planner).parse_ompl_options(planner, overrides)
    if planner not in PLANNERS:
        raise ValueError(f"unknown planner {planner!r} (known: {', '.join(PLANNERS)})")
    base = PLANNERS[planner].default_options()
    fields = {f.name: f for f in dataclasses.fields(base)}
    values = {}
    for key, raw in overrides.items():
        if key not in fields:
            raise ValueError(f"planner {planner!r} has no option {key!r} (options: {', '.join(fields)})")
        values[key] = coerce_option(type(base), key, raw, f"option {key}")
    return dataclasses.replace(base, **values)


def make_planner(name: str, *, rng: np.random.Generator | int, options=None, **overrides) -> Planner:
    """Build a planner by contract name; ``rng`` may be a Generator or a seed."""
    if name.startswith(_OMPL_PREFIX):
        return _ompl_planners(name).make_ompl_planner(name, rng=rng, options=options, **overrides)
    if name not in PLANNERS:
        raise ValueError(f"unknown planner {name!r} (known: {', '.join(PLANNERS)})")
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    if options is None:
        options = parse_options(name, overrides)
    elif overrides:
        options = dataclasses.replace(options, **overrides)
    return PLANNERS[name](rng=rng, options=options)
