"""The Classification LSTM as IRPA's screen of candidate expansions."""

from __future__ import annotations

import functools
import logging
from importlib import resources
from pathlib import Path

import numpy as np

_log = logging.getLogger(__name__)

__all__ = ["Screener", "load_screener", "pretrained_model_path"]

PRETRAINED = "pretrained"


def pretrained_model_path() -> Path:
    """Path stem (no suffix) of the model shipped in the package."""
    return Path(str(resources.files("ptm_drake") / "models" / "classification_lstm"))


class Screener:
    """Batched class decisions (label or -1 when below theta) for branch sequences."""

    def __init__(self, model, seq_len: int):
        self.model = model
        self.seq_len = int(seq_len)

    def predict(self, sequences: np.ndarray, theta: float | None = None) -> np.ndarray:
        """Decisions for (B, T, F) sequences, on one torch thread.

        One thread whatever the machine: a batch of a few 8 x 10 sequences gains nothing
        from intra-op threads, and torch's default pool, sized by the core count, made
        calls on a loaded machine 10-100x slower and the run's outcome depend on the load
        (a screened solve timed out). The caller's setting is restored afterwards.
        """
        import torch

        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            return np.asarray(self.model.predict(np.asarray(sequences, dtype=np.float32), theta=theta))
        finally:
            torch.set_num_threads(threads)


@functools.lru_cache(maxsize=8)
def _load(path: str) -> Screener:
    from ptm_drake.learning.io import load_model

    model = load_model(path)
    _log.info("loaded the Classification LSTM %s", path)
    seq_len = getattr(model, "seq_len", None)
    screener = Screener(model, int(seq_len) if seq_len else 8)
    # torch's first call sets up its kernels (seconds); do it here, not inside a timed solve.
    screener.predict(np.zeros((1, screener.seq_len, model.config.input_dim), dtype=np.float32))
    return screener


def load_screener(spec: str, *, what: str = "IRPA's learned screening (the Classification LSTM)") -> Screener:
    """``"pretrained"`` or the path stem of a saved model (``X`` for X.safetensors + X.json).

    Without PyTorch (the ``learning`` extra) raises
    :class:`~ptm_drake.learning.MissingDependencyError` saying that ``what`` needs it.
    """
    from ptm_drake.learning import require_safetensors, require_torch

    require_torch(what)
    require_safetensors(what)
    path = pretrained_model_path() if spec == PRETRAINED else Path(spec)
    stem = str(path)
    for suffix in (".safetensors", ".json"):
        if stem.endswith(suffix):
            stem = stem[: -len(suffix)]
    return _load(str(Path(stem).resolve()))
