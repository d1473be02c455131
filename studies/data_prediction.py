"""The paper's data-prediction experiment (Fig. 14): per-time-step node expansion
predicted by IRPA's Classification LSTM, DW-RRT's weight map and BP-RRT*'s BP
network, with 100, 150 and 200 training samples.

Protocol (our reading; the paper gives only dt = 0.1 s, the LSTM shape, the
sample counts and "error = predicted minus actual node expansion per time
step"):

* **Episode.** One run of a planner (its default options, seeded with the
  scenario seed) on ``random_scenario(scenario_seed)`` (2D), stopped after
  ``--max-iterations`` iterations (an iteration limit, not a time limit, so
  runs are deterministic on any machine).
* **Time step.** A window of ``--window`` W planner iterations (default 10):
  step s holds iterations sW+1 .. (s+1)W. Not the paper's 0.1 s: our runs
  take tens of milliseconds, so a 0.1 s clock would put most episodes in one
  step, and a clock makes the steps depend on the machine's load. The
  **actual** value of a step is the number of nodes the planner added to its
  tree in it; over an episode the steps sum to the expanded nodes minus the
  root. (DW-RRT adds the goal as a node on a successful goal connection; it is
  counted in the step of that final iteration.)
* **Training samples** = training episodes, n in ``--train-sizes`` (100, 150,
  200): the first n of max(n) scenario seeds drawn from ``--seed``, so the
  sets are nested. **Held-out** episodes: ``--heldout`` (30) scenario seeds
  from a separate stream, disjoint from the training seeds, the same for
  every n. Each planner runs on its own episodes (the same scenario seeds).
* **What is predicted.** Every method predicts, per step, the nodes the
  step's *decided* extension attempts will add, from information available
  when they are proposed (before their collision checks):

  - IRPA: the Classification LSTM (``ClassificationLSTMConfig()`` defaults:
    4 x 100, layer weights 0.4/0.2/0.2/0.2, seq_len 8, input dimension 10)
    trained with ``train_classification_lstm`` on the n training episodes'
    expansion steps, recorded and labelled exactly as ``generate_dataset``
    does (``ExpansionRecorder``; unsolved runs give no labels). Predicted
    nodes of a step = sum over its recorded candidates of the posterior of a
    valid move, P(toward_goal) + P(dead_end).
  - DW-RRT: the maximum cell weight w_max of each attempted edge, read where
    the planner computes it; P(valid | w_max) is a logistic regression
    (sklearn) fitted on the checked edges of the n training episodes.
    Predicted nodes = sum of P(valid | w_max) over the step's checked edges.
  - BP-RRT*: its BP network's reading: stage features -> the stage's
    valid-expansion rate. The network (one tanh layer of the planner's
    ``mlp_hidden`` = 8 units; sklearn ``MLPRegressor``, output clipped to
    [0, 1]) is refitted on the (stage features, observed rate) pairs of the n
    training episodes' complete stages; predicted nodes of a step = sum over
    its attempts of the predicted rate of the attempt's stage. (The planner's
    own online network, fitted on the current run's past stages only, does
    not depend on n; its MAE is reported as a note.)

  **Consistency of "decided attempts".** Moves a planner rejects without a
  collision check, because it already knows they fail (IRPA's gating,
  barrier marks and end points inside an extended area; DW-RRT's
  pre-rejected edges), add no node and are predicted as 0 by every method:
  that is the planner's decision, not a prediction. So DW-RRT's logistic
  regression is fitted on, and applied to, checked edges only (pre-rejected
  edges keep their w_max in the recording). IRPA's safety-circle-certified
  moves are decided without a check too, but they *add* a node, so the LSTM
  predicts them like any other candidate.
* **Metrics** per (method, n), over all held-out steps pooled: error
  e = Pre - Act per step; MAE, the std of |e|, the IQR of e, the mean
  (signed) e and its std; NMAE = MAE / mean actual per step (the planners
  expand at different rates per step, so raw MAE also measures the
  planner: we add NMAE to compare the predictors; this is our addition to the
  protocol). The evaluation function of the notes,
  J = w1 L_path + w2 C_collisions + w3 T_exec + w4 E_pred, w = 0.25 each,
  with each term divided by its mean over the three methods at that n
  (so J is dimensionless and 1 is "average"): L_path = mean path length of
  the solved held-out episodes; C_collisions = mean failed extension
  collision checks per held-out episode (goal-connection and RRT*
  choose-parent checks are not counted); T_exec = mean wall time of the
  method's prediction per step in ms (the model evaluated on the step's
  inputs: the LSTM on the step's candidate sequences, torch; the logistic and
  the MLP in numpy from their fitted coefficients), over all steps including
  empty ones; E_pred = MAE. L_path and C_collisions do not depend on n (the
  held-out runs are the same); only T_exec and E_pred do.

Reading the result: each method predicts *its own planner's* steps. IRPA's
gating and safety circles leave few candidates at the motion decision and
nearly all of them valid (C_collisions is about 1 per run), so its per-step
counts are small and mostly certain; its low MAE is partly that. NMAE
compares the predictors on a common scale.

Runtime with the defaults on this machine (2 cores, shared): 2 to 2.3
minutes, of which the 690 planner runs take about 1.5 and the three LSTM
trainings (``--epochs`` 8, patience 3, batch 256) about 0.6. Torch runs on
one thread (``--threads``): two threads contending with other jobs made an
epoch about 4x slower.

Outputs (``--out``, default results/data_prediction): ``per_step.csv``
(method, n, episode, step, actual, predicted), ``summary.csv`` and
``summary.md`` (the table), ``fig14.png`` (per n, predicted versus actual per
step on one held-out episode per method; and the per-step error distributions).

Run: ``python studies/data_prediction.py [--train-sizes 100,150,200]
[--heldout 30] [--window 10] [--seed 0] [--epochs 8] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import csv
import math
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from ptm_drake.learning.dataset import ExpansionRecorder, random_scenario  # noqa: E402
from ptm_drake.learning.features import N_FEATURES  # noqa: E402
from ptm_drake.planners import BPRRTStar, DWRRT, IRPA, IRPAOptions  # noqa: E402
from ptm_drake.problem import IterationLimit  # noqa: E402
from ptm_drake.scenario import build_problem  # noqa: E402

METHODS = ("irpa", "dw_rrt", "bp_rrt_star")
DISPLAY = {"irpa": "IRPA", "dw_rrt": "DW-RRT", "bp_rrt_star": "BP-RRT*"}
PREDICTOR = {"irpa": "Classification LSTM", "dw_rrt": "weight map + logistic", "bp_rrt_star": "BP network"}
COLORS = {"irpa": "tab:red", "dw_rrt": "tab:blue", "bp_rrt_star": "tab:green"}
J_WEIGHTS = (0.25, 0.25, 0.25, 0.25)
J_TERMS = ("path_length", "collisions", "t_exec_ms", "mae")
PER_STEP_FIELDS = ("method", "n", "episode", "step", "actual", "predicted")
SUMMARY_FIELDS = ("method", "n", "fit_pairs", "fit_s", "heldout_episodes", "heldout_solved", "heldout_steps",
                  "mean_actual", "mean_predicted", "mae", "abs_err_std", "err_iqr", "mean_err", "err_std", "nmae",
                  "path_length", "collisions", "t_exec_ms", "J", "fit_note")
SEED_MAX = 2**31 - 1


# ---------------------------------------------------------------------------------------------
# Recording: one episode per planner run
# ---------------------------------------------------------------------------------------------

class IRPAStepRecorder(ExpansionRecorder):
    """ExpansionRecorder that also keeps every candidate's validity and iteration,
    solved or not (the labels still exist only for solved runs)."""

    def begin(self, problem) -> None:
        super().begin(problem)
        self.sequences, self.labels, self.iterations = [], [], []
        self.steps: list[tuple[np.ndarray, bool, int]] = []

    def candidate(self, sequence, i_near: int, i_new: int, iteration: int) -> None:
        super().candidate(sequence, i_near, i_new, iteration)
        self.steps.append((sequence, i_new >= 0, int(iteration)))


class DWRRTRecorder:
    """Every DW-RRT extension decision: (iteration, w_max, checked, valid)."""

    def begin(self, problem) -> None:
        self.attempts: list[tuple[int, float, bool, bool]] = []

    def attempt(self, iteration: int, w_max: float, checked: bool, valid: bool) -> None:
        self.attempts.append((int(iteration), float(w_max), bool(checked), bool(valid)))


class BPRRTStarRecorder:
    """BP-RRT*'s stages (first iteration, features, online prediction, size) and attempts."""

    def begin(self, problem) -> None:
        self.stages: list[tuple[int, np.ndarray, float, int]] = []
        self.attempts: list[tuple[int, bool]] = []

    def stage(self, iteration: int, features, predicted_rate: float, size: int) -> None:
        self.stages.append((int(iteration), np.array(features, float), float(predicted_rate), int(size)))

    def attempt(self, iteration: int, valid: bool) -> None:
        self.attempts.append((int(iteration), bool(valid)))


