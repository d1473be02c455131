"""The file formats' one definition: scenario files and experiment files.

Each format is a tree of the small declarative nodes below (:class:`Record`,
:class:`Number`, :class:`Point`, ...). The same tree

- checks a parsed YAML tree (:meth:`Node.check`): the first problem is one
  ``fail(key, reason)`` call, ``key`` the path of the offending value
  (``obstacles[3].radius``), so the loaders' errors name file, key and reason
  in one line; what it returns is the tree with numbers as floats, points as
  float arrays and the defaults filled in;
- writes the JSON Schema (draft 2020-12) of the format (:func:`json_schema`,
  ``ptm-drake schema scenario|experiment``).

What a tree cannot say (a box's ``min <= max``, start and goal inside the
bounds and outside every inflated obstacle, files and bundled names that
exist, planner options in range) the loaders check after it, in
:mod:`ptm_drake.scenario` and :mod:`ptm_drake.bench.experiment`; the schema
then accepts a few files the loader refuses, never the other way round.
docs/scenario-format.md explains why this is a table of our own and not
pydantic.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any, Callable

from ptm_drake.config import short

__all__ = ["Node", "Number", "Integer", "Text", "Choice", "Dim", "Point", "Numbers", "Bounds", "ListOf", "Key",
           "Record", "Tagged", "ByType", "ByKey", "Mapping", "Rule", "Context", "SCENARIO", "EXPERIMENT",
           "json_schema", "ROBOT_SCENE", "FORMATS", "schema_keys", "key_table", "SCHEMA_DIALECT"]

SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"


class Context:
    """What a check needs besides the value: ``fail(key, reason)`` (raises) and the scenario's dim."""

    def __init__(self, fail: Callable[[str, str], Any]):
        self.fail = fail
        self.dim: int | None = None


def _join(key: str, name: str) -> str:
    return f"{key}.{name}" if key else str(name)


def _nullable(schema: dict) -> dict:
    return {"anyOf": [schema, {"type": "null"}]}


class Node:
    """One value of a format: ``check`` it, or describe it as JSON Schema (``dim``: 2, 3 or None)."""

    doc: str = ""

    def check(self, value: Any, key: str, ctx: Context) -> Any:
        raise NotImplementedError

    def schema(self, dim: int | None) -> dict:
        raise NotImplementedError

    def _doc(self, out: dict) -> dict:
        if self.doc:
            out["description"] = self.doc
        return out


@dataclass
class Number(Node):
    """A finite number (a YAML boolean is not one); ``minimum`` (>=) or ``above`` (>)."""

    minimum: float | None = None
    above: float | None = None
    unit: str = ""
    doc: str = ""

    def check(self, value, key, ctx):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            ctx.fail(key, f"expected a number, got {type(value).__name__} {short(value)}")
        try:
            x = float(value)
        except OverflowError:
            x = math.inf  # an integer too large for a float
        if not math.isfinite(x):
            ctx.fail(key, f"expected a finite number, got {short(value)}")
        if self.above is not None and x <= self.above:
            ctx.fail(key, f"must be > {self.above:g}, got {short(value)}")
        if self.minimum is not None and x < self.minimum:
            ctx.fail(key, f"must be >= {self.minimum:g}, got {short(value)}")
        return x

    def schema(self, dim):
        out: dict = {"type": "number"}
        if self.minimum is not None:
            out["minimum"] = self.minimum
        if self.above is not None:
            out["exclusiveMinimum"] = self.above
        if self.unit:
            out["x-unit"] = self.unit
        return self._doc(out)


@dataclass
class Integer(Node):
    minimum: int | None = None
    maximum: int | None = None
    doc: str = ""

    def check(self, value, key, ctx):
        if isinstance(value, bool) or not isinstance(value, int):
            ctx.fail(key, f"expected an integer, got {short(value)}")
        if (self.minimum is not None and value < self.minimum) or (self.maximum is not None and value > self.maximum):
            low = self.minimum if self.minimum is not None else "-inf"
            high = self.maximum if self.maximum is not None else "inf"
            ctx.fail(key, f"must be in [{low}, {high}], got {value}")
        return int(value)

    def schema(self, dim):
        out: dict = {"type": "integer"}
        if self.minimum is not None:
            out["minimum"] = self.minimum
        if self.maximum is not None:
            out["maximum"] = self.maximum
        return self._doc(out)


@dataclass
class Text(Node):
    """A string; ``nonempty`` after stripping, at most ``max_length`` characters, ``one_line``."""

    nonempty: bool = False
    """Not empty, nor only blanks."""
    min_length: int = 0
    max_length: int | None = None
    one_line: bool = False
    what: str = "a string"
    doc: str = ""

    def check(self, value, key, ctx):
        ok = isinstance(value, str)
        if ok and ((self.nonempty and not value.strip()) or len(value) < self.min_length):
            ok = False
        if ok and self.max_length is not None and len(value) > self.max_length:
            ok = False
        if ok and self.one_line and "\n" in value:
            ok = False
        if not ok:
            ctx.fail(key, f"expected {self.what}, got {short(value)}")
        return value

    def schema(self, dim):
        out: dict = {"type": "string"}
        if self.nonempty:
            out["pattern"] = r"\S"
        if self.min_length:
            out["minLength"] = self.min_length
        if self.max_length is not None:
            out["maxLength"] = self.max_length
        if self.one_line:
            out["not"] = {"pattern": "\n"}
        return self._doc(out)


