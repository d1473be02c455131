"""Saved Meshcat pages: atomic, budgeted, self-contained, and drawn by headless Chromium."""

import stat

import numpy as np
import pytest
from pydrake.geometry import Box, Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, SceneGraph, Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.systems.rendering import MultibodyPositionToGeometryPose
from pydrake.trajectories import PiecewisePolynomial

import ptm_drake.systems.meshcat_page as mp
from ptm_drake.systems.collision import PACKAGE_XML, ROBOT_URL, SCENE_ROOT, SCENE_URL
from ptm_drake.systems.meshcat_page import (
    BYTES_PER_POSE,
    colour_fraction,
    CHROMIUM_MISSING,
    drawn_fraction,
    estimate_page_bytes,
    external_references,
    find_chromium,
    load_rgb,
    publish_period_for_budget,
    recorded_frame_count,
    save_recording_page,
    screenshot_page,
)
from ptm_drake.systems.playback import base_path_positions

RED, GREEN, ORANGE = (0.9, 0.1, 0.1), (0.1, 0.8, 0.2), (0.95, 0.55, 0.15)  # ORANGE: the robot's arm links
CAMERA = (np.array([2.5, -3.0, 2.0]), np.array([0.8, 0.0, 0.3]))


def _plant(builder, scene_graph, *, paper_scene=False):
    plant = MultibodyPlant(time_step=0.0)
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(PACKAGE_XML))
    parser.AddModelsFromUrl(ROBOT_URL)
    if paper_scene:
        (scene,) = parser.AddModelsFromUrl(SCENE_URL)
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(SCENE_ROOT, scene), RigidTransform())
    # Two coloured obstacles on the world body (not recorded per frame).
    plant.RegisterVisualGeometry(plant.world_body(), RigidTransform([1.8, 0.9, 0.4]), Sphere(0.4), "red", [*RED, 1])
    plant.RegisterVisualGeometry(plant.world_body(), RigidTransform([1.6, -1.0, 0.3]), Box(0.6, 0.6, 0.6), "green",
                                 [*GREEN, 1])
    plant.Finalize()
    return plant


def record(duration=2.0, publish_period=1 / 30):
    """The robot driving 1 m forward and turning, between a red sphere and a green box; returns (meshcat, frames)."""
    builder = DiagramBuilder()
    scene_graph = builder.AddSystem(SceneGraph())
    plant = _plant(builder, scene_graph)
    q = base_path_positions(plant, np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.3]]))
    source = builder.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold([0.0, duration], q)))
    to_pose = builder.AddSystem(MultibodyPositionToGeometryPose(plant, input_multibody_state=False))
    builder.Connect(source.get_output_port(), to_pose.get_input_port())
    builder.Connect(to_pose.get_output_port(), scene_graph.get_source_pose_port(plant.get_source_id()))
    meshcat = Meshcat()
    params = MeshcatVisualizerParams()
    params.publish_period = publish_period
    visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)
    meshcat.SetCameraPose(*CAMERA)
    simulator = Simulator(builder.Build())
    visualizer.StartRecording()
    simulator.AdvanceTo(duration)
    visualizer.PublishRecording()
    return meshcat, recorded_frame_count(scene_graph)


@pytest.fixture(scope="session")
def chromium():
    # Never installed here (.ci/run installs it when it can); without it the screenshot tests skip.
    exe = find_chromium()
    if exe is None:
        pytest.skip(CHROMIUM_MISSING)
    return exe


@pytest.fixture(scope="module")
def pages(tmp_path_factory):
    out = tmp_path_factory.mktemp("pages")
    meshcat, _ = record()
    empty = Meshcat()
    empty.SetCameraPose(*CAMERA)
    (out / "blank.html").write_text("<!DOCTYPE html><html><body></body></html>")
    sizes = {"scene": save_recording_page(meshcat, out / "scene.html"),
             "empty": save_recording_page(empty, out / "empty.html")}
    return out, sizes


@pytest.fixture(scope="module")
def shots(pages, chromium):
    out, _ = pages
    # 3 s of the page's virtual time: the 2 s recording played through, at about half the real
    # time of the default 8 s (SwiftShader renders every frame; a loaded CI machine took 90 s+).
    return {name: screenshot_page(out / f"{name}.html", out / f"{name}.png", budget_ms=3000, chromium=chromium)
            for name in ("scene", "empty")}


# --------------------------------------------------------------------------- the page file


