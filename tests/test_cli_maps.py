"""``ptm-drake plan`` on MovingAI maps (a .scen query or explicit points) and ROS map_server maps,
run in process: the contract JSON plus its ``map`` object, paths re-checked on independently
built problems, the figure's cells lined up with map coordinates, and one-line errors."""

import json
from pathlib import Path

import numpy as np
import pytest

from ptm_drake.cli import main
from ptm_drake.maps import load_movingai_map, load_movingai_scen, load_ros_map, map_problem, query_problem
from ptm_drake.validation import check_path

DATA = Path(__file__).parent / "data" / "maps"
ARENA, SCEN = DATA / "arena.map", DATA / "arena.map.scen"
CONTRACT_KEYS = {
    "scenario", "planner", "seed", "success", "status", "path", "path_length", "planning_time_s",
    "expanded_nodes", "iterations", "collision_checks", "response_cycle_s",
}
PROVENANCE_KEYS = {"options", "termination", "versions", "host", "date"}  # every plan result's self-description
BLOCKED_RGB = (128, 128, 128)  # plotting's blocked-cell colour, #808080

# A ROS map: two rooms joined by a door (image row 0 is the top), one lone occupied pixel near the top.
H, W, RES, ORIGIN = 60, 80, 0.05, (-1.5, 2.25)
MARKER = (5, 10)


def world(row: int, col: int) -> tuple[float, float]:
    """Centre of image pixel (row, col) in metres."""
    return ORIGIN[0] + (col + 0.5) * RES, ORIGIN[1] + (H - 1 - row + 0.5) * RES


