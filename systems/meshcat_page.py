"""Saved Meshcat recordings as self-contained HTML pages, and a headless-Chromium check that a page draws.

* :func:`save_recording_page` writes ``meshcat.StaticHtml()`` atomically and
  refuses pages over a byte budget (drake#23206: recordings can grow large).
* :func:`recorded_frame_count`, :func:`estimate_page_bytes` and
  :func:`publish_period_for_budget` size a recording before it is made.
  Measured on drake 1.51.1 (ddr_arm robot, 0 to 20 moving obstacles,
  publish periods 1/30 and 1/64 s, 5 and 30 s): a page is the empty viewer
  (:data:`EMPTY_PAGE_BYTES`, three.js and all) plus about 2 kB per
  primitive shape plus :data:`BYTES_PER_POSE` bytes for every recorded frame
  of every *moving* SceneGraph frame. ``MeshcatVisualizer`` records each
  frame that carries geometry of its role, except the world frame, at every
  publish: the robot is 11 frames; obstacles registered on the world body
  cost nothing per frame, but obstacles on welded links (as in
  ``urdf/scene_paper2d.urdf``, 13 links) are recorded like moving ones.
  E.g. robot + 20 moving obstacles: 113 kB/s at 1/30 s, 251 kB/s at 1/64 s,
  so 30 s is 5.7 MB or 9.8 MB.
* :func:`draw_run` adds what the scene graph does not show: the goal, the
  sensors' coverage discs and every accepted plan, each shown from the time it
  was made (bright while it is followed, thin and grey afterwards) when the
  page is a recording.
* :func:`find_chromium`, :func:`screenshot_page`,
  :func:`drawn_fraction` and :func:`colour_fraction` render a saved page in
  headless Chromium (SwiftShader WebGL) and measure what it drew. Chromium
  must already be on PATH: nothing here installs it.
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import signal
import subprocess
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from pydrake.geometry import Cylinder, Meshcat, Rgba, Role, SceneGraph, Sphere
from pydrake.math import RigidTransform

__all__ = [
    "BYTES_PER_POSE",
    "DEFAULT_MAX_BYTES",
    "EMPTY_PAGE_BYTES",
    "CHROMIUM_NAMES",
    "CHROMIUM_MISSING",
    "save_recording_page",
    "draw_run",
    "PLAN_RGBA",
    "PREDICTED_RGBA",
    "OLD_PLAN_RGBA",
    "GOAL_RGBA",
    "SENSOR_RGBA",
    "external_references",
    "recorded_frame_count",
    "estimate_page_bytes",
    "publish_period_for_budget",
    "find_chromium",
    "screenshot_page",
    "load_rgb",
    "drawn_fraction",
    "colour_fraction",
]

_log = logging.getLogger(__name__)

DEFAULT_MAX_BYTES = 25_000_000
"""Default page budget: browsers open pages of this size without trouble."""
EMPTY_PAGE_BYTES = 2_226_000
"""``Meshcat().StaticHtml()`` of an empty scene (drake 1.51.1: 2,225,834 bytes)."""
BYTES_PER_POSE = 127
"""Page bytes per recorded frame per moving SceneGraph frame (measured 122-127: base64 msgpack of
a position and a quaternion keyframe)."""
_BYTES_PER_SHAPE = 2_000
"""Page bytes per primitive shape (box, sphere, cylinder; measured about 1.9 kB). Meshes cost their file size."""
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


# --------------------------------------------------------------------------- pages


def save_recording_page(meshcat: Meshcat, path, *, max_bytes: int = DEFAULT_MAX_BYTES) -> int:
    """Write ``meshcat.StaticHtml()`` to ``path`` atomically and return its size in bytes.

    The page goes to a temporary file in the same directory, then
    ``os.replace`` moves it over ``path``, so readers never see half a page.
    A page larger than ``max_bytes`` raises ``ValueError`` (naming the path
    and the size) before anything is written: no file, no directory, and an
    older page at ``path`` stays as it was.
    """
    if not (isinstance(max_bytes, (int, np.integer)) and max_bytes > 0):
        raise ValueError(f"max_bytes must be a positive integer, got {max_bytes!r}")
    path = Path(path)
    data = meshcat.StaticHtml().encode("utf-8")
    if len(data) > max_bytes:
        raise ValueError(
            f"Meshcat page for {path} would be {len(data):,} bytes, over max_bytes={max_bytes:,}; "
            "record less (shorter run, longer publish_period, fewer moving frames: see publish_period_for_budget)"
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _log.info("saved the Meshcat page %s (%.1f MB)", path, len(data) / 1e6)
    return len(data)


PLAN_RGBA = (1.0, 0.55, 0.0, 1.0)
"""The plan being followed: orange."""
OLD_PLAN_RGBA = (0.45, 0.45, 0.45, 0.8)
"""Plans replaced by a replan: grey."""
PREDICTED_RGBA = (0.9, 0.1, 0.9, 1.0)
"""Predicted obstacle motion (while the plan made with it is followed): magenta."""
GOAL_RGBA = (0.1, 0.8, 0.2, 0.6)
SENSOR_RGBA = (0.2, 0.45, 1.0, 0.35)
"""Sensor coverage discs: translucent blue."""
_LINE_Z = 0.05  # lines a little above the floor, under the robot


def draw_run(meshcat: Meshcat, *, events, goal, goal_radius: float, sensors=None, animation=None,
             prefix: str = "/run") -> int:
    """Draw the goal, the sensors' coverage and every accepted plan; the number of plans drawn.

    ``events`` are the planner's :class:`~systems.irpa_planner.PlanEvent` records (those with
    a ``route``); ``sensors`` a :class:`~ptm_drake.sensors.SensorField` (its first two
    coordinates are x and y); ``animation``, a recording's ``MeshcatAnimation``: then each plan
    is visible from its time on, bright until the next plan replaces it, then grey. A plan made
    with the obstacle prediction also draws, while it is the current one, each tracked obstacle's
    predicted motion over the horizon as the planner saw it then (``PlanEvent.predicted_tracks``,
    magenta lines).
    """
    goal = np.asarray(goal, float)
    meshcat.SetObject(f"{prefix}/goal", Sphere(max(float(goal_radius), 0.1)), Rgba(*GOAL_RGBA))
    meshcat.SetTransform(f"{prefix}/goal", RigidTransform([float(goal[0]), float(goal[1]), _LINE_Z]))
    if sensors is not None:
        for k, (xy, r) in enumerate(zip(np.asarray(sensors.positions)[:, :2], np.asarray(sensors.radii))):
            path = f"{prefix}/sensors/{k}"
            meshcat.SetObject(path, Cylinder(max(float(r), 1e-3), 0.01), Rgba(*SENSOR_RGBA))
            meshcat.SetTransform(path, RigidTransform([float(xy[0]), float(xy[1]), 0.02]))
    plans = [e for e in events if len(e.route) >= 2]
    for k, event in enumerate(plans):
        xy = np.asarray(event.route, float)
        vertices = np.vstack([xy.T, np.full(len(xy), _LINE_Z)])
        meshcat.SetLine(f"{prefix}/plans/{k}/current", vertices, 4.0, Rgba(*PLAN_RGBA))
        meshcat.SetLine(f"{prefix}/plans/{k}/old", vertices, 1.5, Rgba(*OLD_PLAN_RGBA))
        parts = [("current", True), ("old", False)]
        for j, track in enumerate(getattr(event, "predicted_tracks", ())):
            pts = np.asarray(track, float)
            if len(pts) >= 2:
                meshcat.SetLine(f"{prefix}/plans/{k}/predicted/{j}",
                                np.vstack([pts.T, np.full(len(pts), _LINE_Z + 0.05)]), 3.0, Rgba(*PREDICTED_RGBA))
                parts.append((f"predicted/{j}", True))
        if animation is None:  # a live view after the run: the last plan bright, the others grey
            last = k == len(plans) - 1
            for part, current in parts:
                meshcat.SetProperty(f"{prefix}/plans/{k}/{part}", "visible", last == current)
            continue
        made = animation.frame(float(event.time))
        replaced = animation.frame(float(plans[k + 1].time)) if k + 1 < len(plans) else None
        for part, current in parts:
            shown = (made, replaced) if current else (replaced, None)
            path = f"{prefix}/plans/{k}/{part}"
            animation.SetProperty(0, path, "visible", False)
            if shown[0] is not None:
                animation.SetProperty(shown[0], path, "visible", True)
            if shown[1] is not None:
                animation.SetProperty(shown[1], path, "visible", False)
    return len(plans)


_EXTERNAL = re.compile(
    r"""<(?:script|link|img|iframe|source|audio|video)\b[^>]*?\b(?:src|href)\s*=\s*["']?((?:https?:)?//[^"'\s>]+)"""
    r"""|\bfetch\(\s*["'`]((?:https?:)?//[^"'`]+)"""
    r"""|\bimport\s*(?:\(\s*)?["']((?:https?:)?//[^"']+)""",
    re.IGNORECASE,
)


