"""The ``ptm-drake`` command line: the one parser of every command, and ``main``, the console
script's entry point.

The Drake commands are declared here like the others, but what they need of
:mod:`ptm_drake.systems` (and so pydrake) is imported only when they run:
``ptm-drake simulate`` imports :mod:`ptm_drake.systems.commands`, and
``ptm-drake bench`` registers the ``robot`` scene kind as a plugin string
(:data:`ROBOT_SCENES`) that only an experiment with robot scenes imports.
``--help``, ``plan``, ``scenarios`` and the rest load no pydrake and no torch
(tests/test_cli_imports.py; benchmarks/cli_import_time.py measures it).

````ptm-drake schema scenario|experiment [--out FILE.json]`` prints the
formats' JSON Schema (:mod:`ptm_drake.formats`).

``ptm-drake plan SCENARIO|NAME --planner NAME --seed N --time-limit S
[--max-iterations N] [--json OUT] [--plot OUT.png] [--option KEY=VALUE ...]``
writes the plan-result JSON of ``docs/scenario-format.md`` (without
``--json`` it prints the one-line summary only); ``plan MAP.map
--scen MAP.map.scen --query K ...``, ``plan MAP.map --start X Y --goal X Y
...`` and ``plan MAP_SERVER.yaml --start X Y --goal X Y ...`` plan on a
MovingAI or ROS map_server map (:mod:`ptm_drake.maps`), adding a ``map`` object
to the same JSON.

Errors: bad input, a bad file, a missing optional dependency and a failed
write end with one line ``ptm-drake: error: ...`` on stderr and exit status
1; so does an unexpected exception (a bug), whose traceback ``--debug``
shows. Every output path is checked before any work: it must not be one of
the command's inputs, nor lie inside a dataset directory or be another
command's file (a saved model, a benchmark directory's records). Outputs are
written to a temporary file and renamed, and the temporary file is removed
on every failure, so a failed run leaves nothing half-written.
``-v``/``--verbose`` (twice: debug) and ``-q``/``--quiet`` (errors only, no
progress bars) set what the library's loggers print.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from ptm_drake.config import ConfigError
from ptm_drake.learning import MissingDependencyError
from ptm_drake.planners import PLANNERS, make_planner, parse_options
from ptm_drake.problem import IterationLimit, TimeLimit
from ptm_drake.scenario import build_problem, bundled_scenarios, load_scenario

__all__ = ["main", "build_parser", "CliError", "check_outputs", "check_seconds"]

log = logging.getLogger("ptm_drake.cli")  # also when run as python -m ptm_drake.cli


class CliError(Exception):
    """Bad input from the command line: reported in one line, exit 1."""


def _atomic_write(path: Path, write) -> None:
    """``write(tmp)`` into a temporary sibling of ``path``, then rename it over ``path``; the
    temporary file is removed whatever goes wrong."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        # mkstemp creates 0600 files; results are meant to be shared like any other output.
        os.chmod(tmp, 0o644)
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


def check_seconds(flag: str, value: float | None) -> None:
    """A time limit must be a finite number of seconds > 0 (``inf`` and ``nan`` never end a run)."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise CliError(f"{flag} must be a finite number of seconds > 0, got {value:g}")


def _check_output(path: Path, flag: str, suffixes: tuple[str, ...]) -> None:
    if path.suffix.lower() not in suffixes:
        raise CliError(f"{flag} {path}: expected a {'/'.join(suffixes)} file name")
    if path.exists() and path.is_dir():
        raise CliError(f"{flag} {path}: is a directory")


# --------------------------------------------------------------------------- output guards

RUNS_FILE = "runs.jsonl"  # ptm_drake.bench.sweep.RUNS_FILE (not imported: it loads the benchmark)


def _same_file(a: Path, b: Path) -> bool:
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)  # hard links
    except OSError:
        return False


def _inside(path: Path, directory: Path) -> bool:
    real, root = Path(os.path.realpath(path)), Path(os.path.realpath(directory))
    return real != root and root in real.parents


def is_dataset_dir(directory: Path) -> bool:
    """A ``ptm-drake dataset`` directory: manifest.json and data.npz."""
    return (directory / "manifest.json").is_file() and (directory / "data.npz").is_file()


def _owner(path: Path, own: str | None) -> str | None:
    """Why ``path`` is another command's file (None if it is not)."""
    real = Path(os.path.realpath(path))
    for directory in real.parents:
        if is_dataset_dir(directory):
            return f"lies inside the dataset directory {directory} (ptm-drake dataset's files, read by train)"
    name = real.name
    if own != "train":
        for suffix in (".report.json", ".json", ".safetensors"):
            if name.endswith(suffix):
                stem = real.with_name(name[: -len(suffix)])
                if stem.with_name(stem.name + ".safetensors").is_file() and \
                        stem.with_name(stem.name + ".json").is_file():
                    return f"is a file of the saved model {stem} (ptm-drake train's)"
                break
    if own != "bench":
        directory = real.parent
        if directory.name == "plots" and (directory.parent / RUNS_FILE).is_file():
            return f"is a plot of the benchmark directory {directory.parent} (ptm-drake bench report's)"
        if (directory / RUNS_FILE).is_file() and (name in (RUNS_FILE, "summary.md") or name.endswith(".log")):
            return f"is a file of the benchmark directory {directory} (ptm-drake bench's)"
    return None


