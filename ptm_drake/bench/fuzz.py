"""Scenario fuzzing: a seeded mutator of scenario YAML trees and the outcome of one case.

Used by tests/test_fuzz_scenarios.py (a few thousand cases) and
benchmarks/fuzz_scenarios.py (as many as asked). Every mutation starts from a
bundled scenario (``ptm_drake/scenarios/*.yaml``) or a suite scene
(``ptm_drake/bench/suite/*.yaml``) and changes its tree or its text; a case
passes when loading, building the problem and a short plan either succeed or
raise the documented error (:class:`ptm_drake.config.ConfigError` and its
subclasses), within a wall-time bound, and the plan stops within 0.1 s of its
time limit.
"""

from __future__ import annotations

import copy
import math
from typing import Any

__all__ = ["LENGTH_KEYS", "scale_tree"]

LENGTH_KEYS = frozenset({
    "bounds", "start", "goal", "goal_tolerance", "safe_distance", "center", "radius", "min", "max",
    "position", "velocity", "waypoints", "speed", "resolution",
})
"""Keys of a scenario tree whose numbers are lengths (or lengths per second): what a change of
unit multiplies. ``dim`` and ``sensors.count`` are not lengths."""


def _scale_numbers(value: Any, k: float) -> Any:
    if isinstance(value, bool):
        return value
    if isinstance(value, (int, float)):
        try:
            x = value * k
        except OverflowError:  # an integer too large for a float: leave it as it is
            return value
        return int(x) if isinstance(value, int) and float(x).is_integer() and math.isfinite(x) else x
    if isinstance(value, list):
        return [_scale_numbers(v, k) for v in value]
    return value


def scale_tree(tree: Any, k: float) -> Any:
    """A copy of a scenario YAML tree with every length multiplied by ``k`` (the file a user
    would write in another unit: ``k = 1000`` turns metres into millimetres)."""
    def walk(node: Any) -> Any:
        if isinstance(node, dict):
            return {key: (_scale_numbers(v, k) if key in LENGTH_KEYS else walk(v)) for key, v in node.items()}
        if isinstance(node, list):
            return [walk(v) for v in node]
        return node

    return walk(copy.deepcopy(tree))


# ---------------------------------------------------------------------------
# The mutator.

import pickle  # noqa: E402
import random  # noqa: E402 - the mutator's own, seeded per case
from dataclasses import dataclass, field  # noqa: E402
from importlib import resources  # noqa: E402

import yaml  # noqa: E402

__all__ += ["Case", "Mutator", "bases"]


@dataclass
class Case:
    """One fuzz input: a YAML tree (``tree``) or the raw bytes of a file (``data``)."""

    label: str
    """Which base and which mutations made it, e.g. ``paper-2d.yaml: bad_number(bounds[0][1]=nan)``."""
    tree: Any = None
    data: bytes | None = None
    mutations: list[str] = field(default_factory=list)


def bases() -> list[tuple[str, str]]:
    """(file name, text) of every bundled scenario and suite scene (not the suite definition)."""
    out = []
    for folder in ("scenarios", "bench/suite"):
        root = resources.files("ptm_drake")
        for part in folder.split("/"):
            root = root / part
        for entry in sorted(root.iterdir(), key=lambda p: p.name):
            if entry.name.endswith(".yaml") and entry.name != "suite.yaml":
                out.append((entry.name, entry.read_text(encoding="utf-8")))
    return out


_BAD_NUMBERS = [0, -1, -0.0, 1e-320, -1e-9, 1e308, -1e308, 1e300, 10 ** 400, -(10 ** 400), math.nan, math.inf,
                -math.inf, 2 ** 63, 2 ** 31, 1e6, 1e9, 1e15, 0.5, 3]
