"""Point and segment distances, the obstacle set and its exact segment checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ptm_drake.geometry import (
    Box,
    ObstacleSet,
    Sphere,
    point_box_distance,
    point_sphere_distance,
    segment_box_distance,
    segment_sphere_distance,
)

SAMPLES = 2000
TOL = 1e-9

# The geometry must not warn (overflow, 0/0) on any finite input.
pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")


def _a(x):
    return np.asarray(x, dtype=float)


def _sample(a, b, n=SAMPLES):
    """n points evenly spaced on a->b, and the worst gap to the nearest sample."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    pts = a[None, :] + t * (b - a)[None, :]
    half_spacing = 0.5 * float(np.linalg.norm(b - a)) / (n - 1)
    return pts, half_spacing


# --------------------------------------------------------------------------
# Point distances, by hand.


def test_point_sphere_distance_2d_by_hand():
    points = _a([[0, 0], [3, 4], [1, 0], [0, 0.5]])
    centers = _a([[0, 0], [10, 0]])
    radii = _a([1, 2])

    dut = point_sphere_distance(points, centers, radii)

    expected = np.array(
        [
            [0.0, 8.0],
            [4.0, math.sqrt(49 + 16) - 2],
            [0.0, 7.0],  # on the circle
            [0.0, math.sqrt(100 + 0.25) - 2],  # inside
        ]
    )
    np.testing.assert_allclose(dut, expected, atol=1e-12)


def test_point_sphere_distance_3d_by_hand():
    dut = point_sphere_distance(_a([[1, 2, 2], [0, 0, 0.5]]), _a([[0, 0, 0]]), _a([1]))
    np.testing.assert_allclose(dut, [[2.0], [0.0]], atol=1e-12)


def test_point_box_distance_2d_by_hand():
    points = _a([[1, 0.5], [3, 0.5], [3, 3], [-1, -1], [1, 1], [2, 1], [1, -0.25]])
    dut = point_box_distance(points, _a([[0, 0]]), _a([[2, 1]]))
    expected = [0.0, 1.0, math.sqrt(5), math.sqrt(2), 0.0, 0.0, 0.25]
    np.testing.assert_allclose(dut[:, 0], expected, atol=1e-12)


def test_point_box_distance_3d_by_hand():
    points = _a([[2, 3, 4], [0.5, 0.5, 3], [0.5, 0.5, 0.5], [-1, 0.5, -1]])
    dut = point_box_distance(points, _a([[0, 0, 0]]), _a([[1, 1, 1]]))
    expected = [math.sqrt(14), 2.0, 0.0, math.sqrt(2)]
    np.testing.assert_allclose(dut[:, 0], expected, atol=1e-12)


def test_point_distance_to_several_obstacles_has_one_column_each():
    points = _a([[0, 0], [5, 5], [9, 9]])
    lowers = _a([[1, 1], [4, 4]])
    uppers = _a([[2, 2], [6, 6]])

    dut = point_box_distance(points, lowers, uppers)

    assert dut.shape == (3, 2)
    np.testing.assert_allclose(dut[:, 0], [math.sqrt(2), math.sqrt(18), math.sqrt(98)])
    np.testing.assert_allclose(dut[:, 1], [math.sqrt(32), 0.0, math.sqrt(18)])


# --------------------------------------------------------------------------
# Segment distances, by hand.


def test_segment_sphere_distance_2d_by_hand():
    a = _a([[-5, 2], [2, 0], [-3, 0.5], [3, 4], [0, 0]])
    b = _a([[5, 2], [5, 0], [3, 0.5], [3, 4], [0, 0]])

    dut = segment_sphere_distance(a, b, _a([[0, 0]]), _a([1]))

    # Passes above at height 2; nearest is its endpoint (2, 0); crosses the
    # disc; zero-length outside; zero-length at the centre.
    np.testing.assert_allclose(dut[:, 0], [1.0, 1.0, 0.0, 4.0, 0.0], atol=1e-12)


