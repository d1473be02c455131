"""ptm-drake bench: experiment checks, the protocol in each record, resume after a kill, Dask, logs, report."""

from __future__ import annotations

import json
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ptm_drake.bench.experiment import ExperimentError, load_experiment, parse_experiment
from ptm_drake.bench.runner import execute_run, run_seed
from ptm_drake.bench.sweep import BenchError, plan_runs, read_records, run_experiment
from ptm_drake.cli import main as cli_main

ROOT = Path(__file__).resolve().parents[1]
MAPS = ROOT / "tests" / "data" / "maps"
TIMING = {"planning_time_s", "search_time_s", "response_cycle_s", "simplifier_time_s", "date", "host", "extra",
          "best_lengths"}


def _write(tmp_path: Path, text: str, name: str = "exp.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


SMALL = f"""
name: small
seed: 7
runs: 2
termination: {{max_iterations: 3000, time_limit: 30.0}}
scenarios:
  - paper-2d
  - paper-3d
  - {{movingai: {MAPS / 'arena.map'}, scen: {MAPS / 'arena.map.scen'}, buckets: [6], per_bucket: 1}}
planners:
  - rrt_connect
  - {{name: irpa, label: irpa-plain, options: {{use_sensors: false}}}}
  - goal_bias_rrt
"""


# --------------------------------------------------------------------------- experiment files


@pytest.mark.parametrize("text, key, reason", [
    ("name: x\nseed: 1\nruns: 1\ntermination: {time_limit: 1}\nscenarios: [paper-2d]\nplanners: [irpa]\nbogus: 1\n",
     "bogus", "unknown key"),
    ("name: x\nseed: 1\nruns: 0\ntermination: {time_limit: 1}\nscenarios: [paper-2d]\nplanners: [irpa]\n",
     "runs", "must be in"),
    ("name: x\nseed: 1\nruns: 1\ntermination: {time_limit: .inf}\nscenarios: [paper-2d]\nplanners: [irpa]\n",
     "termination.time_limit", "finite"),
    ("name: x\nseed: 1\nruns: 1\ntermination: {}\nscenarios: [paper-2d]\nplanners: [irpa]\n",
     "termination", "required"),
    ("name: x\nseed: 1\nruns: 1\ntermination: {time_limit: 1}\nscenarios: [nope]\nplanners: [irpa]\n",
     "scenarios[0]", "no bundled scenario"),
    ("name: x\nseed: 1\nruns: 1\ntermination: {time_limit: 1}\nscenarios: [missing.yaml]\nplanners: [irpa]\n",
     "scenarios[0]", "no such scenario file"),
    ("name: x\nseed: 1\nruns: 1\ntermination: {time_limit: 1}\nscenarios: [paper-2d]\nplanners: [astar]\n",
     "planners[0]", "unknown planner"),
    ("name: x\nseed: 1\nruns: 1\ntermination: {time_limit: 1}\nscenarios: [paper-2d]\n"
     "planners: [{name: irpa, options: {step: -1}}]\n", "planners[0]", "step must be"),
    ("name: x\nseed: 1\nruns: 1\ntermination: {time_limit: 1}\nscenarios: [paper-2d]\n"
     "planners: [{name: irpa, options: {stepp: 1}}]\n", "planners[0]", "no option 'stepp'"),
    ("name: x\nseed: 1\nruns: 1\ntermination: {time_limit: 1}\nscenarios: [paper-2d]\nplanners: [irpa, irpa]\n",
     "planners", "used twice"),
    ("name: x\nseed: 1\nruns: 1\nmode: anytime\ntermination: {time_limit: 1}\nscenarios: [paper-2d]\n"
     "planners: [irpa]\n", "times", "anytime mode needs"),
    ("name: x\nseed: 1\nruns: 1\nmode: anytime\ntimes: [0.5, 2.0]\ntermination: {time_limit: 1}\n"
     "scenarios: [paper-2d]\nplanners: [irpa]\n", "times", "exceeds the time limit"),
    ("name: x\nseed: 1\nruns: 1\ntermination: {time_limit: 1}\n"
     "scenarios: [{movingai: nope.map, scen: nope.scen}]\nplanners: [irpa]\n", "scenarios[0]", "nope.map"),
    ("name: x\nseed: 1\nruns: 1\ntermination: {time_limit: 1}\n"
     "scenarios: [{scenario: paper-2d, robott: {}}]\nplanners: [irpa]\n", "scenarios[0].robott", "unknown key"),
    ("name: [1\n", "line 2", "not valid YAML"),
])
def test_bad_experiment_files_get_one_line_naming_file_key_and_reason(tmp_path, text, key, reason):
    path = _write(tmp_path, text)
    with pytest.raises(ExperimentError) as info:
        load_experiment(path)
    message = str(info.value)
    assert message.startswith(str(path)) and key in message and reason in message, message
    assert "\n" not in message
    # The command line says it in one line and writes nothing.
    out = tmp_path / "out"
    assert cli_main(["bench", str(path), "--out", str(out)]) == 1
    assert not (out / "runs.jsonl").exists()


def test_an_unwritable_or_used_directory_is_refused_before_any_run(tmp_path):
    exp = load_experiment(_write(tmp_path, SMALL))
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(BenchError, match="not a directory"):
        run_experiment(exp, blocker, jobs=1, progress=False)
    used = tmp_path / "used"
    used.mkdir()
    (used / "runs.jsonl").write_text('{"scenario": "a", "planner": "b", "run": 0}\n')
    with pytest.raises(BenchError, match="--resume"):
        run_experiment(exp, used, jobs=1, progress=False)
    if os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        with pytest.raises(BenchError, match="not writable"):
            run_experiment(exp, locked, jobs=1, progress=False)


# --------------------------------------------------------------------------- the protocol in the records


def test_run_seeds_depend_on_the_run_not_on_the_order():
    a = run_seed(1, "paper-2d", "irpa", 3)
    assert a == run_seed(1, "paper-2d", "irpa", 3)
    assert len({a, run_seed(1, "paper-2d", "irpa", 4), run_seed(1, "paper-3d", "irpa", 3),
                run_seed(1, "paper-2d", "rrt", 3), run_seed(2, "paper-2d", "irpa", 3)}) == 5


def test_runs_are_interleaved_across_planners_and_scenes(tmp_path):
    exp = load_experiment(_write(tmp_path, SMALL))
    specs = plan_runs(exp)
    assert len(specs) == exp.total_runs == 2 * 3 * 3
    assert [s.label for s in specs[:3]] == ["rrt_connect", "irpa-plain", "goal_bias_rrt"]
    assert [s.run for s in specs] == [0] * 9 + [1] * 9


def test_a_record_holds_the_contract_and_the_protocol_keys(tmp_path):
    exp = load_experiment(_write(tmp_path, SMALL))
    spec = next(s for s in plan_runs(exp) if s.label == "irpa-plain" and s.scene.name == "paper-2d")
    rec = execute_run(spec)
    for key in ("scenario", "planner", "seed", "success", "status", "path", "path_length", "planning_time_s",
                "expanded_nodes", "iterations", "collision_checks", "response_cycle_s", "experiment", "run",
                "options", "termination", "mode", "path_length_raw", "path_length_simplified", "simplified_valid",
                "clearance_queries", "search_time_s", "reference_length", "versions", "host"):
        assert key in rec, key
    assert rec["success"] and rec["simplified_valid"]
    assert rec["path_length_simplified"] <= rec["path_length"] + 1e-9
    assert rec["options"]["use_sensors"] is False and "step_max" in rec["options"]  # every field, defaults too
    assert rec["reference_length"] == pytest.approx(54.23, abs=0.01)  # paper-2d's visibility-graph length
    assert rec["clearance_queries"] > 0  # IRPA's safety circles ask for distances
    assert set(rec["versions"]) == {"ptm_drake", "numpy", "drake", "ompl"}
    json.dumps(rec, allow_nan=False)


def test_first_solution_mode_stops_anytime_planners_at_their_first_solution(tmp_path):
    text = SMALL.replace("  - rrt_connect\n  - {name: irpa, label: irpa-plain, options: {use_sensors: false}}\n"
                         "  - goal_bias_rrt\n", "  - rrt_star\n").replace("runs: 2", "runs: 1")
    exp = load_experiment(_write(tmp_path, text))
    rec = execute_run(plan_runs(exp)[0])
    assert rec["success"] and rec["options"]["refine_iterations"] == 1000
    # It stopped at its first exact solution, long before 1000 refinement iterations.
    assert rec["iterations"] < 1000


def test_anytime_mode_records_the_best_length_at_the_given_times(tmp_path):
    text = (f"name: any\nseed: 1\nruns: 1\nmode: anytime\ntimes: [0.05, 0.3, 0.6]\n"
            f"termination: {{time_limit: 0.6}}\nscenarios: [paper-2d]\nplanners: [rrt_star, rrt_connect]\n")
    exp = load_experiment(_write(tmp_path, text))
    star, connect = (execute_run(s) for s in plan_runs(exp))
    assert star["options"]["refine_iterations"] is None  # refines until the time limit
    assert star["planning_time_s"] >= 0.59
    times = [t for t, _ in star["best_lengths"]]
    assert times == [0.05, 0.3, 0.6]
    lengths = [v for _, v in star["best_lengths"] if v is not None]
    assert lengths and all(b <= a + 1e-9 for a, b in zip(lengths, lengths[1:]))
    assert star["best_lengths"][-1][1] == pytest.approx(star["path_length"])
    # A planner that stops at its first solution keeps that length afterwards.
    assert connect["best_lengths"][-1][1] == pytest.approx(connect["path_length"])


# --------------------------------------------------------------------------- sweeps


def _comparable(rec: dict) -> dict:
    return {k: v for k, v in rec.items() if k not in TIMING}


def test_a_sweep_writes_every_run_once_and_the_same_records_with_one_or_two_jobs(tmp_path):
    exp = load_experiment(_write(tmp_path, SMALL))
    one = run_experiment(exp, tmp_path / "one", jobs=1, progress=False)
    two = run_experiment(exp, tmp_path / "two", jobs=2, progress=False)
    assert len(one) == len(two) == exp.total_runs
    by_key = {(r["scenario"], r["planner"], r["run"]): _comparable(r) for r in one}
    for r in two:  # iteration-limited runs are deterministic: identical paths and counts
        assert _comparable(r) == by_key[(r["scenario"], r["planner"], r["run"])]
    lines = (tmp_path / "two" / "runs.jsonl").read_text().splitlines()
    assert len(lines) == exp.total_runs
    assert sorted(p.name for p in (tmp_path / "two").glob("*.log")) == ["arena-b6-0.log", "paper-2d.log",
                                                                       "paper-3d.log"]


def test_resume_after_a_sigkill_ends_with_exactly_one_record_per_run(tmp_path):
    text = SMALL.replace("runs: 2", "runs: 12")
    path = _write(tmp_path, text)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "ptm_drake.cli", "bench", str(path), "--out", str(out), "--jobs", "2", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    runs = out / "runs.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (not runs.exists() or runs.read_text().count("\n") < 15):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the harness and its workers, mid-sweep
    proc.wait()
    before = read_records(runs)
    total = load_experiment(path).total_runs
    assert 15 <= len(before) < total
    # A write cut short: half a record at the end of the file.
    with open(runs, "a") as f:
        f.write('{"scenario": "paper-2d", "planner": "rrt_co')
    assert subprocess.run(cmd + ["--resume"], capture_output=True).returncode == 0
    after = read_records(runs)
    keys = [(r["scenario"], r["planner"], r["run"]) for r in after]
    assert len(keys) == len(set(keys)) == total
    assert after[: len(before)] == before


def test_the_ompl_logs_build_a_planner_arena_database(tmp_path):
    script = Path(sys.executable).parent / "ompl_benchmark_statistics"
    if not script.exists():
        pytest.skip("ompl_benchmark_statistics is not installed (the ompl extra)")
    exp = load_experiment(_write(tmp_path, SMALL.replace("runs: 2", "runs: 1")))
    out = tmp_path / "out"
    run_experiment(exp, out, jobs=1, progress=False)
    logs = sorted(str(p) for p in out.glob("*.log"))
    subprocess.run([str(script), *logs, "-d", str(out / "bench.db")], check=True, capture_output=True)
    with sqlite3.connect(out / "bench.db") as db:
        names = {row[0] for row in db.execute("SELECT name FROM experiments")}
        assert names == {"paper-2d", "paper-3d", "arena-b6-0"}
        assert db.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == exp.total_runs
        planners = {row[0] for row in db.execute("SELECT name FROM plannerConfigs")}
        assert {"geometric_rrt_connect", "geometric_irpa-plain", "geometric_goal_bias_rrt"} <= planners


def test_report_writes_the_summary_and_plots(tmp_path):
    exp = load_experiment(_write(tmp_path, SMALL.replace("runs: 2", "runs: 1")))
    out = tmp_path / "out"
    run_experiment(exp, out, jobs=1, progress=False)
    assert cli_main(["bench", "report", str(out)]) == 0
    summary = (out / "summary.md").read_text()
    assert "## paper-2d (reference length 54.226)" in summary and "| irpa-plain | 1/1 |" in summary
    for name in ("time.png", "length.png", "success.png"):
        assert (out / "plots" / name).stat().st_size > 5000
    assert cli_main(["bench", "report", str(tmp_path / "nothing")]) == 1


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_dask_cluster_gives_the_same_records_as_local_workers(tmp_path):
    pytest.importorskip("distributed")
    bindir = Path(sys.executable).parent
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = [subprocess.Popen([str(bindir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)]
    try:
        time.sleep(2.0)
        procs.append(subprocess.Popen([str(bindir / "dask"), "worker", address, "--nworkers", "2", "--nthreads", "1",
                                       "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                      env=env))
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
        exp = load_experiment(_write(tmp_path, SMALL.replace("runs: 2", "runs: 1")))
        local = run_experiment(exp, tmp_path / "local", jobs=2, progress=False)
        remote = run_experiment(exp, tmp_path / "dask", scheduler=address, progress=False)
        assert len(remote) == len(local) == exp.total_runs
        by_key = {(r["scenario"], r["planner"], r["run"]): _comparable(r) for r in local}
        for r in remote:
            assert _comparable(r) == by_key[(r["scenario"], r["planner"], r["run"])]
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_robot_scenes_plan_ddr_arm_with_drake(tmp_path):
    pytest.importorskip("pydrake")
    import ptm_drake.systems.bench  # noqa: F401  (registers the robot scene kind)

    text = ("name: robot\nseed: 2\nruns: 1\ntermination: {max_iterations: 3000, time_limit: 60}\n"
            "scenarios: [{scenario: paper-2d, robot: {joints: base}}]\nplanners: [rrt_connect]\n")
    exp = parse_experiment(__import__("yaml").safe_load(text), source="robot.yaml", base=tmp_path)
    assert exp.scenes[0].name == "paper-2d/ddr_arm-base" and exp.scenes[0].dim == 3
    rec = execute_run(plan_runs(exp)[0])
    assert rec["success"] and rec["simplified_valid"] and len(rec["path"][0]) == 3


def test_the_bundled_suite_loads_with_its_references():
    from ptm_drake.cli import suite_experiment

    dut = load_experiment(suite_experiment())
    names = [s.name for s in dut.scenes]
    assert {"paper-2d", "paper-3d", "maze-15x15", "window-3d", "arena-b2-0", "room-32-32-4-b4-0"} <= set(names)
    by_name = {s.name: s for s in dut.scenes}
    assert by_name["paper-2d"].reference_length == pytest.approx(54.226, abs=1e-3)
    assert by_name["clutter-300"].reference_length is not None  # the bitangent graph handles 300 obstacles
    assert by_name["window-3d"].reference_length is None  # no 3D reference
    assert all(s.reference_length for s in dut.scenes if s.kind == "movingai")
    assert "extended_rrt" not in {p.name for p in dut.planners}  # single-query runs: it is Goal-bias RRT


def test_map_scenes_give_every_planner_the_compiled_box_checker_with_fresh_counters(tmp_path):
    from ptm_drake.bench.scenes import problem_for
    from ptm_drake.space import ObstacleMotionValidator, ObstacleValidityChecker

    exp = load_experiment(_write(tmp_path, SMALL))
    spec = next(s for s in exp.scenes if s.kind == "movingai")
    first, second = problem_for(spec), problem_for(spec)
    assert type(first.validity) is ObstacleValidityChecker and type(first.motion) is ObstacleMotionValidator
    assert first.validity.obstacles is second.validity.obstacles  # one box set per map, built once
    first.validity.is_valid(first.start)
    assert first.checks == 1 and second.checks == 0
