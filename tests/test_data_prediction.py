"""studies/data_prediction.py (Fig. 14) on a tiny configuration, and the planner recorder hooks."""

import csv
import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import needs_torch
from ptm_drake.learning.dataset import random_scenario
from ptm_drake.planners import BPRRTStar, DWRRT
from ptm_drake.problem import IterationLimit
from ptm_drake.scenario import build_problem

_PATH = Path(__file__).resolve().parents[1] / "studies" / "data_prediction.py"
_spec = importlib.util.spec_from_file_location("data_prediction", _PATH)
dp = importlib.util.module_from_spec(_spec)
sys.modules["data_prediction"] = dp  # dataclasses look their module up
_spec.loader.exec_module(dp)

WINDOW = 10
MAX_ITERATIONS = 1500


@pytest.fixture(scope="module")
def episodes():
    train_seeds, heldout_seeds = dp.draw_seeds(0, 3, 2)
    out = {}
    for m in dp.METHODS:
        out[m] = ([dp.run_episode(m, int(s), k, max_iterations=MAX_ITERATIONS) for k, s in enumerate(train_seeds)],
                  [dp.run_episode(m, int(s), k, max_iterations=MAX_ITERATIONS) for k, s in enumerate(heldout_seeds)])
    return train_seeds, heldout_seeds, out


@pytest.mark.parametrize("cls, recorder", [(DWRRT, dp.DWRRTRecorder), (BPRRTStar, dp.BPRRTStarRecorder)])
def test_recorder_does_not_change_the_search(cls, recorder):
    runs = []
    for rec in (None, recorder()):
        dut = cls(rng=np.random.default_rng(5), recorder=rec)
        runs.append(dut.solve(build_problem(random_scenario(5)), IterationLimit(400)))
    plain, recorded = runs
    assert plain.iterations == recorded.iterations and plain.expanded_nodes == recorded.expanded_nodes
    np.testing.assert_array_equal(plain.tree_nodes, recorded.tree_nodes)
    np.testing.assert_array_equal(plain.path, recorded.path)


def test_seeds_are_nested_and_disjoint():
    small, held_a = dp.draw_seeds(3, 5, 4)
    large, held_b = dp.draw_seeds(3, 8, 4)
    np.testing.assert_array_equal(small, large[:5])
    np.testing.assert_array_equal(held_a, held_b)
    assert not set(large.tolist()) & set(held_b.tolist())


def test_actual_steps_count_every_expanded_node(episodes):
    _, _, eps = episodes
    for m, (train, heldout) in eps.items():
        for ep in train + heldout:
            act = ep.actual(WINDOW)
            assert act.shape == (ep.n_steps(WINDOW),) == (math.ceil(ep.iterations / WINDOW),)
            assert act.sum() == ep.expanded_nodes - 1
            assert act.max(initial=0) <= WINDOW + 1  # at most one node per iteration (+ a goal node)
            assert ep.iteration.shape == ep.added.shape
            assert ep.iteration.size == 0 or (ep.iteration.min() >= 1 and ep.iteration.max() <= ep.iterations)
            assert ep.extra_nodes in ((0, 1) if m in ("dw_rrt", "irpa") else (0,))  # a goal joining the tree
            assert 0 <= ep.failed_checks <= ep.iteration.size


@needs_torch
def test_predictors_give_finite_per_step_predictions(episodes):
    _, _, eps = episodes
    rows, per_step = [], []
    for m, (train, heldout) in eps.items():
        predictor = dp.fit_predictor(m, train, seed=0, epochs=1)
        assert predictor.fit_pairs > 0
        row, steps = dp.evaluate(m, 3, predictor, heldout, WINDOW)
        assert len(steps) == sum(ep.n_steps(WINDOW) for ep in heldout) == row["heldout_steps"]
        pred = np.array([r["predicted"] for r in steps])
        act = np.array([r["actual"] for r in steps])
        assert np.all(np.isfinite(pred)) and np.all(pred >= 0)
        # A step's prediction is a sum of per-attempt probabilities: never above its attempts.
        for ep in heldout:
            p, t = predictor.predict(ep, WINDOW)
            attempts = np.bincount(ep.step_of(WINDOW), minlength=ep.n_steps(WINDOW))
            assert p.shape == t.shape == (ep.n_steps(WINDOW),)
            assert np.all(p <= attempts + 1e-9) and np.all(t >= 0)
        assert row["mae"] == pytest.approx(np.abs(pred - act).mean())
        assert row["mean_err"] == pytest.approx((pred - act).mean())
        rows.append(row)
        per_step += steps
    dp.add_j(rows)
    assert all(np.isfinite(r["J"]) and r["J"] >= 0 for r in rows)
    # Each J term is normalised by its mean over the methods, so the J's average to sum(w) = 1
    # when no term is missing.
    assert np.mean([r["J"] for r in rows]) == pytest.approx(1.0)


@needs_torch
def test_main_writes_the_outputs(tmp_path):
    dp.main(["--train-sizes", "3", "--heldout", "2", "--epochs", "1", "--max-iterations", str(MAX_ITERATIONS),
             "--out", str(tmp_path), "--no-progress"])
    for name in ("per_step.csv", "summary.csv", "summary.md", "fig14.png"):
        assert (tmp_path / name).stat().st_size > 0
    with open(tmp_path / "per_step.csv", encoding="utf-8") as f:
        per_step = list(csv.DictReader(f))
    assert list(per_step[0]) == list(dp.PER_STEP_FIELDS)
    assert {r["method"] for r in per_step} == set(dp.METHODS)
    with open(tmp_path / "summary.csv", encoding="utf-8") as f:
        summary = list(csv.DictReader(f))
    assert [r["method"] for r in summary] == list(dp.METHODS)
    assert all(math.isfinite(float(r["J"])) for r in summary)
    assert (tmp_path / "summary.md").read_text(encoding="utf-8").count("\n| ") == 1 + len(dp.METHODS)
