"""Learning for IRPA: expansion features, training data and the Classification LSTM.

See docs/learning.md for the features, labels and model we chose.

The features (:mod:`ptm_drake.learning.features`) and the training data
(:mod:`ptm_drake.learning.dataset`) need only numpy; the model, its training
and its files (:mod:`~ptm_drake.learning.model`, :mod:`~ptm_drake.learning.training`,
:mod:`~ptm_drake.learning.io`) need PyTorch and safetensors, the ``learning``
extra. :func:`require_torch` is how every part that needs them says so.
"""

from __future__ import annotations

import importlib

__all__ = ["MissingDependencyError", "require_torch", "require_safetensors", "INSTALL_HINT"]

INSTALL_HINT = ("pip install 'ptm-drake[learning]' (CPU build: "
                "pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu)")
"""How to get the optional learning dependencies (the CPU build of torch first)."""


class MissingDependencyError(ImportError):
    """An optional dependency (the ``learning`` extra) is not installed; the message says how to get it."""


def require_torch(what: str = "the Classification LSTM"):
    """The ``torch`` module, or :class:`MissingDependencyError` saying that ``what`` needs PyTorch."""
    try:
        return importlib.import_module("torch")
    except ImportError:
        raise MissingDependencyError(f"{what} needs PyTorch: {INSTALL_HINT}", name="torch") from None


def require_safetensors(what: str = "the Classification LSTM's model files"):
    """The ``safetensors`` module, or :class:`MissingDependencyError` saying that ``what`` needs it."""
    try:
        return importlib.import_module("safetensors")
    except ImportError:
        raise MissingDependencyError(f"{what} needs safetensors: {INSTALL_HINT}", name="safetensors") from None
