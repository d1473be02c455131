"""Frozen dataclass configs loaded from YAML, with errors that name the key.

In the style of the ``manipulation`` course library: a config is a tree of
frozen dataclasses with documented defaults; a YAML mapping overrides any
subset of its fields. Unknown keys, wrong types and values a dataclass's
``__post_init__`` rejects become one :class:`ConfigError` naming the file,
the dotted key and the reason.
"""

from __future__ import annotations

import dataclasses
import reprlib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

__all__ = ["ConfigError", "config_from_dict", "load_config", "config_to_dict", "short", "parse_yaml",
           "read_yaml_file", "MAX_YAML_BYTES", "MAX_YAML_DEPTH", "MAX_EXCERPT"]

T = TypeVar("T")

MAX_YAML_BYTES = 16 * 1024 * 1024
"""Largest YAML file (bytes) a config or scenario may be: a bigger one is refused unread."""
MAX_YAML_DEPTH = 32
"""Deepest nesting of mappings and lists a YAML config or scenario may have."""
MAX_EXCERPT = 60
"""Longest excerpt (characters) of an offending value that an error message quotes."""


class ConfigError(ValueError):
    def __init__(self, source: str, key: str, reason: str):
        self.source, self.key, self.reason = source, key, reason
        super().__init__(f"{source}: {key}: {reason}" if key else f"{source}: {reason}")


_REPR = reprlib.Repr()
_REPR.maxlevel = 3
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = _REPR.maxfrozenset = _REPR.maxdeque = 6
_REPR.maxstring = _REPR.maxlong = _REPR.maxother = MAX_EXCERPT


def short(value: Any, limit: int = MAX_EXCERPT) -> str:
    """``repr(value)`` cut to at most ``limit`` characters, with bounded work.

    Nested lists and mappings are elided past three levels and six items
    (``reprlib``), so a YAML alias bomb (a few lines that expand to billions
    of items) costs microseconds here instead of hanging the error message.
    """
    try:
        text = _REPR.repr(value)
    except Exception:  # noqa: BLE001 - a value whose repr fails: name its type
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _check_depth(node, source: str, error: type[ConfigError], max_depth: int) -> None:
    """Refuse a composed YAML graph whose mappings and lists nest deeper than ``max_depth``.

    Aliases share nodes, so each node is measured once (an alias bomb costs its
    size in the file, not its expanded size); a node that contains itself is
    refused too.
    """
    heights: dict[int, int] = {}
    on_path: set[int] = set()

    def height(n, level: int) -> int:
        if not isinstance(n, yaml.CollectionNode):
            return 0
        if level > max_depth:
            raise error(source, "", f"the YAML is nested deeper than {max_depth} levels")
        key = id(n)
        if key in heights:
            if level + heights[key] - 1 > max_depth:
                raise error(source, "", f"the YAML is nested deeper than {max_depth} levels")
            return heights[key]
        if key in on_path:
            raise error(source, "", "the YAML contains itself (a recursive alias)")
        on_path.add(key)
        children = n.value if isinstance(n, yaml.SequenceNode) else [c for pair in n.value for c in pair]
        h = 1 + max((height(c, level + 1) for c in children), default=0)
        on_path.discard(key)
        heights[key] = h
        return h

    height(node, 1)


_LOADER = getattr(yaml, "CSafeLoader", None) if getattr(yaml, "__with_libyaml__", False) else None
_LOADER = _LOADER or yaml.SafeLoader
"""libyaml's safe loader when PyYAML has it: ~20x faster than the pure-Python one (a 1 MB
scenario parses in ~1 s instead of ~15 s) and it refuses nesting past 1000 levels itself.
Both refuse characters YAML does not allow and build the same trees."""


