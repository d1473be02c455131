"""The closed-loop benchmark's scenes, records and summary (studies/closed_loop_benchmark.py)."""

import dataclasses
import json

import numpy as np
import pytest

from ptm_drake.scenario import parse_scenario
from studies import closed_loop_benchmark as clb


@pytest.mark.parametrize("velocity, arrival", [(0.3, 12.0), (-1.0, 7.5), (0.6, 31.0), (-0.6, 0.0)])
def test_a_crossing_obstacle_is_on_the_route_at_its_arrival_time(velocity, arrival):
    lo, hi = clb.CROSSER_RADIUS, clb.ROOM[1] - clb.CROSSER_RADIUS
    y0, vy = clb.crossing_start(5.0, velocity, arrival, lo, hi)
    assert lo <= y0 <= hi and abs(vy) == abs(velocity)
    scenario = parse_scenario({
        "name": "crossing", "dim": 2, "bounds": [[0, 16], [0, clb.ROOM[1]]], "start": [1, 1], "goal": [15, 1],
        "dynamic_obstacles": [{"type": "circle", "center": [8, y0], "radius": clb.CROSSER_RADIUS,
                               "velocity": [0, vy]}]}, "crossing")
    (sphere,) = scenario.environment().obstacles_at(arrival).spheres
    assert sphere.center[1] == pytest.approx(5.0, abs=1e-9)


def test_scenes_are_valid_varied_and_drawn_from_the_seed():
    specs = [clb.scene_spec(i) for i in range(18)]
    assert {s.crossing_speed for s in specs} == set(clb.CROSSING_SPEEDS)
    assert {s.clutter for s in specs} == set(clb.CLUTTER_COUNTS)
    assert {s.beam for s in specs} == {True, False}
    for spec in specs[:6]:
        data = clb.scene_data(spec, seed=7)
        assert data == clb.scene_data(spec, seed=7)
        assert data != clb.scene_data(spec, seed=8)
        scenario = clb.make_scene(spec, seed=7)  # validates: start and goal clear, shapes in bounds
        assert len(scenario.environment().dynamic) == spec.crossers
        statics = scenario.environment().static
        assert len(statics.boxes) == spec.clutter + 2 * spec.beam
        for p in (scenario.start, scenario.goal):
            assert statics.distances(np.asarray(p)[None]).min() >= clb.KEEP_CLEAR - 1e-9


def _record(variant, scene, **kw):
    spec = clb.scene_spec(scene)
    r = {"scene": scene, "variant": variant, **{k: getattr(spec, k) for k in ("index", "crossing_speed", "clutter",
                                                                           "crossers", "beam")},
         "seed": scene, "reached": True, "collision": False, "min_signed_distance": 0.5, "time_to_goal": 20.0,
         "replans": 2, "plan_failures": 0, "real_time_factor": 3.0, "wall_time": 7.0, "sim_time": 21.0}
    r.update(kw)
    return r


def test_the_summary_counts_collisions_as_failures(tmp_path):
    records = [_record("full", 0), _record("full", 1, min_signed_distance=-0.02, collision=True),
               _record("no-barrier", 0, reached=False, time_to_goal=None), _record("no-barrier", 1)]
    rows = {r["variant"]: r for r in clb.summary_rows(records, ["full", "no-barrier"])}
    assert rows["full"]["reached"] == 1 and rows["full"]["collisions"] == 1
    assert rows["full"]["least_sd"] == -0.02 and rows["full"]["fast_crossing_collisions"] == 1
    assert rows["no-barrier"]["reached"] == 1 and rows["no-barrier"]["time_to_goal"] == 20.0
    text = clb.summary_markdown(list(rows.values()), "python -m studies.closed_loop_benchmark")
    assert "| full | 2 | 1/2 (50 %) | 1 |" in text
    clb.plot_summary(records, ["full", "no-barrier"], tmp_path / "s.png")
    assert (tmp_path / "s.png").stat().st_size > 10_000


def test_an_existing_run_file_is_not_overwritten(tmp_path):
    (tmp_path / "runs.jsonl").write_text(json.dumps(_record("full", 0)) + "\n")
    with pytest.raises(SystemExit):
        clb.main(["--scenes", "1", "--variants", "full", "--out", str(tmp_path)])
    assert len((tmp_path / "runs.jsonl").read_text().splitlines()) == 1