def test_saved_page_is_self_contained_and_within_budget(pages):
    out, sizes = pages
    html = (out / "scene.html").read_text(encoding="utf-8")
    assert sizes["scene"] == (out / "scene.html").stat().st_size < 25_000_000
    assert sizes["scene"] > sizes["empty"] + 50_000  # the robot, the obstacles and 61 recorded poses
    assert external_references(html) == []
    assert "<script src" not in html.lower()
    assert 'fetch("data:application/octet-binary;base64,' in html  # the scene replayed from inline data
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]
    assert stat.S_IMODE((out / "scene.html").stat().st_mode) == 0o644
    # ... and the check does find what a networked page would load.
    networked = ('<script src="https://cdn.example.org/three.js"></script><link href="//fonts.example.org/a.css">'
                 '<script>fetch("https://example.org/scene.bin")</script><img src="data:image/png;base64,AAAA">')
    assert external_references(networked) == [
        "https://cdn.example.org/three.js", "//fonts.example.org/a.css", "https://example.org/scene.bin"]


def test_over_budget_save_raises_and_leaves_no_file(tmp_path):
    meshcat, _ = record(duration=0.5)
    target = tmp_path / "sub" / "page.html"
    with pytest.raises(ValueError, match=r"page\.html.*[0-9,]+ bytes, over max_bytes=1,000,000"):
        save_recording_page(meshcat, target, max_bytes=1_000_000)
    assert not target.parent.exists()
    # An older page at the path is left as it was.
    old = tmp_path / "old.html"
    old.write_text("old page")
    with pytest.raises(ValueError):
        save_recording_page(meshcat, old, max_bytes=1_000_000)
    assert old.read_text() == "old page" and [p.name for p in tmp_path.iterdir()] == ["old.html"]
    # Within budget it replaces the old page in one step.
    size = save_recording_page(meshcat, old)
    assert old.stat().st_size == size and old.read_text(encoding="utf-8") == meshcat.StaticHtml()
    with pytest.raises(ValueError, match="max_bytes"):
        save_recording_page(meshcat, old, max_bytes=0)


# --------------------------------------------------------------------------- sizing


def test_recorded_frames_and_bytes_per_pose():
    builder = DiagramBuilder()
    sg = builder.AddSystem(SceneGraph())
    plant = _plant(builder, sg)
    with_visuals = [b for b in (plant.get_body(BodyIndex(i)) for i in range(1, plant.num_bodies())) if plant.GetVisualGeometriesForBody(b)]
    # The robot's bodies with visuals (11 links); the obstacles on the world body are free.
    assert recorded_frame_count(sg) == len(with_visuals) >= 11
    builder = DiagramBuilder()
    sg = builder.AddSystem(SceneGraph())
    _plant(builder, sg, paper_scene=True)
    assert recorded_frame_count(sg) == len(with_visuals) + 13  # paper-2d's obstacles are welded links: recorded every frame

    short, frames = record(duration=1.0)
    long, _ = record(duration=3.0)
    a, b = len(short.StaticHtml().encode()), len(long.StaticHtml().encode())
    per_pose = (b - a) / (frames * 60)  # 60 more recorded frames at 30 Hz
    assert per_pose == pytest.approx(BYTES_PER_POSE, rel=0.08)
    # One shape per robot body + 2 obstacles on the empty viewer.
    assert estimate_page_bytes(duration=3.0, publish_period=1 / 30, moving_frames=frames, shapes=frames + 2) == \
        pytest.approx(b, rel=0.03)


def test_publish_period_for_budget():
    # Robot (11) + 20 moving obstacles for 30 s: 64 Hz fits 25 MB (about 10 MB).
    assert publish_period_for_budget(duration=30.0, moving_frames=31) == pytest.approx(1 / 64)
    period = publish_period_for_budget(duration=30.0, moving_frames=150, max_bytes=25_000_000)
    rate = round(1 / period)
    assert 10 <= rate < 64 and period == pytest.approx(1 / rate)
    fits = estimate_page_bytes(duration=30.0, publish_period=period, moving_frames=150)
    over = estimate_page_bytes(duration=30.0, publish_period=1 / (rate + 1), moving_frames=150)
    assert fits <= 0.8 * 25_000_000 < over
    with pytest.raises(ValueError, match="shorter run"):
        publish_period_for_budget(duration=600.0, moving_frames=200)
    with pytest.raises(ValueError, match="duration"):
        publish_period_for_budget(duration=0.0, moving_frames=11)


# --------------------------------------------------------------------------- images