def _writable_place(path: Path, flag: str) -> None:
    """The nearest existing ancestor of ``path`` is a directory we may write in."""
    place = Path(os.path.abspath(path)).parent
    while not place.exists() and place != place.parent:
        place = place.parent
    if not place.is_dir():
        raise CliError(f"{flag} {path}: {place} is not a directory")
    if not os.access(place, os.W_OK | os.X_OK):
        raise CliError(f"{flag} {path}: cannot write in {place} (permission denied)")


def check_outputs(outputs, inputs=(), *, own: str | None = None, directories: tuple[str, ...] = ()) -> None:
    """Refuse, before any work, outputs that would overwrite something: ``outputs`` are
    ``(flag, path)`` pairs (None paths skipped), ``inputs`` the files and directories the
    command reads. Each output must not be an input, lie inside an input directory or a
    dataset directory, be another command's file (``own`` names the command whose files it
    may replace: "train", "bench") or be a directory (except the flags in ``directories``),
    and must be writable; no two outputs may be the same file."""
    given = [(flag, Path(p)) for flag, p in outputs if p is not None]
    inputs = [Path(p) for p in inputs if p is not None]
    for flag, out in given:
        for source in inputs:
            if _same_file(out, source):
                raise CliError(f"{flag} {out}: is an input of this command; choose another output path")
            if source.is_dir() and _inside(out, source):
                raise CliError(f"{flag} {out}: lies inside the input directory {source}; "
                               f"choose another output path")
        reason = _owner(out, own)
        if reason:
            raise CliError(f"{flag} {out}: {reason}; choose another output path")
        if flag not in directories and out.is_dir():
            raise CliError(f"{flag} {out}: is a directory")
        _writable_place(out, flag)
    for i, (flag, out) in enumerate(given):
        for other_flag, other in given[i + 1:]:
            if _same_file(out, other):
                raise CliError(f"{flag} and {other_flag}: both are {out}; give them different paths")


def _model_files(spec: str) -> list[Path]:
    """The two files of a saved model given as a path stem (``ptm_drake.learning.io.model_paths``)."""
    p = Path(spec)
    if p.suffix in (".safetensors", ".json"):
        p = p.with_suffix("")
    return [p.with_name(p.name + ".safetensors"), p.with_name(p.name + ".json")]


_MAP_FLAGS = (("scen", "--scen"), ("query", "--query"), ("start", "--start"), ("goal", "--goal"),
              ("safe_distance", "--safe-distance"), ("goal_tolerance", "--goal-tolerance"))


def _map_kind(target: str) -> tuple[str | None, Path | None]:
    """("movingai", None) for a ``.map`` file, ("ros", its image file) for a YAML file with an
    ``image`` key, (None, None) for a scenario."""
    from ptm_drake.config import parse_yaml

    path = Path(target)
    if path.suffix.lower() == ".map":
        return "movingai", None
    try:
        if not path.is_file():  # a bundled scenario name: no map module to load
            return None, None
        from ptm_drake.maps import MAX_YAML_BYTES

        if path.stat().st_size > MAX_YAML_BYTES:
            return None, None
        doc = parse_yaml(path.read_text(encoding="utf-8"), str(path))
    except Exception:  # noqa: BLE001 - not readable YAML: the scenario loader reports it
        return None, None
    if not (isinstance(doc, dict) and "image" in doc):
        return None, None
    image = doc["image"]
    image_path = None
    if isinstance(image, str) and image.strip():
        image_path = Path(image) if Path(image).is_absolute() else path.parent / image
    return "ros", image_path


