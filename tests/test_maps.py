"""Map import: the real MovingAI maps and scenario file, ROS map_server maps
written here (PGM, PNG), the coordinate conventions, planning on imported
maps against independent references (octile Dijkstra, any-angle visibility
graph), and one MapError per kind of bad input."""

import filecmp
import math
import re
import struct
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from ptm_drake.maps import (
    MapError,
    load_movingai_map,
    load_movingai_scen,
    load_ros_map,
    map_problem,
    query_problem,
)
from ptm_drake.planners import make_planner
from ptm_drake.postprocess import shortcut
from ptm_drake.problem import Status, TimeLimit, path_length
from ptm_drake.sensors import FREE, OCCUPIED, UNKNOWN

DATA = Path(__file__).parent / "data" / "maps"
SHARED = Path("/work/shared/maps/movingai")
MAP_FILES = ("README.md", "arena.map", "arena.map.scen", "random-32-32-20.map", "room-32-32-4.map")
MAP_DIRS = [
    pytest.param(DATA, id="tests-data"),
    pytest.param(SHARED, id="shared", marks=pytest.mark.skipif(
        not SHARED.is_dir(), reason=f"{SHARED} is missing (the copies in tests/data/maps are tested)")),
]
SQRT2 = math.sqrt(2.0)


# -- independent references ---------------------------------------------------

