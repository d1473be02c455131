# Included by _geometry_kernels.pyx after _planner_loops.pxi (it uses MotionLoop and
# distance from there).
#
# IRPA's post-processing (ptm_drake/postprocess.py, the reference) and the greedy sensor
# deployment (ptm_drake/sensors.py) without the interpreter:
#
# * refine_densify: postprocess._densify_with_vertices, the same operations in the same order.
# * refine_links: one refinement round after the coverage query: backtracking, dead zones,
#   cut corners, collinear points and the round's final segment check, for an
#   ObstacleMotionValidator on compiled kernels (a MotionLoop). The same path as the
#   reference with fewer segment tests: a farthest valid link is searched farthest first and
#   the search stops at the first valid one (the reference asks all of them in one batch),
#   the round's final check skips the segments this round already asked about and stops at
#   the first rejected one. Every segment tested is counted (MotionLoop.checks).
# * greedy_cover: sensors.deploy_greedy's gains and greedy loop on exact integer counts
#   (row prefix sums for the initial gains, second-difference rows for each sensor's update,
#   instead of FFT convolutions; the reference's rounded convolutions are these integers).

from libc.math cimport ceil


def refine_densify(const double[:, ::1] path, double spacing):
    """(dense, vertex_idx) of postprocess._densify_with_vertices: points at most
    ``spacing`` apart on every segment; vertex_idx[k] is path[k]'s index in dense."""
    cdef Py_ssize_t n = path.shape[0], k, j, total = 0, cnt
    cdef int d = path.shape[1], i
    cdef double q, t
    if d > MAXD or n < 2:
        raise ValueError("refine_densify: shapes")
    counts_arr = np.empty(n - 1, dtype=np.int64)
    cdef int64_t[::1] counts = counts_arr
    for k in range(n - 1):
        q = ceil(distance(&path[k, 0], &path[k + 1, 0], d) / spacing)
        if not (q < 1e12):
            raise ValueError(f"refine_densify: a segment of {q} points")
        cnt = <Py_ssize_t>q
        counts[k] = cnt if cnt > 1 else 1
        total += counts[k]
    dense_arr = np.empty((total + 1, d))
    vertex_arr = np.empty(n, dtype=np.int64)
    cdef double[:, ::1] dense = dense_arr
    cdef int64_t[::1] vertex = vertex_arr
    for i in range(d):
        dense[0, i] = path[0, i]
    vertex[0] = 0
    total = 0
    for k in range(n - 1):
        for j in range(1, counts[k] + 1):
            t = <double>j / <double>counts[k]
            for i in range(d):
                dense[total + j, i] = path[k, i] + t * (path[k + 1, i] - path[k, i])
        total += counts[k]
        vertex[k + 1] = total
    return dense_arr, vertex_arr


cdef inline void copy_point(double* dst, const double* src, int d) noexcept:
    cdef int i
    for i in range(d):
        dst[i] = src[i]


cdef Py_ssize_t farthest_link(MotionLoop loop, const double[:, ::1] p, Py_ssize_t i, Py_ssize_t lo,
                              Py_ssize_t hi) noexcept:
    """The largest j in [lo, hi] whose link p[i] -> p[j] is free, or -1."""
    cdef Py_ssize_t j = hi
    while j >= lo:
        if loop.free(&p[i, 0], &p[j, 0]):
            return j
        j -= 1
    return -1


