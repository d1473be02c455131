"""The README's compact tables from a sweep's records (``runs.jsonl`` of ``ptm-drake bench``).

    python -m benchmarks.readme_tables results/bench/suite               # scene x planner cells
    python -m benchmarks.readme_tables results/bench/hard-scenes --ratio irpa ompl:RRTConnect

A cell is: solved/runs, median planning time (ms; failures count at their full time),
median length / reference over solved runs. ``--ratio A B`` adds, per scene, A's median
time over B's (the issue's "first path no slower than OMPL RRTConnect" figure), and the
rows end with totals. ``--planners P ...`` orders the columns (default: as the records first
name them, which with several workers is the order runs finished in).
"""

from __future__ import annotations

import argparse
import json
import statistics
from collections import defaultdict
from pathlib import Path


def _records(directory: Path) -> list[dict]:
    lines = (directory / "runs.jsonl").read_text(encoding="utf-8").splitlines()
    return [json.loads(line) for line in lines if line.strip()]


def _cell(runs: list[dict]) -> tuple[str, float]:
    solved = [r for r in runs if r["success"]]
    time_ms = 1000 * statistics.median(r["planning_time_s"] for r in runs)
    text = f"{len(solved)}/{len(runs)}, {time_ms:.0f}" if time_ms >= 10 else f"{len(solved)}/{len(runs)}, {time_ms:.1f}"
    refs = [r["path_length"] / r["reference_length"] for r in solved if r.get("reference_length")]
    if refs:
        text += f", {statistics.median(refs):.2f}x"
    return text, time_ms


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("directory", type=Path)
    ap.add_argument("--ratio", nargs=2, metavar=("A", "B"))
    ap.add_argument("--planners", nargs="+", metavar="P", help="the columns, in this order (these planners only)")
    args = ap.parse_args(argv)
    records = _records(args.directory)
    scenes, planners = [], []
    cells = defaultdict(list)
    for r in records:
        if r["scenario"] not in scenes:
            scenes.append(r["scenario"])
        if r["planner"] not in planners:
            planners.append(r["planner"])
        cells[r["scenario"], r["planner"]].append(r)
    if args.planners:
        unknown = [p for p in args.planners if p not in planners]
        if unknown:
            ap.error(f"--planners: no records of {', '.join(unknown)} (recorded: {', '.join(planners)})")
        planners = list(args.planners)
    header = ["scene (reference length)", *planners] + ([f"{args.ratio[0]} / {args.ratio[1]} time"] if args.ratio else [])
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    totals = defaultdict(lambda: [0, 0])
    for scene in scenes:
        ref = next((r.get("reference_length") for r in records if r["scenario"] == scene), None)
        row = [f"{scene} ({ref:.1f})" if ref else scene]
        times = {}
        for p in planners:
            runs = cells[scene, p]
            if not runs:
                row.append("-")
                continue
            text, times[p] = _cell(runs)
            row.append(text)
            totals[p][0] += sum(r["success"] for r in runs)
            totals[p][1] += len(runs)
        if args.ratio:
            a, b = args.ratio
            row.append(f"{times[a] / times[b]:.2f}" if a in times and b in times and times[b] > 0 else "-")
        print("| " + " | ".join(row) + " |")
    last = ["**solved, all scenes**"] + [f"**{totals[p][0]}/{totals[p][1]}**" for p in planners]
    print("| " + " | ".join(last + ([""] if args.ratio else [])) + " |")


if __name__ == "__main__":
    main()