def _map_plan_problem(args, kind: str):
    """(problem, name, the JSON's ``map`` object, the GridMap) of ``plan MAP ...``; MapError -> CliError."""
    import math

    from ptm_drake.maps import MapError, load_movingai_map, load_movingai_scen, load_ros_map, map_problem, query_problem

    source = args.scenario
    if kind == "ros" and (args.scen is not None or args.query is not None):
        flag = "--scen" if args.scen is not None else "--query"
        raise CliError(f"{source}: {flag}: .scen queries are for MovingAI maps; give --start X Y --goal X Y")
    if args.query is not None and args.scen is None:
        raise CliError(f"{source}: --query needs --scen FILE.scen, the file the query index counts in")
    if args.scen is not None and args.query is None:
        raise CliError(f"{source}: --scen needs --query K, the 0-based index of a query in {args.scen}")
    if args.query is not None and (args.start is not None or args.goal is not None):
        raise CliError(f"{source}: give --scen and --query, or --start and --goal, not both")
    if args.query is None and (args.start is None or args.goal is None):
        missing = "--start" if args.start is None else "--goal"
        other = " (or --scen FILE.scen --query K)" if kind == "movingai" else ""
        raise CliError(f"{source}: {missing} X Y is required{other}")
    safe = 0.0 if args.safe_distance is None else float(args.safe_distance)
    tol = 0.5 if args.goal_tolerance is None else float(args.goal_tolerance)
    for flag, value in (("--safe-distance", safe), ("--goal-tolerance", tol)):
        if not (math.isfinite(value) and value >= 0):
            raise CliError(f"{flag} must be a finite number >= 0, got {value:g}")
    query = None
    try:
        grid_map = load_movingai_map(source) if kind == "movingai" else load_ros_map(source)
        if args.query is None:
            name = grid_map.name
            problem = map_problem(grid_map, start=args.start, goal=args.goal, safe_distance=safe,
                                  goal_tolerance=tol, name=name)
        else:
            queries = load_movingai_scen(args.scen)
            if not 0 <= args.query < len(queries):
                have = f"{len(queries)} queries (0 to {len(queries) - 1})" if queries else "no queries"
                raise MapError(args.scen, "query", f"{args.query} is out of range: the file has {have}")
            query = queries[args.query]
            name = f"{grid_map.name}-q{args.query}"
            try:
                problem = query_problem(grid_map, query, safe_distance=safe, goal_tolerance=tol, name=name)
            except MapError as exc:
                raise CliError(f"{exc} (query {args.query} of {args.scen})") from None
    except MapError as exc:
        raise CliError(str(exc)) from None
    if query is not None and Path(query.map_name).name != Path(source).name:
        log.warning("query %s of %s is for %r; planning it on %s", args.query, args.scen, query.map_name, source)
    info = {"file": source, "kind": kind, "resolution": float(grid_map.grid.resolution),
            "start": [float(v) for v in problem.start], "goal": [float(v) for v in problem.goal],
            "safe_distance": safe, "goal_tolerance": tol}
    if query is not None:
        info.update(scen=args.scen, query=args.query, bucket=query.bucket,
                    optimal_length=float(query.optimal_length))
    return problem, name, info, grid_map


