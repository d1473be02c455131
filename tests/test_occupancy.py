"""Planning on occupancy maps: the distance field against brute force, the
segment check, the footprint projection, and every planner on a grid problem."""

import numpy as np
import pytest

from ptm_drake.geometry import segment_box_distance
from ptm_drake.occupancy import (
    GridMotionValidator,
    GridValidityChecker,
    OccupancyDistanceField,
    first_blocked_index,
    footprint_map,
    make_grid_problem,
)
from ptm_drake.planners import PLANNERS, make_planner
from ptm_drake.problem import Status, TimeLimit
from ptm_drake.sensors import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from ptm_drake.space import RealVectorSpace


def _grid(shape, resolution=0.5, lower=None):
    lower = np.zeros(len(shape)) if lower is None else np.asarray(lower, float)
    return OccupancyGrid(lower, float(resolution), tuple(shape), np.ones(shape, dtype=bool))


def _boxes(occupied, grid):
    idx = np.argwhere(occupied)
    lo = grid.lower + idx * grid.resolution
    return lo, lo + grid.resolution


def brute_distance(points, occupied, grid):
    """Distance from each point to the union of the occupied cell boxes, cell by cell."""
    lo, hi = _boxes(occupied, grid)
    if len(lo) == 0:
        return np.full(len(points), np.inf)
    gap = np.maximum(np.maximum(lo[None] - points[:, None], points[:, None] - hi[None]), 0.0)
    return np.sqrt((gap ** 2).sum(axis=2)).min(axis=1)


def _random_map(rng, dim, p_occ=0.12, p_unknown=0.1):
    shape = tuple(int(n) for n in rng.integers(3, 13 if dim == 2 else 8, size=dim))
    occ = rng.choice([FREE, OCCUPIED, UNKNOWN], p=[1 - p_occ - p_unknown, p_occ, p_unknown], size=shape)
    occ = occ.astype(np.int8)
    occ.flat[rng.integers(occ.size)] = OCCUPIED
    grid = _grid(shape, float(rng.choice([0.3, 0.5, 1.0])), rng.normal(size=dim))
    return occ, grid


def _query_points(rng, grid, n=1500):
    extent = np.asarray(grid.shape) * grid.resolution
    pts = rng.uniform(grid.lower - 1.5, grid.lower + extent + 1.5, size=(n, len(grid.shape)))
    # Some on the half-cell lattice (faces, corners, centres) and some on cell faces only.
    k = n // 5
    pts[:k] = grid.lower + rng.integers(0, 2 * np.asarray(grid.shape) + 1, size=(k, len(grid.shape))) * grid.resolution / 2
    pts[k:2 * k, 0] = grid.lower[0] + rng.integers(0, grid.shape[0] + 1, size=k) * grid.resolution
    return pts


@pytest.mark.parametrize("dim", [2, 3])
def test_distance_matches_brute_force_below_the_cap(dim):
    rng = np.random.default_rng(10 + dim)
    for trial in range(12):
        occ, grid = _random_map(rng, dim)
        unknown_occ = bool(trial % 2)
        cap = 6.0
        field = OccupancyDistanceField(occ, grid, unknown_is_occupied=unknown_occ, max_distance=cap)
        occupied = (occ == OCCUPIED) | (unknown_occ & (occ == UNKNOWN))
        pts = _query_points(rng, grid)
        truth = brute_distance(pts, occupied, grid)
        got = field.distance(pts)
        # Exact up to rounding where the truth is below the cap, and the cap above it.
        np.testing.assert_allclose(got, np.minimum(truth, cap), rtol=0, atol=1e-9)
        assert (got <= truth + 1e-12).all()  # a lower bound
        fast = field.fast_lower_bound(pts)
        assert (fast <= got + 1e-12).all()
        inside = np.all((pts >= field.lower) & (pts <= field.upper), axis=1)
        assert (got[inside] - fast[inside] <= grid.resolution * np.sqrt(dim) / 2 + 1e-9).all()


