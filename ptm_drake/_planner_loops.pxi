# Included by _geometry_kernels.pyx (one extension module: the loops call the segment
# test of a Kernels' Scene directly, without Python in between).
#
# The extend and connect loops of RRT (with goal bias) and RRT-Connect for problems
# whose motion validator is an ObstacleMotionValidator on compiled kernels. Each is a
# line-by-line port of the planner's Python loop: the same samples (the planner's
# UniformBatchSampler batches, refilled by Python exactly when the Python loop would
# draw them), the same floating-point operations in the same order (numpy's dot adds
# squares in order; einsum "nd,nd->n" does too, except in 3D where it adds
# (x0^2 + x2^2) + x1^2), the same tie-breaking (the first nearest node), the same
# counting (one motion check per segment asked). So a seed gives the nodes and path of
# the Python loop (tests/test_compiled_planners.py).
#
# A call runs at most ``iterations`` iterations and returns to Python, which checks the
# termination condition between calls, refills a sample batch when the loop asks for one
# and grows a full tree.

from libc.math cimport pow, fabs

cdef enum:
    LOOP_BUDGET = 0         # the iterations asked for are done
    LOOP_SOLVED = 1
    LOOP_NEED_SAMPLES = 2   # the uniform batch is used up: refill it and call again
    LOOP_NEED_COINS = 3     # the coin batch is used up


cdef inline double dot_in_order(const double* x, int d) noexcept nogil:
    """x @ x as numpy's 1-D dot computes it (in order, from 0)."""
    cdef double s = 0.0
    cdef int i
    for i in range(d):
        s += x[i] * x[i]
    return s


cdef inline double tree_sq_distance(const double* p, const double* x, int d) noexcept nogil:
    """|p - x|^2 as Tree.sq_distances computes it (einsum "nd,nd->n" on p - x)."""
    cdef double diff[MAXD]
    cdef int i
    for i in range(d):
        diff[i] = p[i] - x[i]
    if d == 3:
        return (diff[0] * diff[0] + diff[2] * diff[2]) + diff[1] * diff[1]
    return dot_in_order(diff, d)


cdef inline double distance(const double* a, const double* b, int d) noexcept nogil:
    """np.linalg.norm(b - a) for 1-D arrays: sqrt of the dot."""
    cdef double diff[MAXD]
    cdef int i
    for i in range(d):
        diff[i] = b[i] - a[i]
    return sqrt(dot_in_order(diff, d))


cdef inline bint steer_point(const double* a, const double* target, double step, double* out,
                             int d) noexcept nogil:
    """base.steer: out = the point at most ``step`` from a towards target. True when out
    equals target (np.array_equal)."""
    cdef double diff[MAXD]
    cdef double n
    cdef int i
    cdef bint same = True
    for i in range(d):
        diff[i] = target[i] - a[i]
    n = sqrt(dot_in_order(diff, d))
    for i in range(d):
        out[i] = target[i] if n <= step else a[i] + diff[i] * (step / n)
        same = same and out[i] == target[i]
    return same


cdef class TreeView:
    """A planners.base.Tree's arrays, written in place; grows the Tree when full."""

    cdef object tree
    cdef double[:, ::1] nodes
    cdef int64_t[::1] parents
    cdef double[::1] costs
    cdef Py_ssize_t size, capacity

    def __init__(self, tree):
        self.tree = tree
        self.load()

    cdef void load(self) except *:
        self.nodes = self.tree._nodes
        self.parents = self.tree._parents
        self.costs = self.tree._costs
        self.size = self.tree.size
        self.capacity = self.nodes.shape[0]

    cdef Py_ssize_t add(self, const double* x, Py_ssize_t parent, double cost) except -1:
        cdef int i
        cdef Py_ssize_t k
        if self.size == self.capacity:
            self.tree.size = self.size
            self.tree.grow()
            self.load()
        k = self.size
        for i in range(self.nodes.shape[1]):
            self.nodes[k, i] = x[i]
        self.parents[k] = parent
        self.costs[k] = cost
        self.size += 1
        self.tree.size = self.size
        return k

    cdef Py_ssize_t nearest(self, const double* x) noexcept:
        """Tree.nearest: the first node of least squared distance."""
        cdef int d = self.nodes.shape[1]
        cdef Py_ssize_t i, best_i = 0
        cdef double s, best = INFINITY
        for i in range(self.size):
            s = tree_sq_distance(&self.nodes[i, 0], x, d)
            if s < best:
                best = s
                best_i = i
        return best_i

    cdef inline double* node(self, Py_ssize_t i) noexcept:
        return &self.nodes[i, 0]


cdef class MotionLoop:
    """ObstacleMotionValidator._check_motion on a Kernels' scene: both ends inside the box
    bounds, then the segment test. Counts every check it answers in ``checks``."""

    cdef Kernels kernels
    cdef Gather g
    cdef Kernels envelopes  # BP-RRT*'s sphere envelopes (bp_rrt_star.EnvelopedMotion), or None
    cdef Gather g_envelopes
    cdef double lower[MAXD]
    cdef double upper[MAXD]
    cdef double env_lower[MAXD]
    cdef double env_upper[MAXD]
    cdef int dim
    cdef readonly Py_ssize_t checks, tested, certified

    def __init__(self, Kernels kernels, lower, upper):
        cdef int i
        self.kernels = kernels
        self.dim = kernels.s.dim
        for i in range(self.dim):
            self.lower[i] = float(lower[i])
            self.upper[i] = float(upper[i])
        self.checks = 0

    def set_envelopes(self, Kernels envelopes, lower, upper):
        """Certify segments that miss every envelope (inside the envelopes' bounds) before
        the exact check, as EnvelopedMotion does; counted in ``tested`` and ``certified``."""
        cdef int i
        self.envelopes = envelopes
        for i in range(self.dim):
            self.env_lower[i] = float(lower[i])
            self.env_upper[i] = float(upper[i])

    cdef bint inside(self, const double* lo, const double* hi, const double* a, const double* b) noexcept:
        cdef int i
        for i in range(self.dim):
            if not (lo[i] <= a[i] <= hi[i] and lo[i] <= b[i] <= hi[i]):
                return False
        return True

    cdef bint free(self, const double* a, const double* b) noexcept:
        if self.envelopes is not None:
            self.tested += 1
            if self.inside(self.env_lower, self.env_upper, a, b) and \
                    segment_free(&self.envelopes.s, &self.g_envelopes, a, b):
                self.certified += 1
                return True
        self.checks += 1
        return self.inside(self.lower, self.upper, a, b) and segment_free(&self.kernels.s, &self.g, a, b)

    cdef int enter(self) except -1:
        self.kernels.acquire(&self.g)
        if self.envelopes is not None:
            try:
                self.envelopes.acquire(&self.g_envelopes)
            except BaseException:
                self.kernels.release(&self.g)
                raise
        return 0

    cdef void leave(self):
        if self.envelopes is not None:
            self.envelopes.release(&self.g_envelopes)
        self.kernels.release(&self.g)

    def take_envelope_counts(self):
        """(tested, certified) since the last call (and reset them)."""
        out = (self.tested, self.certified)
        self.tested = self.certified = 0
        return out

    def take_checks(self):
        """The checks counted since the last call (and reset the count)."""
        n = self.checks
        self.checks = 0
        return n


