"""Train the Classification LSTM that ships with the package (IRPA's `screening="pretrained"`).

Generates a dataset with IRPA on random 2D scenarios from ``--seed``, trains
the default 4 x 100 model with that seed and writes
``ptm_drake/models/classification_lstm.{safetensors,json}`` plus a training
report beside them. The same seed on the same machine reproduces the model.

    python studies/train_pretrained.py            # defaults as shipped
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from ptm_drake.learning.dataset import generate_dataset
from ptm_drake.learning.io import save_model
from ptm_drake.learning.model import ClassificationLSTMConfig
from ptm_drake.learning.training import train_classification_lstm

OUT = Path(__file__).resolve().parents[1] / "ptm_drake" / "models" / "classification_lstm"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=120)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--epochs", type=int, default=15)
    ap.add_argument("--patience", type=int, default=4)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        data = generate_dataset(tmp, episodes=args.episodes, seed=args.seed, progress=True)
    print(f"dataset: {len(data)} steps, classes {data.manifest['class_counts']} ({time.perf_counter() - t0:.0f} s)")
    model, report = train_classification_lstm(
        data.sequences, data.labels, data.episode, config=ClassificationLSTMConfig(), seed=args.seed,
        epochs=args.epochs, patience=args.patience, progress=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    save_model(model, args.out)
    report["dataset"] = {k: data.manifest[k] for k in ("seed", "samples", "class_counts", "sha256")}
    report["dataset"]["episodes"] = args.episodes
    summary = {k: report[k] for k in ("epochs_run", "best_epoch", "val_accuracy_head", "val_accuracy_gmm", "val_ece",
                                      "val_fraction_below_theta", "val_per_class_recall", "mixture_temperature")}
    Path(str(args.out) + ".report.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    print(json.dumps(summary, indent=2))
    print(f"-> {args.out}.safetensors / .json / .report.json  ({time.perf_counter() - t0:.0f} s in all)")


if __name__ == "__main__":
    main()
