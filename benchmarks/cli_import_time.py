"""Import overhead of the ``ptm-drake`` command: ``--help`` and ``plan paper-2d --planner irpa``.

Each case runs in a fresh ``python -X importtime`` process (``--runs`` times, 5 by default) that
calls the entry point's ``main`` as the console script does. The figure is the sum of the
cumulative times of the top-level imports made from the call on (the interpreter's own
start-up imports before it are left out), so the lazy imports ``plan`` makes while it runs count
too; the median over the runs is printed with the range, together with the process's wall time
and which heavy modules (pydrake, torch, scipy.signal, ...) the command loaded. Target: ``plan``
under 0.5 s of imports, none of pydrake, torch, scipy.signal.

    python -m benchmarks.cli_import_time [--runs 5] [--entry ptm_drake.cli]

``--entry`` names the module whose ``main`` is called (``systems.cli`` measures the commits
before the command moved to ``ptm_drake.cli``). Run it from the repository root.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time

HEAVY = ("pydrake", "torch", "scipy.signal", "scipy.optimize", "scipy.sparse", "sklearn", "matplotlib",
         "safetensors", "tqdm", "yaml")
"""Modules whose presence in sys.modules is reported (the first three must not be loaded)."""
MUST_NOT = ("pydrake", "torch", "scipy.signal")

MARK = "--cli-import-time-mark--"
HEAVY_MARK = "--cli-import-time-heavy--"

CASES = {
    "--help": ["--help"],
    "plan": ["plan", "paper-2d", "--planner", "irpa", "--seed", "0", "--max-iterations", "200"],
}

CODE = """
import sys
sys.stderr.write({mark!r} + "\\n")
try:
    from {entry} import main
    code = main({argv!r})
except SystemExit as exc:  # --help exits through argparse
    code = exc.code
finally:
    import json
    sys.stderr.write({heavy_mark!r} + json.dumps(sorted(m for m in {heavy!r} if m in sys.modules)) + "\\n")
sys.exit(code or 0)
"""


def import_seconds(stderr: str) -> float:
    """Sum of the cumulative times (s) of the top-level imports after the mark."""
    total_us = 0
    seen_mark = False
    for line in stderr.splitlines():
        if line == MARK:
            seen_mark = True
            continue
        if not seen_mark or not line.startswith("import time:"):
            continue
        fields = line[len("import time:"):].split("|")
        if len(fields) != 3 or not fields[1].strip().isdigit():
            continue  # the header line
        name = fields[2]
        if name.startswith("  "):  # nested: already in its parent's cumulative time (one space follows "|")
            continue
        total_us += int(fields[1])
    if not seen_mark:
        raise RuntimeError("the measured process did not start: " + stderr[-2000:])
    return total_us / 1e6


def measure(entry: str, argv: list[str], runs: int) -> dict:
    code = CODE.format(mark=MARK, heavy_mark=HEAVY_MARK, entry=entry, argv=argv, heavy=HEAVY)
    imports, walls, heavy = [], [], None
    for _ in range(runs):
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-X", "importtime", "-c", code], capture_output=True, text=True,
                              timeout=600)
        walls.append(time.perf_counter() - t0)
        if proc.returncode != 0:
            raise RuntimeError(f"{entry} {' '.join(argv)} exited {proc.returncode}: {proc.stderr[-2000:]}")
        imports.append(import_seconds(proc.stderr))
        heavy = next(json.loads(line[len(HEAVY_MARK):]) for line in proc.stderr.splitlines()
                     if line.startswith(HEAVY_MARK))
    return {"imports_s": statistics.median(imports), "imports_min_s": min(imports), "imports_max_s": max(imports),
            "wall_s": statistics.median(walls), "heavy": heavy}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=5, help="processes per case; the median is printed (default 5)")
    p.add_argument("--entry", default="ptm_drake.cli", help="module whose main() is the command")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = p.parse_args(argv)
    results = {name: measure(args.entry, case, args.runs) for name, case in CASES.items()}
    if args.json:
        print(json.dumps({"entry": args.entry, "runs": args.runs, **results}, indent=2))
        return 0
    print(f"{args.entry}: import time, median of {args.runs} processes (python -X importtime)")
    for name, r in results.items():
        bad = [m for m in MUST_NOT if m in r["heavy"]]
        print(f"  {name:7s} imports {r['imports_s']:.3f} s ({r['imports_min_s']:.3f}-{r['imports_max_s']:.3f}), "
              f"process wall {r['wall_s']:.3f} s; loaded: {', '.join(r['heavy']) or 'none of ' + ', '.join(HEAVY)}"
              + (f"  <- {', '.join(bad)} should not be" if bad else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