cdef Py_ssize_t backtrack(MotionLoop loop, const double[:, ::1] p, const unsigned char[::1] marked,
                          const int64_t[::1] vertex, int64_t[::1] keep, unsigned char[::1] linked) noexcept:
    """postprocess._backtrack_indices with vertex_idx (the two-stage search): the kept
    indices in ``keep``; linked[t] when the segment keep[t-1] -> keep[t] is a free link."""
    cdef Py_ssize_t n = p.shape[0], nv = vertex.shape[0], i = 0, m = 1, c0 = 0, k, best, h
    keep[0] = 0
    linked[0] = False
    while i < n - 1:
        linked[m] = False
        if not marked[i]:
            i += 1
        else:
            while c0 < nv and vertex[c0] <= i:
                c0 += 1
            # The farthest free corner, then the farthest free point before the next corner.
            k = -1
            for h in range(nv - 1, c0 - 1, -1):
                if loop.free(&p[i, 0], &p[vertex[h], 0]):
                    k = h
                    break
            if k < 0:
                i += 1  # the next waypoint is always reachable on a valid path
            else:
                best = vertex[k]
                if k + 1 < nv:
                    h = farthest_link(loop, p, i, best + 1, vertex[k + 1] - 1)
                    if h >= 0:
                        best = h
                i = best
                linked[m] = True
        keep[m] = i
        m += 1
    return m


cdef Py_ssize_t drop_dead_zones(MotionLoop loop, double[:, ::1] p, unsigned char[::1] seen,
                                unsigned char[::1] linked, Py_ssize_t m, int d) noexcept:
    """postprocess._dead_zone_indices in place on the first m points: each maximal run of
    unseen interior points goes when the link around it is free. The new count."""
    cdef Py_ssize_t j = 0, w = 0, s, e
    cdef bint joined = False
    while j < m:
        if 0 < j < m - 1 and not seen[j]:
            s = e = j
            while e + 1 < m - 1 and not seen[e + 1]:
                e += 1
            if loop.free(&p[s - 1, 0], &p[e + 1, 0]):
                j = e + 1
                joined = True
                continue
            while j <= e:  # the run stays as it was
                copy_point(&p[w, 0], &p[j, 0], d)
                seen[w] = seen[j]
                linked[w] = linked[j]
                w += 1
                j += 1
            continue
        copy_point(&p[w, 0], &p[j, 0], d)
        seen[w] = seen[j]
        linked[w] = True if joined else linked[j]
        joined = False
        w += 1
        j += 1
    return w


cdef Py_ssize_t cut_corners(MotionLoop loop, const double[:, ::1] p, const unsigned char[::1] seen,
                            const unsigned char[::1] linked, Py_ssize_t m, const double[::1] fractions,
                            double[:, ::1] out, unsigned char[::1] out_linked, int d) noexcept:
    """postprocess.cut_corners of the first m points into ``out``: a seen interior corner
    becomes u, w on its edges at the largest fraction whose link u -> w is free. The count."""
    cdef Py_ssize_t j, w = 0, f
    cdef int i
    cdef double fr
    cdef bint cut, prev_cut = False
    if m < 3:
        for j in range(m):
            copy_point(&out[j, 0], &p[j, 0], d)
            out_linked[j] = linked[j]
        return m
    for j in range(m):
        cut = False
        if 0 < j < m - 1 and seen[j]:
            for f in range(fractions.shape[0]):
                fr = fractions[f]
                for i in range(d):
                    out[w, i] = p[j, i] + fr * (p[j - 1, i] - p[j, i])
                    out[w + 1, i] = p[j, i] + fr * (p[j + 1, i] - p[j, i])
                if loop.free(&out[w, 0], &out[w + 1, 0]):
                    cut = True
                    break
        if cut:
            out_linked[w] = False
            out_linked[w + 1] = True
            w += 2
        else:
            copy_point(&out[w, 0], &p[j, 0], d)
            out_linked[w] = linked[j] and not prev_cut
            w += 1
        prev_cut = cut
    return w