def parse_yaml(text: str, source: str, *, error: type[ConfigError] = ConfigError,
               max_bytes: int = MAX_YAML_BYTES, max_depth: int = MAX_YAML_DEPTH) -> Any:
    """``yaml.safe_load(text)``, refusing with one-line ``error(source, key, reason)``: text longer
    than ``max_bytes``, invalid YAML (key ``line L, column C``), nesting deeper than ``max_depth``
    (checked on the composed graph, before any Python object is built) and recursive aliases."""
    if len(text) > max_bytes:
        raise error(source, "", f"the YAML is {len(text)} characters, more than the {max_bytes} allowed")
    loader = None
    try:
        loader = _LOADER(text)
        node = loader.get_single_node()
        if node is None:
            return None
        _check_depth(node, source, error, max_depth)
        return loader.construct_document(node)
    except ConfigError:
        raise
    except RecursionError:
        raise error(source, "", f"the YAML is nested deeper than {max_depth} levels") from None
    except Exception as exc:  # noqa: BLE001 - PyYAML's constructors also raise ValueError, KeyError, ...
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or (str(exc).splitlines() or [type(exc).__name__])[0]
        if "maximum nesting depth" in problem:  # libyaml's own limit (1000 levels)
            raise error(source, where, f"the YAML is nested deeper than {max_depth} levels") from None
        raise error(source, where, f"not valid YAML ({problem[:200]})") from None
    finally:
        if loader is not None:
            loader.dispose()


def read_yaml_file(path: str | Path, source: str | None = None, *, error: type[ConfigError] = ConfigError,
                   max_bytes: int = MAX_YAML_BYTES, max_depth: int = MAX_YAML_DEPTH) -> Any:
    """:func:`parse_yaml` of a file, refused unread when larger than ``max_bytes``;
    unreadable files and non-UTF-8 text are one-line ``error`` too."""
    path = Path(path)
    source = str(path) if source is None else source
    try:
        size = path.stat().st_size
        if path.is_dir():
            raise error(source, "", "is a directory, not a YAML file")
        if size > max_bytes:
            raise error(source, "", f"the file is {size} bytes, more than the {max_bytes} a YAML file may have")
        with open(path, "rb") as f:
            raw = f.read(max_bytes + 1)
        text = raw.decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise error(source, "", f"cannot read the file ({short(reason, 200)})") from None
    return parse_yaml(text, source, error=error, max_bytes=max_bytes, max_depth=max_depth)


def _coerce(value: Any, kind: Any, source: str, key: str) -> Any:
    origin = typing.get_origin(kind)
    if dataclasses.is_dataclass(kind):
        if not isinstance(value, dict):
            raise ConfigError(source, key, f"expected a mapping for {kind.__name__}, got {type(value).__name__}")
        return config_from_dict(kind, value, source=source, prefix=key)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(kind)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, source, key)
            except ConfigError as exc:
                errors.append(exc.reason)
        raise ConfigError(source, key, "; ".join(errors) or "no matching type")
    if origin is tuple:
        args = typing.get_args(kind)
        if isinstance(value, dict) and len(args) == 2 and args[1] is Ellipsis:
            value = [list(item) for item in value.items()]  # a mapping for (name, value) pairs
        if not isinstance(value, (list, tuple)):
            raise ConfigError(source, key, f"expected a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], source, f"{key}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(source, key, f"expected {len(args)} values, got {len(value)}")
        return tuple(_coerce(v, a, source, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if kind is typing.Any or kind is object:
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(source, key, f"expected a number, got {short(value)}")
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, key, f"expected an integer, got {short(value)}")
        return value
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, key, f"expected true or false, got {short(value)}")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(source, key, f"expected a string, got {short(value)}")
        return value
    return value


def config_from_dict(cls: type[T], data: dict, *, source: str = "<dict>", prefix: str = "") -> T:
    """``cls`` with the fields in ``data`` overridden (recursively for nested configs)."""
    if not isinstance(data, dict):
        raise ConfigError(source, prefix, f"expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    values = {}
    for name, raw in data.items():
        key = f"{prefix}.{name}" if prefix else str(name)
        if name not in fields:
            raise ConfigError(source, key, f"unknown key (known: {', '.join(fields)})")
        values[name] = _coerce(raw, hints[name], source, key)
    try:
        return cls(**values)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(source, prefix or cls.__name__, str(exc)) from None


def load_config(cls: type[T], path: str | Path) -> T:
    """``cls`` overridden by the YAML mapping in ``path`` (an empty file gives the defaults)."""
    path = Path(path)
    data = read_yaml_file(path, str(path))
    return config_from_dict(cls, data or {}, source=str(path))


def config_to_dict(config) -> dict:
    """Plain dict (lists for tuples) of a config, for writing it back as YAML."""
    def plain(v):
        if dataclasses.is_dataclass(v):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        return v
    return plain(config)
