"""The compiled obstacle queries agree with the numpy reference of geometry.py.

Every kernel, with and without the bucket grid, on random 2D and 3D scenes of
spheres and boxes, against the numpy code that stays in geometry.py as the
reference (ObstacleSet._*_numpy). Distances agree to ~1e-15 (bit for bit in 2D;
in 3D numpy's einsum adds the three squares in another order); the booleans of
segments_free agree wherever the exact clearance is not within rounding of 0.
"""

from __future__ import annotations

import copy
import os
import pickle
import threading
import time

import numpy as np
import pytest

from ptm_drake import geometry
from ptm_drake.geometry import Box, ObstacleSet, Sphere, compiled_kernels_loaded

TOL = 1e-12

needs_kernels = pytest.mark.skipif(not compiled_kernels_loaded(), reason="ptm_drake._geometry_kernels is not built")


def test_the_compiled_kernels_are_loaded_where_required():
    # CI sets PTM_DRAKE_REQUIRE_KERNELS=1: there a missing or stale build must fail, not
    # silently test the numpy fallback twice.
    if os.environ.get("PTM_DRAKE_REQUIRE_KERNELS") != "1":
        pytest.skip("PTM_DRAKE_REQUIRE_KERNELS is not set")
    assert compiled_kernels_loaded(), "ptm_drake._geometry_kernels did not import"
    assert ObstacleSet(2, [Sphere((0.0, 0.0), 1.0)])._kernels is not None
    from ptm_drake.planners import compiled
    assert compiled.loops_loaded(), "the compiled planner loops (_planner_loops.pxi) are missing: a stale build?"


# --------------------------------------------------------------------------
# Scenes and queries.


@pytest.fixture(params=["brute", "grid"])
def index(request, monkeypatch):
    """Every scene built in the test with the bucket grid forced on, or off."""
    monkeypatch.setattr(geometry, "INDEX_MIN_OBSTACLES", -1 if request.param == "grid" else 10**9)
    return request.param


def random_set(rng, dim, n_spheres, n_boxes, safe):
    # Box corners on a 0.1 lattice: shared face planes and exact touches are common.
    centers = rng.uniform(-10, 10, (n_spheres, dim))
    radii = rng.uniform(0, 2, n_spheres)
    lowers = np.round(rng.uniform(-10, 10, (n_boxes, dim)), 1)
    uppers = lowers + np.round(rng.uniform(0, 4, (n_boxes, dim)), 1)
    return ObstacleSet(
        dim,
        [Sphere(tuple(c), float(r)) for c, r in zip(centers, radii)],
        [Box(tuple(lo), tuple(hi)) for lo, hi in zip(lowers, uppers)],
        safe_distance=safe,
    )


def random_segments(rng, obstacles, n):
    """n segments: free ones, ones with coordinates on a box's face planes, crossing a
    box through its centre, grazing a box corner, and zero-length ones."""
    dim = obstacles.dim
    a = rng.uniform(-12, 12, (n, dim))
    b = a + rng.normal(0, 3, (n, dim))
    kind = rng.integers(0, 5, n)
    if len(obstacles.boxes):
        k = rng.integers(0, len(obstacles.boxes), n)
        lo, hi = obstacles.lowers[k], obstacles.uppers[k]
        faces = np.where(rng.random((n, dim)) < 0.5, lo, hi)
        snap = (kind == 1)[:, None] & (rng.random((n, dim)) < 0.4)
        a = np.where(snap, faces, a)
        b = np.where(snap & (rng.random((n, dim)) < 0.5), faces, b)
        cross = kind == 2
        mid = 0.5 * (lo + hi)
        a[cross] = mid[cross] - 2.0 * (b[cross] - a[cross])
        b[cross] = 2.0 * mid[cross] - a[cross]
        # Through a corner, leaving the box forward on one axis and backward on another.
        graze = kind == 3
        corner = np.where(rng.random((n, dim)) < 0.5, lo, hi)
        out = np.where(corner == hi, 1.0, -1.0)
        d = np.zeros((n, dim))
        d[:, 0] = out[:, 0] * rng.integers(1, 40, n) / 10
        d[:, 1] = -out[:, 1] * rng.integers(1, 40, n) / 10
        s1 = rng.integers(1, 100, n)[:, None] / 10
        s2 = rng.integers(1, 100, n)[:, None] / 10
        a[graze] = (corner + s1 * d)[graze]
        b[graze] = (corner - s2 * d)[graze]
    zero = kind == 4
    b[zero] = a[zero]
    return a, b


def assert_free_agrees(dut, ref, clearance):
    """segments_free equal, except where the exact clearance is 0 to rounding."""
    differ = dut != ref
    assert not np.any(differ & (np.abs(clearance) > TOL)), np.nonzero(differ)[0]