@dataclass
class Choice(Node):
    """One of a few words."""

    values: tuple[str, ...]
    doc: str = ""

    def check(self, value, key, ctx):
        if not isinstance(value, str) or value not in self.values:
            ctx.fail(key, f"must be one of {', '.join(self.values)}, got {short(value)}")
        return value

    def schema(self, dim):
        return self._doc({"enum": list(self.values)})


@dataclass
class Dim(Node):
    """The scenario's dimension, 2 or 3: the length of every :class:`Point` after it."""

    doc: str = ""

    def check(self, value, key, ctx):
        if isinstance(value, bool) or not isinstance(value, int) or value not in (2, 3):
            ctx.fail(key, f"must be 2 or 3, got {short(value)}")
        ctx.dim = value
        return value

    def schema(self, dim):
        return self._doc({"enum": [2, 3]})


@dataclass
class Point(Node):
    """A list of ``dim`` numbers (the scenario's dim, or a fixed ``length``), as a float array."""

    length: int | None = None
    doc: str = ""

    def check(self, value, key, ctx):
        import numpy as np

        n = self.length if self.length is not None else ctx.dim
        if not isinstance(value, (list, tuple)):
            ctx.fail(key, f"expected a list of {n} numbers, got {type(value).__name__}")
        if len(value) != n:
            why = f" (dim is {n})" if self.length is None else ""
            ctx.fail(key, f"expected {n} coordinates{why}, got {len(value)}")
        number = Number()
        return np.array([number.check(v, f"{key}[{i}]", ctx) for i, v in enumerate(value)], dtype=float)

    def schema(self, dim):
        n = self.length if self.length is not None else dim
        out: dict = {"type": "array", "items": {"type": "number"}}
        if n is None:
            out.update(minItems=2, maxItems=3)
        else:
            out.update(minItems=n, maxItems=n)
        return self._doc(out)


@dataclass
class Numbers(Node):
    """A list of numbers of any length (checked further by whoever uses it)."""

    doc: str = ""

    def check(self, value, key, ctx):
        if not isinstance(value, list):
            ctx.fail(key, f"expected a list of numbers, got {short(value)}")
        return [Number().check(v, f"{key}[{i}]", ctx) for i, v in enumerate(value)]

    def schema(self, dim):
        return self._doc({"type": "array", "items": {"type": "number"}})


@dataclass
class Bounds(Node):
    """``dim`` pairs ``[min, max]``, one per axis (``min <= max``)."""

    doc: str = ""

    def check(self, value, key, ctx):
        import numpy as np

        dim = ctx.dim
        if not isinstance(value, list) or len(value) != dim:
            ctx.fail(key, f"expected {dim} [min, max] pairs (dim is {dim})")
        out = np.empty((dim, 2))
        for i, pair in enumerate(value):
            if not isinstance(pair, list) or len(pair) != 2:
                ctx.fail(f"{key}[{i}]", "expected a [min, max] pair")
            out[i, 0] = Number().check(pair[0], f"{key}[{i}][0]", ctx)
            out[i, 1] = Number().check(pair[1], f"{key}[{i}][1]", ctx)
            if out[i, 0] > out[i, 1]:
                ctx.fail(f"{key}[{i}]", f"min > max ({out[i, 0]:g} > {out[i, 1]:g})")
        return out

    def schema(self, dim):
        pair = {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}
        out: dict = {"type": "array", "items": pair}
        if dim is None:
            out.update(minItems=2, maxItems=3)
        else:
            out.update(minItems=dim, maxItems=dim)
        return self._doc(out)


@dataclass
class ListOf(Node):
    item: Node
    min_items: int = 0
    max_items: int | None = None
    what: str = ""
    doc: str = ""

    def check(self, value, key, ctx):
        n_ok = isinstance(value, list) and len(value) >= self.min_items and (
            self.max_items is None or len(value) <= self.max_items)
        if not n_ok:
            if self.what:
                ctx.fail(key, self.what)
            ctx.fail(key, "expected a non-empty list" if self.min_items else "expected a list")
        return [self.item.check(v, f"{key}[{i}]", ctx) for i, v in enumerate(value)]

    def schema(self, dim):
        out: dict = {"type": "array", "items": self.item.schema(dim)}
        if self.min_items:
            out["minItems"] = self.min_items
        if self.max_items is not None:
            out["maxItems"] = self.max_items
        return self._doc(out)