@pytest.mark.parametrize("dim", [2, 3])
def test_the_compiled_window_search_is_the_numpy_routes_to_the_bit(dim, monkeypatch):
    """Distances, surface points and the cells behind them: the same floats on both routes
    (the compiled one stops early, the numpy one visits every offset of the window)."""
    import ptm_drake.occupancy as occupancy

    if occupancy._window_min_kernel is None:
        pytest.skip("the compiled kernels are not built")
    rng = np.random.default_rng(40 + dim)
    for trial in range(10):
        occ, grid = _random_map(rng, dim, p_occ=0.05 if trial % 3 else 0.3)
        pts = _query_points(rng, grid, n=800)
        answers = []
        for compiled in (True, False):
            monkeypatch.setattr(occupancy, "COMPILED_WINDOW", compiled)
            field = OccupancyDistanceField(occ, grid, unknown_is_occupied=bool(trial % 2), max_distance=4.0)
            lo, up, o = field._lattice_bounds(field._points(pts), field._edt, field._nearest)
            dist, cell, found, _ = field._exact_within(field._points(pts), (lo, up, o), field._occ_pad)
            answers.append((field.distance(pts), field.distance(pts, cap=1.0), dist, cell[found], found))
        for a, b in zip(*answers):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("dim", [2, 3])
def test_distance_is_one_lipschitz_and_zero_inside(dim):
    rng = np.random.default_rng(20 + dim)
    for _ in range(6):
        occ, grid = _random_map(rng, dim, p_occ=0.2)
        field = OccupancyDistanceField(occ, grid, max_distance=4.0)
        p = _query_points(rng, grid, 800)
        for scale in (1e-3, 0.05, 0.7):
            q = p + rng.normal(size=p.shape) * scale
            gap = np.abs(field.distance(p) - field.distance(q))
            assert (gap <= np.linalg.norm(p - q, axis=1) + 1e-12).all()
        lo, hi = _boxes(occ == OCCUPIED, grid)
        k = rng.integers(len(lo), size=300)
        inside = rng.uniform(lo[k], hi[k])  # closed boxes: faces included
        inside[:20] = lo[k[:20]]
        assert (field.distance(inside) == 0.0).all()


def test_distance_cap_points_outside_the_grid_and_empty_maps():
    occ = np.zeros((10, 10), np.int8)
    occ[0, 0] = OCCUPIED
    grid = _grid((10, 10), 1.0)
    field = OccupancyDistanceField(occ, grid, max_distance=3.0)
    # Outside the grid the space is free; the distance is to the occupied cells.
    assert field.distance([-2.0, 0.5])[0] == pytest.approx(2.0)
    assert field.distance([-2.0, -2.0])[0] == pytest.approx(np.hypot(2.0, 2.0))
    assert field.distance([50.0, 50.0])[0] == 3.0 and field.distance([6.0, 6.0])[0] == 3.0
    assert field.max_distance == 3.0
    empty = OccupancyDistanceField(np.full((4, 4), UNKNOWN, np.int8), _grid((4, 4)))
    assert empty.empty and np.isinf(empty.distance(np.zeros((3, 2)))).all()
    d, s, n = empty.surface_query(np.zeros((3, 2)))
    assert d.shape == (3, 0) and s.shape == (3, 0, 2) and n.shape == (3, 0, 2)
    # The same map with UNKNOWN counted as occupied is full.
    full = OccupancyDistanceField(np.full((4, 4), UNKNOWN, np.int8), _grid((4, 4)), unknown_is_occupied=True)
    assert (full.distance([[1.0, 1.0], [0.0, 0.0]]) == 0).all()
    checker = GridValidityChecker(empty, RealVectorSpace([0, 0], [2, 2]), inflation=0.3)
    assert checker.obstacle_clearances([[1.0, 1.0]]).shape == (1, 0)
    assert checker.is_valid([[1.0, 1.0], [3.0, 1.0]]).tolist() == [True, False]


def test_bad_inputs_raise_clear_errors():
    grid = _grid((4, 4))
    with pytest.raises(ValueError, match="shape"):
        OccupancyDistanceField(np.zeros((4, 5), np.int8), grid)
    with pytest.raises(ValueError, match="values other than"):
        OccupancyDistanceField(np.full((4, 4), 3, np.int8), grid)
    with pytest.raises(ValueError, match="integers"):
        OccupancyDistanceField(np.zeros((4, 4)), grid)
    with pytest.raises(ValueError, match="max_distance"):
        OccupancyDistanceField(np.zeros((4, 4), np.int8), grid, max_distance=-1.0)
    field = OccupancyDistanceField(np.ones((4, 4), np.int8), grid, max_distance=2.0)
    with pytest.raises(ValueError, match="inflation"):
        GridValidityChecker(field, RealVectorSpace([0, 0], [2, 2]), inflation=2.5)
    with pytest.raises(ValueError, match="points"):
        field.distance(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="bounds"):
        make_grid_problem(np.zeros((4, 4), np.int8), grid, start=[0.5, 0.5], goal=[1.5, 1.5],
                          inflation=0.1, bounds=[[0, 1]])