cdef class SampleStream:
    """A UniformBatchSampler's current batches, read in place; the sampler refills them."""

    cdef const double[:, ::1] uniform
    cdef const double[::1] coins
    cdef public Py_ssize_t i_uniform, i_coin

    def set_uniform(self, const double[:, ::1] batch, Py_ssize_t i):
        self.uniform = batch
        self.i_uniform = i

    def set_coins(self, const double[::1] batch, Py_ssize_t i):
        self.coins = batch
        self.i_coin = i

    # Drawing in place (DW-RRT draws a varying number of samples and coins per
    # iteration): a used-up batch is refilled by the bound sampler, as it would refill it.
    cdef object sampler

    def bind(self, sampler):
        """Read and refill ``sampler``'s batches (a UniformBatchSampler); ``store`` writes
        the positions back."""
        self.sampler = sampler
        self.set_uniform(sampler._u, sampler._i)
        self.set_coins(sampler._coins, sampler._j)

    def store(self):
        self.sampler._i = self.i_uniform
        self.sampler._j = self.i_coin

    cdef int draw_uniform(self, double* out, int d) except -1:
        cdef int i
        if not self.has_uniform():
            self.sampler.refill_uniform()
            self.set_uniform(self.sampler._u, 0)
        for i in range(d):
            out[i] = self.uniform[self.i_uniform, i]
        self.i_uniform += 1
        return 0

    cdef double draw_coin(self) except? -1.0:
        if not self.has_coin():
            self.sampler.refill_coins()
            self.set_coins(self.sampler._coins, 0)
        self.i_coin += 1
        return self.coins[self.i_coin - 1]

    cdef inline bint has_uniform(self) noexcept:
        return self.uniform is not None and self.i_uniform < self.uniform.shape[0]

    cdef inline bint has_coin(self) noexcept:
        return self.coins is not None and self.i_coin < self.coins.shape[0]


def rrt_iterations(MotionLoop motion, TreeView tree, SampleStream samples, const double[::1] goal,
                   double goal_bias, double goal_tolerance, double step, Py_ssize_t iterations):
    """At most ``iterations`` iterations of RRT._search's loop body.

    Returns (code, iterations done, the index of the solution's last node or -1)."""
    cdef int d = motion.dim
    cdef double x_rand[MAXD]
    cdef double x_near[MAXD]
    cdef double x_new[MAXD]
    cdef const double* sample
    cdef Py_ssize_t done = 0, i_near, i_new, i
    cdef double d_new, d_goal
    cdef int code = LOOP_BUDGET
    motion.enter()
    try:
        while done < iterations:
            # Sample: a coin first when the goal bias is on, then a uniform state unless the
            # coin chose the goal; ask Python for a batch exactly when the Python loop draws one.
            if goal_bias > 0.0:
                if not samples.has_coin():
                    code = LOOP_NEED_COINS
                    break
                if samples.coins[samples.i_coin] < goal_bias:
                    sample = &goal[0]
                elif not samples.has_uniform():
                    code = LOOP_NEED_SAMPLES
                    break
                else:
                    sample = &samples.uniform[samples.i_uniform, 0]
                    samples.i_uniform += 1
                samples.i_coin += 1
            elif not samples.has_uniform():
                code = LOOP_NEED_SAMPLES
                break
            else:
                sample = &samples.uniform[samples.i_uniform, 0]
                samples.i_uniform += 1
            done += 1
            for i in range(d):
                x_rand[i] = sample[i]
            i_near = tree.nearest(x_rand)
            for i in range(d):
                x_near[i] = tree.node(i_near)[i]
            steer_point(x_near, x_rand, step, x_new, d)
            if not motion.free(x_near, x_new):
                continue
            d_new = distance(x_near, x_new, d)
            i_new = tree.add(x_new, i_near, tree.costs[i_near] + d_new)
            d_goal = distance(x_new, &goal[0], d)
            if d_goal <= goal_tolerance:
                return LOOP_SOLVED, done, i_new
            if d_goal <= step and motion.free(x_new, &goal[0]):
                return LOOP_SOLVED, done, tree.add(&goal[0], i_new, tree.costs[i_new] + d_goal)
    finally:
        motion.leave()
    return code, done, -1


cdef Py_ssize_t connect(MotionLoop motion, TreeView tree, const double* target, double step) except -2:
    """RRTConnect._connect: step ``tree`` towards target; the node that reached it, or -1."""
    cdef int d = motion.dim
    cdef double x[MAXD]
    cdef double x_next[MAXD]
    cdef Py_ssize_t i = tree.nearest(target), k
    cdef bint reached
    while True:
        for k in range(d):
            x[k] = tree.node(i)[k]
        reached = steer_point(x, target, step, x_next, d)
        if not motion.free(x, x_next):
            return -1
        i = tree.add(x_next, i, tree.costs[i] + distance(x, x_next, d))
        if reached:
            return i