def external_references(html: str) -> list[str]:
    """URLs the page would load from the network when opened: ``src``/``href`` of script, link, img,
    iframe and media tags, ``fetch("http...")`` and ``import "http..."``.

    A ``StaticHtml()`` page inlines meshcat.js and replays its scene with
    ``fetch("data:...;base64,...")``, so this list is empty for it (URLs that
    only appear inside the script, e.g. WebXR profiles, are never fetched
    unless an XR session starts).
    """
    return [next(g for g in m.groups() if g) for m in _EXTERNAL.finditer(html)]


def recorded_frame_count(scene_graph: SceneGraph, *, role: Role = Role.kIllustration) -> int:
    """SceneGraph frames a ``MeshcatVisualizer`` of ``role`` records at each publish.

    Those are the frames (other than the world frame) with at least one
    geometry of that role: on a ``MultibodyPlant`` every body with a visual,
    welded ones included; geometry on the world body costs nothing per frame.
    Call it after the plant is finalized (and every geometry source registered).
    """
    inspector = scene_graph.model_inspector()
    world = inspector.world_frame_id()
    return sum(
        1
        for frame in inspector.GetAllFrameIds()
        if frame != world and inspector.NumGeometriesForFrameWithRole(frame, role) > 0
    )


def estimate_page_bytes(
    *, duration: float, publish_period: float, moving_frames: int, shapes: int = 0,
    base_bytes: int = EMPTY_PAGE_BYTES, bytes_per_pose: int = BYTES_PER_POSE,
) -> int:
    """Expected ``StaticHtml()`` size of a recording: ``base_bytes`` + about 2 kB per primitive shape +
    ``bytes_per_pose`` x ``moving_frames`` x (``duration / publish_period`` + 1).

    Within 2 % of the measured sizes for the ddr_arm robot with up to 20
    moving obstacles at publish periods 1/30 and 1/64 s, 5 and 30 s.
    """
    if not duration >= 0:
        raise ValueError(f"duration must be >= 0, got {duration}")
    if not publish_period > 0:
        raise ValueError(f"publish_period must be > 0, got {publish_period}")
    if moving_frames < 0 or shapes < 0:
        raise ValueError(f"moving_frames and shapes must be >= 0, got {moving_frames}, {shapes}")
    frames = int(np.floor(duration / publish_period + 1e-9)) + 1
    return int(base_bytes + _BYTES_PER_SHAPE * shapes + bytes_per_pose * moving_frames * frames)