def test_segment_sphere_distance_3d_by_hand():
    a = _a([[-1, -1, 3], [4, 0, 0]])
    b = _a([[1, 1, 3], [4, 0, 0]])
    dut = segment_sphere_distance(a, b, _a([[0, 0, 0]]), _a([2]))
    np.testing.assert_allclose(dut[:, 0], [1.0, 2.0], atol=1e-12)


BOX2_LO = _a([[0, 0]])
BOX2_HI = _a([[2, 1]])


@pytest.mark.parametrize(
    "a, b, expected",
    [
        pytest.param([-1, 3], [3, 3], 2.0, id="parallel-to-top-face"),
        pytest.param([3, -1], [3, 5], 1.0, id="parallel-to-right-face"),
        pytest.param([-1, 1], [-0.5, 1], 0.5, id="on-the-top-face-line-outside"),
        pytest.param([-1, 1], [3, 1], 0.0, id="along-the-top-face"),
        pytest.param([3, 2], [4, 3], math.sqrt(2), id="nearest-is-an-endpoint-to-corner"),
        pytest.param([1, 2], [3, 0], 0.0, id="touches-corner"),
        pytest.param([1, 2.5], [3.5, 0], 0.5 / math.sqrt(2), id="passes-near-corner"),
        pytest.param([0.5, 0.2], [1.5, 0.8], 0.0, id="entirely-inside"),
        pytest.param([-1, 0.5], [3, 0.5], 0.0, id="crosses"),
        pytest.param([4, 1], [4, 1], 2.0, id="zero-length-outside"),
        pytest.param([1, 0.5], [1, 0.5], 0.0, id="zero-length-inside"),
        pytest.param([2, 1], [2, 1], 0.0, id="zero-length-on-corner"),
        pytest.param([-3, -4], [-3, -4], 5.0, id="zero-length-diagonal"),
    ],
)
def test_segment_box_distance_2d_by_hand(a, b, expected):
    dut = segment_box_distance(_a([a]), _a([b]), BOX2_LO, BOX2_HI)
    assert dut.shape == (1, 1)
    assert dut[0, 0] == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize(
    "a, b, expected",
    [
        pytest.param([2, 2, -1], [2, 2, 5], math.sqrt(2), id="parallel-to-an-edge"),
        pytest.param([-1, 0.5, 2], [2, 0.5, 2], 1.0, id="parallel-to-top-face"),
        pytest.param([2, 2, 2], [3, 3, 3], math.sqrt(3), id="away-from-corner"),
        pytest.param([-1, -1, -1], [2, 2, 2], 0.0, id="through-the-diagonal"),
        pytest.param([0.2, 0.3, 0.4], [0.8, 0.7, 0.6], 0.0, id="entirely-inside"),
        pytest.param([0, 2, 1], [2, 0, 1], 0.0, id="touches-a-top-edge"),
        pytest.param([3, 0.5, 0.5], [3, 0.5, 0.5], 2.0, id="zero-length"),
    ],
)
def test_segment_box_distance_3d_by_hand(a, b, expected):
    dut = segment_box_distance(_a([a]), _a([b]), _a([[0, 0, 0]]), _a([[1, 1, 1]]))
    assert dut[0, 0] == pytest.approx(expected, abs=1e-12)


def test_segment_box_distance_grazing_a_corner_is_zero_to_rounding():
    # (14.8, -5.4) -> (3.4, 6.0) runs along x + y = 9.4 and passes through the
    # corner (4.7, 4.7) without entering the box: its distance is 0 up to the
    # rounding of the inputs, not the sqrt(eps) ~ 1e-7 of an expanded quadratic.
    lo = _a([[0, 0]])
    hi = _a([[4.7, 4.7]])
    a = _a([[14.8, -5.4]])
    b = _a([[3.4, 6.0]])

    dut = segment_box_distance(a, b, lo, hi)[0, 0]

    assert dut <= point_box_distance(hi, lo, hi)[0, 0] + TOL


def test_segment_box_distance_many_segments_many_boxes():
    a = _a([[-1, 3], [5, 0.5]])
    b = _a([[3, 3], [5, 0.5]])
    lowers = _a([[0, 0], [4, 0]])
    uppers = _a([[2, 1], [6, 1]])

    dut = segment_box_distance(a, b, lowers, uppers)

    assert dut.shape == (2, 2)
    np.testing.assert_allclose(dut, [[2.0, math.sqrt(1 + 4)], [3.0, 0.0]], atol=1e-12)


