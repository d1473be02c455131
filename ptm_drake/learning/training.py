"""Training of the Classification LSTM, with a validation split by planning run.

``train_classification_lstm`` takes plain arrays (sequences (N, T, 10),
labels (N,), episode (N,)), so it does not depend on the dataset files:

1. Episodes (planning runs) are split into training and validation sets, so
   no run contributes to both.
2. The LSTM and its linear head are trained with Adam on a cross-entropy
   weighted by inverse class frequency (of the training split), with
   gradient-norm clipping at 1, early stopping on the validation loss, and the
   weights of the best epoch restored.
3. The Gaussian mixture is fitted on the training h_t (model.fit_mixture).
4. The report gives the losses per epoch, the best epoch, the validation
   accuracy of the head and of the mixture classifier, per-class recall, the
   expected calibration error (10 equal-width bins of the top posterior) of
   the mixture's posteriors and the fraction of validation samples below theta.

Seeding: the split and the shuffling come from ``numpy.random.default_rng(seed)``;
weight initialisation (and dropout) run inside ``torch.random.fork_rng()``
with ``torch.manual_seed(seed)``, so the caller's global torch state is left as
it was. The same seed gives bit-identical weights on the same machine and
torch thread count (CPU).
"""

from __future__ import annotations

import logging
import math

import numpy as np
from tqdm import tqdm

from ptm_drake.learning import require_torch
from ptm_drake.learning.features import LABELS

torch = require_torch("training the Classification LSTM")
from torch.nn import functional as F  # noqa: E402

from ptm_drake.learning.model import ClassificationLSTM, ClassificationLSTMConfig  # noqa: E402

log = logging.getLogger(__name__)

__all__ = ["train_classification_lstm", "split_by_episode", "expected_calibration_error", "SUMMARY_KEYS"]

#: Report entries copied into the saved model's JSON.
SUMMARY_KEYS = (
    "seed", "epochs_run", "best_epoch", "stopped_early", "n_train", "n_val", "n_train_episodes",
    "n_val_episodes", "best_val_loss", "val_accuracy_head", "val_accuracy_gmm", "val_accuracy_gmm_gated",
    "val_per_class_recall", "val_ece", "val_fraction_below_theta",
)
_EVAL_CHUNK = 4096


def split_by_episode(episode: np.ndarray, val_split: float, rng: np.random.Generator):
    """Boolean masks (train, val): a random ``val_split`` share of the episodes (at least one) is held out."""
    episodes = np.unique(episode)
    if len(episodes) < 2:
        raise ValueError(f"need samples from at least 2 episodes for a validation split, got {len(episodes)}")
    n_val = min(len(episodes) - 1, max(1, round(val_split * len(episodes))))
    val_eps = rng.permutation(episodes)[:n_val]
    val = np.isin(episode, val_eps)
    return ~val, val


def expected_calibration_error(proba: np.ndarray, labels: np.ndarray, n_bins: int = 10):
    """Top-label ECE over ``n_bins`` equal-width confidence bins, and the per-bin table."""
    conf = proba.max(axis=1)
    correct = proba.argmax(axis=1) == labels
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    which = np.clip(np.searchsorted(edges, conf, side="left") - 1, 0, n_bins - 1)  # bins (lo, hi], first [0, hi]
    ece, table = 0.0, []
    for b in range(n_bins):
        sel = which == b
        n = int(sel.sum())
        acc = float(correct[sel].mean()) if n else None
        mean_conf = float(conf[sel].mean()) if n else None
        if n:
            ece += n / len(conf) * abs(acc - mean_conf)
        table.append({"lo": float(edges[b]), "hi": float(edges[b + 1]), "count": n, "accuracy": acc,
                      "confidence": mean_conf})
    return float(ece), table


