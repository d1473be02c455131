"""Map import: MovingAI grid maps and their ``.scen`` files, ROS map_server maps.

Every loader returns a :class:`GridMap` (an int8 UNKNOWN/FREE/OCCUPIED array
indexed ``[x, y]`` and its :class:`~ptm_drake.sensors.OccupancyGrid`
geometry); :func:`map_problem` turns one into a :class:`Problem` on the exact
distance field of :mod:`ptm_drake.occupancy`. Every problem with a file
raises :class:`MapError` whose message is ``"SOURCE: KEY: REASON"``, the key
being a line (``line 7``), a YAML key (``resolution``) or a part of an image
(``header``, ``pixels``).

Coordinates (see docs/benchmarking.md, "Map import"):

* MovingAI: unit cells, lower corner (0, 0). The character at row y,
  column x (row 0 = the first map line, column 0 = its first character) is
  the cell [x, x + 1] x [y, y + 1]. MovingAI's y axis is kept, so y grows
  down the file: a plot with y up shows the map flipped vertically. A
  ``.scen`` cell (x, y) becomes the point (x + 0.5, y + 0.5).
* ROS: ``origin`` is the lower-left corner of the lower-left pixel and y
  grows up, so image row 0 (the top) is the occupancy array's last y index.

The ROS reader follows map_server's trinary rule. Colour pixels are the
mean of their colour channels, as map_server computes them (not a weighted
luminance); a fully transparent pixel (alpha 0) is UNKNOWN. ``mode: scale``
is read with the trinary thresholds (cells between them are UNKNOWN, not
scaled costs); ``mode: raw`` is refused. PGM (P2 and P5, 8 and 16 bit) is
read here in numpy; every other image format (PNG, BMP, ...) goes through
Pillow.
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ptm_drake.config import ConfigError, parse_yaml, short
from ptm_drake.occupancy import MAP_CHECKERS, cell_obstacle_set, make_grid_problem
from ptm_drake.problem import Problem
from ptm_drake.sensors import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from ptm_drake.space import ObstacleMotionValidator, ObstacleValidityChecker, RealVectorSpace

__all__ = [
    "MapError",
    "GridMap",
    "MovingAIQuery",
    "load_movingai_map",
    "load_movingai_scen",
    "load_ros_map",
    "map_problem",
    "query_problem",
    "MAP_CHECKERS",
    "MAX_PIXELS",
    "MAX_YAML_BYTES",
]

MAX_PIXELS = 50_000_000
"""Largest map accepted, in cells (image pixels or MovingAI characters)."""
MAX_YAML_BYTES = 1 << 20
"""Largest ROS map YAML file accepted."""
_MAX_MAP_BYTES = 3 * MAX_PIXELS + (1 << 16)  # W + 2 bytes a row (CR LF) is at most 3 W
_MAX_SCEN_BYTES = 1 << 28
_PGM_HEADER_BYTES = 1 << 16

_PASSABLE = ".GS"
_BLOCKED = "@OTW"
_ROS_REQUIRED = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
_ROS_KEYS = _ROS_REQUIRED + ("mode",)
_SCEN_FIELDS = ("bucket", "map", "width", "height", "start x", "start y", "goal x", "goal y", "optimal length")


class MapError(ConfigError):
    """A map file is malformed; the message says file, key (or line) and reason."""


@dataclass(frozen=True, eq=False)
class GridMap:
    """An occupancy map: int8 UNKNOWN/FREE/OCCUPIED indexed ``[x, y]`` and its geometry.

    ``grid.free`` is ``occupancy == FREE``; cell ``[i, j]`` spans
    ``grid.lower + (i, j) * resolution`` to ``grid.lower + (i + 1, j + 1) * resolution``.
    Both arrays are read-only.
    """

    name: str
    source: str
    occupancy: np.ndarray
    grid: OccupancyGrid

    @property
    def lower(self) -> np.ndarray:
        return np.asarray(self.grid.lower, dtype=float)

    @property
    def upper(self) -> np.ndarray:
        """The far corner of the grid box."""
        return self.lower + self.grid.resolution * np.asarray(self.grid.shape, dtype=float)


@dataclass(frozen=True)
class MovingAIQuery:
    """One ``.scen`` line; start and goal are cell centres in map coordinates."""

    bucket: int
    map_name: str
    width: int
    height: int
    start: tuple[float, float]
    goal: tuple[float, float]
    optimal_length: float


def _grid_map(name: str, source: str, occupancy: np.ndarray, lower, resolution: float) -> GridMap:
    occ = np.ascontiguousarray(occupancy, dtype=np.int8)
    free = occ == FREE
    occ.setflags(write=False)
    free.setflags(write=False)
    grid = OccupancyGrid(np.asarray(lower, dtype=float), float(resolution), tuple(int(n) for n in occ.shape), free)
    return GridMap(name, source, occ, grid)


def _file_size(path: Path, source: str, key: str = "file") -> int:
    try:
        if path.is_dir():
            raise MapError(source, key, "is a directory, not a file")
        return path.stat().st_size
    except FileNotFoundError:
        raise MapError(source, key, "no such file") from None
    except OSError as exc:
        raise MapError(source, key, f"cannot read: {exc.strerror or exc}") from None


def _read_text_lines(path, limit: int) -> tuple[str, list[str]]:
    """(source, lines) of a UTF-8 text file of at most ``limit`` bytes; line endings removed."""
    source = str(path)
    p = Path(path)
    size = _file_size(p, source)
    if size > limit:
        raise MapError(source, "file", f"{size} bytes, more than the {limit} this reader accepts")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise MapError(source, "file", f"cannot read: {exc.strerror or exc}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise MapError(source, f"line {line}", "not valid UTF-8 text") from None
    text = text.removeprefix("\ufeff")
    lines = [line.removesuffix("\r") for line in text.split("\n")]
    if lines and lines[-1] == "":
        lines.pop()
    return source, lines


# -- MovingAI ----------------------------------------------------------------

def _terrain_table() -> np.ndarray:
    table = np.full(256, -2, dtype=np.int8)
    for c in _PASSABLE:
        table[ord(c)] = FREE
    for c in _BLOCKED:
        table[ord(c)] = OCCUPIED
    return table


_TERRAIN = _terrain_table()


def _header_size(source: str, lines: list[str], index: int, seen: dict[str, int]) -> None:
    number = index + 1
    if index >= len(lines):
        raise MapError(source, f"line {number}", "the file ends inside the header (expected 'height H' and 'width W')")
    words = lines[index].split()
    if len(words) != 2 or words[0] not in ("height", "width") or words[0] in seen:
        wanted = " or ".join(f"'{k} N'" for k in ("height", "width") if k not in seen)
        raise MapError(source, f"line {number}", f"expected {wanted}, got {lines[index]!r}")
    try:
        value = int(words[1])
    except ValueError:
        value = 0
    if value <= 0:
        raise MapError(source, f"line {number}", f"{words[0]} must be a positive integer, got {words[1]!r}")
    seen[words[0]] = value


def load_movingai_map(path) -> GridMap:
    """A MovingAI ``.map`` file (``type octile``): unit cells, ``.GS`` passable, ``@OTW`` blocked.

    The character at row y, column x is the cell [x, x + 1] x [y, y + 1]
    (y grows down the file); the map has no UNKNOWN cells.
    """
    source, lines = _read_text_lines(path, _MAX_MAP_BYTES)
    if not any(line.strip() for line in lines):
        raise MapError(source, "line 1", "empty file (expected the header 'type octile')")
    if lines[0].split() != ["type", "octile"]:
        raise MapError(source, "line 1", f"expected 'type octile', got {lines[0]!r}")
    seen: dict[str, int] = {}
    _header_size(source, lines, 1, seen)
    _header_size(source, lines, 2, seen)
    height, width = seen["height"], seen["width"]
    if height * width > MAX_PIXELS:
        raise MapError(source, "line 2", f"a {width} x {height} map has {width * height} cells, "
                                         f"more than the {MAX_PIXELS} this reader accepts")
    if len(lines) < 4 or lines[3].strip() != "map":
        got = repr(lines[3]) if len(lines) >= 4 else "the end of the file"
        raise MapError(source, "line 4", f"expected 'map', got {got}")
    rows = lines[4:4 + height]
    for y, row in enumerate(rows):
        if len(row) != width:
            raise MapError(source, f"line {y + 5}", f"map row {y} has {len(row)} characters, expected width {width}")
    if len(rows) < height:
        raise MapError(source, f"line {len(lines) + 1}",
                       f"the file ends after {len(rows)} map rows, expected height {height}")
    for k, extra in enumerate(lines[4 + height:]):
        if extra.strip():
            raise MapError(source, f"line {4 + height + k + 1}", f"unexpected text after the {height} map rows")
    text = "".join(rows)
    try:
        codes = np.frombuffer(text.encode("ascii"), dtype=np.uint8)
        bad = None
    except UnicodeEncodeError as exc:
        codes, bad = None, exc.start
    if codes is not None:
        terrain = _TERRAIN[codes]
        wrong = np.flatnonzero(terrain < -1)
        bad = int(wrong[0]) if wrong.size else None
    if bad is not None:
        y, x = divmod(bad, width)
        raise MapError(source, f"line {y + 5}",
                       f"column {x + 1} (x = {x}): {text[bad]!r} is not a map character "
                       f"(passable: {' '.join(_PASSABLE)}; blocked: {' '.join(_BLOCKED)})")
    occupancy = terrain.reshape(height, width).T
    return _grid_map(Path(path).stem, source, occupancy, (0.0, 0.0), 1.0)


def _scen_int(source: str, number: int, field: str, text: str, low: int, high: int | None = None) -> int:
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or value < low or (high is not None and value >= high):
        span = f"an integer >= {low}" if high is None else f"an integer in [{low}, {high})"
        raise MapError(source, f"line {number}", f"{field}: expected {span}, got {text!r}")
    return value


def load_movingai_scen(path) -> list[MovingAIQuery]:
    """The queries of a MovingAI ``.scen`` file (``version 1``), in file order.

    A line is bucket, map file, map width, map height, start x, start y,
    goal x, goal y, optimal length, tab-separated (whitespace-separated when
    the line has no tab). Start and goal cells become their centres.
    """
    source, lines = _read_text_lines(path, _MAX_SCEN_BYTES)
    if not lines or lines[0].split() not in (["version", "1"], ["version", "1.0"]):
        got = repr(lines[0]) if lines else "an empty file"
        raise MapError(source, "line 1", f"expected 'version 1', got {got}")
    queries = []
    for number, line in enumerate(lines[1:], start=2):
        text = line.strip()
        if not text:
            continue
        fields = [f.strip() for f in text.split("\t")] if "\t" in text else text.split()
        if len(fields) != len(_SCEN_FIELDS):
            raise MapError(source, f"line {number}", f"expected {len(_SCEN_FIELDS)} fields "
                                                     f"({', '.join(_SCEN_FIELDS)}), found {len(fields)}")
        bucket = _scen_int(source, number, "bucket", fields[0], 0)
        if not fields[1]:
            raise MapError(source, f"line {number}", "map: empty map file name")
        width = _scen_int(source, number, "width", fields[2], 1)
        height = _scen_int(source, number, "height", fields[3], 1)
        cells = [_scen_int(source, number, name, value, 0, size)
                 for name, value, size in zip(_SCEN_FIELDS[4:8], fields[4:8], (width, height) * 2)]
        try:
            optimal = float(fields[8])
        except ValueError:
            optimal = math.nan
        if not (math.isfinite(optimal) and optimal >= 0):
            raise MapError(source, f"line {number}", f"optimal length: expected a number >= 0, got {fields[8]!r}")
        queries.append(MovingAIQuery(bucket, fields[1], width, height, (cells[0] + 0.5, cells[1] + 0.5),
                                     (cells[2] + 0.5, cells[3] + 0.5), optimal))
    return queries


# -- ROS map_server ----------------------------------------------------------

def _check_pixels(source: str, width: int, height: int) -> None:
    if width <= 0 or height <= 0:
        raise MapError(source, "header", f"image size must be positive, got {width} x {height}")
    if width * height > MAX_PIXELS:
        raise MapError(source, "header", f"a {width} x {height} image has {width * height} pixels, "
                                         f"more than the {MAX_PIXELS} this reader accepts")


_PGM_TOKEN = re.compile(rb"(?:\s|#[^\n\r]*)*(\d+)")


def _read_pgm(path: Path, source: str) -> tuple[np.ndarray, int]:
    """(values (rows, columns), maxval) of a binary (P5) or ASCII (P2) PGM image."""
    size = _file_size(path, source)
    with path.open("rb") as f:
        head = f.read(_PGM_HEADER_BYTES)
        magic = head[:2]
        pos, numbers = 2, []
        for _ in range(3):
            m = _PGM_TOKEN.match(head, pos)
            if m is None or m.end() == len(head):
                raise MapError(source, "header", "truncated or malformed PGM header "
                                                 "(expected width, height and maxval)")
            numbers.append(int(m.group(1)))
            pos = m.end()
        width, height, maxval = numbers
        if not 0 < maxval < 65536:
            raise MapError(source, "header", f"maxval must be in [1, 65535], got {maxval}")
        _check_pixels(source, width, height)
        if not head[pos:pos + 1].isspace():
            raise MapError(source, "header", "expected whitespace after maxval")
        count = width * height
        if magic == b"P5":
            depth = 1 if maxval < 256 else 2
            f.seek(pos + 1)
            data = f.read(count * depth)
            if len(data) < count * depth:
                raise MapError(source, "pixels", f"truncated: {width} x {height} pixels need {count * depth} "
                                                 f"bytes, the file has {len(data)}")
            values = np.frombuffer(data, dtype=np.uint8 if depth == 1 else ">u2")
        else:
            if size > 24 * count + _PGM_HEADER_BYTES:
                raise MapError(source, "pixels", f"{size} bytes is too large for {count} ASCII pixels")
            f.seek(pos)
            body = re.sub(rb"#[^\n\r]*", b" ", f.read())
            tokens = body.split()
            if len(tokens) < count:
                raise MapError(source, "pixels", f"truncated: {width} x {height} pixels, found {len(tokens)} values")
            if not all(t.isdigit() for t in tokens[:count]):
                raise MapError(source, "pixels", "ASCII pixel values must be non-negative integers")
            values = np.array(tokens[:count]).astype(np.int64)
    if values.max(initial=0) > maxval:
        raise MapError(source, "pixels", f"a pixel value {int(values.max())} exceeds maxval {maxval}")
    return values.reshape(height, width), maxval


def _read_pillow(path: Path, source: str) -> tuple[np.ndarray, int]:
    """(values (rows, columns[, channels]), maxval) of an image Pillow reads."""
    try:
        from PIL import Image, UnidentifiedImageError
    except ImportError:  # pragma: no cover - Pillow comes with matplotlib
        raise MapError(source, "image", "reading this image format needs Pillow (pip install pillow)") from None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(path) as im:
                width, height = im.size
                _check_pixels(source, width, height)
                if im.mode in ("I;16", "I;16B", "I;16L", "I;16N", "I"):
                    values = np.asarray(im).astype(np.int64)
                    if values.min(initial=0) < 0 or values.max(initial=0) > 65535:
                        raise MapError(source, "pixels", f"{im.mode} image values outside [0, 65535]")
                    return values, 65535
                if im.mode == "F":
                    raise MapError(source, "pixels", "floating-point images are not supported")
                if im.mode == "1":
                    im = im.convert("L")
                elif im.mode in ("P", "PA"):
                    im = im.convert("RGBA")
                elif im.mode not in ("L", "LA", "RGB", "RGBA"):
                    im = im.convert("RGB")
                return np.asarray(im), 255
    except MapError:
        raise
    except Image.DecompressionBombError as exc:
        raise MapError(source, "header", f"image refused as too large: {exc}") from None
    except UnidentifiedImageError:
        raise MapError(source, "image", "not an image format Pillow can read") from None
    except (OSError, ValueError, SyntaxError) as exc:
        raise MapError(source, "pixels", f"cannot decode the image: {exc}") from None


def _read_image(path: Path, source: str) -> tuple[np.ndarray, int, np.ndarray]:
    """(shade (rows, columns) as float, maxval, transparent (rows, columns)) of a map image."""
    _file_size(path, source)
    with path.open("rb") as f:
        magic = f.read(2)
    values, maxval = _read_pgm(path, source) if magic in (b"P2", b"P5") else _read_pillow(path, source)
    transparent = np.zeros(values.shape[:2], dtype=bool)
    if values.ndim == 3:
        if values.shape[2] in (2, 4):
            transparent = values[..., -1] == 0
            values = values[..., :-1]
        shade = values.sum(axis=2, dtype=float) / values.shape[2]  # map_server's channel mean
    else:
        shade = values.astype(float)
    return shade, maxval, transparent


def _yaml_number(source: str, key: str, value) -> float:
    """A finite number; also a numeric string, as map_server's YAML reader takes
    ``5e-2`` (which YAML 1.1, and so PyYAML, reads as text)."""
    number = math.nan
    if isinstance(value, str):
        try:
            number = float(value.strip())
        except ValueError:
            pass
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        number = float(value)
    if not math.isfinite(number):
        raise MapError(source, key, f"expected a finite number, got {short(value)}")
    return number


def _ros_document(source: str, path: Path) -> dict:
    size = _file_size(path, source)
    if size > MAX_YAML_BYTES:
        raise MapError(source, "file", f"{size} bytes, more than the {MAX_YAML_BYTES} a map YAML may have")
    _, lines = _read_text_lines(path, MAX_YAML_BYTES)
    try:
        doc = parse_yaml("\n".join(lines), source, error=MapError, max_bytes=MAX_YAML_BYTES)
    except MapError as exc:
        if exc.reason.startswith("not valid YAML ("):  # this module's wording: "line L", "invalid YAML: ..."
            line = exc.key.split(",")[0]
            raise MapError(source, line, f"invalid YAML: {exc.reason[len('not valid YAML ('):-1]}") from None
        raise
    if not isinstance(doc, dict):
        raise MapError(source, "", f"expected a mapping with the keys {', '.join(_ROS_REQUIRED)}")
    for key in doc:
        if key not in _ROS_KEYS:
            raise MapError(source, str(key), f"unknown key (known: {', '.join(_ROS_KEYS)})")
    for key in _ROS_REQUIRED:
        if key not in doc:
            raise MapError(source, key, "missing required key")
    return doc


def load_ros_map(yaml_path) -> GridMap:
    """A ROS map_server map: its YAML file and the image it names.

    The image's bottom row is y index 0 and ``origin`` (x, y) is its
    lower-left corner, so cell ``[i, j]`` spans origin + (i, j) * resolution
    to origin + (i + 1, j + 1) * resolution. A pixel of shade v (in [0, 1])
    has occupancy p = 1 - v (``negate: 0``) or v (``negate: 1``): OCCUPIED if
    p > occupied_thresh, FREE if p < free_thresh, else UNKNOWN.
    """
    source = str(yaml_path)
    path = Path(yaml_path)
    doc = _ros_document(source, path)
    image = doc["image"]
    if not isinstance(image, str) or not image.strip():
        raise MapError(source, "image", f"expected an image file name, got {short(image)}")
    resolution = _yaml_number(source, "resolution", doc["resolution"])
    if not resolution > 0:
        raise MapError(source, "resolution", f"must be > 0 (metres per pixel), got {short(doc['resolution'])}")
    origin = doc["origin"]
    if not isinstance(origin, list) or len(origin) != 3:
        raise MapError(source, "origin", f"expected [x, y, yaw], got {short(origin)}")
    ox, oy, yaw = (_yaml_number(source, "origin", v) for v in origin)
    if abs(yaw) > 1e-12:
        raise MapError(source, "origin", f"yaw is {yaw}: rotated maps are not supported (yaw must be 0)")
    negate = doc["negate"]
    if isinstance(negate, bool):
        negate = int(negate)
    if negate not in (0, 1) or isinstance(negate, float):
        raise MapError(source, "negate", f"expected 0 or 1, got {short(doc['negate'])}")
    occupied = _yaml_number(source, "occupied_thresh", doc["occupied_thresh"])
    free = _yaml_number(source, "free_thresh", doc["free_thresh"])
    if not 0 <= occupied <= 1:
        raise MapError(source, "occupied_thresh", f"must be in [0, 1], got {occupied}")
    if not 0 <= free < occupied:
        raise MapError(source, "free_thresh", f"must be in [0, occupied_thresh = {occupied}), got {free}")
    mode = doc.get("mode", "trinary")
    if mode == "raw":
        raise MapError(source, "mode", "raw mode is not supported (use trinary or scale)")
    if mode not in ("trinary", "scale"):
        raise MapError(source, "mode", f"expected trinary, scale or raw, got {short(mode)}")
    image_path = Path(image) if Path(image).is_absolute() else path.parent / image
    if not image_path.is_file():
        raise MapError(source, "image", f"image file {str(image_path)!r} not found")
    shade, maxval, transparent = _read_image(image_path, str(image_path))
    p = (shade if negate else maxval - shade) / maxval  # map_server: (255 - v) / 255.0
    tri = np.full(p.shape, UNKNOWN, dtype=np.int8)
    tri[p > occupied] = OCCUPIED
    tri[p < free] = FREE
    tri[transparent] = UNKNOWN
    return _grid_map(path.stem, source, np.flipud(tri).T, (ox, oy), resolution)


# -- problems ----------------------------------------------------------------

def _fmt(point) -> str:
    return "(" + ", ".join(f"{float(v):g}" for v in point) + ")"


def _point(source: str, key: str, value) -> np.ndarray:
    try:
        p = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        p = np.zeros(0)
    if p.shape != (2,) or not np.isfinite(p).all():
        raise MapError(source, key, f"expected two finite numbers [x, y], got {short(value)}")
    return p


def _why_invalid(grid_map: GridMap, p: np.ndarray, distance: float, safe_distance: float,
                 unknown_is_occupied: bool) -> str | None:
    lower, upper = grid_map.lower, grid_map.upper
    if np.any(p < lower) or np.any(p > upper):
        return (f"{_fmt(p)} lies outside the map [{lower[0]:g}, {upper[0]:g}] x [{lower[1]:g}, {upper[1]:g}]")
    if distance > safe_distance:
        return None
    h = grid_map.grid.resolution
    rel = (p - lower) / h
    on_edge = bool(np.any(np.abs(rel - np.rint(rel)) <= 1e-9))
    cell = tuple(int(i) for i in np.minimum(np.floor(rel).astype(int), np.asarray(grid_map.grid.shape) - 1))
    state = int(grid_map.occupancy[cell])
    if distance <= 0 and not on_edge:
        what = "an unknown cell (unknown_is_occupied)" if state == UNKNOWN else "a blocked cell"
        return f"{_fmt(p)} lies in {what} {cell}"
    if distance <= 0:
        return f"{_fmt(p)} lies on the boundary of a blocked cell"
    return f"{_fmt(p)} is within safe_distance {safe_distance:g} of a blocked cell (distance {distance:.6g})"


def map_problem(grid_map: GridMap, *, start, goal, safe_distance: float = 0.0, goal_tolerance: float = 0.5,
                name: str | None = None, unknown_is_occupied: bool = True, checker: str = "boxes") -> Problem:
    """A point-robot :class:`Problem` on the map.

    A state is valid iff it lies in the grid box and its distance to the
    blocked cells (OCCUPIED, and UNKNOWN unless ``unknown_is_occupied`` is
    False) exceeds ``safe_distance``; with 0 a point on a blocked cell's
    boundary is invalid. Start and goal are checked here: MapError naming
    ``start``/``goal`` when one is outside the map or invalid.

    ``checker`` (:data:`MAP_CHECKERS`) picks how that rule is answered; both are exact, so
    they give the same verdicts up to rounding. ``"boxes"`` (default) is
    :func:`ptm_drake.occupancy.cell_obstacle_set`: the planners' compiled loops run on it
    (on random-32-32-20 it answers a point in about 1 us, the field in tens). ``"field"`` is
    :func:`ptm_drake.occupancy.make_grid_problem` (its ``obstacle_clearances`` treat the
    whole region as one obstacle, where the boxes give one column per box).
    """
    source = grid_map.source
    start_p = _point(source, "start", start)
    goal_p = _point(source, "goal", goal)
    safe = float(safe_distance)
    if not (safe >= 0 and math.isfinite(safe)):
        raise MapError(source, "safe_distance", f"must be a finite number >= 0, got {safe_distance!r}")
    if checker not in MAP_CHECKERS:
        raise MapError(source, "checker", f"must be one of {', '.join(MAP_CHECKERS)}, got {short(checker)}")
    if checker == "boxes":
        return _boxes_problem(grid_map, start_p, goal_p, safe, goal_tolerance, name, unknown_is_occupied)
    h = grid_map.grid.resolution
    cap = None if safe < 16 * h else 2 * safe + 2 * h
    try:
        problem = make_grid_problem(grid_map.occupancy, grid_map.grid, start=start_p, goal=goal_p, inflation=safe,
                                    goal_tolerance=goal_tolerance, unknown_is_occupied=unknown_is_occupied,
                                    name=grid_map.name if name is None else name, max_distance=cap)
    except ValueError as exc:
        raise MapError(source, "safe_distance", str(exc)) from None
    field = problem.validity.field
    _check_ends(grid_map, start_p, goal_p, field.distance(np.stack([start_p, goal_p]), cap=safe + h), safe,
                unknown_is_occupied)
    return problem


def _check_ends(grid_map: GridMap, start: np.ndarray, goal: np.ndarray, distances, safe: float,
                unknown_is_occupied: bool) -> None:
    for key, p, d in (("start", start, distances[0]), ("goal", goal, distances[1])):
        reason = _why_invalid(grid_map, p, float(d), safe, unknown_is_occupied)
        if reason is not None:
            raise MapError(grid_map.source, key, reason)


def _boxes_problem(grid_map: GridMap, start: np.ndarray, goal: np.ndarray, safe: float, goal_tolerance,
                   name: str | None, unknown_is_occupied: bool) -> Problem:
    obstacles = cell_obstacle_set(grid_map.occupancy, grid_map.grid, inflation=safe,
                                  unknown_is_occupied=unknown_is_occupied)
    space = RealVectorSpace(grid_map.lower, grid_map.upper)
    ends = np.stack([start, goal])
    _check_ends(grid_map, start, goal, obstacles.clearance(ends) + safe, safe, unknown_is_occupied)
    try:
        return Problem(space, ObstacleValidityChecker(space, obstacles), ObstacleMotionValidator(space, obstacles),
                       start, goal, goal_tolerance, name=grid_map.name if name is None else name)
    except ValueError as exc:
        raise MapError(grid_map.source, "goal_tolerance", str(exc)) from None


def query_problem(grid_map: GridMap, query: MovingAIQuery, *, safe_distance: float = 0.0,
                  goal_tolerance: float = 0.5, name: str | None = None) -> Problem:
    """:func:`map_problem` for a ``.scen`` query, after checking it is for a map of this size."""
    shape = tuple(grid_map.grid.shape)
    if (query.width, query.height) != shape:
        raise MapError(grid_map.source, "query", f"the query is for a {query.width} x {query.height} map "
                                                 f"({query.map_name}), this map is {shape[0]} x {shape[1]}")
    return map_problem(grid_map, start=query.start, goal=query.goal, safe_distance=safe_distance,
                       goal_tolerance=goal_tolerance, name=name)