@pytest.mark.parametrize("dim", [2, 3])
def test_surface_query_gives_nearest_box_points_and_outward_normals(dim):
    rng = np.random.default_rng(30 + dim)
    for _ in range(5):
        occ, grid = _random_map(rng, dim, p_occ=0.25)
        field = OccupancyDistanceField(occ, grid, max_distance=8.0)
        pts = _query_points(rng, grid, 600)
        dist, surf, normal = field.surface_query(pts)
        assert dist.shape == (len(pts), 1) and surf.shape == (len(pts), 1, dim) == normal.shape
        dist, surf, normal = dist[:, 0], surf[:, 0], normal[:, 0]
        np.testing.assert_allclose(dist, field.distance(pts))
        np.testing.assert_allclose(np.linalg.norm(normal, axis=1), 1.0)
        out = dist > 1e-9
        # Outside: the surface point is a nearest point of the occupied region.
        np.testing.assert_allclose(np.linalg.norm(pts[out] - surf[out], axis=1), dist[out], atol=1e-9)
        assert (field.distance(surf[out]) <= 1e-12).all()
        np.testing.assert_allclose(normal[out] * dist[out, None], pts[out] - surf[out], atol=1e-9)
        # Inside: the surface point is a nearest point of the free space (free cells and the
        # outside of the grid) and the normal points from the point to it.
        inside = np.nonzero(~out)[0]
        if inside.size:
            pi = pts[inside]
            depth = np.minimum(brute_distance(pi, occ != OCCUPIED, grid),
                               np.minimum(pi - field.lower, field.upper - pi).min(axis=1))
            np.testing.assert_allclose(np.linalg.norm(surf[inside] - pi, axis=1), depth, atol=1e-9)
            assert (field.distance(surf[inside]) <= 1e-12).all()
            deep = depth > 0
            np.testing.assert_allclose(normal[inside][deep] * depth[deep, None], (surf[inside] - pi)[deep], atol=1e-9)
            # On the boundary a small step along the normal leaves the region.
            on = inside[~deep]
            assert (brute_distance(pts[on] + 1e-6 * normal[on], occ == OCCUPIED, grid) > 0).all()


@pytest.mark.parametrize("dim", [2, 3])
def test_motion_validator_agrees_with_exact_and_dense_brute_force(dim):
    rng = np.random.default_rng(40 + dim)
    for _ in range(6):
        occ, grid = _random_map(rng, dim, p_occ=0.08)
        field = OccupancyDistanceField(occ, grid, max_distance=3.0)
        inflation = float(rng.uniform(0.0, 0.6))
        space = RealVectorSpace(field.lower - 1.0, field.upper + 1.0)
        dut = GridMotionValidator(field, space, inflation=inflation)
        n = 300
        a = rng.uniform(space.lower, space.upper, size=(n, dim))
        b = a + rng.normal(size=(n, dim)) * rng.choice([0.3, 1.5, 4.0], size=(n, 1))
        b = np.clip(b, space.lower, space.upper)
        got = dut.check_motions(a, b)
        assert dut.motion_checks == n
        lo, hi = _boxes(occ == OCCUPIED, grid)
        exact = segment_box_distance(a, b, lo, hi).min(axis=1)
        # Never accepts a segment that reaches the inflated region; accepts the clear ones.
        assert not (got & (exact <= inflation)).any()
        assert got[exact > inflation + 1e-9].all()
        # Independent dense check of the accepted segments.
        for i in np.nonzero(got)[0][:60]:
            t = np.linspace(0.0, 1.0, max(2, int(np.linalg.norm(b[i] - a[i]) / 2e-3)))[:, None]
            assert (brute_distance(a[i] + t * (b[i] - a[i]), occ == OCCUPIED, grid) > inflation).all()


