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


def _obstacle_vertices(obstacles: ObstacleSet, sides: int, margin: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices of the convex outlines around every inflated obstacle, and for each vertex the
    indices of its neighbours on its outline (previous, next; counter-clockwise)."""
    pts, prev, nxt = [], [], []
    d = obstacles.safe_distance + margin

    def outline(v):
        k, n = sum(len(p) for p in pts), len(v)
        pts.append(v)
        idx = np.arange(n)
        prev.append(k + (idx - 1) % n)
        nxt.append(k + (idx + 1) % n)

    for c, r in zip(obstacles.centers, obstacles.radii):
        outline(_circle_vertices(c, r + d, sides))
    for lo, hi in zip(obstacles.lowers, obstacles.uppers):
        corners = [(lo[0], lo[1], np.pi), (hi[0], lo[1], 1.5 * np.pi), (hi[0], hi[1], 0.0), (lo[0], hi[1], 0.5 * np.pi)]
        quarter = max(2, sides // 4)
        arcs = []
        for x, y, a0 in corners:
            # A quarter arc of the rounded corner, circumscribed.
            ang = a0 + 0.5 * np.pi * np.arange(quarter + 1) / quarter
            rr = (d if d > 0 else margin) / np.cos(np.pi / (4 * quarter))
            arcs.append(np.array([x, y]) + rr * np.stack([np.cos(ang), np.sin(ang)], axis=1))
        outline(np.vstack(arcs))
    if not pts:
        return np.zeros((0, 2)), np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.vstack(pts), np.concatenate(prev), np.concatenate(nxt)


def _tangent_at(nodes, a, b, prev, nxt) -> np.ndarray:
    """For edges a -> b: is the line through them a supporting line of a's outline at a (both
    outline neighbours on one side)? Nodes without an outline (prev < 0) always qualify."""
    u = nodes[b] - nodes[a]
    has = prev[a] >= 0
    pa = nodes[np.where(has, prev[a], a)] - nodes[a]
    na = nodes[np.where(has, nxt[a], a)] - nodes[a]
    c1 = u[:, 0] * pa[:, 1] - u[:, 1] * pa[:, 0]
    c2 = u[:, 0] * na[:, 1] - u[:, 1] * na[:, 0]
    return ~has | (c1 * c2 >= 0.0)


def visibility_graph_shortest_path(
    space: RealVectorSpace, obstacles: ObstacleSet, start, goal, *, sides: int = 96,
    margin: float = 1e-6, chunk: int = 20000,
) -> tuple[np.ndarray, float]:
    """Shortest valid path from start to goal in a 2D obstacle set, and its length.

    Only bitangent edges are checked (a shortest path among convex outlines
    bends only at vertices where it touches them, along lines that support
    both outlines), which prunes most vertex pairs before any segment check.
    """
    if space.dim != 2:
        raise ValueError("the visibility-graph reference is 2D only")
    motion = ObstacleMotionValidator(space, obstacles)
    verts, prev, nxt = _obstacle_vertices(obstacles, sides, margin)
    keep = space.contains(verts) & (obstacles.clearance(verts) > 0) if len(verts) else np.zeros(0, bool)
    # Neighbour links refer to the vertex list; re-index them to the kept nodes (+2: start, goal).
    new_index = np.full(len(verts), -1, dtype=np.int64)
    new_index[keep] = np.arange(int(keep.sum())) + 2
    # A vertex whose outline neighbour was dropped (outside the space or inside another obstacle)
    # is not pruned by tangency: its outline is cut there.
    p_new = np.where(keep, new_index[prev], -1)[keep] if len(verts) else np.zeros(0, np.int64)
    n_new = np.where(keep, new_index[nxt], -1)[keep] if len(verts) else np.zeros(0, np.int64)
    cut = (p_new < 0) | (n_new < 0)
    p_new[cut], n_new[cut] = -1, -1
    nodes = np.vstack([np.asarray(start, float)[None], np.asarray(goal, float)[None], verts[keep]])
    prev_all = np.concatenate([[-1, -1], p_new]).astype(np.int64)
    next_all = np.concatenate([[-1, -1], n_new]).astype(np.int64)
    n = len(nodes)
    ii_all, jj_all = np.triu_indices(n, 1)
    oks, iis, jjs = [], [], []
    for s in range(0, ii_all.size, chunk * 4):
        ii, jj = ii_all[s: s + chunk * 4], jj_all[s: s + chunk * 4]
        tangent = _tangent_at(nodes, ii, jj, prev_all, next_all) & _tangent_at(nodes, jj, ii, prev_all, next_all)
        ii, jj = ii[tangent], jj[tangent]
        ok = np.zeros(ii.size, dtype=bool)
        for t in range(0, ii.size, chunk):
            e = slice(t, t + chunk)
            ok[e] = motion.check_motions(nodes[ii[e]], nodes[jj[e]])
        iis.append(ii[ok])
        jjs.append(jj[ok])
    ii, jj = np.concatenate(iis), np.concatenate(jjs)
    w = np.linalg.norm(nodes[ii] - nodes[jj], axis=1)
    graph = coo_matrix((np.concatenate([w, w]), (np.concatenate([ii, jj]), np.concatenate([jj, ii]))), shape=(n, n)).tocsr()
    dist, pred = dijkstra(graph, indices=0, return_predecessors=True)
    if not np.isfinite(dist[1]):
        return np.zeros((0, 2)), np.inf
    path = [1]
    while path[-1] != 0:
        path.append(int(pred[path[-1]]))
    return nodes[path[::-1]], float(dist[1])