# --------------------------------------------------------------------------
# ObstacleSet by hand.


def _set(safe=0.5):
    return ObstacleSet(2, [Sphere((0.0, 0.0), 1.0)], [Box((3.0, 0.0), (4.0, 1.0))], safe_distance=safe)


def test_obstacle_set_distances_and_clearance_by_hand():
    dut = _set()
    points = [[0, 2], [2, 0.5], [0, 0], [3.5, 3], [10, 0.5]]

    np.testing.assert_allclose(
        dut.distances(points),
        [
            [1.0, math.sqrt(9 + 1)],
            [math.sqrt(4.25) - 1, 1.0],
            [0.0, 3.0],
            [math.sqrt(12.25 + 9) - 1, 2.0],
            [math.sqrt(100.25) - 1, 6.0],
        ],
        atol=1e-12,
    )
    np.testing.assert_allclose(dut.clearance(points), [0.5, 0.5, -0.5, 1.5, 5.5], atol=1e-12)
    assert dut.count == 2


def test_obstacle_set_clearance_accepts_one_point():
    dut = _set()
    assert dut.clearance([0, 2]).shape == (1,)
    assert dut.clearance([0, 2])[0] == pytest.approx(0.5)


def test_empty_obstacle_set_has_infinite_clearance_and_free_segments():
    dut = ObstacleSet(3, safe_distance=1.0)

    assert dut.count == 0
    np.testing.assert_array_equal(dut.clearance([[0, 0, 0], [1, 2, 3]]), [np.inf, np.inf])
    np.testing.assert_array_equal(dut.segment_clearance([[0, 0, 0]], [[1, 1, 1]]), [np.inf])
    np.testing.assert_array_equal(dut.segments_free([[0, 0, 0]], [[1, 1, 1]]), [True])
    np.testing.assert_array_equal(dut.complex_obstacle_function([[0, 0, 0]]), [0.0])


def test_obstacle_set_rejects_points_of_the_wrong_dimension():
    dut = _set()
    with pytest.raises(ValueError, match="dimension 2"):
        dut.clearance([[0, 0, 0]])
    with pytest.raises(ValueError, match="dimension 2"):
        dut.segments_free([[0, 0, 0]], [[1, 1, 1]])


def test_complex_obstacle_function_is_inf_in_the_extended_area_and_zero_outside():
    dut = _set(safe=0.5)
    points = [
        [0, 0],  # inside the circle
        [0, 1.3],  # outside the circle, inside its extended area
        [0, 1.5],  # on the extended area's border: clearance 0, still inside
        [0, 1.5 + 1e-6],  # just outside
        [3.5, 0.5],  # inside the box
        [4.4, 0.5],  # within d_safe of the box face
        [4.4, 1.4],  # within d_safe of the box corner (distance sqrt(0.32) ~ 0.566 > 0.5): outside
        [10, 10],
    ]

    out = dut.complex_obstacle_function(points)

    np.testing.assert_array_equal(out, [np.inf, np.inf, np.inf, 0.0, np.inf, np.inf, 0.0, 0.0])


def test_segment_clearance_and_segments_free_by_hand():
    dut = _set(safe=0.5)
    a = _a([[-5, 2], [-5, 1.2], [-5, -3], [2.5, 3], [5, 5], [3.5, 0.5], [4.2, 1.6]])
    b = _a([[5, 2], [5, 1.2], [5, -3], [2.5, -3], [6, 6], [3.5, 0.5], [5.0, 1.6]])

    clearance = dut.segment_clearance(a, b)
    free = dut.segments_free(a, b)

    # y = 2 passes 1 above the circle and 1 above the box: 0.5 left.
    # y = 1.2 passes 0.2 above the circle: inside the extended area.
    # y = -3: 2 from the circle and 3 from the box.
    # x = 2.5: 0.5 from the box's left face, exactly d_safe: not free.
    # (5,5)-(6,6): nearest the box corner (4, 1): sqrt(1 + 16).
    # zero-length inside the box.
    # y = 1.6 from x = 4.2: nearest the box corner (4, 1) is the endpoint: sqrt(0.04 + 0.36).
    expected = [0.5, -0.3, 1.5, 0.0, math.sqrt(17) - 0.5, -0.5, math.sqrt(0.4) - 0.5]
    np.testing.assert_allclose(clearance, expected, atol=1e-12)
    np.testing.assert_array_equal(free, [True, False, True, False, True, False, True])


