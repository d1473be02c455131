# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False, nonecheck=False
"""Compiled queries behind :class:`ptm_drake.geometry.ObstacleSet`.

Every exact distance here is a line-by-line port of the numpy reference in
geometry.py: the same operations in the same order (and the extension is built
with -ffp-contract=off, so no fused multiply-add changes a rounding), so the
results agree with numpy to the last bit or so and the grazing cases (a
segment through a box is exactly 0) come out the same.

Sets with many obstacles get a uniform bucket grid over the obstacles'
inflated bounding boxes (CSR arrays: ``start`` per cell, obstacle ids in
``items``), so a query costs what the obstacles near it cost. The grid only
ever selects candidates; the exact test on the candidates is the same as
without it, so both give the same answers (see docs/performance.md).

No Python object is touched inside the loops; batch queries release the GIL
when they are big enough for that to pay.
"""

from libc.math cimport sqrt, isfinite, INFINITY, log, exp
from libc.stdlib cimport malloc, calloc, free
from libc.string cimport memset
from libc.stdint cimport uint32_t, int32_t, int64_t
from cpython.buffer cimport PyObject_GetBuffer, PyBuffer_Release, PyBUF_WRITABLE

import numpy as np

cdef enum:
    MAXD = 16  # stack buffers; a set of a higher dimension stays on numpy

MAX_DIM = MAXD
MAX_CELLS = 1 << 20
"""The grid never has more cells than this (memory and ring-search cost)."""
CELLS_PER_OBSTACLE = 8
"""Nor more than this many per obstacle: a sparse scene gets a coarse grid."""
ENTRIES_PER_OBSTACLE = 32
"""Nor more bucket entries than this per obstacle (big obstacles span many cells)."""
RELEASE_GIL_WORK = 1 << 14
"""Release the GIL for a batch of about this many obstacle tests or more; below
that, releasing and re-taking it costs more than it frees for other threads."""


cdef struct Scene:
    int dim, ns, nb, m        # m = ns + nb; obstacle j < ns is sphere j, else box j - ns
    double safe
    const double* centers     # (ns, dim), row-major
    const double* radii       # (ns,)
    const double* lowers      # (nb, dim)
    const double* uppers
    const double* olo         # (m, dim) inflated bounding boxes, as geometry.py builds them
    const double* ohi
    # The bucket grid; ncells == 0 means none.
    int64_t ncells
    int n[MAXD]
    int64_t stride[MAXD]
    double origin[MAXD]
    double slack[MAXD]        # absorbs the rounding of cell indices and slab ends
    double h, inv_h
    const int64_t* start      # (ncells + 1,)
    const int32_t* items


# --------------------------------------------------------------------------
# Exact distances to one obstacle: ports of geometry.py's numpy functions.

cdef inline double point_sphere(const double* p, const double* c, double r, int d) noexcept nogil:
    cdef double s = 0.0, diff
    cdef int i
    for i in range(d):
        diff = p[i] - c[i]
        s += diff * diff
    return max(sqrt(s) - r, 0.0)


cdef inline double point_box(const double* p, const double* lo, const double* hi, int d) noexcept nogil:
    cdef double s = 0.0, gap
    cdef int i
    for i in range(d):
        gap = max(max(lo[i] - p[i], p[i] - hi[i]), 0.0)
        s += gap * gap
    return sqrt(s)


cdef inline double segment_sphere(const double* a, const double* u, const double* c, double r,
                                  int d) noexcept nogil:
    cdef double uu = 0.0, wu = 0.0, t = 0.0, s = 0.0, diff
    cdef int i
    for i in range(d):
        uu += u[i] * u[i]
        wu += (c[i] - a[i]) * u[i]
    if uu > 0.0:
        t = min(max(wu / uu, 0.0), 1.0)
    for i in range(d):
        diff = a[i] + t * u[i] - c[i]
        s += diff * diff
    return max(sqrt(s) - r, 0.0)


cdef inline double clip_cut(double t) noexcept nogil:
    # numpy: np.where(np.isfinite(cuts), np.clip(cuts, 0, 1), 0)
    if not isfinite(t):
        return 0.0
    return min(max(t, 0.0), 1.0)