def octile_distances(passable: np.ndarray, sources) -> np.ndarray:
    """8-connected Dijkstra on the passable cells ([x, y]), no corner cutting:
    a diagonal move needs both orthogonal neighbours passable. (len(sources), W, H)."""
    w, h = passable.shape
    xs, ys = (a.ravel() for a in np.meshgrid(np.arange(w), np.arange(h), indexing="ij"))
    rows, cols, costs = [], [], []
    for dx, dy in ((1, 0), (0, 1), (1, 1), (1, -1)):
        xt, yt = xs + dx, ys + dy
        inside = (xt < w) & (yt >= 0) & (yt < h)
        x0, y0, x1, y1 = xs[inside], ys[inside], xt[inside], yt[inside]
        ok = passable[x0, y0] & passable[x1, y1]
        if dx and dy:
            ok &= passable[x1, y0] & passable[x0, y1]
        a, b = x0[ok] * h + y0[ok], x1[ok] * h + y1[ok]
        rows += [a, b]
        cols += [b, a]
        costs += [np.full(a.size, SQRT2 if dx and dy else 1.0)] * 2
    graph = coo_matrix((np.concatenate(costs), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(w * h, w * h)).tocsr()
    return dijkstra(graph, indices=[x * h + y for x, y in sources]).reshape(len(sources), w, h)


def _runs(mask: np.ndarray):
    """(x0, x1, y): the maximal runs x0 <= x < x1 of True cells in each row y of a mask [x, y]."""
    pad = np.zeros((mask.shape[0] + 2, mask.shape[1]), dtype=np.int8)
    pad[1:-1] = mask
    step = np.diff(pad, axis=0).T
    y, x0 = np.nonzero(step == 1)
    _, x1 = np.nonzero(step == -1)
    return x0, x1, y


def _interior_boxes(blocked: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Open boxes whose union is the interior of the union of the blocked unit cells:
    each row's runs of blocked cells, and the runs of vertically adjacent pairs
    shifted by half a cell (they cover the seams between rows and the corners
    shared by four blocked cells)."""
    x0, x1, y = _runs(blocked)
    p0, p1, py = _runs(blocked[:, :-1] & blocked[:, 1:])
    lo = np.vstack([np.stack([x0, y], 1), np.stack([p0, py + 0.5], 1)]).astype(float)
    hi = np.vstack([np.stack([x1, y + 1], 1), np.stack([p1, py + 1.5], 1)]).astype(float)
    return lo, hi


def _segments_clear(a, b, lo, hi, chunk=2048) -> np.ndarray:
    """True where segment a -> b meets none of the open boxes (Liang-Barsky, strict)."""
    out = np.ones(len(a), dtype=bool)
    for s in range(0, len(a), chunk):
        enter = np.zeros((len(a[s:s + chunk]), len(lo)))
        leave = np.ones_like(enter)
        for k in range(2):
            p, d = a[s:s + chunk, k, None], (b - a)[s:s + chunk, k, None]
            with np.errstate(divide="ignore", invalid="ignore"):
                t1, t2 = (lo[None, :, k] - p) / d, (hi[None, :, k] - p) / d
            t_in, t_out = np.minimum(t1, t2), np.maximum(t1, t2)
            flat = d[:, 0] == 0  # parallel to the axis: inside the open slab or never
            if flat.any():
                inside = (p[flat] > lo[None, :, k]) & (p[flat] < hi[None, :, k])
                t_in[flat] = np.where(inside, -np.inf, np.inf)
                t_out[flat] = np.where(inside, np.inf, -np.inf)
            np.maximum(enter, t_in, out=enter)
            np.minimum(leave, t_out, out=leave)
        out[s:s + chunk] = ~np.any(enter < leave - 1e-9, axis=1)
    return out


class VisibilityGraph:
    """Shortest paths that avoid the interior of the blocked unit cells ([x, y]):
    a visibility graph on the reflex grid vertices. Its length is a lower bound
    of every valid path's (valid paths keep off the blocked cells' boundary too)."""

    def __init__(self, blocked: np.ndarray):
        pad = np.pad(blocked, 1, constant_values=True)  # outside the map counts as blocked here
        c00, c10, c01, c11 = pad[:-1, :-1], pad[1:, :-1], pad[:-1, 1:], pad[1:, 1:]
        count = c00.astype(int) + c10 + c01 + c11
        reflex = (count == 1) | ((count == 2) & (c00 == c11))
        self.nodes = np.argwhere(reflex).astype(float)
        self.lo, self.hi = _interior_boxes(blocked)
        i, j = np.triu_indices(len(self.nodes), 1)
        ok = _segments_clear(self.nodes[i], self.nodes[j], self.lo, self.hi)
        self.i, self.j = i[ok], j[ok]

    def length(self, start, goal) -> float:
        n = len(self.nodes)
        ends = np.asarray([start, goal], float)
        nodes = np.vstack([self.nodes, ends])
        i = np.concatenate([np.repeat([n, n + 1], n), [n]])
        j = np.concatenate([np.arange(n), np.arange(n), [n + 1]])
        ok = _segments_clear(nodes[i], nodes[j], self.lo, self.hi)
        i, j = np.concatenate([self.i, i[ok]]), np.concatenate([self.j, j[ok]])
        w = np.linalg.norm(nodes[i] - nodes[j], axis=1)
        graph = coo_matrix((np.concatenate([w, w]), (np.concatenate([i, j]), np.concatenate([j, i]))),
                           shape=(n + 2, n + 2)).tocsr()
        return float(dijkstra(graph, indices=n)[n + 1])


_GRAPHS: dict[str, VisibilityGraph] = {}


def any_angle_length(grid_map, start, goal) -> float:
    """The any-angle shortest length on a MovingAI map (the graph is built once per map)."""
    if grid_map.source not in _GRAPHS:
        _GRAPHS[grid_map.source] = VisibilityGraph(grid_map.occupancy != FREE)
    return _GRAPHS[grid_map.source].length(start, goal)


def cells_along(path, resolution, lower, spacing=0.01) -> np.ndarray:
    """Grid indices of points every ``spacing`` along a polyline (an independent sampled check)."""
    pts = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing)))
        pts.append(a + np.linspace(0, 1, n + 1)[1:, None] * (b - a))
    return np.floor((np.vstack(pts) - lower) / resolution).astype(int)


def test_visibility_graph_reference_on_small_maps():
    """The reference itself: around one blocked cell, through a shared corner,
    and never along the seam inside a two-cell-thick wall."""
    one = np.zeros((3, 3), dtype=bool)
    one[1, 1] = True
    assert VisibilityGraph(one).length((0.5, 1.5), (2.5, 1.5)) == pytest.approx(1.0 + math.sqrt(2.0))
    assert VisibilityGraph(one).length((0.5, 0.5), (2.5, 0.5)) == pytest.approx(2.0)
    diagonal = np.array([[True, False], [False, True]])
    assert VisibilityGraph(diagonal).length((1.5, 0.5), (0.5, 1.5)) == pytest.approx(math.sqrt(2.0))
    wall = np.zeros((4, 3), dtype=bool)
    wall[1:3, :] = True
    assert VisibilityGraph(wall).length((0.5, 1.0), (3.5, 1.0)) == math.inf
    assert VisibilityGraph(wall).length((0.5, 1.0), (0.5, 2.5)) == pytest.approx(1.5)


# -- MovingAI -----------------------------------------------------------------

def test_copies_match_the_shared_maps():
    if not SHARED.is_dir():
        pytest.skip(f"{SHARED} is missing (the copies in tests/data/maps are tested)")
    for name in MAP_FILES:
        assert filecmp.cmp(DATA / name, SHARED / name, shallow=False), name


@pytest.mark.parametrize("folder", MAP_DIRS)
def test_movingai_maps_sizes_and_known_cells(folder):
    dut = load_movingai_map(folder / "arena.map")
    assert dut.name == "arena" and dut.source == str(folder / "arena.map")
    assert dut.occupancy.shape == (49, 49) and dut.occupancy.dtype == np.int8
    assert dut.grid.shape == (49, 49) and dut.grid.resolution == 1.0
    np.testing.assert_array_equal(dut.grid.lower, [0.0, 0.0])
    np.testing.assert_array_equal(dut.upper, [49.0, 49.0])
    np.testing.assert_array_equal(dut.grid.free, dut.occupancy == FREE)
    assert not (dut.occupancy == UNKNOWN).any()
    assert (dut.occupancy[:, 0] == OCCUPIED).all() and (dut.occupancy[:, 48] == OCCUPIED).all()
    # Row 1 of the file: "TTT............TTTT.TTT...": x is the column, y the row.
    assert dut.occupancy[2, 1] == OCCUPIED and dut.occupancy[3, 1] == FREE
    assert dut.occupancy[15, 1] == OCCUPIED and dut.occupancy[19, 1] == FREE
    assert int((dut.occupancy == OCCUPIED).sum()) == 347
    # A cell [x, x + 1] x [y, y + 1] is found by the grid at its centre.
    assert dut.grid.index_of([3.5, 1.5]) == (np.array([3]), np.array([1]))

    dut = load_movingai_map(folder / "random-32-32-20.map")
    assert dut.occupancy.shape == (32, 32)
    # Row 0 "..........@......@...@.@........", row 1 "@...@.@@...".
    assert dut.occupancy[0, 0] == FREE and dut.occupancy[10, 0] == OCCUPIED and dut.occupancy[17, 0] == OCCUPIED
    assert dut.occupancy[0, 1] == OCCUPIED and dut.occupancy[1, 1] == FREE and dut.occupancy[7, 1] == OCCUPIED
    assert 0.15 < (dut.occupancy == OCCUPIED).mean() < 0.25

    dut = load_movingai_map(folder / "room-32-32-4.map")
    assert dut.occupancy.shape == (32, 32)
    # Row 0 "@@@.@.@@@.@@@...".
    np.testing.assert_array_equal(dut.occupancy[:6, 0], [OCCUPIED, OCCUPIED, OCCUPIED, FREE, OCCUPIED, FREE])
    assert int((dut.occupancy == OCCUPIED).sum()) == 342


@pytest.mark.parametrize("folder", MAP_DIRS)
def test_movingai_scen_queries_are_on_passable_cells(folder):
    dut = load_movingai_scen(folder / "arena.map.scen")
    grid_map = load_movingai_map(folder / "arena.map")
    assert len(dut) == 130
    assert sorted({q.bucket for q in dut}) == list(range(13))
    assert all(sum(q.bucket == b for q in dut) == 10 for b in range(13))
    first = dut[0]
    assert (first.bucket, first.map_name, first.width, first.height) == (0, "arena.map", 49, 49)
    assert first.start == (19.5, 26.5) and first.goal == (19.5, 29.5) and first.optimal_length == 3.0
    assert dut[-1].optimal_length == pytest.approx(48.38477631)
    for q in dut:
        for p in (q.start, q.goal):
            x, y = int(p[0]), int(p[1])
            assert p == (x + 0.5, y + 0.5)
            assert grid_map.occupancy[x, y] == FREE, q


def test_octile_optimum_matches_dijkstra():
    grid_map = load_movingai_map(DATA / "arena.map")
    dut = load_movingai_scen(DATA / "arena.map.scen")
    starts = [(int(q.start[0]), int(q.start[1])) for q in dut]
    dist = octile_distances(grid_map.occupancy == FREE, starts)
    for k, q in enumerate(dut):
        assert dist[k, int(q.goal[0]), int(q.goal[1])] == pytest.approx(q.optimal_length, abs=1e-6), q


def test_any_angle_reference_is_between_the_straight_line_and_the_octile_optimum():
    """An octile path is a path of the any-angle problem, so the visibility graph is
    at most the octile optimum; it is shorter off the eight directions."""
    grid_map = load_movingai_map(DATA / "arena.map")
    ratios = []
    for q in load_movingai_scen(DATA / "arena.map.scen")[5::10]:
        length = any_angle_length(grid_map, q.start, q.goal)
        assert math.dist(q.start, q.goal) - 1e-9 <= length <= q.optimal_length + 1e-6
        ratios.append(q.optimal_length / length)
    assert max(ratios) > 1.03


@pytest.mark.parametrize("index", [40, 81, 122])
def test_rrt_connect_solves_scen_queries(index):
    grid_map = load_movingai_map(DATA / "arena.map")
    query = load_movingai_scen(DATA / "arena.map.scen")[index]
    problem = query_problem(grid_map, query)
    dut = make_planner("rrt_connect", rng=np.random.default_rng(0))
    result = dut.solve(problem, TimeLimit(5.0))
    assert result.status == Status.EXACT_SOLUTION
    np.testing.assert_array_equal(result.path[0], query.start)
    np.testing.assert_array_equal(result.path[-1], query.goal)
    reference = any_angle_length(grid_map, query.start, query.goal)
    assert result.path_length >= reference - 1e-9
    short = shortcut(result.path, problem.motion)
    assert reference - 1e-9 <= path_length(short) <= 2.0 * query.optimal_length
    cells = cells_along(short, 1.0, np.zeros(2))
    assert (grid_map.occupancy[cells[:, 0], cells[:, 1]] == FREE).all()


def test_rrt_connect_through_the_room_map_doors():
    grid_map = load_movingai_map(DATA / "room-32-32-4.map")
    start, goal = (1.5, 1.5), (10.5, 6.5)  # three rooms apart, through one-cell doors
    problem = map_problem(grid_map, start=start, goal=goal, safe_distance=0.1)
    dut = make_planner("rrt_connect", rng=np.random.default_rng(0))
    result = dut.solve(problem, TimeLimit(5.0))
    assert result.status == Status.EXACT_SOLUTION
    assert result.path_length >= any_angle_length(grid_map, start, goal)
    cells = cells_along(result.path, 1.0, np.zeros(2))
    assert (grid_map.occupancy[cells[:, 0], cells[:, 1]] == FREE).all()


def test_map_problem_validity_on_cell_boundaries():
    grid_map = load_movingai_map(DATA / "arena.map")
    dut = map_problem(grid_map, start=(3.5, 1.5), goal=(19.5, 1.5))
    assert dut.name == "arena" and dut.goal_tolerance == 0.5
    np.testing.assert_array_equal(dut.space.lower, [0, 0])
    np.testing.assert_array_equal(dut.space.upper, [49, 49])
    # (3, 1) is free, (2, 1) and row 0 are trees: their shared boundary is invalid.
    np.testing.assert_array_equal(dut.validity.is_valid(np.array([[3.0, 1.5], [3.01, 1.5], [3.5, 1.0], [3.5, 1.01]])),
                                  [False, True, False, True])
    safe = map_problem(grid_map, start=(3.5, 1.5), goal=(19.5, 1.5), safe_distance=0.3)
    np.testing.assert_array_equal(safe.validity.is_valid(np.array([[3.29, 1.5], [3.31, 1.5]])), [False, True])


@pytest.mark.parametrize("name", ["arena", "random-32-32-20", "room-32-32-4"])
@pytest.mark.parametrize("safe", [0.0, 0.3])
def test_box_and_field_checkers_agree(name, safe):
    """The default checker (blocked cells merged into boxes, compiled obstacle kernels) and the
    distance field's give the same verdicts on points and segments, including points on
    cell boundaries and segments grazing corners."""
    grid_map = load_movingai_map(DATA / f"{name}.map")
    free = np.argwhere(grid_map.occupancy == FREE) + 0.5
    boxes = map_problem(grid_map, start=free[0], goal=free[-1], safe_distance=safe)
    field = map_problem(grid_map, start=free[0], goal=free[-1], safe_distance=safe, checker="field")
    assert type(boxes.validity).__name__ == "ObstacleValidityChecker"
    assert type(field.validity).__name__ == "GridValidityChecker"
    rng = np.random.default_rng(7)
    lattice = rng.integers(0, 2 * np.asarray(grid_map.occupancy.shape) + 1, (4000, 2)) / 2.0  # faces and corners
    points = np.vstack([rng.uniform(grid_map.lower, grid_map.upper, (4000, 2)), lattice, lattice + safe])
    np.testing.assert_array_equal(boxes.validity.is_valid(points), field.validity.is_valid(points))
    a = points[boxes.validity.is_valid(points)]
    b = np.clip(a + rng.normal(0.0, 3.0, a.shape), grid_map.lower, grid_map.upper)
    ok = boxes.validity.is_valid(b)
    a, b = a[ok], b[ok]
    verdicts = boxes.motion.check_motions(a, b)
    assert verdicts.sum() >= 100 and (~verdicts).sum() >= 100  # both answers are exercised
    np.testing.assert_array_equal(verdicts, field.motion.check_motions(a, b))


def test_blocked_cell_boxes_cover_exactly_the_blocked_cells():
    from ptm_drake.occupancy import blocked_cell_boxes

    rng = np.random.default_rng(3)
    for shape in [(1, 1), (13, 17), (40, 3), (7, 8, 9)]:
        for density in (0.0, 0.2, 0.7, 1.0):
            blocked = rng.random(shape) < density
            lo, hi = blocked_cell_boxes(blocked)
            cover = np.zeros(shape, dtype=int)
            for l, h in zip(lo, hi):
                assert np.all(l < h)
                cover[tuple(slice(x, y) for x, y in zip(l, h))] += 1
            np.testing.assert_array_equal(cover, blocked.astype(int))  # disjoint, exact union
    full = blocked_cell_boxes(np.ones((5, 6), bool))
    assert full[0].tolist() == [[0, 0]] and full[1].tolist() == [[5, 6]]


def test_map_problem_rejects_an_unknown_checker():
    grid_map = load_movingai_map(DATA / "arena.map")
    with pytest.raises(MapError, match=r"checker: must be one of boxes, field, got 'grid'"):
        map_problem(grid_map, start=(3.5, 1.5), goal=(19.5, 1.5), checker="grid")


@pytest.mark.parametrize("checker", ["boxes", "field"])
@pytest.mark.parametrize("start, goal, key, reason", [
    ((2.5, 1.5), (3.5, 1.5), "start", "(2.5, 1.5) lies in a blocked cell (2, 1)"),
    ((3.5, 1.5), (3.0, 1.5), "goal", "(3, 1.5) lies on the boundary of a blocked cell"),
    ((3.5, 1.5), (60.0, 1.5), "goal", "lies outside the map [0, 49] x [0, 49]"),
    ((3.5, 1.5), (1.0,), "goal", "expected two finite numbers"),
])
def test_map_problem_rejects_bad_start_and_goal(start, goal, key, reason, checker):
    grid_map = load_movingai_map(DATA / "arena.map")
    with pytest.raises(MapError) as err:
        map_problem(grid_map, start=start, goal=goal, checker=checker)
    assert err.value.key == key and reason in err.value.reason
    assert str(err.value).startswith(f"{grid_map.source}: {key}: ")


@pytest.mark.parametrize("checker", ["boxes", "field"])
def test_map_problem_rejects_points_near_walls(checker):
    grid_map = load_movingai_map(DATA / "arena.map")
    with pytest.raises(MapError, match=r"start: \(3.5, 1.5\) is within safe_distance 0.6 of a blocked cell"):
        map_problem(grid_map, start=(3.5, 1.5), goal=(24.5, 24.5), safe_distance=0.6, checker=checker)


def test_query_problem_checks_the_map_size():
    grid_map = load_movingai_map(DATA / "room-32-32-4.map")
    query = load_movingai_scen(DATA / "arena.map.scen")[0]
    with pytest.raises(MapError, match="query: the query is for a 49 x 49 map"):
        query_problem(grid_map, query)


# -- ROS map_server -----------------------------------------------------------

H, W, RES, ORIGIN = 60, 80, 0.05, (-1.5, 2.25)
DOOR_ROWS = (20, 30)   # image rows of the door in the wall (rows 20..29)
WALL_COLS = (39, 41)   # image columns of the wall (39 and 40)
MARKER = (5, 10)       # a lone occupied pixel: image row 5 (near the top), column 10
UNKNOWN_PATCH = (slice(45, 55), slice(55, 70))


def room_image() -> np.ndarray:
    """Two rooms joined by a door, as an 8-bit image (row 0 = top): 0 wall, 254 free, 205 unknown."""
    img = np.full((H, W), 254, dtype=np.uint8)
    img[[0, -1], :] = 0
    img[:, [0, -1]] = 0
    img[:, WALL_COLS[0]:WALL_COLS[1]] = 0
    img[DOOR_ROWS[0]:DOOR_ROWS[1], WALL_COLS[0]:WALL_COLS[1]] = 254
    img[MARKER] = 0
    img[UNKNOWN_PATCH] = 205
    return img


def write_pgm(path: Path, img: np.ndarray, maxval: int = 255, ascii_: bool = False) -> Path:
    header = f"{'P2' if ascii_ else 'P5'}\n# written by test_maps\n{img.shape[1]} {img.shape[0]}\n{maxval}\n"
    if ascii_:
        body = "\n".join(" ".join(str(int(v)) for v in row) for row in img).encode() + b"\n"
    else:
        body = img.astype(np.uint8 if maxval < 256 else ">u2").tobytes()
    path.write_bytes(header.encode() + body)
    return path


def write_yaml(path: Path, image: str, **overrides) -> Path:
    keys = {"image": image, "resolution": RES, "origin": f"[{ORIGIN[0]}, {ORIGIN[1]}, 0.0]", "negate": 0,
            "occupied_thresh": 0.65, "free_thresh": 0.196}
    keys.update(overrides)
    path.write_text("".join(f"{k}: {v}\n" for k, v in keys.items() if v is not None))
    return path


def world(row: int, col: int) -> tuple[float, float]:
    """Centre of image pixel (row, col): row 0 is the top of the map."""
    return ORIGIN[0] + (col + 0.5) * RES, ORIGIN[1] + (H - 1 - row + 0.5) * RES


@pytest.fixture
def room_map(tmp_path):
    write_pgm(tmp_path / "room.pgm", room_image())
    return write_yaml(tmp_path / "room.yaml", "room.pgm")


def test_ros_pgm_map_coordinates(room_map):
    dut = load_ros_map(room_map)
    assert dut.name == "room" and dut.source == str(room_map)
    assert dut.occupancy.shape == (W, H) and dut.grid.shape == (W, H)
    assert dut.grid.resolution == RES
    np.testing.assert_allclose(dut.grid.lower, ORIGIN)
    np.testing.assert_allclose(dut.upper, [ORIGIN[0] + W * RES, ORIGIN[1] + H * RES])
    np.testing.assert_array_equal(dut.grid.free, dut.occupancy == FREE)
    # The y flip: image row r is y index H - 1 - r.
    np.testing.assert_array_equal(dut.occupancy, np.select(
        [room_image() == 0, room_image() == 254], [OCCUPIED, FREE], UNKNOWN)[::-1].T)
    x, y = world(*MARKER)
    assert (x, y) == pytest.approx((-0.975, 4.975))
    assert dut.occupancy[dut.grid.index_of([x, y])] == OCCUPIED
    for dx, dy in ((RES, 0), (-RES, 0), (0, RES), (0, -RES)):
        assert dut.occupancy[dut.grid.index_of([x + dx, y + dy])] == FREE
    assert dut.occupancy[dut.grid.index_of(world(50, 60))] == UNKNOWN
    # Mirror-image check: the pixel at the marker's y mirrored is free.
    assert dut.occupancy[dut.grid.index_of(world(H - 1 - MARKER[0], MARKER[1]))] == FREE


def test_ros_map_plan_through_the_door(room_map):
    grid_map = load_ros_map(room_map)
    start, goal = world(45, 12), world(10, 70)
    problem = map_problem(grid_map, start=start, goal=goal, safe_distance=0.1, goal_tolerance=0.05)
    dut = make_planner("rrt_connect", rng=np.random.default_rng(0))
    result = dut.solve(problem, TimeLimit(5.0))
    assert result.status == Status.EXACT_SOLUTION
    path = result.path
    cells = cells_along(path, RES, grid_map.lower)
    assert (grid_map.occupancy[cells[:, 0], cells[:, 1]] == FREE).all()
    # Where the path crosses the wall's middle, it is in the door.
    x_wall = ORIGIN[0] + 0.5 * (WALL_COLS[0] + WALL_COLS[1]) * RES
    k = int(np.nonzero((path[:-1, 0] - x_wall) * (path[1:, 0] - x_wall) <= 0)[0][0])
    t = (x_wall - path[k, 0]) / (path[k + 1, 0] - path[k, 0])
    y_cross = path[k, 1] + t * (path[k + 1, 1] - path[k, 1])
    door_low, door_high = world(DOOR_ROWS[1] - 1, 0)[1] - RES / 2, world(DOOR_ROWS[0], 0)[1] + RES / 2
    assert door_low + 0.1 < y_cross < door_high - 0.1
    # Without the door there is no way through.
    closed = room_image()
    closed[DOOR_ROWS[0]:DOOR_ROWS[1], WALL_COLS[0]:WALL_COLS[1]] = 0
    write_pgm(room_map.parent / "room.pgm", closed)
    blocked = map_problem(load_ros_map(room_map), start=start, goal=goal, safe_distance=0.1)
    result = make_planner("rrt_connect", rng=np.random.default_rng(0)).solve(blocked, TimeLimit(0.3))
    assert result.status != Status.EXACT_SOLUTION


def test_ros_image_variants_agree(room_map, tmp_path):
    from PIL import Image

    img = room_image()
    reference = load_ros_map(room_map).occupancy
    write_pgm(tmp_path / "ascii.pgm", img, ascii_=True)
    write_pgm(tmp_path / "deep.pgm", img.astype(np.uint16) * 257, maxval=65535)
    write_pgm(tmp_path / "negated.pgm", 255 - img)
    Image.fromarray(img).save(tmp_path / "grey.png")
    Image.fromarray(img.astype(np.uint16) * 257).save(tmp_path / "deep.png")
    Image.fromarray(np.repeat(img[..., None], 3, axis=2)).save(tmp_path / "rgb.png")
    for image, negate in (("ascii.pgm", 0), ("deep.pgm", 0), ("negated.pgm", 1), ("grey.png", 0),
                          ("deep.png", 0), ("rgb.png", 0)):
        dut = load_ros_map(write_yaml(tmp_path / f"{image}.yaml", image, negate=negate))
        np.testing.assert_array_equal(dut.occupancy, reference, err_msg=image)
    # RGBA: the colour is the channel mean (as map_server), alpha 0 is unknown.
    rgba = np.zeros((H, W, 4), dtype=np.uint8)
    rgba[..., :3] = img[..., None]
    rgba[..., 3] = 255
    rgba[2, 3, :3] = (255, 0, 0)      # mean 85: p = 0.667 > 0.65, occupied
    rgba[2, 4, :3] = (255, 255, 100)  # mean 203.3: p = 0.203, unknown
    rgba[2, 5, 3] = 0                 # a transparent free pixel
    Image.fromarray(rgba).save(tmp_path / "rgba.png")
    dut = load_ros_map(write_yaml(tmp_path / "rgba.yaml", "rgba.png", mode="scale"))
    expected = reference.copy()
    expected[3, H - 3], expected[4, H - 3], expected[5, H - 3] = OCCUPIED, UNKNOWN, UNKNOWN
    np.testing.assert_array_equal(dut.occupancy, expected)


def test_ros_thresholds_are_strict(tmp_path):
    # p = (255 - v) / 255: v = 89 is p = 0.651 (occupied), v = 90 is p = 0.647 (unknown),
    # v = 205 is p = 0.19608 (unknown at free 0.196), v = 206 is p = 0.192 (free).
    img = np.array([[89, 90, 205, 206]], dtype=np.uint8)
    write_pgm(tmp_path / "t.pgm", img)
    dut = load_ros_map(write_yaml(tmp_path / "t.yaml", "t.pgm", resolution="5e-2"))  # YAML 1.1 reads it as text
    np.testing.assert_array_equal(dut.occupancy[:, 0], [OCCUPIED, UNKNOWN, UNKNOWN, FREE])
    assert dut.grid.resolution == 0.05


# -- errors -------------------------------------------------------------------

def _movingai(rows, header="type octile\nheight {h}\nwidth {w}\nmap\n"):
    return header.format(h=len(rows), w=len(rows[0])) + "".join(r + "\n" for r in rows)


GOOD_ROWS = ["@@@@", "@..@", "@.G@", "@@@@"]
BAD_MAPS = [
    ("bad_char.map", _movingai(["@@@@", "@.x@", "@..@", "@@@@"]), "line 6", "column 3 (x = 2): 'x'"),
    ("bad_type.map", _movingai(GOOD_ROWS, "type tile\nheight {h}\nwidth {w}\nmap\n"), "line 1", "type octile"),
    ("bad_height.map", _movingai(GOOD_ROWS, "type octile\nheight four\nwidth {w}\nmap\n"), "line 2", "height"),
    ("no_map_line.map", _movingai(GOOD_ROWS, "type octile\nheight {h}\nwidth {w}\nmaps\n"), "line 4", "'map'"),
    ("short_row.map", _movingai(["@@@@", "@.@", "@..@", "@@@@"]), "line 6", "has 3 characters, expected width 4"),
    ("few_rows.map", "type octile\nheight 5\nwidth 4\nmap\n" + "@@@@\n" * 4, "line 9", "after 4 map rows"),
    ("many_rows.map", _movingai(GOOD_ROWS) + "@@@@\n", "line 9", "after the 4 map rows"),
    ("empty.map", "", "line 1", "empty file"),
    ("huge.map", "type octile\nheight 100000\nwidth 100000\nmap\n", "line 2", "more than the 50000000"),
]


@pytest.mark.parametrize("name, text, key, reason", BAD_MAPS, ids=[b[0] for b in BAD_MAPS])
def test_bad_movingai_map(tmp_path, name, text, key, reason):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(MapError) as err:
        load_movingai_map(path)
    assert err.value.source == str(path) and err.value.key == key and reason in err.value.reason
    assert str(err.value).startswith(f"{path}: {key}: ")


def test_movingai_map_accepts_crlf_and_swapped_header(tmp_path):
    path = tmp_path / "crlf.map"
    path.write_bytes(b"type octile\r\nwidth 4\r\nheight 2\r\nmap\r\n@.GS\r\nOTW.\r\n")
    dut = load_movingai_map(path)
    np.testing.assert_array_equal(dut.occupancy, [[OCCUPIED, OCCUPIED], [FREE, OCCUPIED],
                                                  [FREE, OCCUPIED], [FREE, FREE]])


@settings(max_examples=40, deadline=None)
@given(arrays(np.uint8, st.tuples(st.integers(1, 9), st.integers(1, 9)), elements=st.sampled_from(b".GS@OTW")))
def test_movingai_map_round_trip(tmp_path_factory, chars):
    """Any grid of map characters: row y, column x is occupancy[x, y]."""
    path = tmp_path_factory.mktemp("roundtrip") / "m.map"
    path.write_text(_movingai(["".join(map(chr, row)) for row in chars]))
    dut = load_movingai_map(path)
    expected = np.where(np.isin(chars, np.frombuffer(b".GS", np.uint8)), FREE, OCCUPIED)
    np.testing.assert_array_equal(dut.occupancy, expected.T)


@settings(max_examples=40, deadline=None)
@given(arrays(np.uint16, st.tuples(st.integers(1, 7), st.integers(1, 7)), elements=st.integers(0, 1000)),
       st.booleans(), st.booleans(), st.floats(0.0, 0.9), st.floats(0.01, 1.0))
def test_pgm_round_trip(tmp_path_factory, values, ascii_, negate, free, gap):
    """P2/P5 PGM of any size and maxval: map_server's rule, y flipped."""
    folder = tmp_path_factory.mktemp("pgm")
    maxval = max(int(values.max()), 1)
    occupied = min(free + gap, 1.0)
    write_pgm(folder / "m.pgm", values, maxval=maxval, ascii_=ascii_)
    dut = load_ros_map(write_yaml(folder / "m.yaml", "m.pgm", negate=int(negate), free_thresh=free,
                                  occupied_thresh=occupied))
    p = values / maxval if negate else (maxval - values) / maxval
    expected = np.select([p > occupied, p < free], [OCCUPIED, FREE], UNKNOWN)
    np.testing.assert_array_equal(dut.occupancy, expected[::-1].T)


def test_missing_files(tmp_path):
    for load in (load_movingai_map, load_movingai_scen, load_ros_map):
        with pytest.raises(MapError, match=re.escape(f"{tmp_path / 'absent'}: file: no such file")):
            load(tmp_path / "absent")
    with pytest.raises(MapError, match=re.escape(f"{tmp_path}: file: is a directory")):
        load_movingai_map(tmp_path)


def test_non_utf8_map(tmp_path):
    path = tmp_path / "latin1.map"
    path.write_bytes(_movingai(GOOD_ROWS).encode().replace(b"@.G@", b"@.\xe9@"))
    with pytest.raises(MapError, match=r"latin1.map: line 7: not valid UTF-8"):
        load_movingai_map(path)


BAD_SCENS = [
    ("version.scen", "version 2\n", "line 1", "expected 'version 1'"),
    ("empty.scen", "", "line 1", "an empty file"),
    ("fields.scen", "version 1\n0\tarena.map\t49\t49\t19\t26\t19\t29\n", "line 2", "expected 9 fields"),
    ("integer.scen", "version 1.0\n\n0\ta.map\t49\t49\t19\t26\t19.5\t29\t3\n", "line 3", "goal x: expected an integer"),
    ("range.scen", "version 1\n0\ta.map\t49\t49\t49\t26\t19\t29\t3\n", "line 2", "start x: expected an integer in [0, 49)"),
    ("length.scen", "version 1\n0\ta.map\t49\t49\t1\t2\t3\t4\tnan\n", "line 2", "optimal length"),
]


@pytest.mark.parametrize("name, text, key, reason", BAD_SCENS, ids=[b[0] for b in BAD_SCENS])
def test_bad_movingai_scen(tmp_path, name, text, key, reason):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(MapError) as err:
        load_movingai_scen(path)
    assert err.value.source == str(path) and err.value.key == key and reason in err.value.reason


def test_scen_whitespace_separated(tmp_path):
    path = tmp_path / "spaces.scen"
    path.write_text("version 1.0\n3 my.map 10 8 1 2 9 7 9.5\n")
    (dut,) = load_movingai_scen(path)
    assert (dut.bucket, dut.map_name, dut.width, dut.height) == (3, "my.map", 10, 8)
    assert dut.start == (1.5, 2.5) and dut.goal == (9.5, 7.5) and dut.optimal_length == 9.5


def _png_header_only(width, height) -> bytes:
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"")) + chunk(b"IEND", b"")


