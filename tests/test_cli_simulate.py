"""``ptm-drake simulate``: the closed loop from the command line, its JSON, its Meshcat page."""

import json

import pytest
import yaml

from systems.cli import main

ROOM = {  # as in test_closed_loop.py
    "name": "room", "dim": 2, "bounds": [[0, 10], [0, 6]], "start": [1, 1], "goal": [9, 5],
    "goal_tolerance": 0.3, "safe_distance": 0.1,
    "obstacles": [{"type": "circle", "center": [4, 3], "radius": 0.8},
                  {"type": "box", "min": [6.5, 0], "max": [7, 3]}],
    "dynamic_obstacles": [{"type": "circle", "center": [2, 5], "radius": 0.3, "velocity": [0.0, -0.25]}],
    "sensors": [{"position": [2, 2], "radius": 2.5}, {"position": [7, 4], "radius": 2.5}],
}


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


def test_simulate_writes_the_figures_and_a_page(run):
    code, page, result, _ = run
    assert code == 0
    data = json.loads(result.read_text())
    assert data["scenario"] == "room" and data["seed"] == 1
    assert 0 < data["sim_time"] <= 6.0 + 1e-9 and data["replans"] >= 1
    assert data["min_signed_distance"] > 0 and data["real_time_factor"] > 0
    assert data["recording"] == str(page)
    assert 2e6 < page.stat().st_size < 25e6


def test_the_saved_page_draws_the_scene(run, tmp_path):
    from systems.meshcat_page import colour_fraction, drawn_fraction, ensure_chromium, screenshot_page
    from systems.scene import DYNAMIC_COLOR

    _, page, _, _ = run
    if ensure_chromium(install=True) is None:
        pytest.skip("no chromium and it cannot be installed here (needs root and apt-get)")
    blank = tmp_path / "blank.html"
    blank.write_text("<html><body style='background:#ffffff'></body></html>")
    shot = screenshot_page(page, tmp_path / "scene.png")
    control = drawn_fraction(screenshot_page(blank, tmp_path / "blank.png"))
    # The camera looks at the map from above a corner: obstacles, robot and grid fill
    # a few per cent of the view (measured 0.038), the moving obstacle is red (0.003).
    assert drawn_fraction(shot) > 0.02 and drawn_fraction(shot) > control + 0.02
    assert colour_fraction(shot, DYNAMIC_COLOR[:3]) > 0.001


@pytest.mark.parametrize("args, message", [
    (["simulate", "no-such-scenario"], "no such file"),
    (["simulate", "paper-2d", "--duration", "-1"], "--duration"),
    (["simulate", "paper-2d", "--record", "out.png"], ".html"),
])
def test_bad_input_is_one_line_and_exit_2(args, message, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_bad_config_names_file_and_key(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("planner:\n  perod: 1\n")
    assert main(["simulate", "paper-2d", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "planner.perod" in err and "unknown key" in err
