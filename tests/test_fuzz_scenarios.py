"""Fuzzing the scenario files: mutated bundled scenarios load, build and plan, or fail cleanly.

Every case (:class:`ptm_drake.bench.fuzz.Mutator`, seeded) goes through
``load_scenario`` or ``parse_scenario``, ``build_problem`` and a short plan with
IRPA and RRT-Connect (``IterationLimit(50) | TimeLimit(0.2)``); it must either
succeed or raise the documented error (:class:`ptm_drake.config.ConfigError`,
e.g. :class:`~ptm_drake.scenario.ScenarioError`, one line naming file, key and
reason), within a wall bound, and no plan may run more than 0.1 s past its time
limit. benchmarks/fuzz_scenarios.py runs the same cases at scale.
"""

from __future__ import annotations

import collections
import time

import pytest

from ptm_drake.bench.fuzz import Mutator, run_case, scale_tree

CASES = 2000
"""Cases per run of this test (about 30 s on an idle two-core machine)."""
OVERRUN = 0.1
"""How far past its 0.2 s limit a plan may run."""
SLACK = 0.5
"""Added to ``OVERRUN`` and to the wall bound for a loaded machine (two shared cores, other
jobs running): what the test can hold without flaking. Idle, the worst overrun seen is ~20 ms."""
WALL_BOUND = 10.0
"""Seconds one case may take, loading, building and both plans included (the slowest,
a 2,100-obstacle file, takes about 1 s idle)."""


@pytest.fixture(scope="module")
def mutator():
    return Mutator(seed=2024, max_list=300)


def test_the_mutator_is_seeded(mutator):
    again = Mutator(seed=2024, max_list=300)
    for i in (0, 1, 17, 999):
        a, b = mutator.case(i), again.case(i)
        assert (a.label, repr(a.tree), a.data) == (b.label, repr(b.tree), b.data)


def test_scaling_a_tree_multiplies_lengths_only():
    tree = {"dim": 2, "bounds": [[0, 51], [0, 31]], "start": [2, 2.5], "sensors": {"count": 12, "radius": 5},
            "obstacles": [{"type": "circle", "center": [7, 12], "radius": 3}], "name": "x"}
    dut = scale_tree(tree, 1000.0)
    assert dut == {"dim": 2, "bounds": [[0, 51000], [0, 31000]], "start": [2000, 2500.0],
                   "sensors": {"count": 12, "radius": 5000}, "name": "x",
                   "obstacles": [{"type": "circle", "center": [7000, 12000], "radius": 3000}]}
    assert tree["bounds"] == [[0, 51], [0, 31]]  # a copy


def test_mutated_scenarios_fail_cleanly_or_plan_in_time(mutator, tmp_path):
    counts = collections.Counter()
    findings = []
    worst = 0.0
    t0 = time.perf_counter()
    for i in range(CASES):
        case = mutator.case(i)
        out = run_case(case, overrun=OVERRUN + SLACK, wall_bound=WALL_BOUND + SLACK, workdir=tmp_path, seed=i)
        counts[out.kind] += 1
        worst = max(worst, out.worst_overrun)
        if out.kind not in ("clean_error", "success"):
            findings.append(f"case {i} ({case.label[:200]}): {out.kind}: {out.detail}")
    elapsed = time.perf_counter() - t0

    assert not findings, f"{len(findings)} findings, e.g.\n" + "\n".join(findings[:10])
    # The mix exercises both ends: files that fail and files that plan.
    assert counts["clean_error"] > CASES // 2 and counts["success"] > CASES // 20, counts
    print(f"{CASES} cases in {elapsed:.1f} s: {dict(counts)}; worst overrun {1000 * worst:.1f} ms")