cdef Py_ssize_t drop_collinear(MotionLoop loop, const double[:, ::1] p, const unsigned char[::1] linked,
                               Py_ssize_t m, double eps, double[:, ::1] out, unsigned char[::1] out_linked,
                               int64_t[::1] keep, int d) noexcept:
    """postprocess._drop_collinear of the first m points into ``out``: interior points on
    the segment between the last kept point and the next are dropped, and restored where
    the merged link is not free. The count."""
    cdef Py_ssize_t j, nk = 1, w = 0, t, a, b
    if m < 3:
        for j in range(m):
            copy_point(&out[j, 0], &p[j, 0], d)
            out_linked[j] = linked[j]
        return m
    keep[0] = 0
    for j in range(1, m - 1):
        if distance(&p[keep[nk - 1], 0], &p[j, 0], d) + distance(&p[j, 0], &p[j + 1, 0], d) \
                - distance(&p[keep[nk - 1], 0], &p[j + 1, 0], d) > eps:
            keep[nk] = j
            nk += 1
    keep[nk] = m - 1
    nk += 1
    copy_point(&out[0, 0], &p[0, 0], d)
    out_linked[0] = linked[0]
    w = 1
    for t in range(1, nk):
        a, b = keep[t - 1], keep[t]
        if b - a > 1:
            if loop.free(&p[a, 0], &p[b, 0]):
                copy_point(&out[w, 0], &p[b, 0], d)
                out_linked[w] = True
                w += 1
                continue
            a += 1
        else:
            a = b
        for j in range(a, b + 1):
            copy_point(&out[w, 0], &p[j, 0], d)
            out_linked[w] = linked[j]
            w += 1
    return w


def refine_links(MotionLoop loop, const double[:, ::1] dense, const unsigned char[::1] seen,
                 const int64_t[::1] vertex_idx, bint backtracking, bint dead_zones, double eps,
                 const double[::1] fractions):
    """One round of postprocess.refine after the coverage query ``seen`` of the resampled
    path ``dense`` (with its corners ``vertex_idx``): the round's path, or None when one of
    its segments is not free (the round is dropped). The segment tests are counted in
    ``loop.checks``."""
    cdef Py_ssize_t n = dense.shape[0], m, j
    cdef int d = dense.shape[1]
    if d != loop.dim or seen.shape[0] != n or n < 2:
        raise ValueError("refine_links: shapes")
    keep_arr = np.empty(2 * n, dtype=np.int64)
    p_arr = np.empty((n, d))
    q_arr = np.empty((2 * n, d))
    flags = np.empty((4, 2 * n), dtype=np.uint8)
    cdef int64_t[::1] keep = keep_arr
    cdef double[:, ::1] p = p_arr
    cdef double[:, ::1] q = q_arr
    cdef unsigned char[::1] s = flags[0]
    cdef unsigned char[::1] lp = flags[1]
    cdef unsigned char[::1] lq = flags[2]
    cdef unsigned char[::1] lr = flags[3]
    cdef double[:, ::1] out
    loop.enter()
    try:
        if backtracking:
            m = backtrack(loop, dense, seen, vertex_idx, keep, lp)
        else:
            m = n
            for j in range(n):
                keep[j] = j
                lp[j] = False
        for j in range(m):
            copy_point(&p[j, 0], &dense[keep[j], 0], d)
            s[j] = seen[keep[j]]
        if dead_zones:
            m = drop_dead_zones(loop, p, s, lp, m, d)
        if backtracking:
            m = cut_corners(loop, p, s, lp, m, fractions, q, lq, d)
        else:
            q[:m] = p[:m]
            lq[:m] = lp[:m]
        out_arr = np.empty((m, d))
        out = out_arr
        m = drop_collinear(loop, q, lq, m, eps, out, lr, keep, d)
        for j in range(1, m):
            if not lr[j] and not loop.free(&out[j - 1, 0], &out[j, 0]):
                return None
    finally:
        loop.leave()
    return out_arr[:m]


