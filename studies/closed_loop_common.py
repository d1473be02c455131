"""Shared parts of the closed-loop studies: running seeds, CSV + markdown tables, plots."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

COLUMNS = (
    ("seed", "seed", "{:d}"),
    ("reached", "reached goal", "{}"),
    ("time_to_goal", "time to goal (s)", "{:.2f}"),
    ("replans", "replans", "{:d}"),
    ("plan_failures", "failed plans", "{:d}"),
    ("min_signed_distance", "min signed distance (m)", "{:.3f}"),
    ("driven_length", "driven length (m)", "{:.2f}"),
    ("planned_length", "first plan, polyline (m)", "{:.2f}"),
    ("refined_length", "first plan, refined (m)", "{:.2f}"),
    ("refined_plans", "plans refined", "{:d}"),
    ("unrefined_plans", "plans as polylines", "{:d}"),
    ("refinement_change", "median length change by refinement", "{:+.2%}"),
    ("sim_time", "simulated (s)", "{:.2f}"),
    ("wall_time", "wall clock (s)", "{:.2f}"),
    ("real_time_factor", "real-time factor", "{:.2f}"),
    ("planning_wall_time", "planning wall clock (s)", "{:.2f}"),
)


def _atomic_write(path: Path, text: str) -> None:
    """``text`` into a temporary sibling renamed over ``path``; the temporary file never outlives a failure."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def result_row(result) -> dict:
    return {key: getattr(result, key) for key, _, _ in COLUMNS}


def write_tables(rows: list[dict], out: Path, title: str, notes: list[str]) -> str:
    """``runs.csv`` and ``summary.md`` in ``out``; returns the markdown."""
    out.mkdir(parents=True, exist_ok=True)
    lines = [",".join(k for k, _, _ in COLUMNS)]
    for r in rows:
        lines.append(",".join(str(r[k]) for k, _, _ in COLUMNS))
    _atomic_write(out / "runs.csv", "\n".join(lines) + "\n")
    md = [f"# {title}", "", "| " + " | ".join(h for _, h, _ in COLUMNS) + " |",
          "|" + "---|" * len(COLUMNS)]
    for r in rows:
        cells = []
        for k, _, fmt in COLUMNS:
            v = r[k]
            cells.append("-" if isinstance(v, float) and math.isnan(v) else fmt.format(v))
        md.append("| " + " | ".join(cells) + " |")
    reached = [r for r in rows if r["reached"]]
    md += ["", f"- reached the goal: {len(reached)} / {len(rows)}",
           f"- minimum signed distance over all runs: {min(r['min_signed_distance'] for r in rows):.3f} m"
           + (" (no collision)" if min(r["min_signed_distance"] for r in rows) > 0 else " (COLLISION)")]
    if reached:
        t = np.array([r["time_to_goal"] for r in reached])
        md.append(f"- time to goal: median {np.median(t):.2f} s (range {t.min():.2f}-{t.max():.2f})")
    rtf = np.array([r["real_time_factor"] for r in rows])
    md.append(f"- real-time factor: median {np.median(rtf):.2f} (range {rtf.min():.2f}-{rtf.max():.2f})")
    rp = np.array([r["replans"] for r in rows])
    md.append(f"- replans: median {np.median(rp):.0f} (range {rp.min()}-{rp.max()})")
    md += [""] + [f"- {n}" for n in notes]
    text = "\n".join(md) + "\n"
    _atomic_write(out / "summary.md", text)
    return text