def cmd_plan(args) -> int:
    check_seconds("--time-limit", args.time_limit)
    if args.max_iterations is not None and args.max_iterations <= 0:
        raise CliError(f"--max-iterations must be > 0, got {args.max_iterations}")
    if args.seed < 0:
        raise CliError(f"--seed must be >= 0, got {args.seed}")
    json_path = Path(args.json) if args.json else None
    if json_path is not None:
        _check_output(json_path, "--json", (".json",))
    plot_path = Path(args.plot) if args.plot else None
    if plot_path is not None:
        _check_output(plot_path, "--plot", (".png",))
    try:
        options = parse_options(args.planner, _parse_overrides(args.option))
    except ValueError as exc:
        raise CliError(str(exc)) from None
    kind, image = _map_kind(args.scenario)
    inputs = [Path(args.scenario) if Path(args.scenario).exists() else None, args.scen, image]
    screening = getattr(options, "screening", "")
    if screening and screening != "pretrained":
        inputs += _model_files(screening)
    check_outputs([("--json", json_path), ("--plot", plot_path)], inputs)
    map_info = grid_map = scenario = None
    if kind is None:
        scenario = load_scenario(args.scenario)
        given = [flag for attr, flag in _MAP_FLAGS if getattr(args, attr) is not None]
        if given:
            raise CliError(f"{args.scenario}: {', '.join(given)}: only for a map (a MovingAI .map file or a "
                           f"ROS map_server YAML file); this is a scenario, whose file sets start, goal, "
                           f"safe_distance and goal_tolerance")
        problem = build_problem(scenario)
        name = scenario.name
    else:
        problem, name, map_info, grid_map = _map_plan_problem(args, kind)
    try:
        planner = make_planner(args.planner, rng=np.random.default_rng(args.seed), options=options)
    except ValueError as exc:  # e.g. a screening model file that is missing or corrupted
        raise CliError(str(exc)) from None
    termination = TimeLimit(args.time_limit)
    if args.max_iterations is not None:
        termination = termination | IterationLimit(args.max_iterations)
    log.info("planning %s with %s (seed %d, time limit %g s, max iterations %s)", name, args.planner, args.seed,
             args.time_limit, args.max_iterations)
    result = planner.solve(problem, termination)
    result.seed = args.seed
    result.scenario = name
    payload = result.to_json_dict()
    if map_info is not None:
        payload["map"] = map_info
    from ptm_drake.provenance import options_dict, provenance

    # Self-describing: every option (defaults included), the termination, versions, host and date.
    payload["options"] = options_dict(options)
    payload["termination"] = {"time_limit": args.time_limit, "max_iterations": args.max_iterations}
    payload.update(provenance(ompl=args.planner.startswith("ompl:")))

    def write_png(tmp):
        # Imported here: plan without --plot never loads matplotlib. The plotting module
        # draws into standalone Figures, so no backend needs to be selected for saving.
        from ptm_drake.plotting import save_map_plan_figure, save_plan_figure

        title = (f"{name}: {args.planner}, seed {args.seed}: {result.status.value}, "
                 f"L={result.path_length:.2f}, nodes={result.expanded_nodes}")
        if map_info is not None and "optimal_length" in map_info:
            title += f", .scen optimum {map_info['optimal_length']:.2f}"
        if map_info is None:
            save_plan_figure(tmp, problem.validity.obstacles, scenario.lower, scenario.upper,
                             scenario.start, scenario.goal, result, problem.sensors, title)
        elif kind == "movingai":
            save_map_plan_figure(tmp, grid_map.occupancy, grid_map.lower, grid_map.grid.resolution,
                                 problem.start, problem.goal, result, validity=problem.validity,
                                 safe_distance=map_info["safe_distance"], title=title, y_down=True,
                                 xlabel="x: map column [map units]",
                                 ylabel="y: map row index, growing down as in the .map file [map units]")
        else:
            save_map_plan_figure(tmp, grid_map.occupancy, grid_map.lower, grid_map.grid.resolution,
                                 problem.start, problem.goal, result, validity=problem.validity,
                                 safe_distance=map_info["safe_distance"], title=title, xlabel="x [m]",
                                 ylabel="y [m]", unknown_label="unknown cell (blocked)")

    def write_json(tmp):
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(payload, f, indent=2)
            f.write("\n")

    # The figure is rendered first, so that a plotting failure writes no JSON; the PNG is
    # renamed into place after the JSON. Its temporary file is removed on every failure.
    tmp_png = None
    try:
        if plot_path is not None:
            plot_path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp_png = tempfile.mkstemp(prefix=f".{plot_path.name}.", suffix=".tmp.png", dir=plot_path.parent)
            os.close(fd)
            write_png(tmp_png)
            os.chmod(tmp_png, 0o644)
        try:
            if json_path is not None:
                _atomic_write(json_path, write_json)
        except OSError as exc:
            raise CliError(f"--json {json_path}: cannot write it ({_os_error(exc)})") from None
        if tmp_png is not None:
            os.replace(tmp_png, plot_path)
            tmp_png = None
    except OSError as exc:
        raise CliError(f"--plot {plot_path}: cannot write it ({_os_error(exc)})") from None
    finally:
        if tmp_png is not None and os.path.exists(tmp_png):
            os.unlink(tmp_png)
    optimum = f" (.scen optimum {map_info['optimal_length']:.3f})" if map_info and "query" in map_info else ""
    length = f"length {result.path_length:.3f}" if result.success else "no path"
    print(f"{name} {args.planner} seed={args.seed}: {result.status.value}, "
          f"{length}{optimum}, {result.expanded_nodes} nodes, "
          f"{result.planning_time_s:.3f} s" + (f" -> {json_path}" if json_path is not None else ""))
    return 0


def cmd_scenarios(args) -> int:
    for name in bundled_scenarios():
        sc = load_scenario(name)
        print(f"{name:12s} dim={sc.dim} obstacles={len(sc.obstacles)} dynamic={len(sc.dynamic_obstacles)}  "
              f"{sc.description}")
    return 0


def cmd_schema(args) -> int:
    """``ptm-drake schema scenario|experiment [--out FILE.json]``: the format's JSON Schema
    (draft 2020-12), written from the definition the loaders check with (ptm_drake.formats)."""
    from ptm_drake.formats import json_schema, markdown_table

    if args.keys:
        text = markdown_table(args.format) + "\n"
    else:
        text = json.dumps(json_schema(args.format), indent=2) + "\n"
    if args.out is None:
        sys.stdout.write(text)
        return 0
    out = Path(args.out)
    _check_output(out, "--out", (".md",) if args.keys else (".json",))
    check_outputs([("--out", out)])

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)

    try:
        _atomic_write(out, write)
    except OSError as exc:
        raise CliError(f"--out {out}: cannot write it ({_os_error(exc)})") from None
    print(f"the {args.format} {'key table' if args.keys else 'schema'} written to {out}")
    return 0