def test_drawn_and_colour_fractions_on_synthetic_images():
    img = np.zeros((100, 200, 3), np.uint8)
    img[:] = np.linspace(200, 90, 100).astype(np.uint8)[:, None, None]  # vertical grey gradient
    assert drawn_fraction(img) == 0.0
    img[40:60, 50:100] = (200, 20, 20)  # a red patch, lit ...
    img[60:70, 50:100] = (90, 5, 5)  # ... and shaded
    assert drawn_fraction(img) == pytest.approx(1500 / 20000)
    assert colour_fraction(img, RED) == pytest.approx(1500 / 20000)
    assert colour_fraction(img, GREEN) == 0.0
    assert drawn_fraction(np.full((10, 10, 3), 255, np.uint8), background=(1.0, 1.0, 1.0)) == 0.0
    assert drawn_fraction(np.full((10, 10, 3), 255, np.uint8), background=(0, 0, 0)) == 1.0
    with pytest.raises(ValueError, match="saturation"):
        colour_fraction(img, (0.5, 0.5, 0.5))


# --------------------------------------------------------------------------- chromium


def test_scene_page_draws_robot_and_obstacles(shots):
    # The control: the same viewer and camera with nothing in the scene (grid, axes, gradient, menu bar).
    scene, empty = drawn_fraction(shots["scene"]), drawn_fraction(shots["empty"])
    assert load_rgb(shots["scene"]).shape == (600, 800, 3)
    assert scene > 0.04 and scene > 2.5 * empty
    for rgb, least in ((RED, 0.005), (GREEN, 0.01), (ORANGE, 0.0005)):
        assert colour_fraction(shots["scene"], rgb) > least
        assert colour_fraction(shots["empty"], rgb) < 0.0003


def test_recording_plays(pages, shots, chromium):
    out, _ = pages
    early = screenshot_page(out / "scene.html", out / "early.png", budget_ms=300, chromium=chromium)
    assert colour_fraction(early, ORANGE) > 0.0005  # the robot is there from the start ...
    moved = np.abs(load_rgb(early).astype(int) - load_rgb(shots["scene"]).astype(int)).max(axis=2) > 40
    assert moved.mean() > 0.002  # ... and has moved by the end of the 2 s recording
    rows, cols = np.nonzero(moved)
    assert 200 < rows.mean() < 450 and 250 < cols.mean() < 550  # where the robot drives, mid-picture


def test_screenshot_failure_is_reported(pages, tmp_path):
    out, _ = pages
    with pytest.raises(RuntimeError, match="chromium failed"):
        screenshot_page(out / "blank.html", tmp_path / "x.png", chromium="/bin/false")
    with pytest.raises(ValueError, match="html_path"):
        screenshot_page(tmp_path / "missing.html", tmp_path / "x.png", chromium="/bin/false")


def test_no_chromium_is_reported_and_nothing_is_installed(tmp_path, monkeypatch):
    """Without a browser on PATH nothing runs apt-get: the library says what is missing and how to get it."""
    log = tmp_path / "apt.log"
    for tool in ("apt-get", "apt", "sudo"):
        fake = tmp_path / tool
        fake.write_text(f"#!/bin/sh\necho {tool} \"$*\" >> {log}\n")
        fake.chmod(0o755)
    monkeypatch.setenv("PATH", str(tmp_path))
    assert find_chromium() is None
    page = tmp_path / "p.html"
    page.write_text("<html></html>")
    with pytest.raises(RuntimeError, match="no chromium on PATH.*apt-get install chromium"):
        screenshot_page(page, tmp_path / "p.png")
    assert not log.exists() and not (tmp_path / "p.png").exists()
    assert not hasattr(mp, "ensure_chromium")


def test_the_library_never_installs_packages():
    """No apt-get, dnf, brew or pip call in systems/ or ptm_drake/ (the CI script installs what it can)."""
    import pathlib
    import re

    root = pathlib.Path(mp.__file__).resolve().parents[1]
    call = re.compile(r"""["'](apt-get|apt|dnf|yum|brew|pip|pip3)["']""")  # a program name as an argument
    offenders = [f"{p.relative_to(root)}:{n}" for d in ("systems", "ptm_drake") for p in (root / d).rglob("*.py")
                 for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1) if call.search(line)]
    assert offenders == []