@dataclass
class Episode:
    """One planner run, reduced to its decided attempts.

    ``iteration`` (M,) is the 1-based planner iteration of each decided attempt,
    ``added`` (M,) whether it added a node; ``extra_nodes`` are nodes added
    otherwise (DW-RRT's goal node), all in the final iteration. ``data`` holds
    the method's per-attempt prediction inputs.
    """

    method: str
    index: int
    scenario_seed: int
    success: bool
    path_length: float
    expanded_nodes: int
    iterations: int
    failed_checks: int
    iteration: np.ndarray
    added: np.ndarray
    extra_nodes: int
    data: dict = field(default_factory=dict)

    def n_steps(self, window: int) -> int:
        return math.ceil(self.iterations / window)

    def step_of(self, window: int) -> np.ndarray:
        """Step index (M,) of every attempt."""
        return (self.iteration - 1) // window

    def actual(self, window: int) -> np.ndarray:
        """Nodes added per step (n_steps,)."""
        counts = np.bincount(self.step_of(window)[self.added], minlength=self.n_steps(window)).astype(float)
        if self.extra_nodes:
            counts[(self.iterations - 1) // window] += self.extra_nodes
        return counts


def run_episode(method: str, scenario_seed: int, index: int, *, max_iterations: int) -> Episode:
    """Run ``method`` with its defaults on random_scenario(scenario_seed), recording its attempts."""
    problem = build_problem(random_scenario(int(scenario_seed)))
    rng = np.random.default_rng(int(scenario_seed))
    if method == "irpa":
        rec = IRPAStepRecorder()
        # The paper's gated tree alone: the escape's CONNECT steps and goal tree add nodes
        # that are no recorded expansion step, and this study predicts those steps.
        planner = IRPA(rng=rng, options=IRPAOptions(escape="off"), recorder=rec)
    elif method == "dw_rrt":
        rec = DWRRTRecorder()
        planner = DWRRT(rng=rng, recorder=rec)
    elif method == "bp_rrt_star":
        rec = BPRRTStarRecorder()
        planner = BPRRTStar(rng=rng, recorder=rec)
    else:
        raise ValueError(f"unknown method {method!r} (known: {', '.join(METHODS)})")
    rec.begin(problem)  # the planner calls it again; this covers runs that stop before it does
    result = planner.solve(problem, IterationLimit(max_iterations))
    data: dict = {}
    if method == "irpa":
        steps = rec.steps
        iteration = np.array([s[2] for s in steps], dtype=np.int64)
        added = np.array([s[1] for s in steps], dtype=bool)
        data["sequences"] = (np.stack([s[0] for s in steps]).astype(np.float32) if steps
                             else np.zeros((0, rec.seq_len, N_FEATURES), np.float32))
        data["labels"] = np.asarray(rec.labels, dtype=np.int64) if rec.solved else None
        failed = int((~added).sum())  # recorded failures are the candidates that failed their check
    elif method == "dw_rrt":
        a = rec.attempts
        iteration = np.array([x[0] for x in a], dtype=np.int64)
        data["w_max"] = np.array([x[1] for x in a], dtype=float)
        data["checked"] = np.array([x[2] for x in a], dtype=bool)
        added = np.array([x[3] for x in a], dtype=bool)
        failed = int((data["checked"] & ~added).sum())
    else:
        a = rec.attempts
        iteration = np.array([x[0] for x in a], dtype=np.int64)
        added = np.array([x[1] for x in a], dtype=bool)
        st = rec.stages
        starts = np.array([s[0] for s in st], dtype=np.int64)
        data["stage_start"] = starts
        data["stage_features"] = np.stack([s[1] for s in st]) if st else np.zeros((0, 5))
        data["stage_online"] = np.array([s[2] for s in st], dtype=float)
        data["stage_size"] = np.array([s[3] for s in st], dtype=np.int64)
        data["stage_of_attempt"] = np.searchsorted(starts, iteration, side="right") - 1
        failed = int((~added).sum())
    extra = int(result.expanded_nodes) - 1 - int(added.sum())
    allowed = (0, 1) if (method in ("dw_rrt", "irpa") and result.success) else (0,)  # the goal joins the tree
    if extra not in allowed:
        raise RuntimeError(f"{method} on seed {scenario_seed}: {result.expanded_nodes} nodes but "
                           f"{int(added.sum())} recorded additions")
    return Episode(method, index, int(scenario_seed), bool(result.success),
                   float(result.path_length) if result.success else float("nan"),
                   int(result.expanded_nodes), int(result.iterations), failed, iteration, added, extra, data)


def draw_seeds(seed: int, n_train: int, n_heldout: int) -> tuple[np.ndarray, np.ndarray]:
    """Training scenario seeds (nested prefixes serve every n) and disjoint held-out seeds."""
    train = np.random.default_rng(seed).integers(0, SEED_MAX, size=n_train)
    rng = np.random.default_rng([seed, 1])
    heldout: list[int] = []
    used = set(train.tolist())
    while len(heldout) < n_heldout:
        s = int(rng.integers(0, SEED_MAX))
        if s not in used:
            used.add(s)
            heldout.append(s)
    return train, np.array(heldout, dtype=np.int64)


# ---------------------------------------------------------------------------------------------
# Predictors: fit on training episodes, predict per step of a held-out episode
# ---------------------------------------------------------------------------------------------

class IRPAPredictor:
    """Classification LSTM: sum of P(toward_goal) + P(dead_end) over the step's candidates."""

    def __init__(self, train: list[Episode], *, seed: int, epochs: int, patience: int = 3,
                 batch_size: int = 256, progress: bool = False):
        from ptm_drake.learning.training import train_classification_lstm

        solved = [e for e in train if e.data["labels"] is not None and len(e.data["labels"])]
        if len(solved) < 2:
            raise ValueError(f"need at least 2 solved IRPA training episodes with samples, got {len(solved)}")
        x = np.concatenate([e.data["sequences"] for e in solved])
        y = np.concatenate([e.data["labels"] for e in solved])
        ep = np.concatenate([np.full(len(e.data["labels"]), e.index) for e in solved])
        self.fit_pairs = int(len(y))
        self.model, self.report = train_classification_lstm(
            x, y, ep, seed=seed, epochs=epochs, patience=patience, batch_size=batch_size, progress=progress)
        r = self.report
        self.note = (f"LSTM epochs {r['epochs_run']}/{epochs} (best {r['best_epoch']}), "
                     f"val accuracy {r['val_accuracy_gmm']:.3f}, temperature {r['mixture_temperature']:.3g}")

    def predict(self, ep: Episode, window: int) -> tuple[np.ndarray, np.ndarray]:
        steps = ep.step_of(window)
        pred = np.zeros(ep.n_steps(window))
        times = np.zeros(ep.n_steps(window))
        seqs = ep.data["sequences"]
        for s in range(len(pred)):
            idx = np.nonzero(steps == s)[0]
            t0 = time.perf_counter()
            if idx.size:
                p = self.model.predict_proba(seqs[idx])
                pred[s] = float(p[:, 0].sum() + p[:, 1].sum())
            times[s] = time.perf_counter() - t0
        return pred, times


class DWRRTPredictor:
    """P(valid | w_max) by logistic regression; sum over the step's checked edges."""

    def __init__(self, train: list[Episode], *, seed: int):
        from sklearn.linear_model import LogisticRegression

        w = np.concatenate([e.data["w_max"][e.data["checked"]] for e in train])
        y = np.concatenate([e.added[e.data["checked"]] for e in train])
        self.fit_pairs = int(len(y))
        if len(y) == 0:
            raise ValueError("no checked DW-RRT edges in the training episodes")
        if y.all() or not y.any():  # one class only: a constant probability
            self.coef, self.intercept = 0.0, (30.0 if y.all() else -30.0)
        else:
            lr = LogisticRegression(C=1.0, random_state=seed).fit(w[:, None], y)
            self.coef, self.intercept = float(lr.coef_[0, 0]), float(lr.intercept_[0])
        self.note = f"P(valid) = sigmoid({self.coef:.3f} w_max {self.intercept:+.3f})"

    def proba(self, w: np.ndarray) -> np.ndarray:
        return 1.0 / (1.0 + np.exp(-(self.coef * w + self.intercept)))

    def predict(self, ep: Episode, window: int) -> tuple[np.ndarray, np.ndarray]:
        steps = ep.step_of(window)
        checked = ep.data["checked"]
        w_max = ep.data["w_max"]
        pred = np.zeros(ep.n_steps(window))
        times = np.zeros(ep.n_steps(window))
        for s in range(len(pred)):
            t0 = time.perf_counter()
            sel = (steps == s) & checked
            if sel.any():
                pred[s] = float(self.proba(w_max[sel]).sum())
            times[s] = time.perf_counter() - t0
        return pred, times


def stage_pairs(ep: Episode) -> tuple[np.ndarray, np.ndarray]:
    """(features, observed valid-expansion rate) of an episode's complete stages."""
    d = ep.data
    k = len(d["stage_start"])
    if k == 0:
        return np.zeros((0, 5)), np.zeros(0)
    attempts = np.bincount(d["stage_of_attempt"], minlength=k)
    valid = np.bincount(d["stage_of_attempt"], weights=ep.added.astype(float), minlength=k)
    done = (attempts == d["stage_size"]) & (attempts > 0)
    return d["stage_features"][done], valid[done] / np.maximum(attempts[done], 1)


class BPRRTStarPredictor:
    """The BP network refitted on training stages: predicted rate x the step's attempts."""

    def __init__(self, train: list[Episode], *, seed: int, hidden: int = 8):
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.neural_network import MLPRegressor

        pairs = [stage_pairs(e) for e in train]
        x = np.concatenate([p[0] for p in pairs])
        y = np.concatenate([p[1] for p in pairs])
        self.fit_pairs = int(len(y))
        if len(y) < 2:
            raise ValueError(f"need at least 2 complete BP-RRT* stages in the training episodes, got {len(y)}")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            mlp = MLPRegressor(hidden_layer_sizes=(hidden,), activation="tanh", solver="lbfgs", alpha=1e-3,
                               max_iter=2000, random_state=seed).fit(x, y)
        self.w1, self.w2 = mlp.coefs_
        self.b1, self.b2 = mlp.intercepts_
        self.note = f"MLP 5-{hidden}-1 on {len(y)} stages, training MAE {float(np.abs(self.rate(x) - y).mean()):.3f}"

    def rate(self, features: np.ndarray) -> np.ndarray:
        h = np.tanh(features @ self.w1 + self.b1)
        return np.clip((h @ self.w2 + self.b2).ravel(), 0.0, 1.0)

    def predict(self, ep: Episode, window: int) -> tuple[np.ndarray, np.ndarray]:
        steps = ep.step_of(window)
        stage = ep.data["stage_of_attempt"]
        feats = ep.data["stage_features"]
        pred = np.zeros(ep.n_steps(window))
        times = np.zeros(ep.n_steps(window))
        for s in range(len(pred)):
            t0 = time.perf_counter()
            st = stage[steps == s]
            if st.size:
                ids, counts = np.unique(st, return_counts=True)
                pred[s] = float(self.rate(feats[ids]) @ counts)
            times[s] = time.perf_counter() - t0
        return pred, times


def online_bp_prediction(ep: Episode, window: int) -> np.ndarray:
    """Per-step prediction from the planner's own online BP network (the note in summary.md)."""
    pred = np.zeros(ep.n_steps(window))
    if len(ep.iteration):
        np.add.at(pred, ep.step_of(window), ep.data["stage_online"][ep.data["stage_of_attempt"]])
    return pred


def fit_predictor(method: str, train: list[Episode], *, seed: int, epochs: int, progress: bool = False):
    if method == "irpa":
        return IRPAPredictor(train, seed=seed, epochs=epochs, progress=progress)
    if method == "dw_rrt":
        return DWRRTPredictor(train, seed=seed)
    if method == "bp_rrt_star":
        return BPRRTStarPredictor(train, seed=seed)
    raise ValueError(f"unknown method {method!r}")


# ---------------------------------------------------------------------------------------------
# Metrics and J
# ---------------------------------------------------------------------------------------------

def error_stats(actual: np.ndarray, predicted: np.ndarray) -> dict:
    e = predicted - actual
    if e.size == 0:
        nan = float("nan")
        return dict(mae=nan, abs_err_std=nan, err_iqr=nan, mean_err=nan, err_std=nan, nmae=nan,
                    mean_actual=nan, mean_predicted=nan)
    q1, q3 = np.percentile(e, [25, 75])
    mae = float(np.abs(e).mean())
    mean_actual = float(actual.mean())
    return dict(mae=mae, abs_err_std=float(np.abs(e).std()), err_iqr=float(q3 - q1), mean_err=float(e.mean()),
                err_std=float(e.std()), nmae=mae / mean_actual if mean_actual > 0 else float("nan"),
                mean_actual=mean_actual, mean_predicted=float(predicted.mean()))


def evaluate(method: str, n: int, predictor, heldout: list[Episode], window: int) -> tuple[dict, list[dict]]:
    """Predict every held-out episode; the summary row (without J) and the per-step rows."""
    rows, acts, preds, times = [], [], [], []
    for ep in heldout:
        act = ep.actual(window)
        pred, t = predictor.predict(ep, window)
        acts.append(act)
        preds.append(pred)
        times.append(t)
        rows += [{"method": method, "n": n, "episode": ep.index, "step": s, "actual": int(a), "predicted": float(p)}
                 for s, (a, p) in enumerate(zip(act, pred))]
    act = np.concatenate(acts) if acts else np.zeros(0)
    pred = np.concatenate(preds) if preds else np.zeros(0)
    t = np.concatenate(times) if times else np.zeros(0)
    lengths = [ep.path_length for ep in heldout if ep.success]
    row = {"method": method, "n": n, "fit_pairs": predictor.fit_pairs, "fit_note": predictor.note,
           "heldout_episodes": len(heldout), "heldout_solved": len(lengths), "heldout_steps": int(act.size), **error_stats(act, pred),
           "path_length": float(np.mean(lengths)) if lengths else float("nan"),
           "collisions": float(np.mean([ep.failed_checks for ep in heldout])) if heldout else float("nan"),
           "t_exec_ms": 1e3 * float(t.mean()) if t.size else float("nan")}
    return row, rows


def add_j(rows: list[dict]) -> None:
    """J per row: sum of w_k term_k / mean of term_k over the methods at the same n."""
    for n in sorted({r["n"] for r in rows}):
        mine = [r for r in rows if r["n"] == n]
        means = {k: float(np.nanmean([r[k] for r in mine])) for k in J_TERMS}
        for r in mine:
            r["J"] = float(sum(w * r[k] / means[k] if means[k] > 0 else 0.0 for w, k in zip(J_WEIGHTS, J_TERMS)))


# ---------------------------------------------------------------------------------------------
# Outputs
# ---------------------------------------------------------------------------------------------

def write_csv(path: Path, rows: list[dict], fields) -> None:
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(fields), extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def make_table(rows: list[dict], args, online_mae: dict[int, float]) -> str:
    lines = [
        f"# Data prediction (Fig. 14): per-step node expansion, {args.heldout} held-out episodes, "
        f"window W = {args.window} iterations",
        "",
        "Error e = predicted - actual nodes added per step, pooled over the held-out steps. "
        "MAE, std of |e|, IQR of e, mean e; NMAE = MAE / mean actual nodes per step. "
        "J = 0.25 (L_path + C_coll + T_exec + MAE), each term divided by its mean over the three methods "
        "at that n (1 = average; lower is better). L_path: mean path length of the solved held-out runs; "
        "C_coll: failed extension collision checks per run; T_exec: prediction time per step. "
        "Fit pairs: IRPA labelled expansion steps, DW-RRT checked edges, BP-RRT* complete stages. "
        "Each method predicts its own planner's steps (its actual/step differs), so compare NMAE as well "
        "as MAE. Protocol: `studies/data_prediction.py`.",
        "",
        "| method (predictor) | n | fit pairs | steps | actual/step | MAE | std abs e | IQR e | mean e | NMAE "
        "| L_path | C_coll | T_exec (ms) | J |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {DISPLAY[r['method']]} ({PREDICTOR[r['method']]}) | {r['n']} | {r['fit_pairs']} "
            f"| {r['heldout_steps']} | {r['mean_actual']:.2f} | {r['mae']:.3f} | {r['abs_err_std']:.3f} "
            f"| {r['err_iqr']:.3f} | {r['mean_err']:+.3f} | {r['nmae']:.3f} "
            f"| {r['path_length']:.2f} ({r['heldout_solved']}/{r['heldout_episodes']}) | {r['collisions']:.1f} "
            f"| {r['t_exec_ms']:.3f} | {r['J']:.3f} |")
    if online_mae:
        lines += ["", "Note: BP-RRT*'s own online network (fitted within each run on its past stages, "
                  "independent of n) gives MAE " + ", ".join(f"{v:.3f}" for v in online_mae.values())
                  + " on the same held-out steps."]
    return "\n".join(lines) + "\n"


def choose_episode(heldout: dict[str, list[Episode]], window: int) -> int:
    """The held-out index whose shortest run over the methods has the most steps."""
    k = len(next(iter(heldout.values())))
    return max(range(k), key=lambda i: (min(heldout[m][i].n_steps(window) for m in heldout), -i))


def draw_fig14(path: Path, per_step: list[dict], sizes: list[int], episode: int, methods) -> None:
    """One column per n (one row per method: predicted and actual per step of held-out
    ``episode``), and a bottom row with the per-step error distributions."""
    ncols, nrows = len(sizes), len(methods) + 1
    fig = plt.figure(figsize=(max(4.6 * ncols, 9.0), 2.1 * len(methods) + 3.4))
    gs = fig.add_gridspec(nrows, ncols, height_ratios=[1.0] * len(methods) + [1.5])
    for j, n in enumerate(sizes):
        for i, m in enumerate(methods):
            ax = fig.add_subplot(gs[i, j])
            mine = [r for r in per_step if r["method"] == m and r["n"] == n and r["episode"] == episode]
            s = [r["step"] for r in mine]
            act = np.array([r["actual"] for r in mine], float)
            pred = np.array([r["predicted"] for r in mine], float)
            ax.step(s, act, where="mid", color="0.35", lw=1.0, label="actual")
            ax.plot(s, pred, color=COLORS[m], lw=1.4, label="predicted")
            mae = float(np.abs(pred - act).mean()) if len(s) else float("nan")
            ax.text(0.99, 0.95, f"{DISPLAY[m]}  MAE {mae:.2f}", transform=ax.transAxes, ha="right", va="top",
                    fontsize=8, bbox={"fc": "white", "ec": "none", "alpha": 0.8})
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=7)
            if j == 0:
                ax.set_ylabel("nodes / step", fontsize=8)
            if i == len(methods) - 1:
                ax.set_xlabel("time step (window of iterations)", fontsize=8)
            if i == 0:
                ax.set_title(f"({'abcdefgh'[j]}) n = {n} training episodes: held-out episode {episode}",
                             fontsize=9)
            if i == 0 and j == 0:
                ax.legend(fontsize=7, loc="upper left")
    ax = fig.add_subplot(gs[-1, :])
    data, colors, pos = [], [], []
    k = len(methods) + 1
    for i, n in enumerate(sizes):
        for j, m in enumerate(methods):
            data.append(np.array([r["predicted"] - r["actual"] for r in per_step if r["method"] == m and r["n"] == n]))
            pos.append(i * k + j)
            colors.append(COLORS[m])
    bp = ax.boxplot(data, positions=pos, widths=0.75, patch_artist=True, showfliers=True,
                    flierprops={"markersize": 2, "alpha": 0.3}, medianprops={"color": "k"})
    for patch, c in zip(bp["boxes"], colors):
        patch.set_facecolor(c)
        patch.set_alpha(0.55)
    ax.set_xticks([i * k + (len(methods) - 1) / 2 for i in range(len(sizes))], [f"n = {n}" for n in sizes])
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_ylabel("per-step error Pre - Act (nodes)", fontsize=8)
    ax.set_title(f"({'abcdefgh'[len(sizes)]}) per-step error distributions over all held-out steps "
                 "(box: IQR, whiskers: 1.5 IQR)", fontsize=9)
    ax.legend([plt.Rectangle((0, 0), 1, 1, fc=COLORS[m], alpha=0.55) for m in methods],
              [f"{DISPLAY[m]} ({PREDICTOR[m]})" for m in methods], fontsize=7, loc="lower right")
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------
# main
# ---------------------------------------------------------------------------------------------