def plot_runs(results, scenario, out_png: Path, title: str, snapshot_times=(), sensors=None) -> None:
    """Top view: obstacles (static grey; moving ones at ``snapshot_times``, red, fading), the
    sensors' coverage discs (``sensors``, a SensorField, if given) and each run's path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    env = scenario.environment()
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(13, 6), gridspec_kw={"width_ratios": [1.1, 1]})

    band_top = 0.58 + scenario.safe_distance  # the folded robot's height band (docs/simulation.md)

    def overhead(z_lo):
        return scenario.dim == 3 and z_lo > band_top

    def draw(obstacles, colour, alpha):
        # 3D: obstacles entirely above the robot's height band only as dashed outlines.
        for s in obstacles.spheres:
            up = overhead(s.center[2] - s.radius) if scenario.dim == 3 else False
            ax.add_patch(Circle(s.center[:2], s.radius, color=colour, alpha=alpha, lw=1 if up else 0,
                                fill=not up, ls="--"))
        for b in obstacles.boxes:
            lo, hi = np.asarray(b.lower)[:2], np.asarray(b.upper)[:2]
            up = overhead(b.lower[2]) if scenario.dim == 3 else False
            ax.add_patch(Rectangle(lo, *(hi - lo), color=colour, alpha=alpha, lw=1 if up else 0, fill=not up,
                                   ls="--"))

    if sensors is not None and len(sensors):
        for k, (xy, radius) in enumerate(zip(np.asarray(sensors.positions)[:, :2], sensors.radii)):
            ax.add_patch(Circle(xy, radius, facecolor="#cfe3ff", edgecolor="#6f9ad8", lw=0.6, alpha=0.5,
                                zorder=0, label=f"sensor coverage ({len(sensors)})" if k == 0 else None))
        ax.plot(*np.asarray(sensors.positions)[:, :2].T, "+", color="#3060b0", ms=5, zorder=1, label="sensor")
    draw(env.static, "0.55", 0.9)
    times = list(snapshot_times) or [0.0]
    for k, t in enumerate(times):
        moving = env.obstacles_at(t)
        dyn = type(moving)(moving.dim, moving.spheres[len(env.static.spheres):],
                           moving.boxes[len(env.static.boxes):])
        draw(dyn, "tab:red", 0.15 + 0.5 * (k + 1) / len(times))
    for r in results:
        log = r.base_log
        ax.plot(log[:, 1], log[:, 2], lw=1.2, label=f"seed {r.seed}" + ("" if r.reached else " (not reached)"))
    ax.plot(*scenario.start[:2], "go", ms=8, label="start")
    ax.plot(*scenario.goal[:2], "r*", ms=12, label="goal")
    ax.set_xlim(scenario.lower[0], scenario.upper[0])
    ax.set_ylim(scenario.lower[1], scenario.upper[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title + ("\n(dashed: above the robot's height band)" if scenario.dim == 3 else ""), fontsize=10)
    ax.legend(fontsize=7, loc="upper left")
    for r in results:
        d = r.distance_log
        ax2.plot(d[:, 0], d[:, 1], lw=1.0, label=f"seed {r.seed}")
    ax2.axhline(0.0, color="k", lw=0.8)
    ax2.set_xlabel("t (s)")
    ax2.set_ylabel("min signed distance robot-obstacles (m)")
    ax2.set_ylim(bottom=min(-0.05, min(float(r.distance_log[:, 1].min()) for r in results) - 0.05),
                 top=min(3.0, max(float(r.distance_log[:, 1].max()) for r in results) + 0.1))
    ax2.set_title("clearance over the run (Drake signed distance)")
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)


def run_study(*, scenario, config, seeds, out: Path, title: str, notes: list[str], meshcat_live: bool,
              record: bool, snapshot_times=()) -> list:
    """Simulate every seed; tables, plot and (optionally) the recording of each run in ``out``.

    ``scenario`` is in its own units; ``config.metres_per_unit`` scales it (once, in build_closed_loop)."""
    import dataclasses

    from ptm_drake.systems.closed_loop import build_closed_loop, simulate

    meshcat = None
    if meshcat_live or record:
        from pydrake.geometry import StartMeshcat

        meshcat = StartMeshcat()
    results = []
    for seed in seeds:
        cfg = dataclasses.replace(config, seed=int(seed))
        if meshcat is not None:
            meshcat.Delete()
        loop = build_closed_loop(scenario, config=cfg, meshcat=meshcat, record=record)
        page = out / f"seed{seed}.html" if record else None
        result = simulate(loop, progress=True, description=f"{scenario.name} seed {seed}", record_path=page)
        results.append(result)
        print(f"seed {seed}: reached={result.reached} t_goal={result.time_to_goal:.2f} s replans={result.replans} "
              f"min_sd={result.min_signed_distance:.3f} m rtf={result.real_time_factor:.2f}"
              + (f" page={page} ({page.stat().st_size / 1e6:.1f} MB)" if page is not None and page.exists() else ""))
        write_tables([result_row(r) for r in results], out, title, notes)  # after every run: nothing lost
    plot_runs(results, metric_scenario(scenario, config), out / "runs.png", title, snapshot_times)
    return results


def metric_scenario(scenario, config):
    """The scenario as the closed loop runs it: in metres (``config.metres_per_unit``)."""
    return scenario if config.metres_per_unit == 1.0 else scenario.scaled(config.metres_per_unit)
