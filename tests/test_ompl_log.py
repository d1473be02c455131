"""OMPL benchmark logs, read back by OMPL's own ompl_benchmark_statistics into Planner Arena's database."""

import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from ptm_drake.bench.ompl_log import log_file_name, planner_log_name, write_ompl_log, write_ompl_logs

STATISTICS = Path(sys.executable).parent / "ompl_benchmark_statistics"
needs_statistics = pytest.mark.skipif(
    not STATISTICS.exists(), reason="ompl_benchmark_statistics not installed (the ompl extra)")

EXPERIMENT = "heldout-2d"
SCENARIOS = ("bugtrap", "paper-2d")
LABELS = ("irpa", "ompl:RRTConnect", "irpa-no-sensors")
RUNS = 4
FAILURES = ("timeout", "no_solution", "error")
VERSIONS = {"ptm_drake": "0.1.0", "numpy": "1.26.4", "drake": "1.51.1", "ompl": "2.0.1"}


def _failed(scenario: str, label: str, run: int) -> bool:
    return (run + SCENARIOS.index(scenario) + LABELS.index(label)) % 3 == 2


def _record(scenario: str, label: str, run: int, *, mode: str = "first_solution") -> dict:
    s, p = SCENARIOS.index(scenario), LABELS.index(label)
    failed = _failed(scenario, label, run)
    length = 10.0 + run + 0.5 * p + 0.25 * s
    record = {
        "experiment": EXPERIMENT, "scenario": scenario, "planner": label, "run": run, "seed": 1000 * s + 10 * p + run,
        "status": FAILURES[(run + p) % 3] if failed else "exact_solution", "success": not failed,
        "planning_time_s": 0.01 * (run + 1) + 0.1 * p + s, "search_time_s": 0.005 * (run + 1),
        # the harness writes 0.0, NaN or None for a missing length: all three must become NULL
        "path_length": (0.0, float("nan"), None)[run % 3] if failed else length,
        "path_length_raw": None if failed else 1.25 * length,
        "path_length_simplified": None if failed else 0.75 * length,
        "simplified_valid": None if failed else run != 1,
        "expanded_nodes": 100 + run, "iterations": 200 + run, "collision_checks": 300 + run,
        "clearance_queries": 40 + run, "reference_length": 8.0 + s,
        "options": {"use_sensors": p != 2, "step_size": 0.5},
        "termination": {"time_limit": 5.0, "max_iterations": 100000}, "mode": mode,
        "versions": VERSIONS, "host": "bench-host", "date": "2026-05-09T07:35:25+00:00",
    }
    if mode == "anytime":
        record["best_lengths"] = [[0.1, None], [0.5, None if failed else length + 1.0],
                                  [1.0, None if failed else length]]
    return record


def _records(**kwargs) -> list[dict]:
    return [_record(s, p, r, **kwargs) for s in SCENARIOS for p in LABELS for r in range(RUNS)]


def _database(directory: Path, logs: list[Path]) -> sqlite3.Connection:
    db = directory / "bench.db"
    subprocess.run([sys.executable, str(STATISTICS), *map(str, logs), "-d", str(db)],
                   check=True, capture_output=True, text=True, timeout=60, cwd=directory)
    return sqlite3.connect(db)


