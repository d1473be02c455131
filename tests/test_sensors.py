"""Sensor coverage, dead zones, the occupancy grid and greedy deployment."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ptm_drake.geometry import Box, ObstacleSet, Sphere, compiled_kernels_loaded
from ptm_drake.sensors import OccupancyGrid, SensorField, deploy_greedy, occupancy_grid
from ptm_drake.space import ObstacleValidityChecker, RealVectorSpace

# --------------------------------------------------------------------------
# Coverage and dead zones, by hand.


def test_covered_and_dead_zone_by_hand():
    dut = SensorField([[0.0, 0.0], [5.0, 0.0]], [1.0, 2.0])
    points = [
        [0.0, 1.0],  # on the first disc's border: covered (|x - s| <= r)
        [0.0, 1.01],
        [6.5, 0.0],
        [3.0, 0.0],  # on the second disc's border
        [2.9, 0.0],  # between the discs
        [0.6, 0.6],  # sqrt(0.72) < 1
        [5.0, -2.0],
        [5.0, -2.01],
    ]

    covered = dut.covered(points)

    np.testing.assert_array_equal(covered, [True, False, True, True, False, True, True, False])
    np.testing.assert_array_equal(dut.dead_zone(points), ~covered)
    assert len(dut) == 2


def test_covered_in_3d_and_for_one_point():
    dut = SensorField([[1.0, 1.0, 1.0]], [2.0])
    assert dut.covered([1.0, 1.0, 3.0]).tolist() == [True]
    assert dut.covered([2.0, 2.0, 2.5]).tolist() == [False]  # sqrt(1 + 1 + 2.25) > 2
    assert dut.dead_zone([[2.0, 2.0, 2.0]]).tolist() == [False]  # sqrt(3) <= 2


def test_no_sensors_is_all_dead_zone():
    dut = SensorField(np.zeros((0, 2)), np.zeros(0))
    assert len(dut) == 0
    np.testing.assert_array_equal(dut.covered([[0, 0], [1, 1]]), [False, False])
    np.testing.assert_array_equal(dut.dead_zone([[0, 0], [1, 1]]), [True, True])


def test_sensor_field_rejects_mismatched_shapes():
    with pytest.raises(ValueError):
        SensorField([[0.0, 0.0], [1.0, 1.0]], [1.0])
    with pytest.raises(ValueError):
        SensorField([0.0, 0.0], [1.0, 1.0])


# --------------------------------------------------------------------------
# The occupancy grid.


def _checker(lower, upper, spheres=(), boxes=(), safe=0.0):
    space = RealVectorSpace(lower, upper)
    return ObstacleValidityChecker(space, ObstacleSet(len(lower), spheres, boxes, safe_distance=safe))


def test_occupancy_grid_shape_and_free_cells_by_hand():
    validity = _checker([0, 0], [10, 5], boxes=[Box((2.0, 1.0), (4.0, 3.0))])

    dut = occupancy_grid(validity, [0, 0], [10, 5], 1.0)

    assert dut.shape == (10, 5)
    assert dut.free.shape == (10, 5)
    assert validity.state_checks == 50
    occupied = {tuple(int(i) for i in ij) for ij in np.argwhere(~dut.free)}
    # Cell (i, j) has centre (i + 0.5, j + 0.5); the box covers 4 centres.
    assert occupied == {(2, 1), (3, 1), (2, 2), (3, 2)}
    np.testing.assert_allclose(dut.centers()[:3], [[0.5, 0.5], [0.5, 1.5], [0.5, 2.5]])
    assert dut.centers().shape == (50, 2)


def test_occupancy_grid_counts_the_safe_distance():
    # With d_safe 0.6 the centres 0.5 from a face are occupied, the corner
    # neighbours (sqrt(0.5) ~ 0.71 away) stay free.
    validity = _checker([0, 0], [10, 5], boxes=[Box((2.0, 1.0), (4.0, 3.0))], safe=0.6)

    dut = occupancy_grid(validity, [0, 0], [10, 5], 1.0)

    occupied = {tuple(int(i) for i in ij) for ij in np.argwhere(~dut.free)}
    inner = {(2, 1), (3, 1), (2, 2), (3, 2)}
    faces = {(1, 1), (1, 2), (4, 1), (4, 2), (2, 0), (3, 0), (2, 3), (3, 3)}
    assert occupied == inner | faces


def test_occupancy_grid_resolution_and_uneven_bounds():
    validity = _checker([0, 0], [10.5, 4], spheres=[Sphere((5.0, 2.0), 1.0)])

    coarse = occupancy_grid(validity, [0, 0], [10.5, 4], 2.0)
    fine = occupancy_grid(validity, [0, 0], [10.5, 4], 0.5)

    assert coarse.shape == (6, 2)  # ceil(10.5 / 2), 4 / 2
    assert fine.shape == (21, 8)
    # The coarse cell (2, 0) has centre (5, 1): on the circle's border, not free.
    assert not coarse.free[2, 0]
    # The last coarse column is 0.5 wide; its centres (x = 11) lie outside
    # the bounds, so a sensor could not stand there: not free.
    assert not coarse.free[5].any()
    assert coarse.free.sum() == 12 - 2 - 2
    np.testing.assert_allclose(coarse.centers()[-1], [11.0, 3.0])
    np.testing.assert_array_equal(coarse.index_of([[5.0, 1.0], [0.1, 3.9], [99.0, -5.0]]), [[2, 0, 5], [0, 1, 0]])


def test_occupancy_grid_in_3d():
    validity = _checker([0, 0, 0], [4, 4, 2], boxes=[Box((0.0, 0.0, 0.0), (2.0, 2.0, 2.0))])

    dut = occupancy_grid(validity, [0, 0, 0], [4, 4, 2], 1.0)

    assert dut.shape == (4, 4, 2)
    assert (~dut.free).sum() == 2 * 2 * 2
    assert not dut.free[0, 0, 0] and dut.free[3, 3, 1]


@pytest.mark.parametrize("dim", [2, 3])
def test_occupancy_grid_is_the_validity_of_every_centre(dim):
    # The grid comes from the checker's lattice query (one pass per obstacle); it must be
    # is_valid of each centre, counted as one state check per cell, with centres on the
    # obstacles' borders and a partial last cell whose centres lie outside the bounds.
    rng = np.random.default_rng(dim)
    lower, upper = np.zeros(dim), np.array([10.5, 8.0, 6.0][:dim])
    spheres = [Sphere(tuple(c), float(r)) for c, r in zip(rng.uniform(0, 10, (15, dim)), rng.uniform(0.2, 2, 15))]
    boxes = [Box(tuple(lo), tuple(lo + 1.5)) for lo in np.round(rng.uniform(0, 9, (10, dim)))]
    validity = _checker(lower, upper, spheres, boxes, safe=0.5)
    for resolution in (1.0, 0.25, 0.7):
        before = validity.state_checks

        dut = occupancy_grid(validity, lower, upper, resolution)

        assert validity.state_checks - before == dut.free.size
        reference = validity.is_valid(dut.centers()).reshape(dut.shape)
        np.testing.assert_array_equal(dut.free, reference)
        assert dut.free.any() and not dut.free.all()


# --------------------------------------------------------------------------
# Greedy deployment.


def _brute_force_gains(grid: OccupancyGrid, radius: float, uncovered: np.ndarray) -> np.ndarray:
    """For every cell, the uncovered free cells within radius of its centre (-1 if occupied)."""
    c = grid.centers()
    d2 = ((c[:, None, :] - c[None, :, :]) ** 2).sum(axis=2)
    within = d2 <= radius * radius + 1e-9
    gains = (within & uncovered[None, :]).sum(axis=1).astype(float)
    gains[~grid.free.ravel()] = -1
    return gains


def _brute_force_greedy(grid: OccupancyGrid, count: int, radius: float) -> np.ndarray:
    c = grid.centers()
    uncovered = grid.free.ravel().copy()
    chosen = []
    for _ in range(count):
        gains = _brute_force_gains(grid, radius, uncovered)
        gains[chosen] = -1
        if gains.max() < 0:
            break
        best = int(np.argmax(gains))  # ties: lowest index
        chosen.append(best)
        uncovered &= ((c - c[best]) ** 2).sum(axis=1) > radius * radius + 1e-9
    return c[chosen]


def _map():
    """A 12 x 8 map with a wall, a pillar and a round obstacle."""
    lower, upper = [0.0, 0.0], [12.0, 8.0]
    validity = _checker(
        lower, upper,
        spheres=[Sphere((9.0, 5.0), 1.3)],
        boxes=[Box((3.0, 0.0), (4.0, 5.0)), Box((6.0, 6.0), (7.0, 7.0))],
        safe=0.2,
    )
    return validity, occupancy_grid(validity, lower, upper, 1.0)


def test_deploy_greedy_is_deterministic():
    _, grid = _map()

    first = deploy_greedy(grid, 6, 2.5)
    second = deploy_greedy(grid, 6, 2.5)

    np.testing.assert_array_equal(first.positions, second.positions)
    np.testing.assert_array_equal(first.radii, second.radii)
    assert len(first) == 6
    np.testing.assert_array_equal(first.radii, np.full(6, 2.5))


def test_deploy_greedy_never_places_a_sensor_in_an_occupied_cell():
    validity, grid = _map()

    dut = deploy_greedy(grid, 40, 1.5)

    assert len(dut) == 40
    assert np.all(grid.free[grid.index_of(dut.positions)])
    assert np.all(validity.is_valid(dut.positions))
    # Every sensor sits on a distinct cell centre.
    assert len({tuple(p) for p in dut.positions}) == 40


def test_deploy_greedy_first_sensor_maximises_coverage():
    _, grid = _map()
    gains = _brute_force_gains(grid, 2.5, grid.free.ravel())

    dut = deploy_greedy(grid, 1, 2.5)

    best = grid.centers()[int(np.argmax(gains))]
    np.testing.assert_array_equal(dut.positions, [best])
    covered = dut.covered(grid.centers()) & grid.free.ravel()
    assert covered.sum() == gains.max()


def test_deploy_greedy_matches_brute_force_greedy():
    _, grid = _map()
    for count, radius in [(5, 2.5), (8, 1.0), (3, 4.2)]:
        dut = deploy_greedy(grid, count, radius)
        np.testing.assert_array_equal(dut.positions, _brute_force_greedy(grid, count, radius))


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 3), st.integers(0, 2**32 - 1), st.floats(0.3, 8.0), st.sampled_from([0.25, 0.5, 1.0]))
def test_the_numpy_convolution_counts_as_scipy_fftconvolve_does(dim, seed, radius, resolution):
    """deploy_greedy's convolutions (numpy's FFT: no scipy.signal import) give, rounded, the
    counts of scipy.signal.fftconvolve (modes "same" and "full"), on any grid shape and disc."""
    from scipy.signal import fftconvolve

    from ptm_drake.sensors import _disc_kernel, _fftconvolve

    rng = np.random.default_rng(seed)
    shape = tuple(int(n) for n in rng.integers(1, 40 if dim < 3 else 14, size=dim))
    uncovered = (rng.random(shape) < 0.7).astype(float)
    kernel = _disc_kernel(radius, resolution, dim)
    for mode in ("same", "full"):
        dut = _fftconvolve(uncovered, kernel, mode)
        ref = fftconvolve(uncovered, kernel, mode=mode)
        assert dut.shape == ref.shape
        assert np.abs(dut - ref).max() < 1e-6
        np.testing.assert_array_equal(np.rint(dut), np.rint(ref))


def test_fft_lengths_are_5_smooth_and_least():
    from scipy.fft import next_fast_len

    from ptm_drake.sensors import _fast_length

    assert [_fast_length(n) for n in range(1, 2000)] == [next_fast_len(n, real=True) for n in range(1, 2000)]


def test_coverage_grows_with_count():
    _, grid = _map()
    fractions = [deploy_greedy(grid, k, 2.0).coverage_fraction(grid) for k in range(0, 15)]

    assert fractions[0] == 0.0
    for before, after in zip(fractions, fractions[1:]):
        assert after >= before
        if before < 1.0:
            assert after > before  # some free cell is still uncovered: a new sensor covers it
    assert fractions[-1] == 1.0


def test_deploy_greedy_degenerate_inputs():
    _, grid = _map()
    assert len(deploy_greedy(grid, 0, 2.0)) == 0
    full = OccupancyGrid(np.zeros(2), 1.0, (3, 3), np.zeros((3, 3), dtype=bool))
    assert len(deploy_greedy(full, 5, 2.0)) == 0
    # More sensors than free cells: one per free cell, then it stops.
    few = np.zeros((3, 3), dtype=bool)
    few[0, 0] = few[2, 1] = True
    dut = deploy_greedy(OccupancyGrid(np.zeros(2), 1.0, (3, 3), few), 5, 0.5)
    np.testing.assert_array_equal(dut.positions, [[0.5, 0.5], [2.5, 1.5]])


def test_deploy_greedy_in_3d_matches_brute_force():
    validity = _checker([0, 0, 0], [5, 4, 3], spheres=[Sphere((2.5, 2.0, 1.5), 1.0)])
    grid = occupancy_grid(validity, [0, 0, 0], [5, 4, 3], 1.0)

    dut = deploy_greedy(grid, 4, 1.8)

    np.testing.assert_array_equal(dut.positions, _brute_force_greedy(grid, 4, 1.8))
    assert np.all(validity.is_valid(dut.positions))


def test_a_radius_just_below_a_multiple_of_the_resolution_still_reaches_those_cells():
    """Found by the property test below: radius 6 - 1e-15 on a 2.0 grid covers the cells 6.0 away
    (within the coverage test's tolerance), so their gain counts them."""
    free = np.zeros((6, 2), dtype=bool)
    free[0, 1] = free[1, 0] = free[4, 0] = True
    grid = OccupancyGrid(np.array([-1.0, 2.0]), 2.0, free.shape, free)
    radius = 5.999999999999999

    dut = deploy_greedy(grid, 1, radius)

    np.testing.assert_array_equal(dut.positions, _brute_force_greedy(grid, 1, radius))
    np.testing.assert_array_equal(dut.positions, [[2.0, 3.0]])  # cell (1, 0): both others in reach


@settings(max_examples=60, deadline=None)
@given(
    free=st.integers(2, 9).flatmap(
        lambda nx: st.integers(2, 9).flatmap(
            lambda ny: st.lists(st.booleans(), min_size=nx * ny, max_size=nx * ny).map(
                lambda v: np.array(v, dtype=bool).reshape(nx, ny)))),
    resolution=st.sampled_from([0.5, 1.0, 2.0]),
    radius=st.floats(0.0, 6.0, allow_subnormal=False),
    count=st.integers(0, 6),
)
def test_deploy_greedy_matches_brute_force_on_random_grids(free, resolution, radius, count):
    grid = OccupancyGrid(np.array([-1.0, 2.0]), resolution, free.shape, free)

    dut = deploy_greedy(grid, count, radius)

    np.testing.assert_array_equal(dut.positions.reshape(-1, 2), _brute_force_greedy(grid, count, radius))
    assert len(dut) == min(count, int(free.sum()))
    if len(dut):
        assert np.all(grid.free[grid.index_of(dut.positions)])


def test_sensors_deployed_on_uneven_bounds_lie_inside_them():
    # 10.2 x 5 with 1 m cells: the last column of cells is only 0.2 wide.
    lower, upper = [0.0, 0.0], [10.2, 5.0]
    validity = _checker(lower, upper, boxes=[Box((0.0, 0.0), (9.0, 5.0))])
    grid = occupancy_grid(validity, lower, upper, 1.0)

    dut = deploy_greedy(grid, 3, 1.0)

    assert len(dut) == 3
    assert np.all(validity.space.contains(dut.positions))
    assert np.all(validity.is_valid(dut.positions))


def test_a_sensor_field_on_axes_sees_only_those_coordinates():
    field = SensorField([[0.0, 0.0]], [1.0], axes=(0, 1))
    # (x, y, theta): the heading does not matter, the position does.
    assert field.covered(np.array([[0.5, 0.5, 3.0], [0.5, 0.5, -3.0], [2.0, 0.0, 0.0]])).tolist() == \
        [True, True, False]
    with pytest.raises(ValueError, match="axes"):
        SensorField([[0.0, 0.0]], [1.0], axes=(0, 1, 2))


def test_a_large_sensor_field_builds_its_index_with_the_problem_not_in_the_first_timed_solve():
    # Fuzz case 65 (300 sensors): IRPA's first solve imported scipy.spatial and built the
    # k-d trees inside its 0.2 s limit and overran it by 0.25 s.
    import subprocess
    import sys

    code = (
        "import sys, numpy as np\n"
        "from ptm_drake.sensors import SensorField\n"
        "f = SensorField(np.random.default_rng(0).uniform(0, 50, (300, 2)), np.full(300, 2.0))\n"
        "assert 'scipy.spatial' in sys.modules\n"
        "assert f.covered([[25.0, 25.0], [-9.0, -9.0]]).tolist()[1] is False\n"
        "g = SensorField(np.zeros((3, 2)), np.ones(3))\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    small = subprocess.run([sys.executable, "-c", "import sys, numpy as np\n"
                            "from ptm_drake.sensors import SensorField\n"
                            "SensorField(np.zeros((3, 2)), np.ones(3)).covered([[0.0, 0.0]])\n"
                            "print('scipy.spatial' in sys.modules)"], check=True, capture_output=True, text=True)
    assert small.stdout.strip() == "False"


