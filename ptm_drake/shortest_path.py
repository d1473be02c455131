"""Reference shortest paths in 2D: a visibility graph on the inflated obstacles.

The inflated obstacles (circles of radius r + d_safe, boxes with rounded
corners) are approximated from outside: each circle by a circumscribed
regular polygon of ``sides`` vertices, each box corner arc likewise, pushed
out by ``margin``. Every vertex, the start and the goal become graph nodes,
every pair joined by a valid segment (the exact motion check) an edge, and
Dijkstra gives the shortest path. The result is a valid path, so its length
is an upper bound on the true shortest length that tightens as ``sides``
grows (the polygon's excess is below r (1/cos(pi/sides) - 1)).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from ptm_drake.geometry import ObstacleSet
from ptm_drake.space import ObstacleMotionValidator, RealVectorSpace

__all__ = ["visibility_graph_shortest_path"]


def _circle_vertices(center, radius, sides, phase=0.0):
    ang = phase + 2.0 * np.pi * np.arange(sides) / sides
    r = radius / np.cos(np.pi / sides)
    return center + r * np.stack([np.cos(ang), np.sin(ang)], axis=1)


def _obstacle_vertices(obstacles: ObstacleSet, sides: int, margin: float) -> np.ndarray:
    pts = []
    d = obstacles.safe_distance + margin
    for c, r in zip(obstacles.centers, obstacles.radii):
        pts.append(_circle_vertices(c, r + d, sides))
    for lo, hi in zip(obstacles.lowers, obstacles.uppers):
        corners = [(lo[0], lo[1], np.pi), (hi[0], lo[1], 1.5 * np.pi), (hi[0], hi[1], 0.0), (lo[0], hi[1], 0.5 * np.pi)]
        quarter = max(2, sides // 4)
        for x, y, a0 in corners:
            # A quarter arc of the rounded corner, circumscribed.
            ang = a0 + 0.5 * np.pi * np.arange(quarter + 1) / quarter
            rr = (d if d > 0 else margin) / np.cos(np.pi / (4 * quarter))
            pts.append(np.array([x, y]) + rr * np.stack([np.cos(ang), np.sin(ang)], axis=1))
    return np.vstack(pts) if pts else np.zeros((0, 2))


def visibility_graph_shortest_path(
    space: RealVectorSpace, obstacles: ObstacleSet, start, goal, *, sides: int = 96,
    margin: float = 1e-6, chunk: int = 20000,
) -> tuple[np.ndarray, float]:
    """Shortest valid path from start to goal in a 2D obstacle set, and its length."""
    if space.dim != 2:
        raise ValueError("the visibility-graph reference is 2D only")
    motion = ObstacleMotionValidator(space, obstacles)
    verts = _obstacle_vertices(obstacles, sides, margin)
    keep = space.contains(verts) & (obstacles.clearance(verts) > 0) if len(verts) else np.zeros(0, bool)
    nodes = np.vstack([np.asarray(start, float)[None], np.asarray(goal, float)[None], verts[keep]])
    n = len(nodes)
    ii, jj = np.triu_indices(n, 1)
    ok = np.zeros(ii.size, dtype=bool)
    for s in range(0, ii.size, chunk):
        e = slice(s, s + chunk)
        ok[e] = motion.check_motions(nodes[ii[e]], nodes[jj[e]])
    ii, jj = ii[ok], jj[ok]
    w = np.linalg.norm(nodes[ii] - nodes[jj], axis=1)
    graph = coo_matrix((np.concatenate([w, w]), (np.concatenate([ii, jj]), np.concatenate([jj, ii]))), shape=(n, n)).tocsr()
    dist, pred = dijkstra(graph, indices=0, return_predecessors=True)
    if not np.isfinite(dist[1]):
        return np.zeros((0, 2)), np.inf
    path = [1]
    while path[-1] != 0:
        path.append(int(pred[path[-1]]))
    return nodes[path[::-1]], float(dist[1])
