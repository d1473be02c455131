"""Latency of the Classification LSTM's ``predict_proba`` per screened batch.

Builds a randomly initialised model of the paper's shape (4 layers x 100
units, input dimension 10), fits its mixture on random embeddings, and times
``predict_proba`` on batches of 1, 8, 32 and 128 sequences of length 8, for
one module and for two modules in series. Prints the median and the 90th
percentile per batch (and per sequence). Torch's thread count is left as it
is (``--threads`` sets it).

    python -m benchmarks.screening_latency
    python -m benchmarks.screening_latency --repeats 500 --threads 1
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from ptm_drake.learning.model import ClassificationLSTM, ClassificationLSTMConfig


def make_model(stages: int, seed: int = 0) -> ClassificationLSTM:
    rng = np.random.default_rng(seed)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = ClassificationLSTM(ClassificationLSTMConfig(stages=stages))
    h = model.embed(rng.normal(size=(256, 8, 10)).astype(np.float32))
    model.fit_mixture(h, rng.integers(0, model.config.n_classes, len(h)), seed=seed)
    return model.eval()


def time_batches(model, batch: int, seq_len: int, repeats: int, rng) -> np.ndarray:
    x = rng.normal(size=(batch, seq_len, model.config.input_dim)).astype(np.float32)
    for _ in range(5):
        model.predict_proba(x)
    out = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter()
        model.predict_proba(x)
        out[i] = time.perf_counter() - t0
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=200)
    ap.add_argument("--seq-len", type=int, default=8)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 8, 32, 128])
    ap.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: leave alone)")
    args = ap.parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    print(f"predict_proba latency, 4 x 100 LSTM, seq_len {args.seq_len}, torch threads {torch.get_num_threads()}, "
          f"{args.repeats} repeats")
    print(f"{'stages':>6} {'batch':>6} {'median ms':>10} {'p90 ms':>8} {'median us/seq':>14}")
    for stages in (1, 2):
        model = make_model(stages)
        for batch in args.batches:
            t = time_batches(model, batch, args.seq_len, args.repeats, rng) * 1e3
            med, p90 = np.median(t), np.percentile(t, 90)
            print(f"{stages:>6} {batch:>6} {med:>10.3f} {p90:>8.3f} {med * 1e3 / batch:>14.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