def cmd_train(args) -> int:
    import math

    if args.seed < 0:
        raise CliError(f"--seed must be >= 0, got {args.seed}")
    for flag, value in (("--epochs", args.epochs), ("--patience", args.patience), ("--batch-size", args.batch_size)):
        if value < 1:
            raise CliError(f"{flag} must be >= 1, got {value}")
    if not (0.0 < args.val_split < 1.0):
        raise CliError(f"--val-split must be in (0, 1), got {args.val_split}")
    if not (math.isfinite(args.lr) and args.lr > 0):
        raise CliError(f"--lr must be > 0, got {args.lr}")
    if not (0.0 <= args.theta <= 1.0):
        raise CliError(f"--theta must be in [0, 1], got {args.theta}")
    data_dir = Path(args.data)
    if not data_dir.is_dir():
        raise CliError(f"--data {data_dir}: not a dataset directory")
    tensors_path, json_path = _model_files(args.out)
    report_path = json_path.with_name(json_path.name[: -len(".json")] + ".report.json")
    # Never into the dataset (e.g. --out DATA/manifest would replace its manifest.json).
    check_outputs([(f"--out {args.out}:", p) for p in (tensors_path, json_path, report_path)], [data_dir],
                  own="train")
    # torch and scikit-learn load only once the arguments are known to be good.
    from ptm_drake.learning import require_torch

    require_torch("ptm-drake train (the Classification LSTM)")
    from ptm_drake.learning.dataset import load_dataset
    from ptm_drake.learning.io import save_model
    from ptm_drake.learning.model import ClassificationLSTMConfig
    from ptm_drake.learning.training import train_classification_lstm

    try:
        data = load_dataset(data_dir)
        config = ClassificationLSTMConfig(stages=args.stages, theta=args.theta)
        model, report = train_classification_lstm(
            data.sequences, data.labels, data.episode, config=config, seed=args.seed, epochs=args.epochs,
            patience=args.patience, val_split=args.val_split, batch_size=args.batch_size, lr=args.lr,
            progress=not args.quiet)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    report["data"] = str(data_dir)
    save_model(model, args.out)

    def write_report(tmp):
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(report, f, indent=2)
            f.write("\n")

    _atomic_write(report_path, write_report)
    recall = ", ".join(f"{k} {'n/a' if v is None else f'{v:.3f}'}" for k, v in report["val_per_class_recall"].items())
    print(f"trained stages={args.stages} seed={args.seed}: {report['epochs_run']} epochs, best {report['best_epoch']} "
          f"(val loss {report['best_val_loss']:.4f}); {report['n_train']} train / {report['n_val']} val samples "
          f"({report['n_train_episodes']} / {report['n_val_episodes']} episodes)")
    print(f"val accuracy: head {report['val_accuracy_head']:.3f}, mixture {report['val_accuracy_gmm']:.3f}; "
          f"ECE {report['val_ece']:.3f}; below theta={args.theta}: {report['val_fraction_below_theta']:.3f}")
    print(f"val recall: {recall}")
    print(f"-> {tensors_path}, {json_path}, {report_path}")
    return 0