def rrt_connect_iterations(MotionLoop motion, TreeView a, TreeView b, SampleStream samples, double step,
                           Py_ssize_t iterations, bint last_connects):
    """At most ``iterations`` iterations of RRTConnect._search's loop body, tree ``a``
    extending first; the trees swap after every iteration that does not solve.

    ``last_connects`` False: the last iteration asked for is the run's last (an iteration
    limit), where the Python loop's CONNECT hears the limit before its first step.
    Returns (code, iterations done, whether a and b swapped an odd number of times,
    the extending tree's new node, the other tree's node that reached it)."""
    cdef int d = motion.dim
    cdef double x_rand[MAXD]
    cdef double x_near[MAXD]
    cdef double x_new[MAXD]
    cdef Py_ssize_t done = 0, i_near, i_new, j, i
    cdef bint swapped = False
    cdef int code = LOOP_BUDGET
    cdef TreeView t
    motion.enter()
    try:
        while done < iterations:
            if not samples.has_uniform():
                code = LOOP_NEED_SAMPLES
                break
            for i in range(d):
                x_rand[i] = samples.uniform[samples.i_uniform, i]
            samples.i_uniform += 1
            done += 1
            i_near = a.nearest(x_rand)
            for i in range(d):
                x_near[i] = a.node(i_near)[i]
            steer_point(x_near, x_rand, step, x_new, d)
            if motion.free(x_near, x_new):
                i_new = a.add(x_new, i_near, a.costs[i_near] + distance(x_new, x_near, d))
                if last_connects or done < iterations:
                    j = connect(motion, b, x_new, step)
                    if j >= 0:
                        return LOOP_SOLVED, done, swapped, i_new, j
            t = a
            a = b
            b = t
            swapped = not swapped
    finally:
        motion.leave()
    return code, done, swapped, -1, -1


# --------------------------------------------------------------------------
# RRT*: choose-parent and rewiring (RRTStar._insert), the children of each node as
# linked lists (the order of a node's children does not change any cost: a rewired
# subtree gets one delta added to each of its nodes once, in any order).

cdef class ChildLists:
    """Each node's children: first_child[i], then next_sibling[...] (-1 ends a list)."""

    cdef int64_t[::1] first
    cdef int64_t[::1] next
    cdef object _first, _next

    def __init__(self, Py_ssize_t capacity=1024):
        self._first = np.full(capacity, -1, dtype=np.int64)
        self._next = np.full(capacity, -1, dtype=np.int64)
        self.first = self._first
        self.next = self._next

    cdef void reserve(self, Py_ssize_t n) except *:
        cdef Py_ssize_t cap = self.first.shape[0]
        if n <= cap:
            return
        grow = max(cap, n - cap)
        self._first = np.concatenate([self._first, np.full(grow, -1, dtype=np.int64)])
        self._next = np.concatenate([self._next, np.full(grow, -1, dtype=np.int64)])
        self.first = self._first
        self.next = self._next

    cdef void append(self, Py_ssize_t parent, Py_ssize_t child) noexcept:
        """Append child to parent's list (the Python planner's children[parent].append)."""
        cdef int64_t k = self.first[parent]
        self.next[child] = -1
        if k < 0:
            self.first[parent] = child
            return
        while self.next[k] >= 0:
            k = self.next[k]
        self.next[k] = child

    cdef void remove(self, Py_ssize_t parent, Py_ssize_t child) noexcept:
        cdef int64_t k = self.first[parent]
        if k == child:
            self.first[parent] = self.next[child]
            return
        while k >= 0 and self.next[k] != child:
            k = self.next[k]
        if k >= 0:
            self.next[k] = self.next[child]

    cdef void propagate(self, double[::1] costs, Py_ssize_t k, double cost, int64_t[::1] stack) noexcept:
        """RRTStar._propagate: add (cost - costs[k]) to k and every node below it."""
        cdef double delta = cost - costs[k]
        cdef Py_ssize_t top = 1, m
        cdef int64_t c
        stack[0] = k
        while top:
            top -= 1
            m = stack[top]
            costs[m] += delta
            c = self.first[m]
            while c >= 0:
                stack[top] = c
                top += 1
                c = self.next[c]


cdef Py_ssize_t rrt_star_insert(MotionLoop motion, TreeView tree, ChildLists children, Py_ssize_t i_near,
                                const double* x_new, double radius, int64_t[::1] near,
                                double[::1] dist, unsigned char[::1] ok, int64_t[::1] stack,
                                double rewire_eps) except -1:
    """RRTStar._insert: choose the parent, add x_new, rewire the neighbours (those it shortens by
    more than ``rewire_eps``) through it."""
    cdef int d = motion.dim
    cdef double r2 = radius * radius, via, best, new_cost
    cdef Py_ssize_t n = 0, i, j, k, parent = i_near, i_new
    cdef double cost = tree.costs[i_near] + distance(x_new, tree.node(i_near), d)
    cdef double diff[MAXD]
    for i in range(tree.size):  # tree.near(x_new, radius) without i_near, ascending
        if i != i_near and tree_sq_distance(tree.node(i), x_new, d) <= r2:
            near[n] = i
            n += 1
    best = INFINITY
    k = -1
    for j in range(n):  # the norms of nodes[near] - x_new (add.reduce over the axis: in order)
        for i in range(d):
            diff[i] = tree.node(near[j])[i] - x_new[i]
        dist[j] = sqrt(dot_in_order(diff, d))
        ok[j] = motion.free(tree.node(near[j]), x_new)
        via = tree.costs[near[j]] + dist[j]
        if ok[j] and via < best:  # argmin of where(ok, via, inf): the first least
            best = via
            k = j
    if k >= 0 and best < cost:
        parent, cost = near[k], best
    i_new = tree.add(x_new, parent, cost)
    children.reserve(tree.size)
    children.append(parent, i_new)
    for j in range(n):  # `better` is decided before any rewiring, as in the Python planner
        ok[j] = ok[j] and cost + dist[j] < tree.costs[near[j]] - rewire_eps
    for j in range(n):
        if ok[j]:
            k = near[j]
            children.remove(tree.parents[k], k)
            tree.parents[k] = i_new
            children.append(i_new, k)
            children.propagate(tree.costs, k, cost + dist[j], stack)
    return i_new