def test_motion_validator_never_misses_a_thin_wall_and_counts():
    occ = np.zeros((40, 20), np.int8)
    occ[20, :15] = OCCUPIED  # one cell thick, x in [10, 10.5]
    grid = _grid((40, 20), 0.5)
    field = OccupancyDistanceField(occ, grid)
    space = RealVectorSpace([0, 0], [20, 10])
    dut = GridMotionValidator(field, space, inflation=0.0)
    # Long segments crossing the wall anywhere, also just past its end.
    ys = np.linspace(0.1, 7.49, 50)
    a = np.stack([np.full(50, 1.0), ys], axis=1)
    b = np.stack([np.full(50, 19.0), ys[::-1]], axis=1)
    assert not dut.check_motions(a, b).any()
    # Passing just above the wall's end (y = 7.5) is valid; touching it is not.
    assert dut.check_motion([1.0, 7.5 + 1e-6], [19.0, 7.5 + 1e-6])
    assert not dut.check_motion([1.0, 7.5], [19.0, 7.5])
    # Grazing a corner of the inflated region is decided exactly, not by a stall.
    inflated = GridMotionValidator(field, space, inflation=0.4)
    assert inflated.check_motion([1.0, 7.9 + 1e-7], [19.0, 7.9 + 1e-7])
    assert not inflated.check_motion([1.0, 7.9 - 1e-7], [19.0, 7.9 - 1e-7])
    assert not dut.check_motion([1.0, 1.0], [25.0, 1.0])  # leaves the bounds
    assert dut.motion_checks == 53 and inflated.motion_checks == 2


def test_validity_and_clearance_follow_the_clearance_oracle_convention():
    occ = np.zeros((20, 20), np.int8)
    occ[10:12, 10:12] = OCCUPIED  # box [5, 6]^2
    grid = _grid((20, 20), 0.5)
    field = OccupancyDistanceField(occ, grid)
    dut = GridValidityChecker(field, RealVectorSpace([0, 0], [10, 10]), inflation=0.5)
    pts = np.array([[7.0, 5.5], [6.4, 5.5], [6.5, 5.5], [2.0, 2.0], [11.0, 2.0]])
    np.testing.assert_allclose(dut.clearance(pts)[:4], [0.5, -0.1, 0.0, np.hypot(3, 3) - 0.5])
    assert dut.is_valid(pts).tolist() == [True, False, False, True, False]
    assert dut.state_checks == 5
    c = dut.obstacle_clearances(pts)
    assert c.shape == (5, 1) and np.allclose(c[:, 0], dut.clearance(pts))
    # Safety circles: every point within the clearance of a valid state is valid.
    rng = np.random.default_rng(5)
    x = rng.uniform(0, 10, size=(400, 2))
    r = dut.clearance(x)
    keep = r > 0
    direction = rng.normal(size=(keep.sum(), 2))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    y = x[keep] + direction * (r[keep] * rng.uniform(0, 0.999, size=keep.sum()))[:, None]
    assert (brute_distance(y, occ == OCCUPIED, grid) > 0.5).all()


def test_footprint_map_projects_the_height_band():
    occ = np.full((3, 2, 4), FREE, np.int8)  # z cells [0, 0.5], [0.5, 1], [1, 1.5], [1.5, 2]
    occ[0, 0, 3] = OCCUPIED   # above the band
    occ[1, 0, 1] = OCCUPIED   # in the band
    occ[2, 0, 2] = UNKNOWN    # in the band
    occ[2, 1, 0] = UNKNOWN    # below the band
    occ[0, 1, 1] = OCCUPIED
    occ[0, 1, 2] = UNKNOWN    # occupied wins over unknown
    grid = OccupancyGrid(np.array([1.0, 2.0, 0.0]), 0.5, (3, 2, 4), occ == FREE)
    out, grid2 = footprint_map(occ, grid, z_min=0.5, z_max=1.5)
    assert out.dtype == np.int8 and out.shape == (3, 2)
    assert out.tolist() == [[FREE, OCCUPIED], [OCCUPIED, FREE], [UNKNOWN, FREE]]
    assert grid2.shape == (3, 2) and grid2.resolution == 0.5 and np.allclose(grid2.lower, [1.0, 2.0])
    assert (grid2.free == (out == FREE)).all()
    # A cell that only touches the band at a face is out; a thin band inside a cell takes it.
    out, _ = footprint_map(occ, grid, z_min=1.5, z_max=2.0)
    assert out[0, 0] == OCCUPIED and out[1, 0] == FREE
    out, _ = footprint_map(occ, grid, z_min=0.7, z_max=0.7)
    assert out[1, 0] == OCCUPIED and out[0, 0] == FREE
    with pytest.raises(ValueError, match="misses"):
        footprint_map(occ, grid, z_min=3.0, z_max=4.0)
    with pytest.raises(ValueError, match="3D"):
        footprint_map(occ[:, :, 0], OccupancyGrid(np.zeros(2), 0.5, (3, 2), occ[:, :, 0] == FREE),
                      z_min=0.0, z_max=1.0)