cdef double segment_box(const double* a, const double* b, const double* u,
                        const double* lo, const double* hi, int d) noexcept nogil:
    """segment_box_distance_pairs for one pair: split [0, 1] where a coordinate
    crosses a face plane, minimise each piece's quadratic in closed form and
    evaluate the distance at the minimiser in the (1 - t) a + t b form."""
    cdef double knots[2 * MAXD + 2]
    cdef double t0, t1, tm, pm, c0, c1, qa, s01, ts, ps, gap, d2, best = INFINITY, x
    cdef int i, k, K = 2 * d
    cdef bint below, above, outside
    for i in range(d):
        knots[1 + 2 * i] = clip_cut((lo[i] - a[i]) / u[i])
        knots[2 + 2 * i] = clip_cut((hi[i] - a[i]) / u[i])
    for k in range(2, K + 1):  # insertion sort of the 2d cuts
        x = knots[k]
        i = k - 1
        while i >= 1 and knots[i] > x:
            knots[i + 1] = knots[i]
            i -= 1
        knots[i + 1] = x
    knots[0] = 0.0
    knots[K + 1] = 1.0
    for k in range(K + 1):
        t0 = knots[k]
        t1 = knots[k + 1]
        tm = 0.5 * (t0 + t1)
        qa = 0.0
        s01 = 0.0
        outside = False
        for i in range(d):
            # The piece's midpoint decides which face term is active.
            pm = a[i] + tm * u[i]
            below = pm < lo[i]
            above = pm > hi[i]
            if below or above:
                c0 = a[i] - lo[i] if below else a[i] - hi[i]
                c1 = u[i]
                qa += c1 * c1
                s01 += c0 * c1
                outside = True
        if not outside:
            return 0.0  # the piece runs through the box: exactly 0, as in numpy
        ts = -(2.0 * s01) / (2.0 * qa) if qa > 0.0 else t0
        ts = min(max(ts, t0), t1)
        d2 = 0.0
        for i in range(d):
            ps = (1.0 - ts) * a[i] + ts * b[i]
            gap = max(max(lo[i] - ps, ps - hi[i]), 0.0)
            d2 += gap * gap
        best = min(best, d2)
    return sqrt(best)


cdef inline double point_dist(const Scene* s, int j, const double* p) noexcept nogil:
    cdef int d = s.dim
    if j < s.ns:
        return point_sphere(p, s.centers + j * d, s.radii[j], d)
    j -= s.ns
    return point_box(p, s.lowers + j * d, s.uppers + j * d, d)


cdef inline double segment_dist(const Scene* s, int j, const double* a, const double* b,
                                const double* u) noexcept nogil:
    cdef int d = s.dim
    if j < s.ns:
        return segment_sphere(a, u, s.centers + j * d, s.radii[j], d)
    j -= s.ns
    return segment_box(a, b, u, s.lowers + j * d, s.uppers + j * d, d)


cdef inline bint boxes_overlap(const Scene* s, int j, const double* lo, const double* hi) noexcept nogil:
    """The pre-filter of segments_free: the segment's box meets obstacle j's inflated box."""
    cdef int i, d = s.dim
    for i in range(d):
        if not (lo[i] <= s.ohi[j * d + i] and hi[i] >= s.olo[j * d + i]):
            return False
    return True


# --------------------------------------------------------------------------
# The bucket grid: candidate obstacles near a query.

cdef struct Gather:
    uint32_t* mark     # mark[j] == cur: obstacle j already taken by this query
    int32_t* ids       # the candidates taken, ids[:count]
    uint32_t cur
    int count
    int64_t cells_left
    bint aborted       # the query would visit more cells than a brute-force scan costs
    bint owned         # private buffers, freed after the call


cdef inline int cell_of(const Scene* s, int i, double x) noexcept nogil:
    """Cell index of coordinate x on axis i, clamped to the grid. Monotone in x, and
    the same function places obstacles and queries, so they never disagree."""
    cdef double v = (x - s.origin[i]) * s.inv_h
    if not (v >= 0.0):
        return 0
    if v >= s.n[i]:
        return s.n[i] - 1
    return <int>v


cdef inline void begin(const Scene* s, Gather* g, int cells_per_obstacle) noexcept nogil:
    """Start a query that may visit up to cells_per_obstacle x m cells: past that,
    scanning every obstacle costs less (a cell costs ~1 point distance, ~1/4 of a
    segment distance)."""
    g.cur += 1
    if g.cur == 0:  # the stamp wrapped: forget every old mark
        memset(g.mark, 0, s.m * sizeof(uint32_t))
        g.cur = 1
    g.count = 0
    g.aborted = False
    g.cells_left = cells_per_obstacle * <int64_t>s.m + 64


cdef inline void take_cell(const Scene* s, Gather* g, int64_t cell) noexcept nogil:
    cdef int64_t q
    cdef int32_t j
    if g.cells_left == 0:
        g.aborted = True
        return
    g.cells_left -= 1
    for q in range(s.start[cell], s.start[cell + 1]):
        j = s.items[q]
        if g.mark[j] != g.cur:
            g.mark[j] = g.cur
            g.ids[g.count] = j
            g.count += 1


cdef inline bint advance(int* idx, const int* lo, const int* hi, int d) noexcept nogil:
    """Step the multi-index idx through the block [lo, hi], last axis fastest; False past its end."""
    cdef int i = d - 1
    while i >= 0:
        idx[i] += 1
        if idx[i] <= hi[i]:
            return True
        idx[i] = lo[i]
        i -= 1
    return False


cdef inline int64_t flat(const Scene* s, const int* idx) noexcept nogil:
    cdef int64_t cell = 0
    cdef int i
    for i in range(s.dim):
        cell += idx[i] * s.stride[i]
    return cell