# --------------------------------------------------------------------------
# The compiled routes (greedy_cover, covered_points) against the numpy ones.

needs_kernels = pytest.mark.skipif(not compiled_kernels_loaded(), reason="the compiled kernels are not built")


def _both_routes(run):
    """(run() on the numpy route, run() on the compiled one)."""
    import ptm_drake.sensors as sensors_module

    out = []
    for compiled in (False, True):
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(sensors_module, "COMPILED_DEPLOYMENT", compiled)
            out.append(run())
    return out


@needs_kernels
@settings(max_examples=80, deadline=None)
@given(
    shape=st.lists(st.integers(1, 14), min_size=1, max_size=3),
    density=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**32 - 1),
    resolution=st.sampled_from([0.5, 1.0, 1.7]),
    radius=st.floats(0.0, 7.0, allow_subnormal=False),
    count=st.integers(0, 40),
)
def test_compiled_deployment_places_the_numpy_routes_sensors(shape, density, seed, resolution, radius, count):
    free = np.random.default_rng(seed).random(shape) < density
    grid = OccupancyGrid(np.full(len(shape), -1.5), resolution, tuple(shape), free)

    numpy_route, dut = _both_routes(lambda: deploy_greedy(grid, count, radius))

    np.testing.assert_array_equal(dut.positions, numpy_route.positions)
    np.testing.assert_array_equal(dut.radii, numpy_route.radii)