@dataclass
class Mapping(Node):
    """Any mapping (its keys checked by someone else, e.g. a planner's options dataclass)."""

    doc: str = ""
    what: str = "a mapping"
    schema_of: Callable[[], dict] | None = None
    """Builds this mapping's schema (e.g. from the planners' options dataclasses)."""
    empty: tuple = ()
    """Values that also mean an empty mapping (kept so that files valid before stay valid)."""

    def check(self, value, key, ctx):
        if self.empty and not isinstance(value, dict) and isinstance(value, (list, str, int, float)) and not value:
            return {}  # a YAML value that is false: [], "", 0, 0.0, false
        if not isinstance(value, dict):
            ctx.fail(key, f"expected {self.what}, got {short(value)}")
        return value

    def schema(self, dim):
        out = self.schema_of() if self.schema_of else {"type": "object"}
        if self.empty:
            out = {"anyOf": [out, {"enum": list(self.empty)}]}
        return self._doc(out)


@dataclass
class Key:
    """One key of a :class:`Record`: its value's node, whether it is required, its default."""

    node: Node
    required: bool = False
    default: Any = None
    """The value the loader uses when the key is absent (None: no default, or one from elsewhere)."""
    default_doc: str = ""
    """The default in words, when it is not a constant (e.g. "the file's stem")."""
    nullable: bool = False
    """``null`` is allowed and means the default."""
    doc: str = ""


@dataclass
class Rule:
    """A rule between the keys of one record:

    - ``exclusive``: ``a`` and ``b`` not both (the error at ``a``);
    - ``needs_one``: ``a`` or ``b`` present (the error at the record);
    - ``required_with``: ``a`` required when ``b`` is present;
    - ``required_without``: ``a`` required when ``b`` is absent;
    - ``only_when``: ``a`` present exactly when key ``b`` equals ``value``
      (``reason``: ``a`` missing; ``reason_extra``: ``a`` present otherwise).
    """

    kind: str
    a: str
    b: str
    reason: str = ""
    value: Any = None
    reason_extra: str = ""

    def check(self, m: dict, key: str, ctx: Context) -> None:
        a, b = self.a, self.b
        if self.kind == "exclusive" and a in m and b in m:
            ctx.fail(_join(key, a), self.reason or f"give either {a} or {b}, not both")
        elif self.kind == "needs_one" and a not in m and b not in m:
            ctx.fail(key, self.reason or f"needs {a} or {b}")
        elif self.kind == "required_with" and b in m and a not in m:
            ctx.fail(_join(key, a), self.reason or "missing required key")
        elif self.kind == "required_without" and b not in m and a not in m:
            ctx.fail(_join(key, a), self.reason or "missing required key")
        elif self.kind == "only_when":
            on = m.get(b) == self.value
            if on and a not in m:
                ctx.fail(_join(key, a), self.reason)
            if not on and a in m:
                ctx.fail(_join(key, a), self.reason_extra)

    def schema(self) -> dict:
        a, b = self.a, self.b
        if self.kind == "exclusive":
            return {"not": {"required": [a, b]}}
        if self.kind in ("needs_one", "required_without"):
            return {"anyOf": [{"required": [a]}, {"required": [b]}]}
        if self.kind == "required_with":
            return {"dependentRequired": {b: [a]}}
        if self.kind == "only_when":
            return {"if": {"properties": {b: {"const": self.value}}, "required": [b]},
                    "then": {"required": [a]}, "else": {"not": {"required": [a]}}}
        raise ValueError(f"unknown rule {self.kind!r}")


@dataclass
class Record(Node):
    """A mapping with known keys (any other key is refused), checked in declaration order."""

    keys: dict[str, Key]
    rules: tuple[Rule, ...] = ()
    doc: str = ""
    title: str = ""
    extra_keys: Callable[[], dict[str, Node]] | None = None
    """More keys known at run time (plugin scene kinds), with their nodes; not in the schema."""
    sorted_unknown: bool = False
    """Report the alphabetically first unknown key (else the first in the file)."""

    def allowed(self) -> dict[str, Node]:
        out = {k: v.node for k, v in self.keys.items()}
        if self.extra_keys is not None:
            for k, node in self.extra_keys().items():
                out.setdefault(k, node)
        return out

    def check(self, value, key, ctx):
        if not isinstance(value, dict):
            ctx.fail(key, f"expected a mapping, got {type(value).__name__}")
        allowed = self.allowed()
        unknown = [k for k in value if k not in allowed]
        if unknown:
            first = sorted(map(str, unknown))[0] if self.sorted_unknown else unknown[0]
            ctx.fail(_join(key, first), f"unknown key (allowed: {', '.join(sorted(allowed))})")
        for name, k in self.keys.items():
            if k.required and name not in value:
                ctx.fail(_join(key, name), "missing required key")
        for rule in self.rules:
            rule.check(value, key, ctx)
        out = {}
        for name, node in allowed.items():
            k = self.keys.get(name)
            if name not in value or (value[name] is None and k is not None and k.nullable):
                if k is not None and k.default is not None:
                    out[name] = k.default() if callable(k.default) else k.default
                continue
            out[name] = node.check(value[name], _join(key, name), ctx)
        return out

    def schema(self, dim):
        props = {}
        for name, k in self.keys.items():
            s = k.node.schema(dim)
            if k.doc and "description" not in s:
                s["description"] = k.doc
            if k.default is not None and not callable(k.default):
                s["default"] = k.default
            if k.nullable:
                s = _nullable(s)
            props[name] = s
        out: dict = {"type": "object", "properties": props, "additionalProperties": False}
        if self.title:
            out["title"] = self.title
        required = [n for n, k in self.keys.items() if k.required]
        if required:
            out["required"] = required
        rules = [r.schema() for r in self.rules]
        if rules:
            out["allOf"] = rules
        return self._doc(out)


