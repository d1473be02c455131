"""IRPA's learned screening with the shipped Classification LSTM."""

import numpy as np
import pytest

pytest.importorskip("torch", reason="needs PyTorch, the learning extra")

from ptm_drake.learning.features import N_FEATURES
from ptm_drake.learning.screening import load_screener, pretrained_model_path
from ptm_drake.planners import IRPAOptions, make_planner
from ptm_drake.problem import TimeLimit
from ptm_drake.scenario import build_problem, load_scenario


def test_pretrained_model_ships_and_loads():
    stem = pretrained_model_path()
    assert stem.with_name(stem.name + ".safetensors").is_file()
    dut = load_screener("pretrained")
    seqs = np.random.default_rng(0).uniform(0, 1, (5, dut.seq_len, N_FEATURES)).astype(np.float32)
    labels = dut.predict(seqs)
    assert labels.shape == (5,) and set(labels.tolist()) <= {-1, 0, 1, 2}
    proba = dut.model.predict_proba(seqs)
    assert np.allclose(proba.sum(axis=1), 1.0)


def test_screening_drops_candidates_and_stays_complete():
    scenario = load_scenario("paper-2d")
    options = IRPAOptions(screening="pretrained", screen_theta=0.6)
    result = make_planner("irpa", rng=np.random.default_rng(1), options=options).solve(
        build_problem(scenario), TimeLimit(20.0))
    assert result.extra["screened"] > 0
    assert result.extra.get("screen_rejections", 0) > 0
    assert result.success


def test_unknown_screen_class_is_rejected():
    with pytest.raises(ValueError, match="screen_classes"):
        make_planner("irpa", rng=np.random.default_rng(0), options=IRPAOptions(screening="pretrained",
                                                                               screen_classes="maybe"))


def test_missing_model_file_is_a_clear_error(tmp_path):
    from ptm_drake.learning.io import ModelFileError

    with pytest.raises(ModelFileError, match="nope"):
        make_planner("irpa", rng=np.random.default_rng(0), options=IRPAOptions(screening=str(tmp_path / "nope")))


def test_screening_runs_on_one_torch_thread_and_restores_the_callers_setting():
    import torch

    dut = load_screener("pretrained")
    seqs = np.random.default_rng(1).uniform(0, 1, (3, dut.seq_len, N_FEATURES)).astype(np.float32)
    before = torch.get_num_threads()
    seen = []
    predict = dut.model.predict

    def spy(*args, **kwargs):
        seen.append(torch.get_num_threads())
        return predict(*args, **kwargs)

    dut.model.predict = spy
    try:
        dut.predict(seqs)
    finally:
        dut.model.predict = predict
    assert seen == [1] and torch.get_num_threads() == before


def test_a_screened_solve_is_the_same_run_whatever_the_thread_setting():
    import torch
    from ptm_drake.problem import IterationLimit

    before = torch.get_num_threads()
    runs = []
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            result = make_planner("irpa", rng=np.random.default_rng(3), screening="pretrained").solve(
                build_problem(load_scenario("paper-2d")), IterationLimit(400))
            runs.append((result.iterations, result.extra.get("screen_rejections", 0), result.path.tolist()))
    finally:
        torch.set_num_threads(before)
    assert runs[0] == runs[1]