def cmd_dataset(args) -> int:
    if args.episodes < 1:
        raise CliError(f"--episodes must be >= 1, got {args.episodes}")
    if args.seed < 0:
        raise CliError(f"--seed must be >= 0, got {args.seed}")
    if args.seq_len < 1:
        raise CliError(f"--seq-len must be >= 1, got {args.seq_len}")
    check_seconds("--time-limit", args.time_limit)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CliError(f"--out {out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()):
        raise CliError(f"--out {out}: directory is not empty")
    closed_loop = args.source == "closed-loop"
    scenarios, config = [], None
    if closed_loop:
        if not args.scenario:
            raise CliError("--source closed-loop needs --scenario NAME|FILE (one or more)")
        check_seconds("--duration", args.duration)
        inputs = [Path(n) for n in args.scenario if Path(n).exists()] + ([Path(args.config)] if args.config else [])
        check_outputs([("--out", out)], inputs, directories=("--out",))
        scenarios = [load_scenario(n) for n in args.scenario]
        from ptm_drake.systems.closed_loop import SimulationConfig

        config = SimulationConfig.load(args.config) if args.config else SimulationConfig()
    elif args.scenario or args.config:
        raise CliError("--scenario and --config go with --source closed-loop")
    else:
        check_outputs([("--out", out)], directories=("--out",))
    from ptm_drake.learning.dataset import generate_dataset

    # Written into a temporary sibling and renamed: an interrupted run leaves nothing half-written.
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:
        if closed_loop:
            from ptm_drake.systems.closed_loop_dataset import generate_closed_loop_dataset

            ds = generate_closed_loop_dataset(tmp, scenarios, episodes=args.episodes, seed=args.seed,
                                              seq_len=args.seq_len, duration=args.duration, config=config,
                                              progress=not args.quiet)
        else:
            ds = generate_dataset(tmp, episodes=args.episodes, seed=args.seed, seq_len=args.seq_len,
                                  time_limit=args.time_limit, progress=not args.quiet)
        if out.is_dir():
            out.rmdir()
        os.replace(tmp, out)
    except BaseException:
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
        raise
    counts = ", ".join(f"{k} {v}" for k, v in zip(ds.manifest["labels"], ds.manifest["class_counts"]))
    if closed_loop:
        reached = sum(r["reached"] for r in ds.manifest["episodes"])
        print(f"{len(ds)} robot-motion samples from {args.episodes} closed-loop runs ({reached} reached the goal; "
              f"{counts}) -> {out}")
        return 0
    solved = sum(r["status"] == "exact_solution" for r in ds.manifest["episodes"])
    print(f"{len(ds)} expansion steps from {solved}/{args.episodes} solved episodes ({counts}) -> {out}")
    return 0


def suite_experiment() -> Path:
    """The bundled benchmark suite (ptm_drake/bench/suite/suite.yaml)."""
    from importlib import resources

    return Path(str(resources.files("ptm_drake") / "bench" / "suite" / "suite.yaml"))


ROBOT_SCENES = "ptm_drake.systems.bench:robot_problem"
"""The ``robot`` scene kind of ``ptm-drake bench`` (ddr_arm with Drake's collision checker), as a
plugin string: its module, and pydrake, are imported only by an experiment with robot scenes."""


def cmd_simulate(args) -> int:
    """``ptm-drake simulate``: the Drake closed loop, imported (with pydrake) only now."""
    from ptm_drake.systems.commands import cmd_simulate as simulate

    return simulate(args)


def cmd_bench(args) -> int:
    from ptm_drake.bench.experiment import ExperimentError, load_experiment
    from ptm_drake.bench.scenes import SCENE_KINDS, register_scene_kind
    from ptm_drake.bench.sweep import BenchError, run_experiment

    if "robot" not in SCENE_KINDS:
        register_scene_kind("robot", ROBOT_SCENES)

    if args.target == "report":
        from ptm_drake.bench.report import write_report

        if not args.extra:
            raise CliError("bench report: give the sweep's directory, e.g. ptm-drake bench report results/bench")
        try:
            summary, plots = write_report(Path(args.extra))
        except BenchError as exc:
            raise CliError(str(exc)) from None
        print(f"wrote {summary} and {len(plots)} plots in {summary.parent / 'plots'}")
        return 0
    if args.extra:
        raise CliError(f"bench: unexpected argument {args.extra!r}")
    if args.suite == (args.target is not None):
        raise CliError("bench: give an EXPERIMENT.yaml or --suite (not both)")
    if args.out is None:
        raise CliError("bench: --out DIR is required")
    path = suite_experiment() if args.suite else Path(args.target)
    out = Path(args.out)
    check_outputs([("--out", out)], [path], own="bench", directories=("--out",))
    if _same_file(out / RUNS_FILE, path) or (_same_file(out, path.parent) and path.suffix == ".log"):
        raise CliError(f"--out {out}: the sweep would write over its own experiment file {path}")
    try:
        experiment = load_experiment(path)
        if args.jobs is not None and args.jobs < 1:
            raise CliError(f"--jobs must be >= 1, got {args.jobs}")
        records = run_experiment(experiment, Path(args.out), jobs=args.jobs, scheduler=args.scheduler,
                                 resume=args.resume, progress=not args.quiet)
    except (ExperimentError, BenchError) as exc:
        raise CliError(str(exc)) from None
    solved = sum(bool(r.get("success")) for r in records)
    print(f"{experiment.name}: {len(records)} runs recorded in {Path(args.out) / 'runs.jsonl'} "
          f"({solved} solved); OMPL logs beside it; `ptm-drake bench report {args.out}` for the summary")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The parser of every command, the Drake ones included: declaring ``simulate`` imports
    nothing of Drake (:func:`cmd_simulate` imports its implementation when it runs)."""
    p = argparse.ArgumentParser(prog="ptm-drake", description="IRPA and RRT-family motion planning.")
    sub = p.add_subparsers(dest="command", required=True)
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
    sim.set_defaults(func=cmd_simulate)
    plan = sub.add_parser("plan", help="plan on a scenario or a map and write the result JSON",
                          description="ptm-drake plan SCENARIO|NAME ... | plan MAP.map --scen MAP.map.scen "
                                      "--query K ... | plan MAP.map --start X Y --goal X Y ... | "
                                      "plan MAP_SERVER.yaml --start X Y --goal X Y ...")
    plan.add_argument("scenario", metavar="SCENARIO|NAME|MAP",
                      help="a scenario YAML file, a bundled name "
                           f"({', '.join(bundled_scenarios())}), a MovingAI .map file or a ROS map_server "
                           "YAML file (a YAML file with an image key)")
    plan.add_argument("--planner", required=True, choices=sorted(PLANNERS), metavar="NAME",
                      help=f"one of: {', '.join(PLANNERS)}")
    plan.add_argument("--seed", type=int, default=0)
    plan.add_argument("--time-limit", type=float, default=10.0, help="seconds (default 10)")
    plan.add_argument("--max-iterations", type=int, default=None)
    plan.add_argument("--json", default=None, metavar="OUT.json",
                      help="where to write the plan result (without it the result is only summarised)")
    plan.add_argument("--plot", default=None, help="also write a Fig. 10 style PNG (on a map: its blocked "
                                                   "cells, the tree and the path)")
    plan.add_argument("--option", action="append", metavar="KEY=VALUE",
                      help="set a planner option (repeatable), e.g. --option gating=false")
    on_map = plan.add_argument_group(
        "maps", "only with a MovingAI .map or ROS map_server YAML file (docs/benchmarking.md, \"Map import\"); "
                "coordinates are the map's: MovingAI cell (x, y) is [x, x+1] x [y, y+1] with y the row "
                "index down the file, ROS maps are in metres from the origin")
    on_map.add_argument("--scen", default=None, metavar="FILE.scen", help="the MovingAI scenario file of --query")
    on_map.add_argument("--query", type=int, default=None, metavar="K",
                        help="plan the K-th query of --scen (0-based, over the whole file)")
    on_map.add_argument("--start", type=float, nargs=2, default=None, metavar=("X", "Y"), help="start point")
    on_map.add_argument("--goal", type=float, nargs=2, default=None, metavar=("X", "Y"), help="goal point")
    on_map.add_argument("--safe-distance", type=float, default=None, metavar="D",
                        help="clearance to keep from blocked cells (default 0)")
    on_map.add_argument("--goal-tolerance", type=float, default=None, metavar="T",
                        help="goal reached within this distance (default 0.5)")
    plan.set_defaults(func=cmd_plan)
    sc = sub.add_parser("scenarios", help="list the bundled scenarios")
    sc.set_defaults(func=cmd_scenarios)
    sch = sub.add_parser("schema", help="print the JSON Schema of scenario or experiment files",
                         description="ptm-drake schema scenario|experiment [--out FILE.json]: the JSON Schema "
                                     "(draft 2020-12) of the format, from the definition the loaders check with "
                                     "(docs/scenario-format.md)")
    sch.add_argument("format", choices=("scenario", "experiment"), help="which file format")
    sch.add_argument("--keys", action="store_true",
                     help="the format's keys with their defaults as a markdown table (docs/scenario-format.md's)")
    sch.add_argument("--out", default=None, metavar="FILE.json", help="write it here instead of stdout "
                                                                      "(FILE.md with --keys)")
    sch.set_defaults(func=cmd_schema)
    tr = sub.add_parser("train", help="train the Classification LSTM on a dataset directory")
    tr.add_argument("--data", required=True, metavar="DIR", help="dataset directory (manifest.json + data.npz)")
    tr.add_argument("--out", required=True, metavar="MODEL_PATH",
                    help="writes MODEL_PATH.safetensors, MODEL_PATH.json and MODEL_PATH.report.json")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--epochs", type=int, default=30)
    tr.add_argument("--patience", type=int, default=5, help="early-stopping patience in epochs (default 5)")
    tr.add_argument("--val-split", type=float, default=0.2, help="share of episodes held out (default 0.2)")
    tr.add_argument("--batch-size", type=int, default=256)
    tr.add_argument("--lr", type=float, default=1e-3)
    tr.add_argument("--stages", type=int, choices=(1, 2), default=1, help="LSTM modules in series (default 1)")
    tr.add_argument("--theta", type=float, default=0.5, help="posterior threshold of the output gate")
    tr.set_defaults(func=cmd_train)
    ds = sub.add_parser("dataset", help="generate Classification LSTM training data with IRPA")
    ds.add_argument("--out", required=True, metavar="DIR", help="new (or empty) dataset directory")
    ds.add_argument("--episodes", type=int, default=200, help="random scenarios to plan on (default 200)")
    ds.add_argument("--seed", type=int, default=0)
    ds.add_argument("--seq-len", type=int, default=8, help="branch sequence length (default 8)")
    ds.add_argument("--time-limit", type=float, default=5.0, help="seconds per episode (default 5)")
    ds.add_argument("--source", choices=("planner", "closed-loop"), default="planner",
                    help="planner: IRPA's expansion steps on random maps (default); closed-loop: the robot's "
                         "motion in closed-loop runs of --scenario (needs Drake)")
    ds.add_argument("--scenario", nargs="+", metavar="NAME|FILE", help="closed-loop: scenarios, run in turn")
    ds.add_argument("--config", metavar="SIM.yaml", help="closed-loop: SimulationConfig overrides")
    ds.add_argument("--duration", type=float, default=60.0, help="closed-loop: simulated seconds per run (default 60)")
    ds.set_defaults(func=cmd_dataset)
    be = sub.add_parser("bench", help="run a benchmark experiment (or `bench report DIR`)",
                        description="ptm-drake bench EXPERIMENT.yaml --out DIR [--jobs N] [--scheduler ADDRESS] "
                                    "[--resume] | ptm-drake bench --suite --out DIR | ptm-drake bench report DIR "
                                    "(docs/benchmarking.md)")
    be.add_argument("target", nargs="?", default=None, metavar="EXPERIMENT.yaml|report",
                    help="the experiment file, or `report` followed by a sweep directory")
    be.add_argument("extra", nargs="?", default=None, metavar="DIR", help=argparse.SUPPRESS)
    be.add_argument("--suite", action="store_true", help="run the bundled benchmark suite")
    be.add_argument("--out", default=None, metavar="DIR", help="where runs.jsonl and the OMPL logs go")
    be.add_argument("--jobs", type=int, default=None, help="local worker processes (default: the number of cores)")
    be.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                    help="run on this Dask distributed scheduler instead of local processes")
    be.add_argument("--resume", action="store_true", help="skip the runs already recorded in DIR/runs.jsonl")
    be.set_defaults(func=cmd_bench)
    _add_common_flags(p, top=True)
    for command in sub.choices.values():
        _add_common_flags(command, top=False)
    return p


class _Formatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record)
        where = f" [{record.name}]" if record.levelno <= logging.DEBUG else ""
        return f"ptm-drake: {record.levelname.lower()}{where}: {text}"


_LIBRARY_LOGGERS = ("ptm_drake",)  # ptm_drake.systems' loggers too


def _install_logging(args) -> list[tuple[logging.Logger, logging.Handler, int]]:
    """A stderr handler on the library's loggers at the level of -v/-q; returns what to undo."""
    verbose, quiet = getattr(args, "verbose", 0) or 0, getattr(args, "quiet", False)
    level = logging.ERROR if quiet else (logging.WARNING, logging.INFO, logging.DEBUG)[min(verbose, 2)]
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Formatter())
    installed = []
    for name in _LIBRARY_LOGGERS:
        logger = logging.getLogger(name)
        installed.append((logger, handler, logger.level))
        logger.addHandler(handler)
        logger.setLevel(level)
    return installed