def rrt_star_iterations(MotionLoop motion, TreeView tree, ChildLists children, SampleStream samples,
                        const double[::1] goal, double goal_bias, double step, double gamma, double cap,
                        double inv_d, double rewire_eps, Py_ssize_t iterations):
    """At most ``iterations`` iterations of RRTStar._search's loop body; returns at the
    first iteration that connects a node to the goal. The radius rule is
    rewiring_radius_rule's: min(gamma (ln n / n)^(1/d), cap), cap for n <= 1.

    Returns (code, iterations done, the goal-connected node or -1)."""
    cdef int d = motion.dim
    cdef double x_rand[MAXD]
    cdef double x_near[MAXD]
    cdef double x_new[MAXD]
    cdef const double* sample
    cdef Py_ssize_t done = 0, i_near, i_new, i, n
    cdef double radius
    cdef int code = LOOP_BUDGET
    cdef int64_t[::1] near, stack
    cdef double[::1] dist
    cdef unsigned char[::1] ok
    motion.enter()
    try:
        while done < iterations:
            if goal_bias > 0.0:
                if not samples.has_coin():
                    code = LOOP_NEED_COINS
                    break
                if samples.coins[samples.i_coin] < goal_bias:
                    sample = &goal[0]
                elif not samples.has_uniform():
                    code = LOOP_NEED_SAMPLES
                    break
                else:
                    sample = &samples.uniform[samples.i_uniform, 0]
                    samples.i_uniform += 1
                samples.i_coin += 1
            elif not samples.has_uniform():
                code = LOOP_NEED_SAMPLES
                break
            else:
                sample = &samples.uniform[samples.i_uniform, 0]
                samples.i_uniform += 1
            done += 1
            for i in range(d):
                x_rand[i] = sample[i]
            i_near = tree.nearest(x_rand)
            for i in range(d):
                x_near[i] = tree.node(i_near)[i]
            steer_point(x_near, x_rand, step, x_new, d)
            if not motion.free(x_near, x_new):
                continue
            n = tree.size + 1
            radius = min(gamma * pow(log(<double>n) / n, inv_d), cap) if n > 1 else cap
            if near is None or near.shape[0] < n:
                near = np.empty(2 * n, dtype=np.int64)
                stack = np.empty(2 * n, dtype=np.int64)
                dist = np.empty(2 * n)
                ok = np.empty(2 * n, dtype=np.uint8)
            i_new = rrt_star_insert(motion, tree, children, i_near, x_new, radius, near, dist, ok, stack,
                                    rewire_eps)
            if distance(x_new, &goal[0], d) <= step and motion.free(x_new, &goal[0]):
                return LOOP_SOLVED, done, i_new
    finally:
        motion.leave()
    return code, done, -1


# --------------------------------------------------------------------------
# DW-RRT: dw_rrt.WeightMap's cell, weight_of, segment_cells, edge_weight and
# observe_collision on the map's own arrays (static, excess, stamp, written in place).

import math as _math


cdef class WeightCells:
    """A dw_rrt.WeightMap, read and updated in place by the compiled DW-RRT loop."""

    cdef double[::1] static, excess
    cdef int64_t[::1] stamp
    cdef double lower[MAXD]
    cdef double inv[MAXD]
    cdef int64_t hi[MAXD]
    cdef int64_t stride[MAXD]
    cdef int dim
    cdef double keep, rise, half_min_size
    cdef int64_t[::1] cells       # segment_cells' output buffers
    cdef double[::1] t_lo, t_hi
    cdef Py_ssize_t count

    def __init__(self, wmap):
        cdef int i
        self.static, self.excess, self.stamp = wmap.static, wmap.excess, wmap.stamp
        self.dim = len(wmap._l)
        for i in range(self.dim):
            self.lower[i], self.inv[i] = wmap._l[i], wmap._inv[i]
            self.hi[i], self.stride[i] = wmap._hi[i], wmap._st[i]
        self.keep, self.rise, self.half_min_size = wmap.keep, wmap.rise, wmap._half_min_size
        self.reserve(64)

    cdef void reserve(self, Py_ssize_t n) except *:
        if self.cells is None or self.cells.shape[0] < n:
            self.cells = np.empty(2 * n, dtype=np.int64)
            self.t_lo = np.empty(2 * n)
            self.t_hi = np.empty(2 * n)

    cdef int64_t cell(self, const double* x) noexcept:
        cdef int64_t c = 0, k
        cdef int i
        for i in range(self.dim):
            k = <int64_t>((x[i] - self.lower[i]) * self.inv[i])
            c += (0 if k < 0 else self.hi[i] if k > self.hi[i] else k) * self.stride[i]
        return c

    cdef double weight_of(self, int64_t c, int64_t it) noexcept:
        cdef double e = self.excess[c]
        if e == 0.0:
            return self.static[c]
        return self.static[c] + e * pow(self.keep, <double>(it - self.stamp[c]))

    cdef int segment_cells(self, const double* a, const double* b) except -1:
        """WeightMap.segment_cells into cells[:count], t_lo, t_hi."""
        cdef double u[MAXD]
        cdef double x[MAXD]
        cdef double t
        cdef int i
        cdef int64_t c
        cdef Py_ssize_t k, q, n
        # math.dist (correctly rounded), as the Python map computes it.
        n = max(1, <Py_ssize_t>_math.ceil(_math.dist([a[i] for i in range(self.dim)],
                                                    [b[i] for i in range(self.dim)]) / self.half_min_size))
        self.reserve(n + 1)
        for i in range(self.dim):
            u[i] = b[i] - a[i]
        self.count = 0
        for k in range(n + 1):
            t = <double>k / <double>n
            for i in range(self.dim):
                x[i] = a[i] + t * u[i]
            c = self.cell(x)
            if self.count and c == self.cells[self.count - 1]:
                self.t_hi[self.count - 1] = t
                continue
            for q in range(self.count):
                if self.cells[q] == c:
                    break
            else:
                q = self.count
            if q < self.count:  # a corner clipped between two samples
                self.t_hi[q] = t
            else:
                self.cells[q], self.t_lo[q], self.t_hi[q] = c, t, t
                self.count += 1
        return 0

    cdef double edge_weight(self, const double* a, const double* b, int64_t it) except -1.0:
        cdef double w = 0.0, v
        cdef Py_ssize_t q
        self.segment_cells(a, b)
        for q in range(1, self.count):
            v = self.weight_of(self.cells[q], it)
            if v > w:
                w = v
        return w

    cdef int observe_collision(self, const double* a, const double* b, int64_t it, bint both_ends_valid) except -1:
        cdef double lo, hi, f, cur
        cdef Py_ssize_t q
        cdef int64_t c
        self.segment_cells(a, b)
        for q in range(self.count):
            c, lo, hi = self.cells[q], self.t_lo[q], self.t_hi[q]
            if both_ends_valid:
                f = 1.0 if lo <= 0.5 <= hi else max(1.0 - fabs(2.0 * lo - 1.0), 1.0 - fabs(2.0 * hi - 1.0))
            else:
                f = hi
            if f <= 0.0:
                continue
            cur = self.weight_of(c, it)
            self.excess[c] = (cur + f * self.rise * (1.0 - cur)) - self.static[c]
            self.stamp[c] = it
        return 0


