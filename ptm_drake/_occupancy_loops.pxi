# Included by _geometry_kernels.pyx (its directives apply: no bounds checks, no wraparound).
#
# * window_min: the occupancy distance field's exact search over the cells around each point
#   (ptm_drake.occupancy.OccupancyDistanceField._window_min): the same distances and the same
#   argmin cell as its numpy route, visiting the window's offsets nearest first and stopping
#   once no later offset can come closer.


def window_min(const double[:, ::1] rel, const int64_t[::1] base, const int64_t[::1] radii,
               const unsigned char[::1] mask, const double[:, ::1] offs_lo, const int64_t[::1] offs_flat,
               const double[::1] offs_lb2, const int64_t[::1] count_for_radius, double h):
    """(distance (n,), offset index (n,)): for each point, its position ``rel[i]`` inside its cell
    ([0, h)^d) and the cell's flat index ``base[i]`` in the padded ``mask``, the least distance
    to a marked cell among the first ``count_for_radius[radii[i]]`` offsets (``offs_lo``: box
    lower corners relative to the point's cell, ``offs_flat``: flat offsets in the mask, sorted
    by ``offs_lb2``, a lower bound on the squared distance to any point of the offset's cell),
    and the first offset attaining it (inf and 0 when no offset is marked): numpy's argmin over
    all those offsets, the per-axis gap max(max(lo - p, p - (lo + h)), 0) squared and summed in
    axis order, as the numpy route computes it."""
    cdef Py_ssize_t n = rel.shape[0], d = rel.shape[1], i, j, k, w, a
    if base.shape[0] != n or radii.shape[0] != n or offs_lo.shape[1] != d:
        raise ValueError("window_min: shapes")
    if offs_flat.shape[0] != offs_lo.shape[0] or offs_lb2.shape[0] != offs_lo.shape[0]:
        raise ValueError("window_min: offset arrays")
    cdef Py_ssize_t n_offs = offs_lo.shape[0], n_radii = count_for_radius.shape[0], n_mask = mask.shape[0]
    best_arr = np.empty(n, dtype=float)
    arg_arr = np.zeros(n, dtype=np.int64)
    cdef double[::1] best = best_arr
    cdef int64_t[::1] arg = arg_arr
    cdef double b2, s, g, t, lo, pr
    cdef int64_t cell
    for i in range(n):
        if radii[i] < 0 or radii[i] >= n_radii:
            raise ValueError("window_min: radius past the built offsets")
        w = count_for_radius[radii[i]]
        if w > n_offs:
            raise ValueError("window_min: offset count")
        b2 = INFINITY
        a = 0
        for k in range(w):
            # Offsets are sorted by their lower bound: once it exceeds the best (with a margin
            # for rounding), no later offset can be nearer or tie.
            if offs_lb2[k] > b2 * (1.0 + 1e-9):
                break
            cell = base[i] + offs_flat[k]
            if cell < 0 or cell >= n_mask:
                raise ValueError("window_min: a window leaves the padded map")
            if not mask[cell]:
                continue
            s = 0.0
            for j in range(d):
                lo = offs_lo[k, j]
                pr = rel[i, j]
                g = lo - pr
                t = pr - (lo + h)
                if t > g:
                    g = t
                if g < 0.0:
                    g = 0.0
                s = s + g * g
            if s < b2:
                b2 = s
                a = k
        best[i] = sqrt(b2)
        arg[i] = a
    return best_arr, arg_arr