def run_study(args) -> dict:
    """Everything but the files: episodes, predictors, per-step rows and summary rows."""
    sizes = args.train_sizes
    train_seeds, heldout_seeds = draw_seeds(args.seed, max(sizes), args.heldout)
    train: dict[str, list[Episode]] = {}
    heldout: dict[str, list[Episode]] = {}
    total = len(METHODS) * (len(train_seeds) + len(heldout_seeds))
    with tqdm(total=total, desc="planner runs", unit="run", disable=not args.progress) as bar:
        for m in METHODS:
            train[m], heldout[m] = [], []
            for split, seeds in ((train[m], train_seeds), (heldout[m], heldout_seeds)):
                for k, s in enumerate(seeds):
                    split.append(run_episode(m, int(s), k, max_iterations=args.max_iterations))
                    bar.update()
    summary, per_step, online_mae = [], [], {}
    for n in tqdm(sizes, desc="train sizes", disable=not args.progress):
        for m in METHODS:
            t0 = time.perf_counter()
            predictor = fit_predictor(m, train[m][:n], seed=args.seed, epochs=args.epochs, progress=args.progress)
            fit_s = time.perf_counter() - t0
            row, rows = evaluate(m, n, predictor, heldout[m], args.window)
            row["fit_s"] = fit_s
            summary.append(row)
            per_step += rows
        act = np.concatenate([e.actual(args.window) for e in heldout["bp_rrt_star"]])
        online = np.concatenate([online_bp_prediction(e, args.window) for e in heldout["bp_rrt_star"]])
        online_mae[n] = float(np.abs(online - act).mean()) if act.size else float("nan")
    add_j(summary)
    return {"train": train, "heldout": heldout, "summary": summary, "per_step": per_step,
            "online_mae": online_mae}