def _check_arrays(sequences, labels, episode, config: ClassificationLSTMConfig):
    x = np.ascontiguousarray(sequences, dtype=np.float32)
    y = np.asarray(labels)
    ep = np.asarray(episode)
    if x.ndim != 3 or x.shape[2] != config.input_dim or x.shape[1] < 1:
        raise ValueError(f"sequences must have shape (N, T, {config.input_dim}), got {x.shape}")
    if y.shape != (len(x),) or ep.shape != (len(x),):
        raise ValueError(f"labels and episode must have shape ({len(x)},), got {y.shape} and {ep.shape}")
    if not np.issubdtype(y.dtype, np.integer):
        raise ValueError(f"labels must be integers, got dtype {y.dtype}")
    if len(y) and (y.min() < 0 or y.max() >= config.n_classes):
        raise ValueError(f"labels must be in [0, {config.n_classes}), got range [{y.min()}, {y.max()}]")
    if not np.all(np.isfinite(x)):
        raise ValueError("sequences contain non-finite values")
    return x, y.astype(np.int64), ep


def _weighted_loss(model, x: torch.Tensor, y: torch.Tensor, class_weight: torch.Tensor):
    """(sum of w_y * nll, sum of w_y) over the batch, so that chunks can be pooled."""
    loss_sum = F.cross_entropy(model(x), y, weight=class_weight, reduction="sum")
    return loss_sum, class_weight[y].sum()


def _eval_loss_and_logits(model, x: np.ndarray, y: np.ndarray, class_weight: torch.Tensor):
    model.eval()
    total, wsum, logits = 0.0, 0.0, []
    with torch.inference_mode():
        for s in range(0, len(x), _EVAL_CHUNK):
            xb = torch.from_numpy(x[s:s + _EVAL_CHUNK])
            yb = torch.from_numpy(y[s:s + _EVAL_CHUNK])
            out = model(xb)
            total += float(F.cross_entropy(out, yb, weight=class_weight, reduction="sum"))
            wsum += float(class_weight[yb].sum())
            logits.append(out.numpy())
    return total / wsum if wsum > 0 else math.nan, np.concatenate(logits) if logits else np.empty((0, 0))


