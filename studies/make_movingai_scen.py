"""MovingAI ``.scen`` files for the bundled maps that come without one (8-connected optimal lengths).

For a map, ``--queries`` start/goal pairs of passable cells drawn from a
seeded generator, each with its optimal octile length (diagonal moves cost
sqrt 2 and may not cut a blocked corner, as in the MovingAI benchmarks) by
Dijkstra on the 8-connected grid; pairs with no path are redrawn. Buckets
are floor(length / 4), as the MovingAI files bucket by length.

    python -m studies.make_movingai_scen ptm_drake/bench/suite/maps/room-32-32-4.map --queries 20 --seed 0
"""

from __future__ import annotations

import argparse
import heapq
import math
from pathlib import Path

import numpy as np

from ptm_drake.maps import load_movingai_map
from ptm_drake.sensors import FREE

_MOVES = [(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if (dx, dy) != (0, 0)]


def octile_distances(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Optimal 8-connected costs from ``start`` to every cell (inf where unreachable); free[x, y]."""
    w, h = free.shape
    dist = np.full((w, h), math.inf)
    dist[start] = 0.0
    heap = [(0.0, start)]
    while heap:
        d, (x, y) = heapq.heappop(heap)
        if d > dist[x, y]:
            continue
        for dx, dy in _MOVES:
            nx, ny = x + dx, y + dy
            if not (0 <= nx < w and 0 <= ny < h) or not free[nx, ny]:
                continue
            if dx and dy and not (free[x + dx, y] and free[x, y + dy]):
                continue  # no corner cutting
            nd = d + (math.sqrt(2.0) if dx and dy else 1.0)
            if nd < dist[nx, ny]:
                dist[nx, ny] = nd
                heapq.heappush(heap, (nd, (nx, ny)))
    return dist


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("map", type=Path)
    ap.add_argument("--queries", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--min-length", type=float, default=8.0, help="shortest query (cells) to keep")
    args = ap.parse_args(argv)
    grid_map = load_movingai_map(args.map)
    free = grid_map.occupancy == FREE
    cells = np.argwhere(free)
    rng = np.random.default_rng(args.seed)
    w, h = free.shape
    lines = ["version 1"]
    while len(lines) - 1 < args.queries:
        s, g = cells[rng.integers(len(cells))], cells[rng.integers(len(cells))]
        d = octile_distances(free, (int(s[0]), int(s[1])))[int(g[0]), int(g[1])]
        if not math.isfinite(d) or d < args.min_length:
            continue
        lines.append(f"{int(d // 4)}\t{args.map.name}\t{w}\t{h}\t{s[0]}\t{s[1]}\t{g[0]}\t{g[1]}\t{d:.8f}")
    out = args.map.with_name(args.map.name + ".scen")
    out.write_text("\n".join(lines) + "\n")
    print(f"wrote {out}: {args.queries} queries")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