@needs_kernels
def test_compiled_deployment_places_the_numpy_routes_sensors_on_the_paper_maps():
    from pathlib import Path

    import ptm_drake
    from ptm_drake.scenario import build_problem, load_scenario

    for name in ("paper-2d", "paper-3d"):
        problem = build_problem(load_scenario(Path(ptm_drake.__file__).parent / "scenarios" / f"{name}.yaml"))
        grid = occupancy_grid(problem.validity, problem.space.lower, problem.space.upper, radius=5.0)
        numpy_route, dut = _both_routes(lambda: deploy_greedy(grid, 12, 5.0))
        np.testing.assert_array_equal(dut.positions, numpy_route.positions)
        assert len(dut) == 12


@needs_kernels
def test_compiled_deployment_stops_when_told():
    grid = OccupancyGrid(np.zeros(2), 1.0, (20, 20), np.ones((20, 20), dtype=bool))
    asked = []

    def stop_after_three():
        asked.append(1)
        return len(asked) > 3

    assert deploy_greedy(grid, 10, 2.0, should_stop=stop_after_three) is None
    assert len(asked) == 4


@needs_kernels
def test_compiled_deployments_in_a_reused_workspace_are_the_numpy_routes():
    # greedy_cover keeps its arrays between calls: a later grid, smaller, larger or of
    # another shape, must not see what an earlier one left there (a stopped one included).
    rng = np.random.default_rng(5)
    grids = [OccupancyGrid(np.zeros(len(shape)), 1.0, shape, rng.random(shape) < density)
             for shape, density in (((30, 30, 30), 0.6), ((9, 14, 11), 0.8), ((40, 25), 0.5),
                                    ((30, 30, 30), 0.9), ((12, 31, 7), 0.4))]
    expected = [_both_routes(lambda g=g: deploy_greedy(g, 12, 3.2))[0] for g in grids]
    for _ in range(2):
        assert deploy_greedy(grids[0], 12, 3.2, should_stop=lambda: True) is None
        for grid, numpy_route in zip(grids, expected):
            np.testing.assert_array_equal(deploy_greedy(grid, 12, 3.2).positions, numpy_route.positions)


