"""The closed-loop source of `ptm-drake dataset` (ptm_drake/learning/robot_motion.py,
systems/closed_loop_dataset.py)."""

from __future__ import annotations

import json

import numpy as np
import yaml

from ptm_drake.learning.dataset import load_dataset
from ptm_drake.learning.features import expansion_features
from ptm_drake.learning.robot_motion import robot_motion_samples


def test_samples_are_the_predictors_features_and_labels_look_one_horizon_ahead():
    t = np.arange(0.0, 5.0 + 1e-9, 0.05)
    base = np.column_stack([t, 1.0 + 0.5 * t, np.full_like(t, 2.0)])
    clearance = np.where((t > 2.9) & (t < 3.1), 0.05, 1.0)  # dips below d_safe = 0.1 just before 3 s
    dist = np.column_stack([t, clearance])
    seqs, labels, times = robot_motion_samples(base, dist, [0.0, 1.5], goal=[5, 2], lower=[0, 0], upper=[10, 4],
                                               safe_distance=0.1, step_max=0.2, period=0.2, seq_len=4,
                                               horizon=1.0)
    assert np.allclose(times, np.arange(0.0, 4.0 + 1e-9, 0.2))
    # Replan at 1.5 s: samples from 0.6 (exclusive of 0.5) to 1.4 are dead_end; the dip at ~2.95 s makes
    # 2.0-2.8 collision; the first plan at t = 0 is not a label.
    by_t = dict(zip(np.round(times, 1), labels))
    assert by_t[0.0] == 0 and by_t[0.6] == 1 and by_t[1.4] == 1 and by_t[1.6] == 0
    assert by_t[2.0] == 2 and by_t[2.8] == 2 and by_t[3.2] == 0
    # The last row of sample k is the move since sample k - 1, as the loop's predictor computes it.
    want = expansion_features(np.array([1.4, 2.0]), np.array([1.5, 2.0]), np.array([5.0, 2.0]), np.zeros(2),
                              np.array([10.0, 4.0]), radius_near=0.9, clearances_new=np.array([0.9]), covered=True,
                              step_max=0.2, inhibition_band=1.0)
    k = int(np.argmin(np.abs(times - 1.0)))
    assert np.allclose(seqs[k, -1], want, atol=1e-6)
    assert np.all(seqs[0, :-1] == 0)  # zero rows before the first sample


def test_the_closed_loop_source_writes_a_dataset_train_reads(tmp_path, capsys):
    from conftest import ROOM
    from ptm_drake.cli import main

    scenario = tmp_path / "room.yaml"
    scenario.write_text(yaml.safe_dump(ROOM))
    out = tmp_path / "data"
    assert main(["-q", "dataset", "--source", "closed-loop", "--scenario", str(scenario), "--episodes", "1",
                 "--duration", "4", "--out", str(out)]) == 0
    data = load_dataset(out)
    assert data.manifest["source"] == "closed_loop" and len(data) == data.manifest["samples"] > 10
    assert data.sequences.shape[1:] == (8, 10)
    assert json.loads((out / "manifest.json").read_text())["episodes"][0]["scenario"] == "room"
    assert "robot-motion samples" in capsys.readouterr().out
    assert main(["dataset", "--scenario", str(scenario), "--episodes", "1", "--out", str(tmp_path / "x")]) == 1
