"""The hard benchmark suite ptm_drake/bench/suite/: valid, solvable, reproducible scenes.

Every YAML file there is a scene, except experiment manifests (a top-level
``scenarios`` list, such as the bench runner's suite.yaml), which are skipped.

Every scene loads, is not solved by the straight line, is certified
solvable by the generator's grid certificate and (2D) has a visibility-graph
reference path that passes a dense validity check. The visibility graph of
maze-15x15 and clutter-300 takes 15-35 s each, so those two run only with
PTM_SUITE_SLOW=1 (the generator's --verify computes them every time).
"""

from __future__ import annotations

import importlib.util
import math
import os
import re
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from ptm_drake.geometry import Box
from ptm_drake.planners import make_planner
from ptm_drake.problem import IterationLimit, path_length
from ptm_drake.scenario import build_problem, load_scenario
from ptm_drake.validation import check_path, dense_points

ROOT = Path(__file__).resolve().parents[1]
SUITE = ROOT / "ptm_drake" / "bench" / "suite"


def _is_manifest(path: Path) -> bool:
    """An experiment manifest (a top-level ``scenarios`` list, e.g. suite.yaml), not a scene."""
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    return isinstance(data, dict) and "scenarios" in data


FILES = sorted(p for p in SUITE.glob("*.yaml") if not _is_manifest(p))

_spec = importlib.util.spec_from_file_location("make_suite_scenes", ROOT / "studies" / "make_suite_scenes.py")
gen = importlib.util.module_from_spec(_spec)
sys.modules["make_suite_scenes"] = gen  # dataclasses look their module up
_spec.loader.exec_module(gen)

SLOW_REFERENCES = {"maze-15x15", "clutter-300"}
RUN_SLOW = os.environ.get("PTM_SUITE_SLOW") == "1"

# Category: (file-name pattern, dimension, minimum number of scenes).
CATEGORIES = {
    "bug trap": (r"bugtrap-.+", 2, 3),
    "maze": (r"maze-\d+x\d+", 2, 2),
    "one-corridor maze": (r"maze-corridor-\d+x\d+", 2, 1),
    "narrow gap": (r"narrow-gap-\d+\.\d+", 2, 3),
    "narrow corridor": (r"narrow-corridor", 2, 1),
    "2D clutter": (r"clutter-\d+", 2, 2),
    "3D window": (r"window-3d.*", 3, 2),
    "3D clutter": (r"clutter-3d-\d+", 3, 1),
}


def _scenes():
    return {p.stem: load_scenario(p) for p in FILES}


def _ids(paths):
    return [p.stem for p in paths]


def _two_d():
    return [p for p in FILES if load_scenario(p).dim == 2]


def test_the_suite_is_the_generators_output():
    assert FILES, f"no scenes in {SUITE}"
    assert sorted(p.stem for p in FILES) == sorted(gen.SCENES)


@pytest.mark.parametrize("path", FILES, ids=_ids(FILES))
def test_every_scene_loads_and_is_not_trivial(path):
    dut = load_scenario(path)

    assert dut.name == path.stem
    assert re.fullmatch(r"[a-z0-9]+(?:[-.][a-z0-9]+)*", dut.name)
    assert len(dut.description) > 40
    assert 0 < len(dut.obstacles) < 400
    assert dut.dynamic_obstacles == [] and dut.sensors is None
    assert 0.2 <= dut.safe_distance <= 0.5
    assert dut.goal_tolerance == 0.5
    assert 20 <= min(dut.upper - dut.lower) and max(dut.upper - dut.lower) <= 100
    problem = build_problem(dut)
    assert problem.validity.is_valid(np.stack([dut.start, dut.goal])).all()
    assert not problem.motion.check_motion(dut.start, dut.goal), "the straight line solves it"
    assert np.linalg.norm(dut.goal - dut.start) > dut.goal_tolerance


def test_names_are_unique():
    names = [load_scenario(p).name for p in FILES]

    assert len(set(names)) == len(names)


def test_every_category_is_present():
    scenes = _scenes()

    for category, (pattern, dim, minimum) in CATEGORIES.items():
        found = [n for n in scenes if re.fullmatch(pattern, n)]
        assert len(found) >= minimum, f"{category}: {found}"
        assert all(scenes[n].dim == dim for n in found), category
    gaps = [n for n in scenes if re.fullmatch(CATEGORIES["narrow gap"][0], n)]
    free = sorted(float(n.rsplit("-", 1)[1]) - 2 * scenes[n].safe_distance for n in gaps)
    assert free[0] > 0 and free[-1] >= 4 * free[0], "free gaps should shrink several times"