def test_resume_runs_only_what_is_missing_and_summarises_everything(tmp_path, monkeypatch):
    calls = []

    def fake_run(index, variant, seed, duration):
        calls.append((index, variant))
        return _record(variant, index)

    monkeypatch.setattr(clb, "run_one", fake_run)
    (tmp_path / "runs.jsonl").write_text(json.dumps(_record("full", 0)) + "\n")
    assert clb.main(["--scenes", "2", "--variants", "full", "no-barrier", "--out", str(tmp_path), "--resume"]) == 0
    assert sorted(calls) == [(0, "no-barrier"), (1, "full"), (1, "no-barrier")]
    assert len(clb.read_records(tmp_path / "runs.jsonl")) == 4
    assert "| no-barrier | 2 |" in (tmp_path / "summary.md").read_text()


def test_start_runs_the_later_scenes_only(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(clb, "run_one", lambda index, variant, seed, duration: calls.append(index)
                        or _record(variant, index))
    assert clb.main(["--start", "2", "--scenes", "4", "--variants", "full", "--out", str(tmp_path)]) == 0
    assert calls == [2, 3]
    with pytest.raises(SystemExit):
        clb.main(["--start", "4", "--scenes", "4", "--out", str(tmp_path / "b")])


def test_the_summary_keeps_only_scenes_every_variant_ran():
    records = [_record("full", 0), _record("reactive", 0), _record("full", 1)]
    kept = clb.complete_scenes(records, ["full", "reactive"])
    assert [(r["scene"], r["variant"]) for r in kept] == [(0, "full"), (0, "reactive")]
    assert "1 scenes that every variant ran." in clb.summary_markdown(clb.summary_rows(kept, ["full"]), "x", 1)


@pytest.mark.parametrize("gap, beam_z, passage", [(1.4, None, True), (1.2, None, False), (1.2, 1.5, True)])
def test_static_passage_needs_the_robots_disc_plus_d_safe(gap, beam_z, passage):
    """A wall across the room with one gap: the folded robot (radius 0.45 m, d_safe 0.2 m) passes a
    gap wider than 1.3 m only; a wall above its height band does not block it."""
    spec = clb.SceneSpec(index=0, crossing_speed=0.3, clutter=0, crossers=0, beam=False)
    z0, z1 = (0.0, 1.5) if beam_z is None else (beam_z, beam_z + 0.2)
    wall = [{"type": "box", "min": [7.0, 0.0, z0], "max": [7.5, 5.0 - gap / 2, z1]},
            {"type": "box", "min": [7.0, 5.0 + gap / 2, z0], "max": [7.5, 10.0, z1]}]
    data = dict(clb.scene_data(spec, 0), obstacles=wall)
    assert clb.has_static_passage(spec, data) is passage


def test_a_scene_drawn_without_a_passage_is_drawn_again():
    """Scenes 17 and 33 (seed 0) have no passage in their first draw: the benchmark's scene is the
    next draw with one; a scene with one keeps its first draw."""
    for index in (17, 33):
        spec = clb.scene_spec(index)
        first = clb._draw_scene(spec, 0, 0)
        assert not clb.has_static_passage(spec, first)
        data = clb.scene_data(spec, 0)
        assert data["obstacles"] != first["obstacles"] and clb.has_static_passage(spec, data)
        assert "(draw " in data["description"]
    spec = clb.scene_spec(16)
    assert clb.scene_data(spec, 0) == clb._draw_scene(spec, 0, 0)


def test_each_variant_changes_what_it_names_and_the_default_run_is_the_issues_six():
    cfg = clb.base_config(clb.scene_spec(1), 1.0)
    full = clb.VARIANTS["full"](cfg)
    assert full.predict_obstacles and full.known_obstacles_exact
    assert not clb.VARIANTS["reactive"](cfg).predict_obstacles
    assert clb.VARIANTS["no-monitor"](cfg) == dataclasses.replace(full, monitor_acts=False)
    assert clb.VARIANTS["no-barrier"](cfg) == dataclasses.replace(full, barrier_gain=0.0)
    assert clb.VARIANTS["no-predictor"](cfg) == dataclasses.replace(full, predictor=False)
    assert clb.VARIANTS["known-cells"](cfg) == dataclasses.replace(full, known_obstacles_exact=False)
    assert clb.VARIANTS["rrt-connect"](cfg).planner.planner == "rrt_connect"
    assert clb.DEFAULT_VARIANTS == ("full", "reactive", "no-monitor", "no-barrier", "no-predictor", "rrt-connect")
