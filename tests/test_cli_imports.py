"""What the command line imports: ``--help``, ``plan`` and the other commands without Drake load
no pydrake, torch or scipy.signal (benchmarks/cli_import_time.py measures the time); the Drake
commands import ptm_drake.systems only when they run; ptm_drake's own modules never import it.

Each case runs in a fresh interpreter, from this checkout: what a test process has already
imported says nothing about the command.
"""

import ast
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("pydrake", "torch", "scipy.signal", "ptm_drake.systems")


def loaded_after(argv: list[str], *, cwd: Path = ROOT) -> tuple[int, list[str], str]:
    """(exit status, the HEAVY modules in sys.modules, stderr) after ``main(argv)`` in a new process."""
    code = textwrap.dedent(f"""
        import json, sys
        from ptm_drake.cli import main
        try:
            code = main({argv!r})
        except SystemExit as exc:  # --help
            code = exc.code
        print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))
        sys.exit(code or 0)
    """)
    dut = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=cwd, timeout=300)
    return dut.returncode, json.loads(dut.stdout.strip().splitlines()[-1]), dut.stderr


def test_importing_the_command_line_loads_nothing_heavy():
    code, loaded, err = loaded_after([])  # argparse: "the following arguments are required"
    assert code == 2 and "required" in err
    assert loaded == []


@pytest.mark.parametrize("argv", [
    ["--help"],
    ["plan", "--help"],
    ["simulate", "--help"],  # a Drake command's help is the parser's: no Drake
    ["bench", "--help"],
    ["scenarios"],
    ["plan", "paper-2d", "--planner", "irpa", "--seed", "0", "--max-iterations", "200"],
    ["plan", "paper-3d", "--planner", "dw_rrt", "--seed", "0", "--max-iterations", "100"],
])
def test_commands_without_drake_import_neither_drake_nor_torch_nor_scipy_signal(argv):
    code, loaded, err = loaded_after(argv)
    assert code == 0, err
    assert loaded == [], f"ptm-drake {' '.join(argv)} imported {loaded}"


def test_plan_with_json_records_no_drake(tmp_path):
    out = tmp_path / "plan.json"
    code, loaded, err = loaded_after(["plan", "paper-2d", "--planner", "irpa", "--max-iterations", "200",
                                      "--json", str(out)])
    assert code == 0 and loaded == [], (err, loaded)
    assert "drake" not in json.loads(out.read_text())["versions"]


def test_a_bench_without_robot_scenes_imports_no_drake(tmp_path):
    exp = tmp_path / "exp.yaml"
    exp.write_text("name: x\nseed: 0\nruns: 1\nscenarios: [paper-2d]\nplanners: [rrt]\ntermination: {time_limit: 1}\n"
                   "colour: blue\n")
    code, loaded, err = loaded_after(["bench", str(exp), "--out", str(tmp_path / "out")])
    assert code == 1 and "colour" in err  # refused when the experiment loads, after the robot kind is registered
    assert loaded == []


def test_bench_knows_robot_scenes_and_imports_drake_for_them(tmp_path):
    """The robot scene kind is registered by the command (a plugin string): an experiment with a robot
    scene reaches ptm_drake.systems.bench's check, which rejects a start of the wrong size in one line
    (what the experiment format checks itself, e.g. ``joints: legs``, is refused before: test_formats)."""
    exp = tmp_path / "exp.yaml"
    exp.write_text("name: x\nseed: 0\nruns: 1\nscenarios: [{scenario: paper-2d, robot: {joints: base, start: [1, 2]}}]\n"
                   "planners: [rrt]\ntermination: {time_limit: 1}\n")
    code, loaded, err = loaded_after(["bench", str(exp), "--out", str(tmp_path / "out")])
    assert code == 1, err
    lines = [line for line in err.strip().splitlines() if not line.startswith("INFO:drake:")]  # Drake's own log
    assert len(lines) == 1 and "scenarios[0].robot" in lines[0] and "start must be 3 finite numbers" in lines[0], err
    assert "pydrake" in loaded and "ptm_drake.systems" in loaded
    assert not (tmp_path / "out").exists()


def test_simulate_imports_its_implementation_when_it_runs(tmp_path):
    code, loaded, err = loaded_after(["simulate", "paper-2d", "--duration", "-1"])
    assert code == 1 and "--duration" in err
    assert "ptm_drake.systems" in loaded and "torch" not in loaded


def _imports(path: Path):
    """(module imported, inside a function?) for every import statement of a file."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            nested = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef))
            if isinstance(child, ast.Import):
                out.extend((alias.name, in_function) for alias in child.names)
            elif isinstance(child, ast.ImportFrom) and child.level == 0 and child.module:
                out.extend((f"{child.module}.{alias.name}", in_function) for alias in child.names)
            visit(child, nested)

    visit(tree, False)
    return out


def test_ptm_drake_never_imports_its_drake_systems_nor_pydrake():
    """The design rule: the algorithms import no pydrake and no ptm_drake.systems; only the command
    line may import ptm_drake.systems, inside the function of a Drake command."""
    offenders = []
    for path in sorted((ROOT / "ptm_drake").rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        for module, in_function in _imports(path):
            if module.startswith("pydrake") or (module.startswith("ptm_drake.systems")
                                                and not (rel == "ptm_drake/cli.py" and in_function)):
                offenders.append(f"{rel}: {module}")
    assert offenders == []


def test_the_drake_systems_are_imported_only_as_ptm_drake_systems():
    """Every module of the folder systems/ imports as ptm_drake.systems.NAME, and none of them
    (nor anything they import) asks for a top-level ``systems`` (the name is never installed:
    outside a checkout it does not exist)."""
    code = textwrap.dedent("""
        import importlib, pkgutil, sys
        import ptm_drake.systems
        names = [m.name for m in pkgutil.iter_modules(ptm_drake.systems.__path__)]
        for name in names:
            importlib.import_module("ptm_drake.systems." + name)
        assert not [m for m in sys.modules if m == "systems" or m.startswith("systems.")]
        print(ptm_drake.systems.__file__, len(names))
    """)
    dut = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert dut.returncode == 0, dut.stderr
    origin, count = dut.stdout.split()
    assert Path(origin).resolve() == ROOT / "systems" / "__init__.py" and int(count) >= 14
