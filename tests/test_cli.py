"""End-to-end tests of the ``ptm-drake`` command (run as a subprocess)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import dense_path_valid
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
    assert dut.returncode == 2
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
    assert dut.returncode == 2
    msg = dut.stderr.strip()
    assert str(bad) in msg and "obstacles[0].radius" in msg and ">= 0" in msg
    assert not out.exists()


def test_unknown_planner_is_rejected(tmp_path):
    dut = run_cli("plan", "paper-2d", "--planner", "astar", "--json", str(tmp_path / "r.json"))
    assert dut.returncode == 2
    assert "astar" in dut.stderr


def test_dataset_command_writes_a_loadable_dataset(tmp_path):
    from ptm_drake.learning.dataset import load_dataset

    out = tmp_path / "ds"
    dut = run_cli("dataset", "--out", str(out), "--episodes", "2", "--seed", "1")
    assert dut.returncode == 0, dut.stderr
    data = load_dataset(out)
    assert len(data) > 0 and len(data.manifest["episodes"]) == 2
    again = run_cli("dataset", "--out", str(out), "--episodes", "2")
    assert again.returncode == 2 and "not empty" in again.stderr
    bad = run_cli("dataset", "--out", str(tmp_path / "x"), "--episodes", "0")
    assert bad.returncode == 2 and "--episodes" in bad.stderr and not (tmp_path / "x").exists()


def test_plan_with_the_pretrained_screen_and_a_missing_model(tmp_path):
    out = tmp_path / "r.json"
    dut = run_cli("plan", "paper-2d", "--planner", "irpa", "--option", "screening=pretrained", "--json", str(out))
    assert dut.returncode == 0, dut.stderr
    assert json.loads(out.read_text())["extra"]["screened"] > 0
    missing = run_cli("plan", "paper-2d", "--planner", "irpa", "--option", f"screening={tmp_path / 'nope'}",
                      "--json", str(tmp_path / "m.json"))
    assert missing.returncode == 2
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