def test_first_blocked_index_checks_points_and_segments():
    occ = np.zeros((20, 20), np.int8)
    occ[10, 0:12] = OCCUPIED  # wall x in [5, 5.5], y in [0, 6]
    grid = _grid((20, 20), 0.5)
    field = OccupancyDistanceField(occ, grid)
    clear = np.array([[1.0, 8.0], [9.0, 8.0], [9.0, 1.0]])
    assert first_blocked_index(clear, field, 0.3) is None
    through = np.array([[1.0, 8.0], [1.0, 2.0], [9.0, 2.0], [9.0, 8.0]])  # 2nd segment crosses the wall
    assert first_blocked_index(through, field, 0.3) == 2
    assert first_blocked_index(np.array([[5.2, 1.0], [9.0, 9.0]]), field, 0.3) == 0
    # Inflation: passing 0.5 above the wall's end is clear for 0.3, blocked for 0.6.
    grazing = np.array([[1.0, 6.5], [9.0, 6.5]])
    assert first_blocked_index(grazing, field, 0.3) is None
    assert first_blocked_index(grazing, field, 0.6) == 1
    assert first_blocked_index(np.zeros((0, 2)), field, 0.3) is None


def _grid_problem():
    occ = np.zeros((60, 40), np.int8)  # 30 m x 20 m at 0.5 m
    occ[14:18, 0:28] = OCCUPIED
    occ[34:38, 12:40] = OCCUPIED
    occ[48:51, 18:22] = OCCUPIED
    occ[22, 30:40] = UNKNOWN  # unseen: free by default
    grid = OccupancyGrid(np.zeros(2), 0.5, occ.shape, occ == FREE)
    problem = make_grid_problem(occ, grid, start=[2.0, 2.0], goal=[28.0, 2.0], inflation=0.4,
                                goal_tolerance=0.5, name="grid-test")
    return problem, occ, grid


def _dense_valid(path, occ, grid, inflation, space):
    pts = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / 0.01)))
        pts.append(a + (np.arange(1, n + 1) / n)[:, None] * (b - a))
    pts = np.vstack(pts)
    inside = space.contains(pts).all()
    return bool(inside and (brute_distance(pts, occ == OCCUPIED, grid) > inflation).all())


@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_every_planner_solves_a_grid_problem(name):
    problem, occ, grid = _grid_problem()
    assert problem.name == "grid-test"
    assert np.allclose(problem.space.lower, [0, 0]) and np.allclose(problem.space.upper, [30, 20])
    result = make_planner(name, rng=np.random.default_rng(4)).solve(problem, TimeLimit(10.0))
    assert result.status == Status.EXACT_SOLUTION, result.extra.get("error")
    path = result.path
    assert np.allclose(path[0], problem.start)
    assert np.linalg.norm(path[-1] - problem.goal) <= problem.goal_tolerance
    assert _dense_valid(path, occ, grid, 0.4, problem.space), f"{name}: path fails the dense check"
    # The wall at x in [7, 9] spans y in [0, 14]: a valid path goes around it.
    assert path[:, 1].max() > 14.4


