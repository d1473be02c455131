"""IRPA: the improved RRT of the PTM algorithm.

C. Cui, Z. Wang, J. Sui et al., "An improved RRT behavioral planning method
for robots based on PTM algorithm", Scientific Reports 14, 21776 (2024),
doi:10.1038/s41598-024-72616-4.

The paper's equations are lost; this is our reading, argued in docs/irpa.md.
Each component can be switched off in :class:`IRPAOptions` for ablation:

* ``adaptive_step`` - the step "within the safety limit curve": the safety
  circle around x_near has the real-time safety radius R = clearance(x_near)
  (distance to the nearest extended area O'_i), and the step is
  clip(R + k_t, step_min, step_max), with the equilibrium error constant
  k_t = gain * step * cos(angle between the expansion and the goal
  direction): positive when the move approaches the goal, negative when it
  deviates. A step shorter than R stays inside the safety circle, where the
  clearance certifies the motion without a collision check.
* ``gating`` - excitation p (goal attraction) and inhibition q (obstacle
  repulsion) gate the expansion: x_new is kept when the potential
  Phi = |x - goal| + w * sum_j max(0, rho - c_j(x)) (c_j the clearance to
  obstacle j) decreases from x_near to x_new. After ``max_rejections``
  consecutive rejections one expansion is accepted as plain RRT would, so
  the planner stays probabilistically complete.
* ``barrier_marks`` - the complex obstacle function marks explored
  positions: a candidate inside the extended area (radius
  ``barrier_radius``) of an existing node gets ch = inf and is rejected, so
  the tree does not explore the same place twice. (The d_safe inflation of
  real obstacles is part of the problem and always applies.)
* ``goal_connect`` - a new node that is the closest to the goal so far tries
  the straight line to the goal.
* ``use_sensors`` - the deployed visual sensors (the problem's, or a greedy
  max-coverage deployment of ``auto_sensor_count`` sensors when the problem
  has none) mark covered waypoints and define dead zones. Without them no
  waypoint is marked and there are no dead zones, so the two sensor
  strategies below have nothing to act on.
* ``backtracking`` - path-marking backtracking (Theorem 2, Fig. 8).
* ``dead_zone_backtracking`` - once the sensor strategies converge, the same
  backtracking rounds from the dead-zone waypoints too (the sensors see part of
  a large map only; docs/irpa.md).
* ``dead_zone_simplification`` - dead-zone path simplification (Table 2),
  and pruning of tree nodes in dead zones that failed to expand
  ``dead_end_failures`` times (closed dead zones) from later nearest-node
  selection.

* ``escape`` - when the gated tree stops approaching the goal for
  ``stall_iterations`` iterations (a trap, a maze, a window the potential
  leads away from), a goal-rooted tree joins the search and the two trees
  grow towards each other RRT-Connect style with the same safety-circle
  steps (docs/irpa.md, "Escaping local minima"). RRT-Connect is
  probabilistically complete, so IRPA is too, whatever its gating does.

Both sensor strategies run on the path resampled every ``backtrack_step``
and repeat until the path length changes by less than ``refine_tolerance``
(the paper's Path_er and its 0.01 threshold).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
from dataclasses import dataclass

import numpy as np

from ptm_drake.config import ConfigError
from ptm_drake.geometry import _geometry_kernels
from ptm_drake.learning.features import LABELS, branch_sequence, expansion_features
from ptm_drake.planners import compiled
from ptm_drake.planners.base import Planner, SearchOutcome, Tree, UniformBatchSampler, resolve_length, resolve_range, check_options
from ptm_drake.postprocess import EXPENSIVE_MIN_GAIN, refine
from ptm_drake.problem import Problem, Progress, Status, TerminationCondition
from ptm_drake.sensors import _BRUTE_FORCE as _SENSORS_ONE_BY_ONE
from ptm_drake.sensors import (CELLS_PER_RADIUS, GridBudgetError, SensorField, WorkspaceSlice, deploy_greedy,
                               occupancy_grid)
from ptm_drake.space import ClearanceOracle, ObstacleValidityChecker

__all__ = ["IRPA", "IRPAOptions"]


@dataclass(frozen=True)
class IRPAOptions:
    step: float | None = None
    """The fixed step when ``adaptive_step`` is off (also the goal-connection radius then).
    None: the range every planner gets by default, 0.2 x the space's maximum extent
    (OMPL's self-configured range; docs/benchmarking.md)."""
    goal_bias: float = 0.1
    """Probability of sampling the goal (the paper's traditional RRT uses 0.1)."""
    adaptive_step: bool = True
    """Step within the safety limit curve: clip(R + k_t, step_min, step_max)."""
    step_min: float | None = None
    """Shortest adaptive step; at most ``step_max``. None: 0.5 u, u the scene's length unit
    (the space's maximum extent / 59.68, the paper map's; ``ptm_drake.space.length_unit``):
    0.5 on the paper map, 0.84 % of the extent anywhere."""
    step_max: float | None = None
    """Longest adaptive step: IRPA's range. None: 0.2 x the space's maximum extent, as for
    every other planner."""
    equilibrium_gain: float = 2.0
    """k_t = equilibrium_gain * step_min * cos(angle to the goal direction)."""
    certify: bool = True
    """Safety-circle certification: a motion shorter than the sum of its endpoints'
    clearances is accepted without a motion check (counted as a clearance query). Off:
    every motion goes to the motion validator."""
    gating: bool = True
    """Excitation/inhibition gating of expansions."""
    potential: str = "length"
    """Gating potential: "length" (ours, docs/irpa.md) or "ratio" (the notes'
    p - q with p = 1/(|x - goal| + eps), q = sum_j 1/(c_j + eps))."""
    inhibition_band: float | None = None
    """rho: obstacles inhibit within this clearance. None: 1.0 u (1 on the paper map)."""
    inhibition_weight: float = 1.0
    """w: weight of the inhibition term in Phi (a length per length)."""
    max_rejections: int = 10
    """After this many consecutive gated rejections one expansion is accepted."""
    barrier_marks: bool = True
    """Complex obstacle function on explored positions (reject re-exploration)."""
    barrier_radius: float | None = None
    """Radius of the extended area around each explored node (at most half the
    shortest step, step_min, so that a shortest move is never marked by its own parent).
    None: 0.25 u (0.25 on the paper map)."""
    goal_connect: bool = True
    """A new closest-to-goal node tries the straight line to the goal."""
    use_sensors: bool = True
    """Use the visual sensors (the problem's, or an automatic deployment)."""
    auto_sensor_count: int = 12
    auto_sensor_radius: float | None = None
    """Radius of the automatically deployed sensors. None: 5.0 u (5 on the paper map)."""
    auto_sensor_resolution: float | None = None
    """Cell size of the automatic deployment's grid. None: from the scene, the larger of
    the size that tiles the bounds in ``ptm_drake.sensors.GRID_CELLS`` cells and
    auto_sensor_radius / 5 in 2D, / 4 in 3D (``AUTO_CELLS_PER_RADIUS``; at most 1/16 of the
    longest extent); an explicit one needing more than
    ``ptm_drake.sensors.MAX_GRID_CELLS`` cells is refused when planning."""
    backtracking: bool = True
    """Path-marking backtracking from sensor-marked waypoints."""
    dead_zone_simplification: bool = True
    """Dead-zone path simplification and dead-end pruning."""
    dead_end_failures: int = 3
    """Failed expansions after which a dead-zone node is pruned."""
    backtrack_step: float | None = None
    """Resampling step of the path for backtracking. None: 0.2 u (the paper's 0.2 on its map)."""
    refine_tolerance: float | None = None
    """Stop refining when the length changes less than this. None: 0.01 u (the paper's 0.01
    on its map)."""
    max_refine_rounds: int = 30
    dead_zone_backtracking: bool = True
    """After the sensor strategies converge, backtracking from the dead-zone waypoints too
    (each one no sensor sees is marked), the same rounds to the same ``refine_tolerance``:
    the sensors see part of a large map only, and dead-zone simplification keeps a dead
    stretch whose direct link is blocked as it is, detours included (docs/irpa.md, "Dead-zone
    backtracking"). Needs ``backtracking``."""
    screening: str = ""
    """Learned screening with a Classification LSTM: "" (off), "pretrained" (the
    model shipped in the package) or the path of a saved model. Candidates the
    model classifies as dead end or collision (posterior >= its theta) are
    dropped before their collision check."""
    screen_theta: float = 0.9
    """Posterior a screened-out decision needs (the model's own theta gates its
    output; screening a move away needs more confidence than that)."""
    screen_classes: str = "dead_end,collision"
    """Predicted classes that drop a candidate (comma-separated label names)."""
    screen_batch: int = 1
    """Candidates proposed against the same tree and screened in one model call."""
    screen_max_rejections: int = 10
    """After this many screened-out candidates in a row one is decided anyway
    (the learned screen may be wrong; completeness must not depend on it)."""

    escape: str = "connect"
    """What IRPA does when its gated search stalls: "connect" (a goal-rooted tree joins and
    the trees grow towards each other, RRT-Connect style) or "off" (the paper's single gated
    tree only)."""
    stall_iterations: int = 100
    """Iterations in a row without a new closest approach to the goal after which the escape
    starts."""

    def __post_init__(self):
        for name, allowed in (("potential", ("length", "ratio")), ("escape", ("connect", "off"))):
            if getattr(self, name) not in allowed:
                raise ValueError(f"IRPAOptions.{name} must be one of {', '.join(map(repr, allowed))}, "
                                 f"got {getattr(self, name)!r}")
        if self.step_min is not None and self.step_max is not None and self.step_min > self.step_max:
            raise ValueError(f"IRPAOptions.step_min ({self.step_min!r}) must be at most step_max ({self.step_max!r})")
        check_options(self, stall_iterations="count", step="length", goal_bias="fraction", adaptive_step="flag", step_min="length", step_max="length", equilibrium_gain="nonnegative", certify="flag", gating="flag", inhibition_band="nonnegative", inhibition_weight="nonnegative", max_rejections="count0", barrier_marks="flag", barrier_radius="nonnegative", goal_connect="flag", use_sensors="flag", auto_sensor_count="count", auto_sensor_radius="length", auto_sensor_resolution="length", backtracking="flag", dead_zone_backtracking="flag", dead_zone_simplification="flag", dead_end_failures="count", backtrack_step="length", refine_tolerance="nonnegative", max_refine_rounds="count0", screen_theta="fraction", screen_batch="count", screen_max_rejections="count0")

    def resolve(self, space) -> "IRPAOptions":
        """These options with every length that is None made concrete for ``space``: the
        ranges (``step``, ``step_max``: 0.2 x the maximum extent) and the lengths in the
        scene's unit u (``step_min``, ``barrier_radius``, ``inhibition_band``,
        ``auto_sensor_radius``, ``backtrack_step``, ``refine_tolerance``; their
        docstrings). ``auto_sensor_resolution`` stays None: the grid sizes itself."""
        return _resolved(self, float(space.extent), float(space.length_unit))


@functools.lru_cache(maxsize=64)
def _resolved(options: IRPAOptions, extent: float, unit: float) -> IRPAOptions:
    """IRPAOptions.resolve for a space of this maximum extent and length unit (all it depends
    on; a robot space states its unit, ``RealVectorSpace(unit=...)``). Cached: a
    resolve re-checks every option (dataclasses.replace) and measured the extent nine times,
    0.18 ms of paper-2d's ~1.3 ms solve; equal options (a sweep's runs) share the result."""
    space = types.SimpleNamespace(extent=extent, length_unit=unit)
    lengths = {name: resolve_length(getattr(options, name), paper, space) for name, paper in PAPER_LENGTHS.items()}
    return dataclasses.replace(options, step=resolve_range(options.step, space),
                               step_max=resolve_range(options.step_max, space), **lengths)


PAPER_LENGTHS = {"step_min": 0.5, "barrier_radius": 0.25, "inhibition_band": 1.0, "auto_sensor_radius": 5.0,
                 "backtrack_step": 0.2, "refine_tolerance": 0.01}
"""IRPA's length options as they were on the paper map: their defaults there; elsewhere these
values times the scene's length unit (:meth:`IRPAOptions.resolve`)."""

_POTENTIAL_EPS = 1e-6
"""The ratio potential's 1/(d + eps) guard, in the scene's length unit."""


_irpa_move = getattr(_geometry_kernels, "irpa_move", None)
"""The compiled adaptive move (None without the kernels, or with a stale build)."""


def _out_of_time(termination: TerminationCondition, progress: Progress) -> bool:
    """Whether ``termination`` would stop a search that had done nothing yet at this elapsed
    time: the time budget alone. The refinement after a solution asks this, not the
    condition itself, which a solution (ExactSolution) or the last iteration may satisfy."""
    return termination(Progress(start_time=progress.start_time))


@dataclass(frozen=True, slots=True)
class _Candidate:
    """An expansion of the start tree: made by ``propose``, decided by ``decide``."""

    i_near: int
    """Index of the tree node it extends."""
    x_new: np.ndarray
    length: float
    """|x_new - x_near|."""
    radius_near: float
    """The safety radius R of x_near (0 when no clearance is known)."""
    goal_distance: float
    clearances: np.ndarray | None
    """Per-obstacle clearances at x_new (None without a clearance oracle)."""
    potential: float
    """The gating potential Phi at x_new."""
    radius_new: float
    """The safety radius at x_new (<= 0: inside an extended area)."""
    in_dead_zone: bool
    known_invalid: bool
    """x_new lies inside an extended area: rejected without a motion check."""
    features: np.ndarray | None
    """Its expansion features (learning and screening only)."""
    sequence: np.ndarray | None
    """The branch sequence the Classification LSTM sees (learning and screening only)."""
    iteration: int


class _NodeRecords:
    """IRPA's records of the start tree's nodes, in numpy arrays grown by doubling: the
    Python loop and the compiled one (``GatedIrpa`` in _planner_loops.pxi) read and write
    the same arrays. Entry k belongs to start-tree node k."""

    FIELDS = (("radii", np.float64), ("goal_dist", np.float64), ("phi", np.float64),
              ("failures", np.int64), ("dead_pen", np.float64), ("in_dead_zone", np.uint8))
    """radii: the safety radius R (0 when no clearance is known); goal_dist: |x - goal|;
    phi: the gating potential; failures: failed expansions from the node; dead_pen: +inf
    once the node is pruned; in_dead_zone: no sensor sees it."""

    CAPACITY = 1024
    """Entries of a new record set (doubled when full)."""

    def __init__(self):
        self.size = 0
        for name, dtype in self.FIELDS:
            setattr(self, name, np.zeros(self.CAPACITY, dtype=dtype))

    def grow(self) -> None:
        """Double the capacity (the compiled loop calls it when the arrays are full)."""
        for name, dtype in self.FIELDS:
            old = getattr(self, name)
            setattr(self, name, np.concatenate([old, np.zeros(len(old), dtype=dtype)]))

    def append(self, radius: float, goal_distance: float, potential: float, in_dead_zone: bool) -> None:
        """The next node's records (no failures, not pruned)."""
        k = self.size
        if k == len(self.radii):
            self.grow()
        self.radii[k], self.goal_dist[k], self.phi[k], self.in_dead_zone[k] = \
            radius, goal_distance, potential, in_dead_zone
        self.size = k + 1


AUTO_CELLS_PER_RADIUS = {3: 4}
"""Cells per sensor radius of the automatic deployment's grid, by dimension (the others:
``sensors.CELLS_PER_RADIUS``, 5). In 3D a grid of 4 covers what one of 5 does (the free
space a reference grid of 8 sees covered: window-3d 0.166 against 0.164, window-3d-double
0.195 against 0.193, clutter-3d-350 0.262 against 0.263) in half the CPU (2.0 -> 1.0, 2.1 ->
1.1, 2.6 -> 1.4 ms); in 2D the deployment costs 0.3 ms either way and keeps its grid
(docs/irpa.md, "The 3D grid at radius / 4")."""


def auto_sensor_deployment(problem: Problem, options: IRPAOptions, *, should_stop=None) -> SensorField | None:
    """IRPA's automatic deployment on a problem without sensors: ``auto_sensor_count`` sensors of
    ``auto_sensor_radius`` placed greedily (``sensors.deploy_greedy``) on the grid of
    ``auto_sensor_resolution`` (None: the automatic one, ``AUTO_CELLS_PER_RADIUS``) over the
    problem's ``workspace_axes`` (the other coordinates at the start's; every coordinate when
    None). None when ``should_stop`` said stop; ``ConfigError`` for a resolution past the grid
    budget."""
    # The one length this needs, as resolve() gives it (a whole resolve() re-checks every
    # option: ~0.17 ms in the timed solve).
    radius = resolve_length(options.auto_sensor_radius, PAPER_LENGTHS["auto_sensor_radius"], problem.space)
    axes = problem.workspace_axes
    validity, lower, upper = problem.validity, problem.space.lower, problem.space.upper
    if axes is not None:
        # Visual sensors see positions: a robot base's (x, y) grid, not (x, y, theta)
        # (held-out bugtrap-cup-reversed, base: 1500 Drake state checks in 46 ms instead of 5760 in 0.2 s).
        validity = WorkspaceSlice(validity, axes, problem.start)
        lower, upper = lower[list(axes)], upper[list(axes)]
    try:
        grid = occupancy_grid(validity, lower, upper, options.auto_sensor_resolution, radius=radius,
                              should_stop=should_stop,
                              cells_per_radius=AUTO_CELLS_PER_RADIUS.get(len(lower), CELLS_PER_RADIUS))
    except GridBudgetError as exc:
        # A ConfigError (a ValueError): the command line reports it as the user's error.
        raise ConfigError("IRPAOptions", "auto_sensor_resolution", str(exc)) from None
    if grid is None:
        return None
    return deploy_greedy(grid, options.auto_sensor_count, radius, should_stop=should_stop, axes=axes)


class IRPA(Planner):
    name = "irpa"

    @classmethod
    def default_options(cls):
        return IRPAOptions()

    def __init__(self, *, rng: np.random.Generator, options=None, recorder=None):
        """``recorder``, if given, sees every expansion step (see ptm_drake.learning.dataset)."""
        super().__init__(rng=rng, options=options)
        self.recorder = recorder
        self.screener = None
        unknown = [c for c in self.options.screen_classes.split(",") if c.strip() and c.strip() not in LABELS]
        if unknown:
            raise ValueError(f"IRPAOptions.screen_classes: unknown class {unknown[0]!r} (classes: {', '.join(LABELS)})")
        if self.options.screening:
            from ptm_drake.learning.screening import load_screener

            self.screener = load_screener(self.options.screening)

    def _sensors(self, problem: Problem, should_stop=None) -> SensorField | None | bool:
        """The sensors IRPA uses; False when ``should_stop`` ended an automatic deployment."""
        if not self.options.use_sensors:
            return None
        if problem.sensors is not None:
            return problem.sensors
        if problem.workspace_axes is None and problem.space.dim > 3:
            # Visual sensors cover a 2D/3D workspace; a joint space has none to deploy.
            return None
        sensors = auto_sensor_deployment(problem, self.options, should_stop=should_stop)
        return False if sensors is None else sensors

    def _search(self, problem: Problem, termination: TerminationCondition, progress: Progress) -> SearchOutcome:
        if self.options.goal_connect and problem.motion.check_motion(problem.start, problem.goal):
            # The straight start-goal segment: no sensor field is deployed for it, as its
            # refinement cannot shorten a two-point path (arena-b2-0: 1.3 -> 0.5 ms).
            return _Search(self, problem, progress, None, termination).finish_at(0, with_goal=True)
        sensors = self._sensors(problem, lambda: termination(progress))
        if sensors is False:  # the time ran out while the sensors were being deployed
            tree = Tree(problem.space.dim)
            tree.add(problem.start, -1, 0.0)
            return SearchOutcome(Status.TIMEOUT, np.zeros((0, problem.space.dim)), [tree], progress.elapsed,
                                 extra={"sensors": 0, "sensor_deployment": "interrupted"})
        search = _Search(self, problem, progress, sensors, termination)
        outcome = None
        while outcome is None and not termination(progress):
            if progress.iterations:
                self._notify(progress, search.trees)
            if search.escaping:
                outcome = search.escape_compiled(termination) if search.compiled_escape else search.escape_round()
            elif self.screener is None:
                outcome = search.gated_compiled(termination) if search.compiled_gated else search.gated_iteration()
            else:
                outcome = search.screened_batch(termination)
        return outcome if outcome is not None else search.timeout()


class _Search:
    """One IRPA solve: the start tree with its per-node records, the goal tree of the
    escape, the counters, and the steps of an iteration (propose, gate, decide, commit,
    finish)."""

    def __init__(self, planner: IRPA, problem: Problem, progress: Progress, sensors: SensorField | None,
                 termination: TerminationCondition | None = None):
        o = self.o = planner.options.resolve(problem.space)
        self.termination = termination
        self.planner, self.problem, self.progress, self.sensors = planner, problem, progress, sensors
        space = problem.space
        self.goal, self.motion = problem.goal, problem.motion
        self.goal_list = problem.goal.tolist()
        self.lower, self.upper = space.lower, space.upper
        self.bounds_lower, self.bounds_upper = space.lower.tolist(), space.upper.tolist()
        self.recorder = planner.recorder
        self.screener = planner.screener
        self.track = self.recorder is not None
        # Clearances are asked for only by the components that use them: with every
        # component off, IRPA asks exactly what Goal-bias RRT asks.
        wants_clearance = o.adaptive_step or o.gating or o.certify or self.track or self.screener is not None
        oracle = problem.validity if wants_clearance and isinstance(problem.validity, ClearanceOracle) else None
        self.oracle = oracle
        self.adaptive = o.adaptive_step and oracle is not None
        self.gating = o.gating and oracle is not None
        self.certify = o.certify and oracle is not None
        self.prune = o.dead_zone_simplification and sensors is not None
        self.length_potential = o.potential == "length"
        self.step_max = o.step_max
        self.step_min = min(o.step_min, self.step_max)
        self.step_fixed = o.step
        self.eps = _POTENTIAL_EPS * space.length_unit
        # Nodes other than the closest so far try the goal within one (shortest) step.
        self.connect_radius = self.step_min if self.adaptive else self.step_fixed
        # The marks may not cover the shortest step: a move of step_min from x_near
        # would land in x_near's own mark, and near obstacles (where the adaptive
        # step is step_min) the tree could never grow.
        self.barrier_r2 = min(o.barrier_radius, 0.5 * (self.step_min if self.adaptive else self.step_fixed)) ** 2
        self.need_seq = self.track or self.screener is not None
        self.seq_len = self.recorder.seq_len if self.track else (self.screener.seq_len if self.screener else 0)
        self.drop_classes = {LABELS.index(c.strip()) for c in o.screen_classes.split(",") if c.strip()}
        self.sampler = UniformBatchSampler(planner.rng, self.lower, self.upper)
        self.extra = {"gated_rejections": 0, "barrier_rejections": 0, "certified_motions": 0, "pruned_nodes": 0}
        self.rejections = 0
        self.screen_rejections = 0
        self.n_dead = 0
        self._init_start_tree()
        self.best_goal_dist = float(self.rec.goal_dist[0])
        self.r_goal = self._probe(self.goal, 0.0)[0]
        # The escape (docs/irpa.md): a goal-rooted tree, created when the gated search stalls.
        self.closest = float(self.rec.goal_dist[0])  # the tree's closest approach to the goal
        self.approached = False  # a new closest approach in this iteration
        self.stalled = 0
        self.escaping = False
        self.goal_tree: Tree | None = None
        self.compiled_escape = False
        self.goal_radii: list[float] = []
        self.extend_start_next = True
        self.compiled_gated = self._compiled_gated()
        self.extra["gated_loop"] = "compiled" if self.compiled_gated else "python"

    def _init_start_tree(self) -> None:
        start = self.problem.start
        self.tree = Tree(self.problem.space.dim)
        self.tree.add(start, -1, 0.0)
        goal_distance = float(np.linalg.norm(self.goal - start))
        r_start, phi_start, c_start = self._probe(start, goal_distance)
        self.rec = _NodeRecords()
        self.rec.append(r_start, goal_distance, phi_start, self._dead_zone(start))
        if self.track:
            self.recorder.begin(self.problem)
        self.node_features = []
        if self.need_seq:
            self.node_features = [self._features(start, start, self.rec.radii[0], c_start, self.rec.in_dead_zone[0])]

    @property
    def trees(self) -> list[Tree]:
        return [self.tree] if self.goal_tree is None else [self.tree, self.goal_tree]

    # -- small queries ------------------------------------------------------------------

    def _probe(self, x, goal_distance: float):
        """(safety radius R, gating potential Phi, per-obstacle clearances or None) at x.

        R is the clearance (0 when no clearance is known, inf with no obstacle). The
        per-obstacle clearances are asked for only where they are used (learning features,
        the "ratio" potential); otherwise one query gives R and the inhibition term.
        """
        o, oracle = self.o, self.oracle
        if oracle is None:
            return 0.0, goal_distance if self.length_potential else -1.0 / (goal_distance + self.eps), None
        if self.need_seq or not self.length_potential:
            c = oracle.obstacle_clearances(x)[0]
            radius = float(c.min()) if c.size else math.inf
            if self.length_potential:
                phi = goal_distance + o.inhibition_weight * float(np.maximum(o.inhibition_band - c, 0.0).sum())
            else:
                q = float((1.0 / (np.maximum(c, 0.0) + self.eps)).sum())
                phi = -(1.0 / (goal_distance + self.eps) - q)
            return radius, phi, c
        clearance, inhibition = oracle.clearance_and_inhibition(x, o.inhibition_band)
        return float(clearance[0]), goal_distance + o.inhibition_weight * float(inhibition[0]), None

    def _dead_zone(self, x) -> bool:
        """Whether x lies in a dead zone; asked only where it is used (pruning, features)."""
        if self.sensors is None or not (self.prune or self.need_seq):
            return False
        return bool(self.sensors.dead_zone(x)[0])

    def _features(self, x_near, x_new, radius_near, clearances_new, in_dead_zone):
        return expansion_features(
            x_near, x_new, self.goal, self.lower, self.upper, radius_near=radius_near,
            clearances_new=clearances_new, covered=not in_dead_zone, step_max=self.step_max,
            inhibition_band=self.o.inhibition_band)

    def _in_bounds(self, x) -> bool:
        return all(lo <= v <= hi for lo, v, hi in zip(self.bounds_lower, x.tolist(), self.bounds_upper))

    def _adaptive_step(self, radius: float, cos_goal: float) -> float:
        """clip(R + k_t, step_min, step_max): the step within the safety limit curve."""
        if not self.adaptive:
            return self.step_fixed
        step = radius + self.o.equilibrium_gain * self.step_min * cos_goal
        return min(max(step, self.step_min), self.step_max)

    def _motion_free(self, a, b, length: float, radius_a: float, radius_b: float) -> bool:
        """The motion a -> b: certified by the two safety circles, or checked."""
        if self.certify and length < radius_a + radius_b and self._in_bounds(b):
            self.extra["certified_motions"] += 1
            return True
        return self.motion.check_motion(a, b)

    # -- the paper's gated iteration: propose, gate, decide, commit ------------------------

    def gated_iteration(self) -> SearchOutcome | None:
        self.progress.iterations += 1
        cand = self.propose()
        outcome = self.decide(cand) if cand is not None else None
        self._count_stall()
        return outcome

    def _compiled_gated(self):
        """(GatedIrpa, MotionLoop, iteration cap) when the gated iteration may run in compiled
        code, else None: a problem the compiled loops take (compiled.usable), IRPA's clearance
        oracle (if it asks one) an ObstacleValidityChecker on compiled kernels, the "length"
        potential, no recorder or screener, and when dead zones are used at most
        sensors._BRUTE_FORCE sensors (SensorField.covered's one-point test)."""
        dim = self.problem.space.dim
        if self.termination is None or self.need_seq or not self.length_potential:
            return None
        found = compiled.usable(self.planner, self.problem, self.termination)
        oracle = self._oracle_kernels()
        if found is None or oracle is False:
            return None
        positions, radii, axes = np.zeros((0, dim)), np.zeros(0), np.arange(dim)
        if self.prune:
            sensors = self.sensors
            positions, radii = sensors.positions, sensors.radii
            axes = np.arange(dim) if sensors.axes is None else np.array(sensors.axes)
            if len(sensors) > _SENSORS_ONE_BY_ONE or len(axes) != positions.shape[1] or not np.all((axes >= 0) & (axes < dim)):
                return None
        o = self.o
        gated = compiled._kernels.GatedIrpa(
            self.goal, self.lower, self.upper, oracle, positions, radii, axes, goal_bias=o.goal_bias,
            adaptive=self.adaptive, gain=o.equilibrium_gain, step_min=self.step_min, step_max=self.step_max,
            step_fixed=self.step_fixed, gating=self.gating, max_rejections=o.max_rejections,
            barrier_marks=o.barrier_marks, barrier_r2=self.barrier_r2, band=o.inhibition_band,
            weight=o.inhibition_weight, certify=self.certify, prune=self.prune,
            dead_end_failures=o.dead_end_failures, goal_tolerance=self.problem.goal_tolerance,
            goal_connect=o.goal_connect, connect_radius=self.connect_radius, r_goal=self.r_goal,
            escape_on=o.escape == "connect", stall_iterations=o.stall_iterations)
        return (gated, *found)

    def _oracle_kernels(self):
        """The clearance oracle's compiled kernels; None without an oracle, False when they
        are not the ObstacleValidityChecker's own (another oracle, no kernels)."""
        if self.oracle is None:
            return None
        if type(self.oracle) is not ObstacleValidityChecker:
            return False
        kernels = self.oracle.obstacles._kernels
        return kernels if kernels is not None and kernels.dim == self.problem.space.dim else False

    def gated_compiled(self, termination) -> SearchOutcome | None:
        """Gated iterations in compiled code (GatedIrpa in _planner_loops.pxi: the steps of
        gated_iteration, the same samples, floats and counts) until a solution (the outcome),
        the stall that starts the escape, or ``termination`` (None)."""
        gated, loop, cap = self.compiled_gated
        kernels, progress = compiled._kernels, self.progress
        view, stream, chunks = kernels.TreeView(self.tree), kernels.SampleStream(), compiled.Chunks(cap)
        while not termination(progress):
            n = chunks.next(progress.iterations)
            compiled.feed(stream, self.sampler, coins=True)
            self._state_to(gated)
            code, done, i_last, with_goal = gated.iterations(loop, view, self.rec, stream, n)
            chunks.done(done)
            self._state_from(gated)
            solved = compiled.settle(code, done, stream, self.sampler, loop, self.problem, progress, coins=True)
            outcome = self.finish_at(i_last, with_goal=with_goal) if solved else None
            # The stall is counted after the goal tests, as in gated_iteration.
            if self.o.escape == "connect" and self.stalled >= self.o.stall_iterations:
                self.start_escape()
            if solved or self.escaping:
                return outcome
        return None

    _LOOP_STATE = ("rejections", "stalled", "n_dead", "approached", "closest", "best_goal_dist")
    _LOOP_COUNTS = ("gated_rejections", "barrier_rejections", "certified_motions", "pruned_nodes")
    """What the compiled gated loop reads and updates: the search's attributes and counters."""

    def _state_to(self, gated) -> None:
        for name in self._LOOP_STATE:
            setattr(gated, name, getattr(self, name))
        for name in self._LOOP_COUNTS:
            setattr(gated, name, self.extra[name])
        gated.clearance_queries = 0

    def _state_from(self, gated) -> None:
        for name in self._LOOP_STATE:
            setattr(self, name, getattr(gated, name))
        for name in self._LOOP_COUNTS:
            self.extra[name] = getattr(gated, name)
        if self.oracle is not None:
            self.oracle.clearance_queries += gated.clearance_queries

    def screened_batch(self, termination) -> SearchOutcome | None:
        """Learned screening: propose a batch against the current tree, ask the
        Classification LSTM once, then decide the survivors in order."""
        o = self.o
        batch = []
        proposed = 0
        while len(batch) < o.screen_batch and not termination(self.progress):
            if proposed:  # the search loop notified before the first proposal
                self.planner._notify(self.progress, self.trees)
            proposed += 1
            self.progress.iterations += 1
            cand = self.propose()
            if cand is not None:
                batch.append(cand)
            else:
                self._count_stall()
        real = [k for k, c in enumerate(batch) if c.sequence is not None]
        verdict = np.full(len(batch), -1)
        if real:
            verdict[real] = self.screener.predict(np.stack([batch[k].sequence for k in real]), theta=o.screen_theta)
        self.extra["screened"] = self.extra.get("screened", 0) + len(real)
        for cand, v in zip(batch, verdict):
            if v in self.drop_classes and self.screen_rejections < o.screen_max_rejections:
                self.screen_rejections += 1
                self.extra["screen_rejections"] = self.extra.get("screen_rejections", 0) + 1
                self._count_stall()
                continue
            self.screen_rejections = 0
            outcome = self.decide(cand)
            self._count_stall()
            if outcome is not None:
                return outcome
        return None

    def _count_stall(self) -> None:
        """Iterations without a new closest approach to the goal; enough of them start the escape."""
        if self.approached:
            self.approached = False
            self.stalled = 0
            return
        self.stalled += 1
        if self.o.escape == "connect" and self.stalled >= self.o.stall_iterations:
            self.start_escape()

    def propose(self, gate_open: bool = False) -> _Candidate | None:
        """Sample, pick x_near, take the adaptive step, and gate: a candidate, or None."""
        o, goal, tree = self.o, self.goal, self.tree
        x_rand = goal if (o.goal_bias > 0 and self.sampler.coin() < o.goal_bias) else self.sampler.uniform()
        i_near = self._nearest(x_rand)
        move = self._adaptive_move(i_near, x_rand)
        if move is None:
            return None
        x_new, length = move
        radius = self.rec.radii[i_near]  # R: the real-time safety radius (0 when unknown)
        d_goal = math.dist(x_new.tolist(), self.goal_list)  # the same floats, without numpy scalars
        gate_open = gate_open or self.rejections >= o.max_rejections
        # Phi >= goal distance, so this cheap test rejects most bad moves early.
        if self.gating and not gate_open and self.length_potential and d_goal >= self.rec.phi[i_near]:
            return self._gated()
        if o.barrier_marks and tree.size > 1 and tree.min_sq_distance(x_new) < self.barrier_r2:
            self.extra["barrier_rejections"] += 1
            return None
        r_new, phi_new, c_new = self._probe(x_new, d_goal)
        if self.gating and not gate_open and phi_new >= self.rec.phi[i_near]:
            return self._gated()
        new_in_dead_zone = self._dead_zone(x_new)
        # x_new inside an extended area is known invalid: no decision to learn or screen.
        trivial = self.oracle is not None and r_new <= 0.0
        f_new = seq = None
        if self.need_seq and not trivial:
            f_new = self._features(tree.nodes[i_near], x_new, radius, c_new, new_in_dead_zone)
            seq = branch_sequence(self.node_features, tree.parents, i_near, f_new, self.seq_len)
        return _Candidate(i_near=i_near, x_new=x_new, length=length, radius_near=radius, goal_distance=d_goal,
                          clearances=c_new, potential=phi_new, radius_new=r_new, in_dead_zone=new_in_dead_zone,
                          known_invalid=trivial, features=f_new, sequence=seq, iteration=self.progress.iterations)

    def _adaptive_move(self, i_near: int, x_rand):
        """(x_new, length): the adaptive step from node i_near towards x_rand (None: x_rand is
        that node). Compiled when the kernels are built; the numpy reference otherwise."""
        if _irpa_move is not None:
            o = self.o
            return _irpa_move(self.tree._nodes, i_near, x_rand, self.goal, self.rec.radii[i_near],
                              self.rec.goal_dist[i_near], self.adaptive, o.equilibrium_gain, self.step_min,
                              self.step_max, self.step_fixed)
        return self._adaptive_move_numpy(i_near, x_rand)

    def _adaptive_move_numpy(self, i_near: int, x_rand):
        x_near = self.tree.nodes[i_near]
        direction = x_rand - x_near
        dist = math.sqrt(float(direction @ direction))
        if dist == 0.0:
            return None
        cos_goal = 0.0
        if self.adaptive and self.rec.goal_dist[i_near] > 0:
            cos_goal = float((direction / dist) @ (self.goal - x_near)) / self.rec.goal_dist[i_near]
        step = self._adaptive_step(self.rec.radii[i_near], cos_goal)
        if dist <= step:
            return x_rand.copy(), dist
        return x_near + (x_rand - x_near) * (step / dist), step  # as base.steer

    def _nearest(self, x) -> int:
        if not (self.prune and self.n_dead):
            return self.tree.nearest(x)
        d2 = self.tree.sq_distances(x)
        if self.prune and self.n_dead:
            d2 = d2 + self.rec.dead_pen[: self.tree.size]
        i_near = int(np.argmin(d2))
        if d2[i_near] == np.inf:  # every node pruned: fall back to all of them
            i_near = int(np.argmin(self.tree.sq_distances(x)))
        return i_near

    def _gated(self) -> None:
        """A gated rejection (the potential does not decrease)."""
        self.rejections += 1
        self.extra["gated_rejections"] += 1
        return None

    def decide(self, cand: _Candidate) -> SearchOutcome | None:
        """The motion decision for a candidate, then commit and the goal tests."""
        x_near = self.tree.nodes[cand.i_near]
        # The safety circles of x_near and x_new are obstacle-free; when together they
        # cover the segment it needs no collision check.
        if cand.known_invalid or not self._motion_free(x_near, cand.x_new, cand.length, cand.radius_near,
                                                       cand.radius_new):
            self._failed(cand)
            return None
        self.rejections = 0
        i_new = self.commit(cand)
        return self._goal_tests(i_new, cand.goal_distance, cand.radius_new)

    def _failed(self, cand: _Candidate) -> None:
        i_near = cand.i_near
        if self.track and not cand.known_invalid:
            self.recorder.candidate(cand.sequence, i_near, -1, cand.iteration)
        self.rec.failures[i_near] += 1
        if (self.prune and self.rec.in_dead_zone[i_near] and self.rec.failures[i_near] >= self.o.dead_end_failures
                and i_near != 0):
            if self.rec.dead_pen[i_near] == 0.0:
                self.extra["pruned_nodes"] += 1
                self.n_dead += 1
            self.rec.dead_pen[i_near] = np.inf

    def commit(self, cand: _Candidate) -> int:
        """Add the candidate to the start tree with its records."""
        i_new = self._add_start_node(cand.x_new, cand.i_near, cand.length, cand.radius_new, cand.goal_distance,
                                     cand.potential, cand.in_dead_zone, cand.features)
        if cand.goal_distance < self.closest:
            self.closest, self.approached = cand.goal_distance, True
        if self.track:
            self.recorder.candidate(cand.sequence, cand.i_near, i_new, cand.iteration)
        return i_new

    def _add_start_node(self, x, parent, length, radius, goal_distance, potential, in_dead_zone, features) -> int:
        tree = self.tree
        i_new = tree.add(x, parent, tree.costs[parent] + length)
        self.rec.append(radius, goal_distance, potential, in_dead_zone)
        if self.need_seq:
            self.node_features.append(features)
        return i_new

    def _goal_tests(self, i_new: int, d_goal: float, r_new: float) -> SearchOutcome | None:
        """In the goal region, or a valid straight line to the goal: finished."""
        if d_goal <= self.problem.goal_tolerance:
            return self.finish_at(i_new, with_goal=False)
        x_new = self.tree.nodes[i_new]
        if self.o.goal_connect and d_goal < self.best_goal_dist:
            self.best_goal_dist = d_goal
            if self._motion_free(x_new, self.goal, d_goal, r_new, self.r_goal):
                return self.finish_at(i_new, with_goal=True)
        elif d_goal <= self.connect_radius and self.motion.check_motion(x_new, self.goal):
            return self.finish_at(i_new, with_goal=True)
        return None

    # -- the escape: a goal-rooted tree and RRT-Connect rounds ---------------------------

    def start_escape(self) -> None:
        self.escaping = True
        self.extra["escape_iteration"] = self.progress.iterations
        self.goal_tree = Tree(self.problem.space.dim)
        self.goal_tree.add(self.goal, -1, 0.0)
        self.goal_radii = [self.r_goal]
        self.compiled_escape = (self.o.escape == "connect" and self.termination is not None
                                and compiled.usable(self.planner, self.problem, self.termination) is not None)
        self.extra["escape_loop"] = "compiled" if self.compiled_escape else "python"

    def escape_compiled(self, termination) -> SearchOutcome | None:
        """The escape's rounds as RRT-Connect iterations in compiled code, on the start tree and
        the goal tree (steps of the range, exact motion checks; docs/irpa.md): until a path
        joins the trees (the outcome) or ``termination`` (None). The new nodes carry no IRPA
        records, so from here to the end the search is this loop."""
        kernels = compiled._kernels
        loop, cap = compiled.usable(self.planner, self.problem, termination)
        views = {id(t): kernels.TreeView(t) for t in (self.tree, self.goal_tree)}
        stream, chunks = kernels.SampleStream(), compiled.Chunks(cap)
        step = self.step_max if self.adaptive else self.step_fixed
        a, b, progress = self.tree, self.goal_tree, self.progress
        while not termination(progress):
            n = chunks.next(progress.iterations)
            compiled.feed(stream, self.sampler)
            code, done, swapped, i, j = kernels.rrt_connect_iterations(
                loop, views[id(a)], views[id(b)], stream, step, n, not chunks.last_is_final(progress.iterations, n))
            chunks.done(done)
            solved = compiled.settle(code, done, stream, self.sampler, loop, self.problem, progress)
            if swapped:
                a, b = b, a
            if solved:
                return self.finish_joined(i, j) if a is self.tree else self.finish_joined(j, i)
        return None

    def escape_round(self) -> SearchOutcome | None:
        """One tree extends (the start tree with IRPA's ungated step, the goal tree
        towards a uniform sample), then the other connects to the new node."""
        self.progress.iterations += 1
        from_start = self.extend_start_next
        self.extend_start_next = not from_start
        if from_start:
            cand = self.propose(gate_open=True)
            if cand is None:
                return None
            if cand.known_invalid or not self._motion_free(self.tree.nodes[cand.i_near], cand.x_new, cand.length,
                                                           cand.radius_near, cand.radius_new):
                self._failed(cand)
                return None
            i_new = self.commit(cand)
            outcome = self._goal_tests(i_new, cand.goal_distance, cand.radius_new)
            if outcome is not None:
                return outcome
            j = self._connect_goal_tree(self.tree.nodes[i_new])
            return None if j is None else self.finish_joined(i_new, j)
        j_new = self._extend_goal_tree(self.sampler.uniform())
        if j_new is None:
            return None
        i = self._connect_start_tree(self.goal_tree.nodes[j_new])
        return None if i is None else self.finish_joined(i, j_new)

    def _connect_step(self, x_from, target):
        """A CONNECT step towards ``target``: (x_next, length). RRT-Connect's range (IRPA's
        step_max); the safety circles certify it where they cover it (``_motion_free``).
        Steps bounded by the clearance were tried first: in mazes and corridors they are
        short and the escape crawled (maze-corridor-9x9, window-3d-double)."""
        d = target - x_from
        dist = math.sqrt(float(d @ d))
        step = self.step_max if self.adaptive else self.step_fixed
        return (target.copy(), dist) if dist <= step else (x_from + d * (step / dist), step)

    def _goal_tree_step(self, j: int, target):
        """One goal-tree step from node j towards target: the new node's index, or None."""
        x = self.goal_tree.nodes[j]
        x_next, length = self._connect_step(x, target)
        r_next = self._probe(x_next, 0.0)[0]
        if length == 0.0 or (self.oracle is not None and r_next <= 0.0):
            return None
        if not self._motion_free(x, x_next, length, self.goal_radii[j], r_next):
            return None
        self.goal_radii.append(r_next)
        return self.goal_tree.add(x_next, j, self.goal_tree.costs[j] + length)

    def _extend_goal_tree(self, target) -> int | None:
        return self._goal_tree_step(self.goal_tree.nearest(target), target)

    def _connect_goal_tree(self, target) -> int | None:
        """Greedy CONNECT of the goal tree to ``target``: the node that reached it, or None."""
        j = self.goal_tree.nearest(target)
        while not np.array_equal(self.goal_tree.nodes[j], target):
            j = self._goal_tree_step(j, target)
            if j is None:
                return None
        return j

    def _connect_start_tree(self, target) -> int | None:
        """Greedy CONNECT of the start tree to ``target`` (nodes keep IRPA's records)."""
        i = self.tree.nearest(target)
        while not np.array_equal(self.tree.nodes[i], target):
            x = self.tree.nodes[i]
            x_next, length = self._connect_step(x, target)
            d_goal = math.dist(x_next, self.goal)
            r_next, phi_next, c_next = self._probe(x_next, d_goal)
            if length == 0.0 or (self.oracle is not None and r_next <= 0.0):
                return None
            if not self._motion_free(x, x_next, length, self.rec.radii[i], r_next):
                return None
            dead = self._dead_zone(x_next)
            features = self._features(x, x_next, self.rec.radii[i], c_next, dead) if self.need_seq else None
            i = self._add_start_node(x_next, i, length, r_next, d_goal, phi_next, dead, features)
        return i

    # -- finishing --------------------------------------------------------------------------

    def finish_at(self, i_last: int, *, with_goal: bool) -> SearchOutcome:
        """The start tree's path to node ``i_last`` (then the goal, ``with_goal``)."""
        if self.track:
            self.recorder.end(self.tree.parents.copy(), i_last)
        if with_goal:  # the goal joins the tree, as in every RRT of the project
            x_last = self.tree.nodes[i_last]
            i_last = self.tree.add(self.goal, i_last, self.tree.costs[i_last] + float(np.linalg.norm(self.goal - x_last)))
        return self._finish(self.tree.path_to(i_last))

    def finish_joined(self, i: int, j: int) -> SearchOutcome:
        """Start-tree node i and goal-tree node j are the same point: join their paths."""
        if self.track:
            self.recorder.end(self.tree.parents.copy(), i)
        raw = np.vstack([self.tree.path_to(i), self.goal_tree.path_to(j)[::-1][1:]])
        return self._finish(raw)

    def _finish(self, raw: np.ndarray) -> SearchOutcome:
        o, sensors, progress = self.o, self.sensors, self.progress
        search_time = progress.elapsed
        progress.solved = True
        path = raw
        if sensors is not None and (o.backtracking or o.dead_zone_simplification):
            path, self.extra["refine_lengths"] = self._refine(
                raw, sensors.covered, backtracking=o.backtracking, dead_zone_simplification=o.dead_zone_simplification)
            if o.dead_zone_backtracking and o.backtracking and self._last_round_paid(self.extra["refine_lengths"]):
                # The dead-zone waypoints marked: backtracking from them as from the covered ones.
                path, self.extra["dead_zone_backtracking_lengths"] = self._refine(
                    path, lambda points: ~sensors.covered(points), backtracking=True, dead_zone_simplification=False)
        self.extra["sensors"] = 0 if sensors is None else len(sensors)
        return SearchOutcome(Status.EXACT_SOLUTION, path, self.trees, search_time, raw_path=raw, extra=self.extra,
                             certified_motions=self.extra["certified_motions"])

    def _last_round_paid(self, lengths: list[float]) -> bool:
        """Whether refinement's last round gained at least ``EXPENSIVE_MIN_GAIN`` of the length
        with an expensive validator (always with a cheap one, or when no round ran): the
        dead-zone backtracking pass is more rounds of refinement, and refine stops after a round
        that gained less (on the robot, paper-2d base, seeds 0-7, the pass cost 44 ms of a
        350 ms solve for 0.28 of 55.6; docs/drake.md)."""
        if not getattr(self.motion, "expensive", False) or len(lengths) < 2:
            return True
        return lengths[-2] - lengths[-1] >= EXPENSIVE_MIN_GAIN * lengths[-2]

    def _refine(self, path, covered, *, backtracking: bool, dead_zone_simplification: bool):
        """postprocess.refine with IRPA's lengths and the time budget: (path, lengths per round)."""
        o, progress = self.o, self.progress
        return refine(
            path, self.motion, covered=covered, backtracking=backtracking,
            dead_zone_simplification=dead_zone_simplification, backtrack_step=o.backtrack_step,
            tolerance=o.refine_tolerance, max_rounds=o.max_refine_rounds,
            collinear_eps=1e-9 * self.problem.space.length_unit,
            should_stop=None if self.termination is None else (lambda: _out_of_time(self.termination, progress)),
        )

    def timeout(self) -> SearchOutcome:
        if self.track:
            self.recorder.end(self.tree.parents.copy(), None)
        return SearchOutcome(Status.TIMEOUT, np.zeros((0, self.problem.space.dim)), self.trees,
                             self.progress.elapsed, extra=self.extra,
                             certified_motions=self.extra["certified_motions"])