cdef enum:  # DW-RRT's counters (the search's ``extra``), and its pre-rejection run
    PREREJECTED = 0
    FORCED = 1
    OBSERVED = 2
    REFUSALS = 3
    IN_A_ROW = 4


def dw_rrt_iterations(MotionLoop motion, TreeView tree, WeightCells wmap, SampleStream samples,
                      const double[::1] goal, double goal_bias, double goal_tolerance, double step,
                      double threshold, int64_t max_prerejections, int max_sample_tries,
                      int64_t[::1] counters, int64_t iterations_before, Py_ssize_t iterations):
    """At most ``iterations`` iterations of DWRRT._search's loop body (no recorder);
    samples drawn from ``samples`` (bound to the planner's sampler). ``counters``:
    prerejected edges, forced checks, observed collisions, sample refusals, pre-rejections
    in a row. Returns (code, iterations done, the solution's last node or -1)."""
    cdef int d = motion.dim
    cdef double x_rand[MAXD]
    cdef double x_near[MAXD]
    cdef double x_new[MAXD]
    cdef Py_ssize_t done = 0, i_near, i_new, i
    cdef int64_t it
    cdef int tries
    cdef double w_max, d_goal
    motion.enter()
    try:
        while done < iterations:
            done += 1
            it = iterations_before + done
            if goal_bias > 0.0 and samples.draw_coin() < goal_bias:
                for i in range(d):
                    x_rand[i] = goal[i]
            else:
                for tries in range(max_sample_tries):
                    samples.draw_uniform(x_rand, d)
                    if samples.draw_coin() < 1.0 - wmap.weight_of(wmap.cell(x_rand), it):
                        break
                    counters[REFUSALS] += 1
            i_near = tree.nearest(x_rand)
            for i in range(d):
                x_near[i] = tree.node(i_near)[i]
            steer_point(x_near, x_rand, step, x_new, d)
            w_max = wmap.edge_weight(x_near, x_new, it) if threshold < 1.0 else 0.0
            if threshold < 1.0 and w_max > threshold:
                if counters[IN_A_ROW] < max_prerejections:
                    counters[IN_A_ROW] += 1
                    counters[PREREJECTED] += 1
                    continue
                counters[FORCED] += 1
            counters[IN_A_ROW] = 0
            if not motion.free(x_near, x_new):
                counters[OBSERVED] += 1
                wmap.observe_collision(x_near, x_new, it, False)
                continue
            i_new = tree.add(x_new, i_near, tree.costs[i_near] + distance(x_near, x_new, d))
            d_goal = distance(x_new, &goal[0], d)
            if d_goal <= goal_tolerance:
                return LOOP_SOLVED, done, i_new
            if d_goal <= step:
                if not motion.free(x_new, &goal[0]):
                    counters[OBSERVED] += 1
                    wmap.observe_collision(x_new, &goal[0], it, True)
                    continue
                return LOOP_SOLVED, done, tree.add(&goal[0], i_new, tree.costs[i_new] + d_goal)
    finally:
        motion.leave()
    return LOOP_BUDGET, done, -1


# --------------------------------------------------------------------------
# BP-RRT*: one stage's iterations (the stage logic, the BP network and the region
# updates stay in Python, once per stage).

cdef enum:  # BP-RRT*'s per-stage state passed in ``state``
    BP_BEST_GOAL = 0
    BP_STAGE_VALID = 1


def bp_rrt_star_iterations(MotionLoop motion, TreeView tree, ChildLists children, SampleStream samples,
                           const double[::1] goal, double goal_bias, double step, double gamma, double cap,
                           double inv_d, const double[::1] cumulative, const double[:, ::1] cell_lower,
                           const double[::1] cell, double[::1] stage_attempts, double[::1] stage_valid,
                           double[::1] state, double rewire_eps, Py_ssize_t iterations):
    """At most ``iterations`` iterations of BPRRTStar._search's loop body within one stage
    (no recorder), the split sampler's regions given by ``cumulative`` (its cumulative
    probabilities), ``cell_lower`` and ``cell``; returns at the first iteration that
    connects a node to the goal. ``state``: the best goal distance, the stage's valid
    expansions. Returns (code, iterations done, the goal-connected node or -1)."""
    cdef int d = motion.dim
    cdef double x_rand[MAXD]
    cdef double x_near[MAXD]
    cdef double x_new[MAXD]
    cdef double unit[MAXD]
    cdef Py_ssize_t done = 0, i_near, i_new, i, n, region, k = cumulative.shape[0]
    cdef double radius, coin, d_goal
    cdef bint valid
    cdef int64_t[::1] near, stack
    cdef double[::1] dist
    cdef unsigned char[::1] ok
    motion.enter()
    try:
        while done < iterations:
            done += 1
            region = -1
            if goal_bias > 0.0 and samples.draw_coin() < goal_bias:
                for i in range(d):
                    x_rand[i] = goal[i]
            else:  # SplitSampler.sample(unit.uniform(), unit.coin())
                samples.draw_uniform(unit, d)
                coin = samples.draw_coin()
                region = 0  # searchsorted(cumulative, coin, side="right"), capped at k - 1
                while region < k and cumulative[region] <= coin:
                    region += 1
                region = min(region, k - 1)
                for i in range(d):
                    x_rand[i] = cell_lower[region, i] + unit[i] * cell[i]
            i_near = tree.nearest(x_rand)
            for i in range(d):
                x_near[i] = tree.node(i_near)[i]
            steer_point(x_near, x_rand, step, x_new, d)
            valid = motion.free(x_near, x_new)
            if region >= 0:
                stage_attempts[region] += 1.0
                if valid:
                    stage_valid[region] += 1.0
            if not valid:
                continue
            state[BP_STAGE_VALID] += 1.0
            n = tree.size + 1
            radius = min(gamma * pow(log(<double>n) / n, inv_d), cap) if n > 1 else cap
            if near is None or near.shape[0] < n:
                near = np.empty(2 * n, dtype=np.int64)
                stack = np.empty(2 * n, dtype=np.int64)
                dist = np.empty(2 * n)
                ok = np.empty(2 * n, dtype=np.uint8)
            i_new = rrt_star_insert(motion, tree, children, i_near, x_new, radius, near, dist, ok, stack,
                                    rewire_eps)
            d_goal = distance(x_new, &goal[0], d)
            state[BP_BEST_GOAL] = min(state[BP_BEST_GOAL], d_goal)
            if d_goal <= step and motion.free(x_new, &goal[0]):
                return LOOP_SOLVED, done, i_new
    finally:
        motion.leave()
    return LOOP_BUDGET, done, -1