@pytest.mark.parametrize("dim", [2, 3])
def test_motion_answers_do_not_depend_on_the_exact_piece_length(dim, monkeypatch):
    # Grazing segments (along cell faces, 1e-6 or 1e-3 cells off an inflation away) are where
    # the march decides pieces exactly: pieces of 1 cell and of several give the same answers,
    # the exact ones. (At an exact contact, distance == inflation, rounding decides either way.)
    import ptm_drake.occupancy as occupancy

    rng = np.random.default_rng(70 + dim)
    occ, grid = _random_map(rng, dim, p_occ=0.15)
    field = OccupancyDistanceField(occ, grid, max_distance=4.0 * grid.resolution)
    inflation = 0.3 * grid.resolution
    n = 400
    a = grid.lower + rng.integers(0, np.asarray(grid.shape) + 1, size=(n, dim)) * grid.resolution
    axis = rng.integers(dim, size=n)
    b = a.copy()
    b[np.arange(n), axis] += rng.choice([-1, 1], size=n) * rng.integers(2, 8, size=n) * grid.resolution
    offset = (inflation + rng.choice([-1e-3, -1e-6, 1e-6, 1e-3], size=(n, 1)) * grid.resolution) * rng.choice([-1, 1], size=(n, dim))
    a, b = a + offset, b + offset
    answers = {}
    for cells in (1, 3, 8):
        monkeypatch.setattr(occupancy, "_EXACT_PIECE_CELLS", {2: cells, 3: cells})
        answers[cells] = occupancy._march(field, a, b, inflation, 0.5 * grid.resolution, 100_000)
    lo, hi = _boxes(occ == OCCUPIED, grid)
    exact = segment_box_distance(a, b, lo, hi).min(axis=1) > inflation
    assert 0 < exact.sum() < n  # both verdicts occur
    for cells, got in answers.items():
        assert np.array_equal(got, exact), cells


@pytest.mark.parametrize("unknown_is_occupied", [False, True])
def test_grid_problem_box_and_field_checkers_agree(unknown_is_occupied):
    """make_grid_problem's two checkers (the closed loop's planner uses "boxes") give the same
    verdicts on points and segments of a map with UNKNOWN cells, in planning bounds inside the
    grid, and the same clearances below the field's cap."""
    rng = np.random.default_rng(11)
    grid = OccupancyGrid(np.array([-2.0, 1.0]), 0.25, (48, 32), np.ones((48, 32), dtype=bool))
    occ = rng.choice(np.array([FREE, OCCUPIED, UNKNOWN], dtype=np.int8), size=grid.shape, p=[0.8, 0.12, 0.08])
    bounds = np.array([[-1.5, 9.5], [1.5, 8.5]])
    kwargs = dict(start=(0.0, 2.0), goal=(8.0, 7.0), inflation=0.3, bounds=bounds,
                  unknown_is_occupied=unknown_is_occupied, max_distance=3.0)
    boxes = make_grid_problem(occ, grid, checker="boxes", **kwargs)
    field = make_grid_problem(occ, grid, **kwargs)
    assert type(boxes.validity).__name__ == "ObstacleValidityChecker"
    assert type(field.validity).__name__ == "GridValidityChecker"
    lattice = rng.integers(0, 2 * np.asarray(grid.shape) + 1, (3000, 2)) * 0.125 + grid.lower  # faces, corners
    points = np.vstack([rng.uniform(bounds[:, 0] - 0.5, bounds[:, 1] + 0.5, (3000, 2)), lattice, lattice + 0.3])
    valid = boxes.validity.is_valid(points)
    np.testing.assert_array_equal(valid, field.validity.is_valid(points))
    a = points[valid]
    b = np.clip(a + rng.normal(0.0, 1.0, a.shape), bounds[:, 0], bounds[:, 1])
    a, b = a[boxes.validity.is_valid(b)], b[boxes.validity.is_valid(b)]
    verdicts = boxes.motion.check_motions(a, b)
    assert verdicts.sum() >= 30 and (~verdicts).sum() >= 30  # both answers are exercised
    np.testing.assert_array_equal(verdicts, field.motion.check_motions(a, b))
    c_boxes, c_field = boxes.validity.clearance(a), field.validity.clearance(a)
    below = c_field < 3.0 - 0.3 - 1e-9
    np.testing.assert_allclose(c_boxes[below], c_field[below], atol=1e-9)


def test_grid_problem_refuses_an_unknown_checker():
    grid = OccupancyGrid(np.zeros(2), 1.0, (4, 4), np.ones((4, 4), dtype=bool))
    with pytest.raises(ValueError, match="checker must be one of boxes, field, got 'voxels'"):
        make_grid_problem(np.zeros((4, 4), np.int8), grid, start=(0.5, 0.5), goal=(3.5, 3.5), inflation=0.1,
                          checker="voxels")