@pytest.mark.parametrize("name", ["narrow-gap-1.5", "narrow-gap-1.0", "narrow-gap-0.6"])
def test_a_narrow_gap_is_one_wall_with_one_gap_of_the_named_width(name):
    dut = load_scenario(SUITE / f"{name}.yaml")
    width = float(name.rsplit("-", 1)[1])

    lower, upper = sorted(dut.obstacles, key=lambda b: b.lower[1])
    assert isinstance(lower, Box) and isinstance(upper, Box)
    assert lower.lower[1] == dut.lower[1] and upper.upper[1] == dut.upper[1]
    assert math.isclose(upper.lower[1] - lower.upper[1], width)
    # Free exactly in the middle of the gap, blocked a hair beyond its inflated edges.
    problem = build_problem(dut)
    x = 0.5 * (lower.lower[0] + lower.upper[0])
    y = 0.5 * (upper.lower[1] + lower.upper[1])
    half = 0.5 * width - dut.safe_distance
    assert problem.validity.is_valid([[x, y]])[0]
    assert not problem.validity.is_valid([[x, y + half + 1e-6], [x, y - half - 1e-6]]).any()


@pytest.mark.parametrize("path", FILES, ids=_ids(FILES))
def test_every_scene_has_a_grid_certificate_of_solvability(path):
    dut = load_scenario(path)

    assert gen.grid_certificate(dut, gen.CERTIFICATE_STEP[dut.name])


def _reference_params():
    out = []
    for p in _two_d():
        marks = []
        if p.stem in SLOW_REFERENCES and not RUN_SLOW:
            marks = [pytest.mark.skip(reason="visibility graph takes 15-35 s here; set PTM_SUITE_SLOW=1")]
        out.append(pytest.param(p, id=p.stem, marks=marks))
    return out


@pytest.mark.parametrize("path", _reference_params())
def test_the_visibility_graph_reference_is_a_valid_path(path):
    dut = load_scenario(path)
    problem = build_problem(dut)

    ref, length = gen.reference_path(dut)

    assert math.isfinite(length) and len(ref) >= 3  # the straight line is blocked
    np.testing.assert_array_equal(ref[0], dut.start)
    assert problem.reached(ref[-1])[0]
    assert math.isclose(path_length(ref), length, rel_tol=1e-9)
    points = dense_points(ref, 0.01)
    assert problem.validity.is_valid(points).all()
    assert problem.motion.check_motions(ref[:-1], ref[1:]).all()


def test_the_generator_is_deterministic(tmp_path, capsys):
    gen.main(["--out", str(tmp_path), "--no-verify"])

    written = sorted(p.name for p in tmp_path.glob("*.yaml"))
    assert written == [p.name for p in FILES]
    for p in FILES:
        assert (tmp_path / p.name).read_bytes() == p.read_bytes(), p.name


def test_the_seed_drives_the_random_scenes():
    a, b = (gen.maze_8x8(np.random.default_rng([s, 3])) for s in (1, 2))
    c, d = (gen.clutter_100(np.random.default_rng([s, 10])) for s in (1, 2))

    assert a["obstacles"] != b["obstacles"]
    assert c["obstacles"] != d["obstacles"]


def _degrees(n, passages):
    deg = {(i, j): 0 for i in range(n) for j in range(n)}
    for pair in passages:
        for cell in pair:
            deg[cell] += 1
    return deg


def _connected(n, passages):
    adj = {(i, j): [] for i in range(n) for j in range(n)}
    for a, b in (tuple(p) for p in passages):
        assert abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1, "a passage joins grid neighbours"
        adj[a].append(b)
        adj[b].append(a)
    seen, todo = {(0, 0)}, [(0, 0)]
    while todo:
        for c in adj[todo.pop()]:
            if c not in seen:
                seen.add(c)
                todo.append(c)
    return len(seen) == n * n


@pytest.mark.parametrize("n", [5, 8])
def test_the_backtracker_maze_is_perfect(n):
    dut = gen.backtracker_maze(n, np.random.default_rng(n))

    assert len(dut) == n * n - 1 and _connected(n, dut)  # a spanning tree: one path between any two cells


def test_the_one_corridor_maze_is_one_path_from_corner_to_corner():
    n = 7
    dut = gen.hamiltonian_maze(n, np.random.default_rng(1), moves=200)

    deg = _degrees(n, dut)
    assert len(dut) == n * n - 1 and _connected(n, dut)
    assert {c for c, d in deg.items() if d == 1} == {(0, 0), (n - 1, n - 1)}
    assert max(deg.values()) == 2  # no branch anywhere
    serpentine = {frozenset(((i if j % 2 == 0 else n - 1 - i, j), (i + 1 if j % 2 == 0 else n - 2 - i, j)))
                  for j in range(n) for i in range(n - 1)}
    assert not serpentine <= dut, "the walk left the serpentine"


def test_rrt_connect_solves_the_u_wall():
    dut = load_scenario(SUITE / "bugtrap-u-wall.yaml")
    problem = build_problem(dut)

    result = make_planner("rrt_connect", rng=np.random.default_rng(0)).solve(problem, IterationLimit(20000))

    assert result.success
    assert check_path(result.path, problem.validity, problem.motion, spacing=0.01).valid
