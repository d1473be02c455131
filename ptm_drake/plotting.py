"""Figures in the style of the paper's Fig. 10 (matplotlib, Agg backend).

Gray obstacles, their inflated (extended) areas lighter, sensor coverage as
pale blue discs, the tree in green, the path in red, the start as a blue
square, the goal as a green square. Only 2D scenarios (3D: x-y projection).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.patches import Circle, FancyBboxPatch, Rectangle  # noqa: E402
import numpy as np  # noqa: E402

from ptm_drake.geometry import ObstacleSet  # noqa: E402
from ptm_drake.problem import PlanResult  # noqa: E402
from ptm_drake.sensors import SensorField  # noqa: E402

__all__ = ["draw_plan", "save_plan_figure"]


def draw_plan(ax, obstacles: ObstacleSet, lower, upper, start, goal, result: PlanResult | None = None,
              sensors: SensorField | None = None, title: str | None = None) -> None:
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
    if title:
        ax.set_title(title, fontsize=9)


def save_plan_figure(path: str | Path, obstacles, lower, upper, start, goal, result=None, sensors=None,
                     title=None) -> None:
    lower = np.asarray(lower, float)
    upper = np.asarray(upper, float)
    aspect = (upper[1] - lower[1]) / max(upper[0] - lower[0], 1e-9)
    fig, ax = plt.subplots(figsize=(8, max(2.5, 8 * aspect + 0.6)))
    draw_plan(ax, obstacles, lower, upper, start, goal, result, sensors, title)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