BAD_ROS = [
    ("missing_image", {"image": "nowhere.pgm"}, "image", "nowhere.pgm"),
    ("yaw", {"origin": "[0.0, 0.0, 0.5]"}, "origin", "rotated maps are not supported"),
    ("origin_short", {"origin": "[0.0, 0.0]"}, "origin", "expected [x, y, yaw]"),
    ("free_above_occupied", {"free_thresh": 0.7}, "free_thresh", "must be in [0, occupied_thresh"),
    ("occupied_above_one", {"occupied_thresh": 1.5}, "occupied_thresh", "must be in [0, 1]"),
    ("thresh_text", {"free_thresh": "low"}, "free_thresh", "expected a finite number"),
    ("resolution_nan", {"resolution": ".nan"}, "resolution", "expected a finite number"),
    ("unknown_key", {"frame_id": "map"}, "frame_id", "unknown key"),
    ("missing_key", {"negate": None}, "negate", "missing required key"),
    ("negate_two", {"negate": 2}, "negate", "expected 0 or 1"),
    ("resolution", {"resolution": 0}, "resolution", "must be > 0"),
    ("raw_mode", {"mode": "raw"}, "mode", "raw mode is not supported"),
    ("bad_mode", {"mode": "fancy"}, "mode", "expected trinary, scale or raw"),
]


