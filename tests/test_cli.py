"""End-to-end tests of the ``ptm-drake`` command (run as a subprocess)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import dense_path_valid, needs_torch
from ptm_drake.scenario import load_scenario

CONTRACT_KEYS = {
    "scenario", "planner", "seed", "success", "status", "path", "path_length", "planning_time_s",
    "expanded_nodes", "iterations", "collision_checks", "response_cycle_s",
}
STATUSES = {"exact_solution", "timeout", "invalid_start", "invalid_goal", "no_solution", "error"}


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "ptm_drake.cli", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=120)


def test_plan_writes_contract_json_and_plot(tmp_path):
    out, png = tmp_path / "out" / "plan.json", tmp_path / "out" / "plan.png"
    dut = run_cli("plan", "paper-2d", "--planner", "irpa", "--seed", "3", "--time-limit", "5",
                  "--json", str(out), "--plot", str(png))
    assert dut.returncode == 0, dut.stderr
    data = json.loads(out.read_text())
    assert CONTRACT_KEYS <= set(data)
    assert data["status"] in STATUSES
    assert data["success"] is (data["status"] == "exact_solution")
    assert data["planner"] == "irpa" and data["seed"] == 3 and data["scenario"] == "paper-2d"
    path = np.asarray(data["path"])
    assert np.allclose(path[0], [2, 2])
    assert dense_path_valid(path, load_scenario("paper-2d"))
    assert data["path_length"] == pytest.approx(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    assert data["response_cycle_s"] > 0 and data["expanded_nodes"] > 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in out.parent.iterdir()] and not [p for p in out.parent.iterdir() if p.name.startswith(".")]


def test_plan_from_user_file_and_timeout_still_exits_zero(tmp_path):
    scenario = tmp_path / "mine.yaml"
    scenario.write_text(
        "name: boxed\ndim: 2\nbounds: [[0, 10], [0, 10]]\nstart: [1, 1]\ngoal: [7, 7]\n"
        "obstacles:\n  - {type: box, min: [5, 5], max: [9, 5.5]}\n  - {type: box, min: [5, 8.5], max: [9, 9]}\n"
        "  - {type: box, min: [5, 5], max: [5.5, 9]}\n  - {type: box, min: [8.5, 5], max: [9, 9]}\n"
    )
    out = tmp_path / "r.json"
    dut = run_cli("plan", str(scenario), "--planner", "rrt", "--time-limit", "0.3", "--json", str(out))
    assert dut.returncode == 0, dut.stderr
    data = json.loads(out.read_text())
    assert data["status"] == "timeout" and data["success"] is False and data["path"] == []
    assert data["scenario"] == "boxed"


def test_max_iterations_bounds_the_run(tmp_path):
    out = tmp_path / "r.json"
    dut = run_cli("plan", "paper-2d", "--planner", "rrt", "--max-iterations", "5", "--json", str(out))
    assert dut.returncode == 0
    data = json.loads(out.read_text())
    assert data["iterations"] <= 5 and data["status"] == "timeout"


@pytest.mark.parametrize(
    "args, needle",
    [
        (["plan", "no-such-scenario", "--planner", "irpa"], "no-such-scenario"),
        (["plan", "missing.yaml", "--planner", "irpa"], "missing.yaml: no such file"),
        (["plan", "paper-2d", "--planner", "irpa", "--time-limit", "-1"], "--time-limit"),
        (["plan", "paper-2d", "--planner", "irpa", "--option", "nope=1"], "no option 'nope'"),
        (["plan", "paper-2d", "--planner", "irpa", "--option", "gating=maybe"], "gating"),
    ],
)
def test_bad_input_one_line_error_nothing_written(tmp_path, args, needle):
    out = tmp_path / "r.json"
    dut = run_cli(*args, "--json", str(out))
    assert dut.returncode == 1
    lines = dut.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], dut.stderr
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_bad_scenario_file_names_file_key_and_reason(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("dim: 2\nbounds: [[0, 10], [0, 10]]\nstart: [1, 1]\ngoal: [9, 9]\n"
                   "obstacles:\n  - {type: circle, center: [5, 5], radius: -1}\n")
    out = tmp_path / "r.json"
    dut = run_cli("plan", str(bad), "--planner", "rrt", "--json", str(out))
    assert dut.returncode == 1
    msg = dut.stderr.strip()
    assert str(bad) in msg and "obstacles[0].radius" in msg and ">= 0" in msg
    assert not out.exists()


def test_unknown_planner_is_rejected(tmp_path):
    dut = run_cli("plan", "paper-2d", "--planner", "astar", "--json", str(tmp_path / "r.json"))
    assert dut.returncode == 2  # argparse: not a choice
    assert "astar" in dut.stderr


def test_dataset_command_writes_a_loadable_dataset(tmp_path):
    from ptm_drake.learning.dataset import load_dataset

    out = tmp_path / "ds"
    dut = run_cli("dataset", "--out", str(out), "--episodes", "2", "--seed", "1")
    assert dut.returncode == 0, dut.stderr
    data = load_dataset(out)
    assert len(data) > 0 and len(data.manifest["episodes"]) == 2
    again = run_cli("dataset", "--out", str(out), "--episodes", "2")
    assert again.returncode == 1 and "not empty" in again.stderr
    bad = run_cli("dataset", "--out", str(tmp_path / "x"), "--episodes", "0")
    assert bad.returncode == 1 and "--episodes" in bad.stderr and not (tmp_path / "x").exists()


@needs_torch
def test_plan_with_the_pretrained_screen_and_a_missing_model(tmp_path):
    out = tmp_path / "r.json"
    dut = run_cli("plan", "paper-2d", "--planner", "irpa", "--option", "screening=pretrained", "--json", str(out))
    assert dut.returncode == 0, dut.stderr
    assert json.loads(out.read_text())["extra"]["screened"] > 0
    missing = run_cli("plan", "paper-2d", "--planner", "irpa", "--option", f"screening={tmp_path / 'nope'}",
                      "--json", str(tmp_path / "m.json"))
    assert missing.returncode == 1
    assert len(missing.stderr.strip().splitlines()) == 1 and "nope.json" in missing.stderr


def test_result_files_are_readable_by_others(tmp_path):
    import stat

    from ptm_drake.cli import main as cli_main

    out = tmp_path / "r.json"
    assert cli_main(["plan", "paper-2d", "--planner", "rrt_connect", "--seed", "0", "--time-limit", "5",
                     "--json", str(out)]) == 0
    assert stat.S_IMODE(out.stat().st_mode) == 0o644


def test_a_failed_plan_prints_no_path(tmp_path, capsys):
    from ptm_drake.cli import main

    walled = tmp_path / "walled.yaml"
    walled.write_text("name: w\ndim: 2\nbounds: [[0, 10], [0, 10]]\nstart: [1, 1]\ngoal: [7, 7]\nobstacles:\n"
                      "  - {type: box, min: [5, 5], max: [9, 5.5]}\n  - {type: box, min: [5, 8.5], max: [9, 9]}\n"
                      "  - {type: box, min: [5, 5], max: [5.5, 9]}\n  - {type: box, min: [8.5, 5], max: [9, 9]}\n")
    assert main(["plan", str(walled), "--planner", "rrt_connect", "--max-iterations", "200",
                 "--json", str(tmp_path / "w.json")]) == 0
    out = capsys.readouterr().out
    assert "timeout, no path" in out and "length" not in out


# --------------------------------------------------------------------------- self-describing results


def test_plan_json_records_options_termination_versions_host_and_date(tmp_path):
    import dataclasses
    import platform
    from datetime import datetime, timedelta, timezone

    from ptm_drake.cli import main
    from ptm_drake.planners import IRPAOptions

    out = tmp_path / "r.json"
    assert main(["plan", "paper-2d", "--planner", "irpa", "--seed", "2", "--time-limit", "7", "--max-iterations",
                 "300", "--option", "gating=false", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert CONTRACT_KEYS <= set(data)  # the contract's keys are all still there
    assert set(data["options"]) == {f.name for f in dataclasses.fields(IRPAOptions)}  # every field, defaults too
    assert data["options"]["gating"] is False and data["options"]["goal_bias"] == IRPAOptions().goal_bias
    assert data["termination"] == {"time_limit": 7.0, "max_iterations": 300}
    assert data["versions"]["python"] == platform.python_version()
    assert data["versions"]["ptm_drake"] and data["versions"]["numpy"] == np.__version__
    assert "ompl" not in data["versions"]  # no OMPL planner ran
    assert isinstance(data["host"], str) and data["host"]
    date = datetime.fromisoformat(data["date"])
    assert date.utcoffset() == timedelta(0) and abs(datetime.now(timezone.utc) - date) < timedelta(minutes=5)


# --------------------------------------------------------------------------- nothing lost


def _dataset_dir(root):
    root.mkdir()
    (root / "manifest.json").write_text('{"version": 1}\n')
    (root / "data.npz").write_bytes(b"PK\x05\x06" + bytes(18))
    return root


def _snapshot(root):
    return {p.relative_to(root): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("case", ["json_is_scenario", "plot_is_ros_image", "json_is_screening_model",
                                  "json_in_dataset", "json_over_model", "plot_over_bench_plot", "json_and_plot_same",
                                  "json_under_a_file"])
def test_an_output_that_would_overwrite_something_is_refused_before_any_work(tmp_path, case, capsys):
    from ptm_drake.cli import main

    scenario = tmp_path / "s.json"  # JSON is YAML: a scenario may well be a .json file
    scenario.write_text(json.dumps({"name": "s", "dim": 2, "bounds": [[0, 10], [0, 10]], "start": [1, 1],
                                    "goal": [9, 9]}))
    target, extra = str(scenario), []
    if case == "json_is_scenario":
        extra = ["--json", str(scenario)]
    elif case == "plot_is_ros_image":
        (tmp_path / "room.pgm").write_bytes(b"P5\n4 4\n255\n" + bytes([254] * 16))
        (tmp_path / "room.yaml").write_text("image: room.pgm\nresolution: 1\norigin: [0, 0, 0]\nnegate: 0\n"
                                            "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
        (tmp_path / "room.png").symlink_to(tmp_path / "room.pgm")  # the same file under a .png name
        (tmp_path / "room.yaml").write_text((tmp_path / "room.yaml").read_text().replace("room.pgm", "room.png"))
        target, extra = str(tmp_path / "room.yaml"), ["--start", "0.5", "0.5", "--goal", "3.5", "3.5",
                                                      "--json", str(tmp_path / "r.json"), "--plot",
                                                      str(tmp_path / "room.png")]
    elif case == "json_is_screening_model":
        (tmp_path / "m.json").write_text("{}")
        extra = ["--option", f"screening={tmp_path / 'm'}", "--json", str(tmp_path / "m.json")]
    elif case == "json_in_dataset":
        _dataset_dir(tmp_path / "data")
        extra = ["--json", str(tmp_path / "data" / "manifest.json")]
    elif case == "json_over_model":
        (tmp_path / "clstm.safetensors").write_bytes(b"x")
        (tmp_path / "clstm.json").write_text("{}")
        extra = ["--json", str(tmp_path / "clstm.json")]
    elif case == "plot_over_bench_plot":
        (tmp_path / "bench" / "plots").mkdir(parents=True)
        (tmp_path / "bench" / "runs.jsonl").write_text("")
        (tmp_path / "bench" / "plots" / "time.png").write_bytes(b"png")
        extra = ["--json", str(tmp_path / "p.json"), "--plot", str(tmp_path / "bench" / "plots" / "time.png")]
    elif case == "json_and_plot_same":
        (tmp_path / "same.png").symlink_to(tmp_path / "same.json")
        extra = ["--json", str(tmp_path / "same.json"), "--plot", str(tmp_path / "same.png")]
    elif case == "json_under_a_file":
        (tmp_path / "afile").write_text("x")
        extra = ["--json", str(tmp_path / "afile" / "r.json")]
    before = _snapshot(tmp_path)
    planner = "irpa" if case == "json_is_screening_model" else "rrt"
    assert main(["plan", target, "--planner", planner, "--max-iterations", "100", *extra]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ptm-drake: error: --"), err
    flag = "--plot" if "plot" in case and case != "json_and_plot_same" else "--json"
    assert err[0].startswith(f"ptm-drake: error: {flag} "), err
    assert _snapshot(tmp_path) == before  # every input byte-identical, nothing written


def test_train_and_dataset_never_write_into_a_dataset(tmp_path, capsys):
    from ptm_drake.cli import main

    data = _dataset_dir(tmp_path / "data")
    before = _snapshot(tmp_path)
    # The case: --out D/manifest would write D/manifest.json over the dataset's manifest.
    assert main(["train", "--data", str(data), "--out", str(data / "manifest")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "inside" in err[0] and str(data) in err[0], err
    assert main(["train", "--data", str(tmp_path / "data"), "--out", str(data / "sub" / "m")]) == 1
    assert main(["dataset", "--out", str(data / "more"), "--episodes", "1"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all("inside" in line for line in err), err
    assert _snapshot(tmp_path) == before and sorted(p.name for p in data.iterdir()) == ["data.npz", "manifest.json"]


def test_bench_out_must_not_be_its_experiment_or_a_dataset(tmp_path, capsys):
    from ptm_drake.cli import main

    exp = tmp_path / "exp.yaml"
    exp.write_text("name: x\nseed: 1\nruns: 1\ntermination: {time_limit: 1}\nscenarios: [paper-2d]\n"
                   "planners: [rrt]\n")
    data = _dataset_dir(tmp_path / "data")
    before = _snapshot(tmp_path)
    assert main(["bench", str(exp), "--out", str(exp)]) == 1
    assert main(["bench", str(exp), "--out", str(data / "bench")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("ptm-drake: error: --out ") for line in err), err
    assert _snapshot(tmp_path) == before


def test_a_failed_write_leaves_no_temporary_file(tmp_path, monkeypatch, capsys):
    import ptm_drake.cli as cli
    import ptm_drake.plotting as plotting

    out, png = tmp_path / "out" / "r.json", tmp_path / "out" / "r.png"
    args = ["plan", "paper-2d", "--planner", "rrt", "--max-iterations", "100", "--json", str(out), "--plot", str(png)]

    def half_a_figure(path, *a, **k):
        Path(path).write_bytes(b"\x89PNG half")
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(plotting, "save_plan_figure", half_a_figure)
    assert cli.main(args) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--plot" in err[0] and "No space left on device" in err[0], err
    assert list(out.parent.iterdir()) == []  # no .r.png.*.tmp.png, no JSON
    monkeypatch.undo()

    def full_disk(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(cli.json, "dump", full_disk)
    assert cli.main(args) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--json" in err[0], err
    assert list(out.parent.iterdir()) == []  # the rendered figure's temporary file is gone too


@pytest.mark.parametrize("value", ["inf", "-inf", "nan", "0", "-1", "1e999"])
def test_time_limits_must_be_finite_and_positive(value, tmp_path):
    for args in (["plan", "paper-2d", "--planner", "irpa", "--json", str(tmp_path / "r.json")],
                 ["dataset", "--out", str(tmp_path / "ds"), "--episodes", "1"]):
        dut = run_cli(*args, f"--time-limit={value}")
        lines = dut.stderr.strip().splitlines()
        assert dut.returncode == 1 and len(lines) == 1 and "--time-limit" in lines[0] and "finite" in lines[0], \
            dut.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_large_finite_time_limit_is_accepted_and_iterations_still_bound_the_run(tmp_path):
    out = tmp_path / "r.json"
    dut = run_cli("plan", "paper-2d", "--planner", "rrt", "--time-limit", "1e308", "--max-iterations", "30",
                  "--json", str(out))
    assert dut.returncode == 0, dut.stderr
    data = json.loads(out.read_text())
    assert data["iterations"] <= 30 and data["termination"] == {"time_limit": 1e308, "max_iterations": 30}


# --------------------------------------------------------------------------- bad files, one short line


def _alias_bomb(levels=9):
    names = "abcdefghijk"
    nodes = ['&a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    nodes += [f"&{names[i]} [" + ", ".join([f"*{names[i - 1]}"] * 9) + "]" for i in range(1, levels)]
    return "[" + ", ".join(nodes) + "]"  # 9**9 'lol's when expanded


@pytest.mark.parametrize("key", ["goal_tolerance", "dim", "sensors.count"])
def test_a_yaml_alias_bomb_gives_one_short_line_at_once(tmp_path, key):
    import time

    base = {"name": "b", "dim": 2, "bounds": [[0, 10], [0, 10]], "start": [1, 1], "goal": [9, 9]}
    text = "\n".join(f"{k}: {json.dumps(v)}" for k, v in base.items() if k != key) + "\n"
    text += f"sensors: {{count: {_alias_bomb()}, radius: 1}}\n" if key == "sensors.count" else f"{key}: {_alias_bomb()}\n"
    path = tmp_path / "bomb.yaml"
    path.write_text(text)
    t0 = time.perf_counter()
    dut = run_cli("plan", str(path), "--planner", "rrt", "--json", str(tmp_path / "r.json"))
    assert time.perf_counter() - t0 < 60
    lines = dut.stderr.strip().splitlines()
    assert dut.returncode == 1 and len(lines) == 1 and key in lines[0], dut.stderr
    assert len(lines[0]) < 300  # the value is quoted as an excerpt of at most 60 characters


@pytest.mark.parametrize("kind", ["deep", "recursive", "huge"])
def test_deep_recursive_or_huge_yaml_is_one_scenario_error_line(tmp_path, kind):
    from ptm_drake.config import MAX_YAML_BYTES, MAX_YAML_DEPTH
    from ptm_drake.scenario import ScenarioError

    path = tmp_path / "bad.yaml"
    if kind == "deep":
        path.write_text("dim: 2\nobstacles: " + "[" * (MAX_YAML_DEPTH + 5) + "]" * (MAX_YAML_DEPTH + 5) + "\n")
        needle = f"nested deeper than {MAX_YAML_DEPTH} levels"
    elif kind == "recursive":
        path.write_text("dim: 2\nobstacles: &a [*a]\n")
        needle = "recursive alias"
    else:
        with open(path, "wb") as f:
            f.write(b"dim: 2\n")
            f.truncate(MAX_YAML_BYTES + 1)  # sparse: 16 MB of zeros, never read
        needle = "bytes, more than"
    with pytest.raises(ScenarioError, match=needle):
        load_scenario(path)
    dut = run_cli("plan", str(path), "--planner", "rrt", "--json", str(tmp_path / "r.json"))
    lines = dut.stderr.strip().splitlines()
    assert dut.returncode == 1 and len(lines) == 1 and needle in lines[0] and str(path) in lines[0], dut.stderr
    # ... and a scenario nested to the limit is fine as YAML (it fails on its content, not its depth).
    if kind == "deep":
        path.write_text("dim: 2\nx: " + "[" * (MAX_YAML_DEPTH - 1) + "]" * (MAX_YAML_DEPTH - 1) + "\n")
        with pytest.raises(ScenarioError, match="x: unknown key"):
            load_scenario(path)


# --------------------------------------------------------------------------- errors


def test_a_bug_in_a_planner_is_one_line_and_exit_1(monkeypatch, tmp_path, capsys):
    from ptm_drake.cli import main
    from ptm_drake.planners import PLANNERS

    def broken(self, problem, termination, progress):
        return 1 / 0

    monkeypatch.setattr(PLANNERS["rrt"], "_search", broken)
    args = ["plan", "paper-2d", "--planner", "rrt", "--json", str(tmp_path / "r.json")]
    assert main(args) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["ptm-drake: error: ZeroDivisionError: division by zero (an internal error; --debug shows the "
                   "traceback)"]
    assert main(["--debug", *args]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0] == "Traceback (most recent call last):" and "1 / 0" in "\n".join(err)
    assert err[-1] == "ptm-drake: error: ZeroDivisionError: division by zero"
    assert list(tmp_path.iterdir()) == []


def test_a_plan_figure_has_axis_units_a_legend_and_the_sensors():
    from matplotlib.figure import Figure

    from ptm_drake.planners import make_planner
    from ptm_drake.plotting import draw_plan
    from ptm_drake.problem import TimeLimit
    from ptm_drake.scenario import build_problem, load_scenario

    scenario = load_scenario("paper-2d")
    problem = build_problem(scenario)
    result = make_planner("irpa", rng=np.random.default_rng(0)).solve(problem, TimeLimit(10.0))
    ax = Figure().subplots()
    draw_plan(ax, problem.validity.obstacles, scenario.lower, scenario.upper, scenario.start, scenario.goal,
              result, problem.sensors, unit="m")
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[0] == "obstacle" and f"sensor coverage ({len(problem.sensors)})" in labels
    assert {"tree", "path", "start", "goal"} <= set(labels)
    assert ax.get_xlim() == (scenario.lower[0], scenario.upper[0])  # the whole map, unclipped