def covered_points(positions, radii, points):
    """SensorField.covered for many points: out[k] when some |points[k] - p_j|^2 <= r_j^2
    (within_any's order of operations, which is numpy's)."""
    cdef const double[:, ::1] pos = np.ascontiguousarray(positions, dtype=np.float64)
    cdef const double[::1] rad = np.ascontiguousarray(radii, dtype=np.float64)
    cdef const double[:, ::1] pts = np.ascontiguousarray(points, dtype=np.float64)
    cdef int i, d = pos.shape[1]
    cdef Py_ssize_t j, k, n = pts.shape[0], m = pos.shape[0]
    cdef double s, t
    cdef const double* x
    cdef const double* c
    if d > MAXD or pts.shape[1] != d or rad.shape[0] != m:
        raise ValueError("covered_points: shapes")
    r2_arr = np.empty(m)
    cdef double[::1] r2 = r2_arr
    for j in range(m):
        r2[j] = rad[j] * rad[j]
    out_arr = np.zeros(n, dtype=np.bool_)
    cdef unsigned char[::1] out = out_arr.view(np.uint8)
    if m == 0:
        return out_arr
    for k in range(n):
        x = &pts[k, 0]
        for j in range(m):
            c = &pos[j, 0]
            s = 0.0
            for i in range(d):
                t = x[i] - c[i]
                s += t * t
            if s <= r2[j]:
                out[k] = True
                break
    return out_arr


_cover_workspaces = []
"""Spare workspaces of greedy_cover (int64 buffers): scratch memory only, every call
initialises what it reads and computes its deployment anew. A call takes one and gives it
back, so repeated deployments work in memory the process has touched already: the 2.3 MB of
a 45^3 padded grid, fresh, were ~400 page faults, ~1.3 ms of CPU on the bench machine (more
than the initial gains)."""
_COVER_WORKSPACES_KEPT = 2
_COVER_WORKSPACE_WORDS = 1 << 21
"""Workspaces up to 16 MiB are kept (the automatic 3D grid's largest, 64^3 cells with a disc
of 5 cells, padded, needs ~8.4 MB); a larger grid allocates its own each time."""


def greedy_cover(const unsigned char[::1] free_cells, tuple padded, tuple half, const int64_t[::1] span_rows,
                 const int64_t[::1] span_widths, Py_ssize_t count, should_stop=None):
    """sensors.deploy_greedy's choice of cells, as flat indices into the padded grid
    (``padded`` cells per axis, 2 or 3 axes, ``half`` the disc's half width per axis, the
    grid's free cells ``free_cells`` with at least ``half`` empty cells around them). The disc
    is the union of the spans: row r + span_rows[s], columns x - span_widths[s] .. x +
    span_widths[s]. None when ``should_stop()`` said stop (asked between sensors)."""
    if len(padded) not in (2, 3):
        raise ValueError("greedy_cover: shapes")
    cdef Py_ssize_t row_len = padded[len(padded) - 1], n_rows = 1, k
    for k in range(len(padded) - 1):
        n_rows *= <Py_ssize_t>padded[k]
    words = _cover_words(n_rows, row_len)
    try:
        workspace = _cover_workspaces.pop()  # one call under the GIL: no other thread gets it too
    except IndexError:
        workspace = None
    if workspace is None or workspace.shape[0] < words:
        workspace = np.empty(words, dtype=np.int64)
    try:
        return _greedy_cover(free_cells, padded, half, span_rows, span_widths, count, should_stop, workspace)
    finally:
        if workspace.shape[0] <= _COVER_WORKSPACE_WORDS and len(_cover_workspaces) < _COVER_WORKSPACES_KEPT:
            _cover_workspaces.append(workspace)


cdef Py_ssize_t _cover_words(Py_ssize_t n_rows, Py_ssize_t row_len) noexcept:
    """int64 words of greedy_cover's arrays (in the order _cover_arrays carves them)."""
    cdef Py_ssize_t n = n_rows * row_len
    return n + n_rows * (row_len + 2) + n_rows + (n_rows * (row_len + 1) + 1) // 2 + (n + 7) // 8


