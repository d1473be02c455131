"""Fuzz the scenario loader, problem builder and two planners with mutated bundled scenarios.

    python benchmarks/fuzz_scenarios.py --cases 10000 [--seed 0] [--show 5]

Runs :class:`ptm_drake.bench.fuzz.Mutator` cases through
:func:`ptm_drake.bench.fuzz.run_case` (load or parse, build_problem, IRPA and
RRT-Connect under IterationLimit(50) | TimeLimit(0.2)) and prints the counts
by outcome (clean error / success / other exception / hang / overrun), the
slowest cases and examples of every outcome but the clean ones. Exit status 1
when any case ended otherwise than in a clean error or a success.
"""

from __future__ import annotations

import argparse
import collections
import sys
import tempfile
import time

from ptm_drake.bench.fuzz import OUTCOMES, Mutator, run_case

SLACK = 0.5
"""Added to the 0.1 s a plan may overrun its limit, for a loaded machine."""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--wall-bound", type=float, default=10.0, help="seconds per case before it counts as a hang")
    ap.add_argument("--show", type=int, default=5, help="examples printed per outcome")
    args = ap.parse_args(argv)
    mutator = Mutator(args.seed)
    counts = collections.Counter()
    examples = collections.defaultdict(list)
    mutation_counts = collections.Counter()
    slowest = []
    worst_overrun = 0.0
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as workdir:
        for i in range(args.cases):
            case = mutator.case(i)
            out = run_case(case, overrun=0.1 + SLACK, wall_bound=args.wall_bound, workdir=workdir, seed=i)
            counts[out.kind] += 1
            for m in case.mutations:
                mutation_counts[m, out.kind] += 1
            worst_overrun = max(worst_overrun, out.worst_overrun)
            if out.kind not in ("clean_error", "success") and len(examples[out.kind]) < args.show:
                examples[out.kind].append(f"case {i}: {case.label[:160]}\n      -> {out.detail}")
            slowest.append((out.seconds, i, case.label[:120], out.kind))
            slowest = sorted(slowest, reverse=True)[:5]
            if (i + 1) % 1000 == 0:
                print(f"... {i + 1} cases, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    total = time.perf_counter() - t0
    print(f"{args.cases} cases (seed {args.seed}) in {total:.1f} s ({1000 * total / max(args.cases, 1):.1f} ms a case)")
    for kind in OUTCOMES:
        print(f"  {kind:16s} {counts[kind]}")
    print(f"  worst plan overrun past its 0.2 s limit: {1000 * worst_overrun:.1f} ms"
          if worst_overrun > 0 else "  no plan ran past its 0.2 s limit")
    print("slowest cases:")
    for seconds, i, label, kind in slowest:
        print(f"  {seconds:6.2f} s  case {i} ({kind}): {label}")
    print("outcomes by mutation (clean_error / success / other):")
    for m in sorted({m for m, _ in mutation_counts}):
        c = [mutation_counts[m, k] for k in ("clean_error", "success")]
        other = sum(mutation_counts[m, k] for k in OUTCOMES[2:])
        print(f"  {m:22s} {c[0]:6d} {c[1]:6d} {other:6d}")
    for kind, lines in examples.items():
        print(f"{kind}:")
        for line in lines:
            print(f"  {line}")
    return 0 if counts["clean_error"] + counts["success"] == args.cases else 1


if __name__ == "__main__":
    sys.exit(main())
