"""Packaging: the license, the dependency ranges and extras, CI's install order, and what works
without the optional learning extra (torch): run in subprocesses in which torch cannot be imported."""

import os
import re
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
PROJECT = PYPROJECT["project"]

# Makes torch (and the rest of the learning extra) unimportable, as on an install without it.
# (``sys.modules["torch"] = None`` would do for our code, but scipy's array-API helpers look
# ``sys.modules["torch"]`` up and fail on a None there.)
NO_TORCH = textwrap.dedent("""
    import sys

    class _NoLearningExtra:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in ("torch", "safetensors", "sklearn"):
                raise ModuleNotFoundError(f"No module named {name!r}", name=name)
            return None

    sys.meta_path.insert(0, _NoLearningExtra())
""")
HINT = "pip install 'ptm-drake[learning]' (CPU build: pip install torch==2.13.0 --index-url " \
       "https://download.pytorch.org/whl/cpu)"


def run_python(code: str, *, cwd=None, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", NO_TORCH + textwrap.dedent(code)], capture_output=True, text=True,
                          cwd=cwd or ROOT, timeout=timeout)


# --------------------------------------------------------------------------- metadata


def test_license_file_matches_the_declared_license():
    text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert PROJECT["license"] == "BSD-3-Clause"  # an SPDX expression (PEP 639)
    assert "LICENSE" in PROJECT["license-files"]
    assert text.startswith("BSD 3-Clause License")
    assert "Copyright (c) 2026 The ptm-drake developers" in text
    for clause in ("Redistributions of source code must retain", "Redistributions in binary form must reproduce",
                   "Neither the name of the copyright holder", 'PROVIDED BY THE COPYRIGHT HOLDERS AND CONTRIBUTORS "AS IS"'):
        assert clause in text
    # PEP 639 license strings need setuptools >= 77.
    setuptools = [r for r in PYPROJECT["build-system"]["requires"] if r.lower().startswith("setuptools")]
    assert setuptools and int(re.search(r">=\s*(\d+)", setuptools[0]).group(1)) >= 77


def test_dependencies_are_ranges_and_torch_is_an_extra():
    assert PROJECT["requires-python"] == ">=3.11,<3.14"
    deps = PROJECT["dependencies"]
    assert not [d for d in deps if "==" in d], deps
    assert "drake>=1.51,<2" in deps
    assert not [d for d in deps if re.match(r"(torch|safetensors)\b", d)]
    extras = PROJECT["optional-dependencies"]
    assert "ompl>=2.0.1,<3" in extras["ompl"]
    learning = extras["learning"]
    assert "torch>=2.13,<3" in learning and any(d.startswith("safetensors") for d in learning)
    assert any(d.startswith("scikit-learn") for d in learning)  # only the LSTM's mixture uses it
    urls = PROJECT["urls"]
    assert {"Homepage", "Documentation", "Issues"} <= set(urls)
    assert all(u.startswith("https://github.com/ptm-drake/ptm-drake") for u in urls.values())


def test_the_drake_systems_install_as_ptm_drake_systems_and_one_command():
    """The folder systems/ is the package ptm_drake.systems, so no top-level ``systems`` is installed
    (how a wheel, an editable install and a bare checkout each find it: ptm_drake/__init__.py),
    and the console script is the one command line."""
    setuptools = PYPROJECT["tool"]["setuptools"]
    assert "ptm_drake.systems" in setuptools["packages"] and "systems" not in setuptools["packages"]
    assert setuptools["package-dir"]["ptm_drake.systems"] == "systems"
    assert not [p for p in setuptools["packages"] if not p.startswith(("ptm_drake.", "ptm_drake_models"))
                and p != "ptm_drake"]
    assert PROJECT["scripts"] == {"ptm-drake": "ptm_drake.cli:main"}
    assert not (ROOT / "ptm_drake" / "systems").exists()  # it would shadow the mapping in the wheel


def test_ci_installs_the_cpu_torch_first_and_chromium_only_when_it_can():
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    torch_at = ci.index("pip install -q torch==2.13.0")
    project_at = ci.index("pip install -q -e '.[dev,ompl,learning]'")
    assert torch_at < project_at
    assert 'command -v apt-get >/dev/null && [ "$(id -u)" = 0 ]' in ci and "chromium" in ci
    chromium = next(line for line in ci.splitlines() if "install" in line and "chromium" in line)
    assert chromium.rstrip().endswith("\\")  # the command goes on to its "|| ..." fallbacks: never fails CI
    assert "|| echo" in ci


# --------------------------------------------------------------------------- without torch


def test_planners_and_plan_work_without_torch(tmp_path):
    out = tmp_path / "plan.json"
    dut = run_python(f"""
        import ptm_drake.planners, ptm_drake.plotting, ptm_drake.learning.dataset, ptm_drake.learning.screening
        from ptm_drake.cli import main
        code = main(["plan", "paper-2d", "--planner", "irpa", "--seed", "0", "--max-iterations", "400",
                     "--json", {str(out)!r}])
        assert "torch" not in sys.modules, "torch was imported"
        sys.exit(code)
    """)
    assert dut.returncode == 0, dut.stderr
    assert '"planner": "irpa"' in out.read_text()


def test_the_ptm_drake_command_plans_without_torch(tmp_path):
    """The console script (``ptm-drake plan``) needs no torch either; nor does it load Drake."""
    out = tmp_path / "plan.json"
    assert PROJECT["scripts"] == {"ptm-drake": "ptm_drake.cli:main"}
    dut = run_python(f"""
        from ptm_drake.cli import main
        code = main(["plan", "paper-2d", "--planner", "rrt_connect", "--json", {str(out)!r}])
        assert "torch" not in sys.modules
        assert "pydrake" not in sys.modules
        sys.exit(code)
    """)
    assert dut.returncode == 0, dut.stderr
    assert '"drake"' not in out.read_text()  # no pydrake in the process: no drake version recorded