def publish_period_for_budget(
    *, duration: float, moving_frames: int, max_bytes: int = DEFAULT_MAX_BYTES, shapes: int = 0,
    max_rate: float = 64.0, min_rate: float = 10.0, margin: float = 0.8,
    base_bytes: int = EMPTY_PAGE_BYTES, bytes_per_pose: int = BYTES_PER_POSE,
) -> float:
    """The shortest publish period 1/k (k a whole number of frames per second, k <= ``max_rate``) whose
    estimated page (:func:`estimate_page_bytes`) stays within ``margin`` x ``max_bytes``.

    ``ValueError`` if even ``min_rate`` frames per second would not fit: then
    record less (a shorter run, fewer moving frames) rather than a slide show.
    E.g. 30 s of the robot (11 frames) plus 20 moving obstacles fits 64 Hz in
    25 MB (about 10 MB); 30 s with 150 moving frames needs 1/29 s.
    """
    if not duration > 0:
        raise ValueError(f"duration must be > 0, got {duration}")
    if not 0 < min_rate <= max_rate:
        raise ValueError(f"need 0 < min_rate <= max_rate, got {min_rate}, {max_rate}")
    if not 0 < margin <= 1:
        raise ValueError(f"margin must be in (0, 1], got {margin}")
    budget = margin * max_bytes
    for rate in range(int(np.floor(max_rate)), 0, -1):
        if rate < min_rate:
            break
        size = estimate_page_bytes(duration=duration, publish_period=1.0 / rate, moving_frames=moving_frames,
                                   shapes=shapes, base_bytes=base_bytes, bytes_per_pose=bytes_per_pose)
        if size <= budget:
            return 1.0 / rate
    low = estimate_page_bytes(duration=duration, publish_period=1.0 / min_rate, moving_frames=moving_frames,
                              shapes=shapes, base_bytes=base_bytes, bytes_per_pose=bytes_per_pose)
    raise ValueError(
        f"{duration} s of {moving_frames} moving frames is about {low:,} bytes even at {min_rate} Hz, "
        f"over {margin} x max_bytes={max_bytes:,}; record a shorter run or fewer moving frames"
    )


