"""Mobile manipulation with the barrier on and off (docs/barrier.md, "A mobile-manipulation task").

The robot carries its arm forward (``--arm-pose``, default :data:`CARRY_POSE`)
while the base drives through studies/scenarios/mobile_manipulation.yaml:
past a shelf board at arm height, a tray moving across the route at arm
height, and under a doorway beam 0.13 m above the carried arm. Each seed
runs once per barrier gain (``--gains``, 0 = off); the barrier acts on the
arm (arm torques) and on the base (wheel torques, ``SimulationConfig.barrier_on_base``).

Measured per run: task success (the goal reached and no collision, i.e.
Drake's least robot-obstacle signed distance >= 0 over the run), the least
arm-obstacle and base-obstacle signed distance, the time to goal. Writes
``runs.csv``, ``summary.md`` and ``distances.png`` (the least arm and base
distance per run, and the arm's distance over time) to ``--out``.

    python -m studies.mobile_manipulation --seeds 0 1 2 --gains 0 20 200 --out results/mobile_manipulation
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

CARRY_POSE = (0.0, 0.8, 0.4, -1.2, 0.0, 0.0)
"""The arm held forward at arm height: the robot's envelope is 0.52 m in radius (0.45 folded) and
0.92 m high (0.58 folded)."""
SCENARIO = Path(__file__).parent / "scenarios" / "mobile_manipulation.yaml"

COLUMNS = (
    ("gain", "barrier gain P^k (N)", "{:g}"),
    ("seed", "seed", "{:d}"),
    ("success", "success", "{}"),
    ("reached", "reached goal", "{}"),
    ("time_to_goal", "time to goal (s)", "{:.2f}"),
    ("min_arm_distance", "least arm-obstacle distance (m)", "{:.3f}"),
    ("min_base_distance", "least base-obstacle distance (m)", "{:.3f}"),
    ("min_signed_distance", "least robot-obstacle distance (m)", "{:.3f}"),
    ("replans", "replans", "{:d}"),
    ("real_time_factor", "real-time factor", "{:.2f}"),
)


def run_one(scenario, *, seed: int, gain: float, arm_pose, duration: float, progress: bool,
            barrier_safe_distance: float = 0.3) -> dict:
    from ptm_drake.systems.closed_loop import SimulationConfig, build_closed_loop, simulate

    config = SimulationConfig(seed=seed, barrier_gain=gain, arm_pose=tuple(arm_pose), duration=duration,
                              predictor=False, barrier_safe_distance=barrier_safe_distance)
    result = simulate(build_closed_loop(scenario, config=config), progress=progress,
                      description=f"gain {gain:g} seed {seed}")
    row = {"gain": float(gain), "seed": seed, "reached": result.reached,
           "success": bool(result.reached and result.min_signed_distance >= 0.0),
           "time_to_goal": result.time_to_goal, "min_arm_distance": result.min_arm_distance,
           "min_base_distance": result.min_base_distance, "min_signed_distance": result.min_signed_distance,
           "replans": result.replans, "real_time_factor": result.real_time_factor}
    return row, result


def _cell(value, fmt: str) -> str:
    return "-" if isinstance(value, float) and math.isnan(value) else fmt.format(value)


def tables(rows: list[dict]) -> tuple[str, str]:
    """(csv, markdown) of the runs, and per gain a summary line."""
    csv = [",".join(k for k, _, _ in COLUMNS)] + [",".join(str(r[k]) for k, _, _ in COLUMNS) for r in rows]
    md = ["| " + " | ".join(h for _, h, _ in COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    md += ["| " + " | ".join(_cell(r[k], f) for k, _, f in COLUMNS) + " |" for r in rows]
    md += ["", "| barrier gain (N) | success | time to goal, median (s) | least arm distance, min / median (m) "
               "| least base distance, min / median (m) |", "|---|---|---|---|---|"]
    for gain in sorted({r["gain"] for r in rows}):
        mine = [r for r in rows if r["gain"] == gain]
        times = [r["time_to_goal"] for r in mine if r["reached"]]
        arm = [r["min_arm_distance"] for r in mine]
        base = [r["min_base_distance"] for r in mine]
        md.append(f"| {gain:g} | {sum(r['success'] for r in mine)}/{len(mine)} | "
                  f"{np.median(times):.2f} | " if times else f"| {gain:g} | {sum(r['success'] for r in mine)}/{len(mine)} | - | ")
        md[-1] += f"{min(arm):.3f} / {np.median(arm):.3f} | {min(base):.3f} / {np.median(base):.3f} |"
    return "\n".join(csv) + "\n", "\n".join(md) + "\n"


def plot(rows: list[dict], traces: dict, paths: dict, scenario, path: Path, d_safe: float = 0.3) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gains = sorted({r["gain"] for r in rows})
    colours = {g: c for g, c in zip(gains, ("tab:grey", "tab:orange", "tab:red", "tab:purple", "tab:blue"))}
    fig, (ax0, ax1, ax2) = plt.subplots(1, 3, figsize=(18, 5))
    from matplotlib.patches import Rectangle

    for box in scenario.environment().obstacles_at(0.0).boxes:
        lo, hi = np.asarray(box.lower), np.asarray(box.upper)
        ax0.add_patch(Rectangle(lo[:2], *(hi - lo)[:2], facecolor="0.8", edgecolor="0.4",
                                alpha=0.6 if lo[2] > 0 else 1.0))
        ax0.text(*(0.5 * (lo + hi))[:2], f"z {lo[2]:g}-{hi[2]:g}", ha="center", va="center", fontsize=7)
    for g in gains:
        mine = [r for r in rows if r["gain"] == g]
        label = "barrier off" if g == 0 else f"barrier on, P^k = {g:g} N"
        ax1.scatter([r["min_base_distance"] for r in mine], [r["min_arm_distance"] for r in mine],
                    edgecolors=colours[g], facecolors="none", label=label, s=30 + 60 * gains.index(g),
                    marker="osD^v"[gains.index(g) % 5])  # hollow, growing: equal points stay visible
        for n, ((gg, _), xy) in enumerate(p for p in paths.items() if p[0][0] == g):
            ax0.plot(xy[:, 0], xy[:, 1], color=colours[g], lw=1, label=label if n == 0 else None)
        for seed, (t, d) in traces.items():
            if seed[0] == g:
                ax2.plot(t, d, color=colours[g], lw=1, alpha=0.8, label=label if seed[1] == min(
                    s for gg, s in traces if gg == g) else None)
    ax0.set_xlim(scenario.lower[0], scenario.upper[0])
    ax0.set_ylim(scenario.lower[1], scenario.upper[1])
    ax0.set_aspect("equal")
    ax0.set_xlabel("x (m)")
    ax0.set_ylabel("y (m)")
    ax0.set_title("base paths (grey: obstacles, their z extents in m)")
    ax0.legend(loc="lower center", fontsize=8)
    ax1.axhline(0.0, color="k", lw=0.8)
    ax1.axvline(0.0, color="k", lw=0.8)
    ax1.set_xlabel("least base-obstacle signed distance over the run (m)")
    ax1.set_ylabel("least arm-obstacle signed distance over the run (m)")
    ax1.set_title("one point per run (seed)")
    ax1.legend()
    ax2.axhline(0.0, color="k", lw=0.8)
    ax2.axhline(d_safe, color="k", lw=0.8, ls="--", label=f"barrier's d_safe ({d_safe:g} m)")
    ax1.axhline(d_safe, color="k", lw=0.8, ls="--")
    ax2.set_ylim(-0.1, 1.0)
    ax2.set_xlabel("simulated time (s)")
    ax2.set_ylabel("arm-obstacle signed distance (m)")
    ax2.set_title("the arm's clearance over time")
    ax2.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--gains", type=float, nargs="+", default=[0.0, 20.0, 200.0],
                        help="barrier gains P^k (N); 0 = barrier off")
    parser.add_argument("--arm-pose", type=float, nargs=6, default=list(CARRY_POSE), metavar="Q")
    parser.add_argument("--scenario", type=Path, default=SCENARIO)
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--barrier-safe-distance", type=float, default=0.3, help="the barrier's d_safe (m)")
    parser.add_argument("--out", type=Path, default=Path("results/mobile_manipulation"))
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)

    from tqdm import tqdm

    from ptm_drake.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    args.out.mkdir(parents=True, exist_ok=True)
    rows, traces, paths = [], {}, {}
    runs = [(g, s) for s in args.seeds for g in args.gains]
    for gain, seed in tqdm(runs, desc="runs", disable=args.no_progress):
        row, result = run_one(scenario, seed=seed, gain=gain, arm_pose=args.arm_pose, duration=args.duration,
                              progress=not args.no_progress, barrier_safe_distance=args.barrier_safe_distance)
        rows.append(row)
        traces[(gain, seed)] = (result.arm_distance_log[:, 0], result.arm_distance_log[:, 1])
        paths[(gain, seed)] = result.base_log[:, 1:3]
    rows.sort(key=lambda r: (r["gain"], r["seed"]))
    csv, md = tables(rows)
    (args.out / "runs.csv").write_text(csv, encoding="utf-8")
    title = (f"# Mobile manipulation, barrier on and off\n\n`python -m studies.mobile_manipulation --seeds "
             f"{' '.join(map(str, args.seeds))} --gains {' '.join(f'{g:g}' for g in args.gains)} --scenario "
             f"{args.scenario} --barrier-safe-distance {args.barrier_safe_distance:g}`; arm pose "
             f"{tuple(args.arm_pose)}; success = goal reached and least robot-obstacle signed distance >= 0.\n\n")
    (args.out / "summary.md").write_text(title + md, encoding="utf-8")
    plot(rows, traces, paths, scenario, args.out / "distances.png", args.barrier_safe_distance)
    print(md)
    print(f"wrote {args.out / 'runs.csv'}, {args.out / 'summary.md'}, {args.out / 'distances.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