cdef void take_block(const Scene* s, Gather* g, const int* lo, const int* hi) noexcept nogil:
    cdef int idx[MAXD]
    cdef int i
    for i in range(s.dim):
        idx[i] = lo[i]
    while not g.aborted:
        take_cell(s, g, flat(s, idx))
        if not advance(idx, lo, hi, s.dim):
            return


cdef void take_segment(const Scene* s, Gather* g, const double* a, const double* u,
                       double t0, double t1, double r, int k, int64_t base) noexcept nogil:
    """Take the cells whose box, grown by r, meets the piece t in [t0, t1] of a + t u.

    Axis by axis: the piece's extent on axis k picks a run of cells, and for each
    of them the sub-piece inside that slab recurses on axis k + 1. A long diagonal
    segment so takes O(length / h) cells rather than its whole bounding box."""
    cdef double x0 = a[k] + t0 * u[k]
    cdef double x1 = a[k] + t1 * u[k]
    cdef double grow = r + s.slack[k]
    cdef int c0 = cell_of(s, k, min(x0, x1) - grow)
    cdef int c1 = cell_of(s, k, max(x0, x1) + grow)
    cdef double lo, hi, ta, tb
    cdef int c
    for c in range(c0, c1 + 1):
        if g.aborted:
            return
        if k == s.dim - 1:
            take_cell(s, g, base + c * s.stride[k])
            continue
        ta = t0
        tb = t1
        if c0 < c1 and u[k] != 0.0:
            # The edge cells extend to infinity: queries outside the grid clamp into them.
            lo = -INFINITY if c == 0 else s.origin[k] + c * s.h - grow
            hi = INFINITY if c == s.n[k] - 1 else s.origin[k] + (c + 1) * s.h + grow
            ta = (lo - a[k]) / u[k]
            tb = (hi - a[k]) / u[k]
            if ta > tb:
                ta, tb = tb, ta
            ta = max(ta, t0)
            tb = min(tb, t1)
            if ta > tb:
                continue
        take_segment(s, g, a, u, ta, tb, r, k + 1, base + c * s.stride[k])


cdef void take_ring(const Scene* s, Gather* g, const int* c, int k) noexcept nogil:
    """Take the cells at Chebyshev index distance exactly k from cell c, each once:
    a ring cell belongs to the face of the first axis on which it is k away."""
    cdef int lo[MAXD]
    cdef int hi[MAXD]
    cdef int i, j, side, cj, w
    cdef bint empty
    if k == 0:
        take_cell(s, g, flat(s, c))
        return
    for j in range(s.dim):
        for side in range(-1, 2, 2):
            cj = c[j] + side * k
            if cj < 0 or cj >= s.n[j]:
                continue
            empty = False
            for i in range(s.dim):
                if i == j:
                    lo[i] = cj
                    hi[i] = cj
                else:
                    w = k - 1 if i < j else k
                    lo[i] = max(c[i] - w, 0)
                    hi[i] = min(c[i] + w, s.n[i] - 1)
                    empty = empty or lo[i] > hi[i]
            if not empty:
                take_block(s, g, lo, hi)
            if g.aborted:
                return


cdef double ring_bound(const Scene* s, const int* c, int k, const double* p) noexcept nogil:
    """A lower bound on the distance from p to the inflated box of any obstacle that
    has no cell in the block [c - k, c + k]; INFINITY when that block is the whole grid."""
    cdef double bound = INFINITY
    cdef int i
    for i in range(s.dim):
        if c[i] - k > 0:
            bound = min(bound, p[i] - (s.origin[i] + (c[i] - k) * s.h) - s.slack[i])
        if c[i] + k < s.n[i] - 1:
            bound = min(bound, s.origin[i] + (c[i] + k + 1) * s.h - p[i] - s.slack[i])
    return bound


# --------------------------------------------------------------------------
# One query, with the grid when there is one, else (or past the cell budget)
# by scanning every obstacle.

cdef double nearest_all(const Scene* s, const double* p) noexcept nogil:
    cdef double best = INFINITY
    cdef int j
    for j in range(s.m):
        best = min(best, point_dist(s, j, p))
    return best


cdef double nearest(const Scene* s, Gather* g, const double* p) noexcept nogil:
    """Exact min over all obstacles of the distance to p (INFINITY with none).

    Rings of cells outward from p's cell, until the best distance found is no
    more than the distance to anything beyond the rings: an unseen obstacle's
    inflated box lies beyond, and its solid lies a further d_safe inside that."""
    cdef int c[MAXD]
    cdef double best = INFINITY, bound
    cdef int i, q, k = 0
    if s.ncells == 0:
        return nearest_all(s, p)
    begin(s, g, 1)
    for i in range(s.dim):
        c[i] = cell_of(s, i, p[i])
    while True:
        g.count = 0
        take_ring(s, g, c, k)
        if g.aborted:
            return nearest_all(s, p)
        for q in range(g.count):
            best = min(best, point_dist(s, g.ids[q], p))
        bound = ring_bound(s, c, k, p)
        if bound == INFINITY or best <= bound + s.safe:
            return best
        k += 1