# --------------------------------------------------------------------------- chromium


def find_chromium() -> str | None:
    """Path of the first of chromium, chromium-browser, google-chrome(-stable) on PATH, else None."""
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    return None


CHROMIUM_MISSING = ("no chromium on PATH (looked for " + ", ".join(CHROMIUM_NAMES) + "); install it with the "
                    "system's package manager, e.g. apt-get install chromium (.ci/run does when it runs as root)")
"""Why a screenshot cannot be taken here (the skip reason of the screenshot tests): this package
never installs Chromium itself."""


def _tail(text: str, lines: int = 15) -> str:
    return "\n".join((text or "").strip().splitlines()[-lines:])


def screenshot_page(
    html_path, png_path, *, size: tuple[int, int] = (800, 600), budget_ms: int = 8000, timeout_s: float = 90.0,
    chromium: str | None = None,
) -> Path:
    """Render ``html_path`` in headless Chromium (SwiftShader WebGL) and save a ``size`` PNG to ``png_path``.

    ``budget_ms`` is Chromium's virtual-time budget: how long the page runs
    (scripts, the scene replay) before the shot. ``RuntimeError`` with the
    tail of Chromium's stderr if it fails, writes no image, or times out
    (``timeout_s`` per run) twice. A Chromium that reported the image
    written but does not exit is stopped after ``EXIT_GRACE_S``.
    """
    html_path = Path(html_path).resolve()
    png_path = Path(png_path).resolve()
    if not html_path.is_file():
        raise ValueError(f"html_path {html_path} is not a file")
    width, height = (int(v) for v in size)
    if width <= 0 or height <= 0:
        raise ValueError(f"size must be two positive integers, got {size}")
    if not budget_ms > 0:
        raise ValueError(f"budget_ms must be > 0, got {budget_ms}")
    exe = chromium or find_chromium()
    if exe is None:
        raise RuntimeError(CHROMIUM_MISSING)
    png_path.parent.mkdir(parents=True, exist_ok=True)
    error = ""
    for _attempt in range(SCREENSHOT_ATTEMPTS):
        png_path.unlink(missing_ok=True)
        outcome, error = _run_chromium_screenshot(exe, html_path, png_path, width, height, budget_ms, timeout_s)
        if outcome == "written":
            return png_path
        if outcome == "failed":
            break
    png_path.unlink(missing_ok=True)  # whatever a failed run left is no screenshot
    raise RuntimeError(error)