def test_segments_free_long_segment_whose_midpoint_is_far():
    # The Lipschitz pre-filter must not skip a long segment that touches an
    # obstacle near one end.
    dut = ObstacleSet(2, [Sphere((0.0, 0.0), 1.0)], [Box((99.0, -1.0), (100.0, 1.0))], safe_distance=0.1)
    a = _a([[0.5, 0.0], [-50, 1.05], [-50, 5.0]])
    b = _a([[-200, 0.0], [50, 1.05], [150, 5.0]])

    np.testing.assert_array_equal(dut.segments_free(a, b), [False, False, True])


def test_segments_free_against_spheres_only_and_boxes_only():
    spheres = ObstacleSet(3, [Sphere((0.0, 0.0, 0.0), 1.0)])
    boxes = ObstacleSet(3, boxes=[Box((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))])
    a = _a([[-2, 0, 0], [-2, 2, 2]])
    b = _a([[2, 0, 0], [2, 2, 2]])

    np.testing.assert_array_equal(spheres.segments_free(a, b), [False, True])
    np.testing.assert_array_equal(boxes.segments_free(a, b), [False, True])
    np.testing.assert_allclose(spheres.segment_clearance(a, b), [0.0, math.sqrt(8) - 1])
    np.testing.assert_allclose(boxes.segment_clearance(a, b), [0.0, math.sqrt(2)])


def test_translated_and_union():
    base = _set(safe=0.25)

    dut = base.translated(sphere_centers=[[5.0, 5.0]], box_offsets=[[1.0, -1.0]])

    assert dut.spheres == (Sphere((5.0, 5.0), 1.0),)
    assert dut.boxes == (Box((4.0, -1.0), (5.0, 0.0)),)
    assert dut.safe_distance == 0.25
    assert base.spheres == (Sphere((0.0, 0.0), 1.0),)  # the original is unchanged
    both = ObstacleSet.union([base, dut])
    assert both.count == 4
    assert both.clearance([[5.0, 5.0]])[0] == pytest.approx(-0.25)
    with pytest.raises(ValueError):
        ObstacleSet.union([])


# --------------------------------------------------------------------------
# Property tests: the exact segment checks against dense sampling.

coord = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False, allow_subnormal=False)
size = st.floats(0.0, 6.0, allow_nan=False, allow_infinity=False, allow_subnormal=False)


@st.composite
def boxes(draw, dim):
    lower = np.array([draw(coord) for _ in range(dim)])
    upper = lower + np.array([draw(size) for _ in range(dim)])
    return lower, upper


@st.composite
def spheres(draw, dim):
    return np.array([draw(coord) for _ in range(dim)]), draw(size)


@st.composite
def segments_near(draw, dim, lower, upper):
    """A segment, often degenerate with respect to the box [lower, upper].

    Coordinates are drawn freely or snapped to a face plane or the box
    centre; the second endpoint may equal the first (zero length) or share
    some coordinates with it (parallel to faces/axes).
    """
    special = [lower, upper, 0.5 * (lower + upper)]

    def point():
        p = np.empty(dim)
        for i in range(dim):
            kind = draw(st.sampled_from(["free", "free", "face", "centre"]))
            if kind == "free":
                p[i] = draw(coord)
            elif kind == "face":
                p[i] = special[draw(st.integers(0, 1))][i]
            else:
                p[i] = special[2][i]
        return p

    a = point()
    mode = draw(st.sampled_from(["free", "zero", "parallel", "inside"]))
    if mode == "zero":
        b = a.copy()
    elif mode == "inside":
        fa = np.array([draw(st.floats(0, 1)) for _ in range(dim)])
        fb = np.array([draw(st.floats(0, 1)) for _ in range(dim)])
        a = lower + fa * (upper - lower)
        b = lower + fb * (upper - lower)
    else:
        b = point()
        if mode == "parallel":
            keep = draw(st.lists(st.booleans(), min_size=dim, max_size=dim))
            b = np.where(keep, a, b)
    return a, b