cdef bint segment_free(const Scene* s, Gather* g, const double* a, const double* b) noexcept nogil:
    cdef double u[MAXD]
    cdef double lo[MAXD]
    cdef double hi[MAXD]
    cdef int i, j, q, d = s.dim
    for i in range(d):
        u[i] = b[i] - a[i]
        lo[i] = min(a[i], b[i])
        hi[i] = max(a[i], b[i])
    if s.ncells:
        begin(s, g, 4)
        take_segment(s, g, a, u, 0.0, 1.0, 0.0, 0, 0)
        if not g.aborted:
            for q in range(g.count):
                j = g.ids[q]
                if boxes_overlap(s, j, lo, hi) and segment_dist(s, j, a, b, u) <= s.safe:
                    return False
            return True
    for j in range(s.m):
        if boxes_overlap(s, j, lo, hi) and segment_dist(s, j, a, b, u) <= s.safe:
            return False
    return True


cdef bint point_free(const Scene* s, Gather* g, const double* p) noexcept nogil:
    """Every obstacle's distance to p exceeds d_safe: clearance(p) > 0 with the same distances
    (point_dist), but only the obstacles whose inflated box holds p are measured, and the
    first one within d_safe ends the test (nearest() must find the minimum)."""
    cdef int j, q
    cdef double zero[MAXD]
    for j in range(s.dim):
        zero[j] = 0.0
    if s.ncells:
        begin(s, g, 1)
        take_segment(s, g, p, zero, 0.0, 1.0, 0.0, 0, 0)
        if not g.aborted:
            for q in range(g.count):
                j = g.ids[q]
                if boxes_overlap(s, j, p, p) and point_dist(s, j, p) <= s.safe:
                    return False
            return True
    for j in range(s.m):
        if boxes_overlap(s, j, p, p) and point_dist(s, j, p) <= s.safe:
            return False
    return True


cdef double segment_min(const Scene* s, Gather* g, const double* a, const double* b) noexcept nogil:
    """Exact min over obstacles of the segment's distance (INFINITY with none).

    With the grid: the distance from a bounds the answer, so only obstacles whose
    inflated box comes within (that bound - d_safe) of the segment can do better."""
    cdef double u[MAXD]
    cdef double best = INFINITY, reach
    cdef int i, j, q
    for i in range(s.dim):
        u[i] = b[i] - a[i]
    if s.ncells and s.m:
        reach = max(nearest(s, g, a) - s.safe, 0.0)
        begin(s, g, 4)
        take_segment(s, g, a, u, 0.0, 1.0, reach, 0, 0)
        if not g.aborted:
            for q in range(g.count):
                best = min(best, segment_dist(s, g.ids[q], a, b, u))
            return best
    for j in range(s.m):
        best = min(best, segment_dist(s, j, a, b, u))
    return best


cdef double inhibition(const Scene* s, Gather* g, const double* p, double band,
                       double* clearance) noexcept nogil:
    """sum_j max(0, band - c_j), c_j = distance_j - d_safe; also sets *clearance = min_j c_j.

    Only obstacles with c_j < band add to the sum; their inflated boxes come within
    max(band, 0) of p. If none of them is the nearest, rings find it."""
    cdef double zero[MAXD]
    cdef double dj, best = INFINITY, total = 0.0, reach = max(band, 0.0)
    cdef int i, j, q
    if s.ncells:
        for i in range(s.dim):
            zero[i] = 0.0
        begin(s, g, 1)
        take_segment(s, g, p, zero, 0.0, 0.0, reach, 0, 0)
        if not g.aborted:
            for q in range(g.count):
                dj = point_dist(s, g.ids[q], p)
                best = min(best, dj)
                total += max(band - (dj - s.safe), 0.0)
            if not (best <= reach + s.safe):  # an unseen obstacle may still be nearer
                best = nearest(s, g, p)
            clearance[0] = best - s.safe
            return total
    for j in range(s.m):
        dj = point_dist(s, j, p)
        best = min(best, dj)
        total += max(band - (dj - s.safe), 0.0)
    clearance[0] = best - s.safe
    return total


# --------------------------------------------------------------------------
# Batch loops: one row of the (N, d) inputs at a time, copied into a
# contiguous buffer (inputs may be strided views).

cdef inline void row(const double[:, :] x, Py_ssize_t r, double* out, int d) noexcept nogil:
    cdef int i
    for i in range(d):
        out[i] = x[r, i]


cdef void batch_segments_free(const Scene* s, Gather* g, const double[:, :] a, const double[:, :] b,
                              unsigned char* out) noexcept nogil:
    cdef double pa[MAXD]
    cdef double pb[MAXD]
    cdef Py_ssize_t r
    for r in range(a.shape[0]):
        row(a, r, pa, s.dim)
        row(b, r, pb, s.dim)
        out[r] = segment_free(s, g, pa, pb)


