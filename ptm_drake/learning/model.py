"""The Classification LSTM: an LSTM whose output h_t a Gaussian mixture classifies.

The paper (Cui et al. 2024) feeds the LSTM output h_t to a Gaussian mixture
module in which each component is one path-planning decision class, gates the
output with a threshold theta, and puts two such modules in series. Its
data-prediction experiment uses an LSTM of 4 layers x 100 units on input
dimension 10 with layer weights 0.4/0.2/0.2/0.2. Our reading:

* **h_t** is the layer-weighted sum of the final hidden states of the LSTM's
  layers, ``h_t = sum_l w_l h_T^(l)`` with ``w = layer_weights`` (0.4 on the
  first layer, 0.2 on each of the others). The weights are fixed, not learned.
* The LSTM is trained first, with a linear head on h_t and a class-weighted
  cross-entropy (see :mod:`ptm_drake.learning.training`). The head is used
  only for training and for a diagnostic accuracy.
* Then a ``GaussianMixture`` (sklearn, ``n_components = n_classes``, diagonal
  covariances, means initialised at the per-class mean of h_t) is fitted on
  the training h_t. Each component is mapped to the class that holds the
  majority of its training points; the class posterior is the sum of the
  responsibilities of the components mapped to it. Inference computes this
  from the stored weights, means and variances with numpy (log-sum-exp), so
  it needs no sklearn object.
* ``predict`` returns the arg-max class, or -1 ("undecided") when the largest
  posterior is below theta.
* ``stages=2`` puts two modules in series: the second LSTM (same width and
  depth) reads the first one's per-step output sequence (its top layer's
  output at every step), and the mixture classifies the second module's
  layer-weighted h_t. Both are trained end to end through the one head.

Inputs are standardised with per-feature means and deviations of the training
set, stored with the weights, so a saved model is self-contained.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from ptm_drake.learning import require_torch
from ptm_drake.learning.features import N_CLASSES, N_FEATURES

torch = require_torch()  # a one-line MissingDependencyError without the learning extra
from torch import nn  # noqa: E402

__all__ = ["ClassificationLSTMConfig", "ClassificationLSTM", "GMM_REG_COVAR"]

#: Added to the mixture's diagonal variances (sklearn's ``reg_covar``).
GMM_REG_COVAR = 1e-4
_COVARIANCE_TYPES = ("diag", "spherical")
_INFERENCE_CHUNK = 4096


@dataclass(frozen=True)
class ClassificationLSTMConfig:
    """Shape and decision settings of the Classification LSTM.

    input_dim       features per step (10, ``features.N_FEATURES``)
    hidden          units per LSTM layer (100, the paper's)
    layers          LSTM layers per module (4, the paper's)
    n_classes       decision classes = mixture components (3, ``features.LABELS``)
    layer_weights   weight of each layer's final hidden state in h_t (0.4/0.2/0.2/0.2)
    theta           gate: ``predict`` gives -1 when the largest posterior is below it
    stages          1, or 2 modules in series (the paper's network model)
    gmm_covariance  "diag" (default) or "spherical" mixture covariances
    dropout         dropout between LSTM layers while training (0: none)
    """

    input_dim: int = N_FEATURES
    hidden: int = 100
    layers: int = 4
    n_classes: int = N_CLASSES
    layer_weights: tuple[float, ...] = (0.4, 0.2, 0.2, 0.2)
    theta: float = 0.5
    stages: int = 1
    gmm_covariance: str = "diag"
    dropout: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "layer_weights", tuple(float(w) for w in self.layer_weights))
        for name in ("input_dim", "hidden", "layers"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {getattr(self, name)!r}")
        if not (isinstance(self.n_classes, int) and self.n_classes >= 2):
            raise ValueError(f"n_classes must be an integer >= 2, got {self.n_classes!r}")
        if len(self.layer_weights) != self.layers:
            raise ValueError(f"layer_weights has {len(self.layer_weights)} entries, expected one per layer "
                             f"({self.layers})")
        if not all(math.isfinite(w) for w in self.layer_weights):
            raise ValueError(f"layer_weights must be finite, got {self.layer_weights}")
        if not (0.0 <= self.theta <= 1.0):
            raise ValueError(f"theta must be in [0, 1], got {self.theta!r}")
        if self.stages not in (1, 2):
            raise ValueError(f"stages must be 1 or 2, got {self.stages!r}")
        if self.gmm_covariance not in _COVARIANCE_TYPES:
            raise ValueError(f"gmm_covariance must be one of {_COVARIANCE_TYPES}, got {self.gmm_covariance!r}")
        if not (0.0 <= self.dropout < 1.0):
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout!r}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["layer_weights"] = list(self.layer_weights)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "ClassificationLSTMConfig":
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown config keys {sorted(unknown)}")
        return cls(**d)


class ClassificationLSTM(nn.Module):
    """LSTM module(s), a training head, and the Gaussian-mixture classifier of h_t.

    ``forward`` (a float tensor (N, T, input_dim) -> head logits) is for
    training. For inference use the numpy methods ``embed``,
    ``predict_proba`` and ``predict``; they run batched in
    ``torch.inference_mode`` and evaluation mode.
    """

    def __init__(self, config: ClassificationLSTMConfig | None = None):
        super().__init__()
        self.config = config = config or ClassificationLSTMConfig()
        dropout = config.dropout if config.layers > 1 else 0.0
        self.lstm = nn.LSTM(config.input_dim, config.hidden, num_layers=config.layers, batch_first=True,
                            dropout=dropout)
        self.lstm2 = (nn.LSTM(config.hidden, config.hidden, num_layers=config.layers, batch_first=True,
                              dropout=dropout) if config.stages == 2 else None)
        self.head = nn.Linear(config.hidden, config.n_classes)
        self.register_buffer("input_mean", torch.zeros(config.input_dim))
        self.register_buffer("input_std", torch.ones(config.input_dim))
        self.register_buffer("_layer_weights", torch.tensor(config.layer_weights, dtype=torch.float32),
                             persistent=False)
        self.training_summary: dict = {}
        #: Length of the training sequences (informative: the LSTM accepts any length).
        self.seq_len: int | None = None
        self._mixture: dict[str, np.ndarray] | None = None

    # -- torch side -----------------------------------------------------------------------------
    def set_input_normalization(self, mean, std) -> None:
        """Per-feature standardisation applied before the LSTM (deviations below 1e-6 become 1)."""
        mean = torch.as_tensor(np.asarray(mean, np.float32))
        std = torch.as_tensor(np.asarray(std, np.float32))
        with torch.no_grad():
            self.input_mean.copy_(mean)
            self.input_std.copy_(torch.where(std > 1e-6, std, torch.ones_like(std)))

    def embed_tensor(self, x: torch.Tensor) -> torch.Tensor:
        """h_t (N, hidden): the layer-weighted final hidden states of the last module."""
        x = (x - self.input_mean) / self.input_std
        out, (h_n, _) = self.lstm(x)
        if self.lstm2 is not None:
            _, (h_n, _) = self.lstm2(out)
        # h_n: (layers, N, hidden)
        return torch.einsum("l,lnh->nh", self._layer_weights, h_n)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.embed_tensor(x))

    # -- mixture --------------------------------------------------------------------------------
    @property
    def mixture_fitted(self) -> bool:
        return self._mixture is not None

    @property
    def mixture(self) -> dict[str, np.ndarray]:
        """Copies of the mixture's weights (K,), means (K, H), variances (K, H), component_to_class (K,)."""
        self._require_mixture()
        return {k: v.copy() for k, v in self._mixture.items() if not k.startswith("_")}

    def set_mixture(self, weights, means, variances, component_to_class, temperature: float = 1.0) -> None:
        """Install mixture parameters (as fitted, or as loaded from a file); checks shapes.

        ``temperature`` divides the components' log-densities before they are
        normalised into posteriors. In 100 dimensions the raw posteriors are
        almost always ~1 (overconfident), so theta would gate nothing; the
        temperature is fitted on the validation split (temperature scaling).
        """
        temperature = float(temperature)
        if not (math.isfinite(temperature) and temperature > 0):
            raise ValueError(f"mixture temperature must be a positive number, got {temperature!r}")
        k, h, c = self.config.n_classes, self.config.hidden, self.config.n_classes
        weights = np.array(weights, dtype=np.float64)
        means = np.array(means, dtype=np.float64)
        variances = np.array(variances, dtype=np.float64)
        mapping = np.array(component_to_class, dtype=np.int64)
        for name, arr, shape in (("weights", weights, (k,)), ("means", means, (k, h)),
                                 ("variances", variances, (k, h)), ("component_to_class", mapping, (k,))):
            if arr.shape != shape:
                raise ValueError(f"mixture {name} has shape {arr.shape}, expected {shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"mixture {name} has non-finite entries")
        if np.any(weights <= 0):
            raise ValueError("mixture weights must be > 0")
        if np.any(variances <= 0):
            raise ValueError("mixture variances must be > 0")
        if np.any((mapping < 0) | (mapping >= c)):
            raise ValueError(f"component_to_class entries must be in [0, {c}), got {mapping.tolist()}")
        inv_var = 1.0 / variances
        self._mixture = {
            "weights": weights, "means": means, "variances": variances, "component_to_class": mapping,
            "temperature": np.float64(temperature),
            # Precomputed for the log-density: log w_k - 1/2 (H log 2 pi + sum log var_k + sum mu^2/var).
            "_inv_var": inv_var,
            "_mu_inv_var": means * inv_var,
            "_const": (np.log(weights / weights.sum())
                       - 0.5 * (h * math.log(2 * math.pi) + np.log(variances).sum(1) + (means ** 2 * inv_var).sum(1))),
            "_onehot": np.eye(c)[mapping],
        }

    def fit_mixture(self, embeddings: np.ndarray, labels: np.ndarray, *, seed: int) -> None:
        """Fit the mixture on training h_t (N, hidden) with their labels (N,).

        One component per decision class: component c is a (diagonal)
        Gaussian fitted by sklearn's GaussianMixture to the h_t of class c,
        weighted by the class's share of the training data. (Unsupervised EM
        over all h_t let the majority class absorb every component on our
        imbalanced data, so that every component mapped to ``dead_end``.)
        A class absent from the training data gets the overall statistics and
        a negligible weight.
        """
        from sklearn.mixture import GaussianMixture

        cfg = self.config
        h = np.asarray(embeddings, dtype=np.float64)
        y = np.asarray(labels, dtype=np.int64)
        if h.ndim != 2 or h.shape[1] != cfg.hidden or len(y) != len(h):
            raise ValueError(f"embeddings must be (N, {cfg.hidden}) with N labels, got {h.shape} and {y.shape}")
        if len(h) < cfg.n_classes:
            raise ValueError(f"need at least {cfg.n_classes} training points for the mixture, got {len(h)}")
        means = np.empty((cfg.n_classes, cfg.hidden))
        variances = np.empty((cfg.n_classes, cfg.hidden))
        weights = np.empty(cfg.n_classes)
        overall_mean, overall_var = h.mean(0), h.var(0) + GMM_REG_COVAR
        for c in range(cfg.n_classes):
            hc = h[y == c]
            if len(hc) >= 2:
                g = GaussianMixture(n_components=1, covariance_type=cfg.gmm_covariance, reg_covar=GMM_REG_COVAR,
                                    random_state=seed).fit(hc)
                means[c] = g.means_[0]
                cov = g.covariances_[0]
                variances[c] = np.full(cfg.hidden, float(cov)) if np.ndim(cov) == 0 else cov
                weights[c] = len(hc) / len(h)
            else:
                means[c], variances[c], weights[c] = overall_mean, overall_var, 1e-3
        self.set_mixture(weights, means, variances, np.arange(cfg.n_classes))

    def fit_temperature(self, embeddings: np.ndarray, labels: np.ndarray) -> float:
        """Choose the mixture temperature minimising the NLL of held-out (h_t, label) pairs."""
        self._require_mixture()
        m = dict(self.mixture)
        y = np.asarray(labels, dtype=np.int64)
        if len(y) == 0:
            return float(m["temperature"])
        best_t, best_nll = 1.0, np.inf
        for t in np.logspace(0.0, 3.0, 61):
            self.set_mixture(m["weights"], m["means"], m["variances"], m["component_to_class"], t)
            p = self.mixture_proba(embeddings)[np.arange(len(y)), y]
            nll = float(-np.log(np.maximum(p, 1e-12)).mean())
            if nll < best_nll - 1e-12:
                best_t, best_nll = float(t), nll
        self.set_mixture(m["weights"], m["means"], m["variances"], m["component_to_class"], best_t)
        return best_t

    def _require_mixture(self) -> None:
        if self._mixture is None:
            raise RuntimeError("the Gaussian mixture is not fitted: train the model (or load a trained one) first")

    def mixture_proba(self, embeddings: np.ndarray) -> np.ndarray:
        """Class posteriors (N, n_classes) of given h_t under the mixture."""
        self._require_mixture()
        m = self._mixture
        h = np.asarray(embeddings, dtype=np.float64)
        log_p = m["_const"] - 0.5 * ((h * h) @ m["_inv_var"].T) + h @ m["_mu_inv_var"].T  # (N, K)
        log_p = log_p / m["temperature"]
        log_p -= log_p.max(axis=1, keepdims=True)
        resp = np.exp(log_p)
        resp /= resp.sum(axis=1, keepdims=True)
        return resp @ m["_onehot"]

    # -- numpy inference ------------------------------------------------------------------------
    def _as_batch(self, sequences) -> np.ndarray:
        x = np.ascontiguousarray(sequences, dtype=np.float32)
        if x.ndim != 3 or x.shape[2] != self.config.input_dim or x.shape[1] < 1:
            raise ValueError(f"sequences must have shape (N, T, {self.config.input_dim}) with T >= 1, "
                             f"got {x.shape}")
        return x

    def embed(self, sequences) -> np.ndarray:
        """h_t (N, hidden) float32 of sequences (N, T, input_dim)."""
        x = self._as_batch(sequences)
        out = np.empty((len(x), self.config.hidden), dtype=np.float32)
        was_training = self.training
        self.eval()
        try:
            with torch.inference_mode():
                for s in range(0, len(x), _INFERENCE_CHUNK):
                    out[s:s + _INFERENCE_CHUNK] = self.embed_tensor(torch.from_numpy(x[s:s + _INFERENCE_CHUNK])).numpy()
        finally:
            self.train(was_training)
        return out

    def predict_proba(self, sequences) -> np.ndarray:
        """Class posteriors (N, n_classes) from the Gaussian mixture; rows sum to 1."""
        self._require_mixture()
        return self.mixture_proba(self.embed(sequences))

    def predict(self, sequences, *, theta: float | None = None) -> np.ndarray:
        """Class labels (N,) int64; -1 where the largest posterior is below theta (config's by default)."""
        theta = self.config.theta if theta is None else float(theta)
        proba = self.predict_proba(sequences)
        labels = proba.argmax(axis=1)
        labels[proba.max(axis=1, initial=0.0) < theta] = -1
        return labels
