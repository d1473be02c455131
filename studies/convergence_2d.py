"""The paper's Fig. 11 (iteration error) on the bundled ``paper-2d`` map.

The paper plots Path_er = |L_dt - L_dt-| between successive iterations and
says IRPA (initial step 1) falls below the 0.01 threshold after about 2400
iterations while traditional RRT (goal bias 0.1) has not converged after
20000. Its definition of L is lost with the equations; ours follows.

Estimated path length L_t
-------------------------
The brief for this study proposed L_t = min over tree nodes i of
(cost-to-come c_i + |x_i - goal|). In a tree without rewiring this is
**constant**: a child j of node i has c_j = c_i + |x_j - x_i|, so by the
triangle inequality c_j + |x_j - goal| >= c_i + |x_i - goal|; every node's
value is at least the root's, and the minimum is always |start - goal|
(checked at run time: the ``literal_min_deviation`` column of
``convergence.csv``). Path_er would be identically zero.

We therefore use the *frontier estimate*: at iteration t let i* be the tree
node closest (Euclidean) to the goal; L_t = c_i* + |x_i* - goal|, the length
of the tree path to the frontier plus the straight remainder. It changes only
when the frontier node changes, and at the solution iteration it equals the
length of the raw (unrefined) solution path (+ the remaining distance when
the goal is reached within its tolerance). Both are O(n) per iteration,
computed from ``trees[0].costs`` and ``trees[0].nodes`` in the
``observer`` hook of :meth:`Planner.solve`. ``--estimate min`` selects the
literal definition instead (to reproduce the degeneracy).

Path_er_t = |L_t - L_{t-1}| for t = 1..T, with L_0 = |start - goal| (the
tree holding only the start).

Convergence
-----------
A run converges at iteration t_c = the last iteration with
Path_er >= threshold (0 if none): after t_c the error stays below the
threshold until the run ends. It counts only if the run found a solution.
**Our planners stop at their first solution**, so a run's last iteration T is
the solution iteration, and t_c <= T always; when the solution iteration
itself moves the estimate, t_c = T (the below-threshold tail is empty). The
paper's RRT apparently kept iterating past its first solution; ours cannot,
so "not converged after 20000" can only mean "no solution in 20000
iterations" here.

Runs: IRPA with step=1.0, step_min=1.0 (the paper's initial step 1, other
options at their defaults) and ``rrt`` with goal_bias=0.1, each with
IterationLimit(20000) | TimeLimit(60), seeds 0..N-1.

Outputs (in ``--out``, default results/convergence_2d): ``convergence.csv``
(one row per run), ``convergence.md`` (per planner medians and spreads),
``fig11.png`` (Path_er on a log axis with the threshold, and L_t, seed 0).

Run: ``python studies/convergence_2d.py [--runs 10] [--threshold 0.01]``.
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from ptm_drake.planners import make_planner  # noqa: E402
from ptm_drake.problem import IterationLimit, TimeLimit, path_length  # noqa: E402
from ptm_drake.scenario import build_problem, load_scenario  # noqa: E402

SCENARIO = "paper-2d"
MAX_ITERATIONS = 20000
TIME_LIMIT_S = 60.0
# (label, planner, options): the paper's two curves.
CONFIGS = (
    ("IRPA (step 1)", "irpa", {"step": 1.0, "step_min": 1.0}),
    ("RRT (goal bias 0.1)", "rrt", {"goal_bias": 0.1}),
)
COLORS = {"irpa": "#d62728", "rrt": "#1f77b4"}
FIELDS = ("planner", "label", "seed", "success", "status", "iterations", "solution_iteration",
          "converged", "convergence_iteration", "tail_below_threshold", "final_estimate",
          "raw_path_length", "path_length", "expanded_nodes", "planning_time_s", "literal_min_deviation")


class EstimateRecorder:
    """Observer: records the frontier and the literal-min estimates after every iteration."""

    def __init__(self, start, goal):
        self.goal = np.asarray(goal, float)
        self.l0 = float(np.linalg.norm(np.asarray(start, float) - self.goal))
        self.iterations: list[int] = []
        self.frontier: list[float] = []
        self.literal_min: list[float] = []

    def __call__(self, progress, trees) -> None:
        tree = trees[0]
        d = np.sqrt(np.einsum("nd,nd->n", tree.nodes - self.goal, tree.nodes - self.goal))
        costs = tree.costs
        i = int(np.argmin(d))
        self.iterations.append(int(progress.iterations))
        self.frontier.append(float(costs[i] + d[i]))
        self.literal_min.append(float((costs + d).min()))

    def series(self, estimate: str) -> np.ndarray:
        """L_0..L_T (L_0 = |start - goal|)."""
        values = self.frontier if estimate == "frontier" else self.literal_min
        return np.concatenate([[self.l0], np.asarray(values, float)])


def convergence_iteration(errors: np.ndarray, threshold: float) -> int:
    """errors[k] is Path_er at iteration k+1; the last iteration with error >= threshold (0 if none)."""
    above = np.nonzero(errors >= threshold)[0]
    return int(above[-1] + 1) if above.size else 0


def run_one(scenario, label, planner, options, seed, threshold, estimate):
    problem = build_problem(scenario)
    rec = EstimateRecorder(problem.start, problem.goal)
    dut = make_planner(planner, rng=np.random.default_rng(seed), **options)
    result = dut.solve(problem, IterationLimit(MAX_ITERATIONS) | TimeLimit(TIME_LIMIT_S), observer=rec)
    if rec.iterations and rec.iterations != list(range(1, len(rec.iterations) + 1)):
        raise RuntimeError(f"{planner} seed {seed}: observer was not called once per iteration")
    L = rec.series(estimate)
    errors = np.abs(np.diff(L))
    t_c = convergence_iteration(errors, threshold)
    T = int(result.iterations)
    raw = result.raw_path if result.raw_path is not None else result.path
    row = {
        "planner": planner,
        "label": label,
        "seed": seed,
        "success": result.success,
        "status": result.status.value,
        "iterations": T,
        "solution_iteration": T if result.success else "",
        "converged": bool(result.success),
        "convergence_iteration": t_c if result.success else "",
        "tail_below_threshold": (T - t_c) if result.success else "",
        "final_estimate": float(L[-1]),
        "raw_path_length": path_length(raw) if result.success else float("nan"),
        "path_length": result.path_length if result.success else float("nan"),
        "expanded_nodes": int(result.expanded_nodes),
        "planning_time_s": result.planning_time_s,
        "literal_min_deviation": float(np.max(np.abs(np.asarray(rec.literal_min) - rec.l0)))
        if rec.literal_min else 0.0,
    }
    return row, L, errors


def _spread(values) -> str:
    v = np.asarray([x for x in values if x != ""], dtype=float)
    if v.size == 0:
        return "- | - | -"
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return f"{med:.0f} | {q1:.0f}-{q3:.0f} | {v.min():.0f}-{v.max():.0f}"


def make_md(rows, runs, threshold, estimate) -> str:
    lines = [
        f"# Iteration error (the paper's Fig. 11) on `{SCENARIO}`: {runs} seeds per planner (0..{runs - 1})",
        "",
        f"Estimate L_t: **{estimate}** (see the module docstring of `studies/convergence_2d.py`); "
        f"Path_er_t = |L_t - L_(t-1)|; threshold {threshold:g}; limits {MAX_ITERATIONS} iterations "
        f"or {TIME_LIMIT_S:g} s. A run converges at the last iteration with Path_er >= threshold, "
        "provided it found a solution. **The planners stop at their first solution, so a run's last "
        "iteration is its solution iteration** and the convergence iteration can never exceed it; "
        "'tail' = solution iteration - convergence iteration (iterations spent below the threshold).",
        "",
        "| planner | solved | converged | convergence iter.: median | IQR | range "
        "| solution iter.: median | IQR | range | tail = 0 | tail: median | raw / final path length (median) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, planner, _ in CONFIGS:
        mine = [r for r in rows if r["planner"] == planner]
        ok = [r for r in mine if r["success"]]
        tails = [r["tail_below_threshold"] for r in ok]
        tail_med = f"{np.median(tails):.0f}" if tails else "-"
        raw = np.median([r["raw_path_length"] for r in ok]) if ok else float("nan")
        fin = np.median([r["path_length"] for r in ok]) if ok else float("nan")
        lines.append(
            f"| {label} | {len(ok)}/{len(mine)} | {sum(r['converged'] for r in mine)}/{len(mine)} "
            f"| {_spread([r['convergence_iteration'] for r in ok])} "
            f"| {_spread([r['solution_iteration'] for r in ok])} "
            f"| {sum(1 for t in tails if t == 0)}/{len(ok)} | {tail_med} | {raw:.2f} / {fin:.2f} |"
        )
    dev = max((r["literal_min_deviation"] for r in rows), default=0.0)
    lines += [
        "",
        "Paper: IRPA below 0.01 after about 2400 iterations; traditional RRT not converged after 20000 "
        "(its RRT evidently kept iterating past the first solution, which ours does not).",
        "",
        f"Literal definition check: max over all runs and iterations of |min_i (c_i + |x_i - goal|) - "
        f"|start - goal|| = {dev:.3g} (it is constant, as the docstring proves).",
    ]
    return "\n".join(lines) + "\n"


def draw_fig11(path: Path, traces, threshold, estimate) -> None:
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    eps = 1e-9  # changes below this are floating-point noise (ties between frontier nodes)
    nonzero = [e[e > eps] for *_, e, _ in traces if np.any(e > eps)]
    floor = min([1e-3] + [float(v.min()) for v in nonzero]) / 2
    for label, planner, L, errors, row in traces:
        t = np.arange(1, errors.size + 1)
        color = COLORS.get(planner, None)
        nz = errors > eps
        ax1.vlines(t[nz], floor, errors[nz], color=color, lw=0.8, alpha=0.6)
        ax1.plot(t[nz], errors[nz], "o", ms=3, color=color, label=f"{label}: {int(nz.sum())} nonzero steps")
        if row["success"]:
            ax1.axvline(row["iterations"], color=color, ls=":", lw=1)
        ax2.step(np.arange(L.size), L, where="post", color=color, label=label)
        if row["success"]:
            ax2.axvline(row["iterations"], color=color, ls=":", lw=1)
    ax1.axhline(threshold, color="k", ls="--", lw=1, label=f"threshold {threshold:g}")
    ax1.set_yscale("log")
    ax1.set_ylim(floor, None)
    ax1.set_ylabel("Path_er = |L_t - L_(t-1)| (map units)")
    ax1.set_title(f"(a) iteration error, seed 0 (iterations with Path_er < 1e-9 not drawn; "
                  f"dotted: solution iteration)", fontsize=9)
    ax1.legend(fontsize=8)
    ax2.set_ylabel(f"L_t, {estimate} estimate (map units)")
    ax2.set_xlabel("iteration")
    ax2.set_title("(b) estimated path length", fontsize=9)
    ax2.legend(fontsize=8)
    ax1.set_xlim(0, None)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=10, help="seeds 0..N-1 per planner (default 10)")
    ap.add_argument("--threshold", type=float, default=0.01, help="Path_er threshold (default 0.01)")
    ap.add_argument("--estimate", choices=("frontier", "min"), default="frontier",
                    help="L_t: frontier (default) or the literal min over nodes, which is constant")
    ap.add_argument("--out", type=Path, default=Path("results/convergence_2d"), help="output directory")
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.error("--runs must be >= 1")
    if not args.threshold > 0:
        ap.error("--threshold must be > 0")
    return args


def main(argv=None) -> None:
    args = parse_args(argv)
    t_start = time.perf_counter()
    args.out.mkdir(parents=True, exist_ok=True)
    scenario = load_scenario(SCENARIO)
    rows, traces = [], []
    jobs = [(c, s) for c in CONFIGS for s in range(args.runs)]
    for (label, planner, options), seed in tqdm(jobs, desc="convergence", unit="run"):
        row, L, errors = run_one(scenario, label, planner, options, seed, args.threshold, args.estimate)
        rows.append(row)
        if seed == 0:
            traces.append((label, planner, L, errors, row))
    with open(args.out / "convergence.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(FIELDS))
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.9g}" if isinstance(v, float) else v) for k, v in r.items()})
    md = make_md(rows, args.runs, args.threshold, args.estimate)
    (args.out / "convergence.md").write_text(md, encoding="utf-8")
    draw_fig11(args.out / "fig11.png", traces, args.threshold, args.estimate)
    print()
    print(md)
    for name in ("convergence.csv", "convergence.md", "fig11.png"):
        print(f"wrote {args.out / name}")
    print(f"total {time.perf_counter() - t_start:.1f} s")


if __name__ == "__main__":
    main()