@needs_statistics
def test_logs_load_into_planner_arena_database(tmp_path):
    records = _records()
    dut = write_ompl_logs(tmp_path, records, experiment=EXPERIMENT, time_limit=5.0, seed=7)
    assert dut == [tmp_path / "bugtrap.log", tmp_path / "paper-2d.log"]
    conn = _database(tmp_path, dut)

    experiments = conn.execute(
        "SELECT name, timelimit, memorylimit, runcount, version, hostname, date, seed, "
        "ptm_drake_experiment, mode, max_iterations FROM experiments ORDER BY name").fetchall()
    assert experiments == [
        (s, 5.0, 4096.0, RUNS, "ptm-drake 0.1.0", "bench-host", "2026-05-09 07:35:25", "7",
         EXPERIMENT, "first_solution", 100000) for s in SCENARIOS]

    configs = dict(conn.execute("SELECT name, settings FROM plannerConfigs").fetchall())
    assert set(configs) == {"geometric_irpa", "geometric_ompl:RRTConnect", "geometric_irpa-no-sensors"}
    assert configs["geometric_irpa-no-sensors"] == "step_size = 0.5\n;use_sensors = false\n;"

    columns = {row[1] for row in conn.execute("PRAGMA table_info(runs)")}
    assert {"time", "solved", "status", "solution_length", "approximate_solution", "correct_solution",
            "simplified_solution_length", "simplified_correct_solution", "graph_states",
            "collision_checks", "clearance_queries", "iterations", "search_time", "raw_solution_length",
            "reference_length", "seed", "run_index"} <= columns

    rows = conn.execute(
        "SELECT e.name, p.name, r.run_index, r.time, r.solved, r.solution_length, r.raw_solution_length, "
        "r.simplified_solution_length, r.simplified_correct_solution, r.status, r.seed, r.collision_checks, "
        "r.clearance_queries, r.iterations, r.graph_states, r.search_time, r.reference_length "
        "FROM runs r JOIN experiments e ON r.experimentid = e.id JOIN plannerConfigs p ON r.plannerid = p.id"
    ).fetchall()
    assert len(rows) == len(SCENARIOS) * len(LABELS) * RUNS == 24
    by_key = {(row[0], row[1], row[2]): row[3:] for row in rows}
    status_index = {"exact_solution": 6, "timeout": 4, "no_solution": 8, "error": 7}
    for r in records:
        got = by_key[(r["scenario"], planner_log_name(r["planner"]), r["run"])]
        time, solved, length, raw, simplified, simplified_ok, status, seed, checks, clearance, iters, nodes, \
            search, reference = got
        assert time == pytest.approx(r["planning_time_s"], rel=1e-12)
        assert solved == int(r["success"])
        assert status == status_index[r["status"]]
        assert (seed, checks, clearance, iters, nodes) == (
            r["seed"], r["collision_checks"], r["clearance_queries"], r["iterations"], r["expanded_nodes"])
        assert search == pytest.approx(r["search_time_s"], rel=1e-12)
        assert reference == r["reference_length"]
        if r["success"]:
            assert (length, raw, simplified, simplified_ok) == pytest.approx(
                (r["path_length"], r["path_length_raw"], r["path_length_simplified"], int(r["simplified_valid"])))
        else:
            assert (length, raw, simplified, simplified_ok) == (None, None, None, None)
    failed = sum(not r["success"] for r in records)
    assert failed > 0
    assert conn.execute("SELECT COUNT(*) FROM runs WHERE solution_length IS NULL").fetchone()[0] == failed

    enums = dict(conn.execute("SELECT value, description FROM enums WHERE name = 'status'").fetchall())
    assert (enums[4], enums[6], enums[7], enums[8]) == ("Timeout", "Exact solution", "Crash", "Abort")
    assert conn.execute("SELECT COUNT(*) FROM bestPlannerConfigs").fetchone()[0] == len(LABELS)
    assert conn.execute("SELECT COUNT(*) FROM progress").fetchone()[0] == 0


@needs_statistics
def test_anytime_best_lengths_fill_the_progress_table(tmp_path):
    records = _records(mode="anytime")
    dut = tmp_path / "bugtrap.log"
    write_ompl_log(dut, records, experiment=EXPERIMENT, scenario="bugtrap", time_limit=5.0)
    conn = _database(tmp_path, [dut])

    rows = conn.execute(
        "SELECT p.name, r.run_index, g.time, g.best_cost FROM progress g JOIN runs r ON g.runid = r.id "
        "JOIN plannerConfigs p ON r.plannerid = p.id").fetchall()
    expected = [(planner_log_name(r["planner"]), r["run"], t, best)
                for r in records if r["scenario"] == "bugtrap" for t, best in r["best_lengths"]]
    key = lambda row: row[:3]  # noqa: E731
    assert sorted(rows, key=key) == sorted(expected, key=key)
    assert len(rows) == len(LABELS) * RUNS * 3
    assert conn.execute("SELECT mode FROM experiments").fetchone() == ("anytime",)