def _one_line(exc: BaseException, limit: int = 2000) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _os_error(exc: OSError) -> str:
    if exc.strerror and exc.filename is not None:
        return f"{exc.filename}: {exc.strerror}"
    return _one_line(exc)


def _add_common_flags(parser: argparse.ArgumentParser, *, top: bool) -> None:
    """-v, -q and --debug, before the command (``top``) or after it: both spellings work."""
    kw = {} if top else {"default": argparse.SUPPRESS}
    group = parser.add_argument_group("output and diagnostics")
    group.add_argument("-v", "--verbose", action="count", help="more log messages (-vv: debug)",
                       **({"default": 0} if top else kw))
    group.add_argument("-q", "--quiet", action="store_true", help="errors only: no warnings, no progress bars",
                       **kw)
    group.add_argument("--debug", action="store_true", help="show the traceback of an error", **kw)


def main(argv: list[str] | None = None) -> int:
    """Run the command line and return its exit status: 0 on success, 1 with one line
    ``ptm-drake: error: ...`` on stderr for any error (``--debug`` adds the traceback),
    2 for arguments argparse rejects, 130 on Ctrl-C. Expected errors (the ConfigError
    family, CliError, a missing optional dependency, OSError) are reported without the
    hint that an internal error gets."""
    parser = build_parser()
    args = parser.parse_args(argv)
    debug = getattr(args, "debug", False)
    installed = _install_logging(args)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("ptm-drake: interrupted", file=sys.stderr)
        return 130
    except (CliError, ConfigError, MissingDependencyError) as exc:
        if debug:
            import traceback

            traceback.print_exc()
        print(f"ptm-drake: error: {_one_line(exc)}", file=sys.stderr)
        return 1
    except OSError as exc:  # e.g. a full disk or a read-only directory while writing an output
        if debug:
            import traceback

            traceback.print_exc()
        print(f"ptm-drake: error: {_os_error(exc)}", file=sys.stderr)
        return 1
    except Exception as exc:  # noqa: BLE001 - a bug: still one line, the traceback with --debug
        if debug:
            import traceback

            traceback.print_exc()
            hint = ""
        else:
            hint = " (an internal error; --debug shows the traceback)"
        print(f"ptm-drake: error: {type(exc).__name__}: {_one_line(exc)}{hint}", file=sys.stderr)
        return 1
    finally:
        for logger, handler, level in installed:
            logger.removeHandler(handler)
            logger.setLevel(level)


if __name__ == "__main__":
    # python -m ptm_drake.cli: run the importable module's main, not this __main__ copy's, so
    # that the CliError the Drake commands raise (ptm_drake.cli's) is the class main() catches.
    from ptm_drake.cli import main as _main

    sys.exit(_main())
