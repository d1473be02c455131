"""The ``ptm-drake`` command line.

``ptm-drake plan SCENARIO|NAME --planner NAME --seed N --time-limit S
[--max-iterations N] --json OUT [--plot OUT.png] [--option KEY=VALUE ...]``
writes the plan-result JSON of ``shared/scenario-format.md``. Bad input ends
with a one-line error and exit status 2; outputs are written to a temporary
file and renamed, so a failed run leaves nothing half-written.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from ptm_drake.planners import PLANNERS, make_planner, parse_options
from ptm_drake.problem import IterationLimit, TimeLimit
from ptm_drake.scenario import ScenarioError, build_problem, bundled_scenarios, load_scenario

__all__ = ["main"]


class CliError(Exception):
    """Bad input from the command line: reported in one line, exit 2."""


def _atomic_write(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _parse_overrides(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items or []:
        if "=" not in item:
            raise CliError(f"--option {item!r}: expected KEY=VALUE")
        k, v = item.split("=", 1)
        out[k.strip()] = v
    return out


def _check_output(path: Path, flag: str, suffixes: tuple[str, ...]) -> None:
    if path.suffix.lower() not in suffixes:
        raise CliError(f"{flag} {path}: expected a {'/'.join(suffixes)} file name")
    if path.exists() and path.is_dir():
        raise CliError(f"{flag} {path}: is a directory")


def cmd_plan(args) -> int:
    if args.time_limit is not None and not (args.time_limit > 0):
        raise CliError(f"--time-limit must be > 0, got {args.time_limit}")
    if args.max_iterations is not None and args.max_iterations <= 0:
        raise CliError(f"--max-iterations must be > 0, got {args.max_iterations}")
    if args.seed < 0:
        raise CliError(f"--seed must be >= 0, got {args.seed}")
    json_path = Path(args.json)
    _check_output(json_path, "--json", (".json",))
    plot_path = Path(args.plot) if args.plot else None
    if plot_path is not None:
        _check_output(plot_path, "--plot", (".png",))
    try:
        options = parse_options(args.planner, _parse_overrides(args.option))
    except ValueError as exc:
        raise CliError(str(exc)) from None
    scenario = load_scenario(args.scenario)
    problem = build_problem(scenario)
    planner = make_planner(args.planner, rng=np.random.default_rng(args.seed), options=options)
    termination = TimeLimit(args.time_limit)
    if args.max_iterations is not None:
        termination = termination | IterationLimit(args.max_iterations)
    result = planner.solve(problem, termination)
    result.seed = args.seed
    result.scenario = scenario.name
    payload = result.to_json_dict()

    # Render the figure first so that a plotting failure writes no JSON.
    if plot_path is not None:
        from ptm_drake.plotting import save_plan_figure

        title = (f"{scenario.name}: {args.planner}, seed {args.seed}: {result.status.value}, "
                 f"L={result.path_length:.2f}, nodes={result.expanded_nodes}")

        def write_png(tmp):
            save_plan_figure(tmp, problem.validity.obstacles, scenario.lower, scenario.upper,
                             scenario.start, scenario.goal, result, problem.sensors, title)

        tmp_png = plot_path.with_name(f".{plot_path.stem}.tmp.png")
        write_png(tmp_png)

    def write_json(tmp):
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(payload, f, indent=2)
            f.write("\n")

    _atomic_write(json_path, write_json)
    if plot_path is not None:
        os.replace(tmp_png, plot_path)
    print(f"{scenario.name} {args.planner} seed={args.seed}: {result.status.value}, "
          f"length {result.path_length:.3f}, {result.expanded_nodes} nodes, "
          f"{result.planning_time_s:.3f} s -> {json_path}")
    return 0


def cmd_scenarios(args) -> int:
    for name in bundled_scenarios():
        sc = load_scenario(name)
        print(f"{name:12s} dim={sc.dim} obstacles={len(sc.obstacles)} dynamic={len(sc.dynamic_obstacles)}  "
              f"{sc.description}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ptm-drake", description="IRPA and RRT-family motion planning.")
    sub = p.add_subparsers(dest="command", required=True)
    plan = sub.add_parser("plan", help="plan on a scenario and write the result JSON")
    plan.add_argument("scenario", help="a scenario YAML file or a bundled name "
                                       f"({', '.join(bundled_scenarios())})")
    plan.add_argument("--planner", required=True, choices=sorted(PLANNERS), metavar="NAME",
                      help=f"one of: {', '.join(PLANNERS)}")
    plan.add_argument("--seed", type=int, default=0)
    plan.add_argument("--time-limit", type=float, default=10.0, help="seconds (default 10)")
    plan.add_argument("--max-iterations", type=int, default=None)
    plan.add_argument("--json", required=True, help="where to write the plan result")
    plan.add_argument("--plot", default=None, help="also write a Fig. 10 style PNG")
    plan.add_argument("--option", action="append", metavar="KEY=VALUE",
                      help="set a planner option (repeatable), e.g. --option gating=false")
    plan.set_defaults(func=cmd_plan)
    sc = sub.add_parser("scenarios", help="list the bundled scenarios")
    sc.set_defaults(func=cmd_scenarios)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (CliError, ScenarioError) as exc:
        print(f"ptm-drake: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