_NOT_NUMBERS = ["3.5", "1e3", "abc", "", "nan", "inf", True, False, None, [], {}, [1, 2], {"x": 1}, "0x10"]
_KEYS = ["name", "dim", "bounds", "start", "goal", "goal_tolerance", "safe_distance", "obstacles",
         "dynamic_obstacles", "sensors", "count", "radius", "resolution", "type", "center", "min", "max",
         "velocity", "waypoints", "speed", "position", "description", "bogus", "Bounds", "dims", ""]


def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path (tuple of keys and indices) into a tree, the root included; lists are
    sampled (at most 8 items each) so a huge tree gives a bounded list."""
    out = [prefix]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(node, list):
        n = len(node)
        picks = range(n) if n <= 8 else sorted({0, 1, n - 1, n // 2, n // 3, *range(2, 5)})
        for i in picks:
            out += _paths(node[i], prefix + (i,))
    return out


def _get(tree, path):
    for p in path:
        tree = tree[p]
    return tree


def _set(tree, path, value):
    if not path:
        return value
    _get(tree, path[:-1])[path[-1]] = value
    return tree


def _fmt(path) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "<root>"


class Mutator:
    """Seeded mutations of the bundled scenario files: ``case(i)`` is the i-th case of
    ``seed``, the same on every machine (Python's ``random``, seeded per case)."""

    TREE = ("drop_key", "wrong_type", "bad_number", "scale", "huge_list", "deep_nesting", "shared_alias",
            "unknown_key", "string_for_number", "swap", "sensors", "dim_flip", "duplicate_list_item")
    TEXT = ("empty", "binary_junk", "truncate", "alias_bomb", "deep_text", "flip_bytes", "yaml_junk",
            "anchors", "huge_text")

    def __init__(self, seed: int = 0, max_list: int = 3000):
        self.seed = seed
        self.max_list = max_list
        self.bases = bases()
        # Pickled once: unpickling a tree is several times faster than deep-copying it.
        self._pickled = [pickle.dumps(yaml.safe_load(text)) for _, text in self.bases]

    def case(self, i: int) -> Case:
        rng = random.Random(f"{self.seed}:{i}")
        k = rng.randrange(len(self.bases))
        name, text = self.bases[k]
        if rng.random() < 0.2:
            kind = rng.choice(self.TEXT)
            data, what = getattr(self, "_text_" + kind)(rng, text)
            return Case(f"{name}: {kind}({what})", data=data, mutations=[kind])
        tree = pickle.loads(self._pickled[k])
        done = []
        for _ in range(rng.choice((1, 1, 1, 2, 3))):
            kind = rng.choice(self.TREE)
            tree, what = getattr(self, "_tree_" + kind)(rng, tree)
            done.append(f"{kind}({what})")
        case = Case(f"{name}: {' + '.join(done)}", tree=tree, mutations=[d.split("(")[0] for d in done])
        if rng.random() < 0.15:  # through a file, as a user's would be read
            try:
                case.data = yaml.safe_dump(tree, sort_keys=False).encode()
                case.tree = None
            except (yaml.YAMLError, RecursionError, ValueError):
                pass
        return case

    # -- tree mutations: (tree, what) -----------------------------------------------------
    def _pick(self, rng, tree, want=None):
        paths = [p for p in _paths(tree) if want is None or want(_get(tree, p))]
        return rng.choice(paths) if paths else None

    def _tree_drop_key(self, rng, tree):
        path = self._pick(rng, tree, lambda v: isinstance(v, dict) and v)
        if path is None:
            return tree, "-"
        key = rng.choice(list(_get(tree, path)))
        del _get(tree, path)[key]
        return tree, _fmt(path + (key,))

    def _tree_wrong_type(self, rng, tree):
        path = self._pick(rng, tree)
        value = rng.choice(_NOT_NUMBERS + [0, 1.5, "text", [[1, 2], [3, 4]], {"type": "box"}])
        return _set(tree, path, copy.deepcopy(value)), f"{_fmt(path)}={short_repr(value)}"

    def _tree_bad_number(self, rng, tree):
        path = self._pick(rng, tree, lambda v: isinstance(v, (int, float)) and not isinstance(v, bool))
        if path is None:
            return tree, "-"
        value = rng.choice(_BAD_NUMBERS)
        if rng.random() < 0.3:
            value = _get(tree, path) * rng.choice((-1, 1000, 1e-3, 1e9, 0))
        return _set(tree, path, value), f"{_fmt(path)}={short_repr(value)}"

    def _tree_scale(self, rng, tree):
        k = rng.choice((1000.0, 1000.0, 1e-3, 1e6, 1e-6, -1.0))
        return scale_tree(tree, k), f"x{k:g}"

    def _tree_huge_list(self, rng, tree):
        path = self._pick(rng, tree, lambda v: isinstance(v, list) and v)
        if path is None:
            return tree, "-"
        items = _get(tree, path)
        n = rng.choice((10, 100, self.max_list))
        grown = [copy.deepcopy(items[j % len(items)]) for j in range(n)]
        return _set(tree, path, grown), f"{_fmt(path)} x{n}"

    def _tree_deep_nesting(self, rng, tree):
        path = self._pick(rng, tree)
        value = _get(tree, path)
        depth = rng.choice((5, 40, 200))
        for _ in range(depth):
            value = [value] if rng.random() < 0.5 else {"k": value}
        return _set(tree, path, value), f"{_fmt(path)} depth {depth}"

    def _tree_shared_alias(self, rng, tree):
        """One node in two places (what a YAML alias makes), possibly inside itself's parent."""
        src = self._pick(rng, tree)
        dst = self._pick(rng, tree)
        if dst is None or src is None or dst[:len(src)] == src:
            return tree, "-"
        return _set(tree, dst, _get(tree, src)), f"{_fmt(dst)}=*{_fmt(src)}"

    def _tree_unknown_key(self, rng, tree):
        path = self._pick(rng, tree, lambda v: isinstance(v, dict))
        if path is None:
            return tree, "-"
        key = rng.choice(_KEYS + [1, None, 2.5, True])
        _get(tree, path)[key] = rng.choice(_BAD_NUMBERS + _NOT_NUMBERS)
        return tree, _fmt(path + (str(key),))

    def _tree_string_for_number(self, rng, tree):
        path = self._pick(rng, tree, lambda v: isinstance(v, (int, float)) and not isinstance(v, bool))
        if path is None:
            return tree, "-"
        value = rng.choice((str(_get(tree, path)), f"{_get(tree, path)} m", "1e3", "abc", "½"))
        return _set(tree, path, value), f"{_fmt(path)}={value!r}"

    def _tree_swap(self, rng, tree):
        if not isinstance(tree, dict) or len(tree) < 2:
            return tree, "-"
        a, b = rng.sample(list(tree), 2)
        tree[a], tree[b] = tree[b], tree[a]
        return tree, f"{a}<->{b}"

    def _tree_sensors(self, rng, tree):
        if not isinstance(tree, dict):
            return tree, "-"
        count = rng.choice((0, 1, 12, 10_000, 10 ** 7, 10 ** 30, -3, 2.5))
        radius = rng.choice((0, 0.0, 1e-9, 5, 1e6, 1e308, -1, math.nan))
        spec = {"count": count, "radius": radius}
        if rng.random() < 0.5:
            spec["resolution"] = rng.choice((1e-9, 1e-3, 0.01, 1, 1e6, 0, -1, math.inf, "1"))
        if rng.random() < 0.2:
            dim = tree.get("dim", 2) if isinstance(tree.get("dim"), int) else 2
            spec = [{"position": [rng.uniform(0, 50) for _ in range(max(1, min(dim, 3)))],
                     "radius": rng.choice((0, 1, 5))} for _ in range(rng.choice((1, 100, self.max_list)))]
        tree["sensors"] = spec
        return tree, short_repr(spec)

    def _tree_dim_flip(self, rng, tree):
        if not isinstance(tree, dict):
            return tree, "-"
        value = rng.choice((2, 3, 1, 4, 0, -2, 2.0, "2", True, None, 10 ** 6))
        tree["dim"] = value
        return tree, f"dim={value!r}"

    def _tree_duplicate_list_item(self, rng, tree):
        path = self._pick(rng, tree, lambda v: isinstance(v, list) and v)
        if path is None:
            return tree, "-"
        items = _get(tree, path)
        items.insert(rng.randrange(len(items) + 1), copy.deepcopy(rng.choice(items)))
        return tree, _fmt(path)

    # -- text mutations: (bytes, what) ----------------------------------------------------
    def _text_empty(self, rng, text):
        data = rng.choice((b"", b"   \n", b"---\n", b"~\n", b"# only a comment\n", b"...\n", b"---\n---\n"))
        return data, repr(data)

    def _text_binary_junk(self, rng, text):
        n = rng.choice((1, 16, 512, 4096))
        data = bytes(rng.randrange(256) for _ in range(n))
        if rng.random() < 0.5:
            data = text.encode()[: rng.randrange(len(text) + 1)] + data
        return data, f"{n} bytes"

    def _text_truncate(self, rng, text):
        cut = rng.randrange(len(text) + 1)
        return text[:cut].encode(), f"at {cut}"

    def _text_alias_bomb(self, rng, text):
        levels = rng.choice((5, 9, 30))
        lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
        lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]" for i in range(1, levels)]
        key = rng.choice(("obstacles", "bounds", "name", "sensors", "bogus", "start"))
        bomb = "\n".join(lines) + f"\n{key}: *a{levels - 1}\n"
        if rng.random() < 0.5:
            return (text + "\n" + bomb).encode(), f"{levels} levels into {key} (duplicate keys)"
        return bomb.encode(), f"{levels} levels into {key}"

    def _text_deep_text(self, rng, text):
        depth = rng.choice((33, 100, 5000, 100_000))
        flow = "[" * depth + "]" * depth if rng.random() < 0.5 else "{a: " * depth + "1" + "}" * depth
        return f"dim: 2\nbounds: {flow}\n".encode(), f"depth {depth}"

    def _text_flip_bytes(self, rng, text):
        data = bytearray(text.encode())
        for _ in range(rng.choice((1, 3, 20))):
            if data:
                data[rng.randrange(len(data))] = rng.randrange(256)
        return bytes(data), "bytes"

    def _text_yaml_junk(self, rng, text):
        junk = rng.choice((
            "!!python/object/apply:os.system ['true']", "!!binary AAAA", "? [a, b]\n: c", "&a [*a]", "*undefined",
            "%YAML 9.9\n---\na: 1", "\t- tab", "a: b: c", "dim: !!float 2", "start: !!set {1, 2}",
            "bounds: !!timestamp 2001-12-14", "{[1]: 2}", "- - - -", "\x00", "\ufeffdim: 2", "goal: 0o777",
            "dim: 0x2", "goal_tolerance: .inf", "safe_distance: .nan", "name: &n x\ndescription: *n",
            "obstacles: !!omap [a: 1]", "dim: 2\ndim: 3",
        ))
        if rng.random() < 0.5:
            return (text + "\n" + junk + "\n").encode(), repr(junk)
        return junk.encode(), repr(junk)

    def _text_anchors(self, rng, text):
        """Aliases inside a valid file: one obstacle list used twice, a point reused."""
        extra = ("\nx-shared: &pt [1.0, 1.0]\n" if rng.random() < 0.5 else "\n")
        data = text.replace("obstacles:", "obstacles: &obs", 1)
        data += extra + "dynamic_obstacles: *obs\n"
        return data.encode(), "obstacles reused as dynamic_obstacles"

    def _text_huge_text(self, rng, text):
        n = rng.choice((1000, max(1000, 7 * self.max_list)))
        line = "  - {type: circle, center: [5, 5], radius: 0.01}\n"
        return (text.split("obstacles:")[0] + "obstacles:\n" + line * n).encode(), f"{n} obstacles"


