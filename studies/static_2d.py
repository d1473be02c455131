"""The paper's 2D static study (Fig. 10 and the planning-time / response-cycle /
expanded-nodes comparison) on the bundled ``paper-2d`` map, plus an IRPA
component ablation.

For every planner and seed 0..N-1 a fresh problem is built from the scenario
and solved with a time limit; the planner's only randomness is
``numpy.random.default_rng(seed)``. Outputs (in ``--out``):

* ``runs.csv`` - one row per run;
* ``table.md`` - per planner mean and std of planning time, response cycle,
  expanded nodes and path length over the successful runs, and the success
  rate;
* ``fig10.png`` - the four panels of the paper's Fig. 10 (Extended RRT,
  Goal-bias RRT, RRT*, IRPA; seed 0);
* ``reductions.md`` - IRPA's relative change of the mean metrics against
  each baseline, beside the paper's claimed figures (whose baseline the
  paper does not state);
* ``ablation.md`` / ``ablation.csv`` (summary, one row per configuration) and
  ``ablation_runs.csv`` (one row per run) - IRPA with defaults, with each
  boolean component of :class:`~ptm_drake.planners.IRPAOptions` switched off
  in turn (discovered from the dataclass, so new switches appear
  automatically; switches that default to off are not ablated), and with
  all of them off.

Run: ``python studies/static_2d.py [--runs 10] [--time-limit 10]
[--out results/static_2d] [--planners rrt,irpa] [--ablation-runs 20]``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from ptm_drake.planners import PLANNERS, IRPAOptions, make_planner, parse_options  # noqa: E402
from ptm_drake.plotting import draw_plan  # noqa: E402
from ptm_drake.problem import PlanResult, TimeLimit  # noqa: E402
from ptm_drake.scenario import build_problem, load_scenario  # noqa: E402

SCENARIO = "paper-2d"
DISPLAY = {
    "rrt": "RRT",
    "goal_bias_rrt": "Goal-bias RRT",
    "extended_rrt": "Extended RRT",
    "rrt_star": "RRT*",
    "rrt_connect": "RRT-Connect",
    "irpa": "IRPA",
    "dw_rrt": "DW-RRT",
    "bp_rrt_star": "BP-RRT*",
}
FIG10_PANELS = (("a", "extended_rrt"), ("b", "goal_bias_rrt"), ("c", "rrt_star"), ("d", "irpa"))
BASELINES = ("rrt", "goal_bias_rrt", "extended_rrt", "rrt_star", "rrt_connect", "dw_rrt", "bp_rrt_star")
# The paper's claimed IRPA reductions; it does not say against which baseline.
PAPER_CLAIMS = {"planning_time_s": -76.4, "response_cycle_s": -82.3, "expanded_nodes": -86.7}
METRIC_LABELS = {
    "planning_time_s": "mean planning time",
    "response_cycle_s": "mean response cycle",
    "expanded_nodes": "mean expanded nodes",
}
RUN_FIELDS = ("planner", "seed", "success", "status", "planning_time_s", "response_cycle_s",
              "expanded_nodes", "iterations", "collision_checks", "path_length")


def display(name: str) -> str:
    return DISPLAY.get(name, name)


def run_once(scenario, planner: str, seed: int, time_limit: float, options=None) -> tuple[PlanResult, object]:
    """One fresh problem, one planner seeded with ``seed``; the result and the problem."""
    problem = build_problem(scenario)
    dut = make_planner(planner, rng=np.random.default_rng(seed), options=options)
    result = dut.solve(problem, TimeLimit(time_limit))
    result.seed = seed
    result.scenario = scenario.name
    return result, problem


def run_row(result: PlanResult, planner: str, seed: int) -> dict:
    return {
        "planner": planner,
        "seed": seed,
        "success": result.success,
        "status": result.status.value,
        "planning_time_s": result.planning_time_s,
        "response_cycle_s": result.response_cycle_s,
        "expanded_nodes": int(result.expanded_nodes),
        "iterations": int(result.iterations),
        "collision_checks": int(result.collision_checks),
        "path_length": result.path_length if result.success else float("nan"),
    }


def write_csv(path: Path, rows: list[dict], fields) -> None:
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(fields))
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.9g}" if isinstance(v, float) else v) for k, v in r.items() if k in fields})


def _values(rows: list[dict], key: str, scale: float = 1.0) -> np.ndarray:
    return np.array([r[key] * scale for r in rows], dtype=float)


def _mean_std(v: np.ndarray, fmt: str) -> str:
    if v.size == 0:
        return "-"
    std = float(v.std(ddof=1)) if v.size > 1 else 0.0
    return f"{format(float(v.mean()), fmt)} ± {format(std, fmt)}"


def _median(v: np.ndarray, fmt: str) -> str:
    return format(float(np.median(v)), fmt) if v.size else "-"


def _mean(v: np.ndarray, fmt: str) -> str:
    return format(float(v.mean()), fmt) if v.size else "-"


def make_table(rows: list[dict], planners: list[str], runs: int, time_limit: float) -> str:
    lines = [
        f"# 2D static study on `{SCENARIO}`: {runs} runs per planner (seeds 0..{runs - 1}), "
        f"time limit {time_limit:g} s",
        "",
        "Mean ± sample std (ddof=1) over the **successful** runs only; *n* is their count. "
        "Response cycle = search time / expanded nodes (the paper's T_cycle). "
        "Planning time includes IRPA's path refinement.",
        "",
        "| planner | success | n | planning time (ms) | response cycle (µs) | expanded nodes | path length |",
        "|---|---|---|---|---|---|---|",
    ]
    for p in planners:
        mine = [r for r in rows if r["planner"] == p]
        ok = [r for r in mine if r["success"]]
        lines.append(
            f"| {display(p)} | {100.0 * len(ok) / max(len(mine), 1):.0f} % | {len(ok)}/{len(mine)} "
            f"| {_mean_std(_values(ok, 'planning_time_s', 1e3), '.1f')} "
            f"| {_mean_std(_values(ok, 'response_cycle_s', 1e6), '.1f')} "
            f"| {_mean_std(_values(ok, 'expanded_nodes'), '.1f')} "
            f"| {_mean_std(_values(ok, 'path_length'), '.2f')} |"
        )
    return "\n".join(lines) + "\n"


def make_reductions(rows: list[dict], planners: list[str]) -> str | None:
    if "irpa" not in planners:
        return None
    baselines = [b for b in BASELINES if b in planners]
    if not baselines:
        return None

    def mean_of(p, key):
        ok = [r for r in rows if r["planner"] == p and r["success"]]
        return float(np.mean([r[key] for r in ok])) if ok else float("nan")

    head = "| metric | IRPA | " + " | ".join(f"vs {display(b)}" for b in baselines) + " | paper's claim |"
    lines = [
        "# IRPA's relative change against each baseline (measured)",
        "",
        "Change = (IRPA mean - baseline mean) / baseline mean, in %, from the means over the "
        "successful runs in `table.md`; negative means IRPA is lower (better). "
        "**These are our measurements on our implementations.** The paper claims "
        "-76.4 % planning time, -82.3 % response cycle and -86.7 % expanded nodes but "
        "**does not say which baseline** (Extended_RRT, Goal-bias RRT or RRT*) its figures "
        "are against; its column is shown for comparison only.",
        "",
        head,
        "|" + "---|" * (3 + len(baselines)),
    ]
    fmt = {"planning_time_s": (1e3, "ms", ".1f"), "response_cycle_s": (1e6, "µs", ".1f"),
           "expanded_nodes": (1.0, "", ".1f")}
    for key, claim in PAPER_CLAIMS.items():
        irpa = mean_of("irpa", key)
        scale, unit, f = fmt[key]
        cells = []
        for b in baselines:
            base = mean_of(b, key)
            change = 100.0 * (irpa - base) / base if base and np.isfinite(base) else float("nan")
            cells.append(f"{change:+.1f} % ({format(base * scale, f)}{(' ' + unit) if unit else ''})")
        lines.append(f"| {METRIC_LABELS[key]} | {format(irpa * scale, f)}{(' ' + unit) if unit else ''} | "
                     + " | ".join(cells) + f" | {claim:+.1f} % (baseline not stated) |")
    lines += ["", "Baseline means in parentheses."]
    return "\n".join(lines) + "\n"


def component_switches() -> list[str]:
    """Boolean fields of IRPAOptions that are on by default: the ablated components."""
    defaults = IRPAOptions()
    return [f.name for f in dataclasses.fields(IRPAOptions)
            if isinstance(getattr(defaults, f.name), bool) and getattr(defaults, f.name)]


def ablation_configs() -> list[tuple[str, object]]:
    switches = component_switches()
    configs = [("default", parse_options("irpa", {}))]
    configs += [(f"no {s}", parse_options("irpa", {s: False})) for s in switches]
    configs.append(("all off", parse_options("irpa", {s: False for s in switches})))
    # Learned screening is not a bool switch (it names a model); compare it on and off.
    configs.append(("with screening=pretrained", parse_options("irpa", {"screening": "pretrained"})))
    return configs


ABLATION_FIELDS = ("config", "runs", "successes", "success_rate", "median_planning_time_ms",
                   "mean_planning_time_ms", "median_expanded_nodes", "median_path_length",
                   "median_collision_checks")


def summarise_ablation(name: str, rows: list[dict]) -> dict:
    ok = [r for r in rows if r["success"]]
    med = (lambda k, s=1.0: float(np.median(_values(ok, k, s))) if ok else float("nan"))
    return {
        "config": name,
        "runs": len(rows),
        "successes": len(ok),
        "success_rate": len(ok) / max(len(rows), 1),
        "median_planning_time_ms": med("planning_time_s", 1e3),
        "mean_planning_time_ms": float(np.mean(_values(ok, "planning_time_s", 1e3))) if ok else float("nan"),
        "median_expanded_nodes": med("expanded_nodes"),
        "median_path_length": med("path_length"),
        "median_collision_checks": med("collision_checks"),
    }


def make_ablation_md(summary: list[dict], runs: int, time_limit: float) -> str:
    lines = [
        f"# IRPA ablation on `{SCENARIO}`: {runs} seeds per configuration (0..{runs - 1}), "
        f"time limit {time_limit:g} s",
        "",
        "`no X` switches one component off (all others at their defaults); `all off` switches "
        f"off all of: {', '.join(component_switches())}. Timing, node, length and check "
        "statistics are over the successful runs. Without `use_sensors`, backtracking and "
        "dead-zone simplification have nothing to act on.",
        "",
        "| configuration | success | median time (ms) | mean time (ms) | median expanded nodes "
        "| median path length | median collision checks |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in summary:
        lines.append(
            f"| {s['config']} | {100 * s['success_rate']:.0f} % ({s['successes']}/{s['runs']}) "
            f"| {s['median_planning_time_ms']:.1f} | {s['mean_planning_time_ms']:.1f} "
            f"| {s['median_expanded_nodes']:.0f} | {s['median_path_length']:.2f} "
            f"| {s['median_collision_checks']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def draw_fig10(path: Path, scenario, panels: list[tuple[str, str, PlanResult, object]]) -> None:
    fig, axes = plt.subplots(2, 2, figsize=(15, 7.8))
    for ax, (letter, planner, result, problem) in zip(axes.ravel(), panels):
        status = "" if result.success else f", {result.status.value}"
        title = (f"({letter}) {display(planner)}: {result.expanded_nodes} nodes, "
                 f"{1e3 * result.planning_time_s:.0f} ms, length {result.path_length:.2f}{status}")
        sensors = problem.sensors if planner == "irpa" else None
        draw_plan(ax, problem.validity.obstacles, scenario.lower, scenario.upper, scenario.start,
                  scenario.goal, result, sensors, title)
    for ax in axes.ravel()[len(panels):]:
        ax.set_axis_off()
    fig.suptitle(f"{SCENARIO}, seed 0", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130, bbox_inches="tight")  # "tight": the legends beside the axes are kept
    plt.close(fig)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=10, help="runs per planner, seeds 0..N-1 (default 10)")
    ap.add_argument("--time-limit", type=float, default=10.0, help="seconds per run (default 10)")
    ap.add_argument("--out", type=Path, default=Path("results/static_2d"), help="output directory")
    ap.add_argument("--planners", type=str, default=",".join(PLANNERS),
                    help=f"comma-separated planner names (default: all of {', '.join(PLANNERS)})")
    ap.add_argument("--ablation-runs", type=int, default=20, help="seeds per ablation configuration (default 20)")
    args = ap.parse_args(argv)
    args.planners = [p.strip() for p in args.planners.split(",") if p.strip()]
    unknown = [p for p in args.planners if p not in PLANNERS]
    if unknown:
        ap.error(f"unknown planner(s) {', '.join(unknown)} (known: {', '.join(PLANNERS)})")
    if args.runs < 1:
        ap.error("--runs must be >= 1")
    if args.ablation_runs < 0:
        ap.error("--ablation-runs must be >= 0")
    if not args.time_limit > 0:
        ap.error("--time-limit must be > 0")
    return args


def main(argv=None) -> None:
    args = parse_args(argv)
    t_start = time.perf_counter()
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    scenario = load_scenario(SCENARIO)

    # The comparison runs.
    rows: list[dict] = []
    seed0: dict[str, tuple[PlanResult, object]] = {}
    jobs = [(p, s) for p in args.planners for s in range(args.runs)]
    for planner, seed in tqdm(jobs, desc="planners", unit="run"):
        result, problem = run_once(scenario, planner, seed, args.time_limit)
        rows.append(run_row(result, planner, seed))
        if seed == 0:
            seed0[planner] = (result, problem)
    write_csv(out / "runs.csv", rows, RUN_FIELDS)
    table = make_table(rows, args.planners, args.runs, args.time_limit)
    (out / "table.md").write_text(table, encoding="utf-8")
    outputs = [out / "runs.csv", out / "table.md"]

    reductions = make_reductions(rows, args.planners)
    if reductions is not None:
        (out / "reductions.md").write_text(reductions, encoding="utf-8")
        outputs.append(out / "reductions.md")

    # Fig. 10: seed 0 of the four planners the paper draws (run here if not selected).
    panels = []
    for letter, planner in FIG10_PANELS:
        if planner not in seed0:
            seed0[planner] = run_once(scenario, planner, 0, args.time_limit)
        result, problem = seed0[planner]
        panels.append((letter, planner, result, problem))
    draw_fig10(out / "fig10.png", scenario, panels)
    outputs.append(out / "fig10.png")

    # The ablation.
    ablation_md = None
    if args.ablation_runs > 0:
        configs = ablation_configs()
        abl_rows: list[dict] = []
        summary = []
        bar = tqdm(total=len(configs) * args.ablation_runs, desc="ablation", unit="run")
        for name, options in configs:
            mine = []
            for seed in range(args.ablation_runs):
                result, _ = run_once(scenario, "irpa", seed, args.time_limit, options=options)
                row = {"config": name, **run_row(result, "irpa", seed)}
                mine.append(row)
                bar.update()
            abl_rows += mine
            summary.append(summarise_ablation(name, mine))
        bar.close()
        write_csv(out / "ablation_runs.csv", abl_rows, ("config",) + RUN_FIELDS)
        write_csv(out / "ablation.csv", summary, ABLATION_FIELDS)
        ablation_md = make_ablation_md(summary, args.ablation_runs, args.time_limit)
        (out / "ablation.md").write_text(ablation_md, encoding="utf-8")
        outputs += [out / "ablation.md", out / "ablation.csv", out / "ablation_runs.csv"]

    print()
    print(table)
    if reductions is not None:
        print(reductions)
    if ablation_md is not None:
        print(ablation_md)
    for p in outputs:
        print(f"wrote {p}")
    print(f"total {time.perf_counter() - t_start:.1f} s")


if __name__ == "__main__":
    main()