# --------------------------------------------------------------------------
# Tree.nearest and Tree.min_sq_distance for the Python loops (IRPA, any validator).

def nearest_node(const double[:, :] nodes, Py_ssize_t size, const double[:] x):
    """argmin of Tree.sq_distances(x) over the first ``size`` nodes (the first least)."""
    cdef double p[MAXD]
    cdef double q[MAXD]
    cdef int i, d = nodes.shape[1]
    cdef Py_ssize_t k, best_k = 0
    cdef double s, best = INFINITY
    if d > MAXD or x.shape[0] != d or size > nodes.shape[0]:
        raise ValueError("nearest_node: shapes")
    for i in range(d):
        q[i] = x[i]
    for k in range(size):
        for i in range(d):
            p[i] = nodes[k, i]
        s = tree_sq_distance(p, q, d)
        if s < best:
            best = s
            best_k = k
    return best_k


def min_sq_distance(const double[:, :] nodes, Py_ssize_t size, const double[:] x):
    """min of Tree.sq_distances(x) over the first ``size`` nodes (inf for none)."""
    cdef double p[MAXD]
    cdef double q[MAXD]
    cdef int i, d = nodes.shape[1]
    cdef Py_ssize_t k
    cdef double s, best = INFINITY
    if d > MAXD or x.shape[0] != d or size > nodes.shape[0]:
        raise ValueError("min_sq_distance: shapes")
    for i in range(d):
        q[i] = x[i]
    for k in range(size):
        for i in range(d):
            p[i] = nodes[k, i]
        s = tree_sq_distance(p, q, d)
        if s < best:
            best = s
    return best


def within_any(const double[:, :] positions, const double[:] radii, const double[:] x):
    """SensorField.covered for one point x: some |x - p_j|^2 <= r_j^2 (the squares and
    their sum in numpy's order)."""
    cdef double diff[MAXD]
    cdef int i, d = positions.shape[1]
    cdef Py_ssize_t j
    if d > MAXD or x.shape[0] != d or radii.shape[0] != positions.shape[0]:
        raise ValueError("within_any: shapes")
    for j in range(positions.shape[0]):
        for i in range(d):
            diff[i] = x[i] - positions[j, i]
        if dot_in_order(diff, d) <= radii[j] * radii[j]:
            return True
    return False


cdef bint irpa_step(const double* x_near, const double* x_rand, const double* goal, double radius,
                    double goal_dist_near, bint adaptive, double gain, double step_min, double step_max,
                    double step_fixed, int d, double* x_new, double* length) noexcept:
    """IRPA's move from x_near towards x_rand (irpa._Search._adaptive_move_numpy, the
    reference) into x_new and length; False when x_rand is x_near itself."""
    cdef double direction[MAXD]
    cdef int i
    cdef double dist, cos_goal = 0.0, step, s = 0.0
    for i in range(d):
        direction[i] = x_rand[i] - x_near[i]
    dist = sqrt(dot_in_order(direction, d))
    if dist == 0.0:
        return False
    if adaptive and goal_dist_near > 0:
        for i in range(d):
            s += (direction[i] / dist) * (goal[i] - x_near[i])
        cos_goal = s / goal_dist_near
    if adaptive:  # clip(R + k_t step_min cos, step_min, step_max), as Python's min(max(...))
        step = radius + gain * step_min * cos_goal
        step = step_min if step_min > step else step
        step = step_max if step_max < step else step
    else:
        step = step_fixed
    if dist <= step:
        for i in range(d):
            x_new[i] = x_rand[i]
        length[0] = dist
        return True
    for i in range(d):
        x_new[i] = x_near[i] + direction[i] * (step / dist)
    length[0] = step
    return True


def irpa_move(const double[:, :] nodes, Py_ssize_t i_near, const double[:] x_rand, const double[:] goal,
              double radius, double goal_dist_near, bint adaptive, double gain, double step_min,
              double step_max, double step_fixed):
    """IRPA's move from node i_near towards x_rand (irpa._Search._adaptive_move_numpy, the
    reference): (x_new, length), or None when x_rand is the node itself."""
    cdef double near[MAXD]
    cdef double rand[MAXD]
    cdef double to[MAXD]
    cdef double length
    cdef int i, d = nodes.shape[1]
    if d > MAXD or x_rand.shape[0] != d or goal.shape[0] != d:
        raise ValueError("irpa_move: shapes")
    for i in range(d):
        near[i], rand[i], to[i] = nodes[i_near, i], x_rand[i], goal[i]
    out = np.empty(d)
    cdef double[::1] x_new = out
    if not irpa_step(near, rand, to, radius, goal_dist_near, adaptive, gain, step_min, step_max, step_fixed, d,
                     &x_new[0], &length):
        return None
    return out, length


# --------------------------------------------------------------------------
# IRPA's gated iteration: irpa._Search.gated_iteration (propose, gate, decide, commit,
# the goal tests, the stall count) line by line, for problems whose motion validator is an
# ObstacleMotionValidator and whose clearance oracle (if IRPA asks one) an
# ObstacleValidityChecker on compiled kernels, with the "length" potential, without a
# recorder or a screener. The per-node records live in the search's irpa._NodeRecords
# (numpy arrays the Python loop uses too); the search's counters and stall state are
# copied in and out of a GatedIrpa between calls (irpa._Search.gated_compiled).

cdef enum:
    LOOP_STALLED = 4        # the gated search stalled: the escape starts (irpa._Search._count_stall)


cdef struct Candidate:
    Py_ssize_t i_near
    double x_new[MAXD]
    double length, radius_near, goal_distance, potential, radius_new
    bint in_dead_zone, known_invalid