SCENES = [
    pytest.param(2, 12, 12, 0.0, id="2d-safe0"),
    pytest.param(2, 12, 12, 0.3, id="2d-safe0.3"),
    pytest.param(3, 10, 10, 0.0, id="3d-safe0"),
    pytest.param(3, 10, 10, 0.7, id="3d-safe0.7"),
    pytest.param(2, 0, 20, 0.2, id="2d-boxes-only"),
    pytest.param(3, 20, 0, 0.2, id="3d-spheres-only"),
    pytest.param(2, 150, 150, 0.1, id="2d-many"),
]


@needs_kernels
@pytest.mark.parametrize("dim, n_spheres, n_boxes, safe", SCENES)
def test_segment_kernels_agree_with_numpy(index, dim, n_spheres, n_boxes, safe):
    rng = np.random.default_rng([dim, n_spheres, n_boxes, int(10 * safe)])
    for _ in range(4):
        dut = random_set(rng, dim, n_spheres, n_boxes, safe)
        assert (dut._kernels.grid_shape is not None) == (index == "grid")
        a, b = random_segments(rng, dut, 1000)

        clearance = dut.segment_clearance(a, b)
        ref = dut._segment_clearance_numpy(a, b)

        np.testing.assert_allclose(clearance, ref, rtol=0, atol=TOL)
        if dim == 2:
            np.testing.assert_array_equal(clearance, ref)
        assert_free_agrees(dut.segments_free(a, b), dut._segments_free_numpy(a, b), ref)
        # The segments through a box: exactly 0 from the box, both ways round.
        np.testing.assert_array_equal(clearance == -safe, ref == -safe)


@needs_kernels
@pytest.mark.parametrize("dim, n_spheres, n_boxes, safe", SCENES)
def test_point_kernels_agree_with_numpy(index, dim, n_spheres, n_boxes, safe):
    rng = np.random.default_rng([dim, n_spheres, n_boxes, int(10 * safe), 1])
    for _ in range(4):
        dut = random_set(rng, dim, n_spheres, n_boxes, safe)
        a, b = random_segments(rng, dut, 1000)
        points = np.concatenate([a, b, rng.uniform(-30, 30, (200, dim))])  # some far outside the grid

        np.testing.assert_allclose(dut.distances(points), dut._distances_numpy(points), rtol=0, atol=TOL)
        np.testing.assert_allclose(dut.clearance(points), dut._clearance_numpy(points), rtol=0, atol=TOL)
        for band in (-0.2, 0.0, 0.5, 3.0):
            clearance, inhibition = dut.clearance_and_inhibition(points, band)
            ref_clearance, ref_inhibition = dut._clearance_and_inhibition_numpy(points, band)
            np.testing.assert_allclose(clearance, ref_clearance, rtol=0, atol=TOL)
            np.testing.assert_allclose(inhibition, ref_inhibition, rtol=1e-12, atol=TOL)


@needs_kernels
@pytest.mark.parametrize("dim, n_spheres, n_boxes, safe", SCENES)
def test_points_free_is_exactly_positive_clearance(index, dim, n_spheres, n_boxes, safe):
    # The occupancy grid's test: the same comparisons as clearance > 0, boundaries included
    # (points on a box face or at a sphere's inflated radius, where clearance is 0 or a
    # rounding error of it), inside and outside the bucket grid.
    rng = np.random.default_rng([dim, n_spheres, n_boxes, int(10 * safe), 2])
    for _ in range(4):
        dut = random_set(rng, dim, n_spheres, n_boxes, safe)
        a, b = random_segments(rng, dut, 1000)
        dirs = rng.normal(size=(len(dut.radii), dim))
        dirs /= np.linalg.norm(dirs, axis=1)[:, None]
        on_spheres = dut.centers + dirs * (dut.radii + safe)[:, None]
        on_boxes = np.concatenate([dut.lowers - safe, dut.uppers + safe, dut.lowers, dut.uppers])
        points = np.concatenate([a, b, on_spheres, on_boxes, rng.uniform(-30, 30, (200, dim))])

        free = dut.points_free(points)

        np.testing.assert_array_equal(free, dut.clearance(points) > 0.0)
        assert free.any() and not free.all()