def test_log_text_is_stable(tmp_path):
    records = [_record("bugtrap", "ompl:RRTConnect", run) for run in range(2)]
    dut = tmp_path / "bugtrap.log"
    write_ompl_log(dut, records, experiment=EXPERIMENT, scenario="bugtrap", time_limit=5.0, seed=3)
    assert dut.read_text().splitlines() == [
        "ptm-drake version 0.1.0",
        "Experiment bugtrap",
        "3 experiment properties",
        "max_iterations INTEGER = 100000",
        "mode TEXT = first_solution",
        "ptm_drake_experiment TEXT = heldout-2d",
        "Running on bench-host",
        "Starting at 2026-05-09 07:35:25",
        "<<<|",
        "ptm-drake benchmark: experiment heldout-2d, scenario bugtrap",
        "mode: first_solution",
        'termination: {"max_iterations": 100000, "time_limit": 5.0}',
        'versions: {"drake": "1.51.1", "numpy": "1.26.4", "ompl": "2.0.1", "ptm_drake": "0.1.0"}',
        "planners (label -> name in this log):",
        "  ompl:RRTConnect -> geometric_ompl:RRTConnect",
        "|>>>",
        "<<<|",
        "|>>>",
        "3 is the random seed",
        "5.0 seconds per run",
        "4096.0 MB per run",
        "2 runs per planner",
        "0.23 seconds spent to collect the data",
        "1 enum type",
        "status|Unknown status|Invalid start|Invalid goal|Unrecognized goal type|Timeout|Approximate solution"
        "|Exact solution|Crash|Abort|Infeasible",
        "1 planners",
        "geometric_ompl:RRTConnect",
        "2 common properties",
        "step_size = 0.5",
        "use_sensors = true",
        "17 properties for each run",
        "approximate solution BOOLEAN",
        "clearance queries INTEGER",
        "collision checks INTEGER",
        "correct solution BOOLEAN",
        "graph states INTEGER",
        "iterations INTEGER",
        "raw solution length REAL",
        "reference length REAL",
        "run index INTEGER",
        "search time REAL",
        "seed INTEGER",
        "simplified correct solution BOOLEAN",
        "simplified solution length REAL",
        "solution length REAL",
        "solved BOOLEAN",
        "status ENUM",
        "time REAL",
        "2 runs",
        "0; 40; 300; 1; 100; 200; 13.125; 8.0; 0; 0.005; 10; 1; 7.875; 10.5; 1; 6; 0.11; ",
        "; 41; 301; ; 101; 201; ; 8.0; 1; 0.01; 11; ; ; ; 0; 7; 0.12000000000000001; ",
        ".",
    ]


def test_names_are_sanitised_and_collisions_refused(tmp_path):
    assert planner_log_name("ompl:RRTConnect") == "geometric_ompl:RRTConnect"
    assert planner_log_name("irpa no\tsensors") == "geometric_irpa_no_sensors"
    assert log_file_name("maps/arena b10 #1") == "maps_arena_b10_1.log"
    assert log_file_name("../x") == "_x.log"
    assert log_file_name("-x") == "x.log"

    records = [{**_record("bugtrap", "irpa", 0), "scenario": "maps/arena b10"}]
    dut = write_ompl_logs(tmp_path / "logs", records, experiment=EXPERIMENT, time_limit=5.0)
    assert dut == [tmp_path / "logs" / "maps_arena_b10.log"]
    assert dut[0].read_text().splitlines()[1] == "Experiment maps/arena_b10"

    clash = [{**_record("bugtrap", "irpa", 0), "planner": "a b"}, {**_record("bugtrap", "irpa", 1), "planner": "a_b"}]
    with pytest.raises(ValueError, match="both become 'geometric_a_b'"):
        write_ompl_log(tmp_path / "x.log", clash, experiment=EXPERIMENT, scenario="bugtrap", time_limit=5.0)
    clash = [{**_record("bugtrap", "irpa", 0), "scenario": name} for name in ("bug_trap", "bug trap")]
    with pytest.raises(ValueError, match="both map to the log file"):
        write_ompl_logs(tmp_path / "y", clash, experiment=EXPERIMENT, time_limit=5.0)


def test_bad_records_are_refused(tmp_path):
    path = tmp_path / "x.log"
    with pytest.raises(ValueError, match="no records"):
        write_ompl_log(path, _records(), experiment="other", scenario="bugtrap", time_limit=5.0)
    with pytest.raises(ValueError, match="unknown status 'solved'"):
        write_ompl_log(path, [{**_record("bugtrap", "irpa", 0), "status": "solved"}],
                       experiment=EXPERIMENT, scenario="bugtrap", time_limit=5.0)
    mixed = [_record("bugtrap", "irpa", 0), {**_record("bugtrap", "irpa", 1), "options": {"step_size": 1.0}}]
    with pytest.raises(ValueError, match="different options"):
        write_ompl_log(path, mixed, experiment=EXPERIMENT, scenario="bugtrap", time_limit=5.0)


def test_setup_text_cannot_break_the_block(tmp_path):
    dut = tmp_path / "x.log"
    write_ompl_log(dut, [_record("bugtrap", "irpa", 0)], experiment=EXPERIMENT, scenario="bugtrap",
                   time_limit=5.0, setup="line one\r\n|>>> not an end\nno newline at the end")
    lines = dut.read_text().splitlines()
    start = lines.index("<<<|")
    assert lines[start:start + 5] == ["<<<|", "line one", " |>>> not an end", "no newline at the end", "|>>>"]