@dataclass
class Tagged(Node):
    """A mapping whose ``tag`` key says which :class:`Record` it is (``cases``: tag word -> record)."""

    tag: str
    cases: dict[str, Record]
    what: str = "type"
    doc: str = ""

    def check(self, value, key, ctx):
        if not isinstance(value, dict):
            ctx.fail(key, f"expected a mapping, got {type(value).__name__}")
        if self.tag not in value:
            ctx.fail(_join(key, self.tag), "missing required key")
        word = value[self.tag]
        if not isinstance(word, str) or word not in self.cases:
            ctx.fail(_join(key, self.tag), f"unknown {self.what} {short(word)} (expected {self._words()})")
        return self.cases[word].check(value, key, ctx)

    def _words(self) -> str:
        words = list(self.cases)
        return ", ".join(words[:-1]) + " or " + words[-1] if len(words) > 1 else words[0]

    def schema(self, dim):
        groups: dict[int, list[str]] = {}
        for word, rec in self.cases.items():
            groups.setdefault(id(rec), []).append(word)
        variants = []
        for words in groups.values():
            s = self.cases[words[0]].schema(dim)
            s["properties"] = {**s["properties"], self.tag: {"enum": words}}
            variants.append(s)
        return self._doc({"type": "object", "required": [self.tag], "oneOf": variants})


@dataclass
class ByType(Node):
    """A value that is one of a few kinds by its YAML type: ``string``, ``list`` or ``mapping``."""

    string: Node | None = None
    list: Node | None = None
    mapping: Node | None = None
    what: str = ""
    doc: str = ""

    def check(self, value, key, ctx):
        for kind, node in (("string", self.string), ("list", self.list), ("mapping", self.mapping)):
            if node is not None and isinstance(value, {"string": str, "list": list, "mapping": dict}[kind]):
                return node.check(value, key, ctx)
        ctx.fail(key, f"{self.what}; got {short(value)}" if self.what else f"unexpected value {short(value)}")

    def schema(self, dim):
        variants = [n.schema(dim) for n in (self.string, self.list, self.mapping) if n is not None]
        return self._doc({"anyOf": variants})


@dataclass
class ByKey(Node):
    """A mapping that is one of a few records by which key it has (the first listed that it has)."""

    cases: tuple[tuple[str, Record], ...]
    what: str = ""
    doc: str = ""

    def check(self, value, key, ctx):
        if not isinstance(value, dict):
            ctx.fail(key, f"expected a mapping, got {type(value).__name__}")
        for word, rec in self.cases:
            if word in value:
                return rec.check(value, key, ctx)
        ctx.fail(key, self.what or f"expected one of the keys {', '.join(w for w, _ in self.cases)}")

    def schema(self, dim):
        return self._doc({"oneOf": [rec.schema(dim) for _, rec in self.cases]})


# --------------------------------------------------------------------------- the scenario format

_LENGTH = "scenario units"
_RADIUS = Number(minimum=0.0, unit=_LENGTH, doc="radius")


def _shape(kind: str, dynamic: bool) -> Record:
    word = "circle or sphere (either word in 2D and 3D)" if kind == "sphere" else "box: axis-aligned"
    keys: dict[str, Key] = {"type": Key(Text(), required=True, doc=word)}
    if kind == "sphere":
        keys["center"] = Key(Point(doc="centre"), required=not dynamic,
                             default_doc="the first waypoint (required with velocity)" if dynamic else "")
        keys["radius"] = Key(_RADIUS, required=True)
    else:
        keys["min"] = Key(Point(doc="lowest corner (min <= max on every axis)"), required=True)
        keys["max"] = Key(Point(doc="highest corner"), required=True)
    rules: list[Rule] = []
    if dynamic:
        keys["velocity"] = Key(Point(doc="linear motion (units/s), reflected off the bounds"),
                               default_doc="none (give velocity or waypoints)")
        keys["waypoints"] = Key(ListOf(Point(), min_items=1, what="expected a non-empty list of points",
                                       doc="piecewise-linear path, looped; the shape starts at the first point"),
                                default_doc="none (give velocity or waypoints)")
        keys["speed"] = Key(Number(minimum=0.0, unit=f"{_LENGTH}/s", doc="speed along the waypoints"),
                            default_doc="required with waypoints")
        rules += [Rule("exclusive", "velocity", "waypoints"),
                  Rule("needs_one", "velocity", "waypoints", reason="a dynamic obstacle needs velocity or waypoints"),
                  Rule("exclusive", "speed", "velocity", reason="speed goes with waypoints, not with velocity"),
                  Rule("required_with", "speed", "waypoints")]
        if kind == "sphere":
            rules += [Rule("exclusive", "center", "waypoints", reason="give either center or waypoints, not both"),
                      Rule("required_without", "center", "waypoints")]
    return Record(keys, rules=tuple(rules))