def test_draw_run_adds_goal_sensors_and_each_plan_shown_from_its_time():
    from pydrake.geometry import Meshcat, MeshcatAnimation

    from ptm_drake.sensors import SensorField
    from ptm_drake.systems.irpa_planner import PlanEvent
    from ptm_drake.systems.meshcat_page import draw_run

    meshcat = Meshcat()
    events = [PlanEvent(0.0, "start", "exact_solution", 0.01, "refined", 5.0, 5.0, ((0.0, 0.0), (5.0, 0.0))),
              PlanEvent(1.0, "blocked", "timeout", 0.01, "none", float("nan"), float("nan")),
              PlanEvent(2.0, "blocked", "exact_solution", 0.01, "refined", 6.0, 6.0,
                        ((1.0, 0.0), (3.0, 2.0), (5.0, 2.0)))]
    sensors = SensorField([[1.0, 1.0], [4.0, 1.0]], [2.0, 2.5])
    animation = MeshcatAnimation(frames_per_second=10)
    assert draw_run(meshcat, events=events, goal=(5.0, 2.0), goal_radius=0.3, sensors=sensors,
                    animation=animation) == 2  # the failed replan has no route
    for path in ("/run/goal", "/run/sensors/0", "/run/sensors/1", "/run/plans/0/current", "/run/plans/0/old",
                 "/run/plans/1/current"):
        assert meshcat.HasPath(path), path
    assert not meshcat.HasPath("/run/plans/2/current")
    # A second draw without a recording (the live view after a run) keeps the same paths.
    assert draw_run(Meshcat(), events=events, goal=(5.0, 2.0), goal_radius=0.3) == 2


def test_draw_run_draws_the_predicted_obstacle_motion_with_its_plan():
    from pydrake.geometry import Meshcat, MeshcatAnimation

    from ptm_drake.systems.irpa_planner import PlanEvent
    from ptm_drake.systems.meshcat_page import draw_run

    meshcat = Meshcat()
    track = ((2.0, 3.0), (2.0, 2.5), (2.0, 2.0))
    events = [PlanEvent(0.0, "no_trajectory", "exact_solution", 0.01, "refined", 5.0, 5.0,
                        ((0.0, 0.0), (5.0, 0.0)), prediction="clear", predicted_tracks=(track,)),
              PlanEvent(1.0, "predicted_conflict", "exact_solution", 0.01, "refined", 6.0, 6.0,
                        ((1.0, 0.0), (5.0, 2.0)), prediction="swept@3", predicted_tracks=(track, track[:1]))]
    assert draw_run(meshcat, events=events, goal=(5.0, 2.0), goal_radius=0.3,
                    animation=MeshcatAnimation(frames_per_second=10)) == 2
    assert meshcat.HasPath("/run/plans/0/predicted/0") and meshcat.HasPath("/run/plans/1/predicted/0")
    assert not meshcat.HasPath("/run/plans/1/predicted/1")  # a one-point track draws nothing
    assert draw_run(Meshcat(), events=events, goal=(5.0, 2.0), goal_radius=0.3) == 2


def _fake_chromium(tmp_path, body):
    """A shell script standing in for Chromium: ``$PNG`` is the --screenshot path; it logs each run."""
    exe = tmp_path / "fake-chromium"
    exe.write_text("#!/bin/sh\necho run >> " + str(tmp_path / "runs.log") + "\n"
                   "for a in \"$@\"; do case \"$a\" in --screenshot=*) PNG=\"${a#--screenshot=}\";; esac; done\n"
                   + body)
    exe.chmod(0o755)
    return str(exe)


def test_a_chromium_that_wrote_the_image_but_hangs_on_exit_is_stopped_and_the_image_kept(pages, tmp_path, monkeypatch):
    out, _ = pages
    monkeypatch.setattr(mp, "EXIT_GRACE_S", 0.2)
    exe = _fake_chromium(tmp_path, "cp " + str(out / "blank.html") + " \"$PNG\"\n"
                         "echo \"42 bytes written to file $PNG\" >&2\nexec sleep 600\n")
    shot = screenshot_page(out / "blank.html", tmp_path / "x.png", chromium=exe, timeout_s=60)
    assert shot.read_bytes() == (out / "blank.html").read_bytes()
    assert (tmp_path / "runs.log").read_text().count("run") == 1


def test_a_chromium_that_hangs_without_an_image_gets_one_fresh_run_then_is_reported(pages, tmp_path):
    out, _ = pages
    exe = _fake_chromium(tmp_path, "exec sleep 600\n")
    with pytest.raises(RuntimeError, match="chromium timed out after 0.5 s"):
        screenshot_page(out / "blank.html", tmp_path / "x.png", chromium=exe, timeout_s=0.5)
    assert (tmp_path / "runs.log").read_text().count("run") == 2
    assert not (tmp_path / "x.png").exists()


def test_an_image_without_chromium_saying_it_is_complete_is_not_taken(pages, tmp_path):
    """A partial file from a run that then hangs is no screenshot: the run counts as hung."""
    out, _ = pages
    exe = _fake_chromium(tmp_path, "echo partial > \"$PNG\"\nexec sleep 600\n")
    with pytest.raises(RuntimeError, match="timed out"):
        screenshot_page(out / "blank.html", tmp_path / "x.png", chromium=exe, timeout_s=0.5)
    assert not (tmp_path / "x.png").exists()
