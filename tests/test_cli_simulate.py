"""``ptm-drake simulate``: the closed loop from the command line, its JSON, its Meshcat page."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from conftest import ROOM, needs_torch
from ptm_drake.cli import main



@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("simulate")
    scenario = out / "room.yaml"
    scenario.write_text(yaml.safe_dump(ROOM))
    config = out / "sim.yaml"
    config.write_text("map_resolution: 0.1\nplanner:\n  time_limit: 1.0\n")
    page, result = out / "run.html", out / "run.json"
    code = main(["simulate", str(scenario), "--config", str(config), "--duration", "6", "--seed", "1",
                 "--record", str(page), "--json", str(result)])
    return code, page, result, out


@needs_torch  # the default SimulationConfig runs the LSTM predictor
def test_simulate_writes_the_figures_and_a_page(run):
    code, page, result, _ = run
    assert code == 0
    data = json.loads(result.read_text())
    assert data["scenario"] == "room" and data["seed"] == 1
    assert 0 < data["sim_time"] <= 6.0 + 1e-9 and data["replans"] >= 1
    assert data["min_signed_distance"] > 0 and data["real_time_factor"] > 0
    assert data["recording"] == str(page)
    assert 2e6 < page.stat().st_size < 25e6


@needs_torch
def test_the_saved_page_draws_the_scene(run, tmp_path):
    from ptm_drake.systems.meshcat_page import (CHROMIUM_MISSING, colour_fraction, drawn_fraction, find_chromium,
                                                screenshot_page)
    from ptm_drake.systems.scene import DYNAMIC_COLOR

    _, page, _, _ = run
    if find_chromium() is None:
        pytest.skip(CHROMIUM_MISSING)  # never installed by a test; .ci/run installs it when it can
    blank = tmp_path / "blank.html"
    blank.write_text("<html><body style='background:#ffffff'></body></html>")
    shot = screenshot_page(page, tmp_path / "scene.png", budget_ms=3000)  # the scene is drawn from the start
    control = drawn_fraction(screenshot_page(blank, tmp_path / "blank.png", budget_ms=3000))
    # The camera looks at the map from above a corner: obstacles, robot and grid fill
    # a few per cent of the view (measured 0.038), the moving obstacle is red (0.003).
    assert drawn_fraction(shot) > 0.02 and drawn_fraction(shot) > control + 0.02
    assert colour_fraction(shot, DYNAMIC_COLOR[:3]) > 0.001
    # What the scene graph does not show, drawn on the page: the plan (orange), the sensors'
    # coverage (translucent blue) and the goal (green).
    from ptm_drake.systems.meshcat_page import GOAL_RGBA, PLAN_RGBA, SENSOR_RGBA

    found = {name: colour_fraction(shot, rgba[:3]) for name, rgba in
             (("plan", PLAN_RGBA), ("sensors", SENSOR_RGBA), ("goal", GOAL_RGBA))}
    # Measured with them 0.00075 / 0.033 / 0.00051; the same page without them (draw_run
    # a no-op) 0.00031 / 0.00018 / 0: the thresholds sit between.
    assert found["plan"] > 0.0005 and found["sensors"] > 0.005 and found["goal"] > 0.0002, found


@pytest.mark.parametrize("args, message", [
    (["simulate", "no-such-scenario"], "no such file"),
    (["simulate", "paper-2d", "--duration", "-1"], "--duration"),
    (["simulate", "paper-2d", "--record", "out.png"], ".html"),
])
def test_bad_input_is_one_line_and_exit_1(args, message, capsys):
    assert main(args) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_python_m_ptm_drake_cli_reports_simulate_errors_in_one_line():
    """simulate's errors come from ptm_drake.systems.commands; run as python -m ptm_drake.cli too,
    they are the expected one-line error, not an internal one."""
    dut = subprocess.run([sys.executable, "-m", "ptm_drake.cli", "simulate", "paper-2d", "--record", "out.png"],
                         capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1], timeout=300)
    assert dut.returncode == 1
    assert dut.stderr.strip().splitlines() == ["ptm-drake: error: --record out.png: the page must be an .html file"]


def test_bad_config_names_file_and_key(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("planner:\n  perod: 1\n")
    assert main(["simulate", "paper-2d", "--config", str(bad)]) == 1
    err = capsys.readouterr().err
    assert str(bad) in err and "planner.perod" in err and "unknown key" in err


def _room(tmp_path, name="room.yaml"):
    scenario = tmp_path / name
    scenario.write_text(yaml.safe_dump(ROOM) if name.endswith(".yaml") else json.dumps(ROOM))
    config = tmp_path / "sim.yaml"
    config.write_text("map_resolution: 0.1\npredictor: false\nplanner:\n  time_limit: 1.0\n")
    return scenario, config


def _files(root):
    return {p.name: p.read_bytes() for p in sorted(root.iterdir()) if p.is_file()}


@pytest.mark.parametrize("outputs", [
    ("--json", "{scenario}"),                   # the scenario itself
    ("--json", "{config}"),                     # the --config file (a .yaml: refused by name first)
    ("--json", "out.txt"),                      # not a .json file
    ("--record", "{scenario}"),                 # not an .html file
    ("--json", "r.json", "--record", "a/r.html"),  # the page's directory is a file
])
def test_every_output_is_checked_before_the_run(tmp_path, capsys, outputs):
    scenario, config = _room(tmp_path, "room.json")  # JSON is YAML: a scenario may be a .json file
    (tmp_path / "a").write_text("a file where a directory should be")
    args = [o if o.startswith("--") else o.format(scenario=scenario, config=config) if "{" in o
            else str(tmp_path / o) for o in outputs]
    before = _files(tmp_path)
    assert main(["simulate", str(scenario), "--config", str(config), "--duration", "1", *args]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ptm-drake: error: --"), err
    assert _files(tmp_path) == before  # inputs byte-identical, nothing written, and nothing was run


def test_a_page_over_the_budget_is_refused_before_the_run(tmp_path, capsys):
    scenario, config = _room(tmp_path)
    page = tmp_path / "long.html"
    assert main(["simulate", str(scenario), "--config", str(config), "--duration", "2000", "--record", str(page),
                 "--json", str(tmp_path / "long.json")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"ptm-drake: error: --record {page}: ") and "MB budget" in err[-1], err
    assert "publish_period" in err[-1] or "shorten --duration" in err[-1]
    assert [line for line in err if "error" in line] == [err[-1]]
    assert not page.exists() and not (tmp_path / "long.json").exists()


def test_a_page_that_grows_over_the_budget_still_leaves_the_figures(tmp_path, capsys, monkeypatch):
    import ptm_drake.systems.meshcat_page as mp

    def over_budget(meshcat, path, **kwargs):
        raise ValueError(f"Meshcat page for {path} would be 30,000,000 bytes, over max_bytes=25,000,000; record less")

    monkeypatch.setattr(mp, "save_recording_page", over_budget)
    scenario, config = _room(tmp_path)
    page, result = tmp_path / "run.html", tmp_path / "run.json"
    assert main(["simulate", str(scenario), "--config", str(config), "--duration", "1", "--record", str(page),
                 "--json", str(result), "-q"]) == 1
    captured = capsys.readouterr()
    err = [line for line in captured.err.strip().splitlines() if not line.startswith("Meshcat: ")]
    assert len(err) == 1 and err[0].startswith(f"ptm-drake: error: --record {page}: no page written: "), err
    assert "over max_bytes" in err[0] and f"--json {result} were written" in err[0]
    assert "sim_time:" in captured.out  # the run's figures are printed ...
    data = json.loads(result.read_text())  # ... and written
    assert data["recording"] is None and "over max_bytes" in data["recording_error"]
    assert not page.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
