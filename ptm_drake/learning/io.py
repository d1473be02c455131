"""Saving and loading a trained Classification LSTM without unpickling anything.

A model saved at ``PATH`` is two files:

``PATH.safetensors``
    every tensor of the torch module(s), float32 (safetensors format: a JSON
    header and raw little-endian data; no code is ever executed on load).
``PATH.json``
    format name and version, the config, class and feature names, the Gaussian
    mixture (weights, means, variances, component -> class mapping as plain
    lists), the training report summary and the sha256 of the tensor file.

``PATH`` may also be given with either suffix. ``load_model`` checks
everything it reads and raises :class:`ModelFileError` (a ``ValueError``)
naming the file and the reason: missing file, bad JSON, missing keys, wrong
format version, unreadable or truncated safetensors data, checksum mismatch,
a missing, unexpected or wrongly shaped tensor, or bad mixture parameters.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import tempfile
from pathlib import Path

from ptm_drake.learning import require_safetensors, require_torch
from ptm_drake.learning.features import FEATURE_NAMES, LABELS

torch = require_torch()
require_safetensors()
from safetensors import SafetensorError  # noqa: E402
from safetensors.torch import load as st_load  # noqa: E402
from safetensors.torch import save as st_save  # noqa: E402

from ptm_drake.learning.model import ClassificationLSTM, ClassificationLSTMConfig  # noqa: E402

log = logging.getLogger(__name__)

__all__ = ["ModelFileError", "save_model", "load_model", "model_paths", "FORMAT", "FORMAT_VERSION"]

FORMAT = "ptm-drake-classification-lstm"
FORMAT_VERSION = 1
_REQUIRED_KEYS = ("format", "format_version", "config", "class_names", "feature_names", "gmm",
                  "tensors_sha256")
_GMM_KEYS = ("weights", "means", "variances", "component_to_class")


class ModelFileError(ValueError):
    """A model file is missing, corrupted or does not match the model it claims to be."""


def model_paths(path) -> tuple[Path, Path]:
    """(``<base>.safetensors``, ``<base>.json``) for ``path`` given with or without either suffix."""
    p = Path(path)
    if p.suffix in (".safetensors", ".json"):
        p = p.with_suffix("")
    return p.with_name(p.name + ".safetensors"), p.with_name(p.name + ".json")


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; a model file is meant to be shared
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def save_model(model: ClassificationLSTM, path, *, class_names=LABELS, feature_names=FEATURE_NAMES) -> tuple[Path, Path]:
    """Write ``<path>.safetensors`` and ``<path>.json``; returns both paths."""
    if not model.mixture_fitted:
        raise ValueError("cannot save a model whose Gaussian mixture is not fitted")
    tensors_path, json_path = model_paths(path)
    tensors = {k: v.detach().to(torch.float32).contiguous().clone() for k, v in model.state_dict().items()}
    data = st_save(tensors, metadata={"format": FORMAT, "format_version": str(FORMAT_VERSION)})
    m = model.mixture
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "config": model.config.to_dict(),
        "class_names": list(class_names),
        "feature_names": list(feature_names),
        "gmm": {"covariance_type": model.config.gmm_covariance, "weights": m["weights"].tolist(),
                "means": m["means"].tolist(), "variances": m["variances"].tolist(),
                "component_to_class": m["component_to_class"].tolist(),
                "temperature": float(m["temperature"])},
        "seq_len": model.seq_len,
        "training": model.training_summary,
        "tensors_file": tensors_path.name,
        "tensors_sha256": hashlib.sha256(data).hexdigest(),
    }
    text = json.dumps(meta, indent=1, allow_nan=False) + "\n"
    _atomic_write_bytes(tensors_path, data)
    _atomic_write_bytes(json_path, text.encode("utf-8"))
    log.info("saved the Classification LSTM: %s, %s", tensors_path, json_path)
    return tensors_path, json_path


def _read_meta(json_path: Path) -> dict:
    if not json_path.is_file():
        raise ModelFileError(f"{json_path}: model file not found")
    try:
        meta = json.loads(json_path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelFileError(f"{json_path}: not valid JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise ModelFileError(f"{json_path}: expected a JSON object")
    missing = [k for k in _REQUIRED_KEYS if k not in meta]
    if missing:
        raise ModelFileError(f"{json_path}: missing keys {missing}")
    if meta["format"] != FORMAT:
        raise ModelFileError(f"{json_path}: format {meta['format']!r}, expected {FORMAT!r}")
    if meta["format_version"] != FORMAT_VERSION:
        raise ModelFileError(f"{json_path}: format version {meta['format_version']!r}, "
                             f"this ptm-drake reads version {FORMAT_VERSION}")
    if not isinstance(meta["gmm"], dict) or any(k not in meta["gmm"] for k in _GMM_KEYS):
        raise ModelFileError(f"{json_path}: 'gmm' must hold {list(_GMM_KEYS)}")
    return meta


def load_model(path) -> ClassificationLSTM:
    """Read a model written by :func:`save_model`; raises ModelFileError on any defect."""
    tensors_path, json_path = model_paths(path)
    meta = _read_meta(json_path)
    try:
        config = ClassificationLSTMConfig.from_dict(meta["config"])
    except (TypeError, ValueError) as exc:
        raise ModelFileError(f"{json_path}: bad config ({exc})") from None
    names = meta["class_names"]
    if (not isinstance(names, list) or len(names) != config.n_classes
            or (config.n_classes == len(LABELS) and names != list(LABELS))):
        raise ModelFileError(f"{json_path}: class names {names} do not match the config "
                             f"(n_classes={config.n_classes}) or this ptm-drake's {list(LABELS)}")
    if config.input_dim == len(FEATURE_NAMES) and list(meta["feature_names"]) != list(FEATURE_NAMES):
        raise ModelFileError(f"{json_path}: feature names {meta['feature_names']} do not match this "
                             f"ptm-drake's {list(FEATURE_NAMES)}")

    if not tensors_path.is_file():
        raise ModelFileError(f"{tensors_path}: tensor file not found")
    data = tensors_path.read_bytes()
    try:
        tensors = st_load(data)
    except (SafetensorError, ValueError, RuntimeError, OSError) as exc:
        raise ModelFileError(f"{tensors_path}: unreadable or truncated safetensors file ({exc})") from None
    if hashlib.sha256(data).hexdigest() != meta["tensors_sha256"]:
        raise ModelFileError(f"{tensors_path}: sha256 does not match the one recorded in {json_path.name} "
                             "(the file was modified or belongs to another model)")

    model = ClassificationLSTM(config)
    expected = model.state_dict()
    missing = [k for k in expected if k not in tensors]
    if missing:
        raise ModelFileError(f"{tensors_path}: tensor {missing[0]} missing"
                             + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""))
    unexpected = [k for k in tensors if k not in expected]
    if unexpected:
        raise ModelFileError(f"{tensors_path}: unexpected tensor {unexpected[0]} for a model with "
                             f"stages={config.stages}, layers={config.layers}")
    order = [n for n, _ in model.named_parameters()] + [n for n in expected if n not in dict(model.named_parameters())]
    wrong = [f"{name} has shape {tuple(tensors[name].shape)}, expected {tuple(expected[name].shape)}"
             for name in order if tuple(tensors[name].shape) != tuple(expected[name].shape)]
    if wrong:
        raise ModelFileError(f"{tensors_path}: " + "; ".join(wrong))
    for name in expected:
        t = tensors[name]
        if t.dtype != torch.float32:
            raise ModelFileError(f"{tensors_path}: {name} has dtype {t.dtype}, expected torch.float32")
        if not torch.isfinite(t).all():
            raise ModelFileError(f"{tensors_path}: {name} has non-finite values")
    model.load_state_dict(tensors)
    g = meta["gmm"]
    try:
        model.set_mixture(g["weights"], g["means"], g["variances"], g["component_to_class"],
                          g.get("temperature", 1.0))
    except (TypeError, ValueError) as exc:
        raise ModelFileError(f"{json_path}: bad Gaussian mixture ({exc})") from None
    seq_len = meta.get("seq_len")
    if seq_len is not None and not (isinstance(seq_len, int) and seq_len >= 1):
        raise ModelFileError(f"{json_path}: seq_len must be a positive integer or null, got {seq_len!r}")
    model.seq_len = seq_len
    model.training_summary = dict(meta.get("training") or {})
    model.eval()
    return model