def _check_against_samples(exact, a, b, point_distance):
    pts, half_spacing = _sample(a, b)
    sampled = point_distance(pts)
    assert exact <= sampled.min() + TOL
    assert exact >= sampled.min() - half_spacing - TOL
    assert exact >= 0.0


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_segment_sphere_distance_agrees_with_dense_sampling(data):
    dim = data.draw(st.sampled_from([2, 3]))
    center, radius = data.draw(spheres(dim))
    a, b = data.draw(segments_near(dim, center - radius, center + radius))
    c = center[None]
    r = np.array([radius])

    exact = segment_sphere_distance(a[None], b[None], c, r)[0, 0]

    _check_against_samples(exact, a, b, lambda p: point_sphere_distance(p, c, r)[:, 0])


@settings(max_examples=400, deadline=None)
@given(st.data())
def test_segment_box_distance_agrees_with_dense_sampling(data):
    dim = data.draw(st.sampled_from([2, 3]))
    lower, upper = data.draw(boxes(dim))
    a, b = data.draw(segments_near(dim, lower, upper))
    lo = lower[None]
    hi = upper[None]

    exact = segment_box_distance(a[None], b[None], lo, hi)[0, 0]

    _check_against_samples(exact, a, b, lambda p: point_box_distance(p, lo, hi)[:, 0])
    if np.all((a >= lower) & (a <= upper)) or np.all((b >= lower) & (b <= upper)):
        assert exact == 0.0  # an endpoint inside or on the box


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_segment_grazing_a_box_corner_has_zero_distance(data):
    # A segment through a corner along a direction that points out of the box
    # on both sides (e.g. (1, -1) at the upper corner) touches the box only
    # there; the exact minimum must be 0 up to rounding of the inputs.
    dim = data.draw(st.sampled_from([2, 3]))
    decimal = st.integers(-500, 500).map(lambda k: k / 10)
    lower = np.array([data.draw(decimal) for _ in range(dim)])
    upper = lower + np.array([data.draw(st.integers(1, 100)) / 10 for _ in range(dim)])
    upper_corner = np.array(data.draw(st.lists(st.booleans(), min_size=dim, max_size=dim)))
    corner = np.where(upper_corner, upper, lower)
    outward = np.where(upper_corner, 1.0, -1.0)
    # Leave the box on one axis going forward, on another going backward.
    i, j = data.draw(st.permutations(range(dim)))[:2]
    d = np.zeros(dim)
    d[i] = outward[i] * data.draw(st.integers(1, 40)) / 10
    d[j] = -outward[j] * data.draw(st.integers(1, 40)) / 10
    s1 = data.draw(st.integers(1, 100)) / 10
    s2 = data.draw(st.integers(1, 100)) / 10
    a = corner + s1 * d
    b = corner - s2 * d

    dut = segment_box_distance(a[None], b[None], lower[None], upper[None])[0, 0]

    assert dut <= TOL


