"""The Classification LSTM: training, the mixture classifier, safe save/load and ``ptm-drake train``."""

import hashlib
import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="needs PyTorch, the learning extra")

from ptm_drake.learning.features import FEATURE_NAMES, LABELS
from ptm_drake.learning.io import ModelFileError, load_model, model_paths, save_model
from ptm_drake.learning.model import ClassificationLSTM, ClassificationLSTMConfig
from ptm_drake.learning.training import train_classification_lstm

SMALL = ClassificationLSTMConfig(hidden=16, layers=2, layer_weights=(0.6, 0.4))


def synthetic(n, seq_len=6, n_episodes=12, seed=0):
    """Sequences whose label depends on their features: collision when the last step's clearance is
    negative, dead end when the recent goal progress is negative, else toward the goal."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 1, (n, seq_len, 10)).astype(np.float32)
    x[:, :, 4] = rng.normal(0, 0.5, (n, seq_len))
    x[:, :, 5] = rng.uniform(-1, 3, (n, seq_len))
    y = np.zeros(n, np.int64)
    y[x[:, -3:, 4].mean(1) < -0.1] = 1
    y[x[:, -1, 5] < 0] = 2
    return x, y, rng.integers(0, n_episodes, n).astype(np.int32)


def train_small(config=SMALL, seed=0, epochs=3, n=300):
    x, y, ep = synthetic(n)
    return train_classification_lstm(x, y, ep, config=config, seed=seed, epochs=epochs, batch_size=32, lr=3e-3,
                                     progress=False)


@pytest.fixture(scope="module")
def trained():
    return train_small()


@pytest.fixture
def saved(trained, tmp_path):
    base = tmp_path / "m"
    save_model(trained[0], base)
    return base


def test_training_lowers_the_loss(trained):
    _, report = trained
    assert report["train_loss"][-1] < report["initial_train_loss"]
    assert min(report["val_loss"]) < report["initial_val_loss"]
    assert 1 <= report["best_epoch"] <= report["epochs_run"] <= 3
    assert 0.0 <= report["val_ece"] <= 1.0 and 0.0 <= report["val_fraction_below_theta"] <= 1.0
    assert set(report["val_per_class_recall"]) == set(LABELS)


def test_validation_split_is_by_episode():
    x, y, ep = synthetic(200)
    from ptm_drake.learning.training import split_by_episode

    train, val = split_by_episode(ep, 0.25, np.random.default_rng(0))
    assert val.any() and train.any()
    assert not set(ep[train]) & set(ep[val])


def test_save_load_round_trip_gives_identical_predictions(trained, saved):
    dut = load_model(saved)
    x, _, _ = synthetic(50, seed=7)
    assert np.array_equal(dut.predict_proba(x), trained[0].predict_proba(x))
    assert np.array_equal(dut.predict(x), trained[0].predict(x))
    assert dut.config == SMALL and dut.seq_len == 6
    assert dut.training_summary["best_epoch"] == trained[1]["best_epoch"]
    assert json.loads(saved.with_suffix(".json").read_text())["feature_names"] == list(FEATURE_NAMES)


def test_same_seed_gives_the_same_model():
    global_state = torch.random.get_rng_state()
    a, ra = train_small(epochs=2, n=150)
    b, rb = train_small(epochs=2, n=150)
    c, _ = train_small(epochs=2, n=150, seed=1)
    assert torch.equal(torch.random.get_rng_state(), global_state)  # global torch state untouched
    sa, sb = a.state_dict(), b.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert all(np.array_equal(a.mixture[k], b.mixture[k]) for k in a.mixture)
    assert ra["train_loss"] == rb["train_loss"]
    assert not torch.equal(sa["lstm.weight_ih_l0"], c.state_dict()["lstm.weight_ih_l0"])


@pytest.mark.parametrize("keep", [5, "half"])
def test_truncated_model_file_is_a_clear_error(saved, keep):
    tensors, _ = model_paths(saved)
    data = tensors.read_bytes()
    tensors.write_bytes(data[: (len(data) // 2 if keep == "half" else keep)])
    with pytest.raises(ModelFileError, match=r"m\.safetensors: unreadable or truncated"):
        load_model(saved)


def test_wrong_shapes_are_named(tmp_path):
    dut = ClassificationLSTM(replace(SMALL, input_dim=12))
    dut.fit_mixture(dut.embed(np.zeros((10, 3, 12), np.float32)) + np.random.default_rng(0).normal(size=(10, 16)),
                    np.arange(10) % 3, seed=0)
    save_model(dut, tmp_path / "m")
    jpath = tmp_path / "m.json"
    meta = json.loads(jpath.read_text())
    meta["config"]["input_dim"] = 10  # a JSON that does not match its tensors
    jpath.write_text(json.dumps(meta))
    with pytest.raises(ModelFileError, match=r"lstm\.weight_ih_l0 has shape \(64, 12\), expected \(64, 10\)"):
        load_model(tmp_path / "m")


def test_other_defects_are_clear_errors(saved):
    tensors, jpath = model_paths(saved)
    data = bytearray(tensors.read_bytes())
    data[-1] ^= 0xFF  # tensor data changed, header intact
    tensors.write_bytes(bytes(data))
    with pytest.raises(ModelFileError, match="sha256 does not match"):
        load_model(saved)
    meta = json.loads(jpath.read_text())
    with pytest.raises(ModelFileError, match="format version"):
        jpath.write_text(json.dumps({**meta, "format_version": 99}))
        load_model(saved)
    with pytest.raises(ModelFileError, match="missing keys"):
        jpath.write_text(json.dumps({k: v for k, v in meta.items() if k != "gmm"}))
        load_model(saved)
    with pytest.raises(ModelFileError, match="not valid JSON"):
        jpath.write_text("{")
        load_model(saved)
    with pytest.raises(ModelFileError, match="not found"):
        load_model(saved.parent / "nothing")
    # A stages=1 tensor file under a stages=2 config: the second module's tensors are missing.
    tensors.write_bytes(bytes(data[:-1]) + bytes([data[-1] ^ 0xFF]))
    meta["config"]["stages"] = 2
    meta["tensors_sha256"] = hashlib.sha256(tensors.read_bytes()).hexdigest()
    jpath.write_text(json.dumps(meta))
    with pytest.raises(ModelFileError, match=r"tensor lstm2\.\S+ missing"):
        load_model(saved)


def test_predict_proba_rows_sum_to_one(trained):
    proba = trained[0].predict_proba(synthetic(64, seed=3)[0])
    assert proba.shape == (64, 3) and np.all(proba >= 0)
    assert np.allclose(proba.sum(axis=1), 1.0)
    assert trained[0].predict_proba(np.zeros((0, 6, 10), np.float32)).shape == (0, 3)


def test_predict_is_minus_one_below_theta():
    rng = np.random.default_rng(0)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        dut = ClassificationLSTM(SMALL)
    x = rng.normal(size=(200, 4, 10)).astype(np.float32)
    dut.fit_mixture(dut.embed(x), rng.integers(0, 3, 200), seed=0)  # random labels: overlapping classes
    proba = dut.predict_proba(x)
    theta = float(np.median(proba.max(axis=1)))
    pred = dut.predict(x, theta=theta)
    low = proba.max(axis=1) < theta
    assert low.any() and np.all(pred[low] == -1)
    assert np.array_equal(pred[~low], proba.argmax(axis=1)[~low])
    strict = ClassificationLSTM(replace(SMALL, theta=1.0))
    strict.load_state_dict(dut.state_dict())
    strict.set_mixture(**dut.mixture)
    assert np.all(strict.predict(x)[proba.max(axis=1) < 1.0] == -1)


def test_layer_weights_are_used():
    x = np.random.default_rng(0).normal(size=(8, 5, 10)).astype(np.float32)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        a = ClassificationLSTM(SMALL)
    b = ClassificationLSTM(replace(SMALL, layer_weights=(0.1, 0.9)))
    b.load_state_dict(a.state_dict())
    assert not np.allclose(a.embed(x), b.embed(x))
    with torch.inference_mode():
        _, (h_n, _) = a.lstm(torch.from_numpy(x))
    assert np.allclose(a.embed(x), (0.6 * h_n[0] + 0.4 * h_n[1]).numpy(), atol=1e-6)


def test_two_stages_train_and_round_trip(tmp_path):
    model, report = train_small(config=replace(SMALL, stages=2), epochs=2, n=200)
    assert report["train_loss"][-1] < report["initial_train_loss"]
    assert "lstm2.weight_ih_l0" in model.state_dict()
    save_model(model, tmp_path / "two.safetensors")  # either suffix names the pair
    dut = load_model(tmp_path / "two")
    x = synthetic(20, seed=5)[0]
    assert dut.config.stages == 2
    assert np.array_equal(dut.predict_proba(x), model.predict_proba(x))


def write_dataset(root, n=160, seq_len=4, n_episodes=8):
    x, y, ep = synthetic(n, seq_len=seq_len, n_episodes=n_episodes)
    root.mkdir()
    np.savez_compressed(root / "data.npz", sequences=x, labels=y, episode=ep,
                        iteration=np.arange(n, dtype=np.int32))
    manifest = {"version": 1, "feature_names": list(FEATURE_NAMES), "labels": list(LABELS), "seq_len": seq_len,
                "samples": n, "class_counts": np.bincount(y, minlength=3).tolist(),
                "sha256": hashlib.sha256((root / "data.npz").read_bytes()).hexdigest()}
    (root / "manifest.json").write_text(json.dumps(manifest))


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "ptm_drake.cli", *args], capture_output=True, text=True,
                          timeout=120)


def test_cli_train_end_to_end(tmp_path):
    write_dataset(tmp_path / "data")
    out = tmp_path / "models" / "clstm"
    dut = run_cli("train", "--data", str(tmp_path / "data"), "--out", str(out), "--seed", "1", "--epochs", "2",
                  "--patience", "2", "--batch-size", "64", "--lr", "0.003", "--theta", "0.6")
    assert dut.returncode == 0, dut.stderr
    assert "ECE" in dut.stdout and "toward_goal" in dut.stdout
    report = json.loads((tmp_path / "models" / "clstm.report.json").read_text())
    assert report["seed"] == 1 and report["epochs_run"] <= 2 and len(report["val_loss"]) == report["epochs_run"]
    model = load_model(out)
    assert model.config.theta == 0.6 and model.config.hidden == 100 and model.config.layers == 4
    assert model.predict(synthetic(5, seq_len=4)[0]).shape == (5,)


@pytest.mark.parametrize("args, message", [
    (["--data", "/nonexistent/dataset"], "not a dataset directory"),
    (["--data", ".", "--val-split", "1.5"], "--val-split"),
])
def test_cli_train_bad_input_exits_1(tmp_path, args, message):
    dut = run_cli("train", *args, "--out", str(tmp_path / "m"))
    assert dut.returncode == 1
    assert message in dut.stderr and len(dut.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())