def train_classification_lstm(sequences, labels, episode, *, config: ClassificationLSTMConfig | None = None,
                              seed: int, epochs: int = 30, patience: int = 5, val_split: float = 0.2,
                              batch_size: int = 256, lr: float = 1e-3, progress: bool = True,
                              class_names: tuple[str, ...] = LABELS):
    """Train a ClassificationLSTM; returns (model, report dict). See the module docstring."""
    config = config or ClassificationLSTMConfig()
    if not (isinstance(epochs, int) and epochs >= 1):
        raise ValueError(f"epochs must be an integer >= 1, got {epochs!r}")
    if not (isinstance(patience, int) and patience >= 1):
        raise ValueError(f"patience must be an integer >= 1, got {patience!r}")
    if not (0.0 < val_split < 1.0):
        raise ValueError(f"val_split must be in (0, 1), got {val_split!r}")
    if not (isinstance(batch_size, int) and batch_size >= 1):
        raise ValueError(f"batch_size must be an integer >= 1, got {batch_size!r}")
    if not (math.isfinite(lr) and lr > 0):
        raise ValueError(f"lr must be > 0, got {lr!r}")
    if len(class_names) != config.n_classes:
        raise ValueError(f"{len(class_names)} class names for {config.n_classes} classes")
    x, y, ep = _check_arrays(sequences, labels, episode, config)

    rng = np.random.default_rng(seed)
    train_mask, val_mask = split_by_episode(ep, val_split, rng)
    x_tr, y_tr, x_va, y_va = x[train_mask], y[train_mask], x[val_mask], y[val_mask]
    if len(x_tr) < config.n_classes:
        raise ValueError(f"the training split has {len(x_tr)} samples; need at least {config.n_classes}")
    counts = np.bincount(y_tr, minlength=config.n_classes)
    weight = np.where(counts > 0, len(y_tr) / (config.n_classes * np.maximum(counts, 1)), 0.0)
    class_weight = torch.tensor(weight, dtype=torch.float32)
    y_tr_t = torch.from_numpy(y_tr)

    train_losses, val_losses = [], []
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = ClassificationLSTM(config)
        flat = x_tr.reshape(-1, config.input_dim)
        model.set_input_normalization(flat.mean(0), flat.std(0))
        optimizer = torch.optim.Adam(model.parameters(), lr=lr)
        initial_train_loss, _ = _eval_loss_and_logits(model, x_tr, y_tr, class_weight)
        initial_val_loss, _ = _eval_loss_and_logits(model, x_va, y_va, class_weight)
        best_loss, best_epoch, best_state, bad = initial_val_loss, 0, None, 0
        bar = tqdm(range(1, epochs + 1), desc="train", unit="epoch", disable=not progress, leave=False)
        for epoch in bar:
            model.train()
            perm = rng.permutation(len(x_tr))
            total, wsum = 0.0, 0.0
            for s in range(0, len(perm), batch_size):
                idx = perm[s:s + batch_size]
                loss_sum, w = _weighted_loss(model, torch.from_numpy(x_tr[idx]), y_tr_t[idx], class_weight)
                optimizer.zero_grad(set_to_none=True)
                (loss_sum / w).backward()
                torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
                optimizer.step()
                total += float(loss_sum.detach())
                wsum += float(w)
            train_losses.append(total / wsum)
            val_loss, _ = _eval_loss_and_logits(model, x_va, y_va, class_weight)
            val_losses.append(val_loss)
            bar.set_postfix(train=f"{train_losses[-1]:.4f}", val=f"{val_loss:.4f}")
            log.debug("epoch %d: train loss %.4f, validation loss %.4f", epoch, train_losses[-1], val_loss)
            if val_loss < best_loss:
                best_loss, best_epoch, bad = val_loss, epoch, 0
                best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
            else:
                bad += 1
                if bad >= patience:
                    break
        bar.close()
    if best_state is not None:
        model.load_state_dict(best_state)
    model.eval()
    model.seq_len = int(x.shape[1])

    model.fit_mixture(model.embed(x_tr), y_tr, seed=seed)
    temperature = model.fit_temperature(model.embed(x_va), y_va) if len(y_va) else 1.0
    _, logits = _eval_loss_and_logits(model, x_va, y_va, class_weight)
    proba = model.predict_proba(x_va)
    pred = proba.argmax(axis=1)
    gated = proba.max(axis=1) >= config.theta
    ece, bins = expected_calibration_error(proba, y_va)
    recall = {name: (float((pred[y_va == c] == c).mean()) if (y_va == c).any() else None)
              for c, name in enumerate(class_names)}
    head_recall = {name: (float((logits.argmax(1)[y_va == c] == c).mean()) if (y_va == c).any() else None)
                   for c, name in enumerate(class_names)}
    report = {
        "seed": seed, "config": config.to_dict(), "seq_len": int(x.shape[1]), "class_names": list(class_names),
        "epochs": epochs, "patience": patience, "val_split": val_split, "batch_size": batch_size, "lr": lr,
        "epochs_run": len(train_losses), "best_epoch": best_epoch, "mixture_temperature": temperature,
        "stopped_early": len(train_losses) < epochs,
        "n_train": int(len(x_tr)), "n_val": int(len(x_va)),
        "n_train_episodes": int(len(np.unique(ep[train_mask]))),
        "n_val_episodes": int(len(np.unique(ep[val_mask]))),
        "train_class_counts": {name: int(n) for name, n in zip(class_names, counts)},
        "val_class_counts": {name: int(n) for name, n in
                             zip(class_names, np.bincount(y_va, minlength=config.n_classes))},
        "class_weights": [float(w) for w in weight],
        "initial_train_loss": initial_train_loss, "initial_val_loss": initial_val_loss,
        "train_loss": train_losses, "val_loss": val_losses, "best_val_loss": best_loss,
        "val_accuracy_head": float((logits.argmax(1) == y_va).mean()),
        "val_per_class_recall_head": head_recall,
        "val_accuracy_gmm": float((pred == y_va).mean()),
        "val_accuracy_gmm_gated": float((pred[gated] == y_va[gated]).mean()) if gated.any() else None,
        "val_per_class_recall": recall,
        "val_ece": ece, "val_calibration_bins": bins,
        "val_fraction_below_theta": float((~gated).mean()),
        "gmm_component_to_class": model.mixture["component_to_class"].tolist(),
    }
    model.training_summary = {k: report[k] for k in SUMMARY_KEYS}
    return model, report
