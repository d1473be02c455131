"""Figures in the style of the paper's Fig. 10 (matplotlib).

Gray obstacles, their inflated (extended) areas lighter, sensor coverage as
pale blue discs, the tree in green, the path in red, the start as a blue
square, the goal as a green square. Only 2D scenarios (3D: x-y projection).

Importing this module leaves matplotlib's backend alone: ``draw_*`` draw on
any axes (pyplot's, a notebook's, a GUI's), and ``save_*`` render into a
standalone :class:`matplotlib.figure.Figure`, which writes a PNG without
pyplot or a display, whatever backend is selected.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, FancyBboxPatch, Rectangle

from ptm_drake.geometry import ObstacleSet
from ptm_drake.problem import PlanResult
from ptm_drake.sensors import SensorField

__all__ = ["draw_plan", "save_plan_figure", "draw_map_plan", "save_map_plan_figure"]


def draw_plan(ax, obstacles: ObstacleSet, lower, upper, start, goal, result: PlanResult | None = None,
              sensors: SensorField | None = None, title: str | None = None, *, unit: str = "map units") -> None:
    """A plan among obstacles: obstacles and their extended areas, sensor coverage, the tree,
    the path, start and goal, with a legend beside the axes and axis labels in ``unit``."""
    from matplotlib.patches import Patch

    d = obstacles.safe_distance
    if sensors is not None:
        for p, r in zip(sensors.positions, sensors.radii):
            ax.add_patch(Circle(p[:2], r, facecolor="#cfe3ff", edgecolor="#9bbce8", lw=0.5, alpha=0.45, zorder=0))
    for c, r in zip(obstacles.centers, obstacles.radii):
        if d > 0:
            ax.add_patch(Circle(c[:2], r + d, facecolor="#d9d9d9", edgecolor="none", zorder=1))
        ax.add_patch(Circle(c[:2], r, facecolor="#808080", edgecolor="none", zorder=2))
    for lo, hi in zip(obstacles.lowers, obstacles.uppers):
        w, h = hi[0] - lo[0], hi[1] - lo[1]
        if d > 0:
            ax.add_patch(FancyBboxPatch((lo[0], lo[1]), w, h, boxstyle=f"round,pad={d}",
                                        facecolor="#d9d9d9", edgecolor="none", zorder=1))
        ax.add_patch(Rectangle((lo[0], lo[1]), w, h, facecolor="#808080", edgecolor="none", zorder=2))
    if result is not None and result.tree_nodes is not None and len(result.tree_nodes) > 1:
        nodes, parents = result.tree_nodes, result.tree_parents
        child = np.nonzero(parents >= 0)[0]
        segs = np.stack([nodes[parents[child], :2], nodes[child, :2]], axis=1)
        ax.add_collection(LineCollection(segs, colors="#2ca02c", linewidths=0.6, zorder=3))
    if result is not None and len(result.path):
        p = np.asarray(result.path)
        ax.plot(p[:, 0], p[:, 1], color="#d62728", lw=2.0, zorder=5)
    s = 0.012 * float(np.max(np.asarray(upper) - np.asarray(lower)))
    ax.add_patch(Rectangle((start[0] - s, start[1] - s), 2 * s, 2 * s, color="#1f3fbf", zorder=6))
    ax.add_patch(Rectangle((goal[0] - s, goal[1] - s), 2 * s, 2 * s, color="#1a9e1a", zorder=6))
    ax.set_xlim(lower[0], upper[0])
    ax.set_ylim(lower[1], upper[1])
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)
    ax.set_xlabel(f"x ({unit})", fontsize=8)
    ax.set_ylabel(f"y ({unit})", fontsize=8)
    if title:
        ax.set_title(title, fontsize=9)
    handles = []
    if obstacles.count:
        handles.append(Patch(facecolor="#808080", label="obstacle"))
        if d > 0:
            handles.append(Patch(facecolor="#d9d9d9", label=f"extended area (d_safe {d:g})"))
    if sensors is not None and len(sensors):
        handles.append(Patch(facecolor="#cfe3ff", edgecolor="#9bbce8", label=f"sensor coverage ({len(sensors)})"))
    ax.legend(handles=handles + _plan_handles(result), loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7,
              frameon=False)


def _plan_handles(result: PlanResult | None) -> list:
    """Legend entries of what :func:`draw_plan` draws for a plan: tree, path, start, goal."""
    from matplotlib.lines import Line2D

    handles = []
    if result is not None and result.tree_nodes is not None and len(result.tree_nodes) > 1:
        handles.append(Line2D([], [], color="#2ca02c", lw=0.8, label="tree"))
    if result is not None and len(result.path):
        handles.append(Line2D([], [], color="#d62728", lw=2.0, label="path"))
    return handles + [Line2D([], [], ls="none", marker="s", color="#1f3fbf", label="start"),
                      Line2D([], [], ls="none", marker="s", color="#1a9e1a", label="goal")]


def save_plan_figure(path: str | Path, obstacles, lower, upper, start, goal, result=None, sensors=None,
                     title=None) -> None:
    lower = np.asarray(lower, float)
    upper = np.asarray(upper, float)
    aspect = (upper[1] - lower[1]) / max(upper[0] - lower[0], 1e-9)
    fig = Figure(figsize=(8, max(2.5, 8 * aspect + 0.6)))
    ax = fig.subplots()
    draw_plan(ax, obstacles, lower, upper, start, goal, result, sensors, title)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    # "tight": the legend beside the axes is kept
    fig.savefig(path, dpi=120, format="png", bbox_inches="tight")


_BLOCKED_COLOUR = "#808080"
_UNKNOWN_COLOUR = "#c9b99a"
_INFLATED_COLOUR = "#d9d9d9"


def draw_map_plan(ax, occupancy, lower, resolution: float, start, goal, result: PlanResult | None = None, *,
                  validity=None, safe_distance: float = 0.0, title: str | None = None, xlabel: str = "x",
                  ylabel: str = "y", y_down: bool = False, unknown_label: str = "unknown cell") -> None:
    """A plan on an occupancy map: its blocked cells, the tree, the path, start and goal, and a legend.

    ``occupancy`` is int8 UNKNOWN/FREE/OCCUPIED indexed ``[x, y]``; cell
    ``[i, j]`` is the box from ``lower + (i, j) * resolution`` to
    ``lower + (i + 1, j + 1) * resolution``. With a ``validity`` checker and
    ``safe_distance > 0`` the invalid region around the blocked cells is shaded
    lighter (sampled at most 800 points a side). ``y_down`` inverts the y axis
    (MovingAI maps, whose y is the row index down the file).
    """
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    from ptm_drake.sensors import OCCUPIED, UNKNOWN

    occ = np.asarray(occupancy)
    lower = np.asarray(lower, float)
    upper = lower + float(resolution) * np.asarray(occ.shape, float)
    extent = (lower[0], upper[0], lower[1], upper[1])
    handles = [Patch(facecolor=_BLOCKED_COLOUR, label="blocked cell")]
    if validity is not None and safe_distance > 0:
        n = np.minimum(4 * np.asarray(occ.shape), 800)
        xs = lower[0] + (np.arange(n[0]) + 0.5) * (upper[0] - lower[0]) / n[0]
        ys = lower[1] + (np.arange(n[1]) + 0.5) * (upper[1] - lower[1]) / n[1]
        gx, gy = np.meshgrid(xs, ys)  # (ny, nx): rows are y, as imshow wants
        bad = ~np.asarray(validity.is_valid(np.column_stack([gx.ravel(), gy.ravel()])), bool).reshape(gx.shape)
        ax.imshow(np.ma.masked_where(~bad, bad.astype(float)), cmap=ListedColormap([_INFLATED_COLOUR]),
                  extent=extent, origin="lower", interpolation="nearest", zorder=1)
        handles.append(Patch(facecolor=_INFLATED_COLOUR, label=f"within safe distance {safe_distance:g}"))
    code = np.where(occ == OCCUPIED, 2.0, np.where(occ == UNKNOWN, 1.0, 0.0)).T  # (y, x)
    ax.imshow(np.ma.masked_where(code == 0, code), cmap=ListedColormap([_UNKNOWN_COLOUR, _BLOCKED_COLOUR]),
              vmin=1.0, vmax=2.0, extent=extent, origin="lower", interpolation="nearest", zorder=2)
    if np.any(occ == UNKNOWN):
        handles.insert(1, Patch(facecolor=_UNKNOWN_COLOUR, label=unknown_label))
    draw_plan(ax, ObstacleSet(2), lower, upper, start, goal, result, None, title)
    handles += _plan_handles(result)
    if y_down:
        ax.invert_yaxis()
    ax.set_xlabel(xlabel, fontsize=8)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7, frameon=False)


def save_map_plan_figure(path: str | Path, occupancy, lower, resolution: float, start, goal, result=None,
                         **kwargs) -> None:
    """:func:`draw_map_plan` into a PNG file (the keyword arguments are draw_map_plan's)."""
    shape = np.asarray(np.shape(occupancy), float)
    aspect = shape[1] / max(shape[0], 1.0)
    fig = Figure(figsize=(10, max(3.0, 8 * aspect + 0.8)))
    ax = fig.subplots()
    draw_map_plan(ax, occupancy, lower, resolution, start, goal, result, **kwargs)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    # "tight": the legend beside the axes is kept
    fig.savefig(path, dpi=120, bbox_inches="tight", format="png")