cdef void batch_points_free(const Scene* s, Gather* g, const double[:, :] p, unsigned char* out) noexcept nogil:
    cdef double pp[MAXD]
    cdef Py_ssize_t r
    for r in range(p.shape[0]):
        row(p, r, pp, s.dim)
        out[r] = point_free(s, g, pp)


cdef int64_t first_at_least(const double* x, int64_t n, double v) noexcept nogil:
    """The first index k of the increasing x[0..n) with x[k] >= v (n when there is none)."""
    cdef int64_t lo = 0, hi = n, mid
    while lo < hi:
        mid = (lo + hi) // 2
        if x[mid] >= v:
            hi = mid
        else:
            lo = mid + 1
    return lo


cdef void lattice_free(const Scene* s, const double* coords, const int64_t* n, unsigned char* out) noexcept nogil:
    """out[cell] = 0 for the lattice points (coordinates increasing along each axis, all axes
    concatenated in coords, last axis fastest in out) within d_safe of an obstacle. Obstacle
    by obstacle, over the points inside its inflated box only: the same point_dist <= d_safe
    as point_free, each point measured only against the obstacles whose box holds it. The
    squares of the leading axes are summed once per row of the box, in point_sphere's and
    point_box's order, and the row's points add the last axis's square (the same sums as
    point_dist; measured point by point, the odometer's index arithmetic cost about half of
    clutter-3d-350's 1.2 ms)."""
    cdef int64_t lo[MAXD]
    cdef int64_t hi[MAXD]
    cdef int64_t idx[MAXD]
    cdef int64_t stride[MAXD]
    cdef const double* axis[MAXD]
    cdef int64_t cell, k, off = 0
    cdef int i, j, d = s.dim, last = s.dim - 1
    cdef bint empty, sphere
    cdef double lead, diff, x, r = 0.0
    cdef const double* c = s.centers
    cdef const double* blo = s.lowers
    cdef const double* bhi = s.uppers
    for i in range(d):
        axis[i] = coords + off
        off += n[i]
    stride[d - 1] = 1
    for i in range(d - 2, -1, -1):
        stride[i] = stride[i + 1] * n[i + 1]
    for j in range(s.m):
        empty = False
        for i in range(d):
            lo[i] = first_at_least(axis[i], n[i], s.olo[j * d + i])
            hi[i] = first_at_least(axis[i], n[i], s.ohi[j * d + i])
            if hi[i] < n[i] and axis[i][hi[i]] <= s.ohi[j * d + i]:
                hi[i] += 1  # coordinates equal to the box's upper face are inside it
            hi[i] -= 1
            if lo[i] > hi[i]:
                empty = True
            idx[i] = lo[i]
        sphere = j < s.ns
        if sphere:
            c = s.centers + j * d
            r = s.radii[j]
        else:
            blo = s.lowers + (j - s.ns) * d
            bhi = s.uppers + (j - s.ns) * d
        while not empty:
            cell = 0
            lead = 0.0
            for i in range(last):
                cell += idx[i] * stride[i]
                x = axis[i][idx[i]]
                diff = x - c[i] if sphere else max(max(blo[i] - x, x - bhi[i]), 0.0)
                lead += diff * diff
            for k in range(lo[last], hi[last] + 1):
                if out[cell + k]:
                    x = axis[last][k]
                    if sphere:
                        diff = x - c[last]
                        if max(sqrt(lead + diff * diff) - r, 0.0) <= s.safe:
                            out[cell + k] = 0
                    else:
                        diff = max(max(blo[last] - x, x - bhi[last]), 0.0)
                        if sqrt(lead + diff * diff) <= s.safe:
                            out[cell + k] = 0
            i = last - 1  # the next row: the leading axes' odometer
            while i >= 0:
                idx[i] += 1
                if idx[i] <= hi[i]:
                    break
                idx[i] = lo[i]
                i -= 1
            empty = i < 0


cdef void batch_segment_clearance(const Scene* s, Gather* g, const double[:, :] a, const double[:, :] b,
                                  double[::1] out) noexcept nogil:
    cdef double pa[MAXD]
    cdef double pb[MAXD]
    cdef Py_ssize_t r
    for r in range(a.shape[0]):
        row(a, r, pa, s.dim)
        row(b, r, pb, s.dim)
        out[r] = segment_min(s, g, pa, pb) - s.safe


cdef void batch_clearance(const Scene* s, Gather* g, const double[:, :] p, double[::1] out) noexcept nogil:
    cdef double pp[MAXD]
    cdef Py_ssize_t r
    for r in range(p.shape[0]):
        row(p, r, pp, s.dim)
        out[r] = nearest(s, g, pp) - s.safe


