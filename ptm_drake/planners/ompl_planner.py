"""OMPL's geometric planners behind the project's :class:`~ptm_drake.planners.base.Planner` interface.

``OmplPlanner("RRTConnect", rng=...)`` (contract name ``"ompl:RRTConnect"``)
solves the project's :class:`~ptm_drake.problem.Problem` with the planner of
``ompl.geometric`` of that name, through the problem's own checkers: the
state validity callable calls ``problem.validity.is_valid`` and the motion
validator (:class:`ExactMotionValidator`) calls ``problem.motion.check_motion``,
so every query is counted in the problem's counters as for our planners.
It returns OMPL's raw solution path (never simplified: a benchmark applies
one common simplifier to every planner).

How the project's contract maps onto OMPL:

* **Termination.** OMPL planners poll a ``PlannerTerminationCondition``; ours
  is built from a Python callable that evaluates the project's termination
  condition on the run's :class:`~ptm_drake.problem.Progress`. Once it said
  "stop" it answers True without evaluating again. OMPL evaluates it once
  per planner iteration (plus a few times around goal sampling), in the
  thread that calls ``solve``. PRM and PRMstar also poll it from their
  solution-checking thread; the bindings keep the GIL during ``solve``, so a
  Python callable there deadlocks (the thread waits for the GIL while
  ``solve`` joins the thread: a 1 s PRM run with one had not returned after
  20 s). They get a C++-only condition instead, which the adapter trips
  (``terminate()``) from the validity and motion callbacks: for them the
  termination condition is evaluated at every validity or motion query
  (see :data:`QUERY_POLLED`).
* **Iterations.** ``progress.iterations`` is the number of evaluations of
  the termination condition that let the planner go on (as our planners
  count loop iterations), so ``IterationLimit(n)`` stops the run at the
  evaluation after the ``n``-th and ``result.iterations == n``. For the
  single-threaded planners that is about one per OMPL planner iteration
  and, like the run itself, a function of the seed alone. For PRM and
  PRMstar it counts validity and motion queries, and their runs depend on
  thread timing (their solution thread), so seeded PRM runs are not
  guaranteed to be reproducible.
* **Seeding.** Each solve draws an OMPL seed from the planner's Generator and
  calls ``ompl.util.RNG.setSeed`` before building any OMPL object of the run
  (a fresh SimpleSetup and SpaceInformation per solve), so a run bounded by
  iterations is reproducible: same Generator seed, same path and counts.
  The seed is reported in ``result.extra["ompl_seed"]``.
* **Anytime planners** (those with ``bestCost()``: RRTstar, InformedRRTstar,
  SORRTstar, BITstar). OMPL adds their solution to the problem definition
  only when ``solve`` returns, and the bindings cannot take an intermediate
  solution callback (its ``std::function`` signature has no caster), so the
  termination callable polls ``planner.bestCost()`` (about 0.3 microseconds)
  at every evaluation: a finite cost sets ``progress.solved`` (so
  ``ExactSolution()`` stops the planner at its first exact solution, on the
  next iteration) and, whenever it improves, ``progress.best_length`` (the
  cost is the path length) followed by ``observer(progress, [])``. The other
  planners stop at their first exact solution by themselves; for them the
  callable polls ``pdef.hasExactSolution()`` every :data:`POLL_EVERY`
  evaluations, which is how a planner that publishes solutions during its
  run would be seen. PRM and PRMstar keep their solution private until they
  return, so ``ExactSolution()`` is applied by OMPL itself: when the
  termination condition is, or is an :class:`~ptm_drake.problem.AnyOf` of
  conditions including, ``ExactSolution()``, the objective's cost threshold
  is made infinite, which makes them return at their first solution; without
  it they refine their roadmap until stopped and return their best path.
* **Result.** ``EXACT_SOLUTION`` with OMPL's raw path only when the problem
  definition holds an exact solution; an approximate solution, or OMPL's
  ``TIMEOUT``, is ``TIMEOUT`` with no path; OMPL's ``INFEASIBLE`` is
  ``NO_SOLUTION``. The trees are OMPL's ``PlannerData`` graph as one
  :class:`~ptm_drake.planners.base.Tree` (a breadth-first spanning forest
  rooted at the start and goal vertices), so ``expanded_nodes`` counts its
  vertices (for BITstar, unconnected samples included). OMPL's own status
  is in ``result.extra["ompl_status"]``.
* **Errors.** Invalid input is reported, not raised, where OMPL reports it:
  its ``INVALID_START`` and ``INVALID_GOAL`` statuses (a start or goal outside
  the bounds that the problem's checker accepts) become the statuses of the
  same name. Non-finite bounds, which OMPL accepts and then samples NaNs from,
  and an ``ompl::Exception`` from ``SimpleSetup.setup()`` (the space or
  planner rejecting its configuration, e.g. a lower bound above an upper
  bound) raise ``ValueError``. Any other OMPL exception propagates, as does an
  exception from a checker or an observer: the callbacks catch it, stop the
  run and re-raise it after ``solve`` returns, so it never unwinds through
  OMPL's C++ frames. (``Planner.solve`` turns all of these into an ``ERROR``
  result carrying the message.)

Not supported (:data:`UNSUPPORTED`): LBKPIECE1 and AORRTC, see there. OMPL
2.0.1's bindings expose no EST, SBL or LazyPRM. KPIECE1 and BKPIECE1 work
but cannot keep the valid part of a failed motion: the bindings route the
``checkMotion(s1, s2, lastValid)`` overload to the two-state one and never
fill ``lastValid``.

BITstar: its ``getPlannerData`` puts every sample it lists into a static set
(OMPL's ``ImplicitGraph::getGraphAsPlannerData``, "so the state lives as long
as the program"), and the samples keep the run's SpaceInformation alive. So
nanobind prints "leaked instances" warnings at exit after BITstar runs (the
exit status stays 0), and each BITstar run keeps its samples in memory until
exit: about 1.3 MB per second of planning on paper-2d. The adapter detaches
its callbacks from the problem after every solve, so what stays alive is
OMPL's, never the project's Problem (or a Drake checker behind it). The
other planners release everything at the end of the solve.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from ptm_drake.planners.base import Planner, SearchOutcome, Tree
from ptm_drake.problem import AnyOf, ExactSolution, Problem, Progress, Status, TerminationCondition, path_length

__all__ = [
    "OMPL_PREFIX", "OMPL_PLANNERS", "UNSUPPORTED", "QUERY_POLLED", "POLL_EVERY",
    "OmplOptions", "OmplPlanner", "ExactMotionValidator", "StateValidity",
    "make_ompl_planner", "parse_ompl_options", "seed_ompl", "planner_data_tree",
]

OMPL_PREFIX = "ompl:"

_TESTED = ("RRT", "RRTConnect", "RRTstar", "InformedRRTstar", "SORRTstar", "BITstar",
           "KPIECE1", "BKPIECE1", "PRM", "PRMstar", "FMT", "BFMT")

OMPL_PLANNERS: tuple[str, ...] = tuple(n for n in _TESTED if hasattr(og, n))
"""The ``ompl.geometric`` planners this adapter runs (``"ompl:" + name``)."""

UNSUPPORTED: dict[str, str] = {
    "LBKPIECE1": "it reads the lastValid fraction of checkMotion(s1, s2, lastValid), which the bindings "
                 "never fill for a Python motion validator (uninitialised memory)",
    "AORRTC": "it simplifies its own solutions, so it has no raw solution path, and its PlannerData is empty",
}
"""Planners ``ompl.geometric`` exposes that the adapter refuses, and why."""

QUERY_POLLED = frozenset({"PRM", "PRMstar"})
"""Planners that poll the termination condition from a second thread: for them it is
evaluated at every validity or motion query instead (a Python condition would deadlock)."""

POLL_EVERY = 8
"""Evaluations between two ``pdef.hasExactSolution()`` polls (planners without ``bestCost``)."""

_STATUS = ob.PlannerStatus


@dataclass(frozen=True)
class OmplOptions:
    """Options of an OMPL planner; ``None`` keeps OMPL's own setting.

    Only these two are exposed so that every planner of a benchmark runs with
    OMPL's defaults unless asked otherwise. There is deliberately no
    ``simplify``: the adapter returns OMPL's raw solution path.
    """

    range: float | None = None
    """Maximum length of a motion added to the tree (OMPL's ``setRange``), > 0. None: OMPL's
    self-configuration, 0.2 x the space's maximum extent (its diagonal), which is the
    project's protocol for every planner. Only for planners that have ``setRange``."""
    goal_bias: float | None = None
    """Probability of sampling the goal (OMPL's ``setGoalBias``), in [0, 1]. None: OMPL's
    default (0.05). Only for planners that have ``setGoalBias``."""

    def __post_init__(self):
        if self.range is not None and not (math.isfinite(self.range) and self.range > 0):
            raise ValueError(f"range must be a finite number > 0 or None, got {self.range!r}")
        if self.goal_bias is not None and not (0.0 <= self.goal_bias <= 1.0):
            raise ValueError(f"goal_bias must be in [0, 1] or None, got {self.goal_bias!r}")


def seed_ompl(seed: int) -> None:
    """Seed OMPL's process-wide seed generator; call it before building any OMPL object of a run.

    OMPL refuses 0. After the first call OMPL logs an error saying that random number
    generation "already started"; re-seeding still makes the next run reproducible,
    so just that message is silenced.
    """
    if not 1 <= int(seed) < 2**32:
        raise ValueError(f"OMPL seed must be in [1, 2**32), got {seed!r}")
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed(int(seed))
    finally:
        ou.setLogLevel(level)


class _Run:
    """State the callbacks of one solve share. It refers to no OMPL object that could refer
    back to it (the motion validator and the validity callable live inside OMPL objects: a
    reference back would be a cycle through C++ that nothing collects); ``trip``, the
    terminate() of a PRM run's termination condition, is dropped when the solve returns."""

    def __init__(self, termination: TerminationCondition, progress: Progress):
        self.termination = termination
        self.progress = progress
        self.stopped = False
        self.error: BaseException | None = None
        self.trip = None  # query-polled planners: the C++ condition's terminate()

    def fail(self, exc: BaseException) -> None:
        if self.error is None:
            self.error = exc
        self.stop()

    def stop(self) -> None:
        self.stopped = True
        if self.trip is not None:
            self.trip()

    def evaluate(self) -> bool:
        """Evaluate the termination condition; one that lets the planner go on is an iteration."""
        if self.stopped:
            return True
        if self.termination(self.progress):
            self.stop()
            return True
        self.progress.iterations += 1
        return False


class ExactMotionValidator(ob.MotionValidator):
    """OMPL motion validator that asks the problem's motion validator (counted there).

    ``on_query``, if given, is called before every query (the adapter evaluates the
    termination condition there for :data:`QUERY_POLLED` planners). An exception from the
    check is handed to ``on_error`` when given (and the motion reported invalid), so it
    does not unwind through OMPL; without ``on_error`` it propagates.
    """

    def __init__(self, si, problem: Problem, *, on_query=None, on_error=None):
        super().__init__(si)
        self._dim = problem.space.dim
        self._check_motion = problem.motion.check_motion
        self._on_query = on_query
        self._on_error = on_error

    def checkMotion(self, a, b):  # noqa: N802 (OMPL's name)
        d = self._dim
        return _guarded(lambda: self._check_motion([a[i] for i in range(d)], [b[i] for i in range(d)]),
                        self._on_query, self._on_error)

    def detach(self) -> None:
        """Drop the references to the problem: OMPL may keep this object alive after the run."""
        self._check_motion = _no_motion
        self._on_query = self._on_error = None


class StateValidity:
    """The state validity callable given to OMPL: asks ``problem.validity.is_valid`` (counted
    there); ``on_query`` and ``on_error`` as for :class:`ExactMotionValidator`."""

    def __init__(self, problem: Problem, *, on_query=None, on_error=None):
        self._dim = problem.space.dim
        self._is_valid = problem.validity.is_valid
        self._on_query = on_query
        self._on_error = on_error

    def __call__(self, state) -> bool:
        return _guarded(lambda: bool(self._is_valid([state[i] for i in range(self._dim)])[0]),
                        self._on_query, self._on_error)

    def detach(self) -> None:
        """Drop the references to the problem: OMPL may keep this object alive after the run."""
        self._is_valid = _no_state
        self._on_query = self._on_error = None


def _guarded(query, on_query, on_error) -> bool:
    """Run a checker query called back from OMPL's C++. An exception cannot unwind through
    OMPL, so with ``on_error`` it is handed over (the solve stops and ``OmplPlanner`` re-raises
    it after OMPL returns: nothing is swallowed) and the query answers "invalid"."""
    try:
        if on_query is not None:
            on_query()
        return query()
    except Exception as exc:  # re-raised after the solve, see the docstring
        if on_error is None:
            raise
        on_error(exc)
        return False


def _no_motion(_a, _b) -> bool:
    return False


def _no_state(_states) -> np.ndarray:
    return np.zeros(1, dtype=bool)


def planner_data_tree(data, dim: int) -> Tree:
    """OMPL ``PlannerData`` as one :class:`Tree`: a breadth-first spanning forest of its graph
    (edges taken as undirected), rooted at the start vertices, then the goal vertices, then
    any vertex not reached yet; cost-to-come is the Euclidean length along the forest."""
    n = int(data.numVertices())
    tree = Tree(dim, capacity=max(n, 1))
    if n == 0:
        return tree
    states = np.empty((n, dim))
    rd = range(dim)
    for i in range(n):
        s = data.getVertex(i).getState()
        states[i] = [s[k] for k in rd]
    neighbours: list[list[int]] = [[] for _ in range(n)]
    for i in range(n):
        for j in data.getEdges(i):
            j = int(j)
            neighbours[i].append(j)
            neighbours[j].append(i)
    roots = [int(data.getStartIndex(k)) for k in range(data.numStartVertices())]
    roots += [int(data.getGoalIndex(k)) for k in range(data.numGoalVertices())]
    index = np.full(n, -1, dtype=np.int64)  # PlannerData index -> tree index
    for root in [*roots, *range(n)]:
        if index[root] >= 0:
            continue
        index[root] = tree.add(states[root], -1, 0.0)
        queue = [root]
        while queue:
            nxt = []
            for u in queue:
                iu = int(index[u])
                for v in neighbours[u]:
                    if index[v] < 0:
                        step = float(np.linalg.norm(states[v] - states[u]))
                        index[v] = tree.add(states[v], iu, tree.costs[iu] + step)
                        nxt.append(v)
            queue = nxt
    return tree


def _stops_at_first_solution(termination: TerminationCondition) -> bool:
    """True when ``termination`` is ExactSolution() or an AnyOf including it (at any depth)."""
    if isinstance(termination, ExactSolution):
        return True
    if isinstance(termination, AnyOf):
        return any(_stops_at_first_solution(c) for c in termination.conditions)
    return False


class OmplPlanner(Planner):
    """An ``ompl.geometric`` planner run on the project's Problem (see the module docstring)."""

    name = "ompl"

    def __init__(self, planner: str, *, rng: np.random.Generator, options: OmplOptions | None = None):
        ompl_name = planner[len(OMPL_PREFIX):] if planner.startswith(OMPL_PREFIX) else planner
        _check_name(ompl_name)
        super().__init__(rng=rng, options=options)
        if not isinstance(self.options, OmplOptions):
            raise TypeError(f"options must be OmplOptions, got {type(self.options).__name__}")
        self.ompl_name = ompl_name
        self.name = OMPL_PREFIX + ompl_name
        cls = getattr(og, ompl_name)
        for field, setter in (("range", "setRange"), ("goal_bias", "setGoalBias")):
            if getattr(self.options, field) is not None and not hasattr(cls, setter):
                have = ", ".join(n for n in OMPL_PLANNERS if hasattr(getattr(og, n), setter))
                raise ValueError(f"{self.name} has no option {field} (no {setter}; planners with it: {have})")

    @classmethod
    def default_options(cls):
        return OmplOptions()

    def _search(self, problem: Problem, termination: TerminationCondition, progress: Progress) -> SearchOutcome:
        space_lo, space_hi = problem.space.lower, problem.space.upper
        if not (np.all(np.isfinite(space_lo)) and np.all(np.isfinite(space_hi))):
            raise ValueError(f"{self.name} needs finite space bounds, got {space_lo} .. {space_hi}")
        seed = int(self.rng.integers(1, 2**31 - 1))
        seed_ompl(seed)  # before any OMPL object of this run exists
        level = ou.getLogLevel()
        if level.value < ou.LOG_WARN.value:
            ou.setLogLevel(ou.LOG_WARN)  # OMPL's per-run info lines; warnings and errors still show
        try:
            return self._run(problem, termination, progress, seed)
        finally:
            ou.setLogLevel(level)

    def _run(self, problem: Problem, termination: TerminationCondition, progress: Progress,
             seed: int) -> SearchOutcome:
        dim = problem.space.dim
        run = _Run(termination, progress)
        query_polled = self.ompl_name in QUERY_POLLED
        on_query = run.evaluate if query_polled else None

        space = ob.RealVectorStateSpace(dim)
        bounds = ob.RealVectorBounds(dim)
        for i in range(dim):
            bounds.setLow(i, float(problem.space.lower[i]))
            bounds.setHigh(i, float(problem.space.upper[i]))
        space.setBounds(bounds)
        setup = og.SimpleSetup(space)
        si = setup.getSpaceInformation()
        rd = range(dim)
        state_valid = StateValidity(problem, on_query=on_query, on_error=run.fail)
        motion_valid = ExactMotionValidator(si, problem, on_query=on_query, on_error=run.fail)
        setup.setStateValidityChecker(state_valid)
        si.setMotionValidator(motion_valid)
        start, goal = space.allocState(), space.allocState()
        for i in range(dim):
            start[i] = float(problem.start[i])
            goal[i] = float(problem.goal[i])
        setup.setStartAndGoalStates(start, goal, float(problem.goal_tolerance))
        objective = ob.PathLengthOptimizationObjective(si)
        if query_polled and _stops_at_first_solution(termination):
            objective.setCostThreshold(objective.infiniteCost())
        setup.setOptimizationObjective(objective)
        planner = getattr(og, self.ompl_name)(si)
        if self.options.range is not None:
            planner.setRange(float(self.options.range))
        if self.options.goal_bias is not None:
            planner.setGoalBias(float(self.options.goal_bias))
        setup.setPlanner(planner)
        try:
            setup.setup()
        except RuntimeError as exc:  # ompl::Exception: the space or planner refuses its configuration
            raise ValueError(f"OMPL rejected the problem for {self.name}: {exc}") from exc

        if query_polled:
            ptc = ob.plannerNonTerminatingCondition()  # C++ only; tripped from the query callbacks
            run.trip = ptc.terminate
        else:
            ptc = ob.PlannerTerminationCondition(self._polling_condition(run, planner, setup.getProblemDefinition()))
        try:
            ompl_status = setup.solve(ptc)
        finally:
            run.trip = None
            # BITstar's getPlannerData keeps its samples, and through them this run's
            # SpaceInformation, alive until exit (a static set in OMPL's ImplicitGraph):
            # keep the problem out of what it retains.
            state_valid.detach()
            motion_valid.detach()
        search_time = progress.elapsed
        del ptc
        if run.error is not None:
            raise run.error

        kind = ompl_status.getStatus()
        pdef = setup.getProblemDefinition()
        extra = {"ompl_seed": seed, "ompl_status": str(ompl_status)}
        data = ob.PlannerData(si)
        setup.getPlannerData(data)
        trees = [planner_data_tree(data, dim)]
        del data
        empty = np.zeros((0, dim))
        if pdef.hasExactSolution():
            sol = setup.getSolutionPath()  # OMPL's raw path, never simplified
            path = np.array([[sol.getState(k)[i] for i in rd] for k in range(sol.getStateCount())])
            progress.solved = True
            progress.best_length = min(progress.best_length, path_length(path))
            return SearchOutcome(Status.EXACT_SOLUTION, path, trees, search_time, extra=extra)
        if kind == _STATUS.INVALID_START:
            status = Status.INVALID_START
        elif kind == _STATUS.INVALID_GOAL:
            status = Status.INVALID_GOAL
        elif kind == _STATUS.INFEASIBLE:
            status = Status.NO_SOLUTION
        elif kind in (_STATUS.TIMEOUT, _STATUS.APPROXIMATE_SOLUTION, _STATUS.EXACT_SOLUTION, _STATUS.UNKNOWN):
            status = Status.TIMEOUT
        else:  # UNRECOGNIZED_GOAL_TYPE, CRASH, ABORT: not a planning outcome
            raise RuntimeError(f"{self.name}: OMPL returned {ompl_status}")
        return SearchOutcome(status, empty, trees, search_time, extra=extra)

    def _polling_condition(self, run: _Run, planner, pdef):
        """The Python callable OMPL polls: progress bookkeeping, then the termination condition."""
        progress = run.progress
        best_cost = getattr(planner, "bestCost", None)
        notify = self._notify
        countdown = [POLL_EVERY]

        def poll():
            if best_cost is not None:
                c = best_cost().value()
                if c < progress.best_length:  # inf until the first exact solution
                    progress.solved = True
                    progress.best_length = c
                    notify(progress, [])
            else:
                countdown[0] -= 1
                if countdown[0] <= 0:
                    countdown[0] = POLL_EVERY
                    if pdef.hasExactSolution():
                        progress.solved = True

        def condition() -> bool:
            if run.stopped:
                return True
            try:
                poll()
                return run.evaluate()
            except Exception as exc:  # cannot unwind through OMPL: stop, re-raised after the solve
                run.fail(exc)
                return True

        return condition


def _check_name(ompl_name: str) -> None:
    if ompl_name in OMPL_PLANNERS:
        return
    if ompl_name in UNSUPPORTED:
        raise ValueError(f"planner {OMPL_PREFIX}{ompl_name} is not supported: {UNSUPPORTED[ompl_name]}")
    raise ValueError(f"unknown OMPL planner {OMPL_PREFIX}{ompl_name} (known: "
                     f"{', '.join(OMPL_PREFIX + n for n in OMPL_PLANNERS)})")


def parse_ompl_options(planner: str, overrides: dict[str, object]) -> OmplOptions:
    """:class:`OmplOptions` with ``overrides`` applied (strings parsed; "none" keeps OMPL's default)."""
    _check_name(planner[len(OMPL_PREFIX):] if planner.startswith(OMPL_PREFIX) else planner)
    fields = [f.name for f in dataclasses.fields(OmplOptions)]
    values = {}
    for key, raw in overrides.items():
        if key not in fields:
            raise ValueError(f"planner {planner!r} has no option {key!r} (options: {', '.join(fields)})")
        values[key] = _optional_float(raw, key)
    return OmplOptions(**values)


def _optional_float(raw, key: str) -> float | None:
    if raw is None:
        return None
    if isinstance(raw, str):
        text = raw.strip()
        if text.lower() in ("none", "null", "default", ""):
            return None
        try:
            return float(text)
        except ValueError:
            raise ValueError(f"option {key}: expected a number or none, got {raw!r}") from None
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise ValueError(f"option {key}: expected a number or none, got {raw!r}")
    return float(raw)


def make_ompl_planner(name: str, *, rng: np.random.Generator | int, options: OmplOptions | None = None,
                      **overrides) -> OmplPlanner:
    """``make_planner`` for ``"ompl:<Name>"``; ``rng`` may be a Generator or a seed."""
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    if options is None:
        options = parse_ompl_options(name, overrides)
    elif overrides:
        options = dataclasses.replace(options, **overrides)
    return OmplPlanner(name, rng=rng, options=options)