cdef class GatedIrpa:
    """The constants of one IRPA search, its counters and stall state (public: the search
    copies them in and out), and the steps of a gated iteration."""

    cdef int d
    cdef double goal[MAXD]
    cdef double lower[MAXD]
    cdef double upper[MAXD]
    cdef object goal_list
    cdef double goal_bias, gain, step_min, step_max, step_fixed, barrier_r2, band, weight
    cdef double goal_tolerance, connect_radius, r_goal
    cdef bint adaptive, gating, certify, barrier_marks, prune, goal_connect, escape_on
    cdef int64_t max_rejections, dead_end_failures, stall_iterations
    cdef Kernels oracle         # the clearance oracle's kernels, or None (IRPA asks no clearance)
    cdef Gather g_oracle
    cdef const double[:, ::1] sensor_positions
    cdef const double[::1] sensor_radii
    cdef int64_t[::1] sensor_axes
    # The search's records (irpa._NodeRecords), reloaded when it grows.
    cdef object records
    cdef double[::1] radii, goal_dist, phi, dead_pen
    cdef int64_t[::1] failures
    cdef unsigned char[::1] in_dead_zone
    cdef public int64_t rejections, stalled, n_dead, gated_rejections, barrier_rejections
    cdef public int64_t certified_motions, pruned_nodes, clearance_queries
    cdef public bint approached
    cdef public double closest, best_goal_dist

    def __init__(self, goal, lower, upper, Kernels oracle, sensor_positions, sensor_radii, sensor_axes, *,
                 double goal_bias, bint adaptive, double gain, double step_min, double step_max,
                 double step_fixed, bint gating, int64_t max_rejections, bint barrier_marks, double barrier_r2,
                 double band, double weight, bint certify, bint prune, int64_t dead_end_failures,
                 double goal_tolerance, bint goal_connect, double connect_radius, double r_goal,
                 bint escape_on, int64_t stall_iterations):
        """``sensor_positions`` (S, d') and ``sensor_radii`` (S,) of the sensors (S <= 256:
        SensorField.covered's one-point test), ``sensor_axes`` the state coordinates they see."""
        cdef int i
        self.d = len(goal)
        if self.d > MAXD or oracle is not None and oracle.s.dim != self.d:
            raise ValueError("GatedIrpa: dimensions")
        for i in range(self.d):
            self.goal[i], self.lower[i], self.upper[i] = goal[i], lower[i], upper[i]
        self.goal_list = [float(v) for v in goal]
        self.oracle = oracle
        self.sensor_positions = np.ascontiguousarray(sensor_positions, dtype=np.float64)
        self.sensor_radii = np.ascontiguousarray(sensor_radii, dtype=np.float64)
        self.sensor_axes = np.ascontiguousarray(sensor_axes, dtype=np.int64)
        self.goal_bias, self.adaptive, self.gain = goal_bias, adaptive, gain
        self.step_min, self.step_max, self.step_fixed = step_min, step_max, step_fixed
        self.gating, self.max_rejections = gating, max_rejections
        self.barrier_marks, self.barrier_r2 = barrier_marks, barrier_r2
        self.band, self.weight, self.certify = band, weight, certify
        self.prune, self.dead_end_failures = prune, dead_end_failures
        self.goal_tolerance, self.goal_connect, self.connect_radius, self.r_goal = \
            goal_tolerance, goal_connect, connect_radius, r_goal
        self.escape_on, self.stall_iterations = escape_on, stall_iterations

    def iterations(self, MotionLoop motion, TreeView tree, records, SampleStream samples, Py_ssize_t iterations):
        """At most ``iterations`` gated iterations on the start tree (``tree``, whose records
        are ``records``). Returns (code, iterations done, the solution's last node or -1,
        whether the goal joins the path after it)."""
        cdef double x_rand[MAXD]
        cdef Candidate c
        cdef Py_ssize_t done = 0, i_last = -1
        cdef int code = LOOP_BUDGET
        cdef bint with_goal = False
        self.load(records)
        motion.enter()
        if self.oracle is not None:
            try:
                self.oracle.acquire(&self.g_oracle)
            except BaseException:
                motion.leave()
                raise
        try:
            while done < iterations:
                code = self.draw(samples, x_rand)
                if code != LOOP_BUDGET:
                    break
                done += 1
                if self.propose(tree, x_rand, &c) and self.decide(motion, tree, &c, &i_last, &with_goal):
                    code = LOOP_SOLVED
                if self.count_stall() and code == LOOP_BUDGET:
                    code = LOOP_STALLED
                if code != LOOP_BUDGET:
                    break
        finally:
            if self.oracle is not None:
                self.oracle.release(&self.g_oracle)
            motion.leave()
        return code, done, i_last, with_goal

    cdef int draw(self, SampleStream samples, double* x_rand) noexcept:
        """x_rand: the goal with probability goal_bias, else the next uniform sample; or the
        batch that must be refilled first (nothing drawn then)."""
        cdef int i
        cdef const double* sample
        if self.goal_bias > 0.0:
            if not samples.has_coin():
                return LOOP_NEED_COINS
            if samples.coins[samples.i_coin] < self.goal_bias:
                samples.i_coin += 1
                for i in range(self.d):
                    x_rand[i] = self.goal[i]
                return LOOP_BUDGET
        if not samples.has_uniform():
            return LOOP_NEED_SAMPLES
        if self.goal_bias > 0.0:
            samples.i_coin += 1
        sample = &samples.uniform[samples.i_uniform, 0]
        samples.i_uniform += 1
        for i in range(self.d):
            x_rand[i] = sample[i]
        return LOOP_BUDGET

    cdef bint propose(self, TreeView tree, const double* x_rand, Candidate* c) except -1:
        """_Search.propose: pick x_near, take the adaptive step and gate; False: no candidate."""
        cdef Py_ssize_t i_near = self.nearest(tree, x_rand)
        cdef int i
        cdef bint gate_open = self.rejections >= self.max_rejections
        if not irpa_step(tree.node(i_near), x_rand, self.goal, self.radii[i_near], self.goal_dist[i_near],
                         self.adaptive, self.gain, self.step_min, self.step_max, self.step_fixed, self.d,
                         c.x_new, &c.length):
            return False
        c.i_near = i_near
        c.radius_near = self.radii[i_near]
        c.goal_distance = _math.dist([c.x_new[i] for i in range(self.d)], self.goal_list)
        # Phi >= goal distance, so this cheap test rejects most bad moves early.
        if self.gating and not gate_open and c.goal_distance >= self.phi[i_near]:
            return self.gated()
        if self.barrier_marks and tree.size > 1 and self.min_sq_distance(tree, c.x_new) < self.barrier_r2:
            self.barrier_rejections += 1
            return False
        self.probe(c.x_new, c.goal_distance, &c.radius_new, &c.potential)
        if self.gating and not gate_open and c.potential >= self.phi[i_near]:
            return self.gated()
        c.in_dead_zone = self.prune and not self.covered(c.x_new)
        c.known_invalid = self.oracle is not None and c.radius_new <= 0.0
        return True

    cdef bint gated(self) noexcept:
        self.rejections += 1
        self.gated_rejections += 1
        return False

    cdef bint decide(self, MotionLoop motion, TreeView tree, Candidate* c, Py_ssize_t* i_last,
                     bint* with_goal) except -1:
        """_Search.decide: the motion decision, then commit and the goal tests; True: solved."""
        cdef Py_ssize_t i_new
        if c.known_invalid or not self.motion_free(motion, tree.node(c.i_near), c.x_new, c.length, c.radius_near,
                                                   c.radius_new):
            self.failed(c.i_near)
            return False
        self.rejections = 0
        i_new = self.commit(tree, c)
        return self.goal_tests(motion, tree, i_new, c.goal_distance, c.radius_new, i_last, with_goal)

    cdef void failed(self, Py_ssize_t i_near) noexcept:
        """A failed expansion of i_near; a dead-zone node that failed often enough is pruned."""
        self.failures[i_near] += 1
        if (self.prune and self.in_dead_zone[i_near] and self.failures[i_near] >= self.dead_end_failures
                and i_near != 0):
            if self.dead_pen[i_near] == 0.0:
                self.pruned_nodes += 1
                self.n_dead += 1
            self.dead_pen[i_near] = INFINITY

    cdef Py_ssize_t commit(self, TreeView tree, const Candidate* c) except -1:
        cdef Py_ssize_t i_new = tree.add(c.x_new, c.i_near, tree.costs[c.i_near] + c.length)
        self.add_record(i_new, c.radius_new, c.goal_distance, c.potential, c.in_dead_zone)
        if c.goal_distance < self.closest:
            self.closest = c.goal_distance
            self.approached = True
        return i_new

    cdef bint goal_tests(self, MotionLoop motion, TreeView tree, Py_ssize_t i_new, double d_goal, double r_new,
                         Py_ssize_t* i_last, bint* with_goal) noexcept:
        """_Search._goal_tests: in the goal region, or a valid straight line to the goal."""
        cdef bint joined = False
        if d_goal <= self.goal_tolerance:
            i_last[0], with_goal[0] = i_new, False
            return True
        if self.goal_connect and d_goal < self.best_goal_dist:
            self.best_goal_dist = d_goal
            joined = self.motion_free(motion, tree.node(i_new), self.goal, d_goal, r_new, self.r_goal)
        elif d_goal <= self.connect_radius:
            joined = motion.free(tree.node(i_new), self.goal)
        if joined:
            i_last[0], with_goal[0] = i_new, True
        return joined

    cdef bint count_stall(self) noexcept:
        """_Search._count_stall; True when the escape must start."""
        if self.approached:
            self.approached = False
            self.stalled = 0
            return False
        self.stalled += 1
        return self.escape_on and self.stalled >= self.stall_iterations

    # -- the small queries ---------------------------------------------------------------

    cdef Py_ssize_t nearest(self, TreeView tree, const double* x) noexcept:
        """_Search._nearest: the nearest node not pruned (the first least of the squared
        distances plus the penalties), all nodes when every one is pruned."""
        cdef Py_ssize_t i, best_i = 0
        cdef double s, best = INFINITY
        if not (self.prune and self.n_dead):
            return tree.nearest(x)
        for i in range(tree.size):
            s = tree_sq_distance(tree.node(i), x, self.d) + self.dead_pen[i]
            if s < best:
                best = s
                best_i = i
        return best_i if best != INFINITY else tree.nearest(x)

    cdef double min_sq_distance(self, TreeView tree, const double* x) noexcept:
        cdef Py_ssize_t i
        cdef double best = INFINITY
        for i in range(tree.size):
            best = min(best, tree_sq_distance(tree.node(i), x, self.d))
        return best

    cdef void probe(self, const double* x, double goal_distance, double* radius, double* potential) noexcept:
        """_Search._probe with the "length" potential: one clearance_and_inhibition query."""
        cdef double inh
        if self.oracle is None:
            radius[0], potential[0] = 0.0, goal_distance
            return
        self.clearance_queries += 1
        inh = inhibition(&self.oracle.s, &self.g_oracle, x, self.band, radius)
        potential[0] = goal_distance + self.weight * inh

    cdef bint covered(self, const double* x) noexcept:
        """SensorField.covered for one point (within_any on the sensors' axes)."""
        cdef double diff[MAXD]
        cdef Py_ssize_t j
        cdef int i
        cdef int dp = self.sensor_positions.shape[1]
        for j in range(self.sensor_positions.shape[0]):
            for i in range(dp):
                diff[i] = x[self.sensor_axes[i]] - self.sensor_positions[j, i]
            if dot_in_order(diff, dp) <= self.sensor_radii[j] * self.sensor_radii[j]:
                return True
        return False

    cdef bint motion_free(self, MotionLoop motion, const double* a, const double* b, double length,
                          double radius_a, double radius_b) noexcept:
        """_Search._motion_free: certified by the two safety circles, or checked."""
        cdef int i
        cdef bint inside = True
        if self.certify and length < radius_a + radius_b:
            for i in range(self.d):
                inside = inside and self.lower[i] <= b[i] <= self.upper[i]
            if inside:
                self.certified_motions += 1
                return True
        return motion.free(a, b)

    # -- the records ----------------------------------------------------------------------

    cdef void load(self, records) except *:
        self.records = records
        self.radii, self.goal_dist, self.phi = records.radii, records.goal_dist, records.phi
        self.dead_pen, self.failures, self.in_dead_zone = records.dead_pen, records.failures, records.in_dead_zone

    cdef int add_record(self, Py_ssize_t i, double radius, double goal_distance, double potential,
                        bint in_dead_zone) except -1:
        """_NodeRecords.append, in place (the records grow as the Python ones would)."""
        if i != self.records.size:
            raise RuntimeError("GatedIrpa: the records are out of step with the tree")
        if i == self.radii.shape[0]:
            self.records.grow()
            self.load(self.records)
        self.radii[i], self.goal_dist[i], self.phi[i] = radius, goal_distance, potential
        self.in_dead_zone[i] = in_dead_zone
        self.records.size = i + 1
        return 0