cdef void batch_inhibition(const Scene* s, Gather* g, const double[:, :] p, double band,
                           double[::1] clearance, double[::1] out) noexcept nogil:
    cdef double pp[MAXD]
    cdef Py_ssize_t r
    for r in range(p.shape[0]):
        row(p, r, pp, s.dim)
        out[r] = inhibition(s, g, pp, band, &clearance[r])


cdef void batch_distances(const Scene* s, const double[:, :] p, double[:, ::1] out) noexcept nogil:
    cdef double pp[MAXD]
    cdef Py_ssize_t r
    cdef int j
    for r in range(p.shape[0]):
        row(p, r, pp, s.dim)
        for j in range(s.m):
            out[r, j] = point_dist(s, j, pp)


# --------------------------------------------------------------------------
# Building the grid.

def grid_layout(olo, ohi):
    """Origin, cell size and cells per axis of the grid over inflated boxes olo, ohi (M, d).

    The cell starts at the mean side of an inflated box (an average obstacle spans
    about one cell per axis) and grows until the grid fits its budget. Everything
    is relative to the scene: a map in millimetres gets the grid it gets in metres."""
    m, d = olo.shape
    origin = olo.min(axis=0)
    extent = ohi.max(axis=0) - origin
    budget = min(MAX_CELLS, CELLS_PER_OBSTACLE * m)
    h = float(np.mean(ohi - olo))
    if not h > 0.0:  # point obstacles beyond the 1e-9 slack's resolution
        h = float(extent.max()) / budget ** (1.0 / d) or 1.0
    while True:
        n = np.maximum(np.ceil(extent / h), 1.0)
        excess = float(np.log(n).sum()) - float(np.log(budget))
        if excess <= 0.0:
            return origin, h, n.astype(np.int64)
        h *= max(1.01, float(np.exp(excess / d)))


cdef int set_layout(Scene* s, origin, double h, n) except -1:
    cdef int i
    s.h = h
    s.inv_h = 1.0 / h
    s.ncells = 1
    for i in range(s.dim - 1, -1, -1):
        s.n[i] = int(n[i])
        s.origin[i] = float(origin[i])
        s.stride[i] = s.ncells
        s.ncells *= s.n[i]
    for i in range(s.dim):
        # Rounding in cell_of and in the slab ends is ~1e-16 of these magnitudes.
        s.slack[i] = 1e-9 * (h + abs(s.origin[i]) + s.n[i] * h)
    return 0


cdef void obstacle_cells(const Scene* s, int j, int* lo, int* hi) noexcept nogil:
    cdef int i, d = s.dim
    for i in range(d):
        lo[i] = cell_of(s, i, s.olo[j * d + i])
        hi[i] = cell_of(s, i, s.ohi[j * d + i])


cdef int64_t count_entries(const Scene* s) noexcept nogil:
    cdef int lo[MAXD]
    cdef int hi[MAXD]
    cdef int64_t total = 0, cells
    cdef int i, j
    for j in range(s.m):
        obstacle_cells(s, j, lo, hi)
        cells = 1
        for i in range(s.dim):
            cells *= hi[i] - lo[i] + 1
        total += cells
    return total


cdef void fill_buckets(const Scene* s, int64_t* start, int64_t* cursor, int32_t* items) noexcept nogil:
    """CSR buckets: start[c]..start[c + 1] index the obstacles in cell c, in id order."""
    cdef int lo[MAXD]
    cdef int hi[MAXD]
    cdef int idx[MAXD]
    cdef int i, j, fill
    cdef int64_t c
    for fill in range(2):  # count per cell, then place
        for j in range(s.m):
            obstacle_cells(s, j, lo, hi)
            for i in range(s.dim):
                idx[i] = lo[i]
            while True:
                c = flat(s, idx)
                if fill:
                    items[cursor[c]] = j
                    cursor[c] += 1
                else:
                    start[c + 1] += 1
                if not advance(idx, lo, hi, s.dim):
                    break
        if not fill:
            for c in range(s.ncells):
                start[c + 1] += start[c]
                cursor[c] = start[c]


cdef const double* data_of(const double[::1] v):
    return &v[0] if v.shape[0] else NULL


