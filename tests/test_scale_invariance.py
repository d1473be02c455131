"""The paper map in other units plans as it does in its own (issue 12, item 6).

Every length default of every planner follows the scene (``ptm_drake.space.length_unit``:
the space's maximum extent / the paper map's), so the paper map with every length x1000
(millimetres) or x2^-10 plans exactly as the original with the same seed: the same status,
nodes and iterations, and every length scaled, to rounding. Both factors keep the map's
numbers exact (integers times 1000; a power of two), so even its ties (points exactly on an
extended area's boundary) stay ties. At x0.001 they do not: 108 of the sensor-deployment
grid's cell centres lie exactly on an extended area's boundary on the paper map (invalid,
the validity rule is distance > d_safe), and rounding makes them valid at x0.001, so the
greedy deployment differs; given the paper map's deployment scaled, IRPA plans identically.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ptm_drake.planners import PLANNERS, DWRRTOptions, IRPAOptions, make_planner
from ptm_drake.problem import IterationLimit
from ptm_drake.scenario import build_problem, load_scenario
from ptm_drake.sensors import SensorField
from ptm_drake.space import REFERENCE_EXTENT

SEEDS = (0, 1, 2)


def _problem(k: float = 1.0):
    scenario = load_scenario("paper-2d")
    return build_problem(scenario if k == 1.0 else scenario.scaled(k))


def _run(name: str, seed: int, problem):
    return make_planner(name, rng=np.random.default_rng(seed)).solve(problem, IterationLimit(5000))


def _length(path) -> float:
    return float(np.linalg.norm(np.diff(np.asarray(path), axis=0), axis=1).sum())


def _assert_same_plan(base, dut, k: float) -> None:
    assert dut.status == base.status
    assert dut.expanded_nodes == base.expanded_nodes
    assert dut.iterations == base.iterations
    if base.success:
        assert dut.path_length == pytest.approx(k * base.path_length, rel=1e-9, abs=0)
        raw_base = base.raw_path if base.raw_path is not None else base.path
        raw_dut = dut.raw_path if dut.raw_path is not None else dut.path
        assert _length(raw_dut) == pytest.approx(k * _length(raw_base), rel=1e-9, abs=0)
        assert len(dut.path) == len(base.path)


def test_the_paper_map_has_the_reference_extent_and_unit_one():
    space = _problem().space
    assert space.extent == REFERENCE_EXTENT
    assert space.length_unit == 1.0
    assert _problem(1000.0).space.length_unit == pytest.approx(1000.0, rel=1e-15)


def test_length_defaults_resolve_to_the_old_values_on_the_paper_map_and_scale():
    space, space_mm = _problem().space, _problem(1000.0).space
    old = {"step_min": 0.5, "barrier_radius": 0.25, "inhibition_band": 1.0, "auto_sensor_radius": 5.0,
           "backtrack_step": 0.2, "refine_tolerance": 0.01}
    dut, dut_mm = IRPAOptions().resolve(space), IRPAOptions().resolve(space_mm)
    for name, value in old.items():
        assert getattr(dut, name) == value, name  # to the bit
        assert getattr(dut_mm, name) == pytest.approx(1000.0 * value, rel=1e-12), name
    assert dut.step_max == dut.step == 0.2 * space.extent
    # Explicit values are kept as given, whatever the scene.
    assert IRPAOptions(step_min=0.3, barrier_radius=0.1).resolve(space_mm).step_min == 0.3
    assert IRPAOptions(barrier_radius=0.1).resolve(space_mm).barrier_radius == 0.1


@pytest.mark.parametrize("kwargs", [{"step_min": -1.0}, {"barrier_radius": -0.1}, {"inhibition_band": float("nan")},
                                    {"backtrack_step": 0.0}, {"refine_tolerance": -1e-3},
                                    {"auto_sensor_radius": 0.0}, {"step_min": 2.0, "step_max": 1.0}])
def test_explicit_irpa_lengths_are_range_checked_at_construction(kwargs):
    with pytest.raises(ValueError, match="IRPAOptions"):
        IRPAOptions(**kwargs)


@pytest.mark.parametrize("kwargs", [{"resolution": 0.0}, {"influence_distance": -1.0}])
def test_explicit_dw_rrt_lengths_are_range_checked_at_construction(kwargs):
    with pytest.raises(ValueError, match="DWRRTOptions"):
        DWRRTOptions(**kwargs)


@pytest.mark.parametrize("k", [1000.0, 2.0 ** -10])
def test_the_scaled_paper_map_deploys_the_same_sensors(k):
    base, dut = _problem().sensors, _problem(k).sensors
    np.testing.assert_array_equal(dut.positions, k * base.positions)
    np.testing.assert_array_equal(dut.radii, k * base.radii)


@pytest.mark.parametrize("k", [1000.0, 2.0 ** -10])
@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_every_planner_plans_the_scaled_paper_map_identically(name, k):
    for seed in SEEDS:
        _assert_same_plan(_run(name, seed, _problem()), _run(name, seed, _problem(k)), k)


@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_every_planner_plans_the_paper_map_in_thousandths_identically_given_its_sensors(name):
    """x0.001: the deployment's boundary ties round differently (module docstring), so the
    scaled problem gets the paper map's deployment scaled; then every planner is identical."""
    k = 0.001
    for seed in SEEDS:
        base = _problem()
        dut = _problem(k)
        dut.sensors = SensorField(k * base.sensors.positions, k * base.sensors.radii)
        _assert_same_plan(_run(name, seed, base), _run(name, seed, dut), k)


def test_irpa_deploys_its_own_sensors_alike_on_the_millimetre_map():
    """A problem without sensors: IRPA's automatic deployment (auto_sensor_radius, its grid)
    follows the scene too."""
    for seed in SEEDS:
        base = dataclasses.replace(_problem(), sensors=None)
        dut = dataclasses.replace(_problem(1000.0), sensors=None)
        a, b = _run("irpa", seed, base), _run("irpa", seed, dut)
        assert a.extra["sensors"] == b.extra["sensors"] == IRPAOptions().auto_sensor_count
        _assert_same_plan(a, b, 1000.0)


def test_an_explicit_unit_replaces_the_extent_rule():
    from ptm_drake.space import RealVectorSpace

    space = RealVectorSpace([0.0, 0.0], [510.0, 310.0], unit=1.0)
    assert space.length_unit == 1.0
    assert RealVectorSpace([0.0, 0.0], [510.0, 310.0]).length_unit == pytest.approx(10.0)
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="unit"):
            RealVectorSpace([0.0], [1.0], unit=bad)
