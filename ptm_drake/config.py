"""Frozen dataclass configs loaded from YAML, with errors that name the key.

In the style of the ``manipulation`` course library: a config is a tree of
frozen dataclasses with documented defaults; a YAML mapping overrides any
subset of its fields. Unknown keys, wrong types and values a dataclass's
``__post_init__`` rejects become one :class:`ConfigError` naming the file,
the dotted key and the reason.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

__all__ = ["ConfigError", "config_from_dict", "load_config", "config_to_dict"]

T = TypeVar("T")


class ConfigError(ValueError):
    def __init__(self, source: str, key: str, reason: str):
        self.source, self.key, self.reason = source, key, reason
        super().__init__(f"{source}: {key}: {reason}" if key else f"{source}: {reason}")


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
            raise ConfigError(source, key, f"expected a number, got {value!r}")
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, key, f"expected an integer, got {value!r}")
        return value
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, key, f"expected true or false, got {value!r}")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(source, key, f"expected a string, got {value!r}")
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
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(str(path), "", f"cannot read the file ({exc})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(str(path), "", f"not valid YAML ({exc})") from None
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