def _cover_arrays(workspace, Py_ssize_t n_rows, Py_ssize_t row_len):
    """(score, steps, row_max, counts, uncovered) as views of ``workspace``."""
    cdef Py_ssize_t n = n_rows * row_len, at = 0, half_words = (n_rows * (row_len + 1) + 1) // 2
    out = []
    for words, dtype, size in ((n, np.int64, n), (n_rows * (row_len + 2), np.int64, n_rows * (row_len + 2)),
                               (n_rows, np.int64, n_rows), (half_words, np.int32, n_rows * (row_len + 1)),
                               ((n + 7) // 8, np.uint8, n)):
        out.append(workspace[at:at + words].view(dtype)[:size])
        at += words
    return out


cdef object _greedy_cover(const unsigned char[::1] free_cells, tuple padded, tuple half,
                          const int64_t[::1] span_rows, const int64_t[::1] span_widths, Py_ssize_t count,
                          should_stop, workspace):
    """greedy_cover in ``workspace`` (at least _cover_words int64 words)."""
    cdef int nd = len(padded)
    if nd not in (2, 3) or len(half) != nd or span_rows.shape[0] != span_widths.shape[0]:
        raise ValueError("greedy_cover: shapes")
    cdef Py_ssize_t row_len = padded[nd - 1], n_rows = 1, N, r, x, c, k, t, q, rq, xq, best_row, lo, hi
    cdef Py_ssize_t p1 = padded[1] if nd == 3 else 1, h0 = half[0], h1 = half[1] if nd == 3 else 0
    cdef Py_ssize_t xa, xb, hl = half[nd - 1], n_spans = span_rows.shape[0], n_disc = 0, i0, i1, r0, r1, a0, b0, a1, b1
    cdef int64_t unavailable = -(<int64_t>1 << 60), running, slope, left = 0
    for k in range(nd - 1):
        n_rows *= <Py_ssize_t>padded[k]
    N = n_rows * row_len
    if free_cells.shape[0] != N:
        raise ValueError("greedy_cover: free_cells size")
    for k in range(n_spans):
        n_disc += 2 * span_widths[k] + 1
    score_arr, steps_flat, row_max_arr, counts_flat, uncovered_arr = _cover_arrays(workspace, n_rows, row_len)
    steps_flat.fill(0)
    cdef unsigned char[::1] uncovered = uncovered_arr
    cdef int64_t[::1] score = score_arr
    cdef int64_t[:, ::1] steps = steps_flat.reshape(n_rows, row_len + 2)  # second-difference rows of the gains' updates
    cdef int64_t[::1] row_max = row_max_arr
    # The initial gains on 32-bit counts (a prefix sum is at most a row's length, a gain at
    # most the padded grid's cells, < 2^31 within MAX_GRID_CELLS): half the memory traffic
    # and twice the SIMD lanes of 64-bit ones, the same integers.
    cdef int32_t[:, ::1] counts = counts_flat.reshape(n_rows, row_len + 1)  # row prefix sums of the free cells
    for r in range(n_rows):
        counts[r, 0] = 0
        for x in range(row_len):
            counts[r, x + 1] = counts[r, x] + free_cells[r * row_len + x]
            uncovered[r * row_len + x] = free_cells[r * row_len + x]
        left += counts[r, row_len]
    # The gain of a free cell: the free cells in the disc around it, summed span by span, a
    # plane of the outer axis at a time into a plane buffer (it stays in the L1 cache), the
    # plane's inner rows as one run of memory as wide as the prefix rows, so the inner loop is
    # long enough to vectorise (the columns between the rows' inner cells get sums across
    # rows, which no cell reads); then the plane's free cells take their scores. Row by row,
    # every span into one output row, took 2.7 ms on clutter-3d-350's 45^3 padded grid; spans
    # outermost over the whole grid 1.99 -> 1.82 ms on 64-bit counts.
    cdef Py_ssize_t n0 = <Py_ssize_t>padded[0] - 2 * h0, n1 = p1 - 2 * h1, lo_x = hl, hi_x = row_len - hl
    cdef Py_ssize_t wide = row_len + 1, run = (n1 - 1) * wide + hi_x - lo_x, j, base, w_k, m
    plane_arr = np.empty(max(run, 1), dtype=np.int32)
    cdef int32_t[::1] plane = plane_arr
    cdef const int32_t* flat = &counts[0, 0]
    cdef const int32_t* ends
    cdef const int32_t* starts
    score_arr.fill(unavailable)
    row_max_arr.fill(unavailable)
    for i0 in range(h0, h0 + n0):
        base = (i0 * p1 + h1) * wide + lo_x
        plane_arr.fill(0)
        for k in range(n_spans):
            w_k = span_widths[k]
            ends = flat + base + span_rows[k] * wide + w_k + 1
            starts = flat + base + span_rows[k] * wide - w_k
            for j in range(run):
                plane[j] += ends[j] - starts[j]
        for m in range(n1):
            r = i0 * p1 + h1 + m
            for x in range(lo_x, hi_x):
                c = r * row_len + x
                if free_cells[c]:
                    score[c] = plane[m * wide + x - lo_x]
                    if score[c] > row_max[r]:
                        row_max[r] = score[c]
    chosen = []
    if n_disc == 1:  # a disc of one cell: every free cell gains 1, so they go in index order
        for c in range(N):
            if len(chosen) >= count:
                break
            if score[c] >= 0:
                chosen.append(c)
        return chosen
    while len(chosen) < count:
        if should_stop is not None and should_stop():
            return None
        if left == 0:  # every gain is 0: the lowest free indices left, in order
            for c in range(N):
                if len(chosen) >= count:
                    break
                if score[c] >= 0:
                    chosen.append(c)
            break
        best_row = 0
        for r in range(1, n_rows):
            if row_max[r] > row_max[best_row]:
                best_row = r
        c = best_row * row_len
        for x in range(1, row_len):
            if score[best_row * row_len + x] > score[c]:
                c = best_row * row_len + x
        if score[c] < 0:
            break  # every free cell has a sensor
        chosen.append(c)
        score[c] = unavailable
        r, x = c // row_len, c % row_len
        # The newly covered cells leave the gain of every cell whose disc holds them. A run
        # xa..xb of them in a row takes 1 from the cells xa - w .. xb + w of the row at each
        # span's offset: a box per span in the rows' first differences, which the run writes
        # as four entries of their second differences (it wrote two entries per cell and
        # span: in free space a sensor's 515 cells made 83k writes, their 81 runs make 26k).
        for k in range(n_spans):
            rq = r + span_rows[k]
            xq = x - span_widths[k]
            while xq <= x + span_widths[k]:
                if not uncovered[rq * row_len + xq]:
                    xq += 1
                    continue
                xa = xq
                while xq <= x + span_widths[k] and uncovered[rq * row_len + xq]:
                    uncovered[rq * row_len + xq] = False
                    xq += 1
                xb = xq - 1
                left -= xb - xa + 1
                for t in range(n_spans):
                    # -1 on xa - w .. xb - w and +1 on xa + w + 1 .. xb + w + 1 (first differences)
                    w_k = span_widths[t]
                    steps[rq + span_rows[t], xa - w_k] -= 1
                    steps[rq + span_rows[t], xb - w_k + 1] += 1
                    steps[rq + span_rows[t], xa + w_k + 1] += 1
                    steps[rq + span_rows[t], xb + w_k + 2] -= 1
        # Every changed score lies within twice the disc's half width of the sensor.
        i0, i1 = r // p1, r % p1
        a0, b0 = max(i0 - 2 * h0, 0), min(i0 + 2 * h0 + 1, <Py_ssize_t>padded[0])
        a1, b1 = max(i1 - 2 * h1, 0), min(i1 + 2 * h1 + 1, p1)
        lo, hi = max(x - 2 * hl, 0), min(x + 2 * hl + 2, row_len + 1)
        for r0 in range(a0, b0):
            for r1 in range(a1, b1):
                rq = r0 * p1 + r1
                slope = 0
                running = 0
                for xq in range(lo, hi + 1):
                    slope += steps[rq, xq]
                    steps[rq, xq] = 0
                    running += slope
                    if xq < row_len:
                        score[rq * row_len + xq] += running  # running: minus the newly covered cells
                row_max[rq] = unavailable
                for xq in range(row_len):
                    if score[rq * row_len + xq] > row_max[rq]:
                        row_max[rq] = score[rq * row_len + xq]
    return chosen