SCREENSHOT_ATTEMPTS = 2
"""Chromium runs per screenshot: a second, fresh-profile run only after one that hung writing nothing."""

EXIT_GRACE_S = 5.0
"""How long Chromium may take to exit after it reported the image written; it is then stopped. Headless
Chromium 150 now and then never exits after ``--screenshot`` (CI, a loaded machine): the image is complete
once it says so."""


def _run_chromium_screenshot(exe, html_path: Path, png_path: Path, width, height, budget_ms, timeout_s):
    """One Chromium run: ("written", "") | ("hung", why) | ("failed", why)."""
    written = f"bytes written to file {png_path}"
    with tempfile.TemporaryDirectory(prefix="chromium-run-") as run_dir:
        profile = Path(run_dir) / "profile"  # Chromium's own; its stderr goes beside it
        cmd = [
            exe, "--headless", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
            "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run", "--disable-background-networking",
            "--disable-component-update", "--disable-sync", "--hide-scrollbars", f"--user-data-dir={profile}",
            f"--window-size={width},{height}", f"--virtual-time-budget={int(budget_ms)}",
            f"--screenshot={png_path}", html_path.as_uri(),
        ]
        # stderr to a file, not a pipe: Chromium writes a lot of it and must never block on a full pipe.
        # Opened to append: Chromium shares the file's offset, which reading it moves.
        with open(Path(run_dir) / "stderr.log", "a+", encoding="utf-8", errors="replace") as err_file:
            proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err_file,
                                    start_new_session=True)
            deadline = time.monotonic() + timeout_s
            written_at = None
            try:
                while proc.poll() is None:
                    now = time.monotonic()
                    if written_at is None and png_path.is_file() and written in _read(err_file):
                        written_at = now
                    if written_at is not None and now - written_at > EXIT_GRACE_S:
                        break  # the image is complete; Chromium hangs on its way out
                    if now > deadline:
                        break
                    time.sleep(0.05)
            finally:
                if proc.poll() is None:
                    _stop(proc)
            err = _read(err_file)
    if png_path.is_file() and png_path.stat().st_size > 0 and (proc.returncode == 0 or written in err):
        return "written", ""
    if written_at is None and time.monotonic() > deadline:
        return "hung", f"chromium timed out after {timeout_s} s on {html_path}:\n{_tail(err)}"
    return "failed", (f"chromium failed on {html_path} (exit {proc.returncode}, screenshot "
                      f"{'written' if png_path.is_file() else 'missing'}):\n{_tail(err)}")


def _read(file) -> str:
    file.flush()
    file.seek(0)
    return file.read()


