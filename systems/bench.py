"""Robot scenes for ``ptm-drake bench``: ddr_arm planned with Drake's collision checker.

Importing this module registers the scene kind ``robot`` with
:mod:`ptm_drake.bench.scenes`, so experiment entries such as
``{scenario: paper-2d, robot: {joints: base}}`` plan the robot among the
scenario's obstacles (:func:`ptm_drake.systems.scene.make_scenario_drake_problem`).
The ``ptm-drake`` command imports it; library users import it before
loading such an experiment.
"""

from __future__ import annotations

from ptm_drake.bench.scenes import register_scene_kind
from ptm_drake.formats import ROBOT_SCENE

__all__ = ["robot_problem", "robot_problem_check"]

_KEYS = set(ROBOT_SCENE.keys)  # the experiment format's robot entry (ptm_drake.formats)
_DIMS = {"base": 3, "arm": 6, "all": 9}


def _kwargs(params: dict) -> dict:
    bad = sorted(set(params) - _KEYS)
    if bad:
        raise ValueError(f"{bad[0]}: unknown key (keys: {', '.join(sorted(_KEYS))})")
    joints = params.get("joints", "base")
    if joints not in _DIMS:
        raise ValueError(f"joints: must be base, arm or all, got {joints!r}")
    return {"joints": joints, **{k: v for k, v in params.items() if k != "joints"}}


def robot_problem(*, name: str, scenario: str, **params):
    """A fresh robot Problem for one run (its own checker, so no state is shared between runs)."""
    from ptm_drake.systems.scene import make_scenario_drake_problem

    problem = make_scenario_drake_problem(scenario, **_kwargs(params))
    problem.name = name
    return problem


def robot_problem_check(*, scenario: str, **params) -> tuple[str, int]:
    """Build the problem once (start and goal are checked); the scene's default name and dimension."""
    from ptm_drake.systems.scene import make_scenario_drake_problem

    kwargs = _kwargs(params)
    problem = make_scenario_drake_problem(scenario, **kwargs)  # ValueError names what is wrong
    return problem.name, _DIMS[kwargs["joints"]]


register_scene_kind("robot", "ptm_drake.systems.bench:robot_problem")