def _obstacle(dynamic: bool) -> Tagged:
    sphere, box = _shape("sphere", dynamic), _shape("box", dynamic)
    return Tagged("type", {"circle": sphere, "sphere": sphere, "box": box}, what="obstacle type",
                  doc="a moving obstacle" if dynamic else "a static obstacle")


SCENARIO = Record(
    title="ptm-drake scenario file (version 1)",
    doc="A planning problem: docs/scenario-format.md.",
    keys={
        "dim": Key(Dim(doc="workspace dimension"), required=True),
        "bounds": Key(Bounds(doc="[min, max] per axis, inclusive"), required=True),
        "name": Key(Text(min_length=1, what="a non-empty string", doc="identifier, free text"),
                    default_doc="the file's stem"),
        "description": Key(Text(doc="free text"), default=""),
        "start": Key(Point(doc="start point"), required=True),
        "goal": Key(Point(doc="goal point"), required=True),
        "goal_tolerance": Key(Number(minimum=0.0, unit=_LENGTH), default=0.5,
                              doc="the goal is reached within this distance of it"),
        "safe_distance": Key(Number(minimum=0.0, unit=_LENGTH), default=0.0,
                             doc="d_safe: every obstacle is inflated by it"),
        "obstacles": Key(ListOf(_obstacle(False)), nullable=True, default=list, default_doc="none",
                         doc="static obstacles"),
        "dynamic_obstacles": Key(ListOf(_obstacle(True)), nullable=True, default=list, default_doc="none",
                                 doc="obstacles that move with time t >= 0"),
        "sensors": Key(ByType(
            list=ListOf(Record({
                "position": Key(Point(doc="sensor position"), required=True),
                "radius": Key(Number(minimum=0.0, unit=_LENGTH, doc="coverage radius"), required=True),
            }, doc="one visual sensor")),
            mapping=Record({
                "count": Key(Integer(minimum=0, doc="how many sensors"), required=True),
                "radius": Key(Number(minimum=0.0, unit=_LENGTH, doc="coverage radius"), required=True),
                "resolution": Key(Number(above=0.0, unit=_LENGTH, doc="deployment grid cell size"),
                                  nullable=True, default_doc="from the scene"),
            }, doc="an automatic deployment"),
            what="expected a list of {position, radius} or a mapping {count, radius}",
            doc="visual sensors: an explicit list, or an automatic deployment"), nullable=True, default_doc="none"),
    },
)


# --------------------------------------------------------------------------- the experiment format


def _planner_names() -> list[str]:
    from ptm_drake.planners import PLANNERS

    return list(PLANNERS)


@dataclass
class PlannerName(Node):
    """A planner's contract name, or ``ompl:NAME``."""

    doc: str = "a planner: " + "rrt, goal_bias_rrt, ..., or ompl:NAME"

    def check(self, value, key, ctx):
        if not isinstance(value, str) or not value:
            ctx.fail(key, f"expected a planner name, got {short(value)}")
        if not value.startswith("ompl:") and value not in _planner_names():
            ctx.fail(key, f"unknown planner {value!r} (known: {', '.join(_planner_names())}, ompl:NAME)")
        return value

    def schema(self, dim):
        return self._doc({"anyOf": [{"enum": _planner_names()}, {"type": "string", "pattern": "^ompl:.+"}]})


def _option_schema(hint) -> dict:
    import types
    import typing

    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        base = _option_schema(inner[0]) if len(inner) == 1 else {}
        return {"anyOf": [base, {"type": "null"}]} if type(None) in args else base
    return {bool: {"type": "boolean"}, int: {"type": "integer"}, float: {"type": "number"},
            str: {"type": "string"}}.get(hint, {})


