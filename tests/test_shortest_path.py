"""The visibility-graph reference: bitangent pruning keeps the shortest path."""

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from ptm_drake.geometry import Box, ObstacleSet, Sphere
from ptm_drake.shortest_path import _obstacle_vertices, visibility_graph_shortest_path
from ptm_drake.space import ObstacleMotionValidator, RealVectorSpace


def _brute_force(space, obstacles, start, goal, sides):
    """Every vertex pair checked (the graph before pruning)."""
    verts, _, _ = _obstacle_vertices(obstacles, sides, 1e-6)
    keep = space.contains(verts) & (obstacles.clearance(verts) > 0)
    nodes = np.vstack([start[None], goal[None], verts[keep]])
    ii, jj = np.triu_indices(len(nodes), 1)
    ok = ObstacleMotionValidator(space, obstacles).check_motions(nodes[ii], nodes[jj])
    ii, jj = ii[ok], jj[ok]
    w = np.linalg.norm(nodes[ii] - nodes[jj], axis=1)
    n = len(nodes)
    g = coo_matrix((np.r_[w, w], (np.r_[ii, jj], np.r_[jj, ii])), shape=(n, n)).tocsr()
    return float(dijkstra(g, indices=0)[1])


@pytest.mark.parametrize("seed", range(8))
def test_bitangent_pruning_keeps_the_shortest_length(seed):
    rng = np.random.default_rng(seed)
    space = RealVectorSpace(np.zeros(2), np.full(2, 20.0))
    spheres = [Sphere(tuple(rng.uniform(4, 16, 2)), float(rng.uniform(0.5, 2.5))) for _ in range(4)]
    boxes = []
    for _ in range(4):
        lo = rng.uniform(3, 15, 2)
        boxes.append(Box(tuple(lo), tuple(lo + rng.uniform(0.5, 4, 2))))
    dut = ObstacleSet(2, spheres=spheres, boxes=boxes, safe_distance=0.3)
    start, goal = np.array([1.0, 1.0]), np.array([19.0, 19.0])
    path, length = visibility_graph_shortest_path(space, dut, start, goal, sides=24)
    assert length == pytest.approx(_brute_force(space, dut, start, goal, 24), rel=1e-12)
    assert np.isfinite(length) and np.allclose(path[0], start) and np.allclose(path[-1], goal)
    assert ObstacleMotionValidator(space, dut).check_motions(path[:-1], path[1:]).all()