def _stop(proc: subprocess.Popen) -> None:
    """Stop Chromium and its renderer and GPU processes (its own session)."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=3.0)
            return
        except subprocess.TimeoutExpired:
            continue


# --------------------------------------------------------------------------- images


def load_rgb(png) -> np.ndarray:
    """(H, W, 3) uint8 RGB of an image file (or an array, returned as such)."""
    if isinstance(png, np.ndarray):
        a = png
    else:
        from PIL import Image  # matplotlib's own dependency

        with Image.open(png) as im:
            a = np.asarray(im.convert("RGB"))
    if a.ndim != 3 or a.shape[2] < 3:
        raise ValueError(f"expected an RGB image, got shape {a.shape}")
    a = a[..., :3]
    if a.dtype != np.uint8:
        a = np.clip(np.rint(a * 255 if a.dtype.kind == "f" else a), 0, 255).astype(np.uint8)
    return a


def _background(a: np.ndarray) -> np.ndarray:
    """Per-row background colour (H, 3): each row's most common colour, coarsely binned.

    Meshcat's default background is a vertical gradient, so one colour per
    row; a uniform page gives the same colour in every row.
    """
    q = (a // 8).astype(np.int32)
    codes = (q[..., 0] << 10) | (q[..., 1] << 5) | q[..., 2]
    out = np.empty((a.shape[0], 3), dtype=np.int32)
    for r, row in enumerate(codes):
        values, counts = np.unique(row, return_counts=True)
        mode = values[np.argmax(counts)]
        out[r] = np.median(a[r][row == mode], axis=0)
    return out


def drawn_fraction(png, background=None, *, tol: int = 40) -> float:
    """Fraction of pixels whose colour differs by more than ``tol`` (any channel, 0-255) from the background.

    ``background``: an RGB triple (0-255 ints or 0-1 floats) or None to
    estimate it per row as the row's most common colour (which follows
    Meshcat's vertical gradient; an object filling most of a row counts as
    background there). ``tol`` 40 ignores the gradient's own shading.
    """
    a = load_rgb(png).astype(np.int32)
    if background is None:
        bg = _background(a)[:, None, :]
    else:
        bg = np.asarray(background, dtype=float).reshape(3)
        if bg.max() <= 1.0 and np.asarray(background).dtype.kind == "f":
            bg = bg * 255
        bg = np.rint(bg).astype(np.int32)[None, None, :]
    diff = np.abs(a - bg).max(axis=2)
    return float(np.mean(diff > tol))


def colour_fraction(png, rgb: Sequence[float], *, hue_tol: float = 0.04, min_saturation: float = 0.5,
                    min_value: float = 0.15) -> float:
    """Fraction of pixels of ``rgb``'s hue: within ``hue_tol`` (turns, 0-0.5) of it, saturation at least
    ``min_saturation`` and value at least ``min_value``.

    Hue survives Phong shading, so the lit and the shaded faces of an object
    of colour ``rgb`` both count, while Meshcat's grey background, grid and
    white highlights (low saturation) do not. ``rgb`` as 0-1 floats or 0-255
    ints; it must itself be saturated (not grey).
    """
    target = np.asarray(rgb, dtype=float).reshape(3)
    if target.max() > 1.0:
        target = target / 255.0
    h0, s0, _ = _hsv(np.clip(target, 0.0, 1.0)[None, None, :])[0, 0]
    if s0 < min_saturation:
        raise ValueError(f"rgb {tuple(rgb)} has saturation {s0:.2f} < min_saturation={min_saturation}: no hue to find")
    if not 0 < hue_tol <= 0.5:
        raise ValueError(f"hue_tol must be in (0, 0.5], got {hue_tol}")
    a = load_rgb(png)
    mx, mn = a.max(axis=2), a.min(axis=2)
    # Saturation and value first (cheap, integer), the hue only of the pixels that pass.
    candidates = (mx >= min_value * 255.0) & (mx.astype(np.int32) - mn >= min_saturation * mx)
    h = _hsv(a[candidates].astype(np.float32) / 255.0)[:, 0]
    dh = np.abs(h - h0)
    dh = np.minimum(dh, 1.0 - dh)
    near = np.count_nonzero(dh <= hue_tol) / candidates.size
    return float(near)


def _hsv(rgb: np.ndarray) -> np.ndarray:
    """(..., 3) hue (turns, 0-1), saturation, value of (..., 3) RGB in 0-1."""
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    mx, mn = rgb.max(axis=-1), rgb.min(axis=-1)
    c = mx - mn
    safe = np.where(c > 0, c, 1.0)
    h = np.where(mx == r, ((g - b) / safe) % 6.0, np.where(mx == g, (b - r) / safe + 2.0, (r - g) / safe + 4.0))
    h = np.where(c > 0, h / 6.0, 0.0)
    sat = np.where(mx > 0, c / np.where(mx > 0, mx, 1.0), 0.0)
    return np.stack([h, sat, mx], axis=-1)
