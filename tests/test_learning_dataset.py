import json

import numpy as np
import pytest

from ptm_drake.learning.dataset import (
    DatasetError,
    ExpansionRecorder,
    generate_dataset,
    load_dataset,
    random_scenario,
)
from ptm_drake.learning.features import FEATURE_NAMES, N_FEATURES, branch_sequence, expansion_features
from ptm_drake.planners.irpa import IRPA
from ptm_drake.problem import TimeLimit
from ptm_drake.scenario import build_problem, load_scenario


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds")
    return out, generate_dataset(out, episodes=4, seed=3, progress=False)


def test_features_are_dimensionless_and_ten():
    f = expansion_features(np.array([1.0, 1.0]), np.array([2.0, 1.0]), np.array([9.0, 1.0]),
                           np.zeros(2), np.array([10.0, 10.0]), radius_near=1.5,
                           clearances_new=np.array([0.5, 3.0]), covered=True, step_max=2.0,
                           inhibition_band=1.0)
    assert f.shape == (N_FEATURES,) == (len(FEATURE_NAMES),)
    named = dict(zip(FEATURE_NAMES, f))
    assert named["x"] == pytest.approx(0.2) and named["z"] == 0.0
    assert named["goal_progress"] == pytest.approx(0.5)
    assert named["clearance_new"] == pytest.approx(0.25) and named["clearance_near"] == pytest.approx(0.75)
    assert named["inhibition"] == pytest.approx(0.5) and named["sensor_coverage"] == 1.0
    assert named["step"] == pytest.approx(0.5)


def test_branch_sequence_is_ancestors_then_candidate():
    feats = [np.full(N_FEATURES, k, dtype=np.float32) for k in range(5)]
    parents = np.array([-1, 0, 1, 2, 3])
    cand = np.full(N_FEATURES, 9, dtype=np.float32)
    seq = branch_sequence(feats, parents, 4, cand, seq_len=4)
    assert seq[:, 0].tolist() == [2, 3, 4, 9]
    short = branch_sequence(feats, parents, 1, cand, seq_len=4)
    assert short[:, 0].tolist() == [0, 0, 1, 9]  # zero-padded before the root


def test_recorder_labels_match_the_tree():
    scenario = load_scenario("paper-2d")
    recorder = ExpansionRecorder(seq_len=6)
    result = IRPA(rng=np.random.default_rng(0), recorder=recorder).solve(build_problem(scenario), TimeLimit(10.0))
    assert result.success and recorder.solved
    labels = np.asarray(recorder.labels)
    # Every tree node but the root was recorded once, as toward_goal or dead_end; a goal
    # reached by the final connection joins the tree last, with no expansion of its own.
    goal_joined = int(np.array_equal(result.tree_nodes[-1], scenario.goal))
    assert np.sum(labels < 2) == result.expanded_nodes - 1 - goal_joined
    assert np.sum(labels == 0) == len(result.raw_path) - 1 - goal_joined
    assert all(s.shape == (6, N_FEATURES) for s in recorder.sequences)


def test_dataset_round_trip_and_manifest(tiny):
    out, ds = tiny
    dut = load_dataset(out)
    np.testing.assert_array_equal(dut.sequences, ds.sequences)
    np.testing.assert_array_equal(dut.labels, ds.labels)
    m = dut.manifest
    assert m["feature_names"] == list(FEATURE_NAMES) and len(m["episodes"]) == 4
    assert sum(r["samples"] for r in m["episodes"]) == len(dut)
    assert m["class_counts"] == np.bincount(dut.labels, minlength=3).tolist()
    assert set(np.unique(dut.episode)) <= set(range(4))


def test_same_seed_same_dataset(tiny, tmp_path):
    _, ds = tiny
    again = generate_dataset(tmp_path, episodes=4, seed=3, progress=False)
    np.testing.assert_array_equal(again.sequences, ds.sequences)
    np.testing.assert_array_equal(again.labels, ds.labels)


def test_random_scenarios_are_valid_and_seeded():
    a, b = random_scenario(11), random_scenario(11)
    assert a.obstacles == b.obstacles and np.array_equal(a.start, b.start)
    assert random_scenario(12).obstacles != a.obstacles


def test_corrupted_dataset_is_reported(tiny, tmp_path):
    out, _ = tiny
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "manifest.json").write_text((out / "manifest.json").read_text())
    data = (out / "data.npz").read_bytes()
    (bad / "data.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match="sha256"):
        load_dataset(bad)
    m = json.loads((out / "manifest.json").read_text())
    m["version"] = 99
    (bad / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(DatasetError, match="version"):
        load_dataset(bad)
    with pytest.raises(DatasetError, match="no such file"):
        load_dataset(tmp_path / "nothing")