def planner_options_schema() -> dict:
    """The ``options`` of a planner entry: for each of our planners, its options dataclass's fields
    (the one definition of planner options; ranges are the dataclass's own checks)."""
    import dataclasses
    import typing

    from ptm_drake.planners import PLANNERS

    cases = []
    for name, cls in PLANNERS.items():
        options = type(cls.default_options())
        hints = typing.get_type_hints(options)
        props = {}
        for f in dataclasses.fields(options):
            s = _option_schema(hints[f.name])
            default = getattr(cls.default_options(), f.name)
            if isinstance(default, (bool, int, float, str)) and not (isinstance(default, float)
                                                                     and not math.isfinite(default)):
                s = {**s, "default": default}
            props[f.name] = s
        cases.append({"if": {"properties": {"name": {"const": name}}, "required": ["name"]},
                      "then": {"properties": {"options": {"anyOf": [
                          {"type": "object", "properties": props, "additionalProperties": False},
                          {"type": "null"}, {"enum": list(_NO_OPTIONS)}]}}}})
    return {"allOf": cases}


def _plugin_kinds() -> dict[str, Node]:
    from ptm_drake.bench.scenes import SCENE_KINDS

    return {k: Mapping() for k in SCENE_KINDS}


_SCENE_NAME = Text(nonempty=True, max_length=120, one_line=True,
                   what="a one-line name of at most 120 characters", doc="the scene's name in the records")
_SCENARIO_REF = Text(min_length=1, what="a scenario file or bundled name",
                     doc="a scenario file (ending in .yaml or .yml, relative to the experiment) or a bundled name")
_FILE = Text(what="a file path relative to the experiment")
_XY = Point(length=2, doc="[x, y] in map coordinates")

ROBOT_SCENE = Record({
    "joints": Key(Choice(("base", "arm", "all")), default="base",
                  doc="what is planned: base (x, y, yaw), arm (6 joints) or all (9)"),
    "start": Key(Numbers(doc="start configuration (3, 6 or 9 numbers by joints)"),
                 default_doc="the scenario's start"),
    "goal": Key(Numbers(doc="goal configuration (3, 6 or 9 numbers by joints)"), default_doc="the scenario's goal"),
    "base_pose": Key(Point(length=3, doc="the held base's x, y, heading (joints: arm)"),
                     default_doc="the scenario's start, heading 0"),
    "arm_configuration": Key(Point(length=6, doc="the held arm's joints (joints: base)"), default_doc="folded"),
    "padding": Key(Number(minimum=0.0, unit="m", doc="robot-obstacle margin"), default=0.05),
    "edge_step_size": Key(Number(above=0.0, doc="the edge-check resolution"), default=0.05),
    "goal_tolerance": Key(Number(minimum=0.0, doc="goal tolerance in configuration space"),
                          default_doc="the scenario's (base), 0.1 (arm, all)"),
}, doc="ddr_arm planned with Drake's collision checker (docs/benchmarking.md)", sorted_unknown=True)

_SCENE = ByType(
    string=_SCENARIO_REF,
    mapping=ByKey((
        ("movingai", Record({
            "movingai": Key(_FILE, required=True, doc="the MovingAI .map file"),
            "scen": Key(_FILE, required=True, doc="its .scen queries"),
            "buckets": Key(ListOf(Integer(), min_items=1, what="expected a list of bucket numbers"),
                           default_doc="every bucket of the .scen"),
            "per_bucket": Key(Integer(minimum=1, maximum=10_000), default=1, doc="queries per bucket"),
            "safe_distance": Key(Number(minimum=0.0, unit="cells"), default=0.0),
            "goal_tolerance": Key(Number(minimum=0.0, unit="cells"), default=0.5),
        }, sorted_unknown=True, doc="MovingAI queries")),
        ("ros_map", Record({
            "ros_map": Key(_FILE, required=True, doc="the map_server YAML file"),
            "start": Key(_XY, required=True),
            "goal": Key(_XY, required=True),
            "safe_distance": Key(Number(minimum=0.0, unit="m"), default=0.0),
            "goal_tolerance": Key(Number(minimum=0.0, unit="m"), default=0.5),
            "name": Key(_SCENE_NAME, default_doc="the map's name"),
        }, sorted_unknown=True, doc="a ROS map_server map")),
        ("scenario", Record({
            "scenario": Key(_SCENARIO_REF, required=True),
            "name": Key(_SCENE_NAME, default_doc="the scenario's name"),
            "robot": Key(ROBOT_SCENE, nullable=True, default_doc="none: the scenario's point robot"),
        }, sorted_unknown=True, extra_keys=_plugin_kinds, doc="a scenario, optionally with the robot")),
    ), what="expected one of the keys scenario, movingai, ros_map"),
    what="expected a scenario name or file, or a mapping",
)

_SECONDS = Number(above=0.0, unit="s")
_NO_OPTIONS = ([], "", 0, False)