@st.composite
def obstacle_sets(draw):
    dim = draw(st.sampled_from([2, 3]))
    sph = draw(st.lists(spheres(dim), max_size=3))
    bxs = draw(st.lists(boxes(dim), max_size=3))
    safe = draw(st.sampled_from([0.0, 0.0, 0.5, 1.0]) | st.floats(0.0, 2.0))
    dut = ObstacleSet(
        dim,
        [Sphere(tuple(c), r) for c, r in sph],
        [Box(tuple(lo), tuple(hi)) for lo, hi in bxs],
        safe_distance=safe,
    )
    return dut, bxs


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_obstacle_set_segment_checks_agree_with_dense_sampling(data):
    dut, bxs = data.draw(obstacle_sets())
    dim = dut.dim
    n = data.draw(st.integers(1, 4))
    segs = []
    for _ in range(n):
        if bxs and data.draw(st.booleans()):
            lo, hi = bxs[data.draw(st.integers(0, len(bxs) - 1))]
        else:
            lo = hi = np.zeros(dim)
        segs.append(data.draw(segments_near(dim, lo, hi)))
    a = np.array([s[0] for s in segs])
    b = np.array([s[1] for s in segs])

    clearance = dut.segment_clearance(a, b)
    free = dut.segments_free(a, b)

    assert clearance.shape == free.shape == (n,)
    for i in range(n):
        pts, half_spacing = _sample(a[i], b[i])
        sampled = dut.clearance(pts)
        if dut.count == 0:
            assert clearance[i] == np.inf and free[i]
            continue
        assert clearance[i] <= sampled.min() + TOL
        assert clearance[i] >= sampled.min() - half_spacing - TOL
        if free[i]:
            assert np.all(sampled > -TOL)
            assert clearance[i] > 0.0
        else:
            assert clearance[i] <= 0.0
    np.testing.assert_array_equal(free, clearance > 0.0)


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_point_box_distance_is_distance_to_the_clamped_point(data):
    dim = data.draw(st.sampled_from([2, 3]))
    lower, upper = data.draw(boxes(dim))
    p = np.array([data.draw(coord) for _ in range(dim)])

    dut = point_box_distance(p[None], lower[None], upper[None])[0, 0]

    assert dut == pytest.approx(np.linalg.norm(p - np.clip(p, lower, upper)), abs=1e-12)
    inside = bool(np.all((p >= lower) & (p <= upper)))
    if inside:
        assert dut == 0.0
    else:
        # Outside by more than a gap whose square underflows: strictly positive.
        gap = np.max(np.maximum(lower - p, p - upper))
        assert dut > 0.0 or gap < 1e-150


def test_a_segment_through_a_box_has_distance_zero_in_both_directions():
    # Found by the final solution check: B -> A crossed the box but rounding put the
    # minimiser (the entry point on a face) 8.9e-16 outside, so with d_safe = 0 the
    # segment counted as free in one direction only.
    from ptm_drake.geometry import segment_box_distance_pairs

    a = np.array([[3.14017837, 9.04828469]])
    b = np.array([[5.81581154, 8.13123118]])
    lo, hi = np.array([[5.0, 5.0]]), np.array([[5.5, 9.0]])
    assert segment_box_distance_pairs(a, b, lo, hi)[0] == 0.0
    assert segment_box_distance_pairs(b, a, lo, hi)[0] == 0.0
    dut = ObstacleSet(2, boxes=[Box((5.0, 5.0), (5.5, 9.0))])
    assert not dut.segments_free(a, b)[0] and not dut.segments_free(b, a)[0]


def test_a_set_made_from_arrays_is_the_set_made_from_shapes():
    rng = np.random.default_rng(7)
    centres, radii = rng.uniform(0, 10, (80, 2)), rng.uniform(0.1, 1.0, 80)
    lows = rng.uniform(0, 10, (90, 2))
    highs = lows + rng.uniform(0.1, 1.0, (90, 2))
    shapes = ObstacleSet(2, [Sphere(tuple(c), r) for c, r in zip(centres.tolist(), radii.tolist())],
                         [Box(tuple(a), tuple(b)) for a, b in zip(lows.tolist(), highs.tolist())], 0.2)
    dut = ObstacleSet.from_arrays(2, centres, radii, lows, highs, safe_distance=0.2)

    assert dut.count == shapes.count == 170
    assert dut.spheres == shapes.spheres and dut.boxes == shapes.boxes  # made when first read
    a, b = rng.uniform(0, 10, (500, 2)), rng.uniform(0, 10, (500, 2))
    np.testing.assert_array_equal(dut.segments_free(a, b), shapes.segments_free(a, b))
    np.testing.assert_array_equal(dut.clearance(a), shapes.clearance(a))
    assert ObstacleSet.from_arrays(3).count == 0