def short_repr(value: Any, limit: int = 40) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


# ---------------------------------------------------------------------------
# One case, end to end.

import signal  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
from pathlib import Path  # noqa: E402

__all__ += ["Outcome", "run_case", "OUTCOMES"]

OUTCOMES = ("clean_error", "success", "other_exception", "hang", "overrun")
"""What a case can end in: a documented error (ConfigError and subclasses), everything
succeeded (whatever the plans' status), any other exception (or a plan with status
``error``), past the wall bound, a plan past its time limit by more than allowed."""


class _Hang(BaseException):
    """Raised by the watchdog in the case's own thread (BaseException: no except catches it)."""


@dataclass
class Outcome:
    kind: str
    detail: str = ""
    seconds: float = 0.0
    worst_overrun: float = 0.0
    """The largest planning_time_s - limit over the case's plans (s)."""


def run_case(case: Case, *, planners=("irpa", "rrt_connect"), time_limit: float = 0.2, iterations: int = 50,
             overrun: float = 0.1, wall_bound: float = 10.0, workdir: str | Path | None = None,
             seed: int = 0) -> Outcome:
    """Load (from the file bytes or the tree), build the problem and plan with each planner
    under ``IterationLimit(iterations) | TimeLimit(time_limit)``; classify the end.

    A watchdog (SIGALRM, so the main thread only) interrupts the case past ``wall_bound``
    seconds: "hang". A plan whose ``planning_time_s`` exceeds ``time_limit + overrun``:
    "overrun" (the caller's slack for a loaded machine belongs in ``overrun``).
    """
    from ptm_drake.config import ConfigError
    from ptm_drake.planners import make_planner
    from ptm_drake.problem import IterationLimit, Status, TimeLimit
    from ptm_drake.scenario import build_problem, load_scenario, parse_scenario

    def on_alarm(signum, frame):
        raise _Hang()

    t0 = time.perf_counter()
    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, wall_bound)
    worst = -math.inf
    try:
        try:
            if case.data is not None:
                with tempfile.NamedTemporaryFile("wb", suffix=".yaml", dir=workdir, delete=False) as f:
                    f.write(case.data)
                try:
                    scenario = load_scenario(f.name)
                finally:
                    Path(f.name).unlink(missing_ok=True)
            else:
                scenario = parse_scenario(case.tree, "fuzz.yaml")
            problem = build_problem(scenario)
            for name in planners:
                result = make_planner(name, rng=seed).solve(problem, IterationLimit(iterations) | TimeLimit(time_limit))
                worst = max(worst, result.planning_time_s - time_limit)
                if result.status == Status.ERROR:
                    return Outcome("other_exception", f"{name}: status error: {result.extra.get('error')}",
                                   time.perf_counter() - t0, worst)
                if result.planning_time_s > time_limit + overrun:
                    return Outcome("overrun", f"{name}: {result.planning_time_s:.3f} s for a {time_limit} s limit",
                                   time.perf_counter() - t0, worst)
        except ConfigError as exc:
            text = str(exc)
            if "\n" in text or not text:
                return Outcome("other_exception", f"ConfigError not on one line: {text!r}", time.perf_counter() - t0)
            return Outcome("clean_error", text, time.perf_counter() - t0, worst)
        except _Hang:
            raise
        except Exception as exc:  # noqa: BLE001 - the point: anything else is a finding
            where = traceback.extract_tb(exc.__traceback__)[-1]
            return Outcome("other_exception", f"{type(exc).__name__}: {str(exc)[:300]} "
                                              f"({Path(where.filename).name}:{where.lineno})",
                           time.perf_counter() - t0, worst)
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
    except _Hang:
        return Outcome("hang", f"past {wall_bound} s", time.perf_counter() - t0, worst)
    finally:
        signal.signal(signal.SIGALRM, previous)
    return Outcome("success", "", time.perf_counter() - t0, worst)