def _int_list(text: str) -> list[int]:
    return [int(v) for v in text.split(",") if v.strip()]


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train-sizes", type=_int_list, default=[100, 150, 200],
                    help="comma-separated numbers of training episodes (default 100,150,200)")
    ap.add_argument("--heldout", type=int, default=30, help="held-out episodes (default 30)")
    ap.add_argument("--window", type=int, default=10, help="planner iterations per time step (default 10)")
    ap.add_argument("--seed", type=int, default=0, help="base seed of the scenario seeds and the fits (default 0)")
    ap.add_argument("--epochs", type=int, default=8, help="LSTM training epochs, patience 3 (default 8)")
    ap.add_argument("--max-iterations", type=int, default=4000, help="iteration limit per run (default 4000)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    ap.add_argument("--out", type=Path, default=Path("results/data_prediction"), help="output directory")
    ap.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
    args = ap.parse_args(argv)
    if not args.train_sizes or min(args.train_sizes) < 2:
        ap.error("--train-sizes needs values >= 2")
    args.train_sizes = sorted(set(args.train_sizes))
    if args.heldout < 1 or args.window < 1 or args.epochs < 1 or args.max_iterations < 1 or args.threads < 1:
        ap.error("--heldout, --window, --epochs, --max-iterations and --threads must be >= 1")
    return args


def main(argv=None) -> None:
    import torch

    args = parse_args(argv)
    t_start = time.perf_counter()
    threads = torch.get_num_threads()
    torch.set_num_threads(args.threads)
    try:
        res = run_study(args)
    finally:
        torch.set_num_threads(threads)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "per_step.csv", res["per_step"], PER_STEP_FIELDS)
    write_csv(out / "summary.csv", res["summary"], SUMMARY_FIELDS)
    table = make_table(res["summary"], args, res["online_mae"])
    (out / "summary.md").write_text(table, encoding="utf-8")
    episode = choose_episode(res["heldout"], args.window)
    draw_fig14(out / "fig14.png", res["per_step"], args.train_sizes, episode, METHODS)
    print()
    print(table)
    for name in ("per_step.csv", "summary.csv", "summary.md", "fig14.png"):
        print(f"wrote {out / name}")
    print(f"total {time.perf_counter() - t_start:.1f} s")


if __name__ == "__main__":
    main()