@pytest.mark.parametrize("name, overrides, key, reason", BAD_ROS, ids=[b[0] for b in BAD_ROS])
def test_bad_ros_yaml(tmp_path, name, overrides, key, reason):
    write_pgm(tmp_path / "room.pgm", room_image())
    keys = {"image": "room.pgm", **overrides}
    path = write_yaml(tmp_path / f"{name}.yaml", keys.pop("image"), **keys)
    with pytest.raises(MapError) as err:
        load_ros_map(path)
    assert err.value.source == str(path) and err.value.key == key and reason in err.value.reason
    assert str(err.value).startswith(f"{path}: {key}: ")


def test_bad_ros_yaml_syntax_and_size(tmp_path):
    path = tmp_path / "syntax.yaml"
    path.write_text("image: room.pgm\nresolution: [0.05\n")
    with pytest.raises(MapError, match=r"syntax.yaml: line \d+: invalid YAML"):
        load_ros_map(path)
    path = tmp_path / "list.yaml"
    path.write_text("- image\n")
    with pytest.raises(MapError, match=r"list.yaml: expected a mapping"):
        load_ros_map(path)
    path = tmp_path / "big.yaml"
    path.write_text("# padding\n" * 110_000)
    with pytest.raises(MapError, match=r"big.yaml: file: \d+ bytes, more than the 1048576"):
        load_ros_map(path)