@needs_kernels
@pytest.mark.parametrize("dim, n_spheres, n_boxes, safe", SCENES)
def test_lattice_free_is_points_free_on_every_lattice_point(index, dim, n_spheres, n_boxes, safe):
    # Lattices on the boxes' 0.1 grid (points on faces and corners), uneven ones, one
    # reaching past every obstacle, one point wide on an axis.
    rng = np.random.default_rng([dim, n_spheres, n_boxes, int(10 * safe), 3])
    dut = random_set(rng, dim, n_spheres, n_boxes, safe)
    lattices = [[np.round(np.arange(-11, 11, 0.1), 1)] * dim,
                [np.sort(rng.uniform(-15, 15, int(rng.integers(5, 60)))) for _ in range(dim)],
                [np.array([0.3])] + [np.linspace(-12, 12, 41)] * (dim - 1)]
    for axes in lattices:
        mesh = np.meshgrid(*axes, indexing="ij")
        points = np.stack([m.ravel() for m in mesh], axis=1)

        free = dut.lattice_free(axes)

        assert free.shape == tuple(len(a) for a in axes)
        np.testing.assert_array_equal(free.ravel(), dut.points_free(points))
    assert not dut.lattice_free(lattices[0]).all()


@needs_kernels
@pytest.mark.parametrize("dim", [2, 3])
def test_empty_sets(index, dim):
    dut = ObstacleSet(dim, safe_distance=0.5)
    a = np.zeros((3, dim))
    b = np.ones((3, dim))

    np.testing.assert_array_equal(dut.segments_free(a, b), [True] * 3)
    np.testing.assert_array_equal(dut.segment_clearance(a, b), [np.inf] * 3)
    np.testing.assert_array_equal(dut.clearance(a), [np.inf] * 3)
    np.testing.assert_array_equal(dut.points_free(a), [True] * 3)
    assert dut.lattice_free([np.arange(3.0)] * dim).all()
    assert dut.distances(a).shape == (3, 0)
    clearance, inhibition = dut.clearance_and_inhibition(a, 1.0)
    np.testing.assert_array_equal(clearance, [np.inf] * 3)
    np.testing.assert_array_equal(inhibition, [0.0] * 3)
    assert dut.segments_free(np.zeros((0, dim)), np.zeros((0, dim))).shape == (0,)


def test_clearance_and_inhibition_by_hand():
    # Circle r = 1 at the origin and box [3, 4] x [0, 1], d_safe 0.5: from (0, 2) the
    # clearances are 0.5 and sqrt(10) - 0.5 ~ 2.66; band 1 counts only the circle.
    dut = ObstacleSet(2, [Sphere((0.0, 0.0), 1.0)], [Box((3.0, 0.0), (4.0, 1.0))], safe_distance=0.5)

    clearance, inhibition = dut.clearance_and_inhibition([[0.0, 2.0], [10.0, 10.0]], 1.0)

    np.testing.assert_allclose(clearance, [0.5, np.hypot(6, 9) - 0.5], atol=1e-12)
    np.testing.assert_allclose(inhibition, [0.5, 0.0], atol=1e-12)
    ref = dut._clearance_and_inhibition_numpy(np.array([[0.0, 2.0]]), 1.0)
    np.testing.assert_allclose(ref, [[0.5], [0.5]], atol=1e-12)


@needs_kernels
def test_a_segment_through_a_box_is_blocked_in_both_directions(index):
    # The rounding case of test_geometry.py: the minimiser lands 8.9e-16 outside the box.
    dut = ObstacleSet(2, boxes=[Box((5.0, 5.0), (5.5, 9.0))])
    a = np.array([[3.14017837, 9.04828469]])
    b = np.array([[5.81581154, 8.13123118]])

    assert dut.segment_clearance(a, b)[0] == 0.0 and dut.segment_clearance(b, a)[0] == 0.0
    assert not dut.segments_free(a, b)[0] and not dut.segments_free(b, a)[0]


@needs_kernels
def test_inputs_may_be_lists_strided_or_read_only(index):
    rng = np.random.default_rng(3)
    dut = random_set(rng, 3, 5, 5, 0.2)
    a, b = random_segments(rng, dut, 50)
    strided = np.asfortranarray(a)
    read_only = b.copy()
    read_only.flags.writeable = False

    np.testing.assert_array_equal(dut.segments_free(strided, read_only), dut._segments_free_numpy(a, b))
    np.testing.assert_allclose(dut.clearance(a[::2]), dut._clearance_numpy(a[::2]), rtol=0, atol=TOL)
    assert dut.segments_free(a[0].tolist(), b[0].tolist()).shape == (1,)
    with pytest.raises(ValueError, match="dimension 3"):
        dut.clearance([[0.0, 0.0]])


@needs_kernels
def test_pickle_and_deepcopy_keep_the_kernels(index):
    dut = random_set(np.random.default_rng(4), 2, 5, 5, 0.2)
    points = np.random.default_rng(5).uniform(-10, 10, (20, 2))

    for other in (pickle.loads(pickle.dumps(dut)), copy.deepcopy(dut)):
        assert other._kernels is not None
        np.testing.assert_array_equal(other.clearance(points), dut.clearance(points))


