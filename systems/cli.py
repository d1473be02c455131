"""The ``ptm-drake`` command line with the Drake closed loop: ``ptm-drake simulate``.

``ptm-drake simulate SCENARIO|NAME [--meshcat] [--record OUT.html]
[--config CONFIG.yaml] [--seed N] [--duration S] [--metres-per-unit F]
[--json OUT.json]`` runs the closed loop of :mod:`systems.closed_loop`
(ddr_arm, sensors, IRPA replanning, trackers) with a progress bar and
prints what it measured. Every other command is :mod:`ptm_drake.cli`'s.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import systems.bench  # noqa: F401  (registers the robot scenes of `ptm-drake bench`)
from ptm_drake import cli as core
from ptm_drake.config import ConfigError
from ptm_drake.scenario import bundled_scenarios

__all__ = ["main"]


def _add_simulate(sub) -> None:
    sim = sub.add_parser("simulate", help="run the Drake closed loop (robot, sensors, IRPA, trackers)")
    sim.add_argument("scenario", help=f"a scenario YAML file or a bundled name ({', '.join(bundled_scenarios())})")
    sim.add_argument("--config", default=None, metavar="CONFIG.yaml",
                     help="SimulationConfig overrides (systems/closed_loop.py; e.g. planner: {time_limit: 1.0})")
    sim.add_argument("--seed", type=int, default=None, help="seed of the planner's random choices (default 0)")
    sim.add_argument("--duration", type=float, default=None, help="simulated-time limit in s (default 60)")
    sim.add_argument("--metres-per-unit", type=float, default=None,
                     help="scale of the scenario's coordinates (default 1: the scenario is in metres)")
    sim.add_argument("--meshcat", action="store_true", help="show the run live in Meshcat (prints the URL)")
    sim.add_argument("--record", default=None, metavar="OUT.html",
                     help="save the run as a self-contained Meshcat page")
    sim.add_argument("--json", default=None, metavar="OUT.json", help="write the measured figures as JSON")
    sim.set_defaults(func=_cmd_simulate)


def _cmd_simulate(args) -> int:
    import dataclasses

    from ptm_drake.scenario import load_scenario
    from systems.closed_loop import SimulationConfig, build_closed_loop, simulate

    scenario = load_scenario(args.scenario)
    config = SimulationConfig.load(args.config) if args.config else SimulationConfig()
    overrides = {}
    if args.seed is not None:
        overrides["seed"] = args.seed
    if args.duration is not None:
        if not (math.isfinite(args.duration) and args.duration > 0):
            raise core.CliError(f"--duration must be a positive number of seconds, got {args.duration}")
        overrides["duration"] = args.duration
    if args.metres_per_unit is not None:
        if not (math.isfinite(args.metres_per_unit) and args.metres_per_unit > 0):
            raise core.CliError(f"--metres-per-unit must be > 0, got {args.metres_per_unit}")
        overrides["metres_per_unit"] = args.metres_per_unit
    config = dataclasses.replace(config, **overrides)
    record = Path(args.record) if args.record else None
    if record is not None and record.suffix.lower() not in (".html", ".htm"):
        raise core.CliError(f"--record {record}: the page must be an .html file")
    meshcat = None
    if args.meshcat or record is not None:
        from pydrake.geometry import StartMeshcat

        meshcat = StartMeshcat()
        print(f"Meshcat: {meshcat.web_url()}", file=sys.stderr)
    try:
        loop = build_closed_loop(scenario, config=config, meshcat=meshcat, record=record is not None)
    except ValueError as exc:
        raise core.CliError(f"{args.scenario}: {exc}") from None
    if record is not None:
        record.parent.mkdir(parents=True, exist_ok=True)
    result = simulate(loop, progress=True, description=f"simulate {scenario.name}", record_path=record)
    summary = result.summary()
    for key in ("reached", "time_to_goal", "replans", "plan_failures", "min_signed_distance", "driven_length",
                "sim_time", "wall_time", "real_time_factor"):
        value = summary[key]
        print(f"{key}: {value:.3f}" if isinstance(value, float) else f"{key}: {value}")
    if record is not None:
        print(f"recording: {record} ({record.stat().st_size / 1e6:.1f} MB)")
    if args.json:
        out = Path(args.json)
        clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in summary.items()}
        core._atomic_write(out, lambda tmp: Path(tmp).write_text(json.dumps(clean, indent=2) + "\n"))
    return 0


def main(argv: list[str] | None = None) -> int:
    return core.main(argv, extensions=(_add_simulate,), errors=(ConfigError,))


if __name__ == "__main__":
    sys.exit(main())