BAD_IMAGES = [
    ("huge.pgm", b"P5\n100000 100000\n255\n", "header", "more than the 50000000"),
    ("huge_ascii.pgm", b"P2 100000 100000 255\n", "header", "more than the 50000000"),
    ("huge.png", _png_header_only(10_000, 6_000), "header", "more than the 50000000"),
    ("truncated.pgm", b"P5\n80 60\n255\n" + bytes(100), "pixels", "truncated"),
    ("maxval.pgm", b"P5\n2 1\n0\n\x00\x00", "header", "maxval"),
    ("over_maxval.pgm", b"P2\n2 1\n15\n3 16\n", "pixels", "exceeds maxval 15"),
    ("header.pgm", b"P5\n80", "header", "malformed PGM header"),
    ("text.png", b"not an image at all", "image", "not an image format"),
]


@pytest.mark.parametrize("name, data, key, reason", BAD_IMAGES, ids=[b[0] for b in BAD_IMAGES])
def test_bad_ros_image(tmp_path, name, data, key, reason):
    (tmp_path / name).write_bytes(data)
    t0 = time.perf_counter()
    with pytest.raises(MapError) as err:
        load_ros_map(write_yaml(tmp_path / "map.yaml", name))
    assert time.perf_counter() - t0 < 1.0  # refused from the header, nothing allocated
    assert err.value.source == str(tmp_path / name) and err.value.key == key and reason in err.value.reason