cdef class Kernels:
    """The compiled queries for one obstacle set (immutable once built).

    Takes the arrays geometry.ObstacleSet builds, including its inflated
    bounding boxes (sphere_lo, ...), so the pre-filter compares the same numbers.
    ``index``: build the bucket grid."""

    cdef Scene s
    cdef object _keep        # the arrays the Scene points into
    cdef uint32_t* _mark     # shared stamp buffers for grid queries
    cdef int32_t* _ids
    cdef uint32_t _cur
    cdef bint _busy
    cdef readonly object grid_shape  # cells per axis of the bucket grid, None without one
    cdef readonly int64_t grid_entries  # obstacle ids in its buckets (0 without one)

    def __init__(self, centers, radii, lowers, uppers, sphere_lo, sphere_hi, box_lo, box_hi,
                 double safe_distance, bint index):
        cdef int d = np.shape(centers)[1]
        if not 1 <= d <= MAXD:
            raise ValueError(f"compiled kernels take dimensions 1..{MAXD}, not {d}")
        as_flat = lambda x: np.ascontiguousarray(x, dtype=np.float64).reshape(-1)
        arrays = [as_flat(x) for x in (centers, radii, lowers, uppers)]
        olo = np.concatenate([np.reshape(sphere_lo, (-1, d)), np.reshape(box_lo, (-1, d))]).astype(np.float64)
        ohi = np.concatenate([np.reshape(sphere_hi, (-1, d)), np.reshape(box_hi, (-1, d))]).astype(np.float64)
        arrays += [as_flat(olo), as_flat(ohi)]
        self.s.dim = d
        self.s.ns = arrays[1].shape[0]
        self.s.nb = arrays[2].shape[0] // d
        self.s.m = self.s.ns + self.s.nb
        self.s.safe = safe_distance
        self.s.centers = data_of(arrays[0])
        self.s.radii = data_of(arrays[1])
        self.s.lowers = data_of(arrays[2])
        self.s.uppers = data_of(arrays[3])
        self.s.olo = data_of(arrays[4])
        self.s.ohi = data_of(arrays[5])
        self.s.ncells = 0
        self.grid_shape = None
        if index and self.s.m:
            arrays += self._build_grid(olo, ohi)
        self._keep = arrays

    def _build_grid(self, olo, ohi):
        cdef int64_t[::1] start, cursor
        cdef int32_t[::1] items
        origin, h, n = grid_layout(olo, ohi)
        while True:
            set_layout(&self.s, origin, h, n)
            if count_entries(&self.s) <= ENTRIES_PER_OBSTACLE * <int64_t>self.s.m or self.s.ncells == 1:
                break
            # Big obstacles span many cells: coarser cells bound the memory.
            h *= 1.5
            n = np.maximum(np.ceil((ohi.max(axis=0) - origin) / h), 1.0).astype(np.int64)
        start_arr = np.zeros(self.s.ncells + 1, dtype=np.int64)
        cursor_arr = np.zeros(self.s.ncells, dtype=np.int64)
        items_arr = np.empty(count_entries(&self.s), dtype=np.int32)
        start, cursor, items = start_arr, cursor_arr, items_arr
        fill_buckets(&self.s, &start[0], &cursor[0], &items[0])
        self.s.start = &start[0]
        self.s.items = &items[0]
        self._mark = <uint32_t*>calloc(self.s.m, sizeof(uint32_t))
        self._ids = <int32_t*>malloc(self.s.m * sizeof(int32_t))
        if self._mark == NULL or self._ids == NULL:
            raise MemoryError()
        self.grid_shape = tuple(int(x) for x in n)
        self.grid_entries = items_arr.shape[0]
        return [start_arr, items_arr]

    @property
    def dim(self):
        return self.s.dim

    def __dealloc__(self):
        free(self._mark)
        free(self._ids)

    cdef int acquire(self, Gather* g) except -1:
        """Stamp buffers for one call: the shared ones, or private ones while another
        thread is inside a query on this set (batch queries run without the GIL)."""
        g.count = 0
        g.aborted = False
        g.owned = False
        g.mark = NULL
        g.ids = NULL
        if self.s.ncells == 0:
            return 0
        if not self._busy:
            self._busy = True
            g.mark = self._mark
            g.ids = self._ids
            g.cur = self._cur
            return 0
        g.owned = True
        g.cur = 0
        g.mark = <uint32_t*>calloc(self.s.m, sizeof(uint32_t))
        g.ids = <int32_t*>malloc(self.s.m * sizeof(int32_t))
        if g.mark == NULL or g.ids == NULL:
            self.release(g)
            raise MemoryError()
        return 0

    cdef void release(self, Gather* g):
        if g.owned:
            free(g.mark)
            free(g.ids)
        elif g.mark != NULL:
            self._cur = g.cur
            self._busy = False

    cdef bint heavy(self, Py_ssize_t n):
        """Worth releasing the GIL: about n x (obstacles per query) tests."""
        cdef int64_t per_query = min(<int64_t>self.s.m, 64) if self.s.ncells else self.s.m
        return n * per_query >= RELEASE_GIL_WORK

    cdef check(self, const double[:, :] x):
        if x.shape[1] != self.s.dim:
            raise ValueError(f"expected points of dimension {self.s.dim}, got shape {(x.shape[0], x.shape[1])}")

    def segments_free(self, const double[:, :] a, const double[:, :] b):
        """True where segment a[i] -> b[i] keeps every obstacle's distance > d_safe, (N,)."""
        cdef Gather g
        self.check(a)
        self.check(b)
        if a.shape[0] != b.shape[0]:
            raise ValueError("a and b must have the same shape")
        out = np.empty(a.shape[0], dtype=np.bool_)
        cdef Py_buffer o  # raw bytes: a typed memoryview does not take numpy's bool format
        PyObject_GetBuffer(out, &o, PyBUF_WRITABLE)
        self.acquire(&g)
        try:
            if self.heavy(a.shape[0]):
                with nogil:
                    batch_segments_free(&self.s, &g, a, b, <unsigned char*>o.buf)
            else:
                batch_segments_free(&self.s, &g, a, b, <unsigned char*>o.buf)
        finally:
            self.release(&g)
            PyBuffer_Release(&o)
        return out

    def points_free(self, const double[:, :] points):
        """clearance(points) > 0, (N,): the same comparisons, without the exact minimum."""
        cdef Gather g
        self.check(points)
        out = np.empty(points.shape[0], dtype=np.bool_)
        cdef Py_buffer o  # raw bytes: a typed memoryview does not take numpy's bool format
        PyObject_GetBuffer(out, &o, PyBUF_WRITABLE)
        self.acquire(&g)
        try:
            if self.heavy(points.shape[0]):
                with nogil:
                    batch_points_free(&self.s, &g, points, <unsigned char*>o.buf)
            else:
                batch_points_free(&self.s, &g, points, <unsigned char*>o.buf)
        finally:
            self.release(&g)
            PyBuffer_Release(&o)
        return out

    def lattice_free(self, axes):
        """points_free of every point of the lattice whose coordinates on axis i are axes[i]
        (increasing): a bool array of shape (len(axes[0]), ...), each obstacle tested on the
        lattice points inside its inflated box only."""
        cdef int i, d = self.s.dim
        if len(axes) != d:
            raise ValueError(f"expected {d} axes, got {len(axes)}")
        arrays = [np.ascontiguousarray(a, dtype=np.float64).reshape(-1) for a in axes]
        for a in arrays:
            if a.size and not np.all(np.diff(a) > 0):
                raise ValueError("lattice_free: the coordinates of each axis must increase")
        shape = tuple(a.size for a in arrays)
        out = np.ones(shape, dtype=np.bool_)
        if out.size == 0 or self.s.m == 0:
            return out
        cdef double[::1] coords = np.concatenate(arrays)
        cdef int64_t[::1] counts = np.asarray(shape, dtype=np.int64)
        cdef Py_buffer o
        PyObject_GetBuffer(out, &o, PyBUF_WRITABLE)
        try:
            with nogil:
                lattice_free(&self.s, &coords[0], &counts[0], <unsigned char*>o.buf)
        finally:
            PyBuffer_Release(&o)
        return out

    def segment_clearance(self, const double[:, :] a, const double[:, :] b):
        """Exact min over each segment of the clearance, (N,)."""
        cdef Gather g
        self.check(a)
        self.check(b)
        if a.shape[0] != b.shape[0]:
            raise ValueError("a and b must have the same shape")
        out = np.empty(a.shape[0])
        cdef double[::1] o = out
        self.acquire(&g)
        try:
            if self.heavy(a.shape[0]):
                with nogil:
                    batch_segment_clearance(&self.s, &g, a, b, o)
            else:
                batch_segment_clearance(&self.s, &g, a, b, o)
        finally:
            self.release(&g)
        return out

    def clearance(self, const double[:, :] points):
        """min_j distance_j - d_safe, (N,); +inf with no obstacle."""
        cdef Gather g
        self.check(points)
        out = np.empty(points.shape[0])
        cdef double[::1] o = out
        self.acquire(&g)
        try:
            if self.heavy(points.shape[0]):
                with nogil:
                    batch_clearance(&self.s, &g, points, o)
            else:
                batch_clearance(&self.s, &g, points, o)
        finally:
            self.release(&g)
        return out

    def clearance_and_inhibition(self, const double[:, :] points, double band):
        """(min_j c_j, sum_j max(0, band - c_j)), each (N,), with c_j = distance_j - d_safe."""
        cdef Gather g
        self.check(points)
        clearance = np.empty(points.shape[0])
        out = np.empty(points.shape[0])
        cdef double[::1] c = clearance
        cdef double[::1] o = out
        self.acquire(&g)
        try:
            if self.heavy(points.shape[0]):
                with nogil:
                    batch_inhibition(&self.s, &g, points, band, c, o)
            else:
                batch_inhibition(&self.s, &g, points, band, c, o)
        finally:
            self.release(&g)
        return clearance, out

    def distances(self, const double[:, :] points):
        """Distances (N, M) to each obstacle, spheres first (dense by definition)."""
        self.check(points)
        out = np.empty((points.shape[0], self.s.m))
        cdef double[:, ::1] o = out
        if points.shape[0] * <int64_t>self.s.m >= RELEASE_GIL_WORK:
            with nogil:
                batch_distances(&self.s, points, o)
        else:
            batch_distances(&self.s, points, o)
        return out
include "_planner_loops.pxi"
include "_postprocess_loops.pxi"
include "_occupancy_loops.pxi"
