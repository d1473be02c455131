"""What a result needs to describe itself: the options it ran with, package versions, host and date.

``ptm-drake plan --json`` (docs/scenario-format.md, "Plan result") and the
benchmark records of ``ptm-drake bench`` (docs/benchmarking.md) carry these,
so a result file says how it was made without the command line that made it.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import math
import platform
import socket
import sys
from datetime import datetime, timezone
from typing import Any

__all__ = ["package_versions", "options_dict", "json_ready", "provenance"]


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def package_versions() -> dict[str, str | None]:
    """Installed versions of ptm-drake, numpy, drake and ompl (None when not installed).

    The benchmark records' ``versions`` (every key always present)."""
    return {key: _version(dist) for key, dist in (("ptm_drake", "ptm-drake"), ("numpy", "numpy"),
                                                  ("drake", "drake"), ("ompl", "ompl"))}


def json_ready(value):
    """Plain JSON values: numpy scalars and arrays converted, tuples as lists, non-finite floats as None."""
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if hasattr(value, "tolist") and hasattr(value, "dtype"):  # numpy arrays and scalars
        return json_ready(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def options_dict(options) -> dict[str, Any]:
    """Every field of an options dataclass (its defaults included), as JSON-ready values."""
    if dataclasses.is_dataclass(options):
        return {f.name: json_ready(getattr(options, f.name)) for f in dataclasses.fields(options)}
    return json_ready(dict(options or {}))


def provenance(*, ompl: bool = False) -> dict[str, Any]:
    """``versions`` (ptm_drake, numpy, python; drake when pydrake is imported in this process; ompl
    when ``ompl`` is true, i.e. an OMPL planner ran), ``host`` and ``date`` (UTC, ISO 8601, seconds)."""
    versions: dict[str, str | None] = {"ptm_drake": _version("ptm-drake"), "numpy": _version("numpy"),
                                       "python": platform.python_version()}
    if "pydrake" in sys.modules:
        versions["drake"] = _version("drake")
    if ompl:
        versions["ompl"] = _version("ompl")
    return {"versions": versions, "host": socket.gethostname(),
            "date": datetime.now(timezone.utc).isoformat(timespec="seconds")}
