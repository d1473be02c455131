"""``ptm-drake bench report DIR``: a summary table and plots from a sweep's records.

``DIR/summary.md``: per scene and planner, success, median and p90 planning
time, median nodes, collision checks and clearance queries, median raw,
returned and simplified path length, and the median ratio of length to the
scene's reference (visibility-graph shortest path in 2D, the ``.scen``
optimum for MovingAI). Medians of lengths and ratios are over successful
runs only. ``DIR/plots/``: box plots of time and length per scene, and
success bars, with legends and units.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from ptm_drake.bench.sweep import RUNS_FILE, BenchError, read_records

__all__ = ["summarise", "write_report", "summary_rows"]


def _median(values) -> float:
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    return float(np.median(v)) if v else math.nan


def _p90(values) -> float:
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    return float(np.percentile(v, 90)) if v else math.nan


def summary_rows(records: list[dict]) -> list[dict]:
    """One row per (scene, planner), in order of first appearance."""
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in records:
        groups[(r["scenario"], r["planner"])].append(r)
    rows = []
    for (scene, planner), runs in groups.items():
        ok = [r for r in runs if r.get("success")]
        ref = next((r.get("reference_length") for r in runs if r.get("reference_length")), None)
        rows.append({
            "scenario": scene, "planner": planner, "runs": len(runs), "solved": len(ok),
            "time_median_s": _median(r["planning_time_s"] for r in runs),
            "time_p90_s": _p90(r["planning_time_s"] for r in runs),
            "search_time_median_s": _median(r.get("search_time_s") for r in runs),
            "nodes_median": _median(r["expanded_nodes"] for r in runs),
            "checks_median": _median(r["collision_checks"] for r in runs),
            "clearance_median": _median(r.get("clearance_queries", 0) for r in runs),
            "raw_length_median": _median(r.get("path_length_raw") for r in ok),
            "length_median": _median(r.get("path_length") for r in ok),
            "simplified_length_median": _median(r.get("path_length_simplified") for r in ok),
            "simplified_invalid": sum(1 for r in ok if r.get("simplified_valid") is False),
            "reference_length": ref,
            "length_ratio_median": _median(r["path_length"] / ref for r in ok) if ref else math.nan,
            "simplified_ratio_median": _median(r["path_length_simplified"] / ref for r in ok
                                               if r.get("path_length_simplified") is not None) if ref else math.nan,
        })
    return rows


def _fmt(x, digits=3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return str(x)


def summarise(records: list[dict]) -> str:
    """The summary as Markdown."""
    if not records:
        return "No runs recorded.\n"
    exp = records[0].get("experiment", "")
    mode = records[0].get("mode", "")
    term = records[0].get("termination", {})
    lines = [f"# Benchmark {exp}", "",
             f"Mode `{mode}`, termination {term}, {len(records)} runs. Times in ms (median / p90 over all "
             "runs, failures included at their full time); lengths are medians over solved runs; "
             "ratio = length / reference (visibility-graph shortest path in 2D, the .scen optimum on "
             "MovingAI maps; `-` without one). Simplified = after the common shortcutting simplifier "
             "(docs/benchmarking.md).", ""]
    by_scene: dict[str, list[dict]] = defaultdict(list)
    for row in summary_rows(records):
        by_scene[row["scenario"]].append(row)
    for scene, rows in by_scene.items():
        ref = rows[0]["reference_length"]
        lines += [f"## {scene}" + (f" (reference length {ref:.3f})" if ref else ""), "",
                  "| planner | solved | time median / p90 (ms) | nodes | checks | clearance queries | "
                  "raw length | length | simplified | length ratio | simplified ratio |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            bad = f" ({r['simplified_invalid']} invalid)" if r["simplified_invalid"] else ""
            lines.append(
                f"| {r['planner']} | {r['solved']}/{r['runs']} | {_fmt(1e3 * r['time_median_s'], 1)} / "
                f"{_fmt(1e3 * r['time_p90_s'], 1)} | {_fmt(r['nodes_median'], 0)} | {_fmt(r['checks_median'], 0)} | "
                f"{_fmt(r['clearance_median'], 0)} | {_fmt(r['raw_length_median'], 2)} | {_fmt(r['length_median'], 2)} | "
                f"{_fmt(r['simplified_length_median'], 2)}{bad} | {_fmt(r['length_ratio_median'])} | "
                f"{_fmt(r['simplified_ratio_median'])} |")
        lines.append("")
    return "\n".join(lines)


def _width(scenes, planners) -> float:
    """Figure width (inches): room for every box, within what a page shows."""
    return min(20.0, max(6.0, 2.0 + 0.12 * len(scenes) * max(1, len(planners))))


def _plots(records: list[dict], directory: Path) -> list[Path]:
    import matplotlib
    from matplotlib.figure import Figure

    del matplotlib  # the Figure API draws without pyplot's global state or backend choice
    directory.mkdir(parents=True, exist_ok=True)
    scenes = list(dict.fromkeys(r["scenario"] for r in records))
    planners = list(dict.fromkeys(r["planner"] for r in records))
    if len(planners) <= 10:
        colours = [f"C{i}" for i in range(len(planners))]
    else:  # tab20: distinct colours for up to 20 planners
        from matplotlib import colormaps

        colours = [colormaps["tab20"](i % 20) for i in range(len(planners))]
    written = []

    def boxes(key: str, scale: float, ylabel: str, fname: str, solved_only: bool, log: bool):
        fig = Figure(figsize=(_width(scenes, planners), 4.5))
        ax = fig.add_subplot()
        width = 0.8 / max(1, len(planners))
        for j, (planner, colour) in enumerate(zip(planners, colours)):
            data, pos = [], []
            for i, scene in enumerate(scenes):
                vals = [scale * float(r[key]) for r in records if r["scenario"] == scene and r["planner"] == planner
                        and r.get(key) is not None and (r.get("success") or not solved_only)]
                if vals:
                    data.append(vals)
                    pos.append(i - 0.4 + width * (j + 0.5))
            if data:
                bp = ax.boxplot(data, positions=pos, widths=0.9 * width, patch_artist=True, manage_ticks=False)
                for patch in bp["boxes"]:
                    patch.set_facecolor(colour)
                    patch.set_alpha(0.6)
            ax.plot([], [], color=colour, linewidth=6, alpha=0.6, label=planner)
        ax.set_xticks(range(len(scenes)))
        ax.set_xticklabels(scenes, rotation=30, ha="right")
        ax.set_xlabel("scene")
        ax.set_ylabel(ylabel)
        if log:
            ax.set_yscale("log")
        ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.005, 1.0), title="planner")
        ax.grid(axis="y", alpha=0.3)
        fig.tight_layout()
        path = directory / fname
        fig.savefig(path, dpi=110)
        written.append(path)

    boxes("planning_time_s", 1e3, "planning time (ms, log scale)", "time.png", False, True)
    boxes("path_length", 1.0, "path length (scene units; solved runs)", "length.png", True, False)
    fig = Figure(figsize=(_width(scenes, planners), 4.0))
    ax = fig.add_subplot()
    width = 0.8 / max(1, len(planners))
    for j, (planner, colour) in enumerate(zip(planners, colours)):
        rates = []
        for scene in scenes:
            runs = [r for r in records if r["scenario"] == scene and r["planner"] == planner]
            rates.append(100.0 * sum(bool(r.get("success")) for r in runs) / len(runs) if runs else 0.0)
        ax.bar(np.arange(len(scenes)) - 0.4 + width * (j + 0.5), rates, width, color=colour, label=planner)
    ax.set_xticks(range(len(scenes)))
    ax.set_xticklabels(scenes, rotation=30, ha="right")
    ax.set_xlabel("scene")
    ax.set_ylabel("success (% of runs)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.005, 1.0), title="planner")
    fig.tight_layout()
    path = directory / "success.png"
    fig.savefig(path, dpi=110)
    written.append(path)
    return written


def write_report(directory) -> tuple[Path, list[Path]]:
    """``directory/summary.md`` and ``directory/plots/*.png`` from ``directory/runs.jsonl``."""
    directory = Path(directory)
    runs = directory / RUNS_FILE
    if not runs.is_file():
        raise BenchError(f"{directory}: no {RUNS_FILE} (run `ptm-drake bench EXPERIMENT.yaml --out {directory}` first)")
    records = read_records(runs)
    if not records:
        raise BenchError(f"{runs}: holds no runs yet")
    summary = directory / "summary.md"
    summary.write_text(summarise(records), encoding="utf-8")
    return summary, _plots(records, directory / "plots")
