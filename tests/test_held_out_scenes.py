"""The held-out benchmark scenes benchmarks/experiments/held-out/: the generator's output,
not the suite's scenes, solvable, and all of them in the held-out experiment."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from ptm_drake.bench.experiment import load_experiment
from ptm_drake.scenario import build_problem, load_scenario
from studies import make_held_out_scenes as gen
from studies import make_suite_scenes as suite_gen

ROOT = Path(__file__).resolve().parents[1]
HELD_OUT = ROOT / "benchmarks" / "experiments" / "held-out"
EXPERIMENT = ROOT / "benchmarks" / "experiments" / "held-out.yaml"
SUITE = ROOT / "ptm_drake" / "bench" / "suite"
FILES = sorted(HELD_OUT.glob("*.yaml"))


def _origin(name: str) -> str:
    """The suite scene a held-out scene comes from."""
    return re.sub(r"-(s\d+|reversed)$", "", name)


def test_the_files_are_the_generators_output(tmp_path, capsys):
    gen.main(["--out", str(tmp_path)])

    assert "wrote 21 scenes" in capsys.readouterr().out
    assert sorted(p.name for p in tmp_path.glob("*.yaml")) == [p.name for p in FILES]
    for p in FILES:
        assert (tmp_path / p.name).read_bytes() == p.read_bytes(), p.name


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_every_scene_is_new_solvable_and_not_trivial(path):
    dut = load_scenario(path)
    origin = load_scenario(SUITE / f"{_origin(dut.name)}.yaml")

    assert dut.name == path.stem
    if dut.name.endswith("-reversed"):
        assert np.array_equal(dut.start, origin.goal) and np.array_equal(dut.goal, origin.start)
    else:
        assert dut.obstacles != origin.obstacles, "the suite's draw again"
    problem = build_problem(dut)
    assert problem.validity.is_valid(np.stack([dut.start, dut.goal])).all()
    assert not problem.motion.check_motion(dut.start, dut.goal), "the straight line solves it"
    # The generator's certificate of solvability, at the step of the scene's family.
    origin_name = _origin(dut.name)
    assert suite_gen.grid_certificate(dut, suite_gen.CERTIFICATE_STEP[origin_name])


def test_the_experiment_runs_every_held_out_scene_and_other_movingai_queries():
    data = yaml.safe_load(EXPERIMENT.read_text(encoding="utf-8"))
    listed = [e for e in data["scenarios"] if isinstance(e, str)]
    suite = yaml.safe_load((SUITE / "suite.yaml").read_text(encoding="utf-8"))

    assert sorted(Path(e).name for e in listed) == [p.name for p in FILES]
    suite_maps = {Path(e["movingai"]).name: set(e["buckets"]) for e in suite["scenarios"] if isinstance(e, dict)}
    held_maps = {Path(e["movingai"]).name: set(e["buckets"]) for e in data["scenarios"] if isinstance(e, dict)}
    assert held_maps.keys() == suite_maps.keys()
    for name, buckets in held_maps.items():
        assert not buckets & suite_maps[name], f"{name}: a bucket of the suite's queries"
    scene_names = {s.name for s in load_experiment(EXPERIMENT).scenes}
    assert len(scene_names) == 21 + 14