EXPERIMENT = Record(
    title="ptm-drake experiment file",
    doc="What ptm-drake bench runs: docs/benchmarking.md, 'The experiment file'.",
    sorted_unknown=True,
    keys={
        "name": Key(Text(nonempty=True, max_length=200, what="a non-empty string of at most 200 characters"),
                    required=True, doc="the experiment's name"),
        "description": Key(Text(), default="", doc="free text"),
        "seed": Key(Integer(minimum=0, maximum=2**63 - 1), required=True, doc="the sweep's base seed"),
        "runs": Key(Integer(minimum=1, maximum=1_000_000), required=True, doc="runs per scene and planner"),
        "mode": Key(Choice(("first_solution", "anytime")), default="first_solution",
                    doc="stop at the first solution, or run to the limit recording lengths at times"),
        "termination": Key(Record({
            "time_limit": Key(_SECONDS, doc="seconds per run", default_doc="none (give it or max_iterations)"),
            "max_iterations": Key(Integer(minimum=1, maximum=10**12), doc="iterations per run",
                                  default_doc="none (give it or time_limit)"),
        }, rules=(Rule("needs_one", "time_limit", "max_iterations",
                       reason="required: time_limit (s) and/or max_iterations"),), sorted_unknown=True),
            required=True, doc="when a run stops: the first of the two"),
        "times": Key(ListOf(_SECONDS, min_items=1, max_items=100,
                            what="anytime mode needs a list of 1 to 100 instants (s)"),
                     doc="anytime mode: increasing instants (s) at which path lengths are recorded",
                     default_doc="required in anytime mode, refused otherwise"),
        "scenarios": Key(ListOf(_SCENE, min_items=1), required=True, doc="the scenes"),
        "planners": Key(ListOf(ByType(
            string=PlannerName(),
            mapping=Record({
                "name": Key(PlannerName(), required=True),
                "label": Key(Text(nonempty=True, max_length=100, one_line=True,
                                  what="a one-line label of at most 100 characters"),
                             default_doc="the name", doc="the planner's label in the records (unique)"),
                # [], "", 0 and false meant no options before this definition, and still do.
                "options": Key(Mapping(what="a mapping of option names to values", empty=_NO_OPTIONS),
                               nullable=True, default=dict, default_doc="the planner's defaults",
                               doc="fields of the planner's options dataclass"),
            }, sorted_unknown=True),
            what="expected a planner name or a mapping with name, label, options"), min_items=1),
            required=True, doc="the planners: a name, or {name, label, options}"),
    },
    rules=(Rule("only_when", "times", "mode", value="anytime",
                reason="anytime mode needs a list of 1 to 100 instants (s)",
                reason_extra="only anytime mode records lengths at fixed times"),),
)


FORMATS = {"scenario": SCENARIO, "experiment": EXPERIMENT}


def json_schema(name: str) -> dict:
    """The JSON Schema (draft 2020-12) of the ``scenario`` or ``experiment`` format."""
    if name == "scenario":
        out = {"$schema": SCHEMA_DIALECT, "$id": "https://github.com/ptm-drake/ptm-drake/schemas/scenario.json"}
        # Points have dim numbers: the whole record once per dim, chosen by dim.
        top = SCENARIO.schema(None)
        out.update({k: top[k] for k in ("title", "description")})
        out.update({"type": "object", "required": top["required"],
                    "if": {"properties": {"dim": {"const": 3}}, "required": ["dim"]},
                    "then": {"$ref": "#/$defs/scenario-3d"}, "else": {"$ref": "#/$defs/scenario-2d"},
                    "$defs": {"scenario-2d": SCENARIO.schema(2), "scenario-3d": SCENARIO.schema(3)}})
        for d in out["$defs"].values():
            d.pop("title", None)
            d.pop("description", None)
        return out
    if name == "experiment":
        out = {"$schema": SCHEMA_DIALECT, "$id": "https://github.com/ptm-drake/ptm-drake/schemas/experiment.json"}
        out.update(EXPERIMENT.schema(None))
        planner = out["properties"]["planners"]["items"]["anyOf"][1]
        planner["allOf"] = planner_options_schema()["allOf"]
        return out
    raise ValueError(f"unknown format {name!r} (formats: {', '.join(FORMATS)})")


def _default_text(k: Key) -> str:
    if k.required:
        return "required"
    if k.default_doc:
        return k.default_doc
    if k.default is None:
        return "absent"
    return json.dumps(k.default() if callable(k.default) else k.default)


def key_table(node: Node, prefix: str = "", variant: str = "") -> list[tuple[str, str, str]]:
    """``(key path, variant, default)`` for every key of a format, in definition order.

    ``variant`` says which kind of entry has the key (``circle/sphere``, ``box``,
    ``movingai``, ...; empty when every kind has it); the default is JSON (``0.5``,
    ``"first_solution"``), words, ``required`` or ``absent`` (optional, nothing by default).
    docs/scenario-format.md's key tables list the same rows (tests/test_formats.py)."""
    out: list[tuple[str, str, str]] = []
    if isinstance(node, Record):
        for name, k in node.keys.items():
            path = _join(prefix, name)
            out.append((path, variant, _default_text(k)))
            out += key_table(k.node, path, variant)
    elif isinstance(node, ListOf):
        out += key_table(node.item, prefix + "[]", variant)
    elif isinstance(node, Tagged):
        groups: dict[int, list[str]] = {}
        for word, rec in node.cases.items():
            groups.setdefault(id(rec), []).append(word)
        for words in groups.values():
            out += key_table(node.cases[words[0]], prefix, "/".join(words))
    elif isinstance(node, ByType):
        for n in (node.string, node.list, node.mapping):
            if n is not None:
                out += key_table(n, prefix, variant)
    elif isinstance(node, ByKey):
        for word, rec in node.cases:
            out += key_table(rec, prefix, word)
    return out