@needs_kernels
@settings(max_examples=60, deadline=None)
@given(dim=st.integers(1, 3), sensors=st.integers(1, 12), points=st.integers(2, 50), seed=st.integers(0, 2**32 - 1))
def test_compiled_coverage_of_many_points_is_the_numpy_routes(dim, sensors, points, seed):
    rng = np.random.default_rng(seed)
    field = SensorField(rng.uniform(0, 10, (sensors, dim)), rng.uniform(0, 4, sensors))
    # Points on the discs' borders too: the comparison must round as numpy's does.
    p = np.vstack([rng.uniform(-1, 11, (points, dim)), field.positions + field.radii[:, None] * np.eye(dim)[0]])

    numpy_route, dut = _both_routes(lambda: field.covered(p))

    assert dut.dtype == bool
    np.testing.assert_array_equal(dut, numpy_route)


def test_a_kept_disc_layout_is_read_only_and_deploys_what_a_fresh_one_does(monkeypatch):
    """The layout memo (sensors._LAYOUTS) changes no deployment, cannot be altered through what
    it hands out, and keeps no large kernel."""
    import ptm_drake.sensors as sensors

    rng = np.random.default_rng(3)
    grid = OccupancyGrid(np.zeros(2), 0.5, (40, 30), rng.random((40, 30)) < 0.7)
    monkeypatch.setattr(sensors, "_LAYOUTS", {})
    fresh = deploy_greedy(grid, 9, 2.2)
    kept = deploy_greedy(grid, 9, 2.2)  # the layout from the memo this time
    assert len(sensors._LAYOUTS) == 1
    np.testing.assert_array_equal(fresh.positions, kept.positions)
    kern, half, _, strides, spans = sensors._disc_layout(2.2, 0.5, (40, 30))
    for a in (kern, half, strides, *spans):
        with pytest.raises(ValueError):
            a[...] = 0
    monkeypatch.setattr(sensors, "COMPILED_DEPLOYMENT", False)  # the numpy route reads the same layout
    np.testing.assert_array_equal(deploy_greedy(grid, 9, 2.2).positions, fresh.positions)
    monkeypatch.setattr(sensors, "_LAYOUT_CACHED_CELLS", 10)
    sensors._disc_layout(3.1, 0.5, (40, 30))
    assert (3.1, 0.5, (40, 30)) not in sensors._LAYOUTS