@needs_kernels
def test_threads_sharing_one_grid_get_their_own_answers(monkeypatch):
    # Batch queries run without the GIL; a second thread inside a query on the same
    # set must not share the first one's candidate stamps.
    monkeypatch.setattr(geometry, "INDEX_MIN_OBSTACLES", -1)
    rng = np.random.default_rng(6)
    dut = random_set(rng, 2, 100, 100, 0.1)
    a, b = random_segments(rng, dut, 4000)
    expected = dut.segment_clearance(a, b)
    results = [None] * 4

    def work(i):
        results[i] = dut.segment_clearance(a, b)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for r in results:
        np.testing.assert_array_equal(r, expected)


# --------------------------------------------------------------------------
# The bucket grid on large scenes.


def clutter(n, dim, seed=0, scale=1.0):
    """n obstacles (half spheres, half boxes) of about unit size covering ~20 % of a cube."""
    rng = np.random.default_rng(seed)
    side = (n / 0.2) ** (1 / dim)
    ns = n // 2
    centers = rng.uniform(0, side, (ns, dim)) * scale
    radii = rng.uniform(0.2, 0.6, ns) * scale
    lowers = rng.uniform(0, side, (n - ns, dim)) * scale
    uppers = lowers + rng.uniform(0.2, 1.2, (n - ns, dim)) * scale
    spheres = [Sphere(tuple(c), float(r)) for c, r in zip(centers, radii)]
    boxes = [Box(tuple(lo), tuple(hi)) for lo, hi in zip(lowers, uppers)]
    return ObstacleSet(dim, spheres, boxes, safe_distance=0.1 * scale), side * scale


@needs_kernels
def test_the_grid_is_sized_from_the_scene_not_a_unit():
    metres, _ = clutter(2000, 2)
    millimetres, _ = clutter(2000, 2, scale=1000.0)

    assert metres._kernels.grid_shape == millimetres._kernels.grid_shape
    assert np.prod(metres._kernels.grid_shape) <= 8 * 2000


@needs_kernels
@pytest.mark.parametrize("dim", [2, 3])
def test_a_100k_obstacle_scene_is_fast_and_exact(dim):
    dut, side = clutter(100_000, dim)
    assert dut._kernels.grid_shape is not None
    rng = np.random.default_rng(7)
    a = rng.uniform(0, side, (300, dim))
    b = a + rng.normal(0, 1.0, (300, dim))
    a[-1], b[-1] = 0.0, side  # the whole diagonal

    free = dut.segments_free(a, b)
    start = time.perf_counter()
    for i in range(200):
        dut.segments_free(a[i : i + 1], b[i : i + 1])
    per_call = (time.perf_counter() - start) / 200

    # The numpy reference costs milliseconds per segment here; the grid tens of
    # microseconds at worst on a busy machine.
    assert per_call < 1e-3, per_call
    # Against the reference on a subset (one segment at a time bounds its memory).
    for i in [*range(0, 300, 20), 299]:
        one = slice(i, i + 1)
        assert free[i] == dut._segments_free_numpy(a[one], b[one])[0]
        ref = dut._segment_clearance_numpy(a[one], b[one])
        np.testing.assert_allclose(dut.segment_clearance(a[one], b[one]), ref, rtol=0, atol=TOL)
    points = np.concatenate([a[::10], rng.uniform(-0.5 * side, 1.5 * side, (10, dim))])
    np.testing.assert_allclose(dut.clearance(points), dut._clearance_numpy(points), rtol=0, atol=TOL)
    c, q = dut.clearance_and_inhibition(points, 2.0)
    ref_c, ref_q = dut._clearance_and_inhibition_numpy(points, 2.0)
    np.testing.assert_allclose(c, ref_c, rtol=0, atol=TOL)
    np.testing.assert_allclose(q, ref_q, rtol=1e-12, atol=TOL)


@needs_kernels
def test_a_set_with_one_huge_box_keeps_its_buckets_bounded(monkeypatch):
    # One box over the whole map among many small ones: it would sit in every cell.
    monkeypatch.setattr(geometry, "INDEX_MIN_OBSTACLES", -1)
    small, side = clutter(5000, 2, seed=8)
    dut = ObstacleSet(2, small.spheres, (*small.boxes, Box((0.0, 0.0), (side, side))), 0.1)
    rng = np.random.default_rng(9)
    a = rng.uniform(-10, side + 10, (500, 2))
    b = a + rng.normal(0, 3.0, (500, 2))

    assert dut._kernels.grid_entries <= 32 * dut.count
    np.testing.assert_array_equal(dut.segments_free(a, b), dut._segments_free_numpy(a, b))
    np.testing.assert_allclose(dut.clearance(a), dut._clearance_numpy(a), rtol=0, atol=TOL)