@pytest.fixture
def ros_map(tmp_path) -> Path:
    img = np.full((H, W), 254, dtype=np.uint8)
    img[[0, -1], :] = 0
    img[:, [0, -1]] = 0
    img[:, 39:41] = 0          # the wall between the rooms ...
    img[20:30, 39:41] = 254    # ... and its door
    img[MARKER] = 0
    folder = tmp_path / "ros"
    folder.mkdir()
    (folder / "room.pgm").write_bytes(f"P5\n{W} {H}\n255\n".encode() + img.tobytes())
    yaml_path = folder / "room.yaml"
    yaml_path.write_text(f"image: room.pgm\nresolution: {RES}\norigin: [{ORIGIN[0]}, {ORIGIN[1]}, 0.0]\n"
                         "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    return yaml_path


def plan(*args, planner="rrt_connect"):
    return main(["plan", *map(str, args), "--planner", planner, "--seed", "0", "--time-limit", "5"])


def assert_valid_path(data, problem):
    """Starts at the start, ends within tolerance, and passes the independent problem's checks."""
    path = np.asarray(data["path"])
    assert data["success"] is True and data["status"] == "exact_solution"
    np.testing.assert_array_equal(path[0], problem.start)
    assert np.linalg.norm(path[-1] - problem.goal) <= problem.goal_tolerance
    for a, b in zip(path[:-1], path[1:]):
        assert problem.motion.check_motions(a[None], b[None])[0], (a, b)
    dut = check_path(path, problem.validity, problem.motion, spacing=0.01)
    assert dut.valid, dut
    assert data["path_length"] == pytest.approx(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


@pytest.mark.parametrize("planner, safe", [("rrt_connect", 0.0), ("irpa", 0.3)])
def test_scen_query_plans_with_the_contract_keys_and_the_optimum(tmp_path, capsys, planner, safe):
    out = tmp_path / "q.json"
    assert plan(ARENA, "--scen", SCEN, "--query", 40, "--safe-distance", safe, "--json", out, planner=planner) == 0
    assert capsys.readouterr().err == ""
    data = json.loads(out.read_text())
    assert CONTRACT_KEYS <= set(data) and set(data) - CONTRACT_KEYS <= {"map", "extra"} | PROVENANCE_KEYS
    assert data["scenario"] == "arena-q40" and data["planner"] == planner and data["seed"] == 0
    query = load_movingai_scen(SCEN)[40]
    assert data["map"] == {
        "file": str(ARENA), "kind": "movingai", "resolution": 1.0, "start": list(query.start),
        "goal": list(query.goal), "safe_distance": safe, "goal_tolerance": 0.5, "scen": str(SCEN), "query": 40,
        "bucket": query.bucket, "optimal_length": pytest.approx(query.optimal_length),
    }
    assert_valid_path(data, query_problem(load_movingai_map(ARENA), query, safe_distance=safe))


def test_explicit_start_and_goal_on_the_movingai_map(tmp_path):
    out = tmp_path / "p.json"
    assert plan(ARENA, "--start", 3.5, 1.5, "--goal", 45.5, 45.5, "--goal-tolerance", 1.0, "--json", out) == 0
    data = json.loads(out.read_text())
    assert CONTRACT_KEYS <= set(data) and data["scenario"] == "arena"
    assert data["map"] == {"file": str(ARENA), "kind": "movingai", "resolution": 1.0, "start": [3.5, 1.5],
                           "goal": [45.5, 45.5], "safe_distance": 0.0, "goal_tolerance": 1.0}
    assert_valid_path(data, map_problem(load_movingai_map(ARENA), start=(3.5, 1.5), goal=(45.5, 45.5),
                                        goal_tolerance=1.0))


def test_ros_map_plan_through_the_door(tmp_path, ros_map):
    out = tmp_path / "r.json"
    start, goal = world(45, 12), world(10, 70)  # bottom of the left room, top of the right one
    assert plan(ros_map, "--start", *start, "--goal", *goal, "--safe-distance", 0.1, "--goal-tolerance", 0.05,
                "--json", out) == 0
    data = json.loads(out.read_text())
    assert CONTRACT_KEYS <= set(data) and data["scenario"] == "room"
    assert data["map"] == {"file": str(ros_map), "kind": "ros", "resolution": RES,
                           "start": pytest.approx(list(start)), "goal": pytest.approx(list(goal)),
                           "safe_distance": 0.1, "goal_tolerance": 0.05}
    assert_valid_path(data, map_problem(load_ros_map(ros_map), start=start, goal=goal, safe_distance=0.1,
                                        goal_tolerance=0.05))


def test_the_name_of_the_map_in_the_scen_file_is_checked_with_a_warning(tmp_path, capsys):
    renamed = tmp_path / "renamed.map"
    renamed.write_bytes(ARENA.read_bytes())
    assert plan(renamed, "--scen", SCEN, "--query", 3, "--json", tmp_path / "w.json") == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ptm-drake: warning: ") and "'arena.map'" in err[0]
    # A warning of the library's logger: -q (errors only) silences it.
    assert plan(renamed, "--scen", SCEN, "--query", 3, "--json", tmp_path / "w.json", "-q") == 0
    assert capsys.readouterr().err == ""


def _captured_figure(monkeypatch):
    """The figures the plotting module makes (standalone Figures, no pyplot), kept for the test to look at."""
    from matplotlib.figure import Figure

    import ptm_drake.plotting as plotting

    figures = []

    class Kept(Figure):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            figures.append(self)

    monkeypatch.setattr(plotting, "Figure", Kept)
    return figures


def _rgb_at(fig, ax, point) -> tuple[int, int, int]:
    """The rendered colour at a point in data coordinates."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)  # a standalone Figure has no drawing canvas of its own
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    x, y = ax.transData.transform(point)
    return tuple(int(v) for v in rgba[rgba.shape[0] - int(round(y)), int(round(x)), :3])


def test_plot_lines_up_movingai_cells_with_map_coordinates(tmp_path, monkeypatch):
    out, png = tmp_path / "q.json", tmp_path / "fig" / "q.png"
    figures = _captured_figure(monkeypatch)
    assert plan(ARENA, "--scen", SCEN, "--query", 40, "--json", out, "--plot", png) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in png.parent.iterdir()) == ["q.png"]
    (fig,) = figures
    ax = fig.axes[0]
    try:
        # Row 7 of arena.map is "T.......................TT....": cells (24, 7) and (25, 7) are trees.
        grid_map = load_movingai_map(ARENA)
        assert grid_map.occupancy[24, 7] == 1 and grid_map.occupancy[24, 48 - 7] == 0
        assert _rgb_at(fig, ax, (24.5, 7.5)) == BLOCKED_RGB
        assert _rgb_at(fig, ax, (24.5, 48 - 7 + 0.5)) != BLOCKED_RGB  # its mirror image is free
        assert _rgb_at(fig, ax, (22.5, 7.5)) != BLOCKED_RGB
        assert ax.yaxis_inverted()  # y down the page, as the rows of the .map file
        assert "row" in ax.get_ylabel() and "map units" in ax.get_ylabel() and "map units" in ax.get_xlabel()
        assert "arena-q40" in ax.get_title() and "optimum" in ax.get_title()
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert {"blocked cell", "tree", "path", "start", "goal"} <= set(labels)
        path = np.asarray(json.loads(out.read_text())["path"])
        np.testing.assert_allclose(ax.lines[0].get_xydata(), path)
    finally:
        monkeypatch.undo()


def test_plot_of_a_ros_map_has_y_up_in_metres(tmp_path, monkeypatch, ros_map):
    png = tmp_path / "r.png"
    figures = _captured_figure(monkeypatch)
    start, goal = world(45, 12), world(10, 70)
    assert plan(ros_map, "--start", *start, "--goal", *goal, "--json", tmp_path / "r.json", "--plot", png) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (fig,) = figures
    ax = fig.axes[0]
    try:
        assert _rgb_at(fig, ax, world(*MARKER)) == BLOCKED_RGB  # the lone pixel near the top of the image
        assert _rgb_at(fig, ax, world(H - 1 - MARKER[0], MARKER[1])) != BLOCKED_RGB
        assert not ax.yaxis_inverted()
        assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    finally:
        monkeypatch.undo()


BAD_MAP = "type octile\nheight 2\nwidth 3\nmap\n...\n.x.\n"


@pytest.mark.parametrize("target, args, needle", [
    ("paper-2d", ["--scen", SCEN], "paper-2d: --scen: only for a map"),
    ("paper-2d", ["--query", "1"], "paper-2d: --query: only for a map"),
    ("paper-2d", ["--start", "2", "2", "--goal", "49", "24"], "paper-2d: --start, --goal: only for a map"),
    ("paper-2d", ["--safe-distance", "0.1"], "--safe-distance: only for a map"),
    ("paper-2d", ["--goal-tolerance", "1"], "--goal-tolerance: only for a map"),
    (ARENA, ["--query", "1"], f"{ARENA}: --query needs --scen"),
    (ARENA, ["--scen", SCEN], f"{ARENA}: --scen needs --query"),
    (ARENA, ["--scen", SCEN, "--query", "1", "--start", "3.5", "1.5"], "not both"),
    (ARENA, ["--scen", SCEN, "--query", "130"], f"{SCEN}: query: 130 is out of range: the file has 130 queries"),
    (ARENA, ["--scen", SCEN, "--query", "-1"], f"{SCEN}: query: -1 is out of range"),
    (ARENA, ["--start", "2.5", "1.5", "--goal", "24.5", "24.5"],
     f"{ARENA}: start: (2.5, 1.5) lies in a blocked cell (2, 1)"),
    (ARENA, ["--start", "3.5", "1.5", "--goal", "24.5", "7.5"], f"{ARENA}: goal: (24.5, 7.5) lies in a blocked cell"),
    (ARENA, ["--start", "3.5", "1.5"], f"{ARENA}: --goal X Y is required"),
    (ARENA, ["--start", "3.5", "1.5", "--goal", "24.5", "24.5", "--safe-distance", "-1"], "--safe-distance must be"),
    (ARENA, ["--start", "3.5", "1.5", "--goal", "24.5", "24.5", "--goal-tolerance", "-1"], "--goal-tolerance must"),
    ("BAD_MAP", ["--start", "0.5", "0.5", "--goal", "2.5", "0.5"], "line 6: column 2 (x = 1): 'x' is not a map"),
    ("BAD_SCEN", ["--query", "0"], "bad.scen: line 2: expected 9 fields"),
    (DATA / "missing.map", ["--start", "1", "1", "--goal", "2", "2"], "missing.map: file: no such file"),
    ("ROS", ["--scen", SCEN, "--query", "0"], "room.yaml: --scen: .scen queries are for MovingAI maps"),
    ("ROS", ["--start", "-1.475", "3.01", "--goal", "0", "3"], "room.yaml: start: (-1.475, 3.01) lies in a blocked"),
    ("BAD_ROS", ["--start", "0", "3", "--goal", "1", "3"], "bad.yaml: resolution: must be > 0"),
])
def test_bad_input_one_line_error_nothing_written(tmp_path, capsys, ros_map, target, args, needle):
    if target == "BAD_MAP":
        target = tmp_path / "bad.map"
        target.write_text(BAD_MAP)
    elif target == "BAD_SCEN":
        target = ARENA
        args = ["--scen", tmp_path / "bad.scen", *args]
        (tmp_path / "bad.scen").write_text("version 1\n0\tarena.map\t49\t49\t3\t1\n")
    elif target == "ROS":
        target = ros_map
    elif target == "BAD_ROS":
        target = ros_map.with_name("bad.yaml")
        target.write_text(ros_map.read_text().replace(f"resolution: {RES}", "resolution: 0"))
    out = tmp_path / "out" / "r.json"
    assert plan(target, *args, "--json", out, "--plot", out.with_suffix(".png")) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ptm-drake: error: ") and needle in err[0], err
    assert not out.parent.exists()
