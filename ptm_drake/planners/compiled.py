"""When a planner may run its search in compiled code, and the driver of those loops.

The compiled loops (``ptm_drake/_planner_loops.pxi``, part of the geometry kernels'
extension) are ports of the planners' Python loops (RRT, RRT-Connect, RRT*, DW-RRT,
BP-RRT*, IRPA's gated iteration and its escape) for problems whose motion validator is an
:class:`~ptm_drake.space.ObstacleMotionValidator` on compiled kernels (the toy 2D/3D
worlds): nearest neighbour, steer and the segment test run without the interpreter. IRPA's
gated loop (``GatedIrpa``) also asks its clearance oracle's kernels (an
ObstacleValidityChecker's) and the sensors' coverage in compiled code, and needs more
than :func:`usable` (``irpa._Search._compiled_gated``: no recorder or screener, the
"length" potential, at most 256 sensors when dead zones are used). Any other validator (Drake's collision checker, a discrete validator, a
subclass) keeps the Python loop, and so does a run with an observer (it wants every
iteration) or with a termination condition this module does not know how to bound.

Python keeps what decides a run: it asks the termination condition between calls of a
few hundred microseconds to a few milliseconds (:class:`Chunks`), refills the planner's
sample batches when a loop asks (so the random stream is the Python loop's), and adds
the loops' motion checks to the validator's counter (:func:`feed`, :func:`settle`; IRPA
adds its clearance queries to the oracle's). A seed gives the Python loop's nodes, path
and counts (tests/test_compiled_planners.py).
"""

from __future__ import annotations

import time

from ptm_drake import geometry
from ptm_drake.problem import AnyOf, ExactSolution, IterationLimit, TimeLimit
from ptm_drake.space import ObstacleMotionValidator

__all__ = ["ENABLED", "loops_loaded", "Chunks", "motion_loop", "iteration_cap", "usable", "NEED_SAMPLES", "NEED_COINS", "SOLVED", "STALLED"]

ENABLED = True
"""Switch for tests and measurements: False runs every planner on its Python loop."""

SOLVED, NEED_SAMPLES, NEED_COINS, STALLED = 1, 2, 3, 4
"""The loops' return codes (LOOP_* in _planner_loops.pxi); 0 is "iterations done", STALLED
IRPA's gated loop's "the escape starts"."""

_kernels = geometry._geometry_kernels
if _kernels is not None and not hasattr(_kernels, "GatedIrpa"):
    _kernels = None  # a build from before the planner loops: the Python loops run (PTM_DRAKE_REQUIRE_KERNELS fails)


def loops_loaded() -> bool:
    """True when the compiled planner loops imported (with the geometry kernels)."""
    return _kernels is not None


class _Unbounded(Exception):
    """A termination condition whose iteration bound is unknown."""


def iteration_cap(termination) -> int | None:
    """The iteration count at which ``termination`` stops a run at the latest because of
    its iteration limits (None: none bounds it). Raises _Unbounded for conditions other
    than time and iteration limits, ExactSolution and AnyOf of those: the compiled loops
    could not hear them between iterations."""
    kind = type(termination)  # exact types: a subclass may stop on anything
    if kind is IterationLimit:
        return termination.iterations
    if kind in (TimeLimit, ExactSolution):
        return None
    if kind is AnyOf:
        caps = [c for c in map(iteration_cap, termination.conditions) if c is not None]
        return min(caps) if caps else None
    raise _Unbounded(type(termination).__name__)


def motion_loop(problem):
    """A MotionLoop for the problem's validator when the compiled loops can run it, else None."""
    motion = problem.motion
    if not ENABLED or _kernels is None or type(motion) is not ObstacleMotionValidator:
        return None
    kernels = motion.obstacles._kernels
    if kernels is None or kernels.dim != problem.space.dim:
        return None
    return _kernels.MotionLoop(kernels, motion.space.lower, motion.space.upper)


def usable(planner, problem, termination):
    """(MotionLoop, iteration cap) when ``planner`` may search ``problem`` in compiled code,
    else None."""
    if planner._observer is not None:
        return None
    try:
        cap = iteration_cap(termination)
    except _Unbounded:
        return None
    loop = motion_loop(problem)
    return None if loop is None else (loop, cap)


class Chunks:
    """How many iterations the next compiled call may run: within the iteration cap, and
    sized so that one call takes about ``target_s`` (doubling from ``first`` while calls
    are quicker), so a time limit is heard within a few milliseconds."""

    def __init__(self, cap: int | None, *, first: int = 32, largest: int = 1 << 14, target_s: float = 0.002):
        self.cap = cap
        self.size = first
        self.largest = largest
        self.target_s = target_s
        self._t = 0.0

    def next(self, iterations: int) -> int:
        """The iterations for the next call (>= 1) when ``iterations`` are done."""
        self._t = time.perf_counter()
        return self.size if self.cap is None else max(1, min(self.size, self.cap - iterations))

    def done(self, ran: int) -> None:
        """Adapt the size to what the last call of ``ran`` iterations took."""
        spent = time.perf_counter() - self._t
        if ran >= self.size and spent < self.target_s / 2:
            self.size = min(self.largest, 2 * self.size)
        elif spent > self.target_s and ran > 1:
            self.size = max(1, int(ran * self.target_s / spent))

    def last_is_final(self, iterations: int, n: int) -> bool:
        """Whether the call of ``n`` iterations ends at the iteration cap."""
        return self.cap is not None and iterations + n >= self.cap


def feed(stream, sampler, *, coins: bool = False) -> None:
    """Hand the sampler's pre-drawn batches (and its goal-bias coins) to a compiled call."""
    stream.set_uniform(sampler._u, sampler._i)
    if coins:
        stream.set_coins(sampler._coins, sampler._j)


def settle(code: int, done: int, stream, sampler, loop, problem, progress, *, coins: bool = False) -> bool:
    """After a compiled call of ``done`` iterations: the draws it used, the iterations and the
    motion checks it made are counted, an exhausted batch is refilled; True when it solved."""
    sampler._i = stream.i_uniform
    if coins:
        sampler._j = stream.i_coin
    progress.iterations += done
    problem.motion.motion_checks += loop.take_checks()
    if code == NEED_SAMPLES:
        sampler.refill_uniform()
    elif code == NEED_COINS:
        sampler.refill_coins()
    return code == SOLVED
