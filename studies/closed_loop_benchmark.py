"""Closed-loop benchmark: randomised dynamic scenes x variants of the closed loop.

Every scene is drawn from an explicit seed (``--seed`` and the scene's index):
a 16 x 10 x 3 m room, start on the left, goal on the right, floor-standing
static clutter at one of three densities, one to three obstacles that move
across the robot's route (velocity perpendicular to it, reflected by the
room's walls) at one of three speeds, and, in every other scene, obstacles at
arm height (a beam across the room to drive under, a shelf board sticking out
from a wall) which the robot passes carrying its arm forward
(studies/mobile_manipulation.py's pose). Each scene runs once per variant
with the same run seed (and every replan bounded by ``PLAN_ITERATIONS``
iterations), so the variants differ only in the part they change:

- ``full``: every part acting: the shipped defaults (the Markov monitor's
  governor, the Classification LSTM's next position for the safety curve,
  the barrier on arm and base) plus the obstacle prediction
  (``predict_obstacles``, off by default);
- ``reactive``: the shipped defaults, i.e. full without the obstacle
  prediction (replans after a blocked cell, not before a predicted conflict);
- ``no-monitor``: full, the monitor observing but not acting (no governor);
- ``no-barrier``: full, the barrier penalty's gain 0;
- ``no-predictor``: full without the Classification LSTM (the monitor's next
  position from constant velocity);
- ``rrt-connect``: full with RRT-Connect instead of IRPA, its path shortened
  by the common simplifier (``IrpaPlannerConfig.simplify``) as every
  planner's is in the fair benchmark, then refined and tracked as IRPA's.

A run counts a collision when Drake's least robot-obstacle signed distance
over the run is below 0. Results go to ``OUT/runs.jsonl`` (one record per
run, flushed as it ends: a killed benchmark resumes with ``--resume``),
``OUT/summary.md`` and ``OUT/summary.png``.

    python -m studies.closed_loop_benchmark --scenes 50 --jobs 2
    python -m studies.closed_loop_benchmark --scenes 4 --variants full no-barrier --out /tmp/clb
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from studies.closed_loop_common import _atomic_write

OUT = Path(__file__).resolve().parents[1] / "results" / "closed_loop_benchmark"

ROOM = (16.0, 10.0, 3.0)
START = (1.0, 5.0, 0.5)
GOAL = (15.0, 5.0, 0.5)
CROSSING_SPEEDS = (0.3, 0.6, 1.0)
"""m/s of the obstacles that cross the route (scene i: CROSSING_SPEEDS[i % 3])."""
CLUTTER_COUNTS = (3, 6, 10)
"""Floor-standing static boxes (scene i: CLUTTER_COUNTS[(i // 3) % 3])."""
CROSSER_COUNTS = (1, 2, 3)
BEAM_BOTTOM = 1.5
"""Height (m) of a beam's underside: above the carrying robot's band (0.92 m + d_safe) even after the
sensor map's cells, so the base drives under it (studies/scenarios/mobile_manipulation.yaml's doorway)."""
BOARD_HEIGHT = (0.70, 0.78)
"""A shelf board at arm height (m): in the carrying robot's band, so the planner keeps it clear."""
PLAN_ITERATIONS = 5000
"""Iterations of one replan in every variant (the shipped default is 20000): a replan that cannot
succeed (the goal or the start covered by a crossing obstacle) then costs a quarter of the wall
clock; every variant alike."""
KEEP_CLEAR = 1.6
"""No obstacle comes within this (m) of the start or the goal."""


@dataclasses.dataclass(frozen=True)
class SceneSpec:
    """What varies between the benchmark's scenes (recorded with every run)."""

    index: int
    crossing_speed: float
    clutter: int
    crossers: int
    beam: bool


def scene_spec(index: int) -> SceneSpec:
    return SceneSpec(index=index, crossing_speed=CROSSING_SPEEDS[index % 3],
                     clutter=CLUTTER_COUNTS[(index // 3) % 3], crossers=CROSSER_COUNTS[(index // 9) % 3],
                     beam=index % 2 == 1)


ROBOT_CRUISE_SPEED = 0.8
"""m/s: about the robot's average speed on a free route (to time the crossings)."""
CROSSER_RADIUS = 0.45


def crossing_start(y_cross: float, velocity: float, arrival: float, lo: float, hi: float) -> tuple[float, float]:
    """Start coordinate and velocity of an obstacle bouncing between lo and hi that is at
    ``y_cross`` at time ``arrival`` (the environment folds c0 + v t into [lo, hi])."""
    span = hi - lo
    z = (y_cross - lo - velocity * arrival) % (2.0 * span)
    return (lo + z, velocity) if z <= span else (lo + 2.0 * span - z, -velocity)


def _clear_of_endpoints(lower, upper) -> bool:
    for p in (START, GOAL):
        q = np.clip(np.asarray(p[:2]), lower, upper)
        if np.linalg.norm(q - np.asarray(p[:2])) < KEEP_CLEAR:
            return False
    return True


MAX_DRAWS = 20
"""Draws of one scene tried for a static passage (:func:`scene_data`)."""


def scene_data(spec: SceneSpec, seed: int) -> dict:
    """The scenario (as the YAML's mapping) of ``spec``: the first of the draws
    ``default_rng([seed, spec.index])``, ``default_rng([seed, spec.index, 1])``, ... that has a
    static passage (:func:`has_static_passage`: a scene without one is solved by no loop that
    keeps d_safe, so it measures nothing). Its description names a draw past the first."""
    for draw in range(MAX_DRAWS):
        data = _draw_scene(spec, seed, draw)
        if has_static_passage(spec, data):
            if draw:
                data["description"] += f" (draw {draw}: the earlier draws have no passage)"
            return data
    raise RuntimeError(f"closed-loop benchmark scene {spec.index} (seed {seed}): no passage in {MAX_DRAWS} draws")


def _draw_scene(spec: SceneSpec, seed: int, draw: int) -> dict:
    """One draw of ``spec``'s scenario, from ``default_rng([seed, spec.index])`` (draw 0) or
    ``default_rng([seed, spec.index, draw])``."""
    rng = np.random.default_rng([seed, spec.index] + ([draw] if draw else []))
    obstacles = []
    while len(obstacles) < spec.clutter:
        size = rng.uniform(0.5, 1.4, size=2)
        lo = rng.uniform([2.5, 0.0], [ROOM[0] - 2.5 - size[0], ROOM[1] - size[1]])
        hi = lo + size
        if _clear_of_endpoints(lo, hi):
            obstacles.append({"type": "box", "min": [round(float(lo[0]), 2), round(float(lo[1]), 2), 0.0],
                              "max": [round(float(hi[0]), 2), round(float(hi[1]), 2), 1.5]})
    if spec.beam:
        # A beam across the room that the carrying robot drives under, and a shelf board at arm
        # height sticking out from one wall towards the route.
        x = float(rng.uniform(5.0, 11.0))
        obstacles.append({"type": "box", "min": [round(x, 2), 0.0, BEAM_BOTTOM],
                          "max": [round(x + 0.3, 2), ROOM[1], BEAM_BOTTOM + 0.15]})
        x = float(rng.uniform(3.0, 10.0))
        reach = float(rng.uniform(2.5, 3.8))
        side = rng.random() < 0.5
        y0, y1 = (0.0, reach) if side else (ROOM[1] - reach, ROOM[1])
        obstacles.append({"type": "box", "min": [round(x, 2), round(y0, 2), BOARD_HEIGHT[0]],
                          "max": [round(x + 2.0, 2), round(y1, 2), BOARD_HEIGHT[1]]})
    dynamic = []
    xs = np.sort(rng.uniform(4.0, 12.0, size=spec.crossers))
    for x in xs:
        # Timed to cross the straight route about when the robot gets there.
        arrival = 1.0 + (float(x) - START[0]) / ROBOT_CRUISE_SPEED + float(rng.uniform(-1.5, 1.5))
        direction = 1.0 if rng.random() < 0.5 else -1.0
        y, vy = crossing_start(START[1], direction * spec.crossing_speed, arrival, CROSSER_RADIUS,
                               ROOM[1] - CROSSER_RADIUS)
        dynamic.append({"type": "sphere", "center": [round(float(x), 2), round(y, 3), 0.5],
                        "radius": CROSSER_RADIUS, "velocity": [0.0, vy, 0.0]})
    return {
        "name": f"clb-{spec.index:03d}",
        "description": (f"closed-loop benchmark scene {spec.index} (seed {seed}): {spec.clutter} boxes, "
                        f"{spec.crossers} crossing at {spec.crossing_speed} m/s"
                        + (", beam at arm height" if spec.beam else "")),
        "dim": 3, "bounds": [[0.0, ROOM[0]], [0.0, ROOM[1]], [0.0, ROOM[2]]],
        "start": list(START), "goal": list(GOAL), "goal_tolerance": 0.3, "safe_distance": 0.2,
        "obstacles": obstacles, "dynamic_obstacles": dynamic,
    }


def has_static_passage(spec: SceneSpec, data: dict, spacing: float = 0.02) -> bool:
    """Is there a path from start to goal for the planner's robot disc (its radius: the
    carried robot's envelope, at least the planner's ``robot_radius``) keeping the scene's
    d_safe from the exact static obstacles of ``data`` (a scenario mapping) that meet its
    height band (the moving obstacles ignored)? On a lattice of ``spacing`` (8-connected
    points farther than the inflation from every obstacle, inside the room less the radius)."""
    from scipy.ndimage import label

    from ptm_drake.systems.closed_loop import planner_config

    safe = float(data["safe_distance"])
    planner = planner_config(base_config(spec, 1.0), safe)
    radius, top = planner.robot_radius, planner.z_band[1]
    inflation = radius + safe
    axes = [np.arange(radius, extent - radius + 1e-9, spacing) for extent in ROOM[:2]]
    blocked = np.zeros((len(axes[0]), len(axes[1])), dtype=bool)
    for o in data["obstacles"]:
        if o["min"][2] >= top or o["max"][2] <= 0.0:
            continue
        lo, hi = np.asarray(o["min"][:2], float), np.asarray(o["max"][:2], float)
        # Only the lattice points within the inflation of the box's bounding square can be blocked by it.
        window = [slice(int(np.searchsorted(a, l - inflation)), int(np.searchsorted(a, h + inflation, "right")))
                  for a, l, h in zip(axes, lo, hi)]
        points = np.stack(np.meshgrid(axes[0][window[0]], axes[1][window[1]], indexing="ij"), axis=-1)
        gap = np.maximum(np.maximum(lo - points, points - hi), 0.0)
        blocked[tuple(window)] |= np.linalg.norm(gap, axis=-1) <= inflation
    labels, _ = label(~blocked, structure=np.ones((3, 3), dtype=bool))

    def at(p):
        return labels[tuple(int(round((c - radius) / spacing)) for c in p[:2])]

    return bool(at(START) != 0 and at(START) == at(GOAL))


def make_scene(spec: SceneSpec, seed: int):
    from ptm_drake.scenario import parse_scenario

    return parse_scenario(scene_data(spec, seed), source=f"closed-loop benchmark scene {spec.index}")


def base_config(spec: SceneSpec, duration: float):
    """The shipped defaults, replans bounded by ``PLAN_ITERATIONS``; in a scene with a beam the
    robot carries its arm forward (the mobile-manipulation study's pose), so the beam is at arm
    height."""
    from ptm_drake.systems.closed_loop import SimulationConfig
    from studies.mobile_manipulation import CARRY_POSE

    base = SimulationConfig(duration=duration, arm_pose=CARRY_POSE if spec.beam else None)
    return dataclasses.replace(base, planner=dataclasses.replace(base.planner, max_iterations=PLAN_ITERATIONS))


def _variant_full(cfg):
    return dataclasses.replace(cfg, predict_obstacles=True)


def _variant_reactive(cfg):
    return cfg


def _variant_no_monitor(cfg):
    return dataclasses.replace(_variant_full(cfg), monitor_acts=False)


def _variant_no_barrier(cfg):
    return dataclasses.replace(_variant_full(cfg), barrier_gain=0.0)


def _variant_no_predictor(cfg):
    return dataclasses.replace(_variant_full(cfg), predictor=False)


def _variant_rrt_connect(cfg):
    return dataclasses.replace(_variant_full(cfg), planner=dataclasses.replace(
        cfg.planner, planner="rrt_connect", planner_options=(), simplify=True))


def _variant_known_cells(cfg):
    return dataclasses.replace(_variant_full(cfg), known_obstacles_exact=False)


VARIANTS = {
    "full": _variant_full,
    "reactive": _variant_reactive,
    "no-monitor": _variant_no_monitor,
    "no-barrier": _variant_no_barrier,
    "no-predictor": _variant_no_predictor,
    "rrt-connect": _variant_rrt_connect,
    "known-cells": _variant_known_cells,
}
DEFAULT_VARIANTS = ("full", "reactive", "no-monitor", "no-barrier", "no-predictor", "rrt-connect")
"""The issue's six; ``known-cells`` (full with the known obstacles as the sensor map's cells,
``known_obstacles_exact: false``) is run on request."""


def run_one(index: int, variant: str, seed: int, duration: float) -> dict:
    """One closed-loop run; the record written to runs.jsonl."""
    from ptm_drake.systems.closed_loop import build_closed_loop, simulate

    spec = scene_spec(index)
    scenario = make_scene(spec, seed)
    config = dataclasses.replace(VARIANTS[variant](base_config(spec, duration)), seed=seed * 1000 + index)
    result = simulate(build_closed_loop(scenario, config=config), progress=False)
    return {
        "scene": index, "variant": variant, **dataclasses.asdict(spec), "seed": config.seed,
        "reached": result.reached, "collision": bool(result.min_signed_distance < 0.0),
        "min_signed_distance": result.min_signed_distance, "min_arm_distance": result.min_arm_distance,
        "min_base_distance": result.min_base_distance,
        "time_to_goal": result.time_to_goal if result.reached else None,
        "replans": result.replans, "plan_failures": result.plan_failures,
        "real_time_factor": result.real_time_factor, "wall_time": result.wall_time,
        "sim_time": result.sim_time,
    }


def _done(path: Path) -> set[tuple[int, str]]:
    if not path.exists():
        return set()
    done = set()
    with path.open(encoding="utf-8") as f:
        for line in f:
            if line.strip():
                r = json.loads(line)
                done.add((r["scene"], r["variant"]))
    return done


def read_records(path: Path) -> list[dict]:
    with path.open(encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]


def complete_scenes(records: list[dict], variants) -> list[dict]:
    """The records of the scenes that every variant ran (the comparison stays paired when a
    benchmark was stopped early)."""
    ran: dict[int, set] = {}
    for r in records:
        ran.setdefault(r["scene"], set()).add(r["variant"])
    keep = {scene for scene, done in ran.items() if set(variants) <= done}
    return [r for r in records if r["scene"] in keep]


def _median(values) -> float:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return float(np.median(v)) if v else math.nan


def summary_rows(records: list[dict], variants) -> list[dict]:
    rows = []
    for name in variants:
        rs = [r for r in records if r["variant"] == name]
        if not rs:
            continue
        crossing = [r for r in rs if r["crossing_speed"] >= 0.6]
        rows.append({
            "variant": name, "runs": len(rs),
            "reached": sum(r["reached"] and not r["collision"] for r in rs),
            "collisions": sum(r["collision"] for r in rs),
            "least_sd": min(r["min_signed_distance"] for r in rs),
            "median_least_sd": _median(r["min_signed_distance"] for r in rs),
            "fast_crossing_collisions": sum(r["collision"] for r in crossing),
            "fast_crossing_runs": len(crossing),
            "time_to_goal": _median(r["time_to_goal"] for r in rs),
            "replans": _median(r["replans"] for r in rs),
            "rtf": _median(r["real_time_factor"] for r in rs),
        })
    return rows


def _table(rows: list[dict]) -> list[str]:
    lines = [
        "| variant | runs | success | collisions | collisions, crossings >= 0.6 m/s | least signed distance (m) "
        "| median least signed distance (m) | time to goal (s) | replans | real-time factor |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['runs']} | {r['reached']}/{r['runs']} ({100 * r['reached'] / r['runs']:.0f} %) "
            f"| {r['collisions']} | {r['fast_crossing_collisions']}/{r['fast_crossing_runs']} | {r['least_sd']:.3f} "
            f"| {r['median_least_sd']:.3f} | {r['time_to_goal']:.1f} | {r['replans']:.0f} | {r['rtf']:.2f} |")
    return lines


def summary_markdown(rows: list[dict], command: str, scenes: int | None = None) -> str:
    """The summary page: ``rows`` over every scene."""
    lines = [
        "# Closed-loop benchmark", "", f"`{command}`", "",
        *([f"{scenes} scenes that every variant ran.", ""] if scenes is not None else []),
        "Success: reached the goal without a collision (Drake signed distance >= 0 throughout). "
        "Medians over the runs; time to goal over the runs that reached it. Every scene has a "
        "static passage for the robot's disc + d_safe (a draw without one is replaced by the next).", "",
        *_table(rows),
    ]
    return "\n".join(lines) + "\n"


def plot_summary(records: list[dict], variants, out_png: Path) -> None:
    import matplotlib.pyplot as plt

    names = [v for v in variants if any(r["variant"] == v for r in records)]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
    speeds = sorted({r["crossing_speed"] for r in records})
    width = 0.8 / max(1, len(names))
    for k, name in enumerate(names):
        share = []
        for s in speeds:
            rs = [r for r in records if r["variant"] == name and r["crossing_speed"] == s]
            share.append(100.0 * np.mean([r["reached"] and not r["collision"] for r in rs]) if rs else np.nan)
        ax1.bar(np.arange(len(speeds)) + (k - (len(names) - 1) / 2) * width, share, width, label=name)
    ax1.set_xticks(np.arange(len(speeds)), [f"{s:g}" for s in speeds])
    ax1.set_xlabel("speed of the crossing obstacles (m/s)")
    ax1.set_ylabel("success (%)")
    ax1.set_ylim(0, 105)
    ax1.set_title("goal reached without collision")
    ax1.legend(fontsize=8, loc="lower left")
    data = [[r["min_signed_distance"] for r in records if r["variant"] == n] for n in names]
    ax2.boxplot(data)
    ax2.set_xticks(np.arange(1, len(names) + 1), names)
    ax2.axhline(0.0, color="k", lw=0.8, label="contact")
    ax2.set_ylabel("least robot-obstacle signed distance (m)")
    ax2.set_title("least signed distance per run")
    ax2.legend(fontsize=8)
    ax2.tick_params(axis="x", labelrotation=20)
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_png.with_name(f".{out_png.stem}.tmp.png")
    try:
        fig.savefig(tmp, dpi=110)
        os.replace(tmp, out_png)
    finally:
        tmp.unlink(missing_ok=True)
        plt.close(fig)


def main(argv=None) -> int:
    from tqdm import tqdm

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=50, help="number of scenes (default 50)")
    ap.add_argument("--start", type=int, default=0,
                    help="first scene index (default 0): --start 25 --scenes 50 runs scenes 25-49, for a second "
                         "process writing another --out; the scenes do not depend on it")
    ap.add_argument("--seed", type=int, default=0, help="benchmark seed: scenes and runs derive from it")
    ap.add_argument("--variants", nargs="+", default=list(DEFAULT_VARIANTS), choices=list(VARIANTS),
                    help=f"default: {' '.join(DEFAULT_VARIANTS)}")
    ap.add_argument("--duration", type=float, default=60.0, help="simulated-time limit per run (s)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--resume", action="store_true", help="keep OUT/runs.jsonl and run only what is missing")
    args = ap.parse_args(argv)
    if args.scenes < 1 or args.jobs < 1 or not (math.isfinite(args.duration) and args.duration > 0):
        ap.error("--scenes and --jobs must be >= 1 and --duration a finite number > 0")
    if not 0 <= args.start < args.scenes:
        ap.error("--start must be >= 0 and below --scenes")
    runs_path = args.out / "runs.jsonl"
    if runs_path.exists() and not args.resume:
        ap.error(f"{runs_path} exists: pass --resume to continue it, or choose another --out")
    args.out.mkdir(parents=True, exist_ok=True)
    done = _done(runs_path)
    todo = [(i, v) for i in range(args.start, args.scenes) for v in args.variants if (i, v) not in done]
    with runs_path.open("a", encoding="utf-8") as f, tqdm(total=len(todo), unit="run") as bar:
        if args.jobs == 1:
            outcomes = (run_one(i, v, args.seed, args.duration) for i, v in todo)
            for record in outcomes:
                f.write(json.dumps(record) + "\n")
                f.flush()
                bar.update()
        else:
            with ProcessPoolExecutor(args.jobs, mp_context=get_context("spawn")) as pool:
                futures = [pool.submit(run_one, i, v, args.seed, args.duration) for i, v in todo]
                for future in as_completed(futures):
                    f.write(json.dumps(future.result()) + "\n")
                    f.flush()
                    bar.update()
    records = complete_scenes([r for r in read_records(runs_path)
                               if r["scene"] < args.scenes and r["variant"] in args.variants], args.variants)
    # (a --start process summarises what its file holds; merge the files and --resume to summarise all)
    command = "python -m studies.closed_loop_benchmark " + " ".join(argv if argv is not None else os.sys.argv[1:])
    ran = sorted({r["scene"] for r in records})
    text = summary_markdown(summary_rows(records, args.variants), command.strip(), len(ran))
    _atomic_write(args.out / "summary.md", text)
    plot_summary(records, args.variants, args.out / "summary.png")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
