"""The Drake commands of ``ptm-drake``: what ``ptm-drake simulate`` runs.

:mod:`ptm_drake.cli` is the command line (its one parser declares ``simulate``
and its arguments); it imports this module, and with it pydrake, only when
``simulate`` runs, so every other command starts without Drake.
``cmd_simulate`` runs the closed loop of :mod:`ptm_drake.systems.closed_loop`
(ddr_arm, sensors, IRPA replanning, trackers) with a progress bar and prints
what it measured. Its output paths and the recording's page budget are
checked before the run; errors are one line (exit 1), as for every command.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from ptm_drake import cli as core

__all__ = ["cmd_simulate"]


def _page_budget(loop, config, record: Path) -> None:
    """Refuse, before the run, a recording whose page would exceed the budget (ptm_drake.systems.meshcat_page)."""
    from pydrake.geometry import Role

    from ptm_drake.systems.meshcat_page import (DEFAULT_MAX_BYTES, estimate_page_bytes,
                                                publish_period_for_budget, recorded_frame_count)

    inspector = loop.scene_graph.model_inspector()
    frames = recorded_frame_count(loop.scene_graph)
    estimate = estimate_page_bytes(duration=config.duration, publish_period=config.publish_period,
                                   moving_frames=frames, shapes=inspector.NumGeometriesWithRole(Role.kIllustration))
    if estimate <= DEFAULT_MAX_BYTES:
        return
    try:
        advice = (f"set publish_period: {publish_period_for_budget(duration=config.duration, moving_frames=frames):.4g} "
                  f"in --config, or shorten --duration")
    except ValueError:
        advice = "shorten --duration"
    raise core.CliError(f"--record {record}: {config.duration:g} s recorded every {config.publish_period:.4g} s "
                        f"({frames} moving frames) would make a page of about {estimate / 1e6:.1f} MB, over the "
                        f"{DEFAULT_MAX_BYTES / 1e6:.0f} MB budget; {advice}")


def cmd_simulate(args) -> int:
    """``ptm-drake simulate`` (arguments: :func:`ptm_drake.cli.build_parser`)."""
    import dataclasses

    from ptm_drake.scenario import load_scenario
    from ptm_drake.systems.closed_loop import SimulationConfig, build_closed_loop, simulate

    # Every argument and output path is checked before anything is built or run.
    if args.duration is not None:
        core.check_seconds("--duration", args.duration)
    if args.metres_per_unit is not None and not (math.isfinite(args.metres_per_unit) and args.metres_per_unit > 0):
        raise core.CliError(f"--metres-per-unit must be a finite number > 0, got {args.metres_per_unit:g}")
    record = Path(args.record) if args.record else None
    if record is not None and record.suffix.lower() not in (".html", ".htm"):
        raise core.CliError(f"--record {record}: the page must be an .html file")
    json_out = Path(args.json) if args.json else None
    if json_out is not None and json_out.suffix.lower() != ".json":
        raise core.CliError(f"--json {json_out}: expected a .json file name")
    scenario_file = Path(args.scenario) if Path(args.scenario).exists() else None
    core.check_outputs([("--json", json_out), ("--record", record)], [scenario_file, args.config])

    scenario = load_scenario(args.scenario)
    config = SimulationConfig.load(args.config) if args.config else SimulationConfig()
    overrides = {}
    if args.seed is not None:
        overrides["seed"] = args.seed
    if args.duration is not None:
        overrides["duration"] = args.duration
    if args.metres_per_unit is not None:
        overrides["metres_per_unit"] = args.metres_per_unit
    config = dataclasses.replace(config, **overrides)
    if config.predictor:
        from ptm_drake.learning import require_torch

        require_torch("the closed loop's Classification LSTM predictor (predictor: false in --config runs "
                      "without it)")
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
        _page_budget(loop, config, record)
    result = simulate(loop, progress=not args.quiet, description=f"simulate {scenario.name}")
    page_error = None
    if record is not None:
        from ptm_drake.systems.meshcat_page import save_recording_page

        try:
            save_recording_page(loop.meshcat, record)
            result.recording = str(record)
        except ValueError as exc:  # over the budget after all: the figures are still written
            page_error = str(exc)
        except OSError as exc:
            page_error = f"cannot write it ({core._os_error(exc)})"
    summary = result.summary()
    for key in ("reached", "time_to_goal", "replans", "plan_failures", "min_signed_distance", "driven_length",
                "sim_time", "wall_time", "real_time_factor"):
        value = summary[key]
        print(f"{key}: {value:.3f}" if isinstance(value, float) else f"{key}: {value}")
    if result.recording is not None:
        print(f"recording: {record} ({record.stat().st_size / 1e6:.1f} MB)")
    if json_out is not None:
        clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in summary.items()}
        if page_error is not None:
            clean["recording_error"] = page_error
        try:
            core._atomic_write(json_out, lambda tmp: Path(tmp).write_text(json.dumps(clean, indent=2) + "\n"))
        except OSError as exc:
            raise core.CliError(f"--json {json_out}: cannot write it ({core._os_error(exc)})") from None
    if page_error is not None:
        kept = f"the figures above and --json {json_out} were written" if json_out else "the figures above stand"
        raise core.CliError(f"--record {record}: no page written: {page_error}; {kept}")
    if args.meshcat:
        _serve_until_ended(meshcat)
    return 0


def _serve_until_ended(meshcat) -> None:
    """Keep the Meshcat server (the run, its plans, goal and sensors) up until the user ends it.
    Without a terminal to end it from (a pipe, CI) it returns at once."""
    if not sys.stdin.isatty():
        print(f"Meshcat at {meshcat.web_url()} closes now (no terminal to keep it open from)", file=sys.stderr)
        return
    print(f"Meshcat keeps serving at {meshcat.web_url()}; press Enter or Ctrl-C to end", file=sys.stderr)
    try:
        input()
    except (EOFError, KeyboardInterrupt):
        pass