def test_what_needs_torch_says_so_in_one_line(tmp_path):
    dut = run_python("""
        from ptm_drake.learning import MissingDependencyError
        for module in ("ptm_drake.learning.model", "ptm_drake.learning.io", "ptm_drake.learning.training"):
            try:
                __import__(module)
            except MissingDependencyError as exc:
                assert isinstance(exc, ImportError)
                print(exc)
            else:
                raise AssertionError(module + " imported without torch")
    """)
    assert dut.returncode == 0, dut.stderr
    lines = dut.stdout.strip().splitlines()
    assert len(lines) == 3 and all(line.endswith(HINT) and "needs PyTorch" in line for line in lines), lines

    for args, what in ((["plan", "paper-2d", "--planner", "irpa", "--option", "screening=pretrained",
                         "--json", str(tmp_path / "s.json")], "IRPA's learned screening"),
                       (["train", "--data", str(tmp_path / "data"), "--out", str(tmp_path / "m")],
                        "ptm-drake train")):
        (tmp_path / "data").mkdir(exist_ok=True)
        dut = run_python(f"from ptm_drake.cli import main\nsys.exit(main({args!r}))")
        err = dut.stderr.strip().splitlines()
        assert dut.returncode == 1 and len(err) == 1, dut.stderr
        assert err[0].startswith(f"ptm-drake: error: {what}") and err[0].endswith(HINT), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data"]


def test_the_closed_loop_without_the_predictor_needs_no_torch():
    dut = run_python("""
        import dataclasses
        from ptm_drake.learning import MissingDependencyError
        from ptm_drake.scenario import load_scenario
        from ptm_drake.systems.closed_loop import SimulationConfig, build_closed_loop

        scenario = load_scenario("paper-2d")
        loop = build_closed_loop(scenario, config=SimulationConfig(predictor=False, map_resolution=0.5))
        assert loop.predictor is None
        try:
            build_closed_loop(scenario, config=SimulationConfig(map_resolution=0.5))
        except MissingDependencyError as exc:
            print(exc)
        assert "torch" not in sys.modules
    """)
    assert dut.returncode == 0, dut.stderr
    assert "predictor" in dut.stdout and "predictor: false" in dut.stdout and HINT in dut.stdout


# --------------------------------------------------------------------------- plotting


def test_importing_plotting_leaves_the_backend_alone(tmp_path):
    png = tmp_path / "fig.png"
    code = f"""
        import sys
        import matplotlib
        chosen = matplotlib.rcParams._get_backend_or_none()
        import ptm_drake.plotting as plotting
        assert matplotlib.rcParams._get_backend_or_none() == chosen, matplotlib.rcParams._get_backend_or_none()
        assert "matplotlib.pyplot" not in sys.modules  # nor is pyplot's global state set up
        from ptm_drake.scenario import build_problem, load_scenario
        sc = load_scenario("paper-2d")
        plotting.save_plan_figure({str(png)!r}, build_problem(sc).validity.obstacles, sc.lower, sc.upper, sc.start,
                                  sc.goal, title="headless")
        assert matplotlib.rcParams._get_backend_or_none() == chosen
        print(chosen)
    """
    # No backend chosen (rcParams unresolved), and a GUI backend chosen on a machine without a display:
    # saving a figure still works, and the choice is the user's.
    for env_backend in (None, "TkAgg"):
        env = {k: v for k, v in os.environ.items() if k not in ("MPLBACKEND", "DISPLAY")}
        if env_backend:
            env["MPLBACKEND"] = env_backend
        dut = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                             cwd=ROOT, env=env, timeout=120)
        assert dut.returncode == 0, dut.stderr
        assert dut.stdout.strip().lower() == str(env_backend).lower()  # "none": still to be chosen
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        png.unlink()
    assert "matplotlib.use" not in (ROOT / "ptm_drake" / "plotting.py").read_text(encoding="utf-8")


# --------------------------------------------------------------------------- logging


def test_the_library_logs_instead_of_printing():
    """print() only in the command line and the Drake commands it runs (their user-facing output)."""
    offenders = []
    for folder in ("ptm_drake", "systems"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            if path.relative_to(ROOT).as_posix() in ("ptm_drake/cli.py", "systems/commands.py"):
                continue
            for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                if re.search(r"(^|[^\w.])print\(", line) and not line.lstrip().startswith("#"):
                    offenders.append(f"{path.relative_to(ROOT)}:{number}")
    assert offenders == []


@pytest.mark.parametrize("flags, shown, hidden", [
    ([], [], ["info:"]),
    (["-v"], ["ptm-drake: info: planning paper-2d with rrt"], []),
    (["-vv"], ["ptm-drake: debug [ptm_drake.scenario]: scenario paper-2d"], []),
])
def test_verbosity_flags_set_the_library_log_level(flags, shown, hidden, tmp_path, capsys):
    from ptm_drake.cli import main

    for where in ("before", "after"):
        args = ["plan", "paper-2d", "--planner", "rrt", "--max-iterations", "50", "--json", str(tmp_path / "r.json")]
        assert main(flags + args if where == "before" else args + flags) == 0
        err = capsys.readouterr().err
        assert all(s in err for s in shown) and not any(s in err for s in hidden), (where, err)
