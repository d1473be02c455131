"""The closed loop's two speed-ups of this release, off and on, on the same benchmark runs.

Each closed-loop benchmark scene (``studies.closed_loop_benchmark``, variant ``full``) is run
twice in one worker process, one after the other (the order alternating from scene to scene):
with the barrier's pair-by-pair bounding-ball test (the loop it replaced, kept here as the
reference) and the occupancy field's window search on its numpy route
(``occupancy.COMPILED_WINDOW = False``), then with both as released. Prints per scene whether the
two records are identical (every field but the wall clock and the real-time factor), the CPU
seconds and the real-time factors, then the totals.

    python -m benchmarks.closed_loop_speedups --scenes 50 --jobs 2
"""
import argparse
import concurrent.futures as cf
import multiprocessing as mp
import statistics as st
import time


def _old_pairs(self, query, inspector, radius):
    """BarrierPenaltyTorque._filtered_pairs as it was: a Python loop over every pair."""
    import numpy as np

    import ptm_drake.systems.barrier_torque as bt

    for g in (*self._counted_ids, *self._filtered):
        if g not in radius:
            radius[g] = bt.bounding_radius(inspector.GetShape(g))
    arm = [(g, query.GetPoseInWorld(g).translation()) for g in self._counted_ids]
    out = []
    for o in self._filtered:
        p_o = query.GetPoseInWorld(o).translation()
        for g, p_g in arm:
            if np.linalg.norm(p_o - p_g) - radius[o] - radius[g] < self._d_safe:
                out.append(query.ComputeSignedDistancePairClosestPoints(g, o))
    return out


def pair(index: int, duration: float = 60.0) -> tuple[int, dict]:
    """(index, {"old": record, "new": record}) of one scene, each record with its process CPU."""
    import ptm_drake.occupancy as occupancy
    import ptm_drake.systems.barrier_torque as bt
    from studies.closed_loop_benchmark import run_one

    released = bt.BarrierPenaltyTorque._filtered_pairs
    out = {}
    try:
        for name in (("old", "new") if index % 2 == 0 else ("new", "old")):
            occupancy.COMPILED_WINDOW = name == "new"
            bt.BarrierPenaltyTorque._filtered_pairs = released if name == "new" else _old_pairs
            t0 = time.process_time()
            record = run_one(index, "full", 0, duration)
            record["cpu"] = time.process_time() - t0
            out[name] = record
    finally:
        occupancy.COMPILED_WINDOW = True
        bt.BarrierPenaltyTorque._filtered_pairs = released
    return index, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=50)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    if args.scenes < 1 or args.jobs < 1:
        ap.error("--scenes and --jobs must be >= 1")
    rows = []
    with cf.ProcessPoolExecutor(args.jobs, mp_context=mp.get_context("spawn")) as ex:
        for i, out in ex.map(pair, range(args.scenes)):
            o, w = out["old"], out["new"]
            same = all(o[k] == w[k] for k in o if k not in ("wall_time", "real_time_factor", "cpu"))
            rows.append((i, same, o["cpu"], w["cpu"], o["real_time_factor"], w["real_time_factor"]))
            print(f"scene {i}: {'identical' if same else 'DIFFERENT'} cpu {o['cpu']:.1f} -> {w['cpu']:.1f} s "
                  f"rtf {o['real_time_factor']:.2f} -> {w['real_time_factor']:.2f}", flush=True)
    print("identical", sum(r[1] for r in rows), "of", len(rows))
    print("cpu total", round(sum(r[2] for r in rows), 1), "->", round(sum(r[3] for r in rows), 1),
          "median ratio new/old", round(st.median(r[3] / r[2] for r in rows), 3))
    print("rtf median", round(st.median(r[4] for r in rows), 2), "->", round(st.median(r[5] for r in rows), 2),
          "runs >= 2:", sum(r[4] >= 2 for r in rows), "->", sum(r[5] >= 2 for r in rows),
          "least", round(min(r[4] for r in rows), 2), "->", round(min(r[5] for r in rows), 2))
    return 0 if all(r[1] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