def schema_keys(node: Node, prefix: str = "") -> set[str]:
    """Every key path a format's definition accepts (``obstacles[].radius``, ``sensors.count``)."""
    out: set[str] = set()
    if isinstance(node, Record):
        for name, k in node.keys.items():
            path = _join(prefix, name)
            out.add(path)
            out |= schema_keys(k.node, path)
    elif isinstance(node, ListOf):
        out |= schema_keys(node.item, prefix + "[]")
    elif isinstance(node, Tagged):
        for rec in node.cases.values():
            out |= schema_keys(rec, prefix)
    elif isinstance(node, ByType):
        for n in (node.string, node.list, node.mapping):
            if n is not None:
                out |= schema_keys(n, prefix)
    elif isinstance(node, ByKey):
        for _, rec in node.cases:
            out |= schema_keys(rec, prefix)
    return out


def describe(node: Node) -> str:
    """A node's value in a few words, for the docs' key tables."""
    if isinstance(node, Number):
        bound = f" >= {node.minimum:g}" if node.minimum is not None else (
            f" > {node.above:g}" if node.above is not None else "")
        return f"number{bound}" + (f" ({node.unit})" if node.unit else "")
    if isinstance(node, Integer):
        if node.minimum is not None and node.maximum is not None:
            high = {2**63 - 1: "2^63 - 1", 10**12: "10^12"}.get(node.maximum, str(node.maximum))
            return f"integer in [{node.minimum}, {high}]"
        return "integer" + (f" >= {node.minimum}" if node.minimum is not None else "")
    if isinstance(node, Text):
        return "string" + (f", at most {node.max_length} characters" if node.max_length else "") + (
            ", one line" if node.one_line else "") + (", not blank" if node.nonempty else "") + (
            ", not empty" if node.min_length else "")
    if isinstance(node, Choice):
        return " \\| ".join(f"`{v}`" for v in node.values)
    if isinstance(node, Dim):
        return "`2` \\| `3`"
    if isinstance(node, Point):
        return f"{node.length} numbers" if node.length is not None else "dim numbers"
    if isinstance(node, Numbers):
        return "list of numbers"
    if isinstance(node, Bounds):
        return "dim `[min, max]` pairs"
    if isinstance(node, ListOf):
        size = f" of {node.min_items} to {node.max_items}" if node.max_items else (" (not empty)" if node.min_items else "")
        inner = describe(node.item)
        return f"list{size}" + ("" if inner in ("mapping", "list or mapping") else f" of {inner}")
    if isinstance(node, (Record, Tagged, ByKey, Mapping)):
        return "mapping"
    if isinstance(node, ByType):
        kinds = [k for k, n in (("string", node.string), ("list", node.list), ("mapping", node.mapping)) if n]
        return " or ".join(kinds)
    if isinstance(node, PlannerName):
        return "planner name"
    return type(node).__name__


def _rows(node: Node, prefix: str = "", variant: str = "") -> list[tuple[str, str, str, str]]:
    out = []
    if isinstance(node, Record):
        for name, k in node.keys.items():
            path = _join(prefix, name)
            words = describe(k.node)
            what = k.doc or k.node.doc
            out.append((path, variant, _default_text(k), f"{words}: {what}" if what else words))
            out += _rows(k.node, path, variant)
    elif isinstance(node, ListOf):
        out += _rows(node.item, prefix + "[]", variant)
    elif isinstance(node, Tagged):
        groups: dict[int, list[str]] = {}
        for word, rec in node.cases.items():
            groups.setdefault(id(rec), []).append(word)
        for words in groups.values():
            out += _rows(node.cases[words[0]], prefix, "/".join(words))
    elif isinstance(node, ByType):
        for n in (node.string, node.list, node.mapping):
            if n is not None:
                out += _rows(n, prefix, variant)
    elif isinstance(node, ByKey):
        for word, rec in node.cases:
            out += _rows(rec, prefix, word)
    return out


def markdown_table(name: str) -> str:
    """The key table of a format for docs/scenario-format.md: key, for (which kind of entry),
    default, value (``ptm-drake schema scenario|experiment --keys`` prints it)."""
    lines = ["| key | for | default | value |", "|---|---|---|---|"]
    for path, variant, default, what in _rows(FORMATS[name]):
        shown = default if not (default[:1] in '"0123456789' or default.startswith("-")) else f"`{default}`"
        lines.append(f"| `{path}` | {variant} | {shown} | {what} |")
    return "\n".join(lines)

