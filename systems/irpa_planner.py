"""LeafSystem: IRPA in the loop - replans the base path on the sensor map.

Every ``period`` seconds :class:`IrpaPlannerSystem` reads the occupancy map
(:class:`ptm_drake.systems.sensor_map.SensorMapSystem`) and the base's state. It plans
when it has no trajectory yet, when the map now blocks the rest of the
current trajectory, or when the base has strayed from its reference; the
plan is IRPA (or any planner of :mod:`ptm_drake.planners`) on the map's
footprint (:mod:`ptm_drake.occupancy`), refined into a timed B-spline by
:func:`ptm_drake.systems.spline_refinement.refine_base_trajectory` under the safety
curve constraint and the DDR limits. The trajectory lives in abstract state;
the outputs are the base reference at the current time and the arm's
reference (the carry pose).

Our readings (docs/simulation.md):

* The planner treats the map as static between replans: a moving obstacle
  is seen where the sensors saw it last, and the check every period catches
  it when it moves onto the path.
* Planning takes no simulated time (the update event runs to completion at
  one instant); its wall-clock cost counts in the real-time factor.
* The robot is a disc of radius ``robot_radius`` (the footprint's
  circumscribed disc, arm folded) for planning, inflated by ``safe_distance``:
  a base position is valid when its map distance exceeds
  ``robot_radius + safe_distance``. When an obstacle has come closer than
  that to the robot, the replan starts with the inflation shrunk to the
  current distance (never below ``min_inflation``), so the robot can still
  leave; that trajectory is then checked against the inflation it keeps,
  and planned again with the full one once the robot is clear. The check of
  a trajectory allows ``check_slack`` less than the inflation it keeps, so a
  fresh plan is not rejected by rounding.
* A plan is accepted only when the curve the robot will drive keeps its
  inflation everywhere on the map it was planned on (:func:`trajectory_keeps`,
  exact on the map's distance field); otherwise the next candidate is used,
  down to the planner's own polyline, which always does.
* Cells no sensor has seen yet are free (``unknown_is_occupied=False``):
  the robot's onboard sensor sees them before it gets there.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem, NumericParameterIndex, ValueProducer

from ptm_drake.governor import scaled_limits, scaled_step_max
from ptm_drake.occupancy import (
    MAP_CHECKERS,
    GridValidityChecker,
    KnownObstacleField,
    OccupancyDistanceField,
    first_blocked_index,
    footprint_map,
    footprint_obstacles,
    make_grid_problem,
)
from ptm_drake.planners import make_planner, parse_options
from ptm_drake.problem import IterationLimit, TimeLimit
from ptm_drake.sensors import OCCUPIED, OccupancyGrid, SensorField
from ptm_drake.simplify import simplify_path
from ptm_drake.trajectory import BaseTrajectory, DdrLimits

__all__ = ["IrpaPlannerConfig", "PlannerState", "IrpaPlannerSystem", "trajectory_keeps", "rest_blocked"]


FILLET_TOLERANCE = 0.005
"""m: how far inside the planned inflation the last-resort fillets of a trajectory may cut
(IrpaPlannerSystem._trajectory); below the replan check's slack."""


def trajectory_keeps(trajectory: BaseTrajectory, field_: OccupancyDistanceField, space, inflation: float,
                     spacing: float = 0.01) -> bool:
    """Does every point of the executed curve keep more than ``inflation`` from the map's occupied cells?

    The curve (lines and circular arcs) is sampled at most ``spacing`` apart
    in arc length, and each chord between consecutive samples is checked by
    the exact :class:`~ptm_drake.occupancy.GridMotionValidator` at
    ``inflation`` plus the chord's sagitta bound ``kappa_max * spacing^2 / 8``:
    the curve between two samples lies within that of the chord, and the
    map's distance is 1-Lipschitz.
    """
    from ptm_drake.occupancy import GridMotionValidator

    _, pts = trajectory.sample(spacing)
    sagitta = trajectory.max_curvature * spacing * spacing / 8.0
    if len(pts) < 2:
        return bool(GridValidityChecker(field_, space, inflation=inflation + sagitta).is_valid(pts).all())
    motion = GridMotionValidator(field_, space, inflation=inflation + sagitta)
    return bool(np.all(motion.check_motions(pts[:-1], pts[1:])))


def rest_blocked(cfg: "IrpaPlannerConfig", s: "PlannerState", pose, t: float, field_: OccupancyDistanceField,
                 here: float) -> bool:
    """Does the rest of the trajectory of ``s`` from its parameter ``t`` (and the robot's way
    to it from ``pose``) come within its inflation, less ``check_slack``, of the map's
    occupied cells? Checked against the inflation it was planned with (reduced when it had
    to start near an obstacle), and at most what the robot has now (``here``, its distance on
    ``field_``), if an obstacle came nearer."""
    rest = np.vstack([np.asarray(pose, float)[None, :2], s.trajectory.points_after(t, 0.1)])
    inflation = min(cfg.inflation, s.inflation, here) - cfg.check_slack
    return first_blocked_index(rest, field_, max(inflation, 1e-3)) is not None


def corridor_open(field_: OccupancyDistanceField, start, goal, inflation: float, goal_tolerance: float,
                  lower, upper) -> bool:
    """Can a path from ``start`` to within ``goal_tolerance`` of ``goal`` inside [lower, upper]
    keep more than ``inflation`` from the map's occupied cells? A necessary condition, exact on
    the map's distance field: on a lattice of spacing h / 2 (h the map's cell size) every point
    of such a path has a lattice point within s = h / (2 sqrt 2) whose distance exceeds
    ``inflation - s`` (the distance is 1-Lipschitz), and consecutive ones are 8-neighbours;
    so when no 8-connected chain of such lattice points joins the start's to one within
    ``goal_tolerance + s`` of the goal, no such path exists. (A "True" is no promise of a path.)"""
    from scipy.ndimage import label

    step = 0.5 * field_.resolution
    slack = step / math.sqrt(2.0)
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    axes = [np.arange(lo, hi + 1e-9, step) for lo, hi in zip(lower, upper)]
    if any(len(a) < 2 for a in axes):
        return True
    xx, yy = np.meshgrid(*axes, indexing="ij")
    free = (field_.distance(np.column_stack([xx.ravel(), yy.ravel()]), cap=inflation + field_.resolution)
            > inflation - slack).reshape(xx.shape)
    labels, _ = label(free, structure=np.ones((3, 3), dtype=bool))
    i0 = tuple(int(np.clip(round((c - lo) / step), 0, len(a) - 1)) for c, lo, a in zip(start, lower, axes))
    if labels[i0] == 0:
        return False
    near_goal = np.hypot(xx - goal[0], yy - goal[1]) <= goal_tolerance + slack
    return bool(np.any(labels[near_goal] == labels[i0]))


@dataclass(frozen=True)
class IrpaPlannerConfig:
    period: float = 0.2
    """Seconds between checks of the map (and replans when needed)."""
    offset: float = 0.002
    """First check time: just after the sensor map's first update at t = 0."""
    planner: str = "irpa"
    planner_options: tuple[tuple[str, object], ...] = ()
    """Options of the planner as (name, value) pairs (see ``ptm-drake plan --option``)."""
    max_iterations: int = 20000
    """Iterations of one planning call. Replans are bounded by work, not by the clock, so the
    same seed gives the same run on an idle or a loaded machine."""
    time_limit: float | None = None
    """Optional wall-clock cap of one planning call (s). Off by default: with it, what the
    robot does depends on the machine's speed and load."""
    robot_radius: float = 0.45
    safe_distance: float = 0.2
    min_inflation: float = 0.25
    plan_margin: float = 0.15
    """Plans keep this much (m) more than the inflation, so that cells the sensors reveal
    later must come that much closer before they block the trajectory (fewer replans)."""
    check_slack: float = 0.03
    retry_delay: float = 1.0
    """After a failed plan the robot holds its pose this long (s) before it tries again."""
    deviation_limit: float = 0.6
    """Replan when the base is farther than this (m) from its reference."""
    goal_tolerance: float = 0.3
    field_cap: float = 3.0
    """Distances on the map's distance field are exact up to this (m), beyond it reported as
    this (the replan checks, the corridor test, the refinement; with ``map_checker`` "field"
    also the planner's clearances, IRPA's safety radius). The exact search costs grow with its
    square."""
    unknown_is_occupied: bool = False
    map_checker: str = "boxes"
    """The planner's validity checker on the map (``make_grid_problem``'s ``checker``):
    ``"field"``, the map's distance field (clearances saturate at ``field_cap``), or
    ``"boxes"``, the occupied cells merged into boxes on the compiled obstacle kernels (the
    same verdicts up to rounding, exact clearances, and the planners' compiled loops)."""
    z_band: tuple[float, float] = (0.0, 1.0)
    """Height band of a 3D map that the ground robot occupies (m)."""
    simplify: bool = False
    """Shorten the planner's path with the common simplifier (ptm_drake.simplify, the fair
    benchmark's) before refinement: for baselines whose raw paths IRPA's post-processing
    would otherwise outclass. IRPA's own paths are post-processed already."""
    refine: bool = True
    """Refine the planner's polyline into a B-spline (else track the polyline)."""
    refine_rounds: int = 4
    """At most this many programs (re-linearised safety constraints) per refinement."""
    limits: DdrLimits = field(default_factory=DdrLimits)
    seed: int = 0
    """Replan k draws its random numbers from ``numpy.random.default_rng([seed, k])``."""

    def __post_init__(self):
        for name in ("period", "robot_radius", "min_inflation"):
            if not getattr(self, name) > 0:
                raise ValueError(f"IrpaPlannerConfig.{name} must be > 0")
        if self.time_limit is not None and not (math.isfinite(self.time_limit) and self.time_limit > 0):
            raise ValueError("IrpaPlannerConfig.time_limit must be a finite number of seconds > 0, or None")
        if isinstance(self.max_iterations, bool) or not isinstance(self.max_iterations, int) or self.max_iterations < 1:
            raise ValueError("IrpaPlannerConfig.max_iterations must be an integer >= 1")
        if self.safe_distance < 0 or self.check_slack < 0 or self.plan_margin < 0 or self.deviation_limit <= 0:
            raise ValueError("IrpaPlannerConfig: safe_distance, check_slack must be >= 0, deviation_limit > 0")
        if self.map_checker not in MAP_CHECKERS:
            raise ValueError(f"IrpaPlannerConfig.map_checker must be one of {', '.join(MAP_CHECKERS)}, "
                             f"got {self.map_checker!r}")
        parse_options(self.planner, dict(self.planner_options))  # fails early on a bad name or option

    @property
    def inflation(self) -> float:
        return self.robot_radius + self.safe_distance


ROUTE_SPACING = 0.25
"""Spacing (m) of the points a :class:`PlanEvent` keeps of its trajectory."""


@dataclass(frozen=True)
class PlanEvent:
    time: float
    reason: str
    status: str
    planning_time_s: float
    refinement: str
    path_length: float
    refined_length: float
    route: tuple[tuple[float, float], ...] = ()
    """The accepted trajectory's curve, (x, y) points at most ``ROUTE_SPACING`` m apart
    (empty when no trajectory was accepted): what the Meshcat page draws."""
    prediction: str = ""
    """With a ``predicted_obstacles`` input, what the time-indexed check of the plan found
    (systems/obstacle_predictor.py: "swept@H", "clear", "conflict", "yield", "wait@D", or
    "kept": a wait kept at its resume, the new plan not taken); "" without one."""
    predicted_tracks: tuple[tuple[tuple[float, float], ...], ...] = ()
    """With a ``predicted_obstacles`` input: each tracked obstacle's predicted centre (x, y)
    from the plan's time to its horizon, 0.5 s apart (what the Meshcat page draws)."""


@dataclass(frozen=True)
class PlannerState:
    """What the planner keeps in the Context (abstract state)."""

    trajectory: BaseTrajectory | None = None
    t0: float = 0.0
    hold: tuple[float, float, float] | None = None
    """Pose to hold (v = 0) when there is no trajectory to follow."""
    inflation: float = math.nan
    """The inflation the current trajectory keeps everywhere on the map it was planned on
    (checked when it was accepted; less than the nominal one when the plan had to start
    closer than that to an obstacle)."""
    replans: int = 0
    failures: int = 0
    reached_time: float = math.nan
    events: tuple[PlanEvent, ...] = ()

    def __deepcopy__(self, memo):
        # Frozen, and everything it holds is immutable: Drake's copies of the
        # abstract state (one per unrestricted update) may share it.
        return self


class _FieldMemo:
    """The value of the planner's map cache entry: the footprint map, its grid and distance field.

    Recomputed when the ``occupancy_map`` input changes; the distance field is
    kept when the new footprint has the same contents (its EDT costs ~10 ms,
    and the sensors' map often does not change between two checks)."""

    __slots__ = ("occupancy", "grid", "field")

    def __init__(self):
        self.occupancy: np.ndarray | None = None
        self.grid: OccupancyGrid | None = None
        self.field: OccupancyDistanceField | None = None


class IrpaPlannerSystem(LeafSystem):
    """Replans the base's path on the sensor map and outputs the reference.

    .. pydrake_system::

        name: IrpaPlannerSystem
        input_ports:
        - occupancy_map
        - base_state
        - speed_scale
        - replan_request
        - limit_scale
        - predicted_obstacles
        output_ports:
        - base_reference
        - arm_reference
        - replan_count
        - goal_reached
        - planner_state

    ``occupancy_map`` is the int8 map of :class:`SensorMapSystem` on ``grid``
    (2D, or 3D: then its ``z_band`` is projected to the base's footprint map);
    ``base_state`` (6) is x, y, theta, xdot, ydot, thetadot. ``base_reference``
    (5) is x, y, theta, v, omega of the trajectory at the current time (the
    held pose with v = omega = 0 when there is none); ``arm_reference`` (6)
    is ``arm_configuration``; ``replan_count`` (1) counts the plans made;
    ``goal_reached`` (1) is 1 once the base was within ``goal_tolerance`` of
    the goal; ``planner_state`` is the abstract :class:`PlannerState` (a
    state output port).

    Ports and Context. Everything that varies lives in the Context: the
    :class:`PlannerState` (abstract state), the goal and the arm's
    configuration (numeric parameters, defaults ``goal`` and
    ``arm_configuration``) and the footprint map with its distance field (a
    cache entry that depends on ``occupancy_map`` only), so one system can
    run several contexts at once. Only the periodic update reads the inputs;
    the outputs are functions of the state (``base_reference`` also of time,
    ``arm_reference`` of its parameter): no output has direct feedthrough,
    except ``base_reference`` from ``base_state`` when the system was built
    without ``start_pose`` (before the first plan it then holds the base's
    current pose). With a ``start_pose`` the held pose is always defined (a
    :class:`PlannerState` set by hand with neither a trajectory nor a held
    pose holds ``start_pose``).

    Governed by the safety monitor (``clock_period`` given; docs/markov.md,
    "The monitor acts"; wired by :func:`ptm_drake.systems.closed_loop.build_closed_loop`): three more
    inputs, from :class:`~ptm_drake.systems.governor.SafetyGovernorSystem`.
    The trajectory's parameter tau then advances at the rate ``speed_scale``
    (s in [0, 1]) instead of wall time: a discrete state (tau at the last
    clock update, its time, s) re-read from ``speed_scale`` every
    ``clock_period`` s (first at ``clock_offset``) and reset to tau = 0 with
    every new plan; ``base_reference`` is the trajectory's pose at tau with
    v and omega times s (the time-scaled trajectory, a consistent reference)
    and its checks ("deviation", "blocked") use tau. ``replan_request`` (a
    count) makes the next check replan with the reason ``"monitor"`` when it
    exceeds the last request served; ``limit_scale`` (sigma) scales the
    replan's speed limit and IRPA's adaptive-step bound
    (:func:`ptm_drake.governor.scaled_limits`, :func:`~ptm_drake.governor.scaled_step_max`),
    and a trajectory planned with sigma < 1 is planned again (reason
    ``"restore_limits"``) once sigma is back at 1. When a "monitor" or
    "restore_limits" plan fails, the current trajectory is kept. The three
    are read only by the updates (no feedthrough).

    ``prediction`` (an :class:`~ptm_drake.obstacle_prediction.ObstaclePredictionConfig`)
    adds the abstract input ``predicted_obstacles`` (an
    :class:`~ptm_drake.obstacle_prediction.ObstaclePrediction`, read by the update
    only): each check then also tests the trajectory along its time
    parametrisation against the predicted footprints over the horizon and
    replans before a predicted conflict (reason ``"predicted_conflict"``), and
    replans plan around the predicted sweep (:func:`~ptm_drake.systems.obstacle_predictor.plan_against_prediction`).
    Without it the system is the reactive planner, port for port. ``static_map`` (an int8 map
    on ``grid``, OCCUPIED where a static obstacle is known: the sensor map's prior) lets such
    a replan tell the moving obstacles' cells from the static ones, so it can also weigh
    waiting for a moving obstacle to pass against a detour around it.
    ``known_obstacles`` (an :class:`~ptm_drake.geometry.ObstacleSet` in the map's dimension,
    with ``static_map``: the obstacles that map shows) makes the planner keep their exact
    footprints in its height band instead of their cells (:class:`~ptm_drake.occupancy.KnownObstacleField`):
    a rasterized obstacle reaches up to a cell diagonal beyond its surface, which closes
    passages the robot fits through.
    """

    def __init__(self, *, grid: OccupancyGrid, goal, config: IrpaPlannerConfig = IrpaPlannerConfig(),
                 sensors: SensorField | None = None, arm_configuration=(0.0, -1.0, 2.6, 0.0, 0.0, 0.0),
                 start_pose=None, clock_period: float | None = None, clock_offset: float = 0.0, prediction=None,
                 static_map=None, known_obstacles=None):
        super().__init__()
        self._grid = grid
        self._prediction = prediction
        self._config = config
        self._goal = np.asarray(goal, dtype=float).reshape(-1)[:2].copy()
        if self._goal.shape != (2,):
            raise ValueError("goal must have at least x and y")
        self._arm = np.asarray(arm_configuration, dtype=float).reshape(6)
        self._options = parse_options(config.planner, dict(config.planner_options))
        dim = len(grid.shape)
        if dim not in (2, 3):
            raise ValueError(f"the map must be 2D or 3D, got {dim}D")
        if sensors is not None and sensors.positions.shape[1] != dim:
            raise ValueError("sensors must have the map's dimension")
        self._map = self.DeclareAbstractInputPort(
            "occupancy_map", AbstractValue.Make(np.zeros(grid.shape, dtype=np.int8)))
        self._base = self.DeclareVectorInputPort("base_state", 6)
        self._predicted = None
        if prediction is not None:
            from ptm_drake.obstacle_prediction import ObstaclePrediction

            self._predicted = self.DeclareAbstractInputPort("predicted_obstacles",
                                                            AbstractValue.Make(ObstaclePrediction()))
        hold = None if start_pose is None else tuple(float(v) for v in np.asarray(start_pose, float)[:3])
        self._start_hold = hold
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(PlannerState(hold=hold)))
        self._goal_index = self.DeclareNumericParameter(BasicVector(self._goal))
        self._arm_index = self.DeclareNumericParameter(BasicVector(self._arm))
        self._field_cache = self.DeclareCacheEntry(
            "footprint map and its distance field",
            ValueProducer(allocate=lambda: AbstractValue.Make(_FieldMemo()), calc=self._calc_field),
            prerequisites_of_calc={self.input_port_ticket(self._map.get_index())})
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_sec=config.period, offset_sec=config.offset,
                                                    update=self._update)
        state = self.abstract_state_ticket(self._state_index)
        reference = {state, self.time_ticket()}
        self._clock = None
        if clock_period is not None:
            reference.add(self._declare_clock(clock_period, clock_offset))
        if hold is None:
            reference.add(self.input_port_ticket(self._base.get_index()))  # held: the base's pose
        self.DeclareVectorOutputPort("base_reference", 5, self._calc_reference, prerequisites_of_calc=reference)
        arm = self.numeric_parameter_ticket(NumericParameterIndex(self._arm_index))
        self.DeclareVectorOutputPort("arm_reference", 6, self._calc_arm, prerequisites_of_calc={arm})
        self.DeclareVectorOutputPort("replan_count", 1, self._calc_replans, prerequisites_of_calc={state})
        self.DeclareVectorOutputPort("goal_reached", 1, self._calc_reached, prerequisites_of_calc={state})
        self.DeclareStateOutputPort("planner_state", self._state_index)
        # The planner's sensors live in the footprint plane.
        self._planar_sensors = None
        if sensors is not None:
            self._planar_sensors = SensorField(sensors.positions[:, :2], sensors.radii)
        self._static_footprint = None
        """Bool footprint map of the known static obstacles (``static_map``), or None."""
        if static_map is not None:
            static_map = np.asarray(static_map)
            if static_map.shape != tuple(grid.shape):
                raise ValueError(f"static_map must have the grid's shape {tuple(grid.shape)}, got {static_map.shape}")
            self._static_footprint = self._footprint(static_map.astype(np.int8))[0] == OCCUPIED
        self._known = None
        """The known obstacles' exact footprints (a 2D ObstacleSet), or None."""
        if known_obstacles is not None:
            if static_map is None:
                raise ValueError("known_obstacles needs the static_map that shows them")
            if known_obstacles.dim != dim:
                raise ValueError(f"known_obstacles must have the map's dimension {dim}, got {known_obstacles.dim}")
            self._known = known_obstacles if dim == 2 else footprint_obstacles(
                known_obstacles, z_min=config.z_band[0], z_max=config.z_band[1])

    # ------------------------------------------------------------------ helpers

    def _footprint(self, occupancy: np.ndarray):
        if len(self._grid.shape) == 2:
            return occupancy, self._grid
        z0, z1 = self._config.z_band
        return footprint_map(occupancy, self._grid, z_min=z0, z_max=z1)

    def _calc_field(self, context, value):
        """The footprint of ``occupancy_map`` and its distance field (the cache entry's calc).

        A cache, not state: the field is a pure function of the map. The
        entry's previous value is reused when the new footprint has the same
        contents (the map often does not change between two checks, and its
        EDT costs ~10 ms)."""
        memo: _FieldMemo = value.get_mutable_value()
        occupancy, grid2 = self._footprint(self._map.Eval(context))
        if memo.occupancy is not None and memo.occupancy.shape == occupancy.shape \
                and np.array_equal(memo.occupancy, occupancy):
            return
        occupancy = np.array(occupancy, copy=True)
        memo.field = self._field_of(occupancy, grid2)
        memo.occupancy, memo.grid = occupancy, grid2

    def _field_of(self, occupancy: np.ndarray, grid2: OccupancyGrid, moving=None) -> OccupancyDistanceField:
        """The planner's distance field of a footprint map (with the known obstacles' exact
        footprints in place of their cells, when it has them). ``moving``: a bool map of cells
        set OCCUPIED for moving obstacles (their predicted sweep), kept where they overlap the
        known obstacles' cells."""
        cfg = self._config
        cap = max(cfg.field_cap, cfg.inflation + 0.5)
        if self._known is None:
            return OccupancyDistanceField(occupancy, grid2, unknown_is_occupied=cfg.unknown_is_occupied,
                                          max_distance=cap)
        return KnownObstacleField(occupancy, grid2, known=self._known, known_cells=self._known_cells(moving),
                                  unknown_is_occupied=cfg.unknown_is_occupied, max_distance=cap)

    def _known_cells(self, moving=None):
        """The cells the known obstacles' exact footprints replace (None without them)."""
        if self._known is None:
            return None
        return self._static_footprint if moving is None else self._static_footprint & ~moving

    def _planner_state(self, context) -> PlannerState:
        return context.get_abstract_state(self._state_index).get_value()

    @property
    def goal(self) -> np.ndarray:
        """The default goal (x, y); a Context's is its numeric parameter (:meth:`get_goal`)."""
        return self._goal.copy()

    def get_goal(self, context) -> np.ndarray:
        """The goal (x, y) of ``context`` (a numeric parameter)."""
        return np.array(context.get_numeric_parameter(self._goal_index).get_value())

    def set_goal(self, context, goal) -> None:
        """Set the goal (x, y) of ``context`` (its numeric parameter; the next check uses it)."""
        goal = np.asarray(goal, dtype=float).reshape(-1)[:2]
        if goal.shape != (2,):
            raise ValueError("goal must have at least x and y")
        context.get_mutable_numeric_parameter(self._goal_index).SetFromVector(goal)

    # ------------------------------------------------------------------ update

    def _update(self, context, state):
        cfg = self._config
        now = context.get_time()
        s = self._planner_state(context)
        base = np.asarray(self._base.Eval(context))
        pose = base[:3]
        if np.isfinite(s.reached_time):
            return EventStatus.Succeeded()
        goal = self.get_goal(context)
        if np.linalg.norm(pose[:2] - goal) <= cfg.goal_tolerance:
            s = dataclasses.replace(s, reached_time=now)
            state.get_mutable_abstract_state(self._state_index).set_value(s)
            return EventStatus.Succeeded()
        memo: _FieldMemo = self._field_cache.Eval(context)
        occupancy, grid2, field_ = memo.occupancy, memo.grid, memo.field
        reason = self._replan_reason(s, now, pose, field_, t=self._trajectory_time(context, s))
        reason = reason or self._limits_restored(context, s)
        request = self._pending_request(context)
        reason = "monitor" if request is not None else reason
        prediction = self._predicted.Eval(context) if self._predicted is not None else None
        if prediction is not None and reason == "blocked":
            from ptm_drake.systems.obstacle_predictor import yield_age

            if yield_age(s, now) is not None:
                reason = None  # a yield follows the predicted motion, not the map's cells of now
        if reason is None and prediction is not None:
            from ptm_drake.systems.obstacle_predictor import predicted_conflict, yield_ended

            # The trajectory's own clock: governed, it runs at the speed scale, not with wall time.
            t0 = now - self._trajectory_time(context, s)
            if yield_ended(self._prediction, s, now):
                reason = "resume"
            elif predicted_conflict(self._prediction, prediction, s, now, self._config.inflation, t0=t0) is not None:
                reason = "predicted_conflict"
        if reason is None:
            return EventStatus.Succeeded()
        speed = float(np.hypot(base[3], base[4]) * np.sign(np.cos(pose[2]) * base[3] + np.sin(pose[2]) * base[4]))
        limits = self._governed_limits(context, grid2)
        if prediction is None:
            new = self._plan(s, now, pose, max(speed, 0.0), occupancy, field_, grid2, reason, goal, **limits)
        else:
            from ptm_drake.systems.obstacle_predictor import plan_against_prediction

            new = plan_against_prediction(self, self._prediction, prediction, s, now, pose, speed,
                                          occupancy, field_, grid2, reason, goal,
                                          clock=self._trajectory_time(context, s), **limits)
        if (request is not None or reason == "restore_limits") and new.trajectory is None \
                and s.trajectory is not None:
            # Asked by the monitor or to restore the limits, no plan was found: keep following the
            # current trajectory (its clock runs on).
            new = dataclasses.replace(s, failures=new.failures, events=new.events)
            self._reset_clock(context, state, now, request, restart=False)
        else:
            # A kept wait (the same trajectory; the new plan not taken) runs on at its clock.
            kept = new.trajectory is not None and new.trajectory is s.trajectory
            self._reset_clock(context, state, now, request, restart=not kept)
        state.get_mutable_abstract_state(self._state_index).set_value(new)
        return EventStatus.Succeeded()

    def _replan_reason(self, s: PlannerState, now: float, pose, field_, t: float | None = None) -> str | None:
        cfg = self._config
        if s.trajectory is None:
            last = s.events[-1] if s.events else None
            if last is not None and last.status != "exact_solution" and now - last.time < cfg.retry_delay - 1e-9:
                return None  # hold still a while before the next attempt: the map may clear
            return "no_trajectory"
        t = now - s.t0 if t is None else t  # the trajectory's parameter (time-scaled when governed)
        ref = np.asarray(s.trajectory.at_scalar(t)[:2])
        if np.linalg.norm(ref - pose[:2]) > cfg.deviation_limit:
            return "deviation"
        here = float(field_.distance(pose[None, :2])[0])
        if rest_blocked(cfg, s, pose, t, field_, here):
            return "blocked"
        if s.inflation < cfg.inflation and here > cfg.inflation + cfg.plan_margin + 0.05:
            return "restore_inflation"  # the robot got clear: plan again with the full margin
        return None

    def _plan_inflations(self, here: float, field_, start, goal, lower, upper) -> list[float]:
        """The inflations a plan from a robot ``here`` from the nearest obstacle tries, in order:
        those of inflation + plan_margin, + plan_margin / 2 and the bare inflation (or, closer
        than that, the current distance) whose free space can join start and goal
        (:func:`corridor_open`); empty when none can (no plan exists: the planner is not run).
        The corridor test is a necessary condition (on a lattice of half the map's cells, with
        that lattice's slack), so a margin it lets through may still close at a door a few
        centimetres too narrow: the planner then runs out of iterations there, and the next
        inflation is tried."""
        cfg = self._config
        full = cfg.inflation
        candidates = [c for c in (full + cfg.plan_margin, full + 0.5 * cfg.plan_margin, full) if here > c + 1e-3]
        if not candidates:
            candidates = [max(cfg.min_inflation, here - 0.02)]
        tolerance = min(cfg.goal_tolerance, 0.5 * cfg.goal_tolerance + 0.05)
        return [inflation for inflation in dict.fromkeys(candidates)
                if corridor_open(field_, start, goal, inflation, tolerance, lower, upper)]

    def _plan(self, s: PlannerState, now: float, pose, speed: float, occupancy, field_, grid2, reason: str,
              goal, limits: DdrLimits | None = None, options=None, moving=None) -> PlannerState:
        cfg = self._config
        here = float(field_.distance(pose[None, :2])[0])
        hold = (float(pose[0]), float(pose[1]), float(pose[2]))
        # The whole footprint stays inside the map: its centre keeps the robot's radius from the edges.
        lower = grid2.lower + cfg.robot_radius
        upper = grid2.lower + np.asarray(grid2.shape) * grid2.resolution - cfg.robot_radius
        start = np.clip(pose[:2], lower, upper)
        tic = time.perf_counter()
        status, path_length, refined_length, refinement = "invalid_start", math.nan, math.nan, "none"
        trajectory = None
        goal = np.clip(goal, lower, upper)
        inflations = []
        if here > cfg.min_inflation:
            inflations = self._plan_inflations(here, field_, start, goal, lower, upper)
            if not inflations:
                status = "no_corridor"
        for inflation in inflations:
            problem = make_grid_problem(
                occupancy, grid2, start=start, goal=goal, inflation=inflation, bounds=np.column_stack([lower, upper]),
                goal_tolerance=min(cfg.goal_tolerance, 0.5 * cfg.goal_tolerance + 0.05),
                sensors=self._planar_sensors, unknown_is_occupied=cfg.unknown_is_occupied, name="closed_loop",
                checker=cfg.map_checker, known=self._known, known_cells=self._known_cells(moving))
            rng = np.random.default_rng([cfg.seed, s.replans + s.failures])
            planner = make_planner(cfg.planner, rng=rng, options=self._options if options is None else options)
            result = planner.solve(problem, self._termination())
            status = result.status.value
            if result.success:
                path = np.asarray(result.path, dtype=float)
                if cfg.simplify:
                    simplified = simplify_path(path, problem.motion)
                    if simplified.valid:
                        path = simplified.path
                path_length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
                trajectory, inflation, refinement, refined_length = self._trajectory(
                    path, pose, speed, field_, problem, inflation, lower, upper, limits=limits)
                break
            if result.status.value != "timeout":
                break  # only running out of iterations says the corridor may be too narrow
        elapsed = time.perf_counter() - tic
        route = () if trajectory is None else tuple(
            (round(x, 3), round(y, 3)) for x, y in trajectory.sample(ROUTE_SPACING)[1].tolist())
        event = PlanEvent(now, reason, status, elapsed, refinement, path_length, refined_length, route)
        if trajectory is None:
            return dataclasses.replace(s, trajectory=None, hold=hold, failures=s.failures + 1,
                                       events=s.events + (event,))
        return dataclasses.replace(s, trajectory=trajectory, t0=now, hold=None, inflation=inflation,
                                   replans=s.replans + 1, events=s.events + (event,))

    def _termination(self):
        cfg = self._config
        limit = IterationLimit(cfg.max_iterations)
        return limit if cfg.time_limit is None else limit | TimeLimit(cfg.time_limit)

    def _trajectory(self, path, pose, speed, field_, problem, inflation, lower, upper, limits=None):
        """The timed trajectory along ``path`` (planned with ``inflation``), the inflation it
        keeps, its refinement status and length.

        The trajectory may use half the plan margin: it must keep ``keep =
        max(min_inflation, inflation - plan_margin / 2, the nominal inflation)`` (at most
        ``inflation``) from the map's occupied cells. Candidates, in order: the
        B-spline refinement, the polyline with its corners rounded by fillets
        at most a quarter of the margin from it, and the polyline itself
        (turning in place at its corners). The first whose executed curve
        :func:`trajectory_keeps` ``keep`` is taken; the polyline always
        does, since the planner's motion validator accepted each of its
        segments at ``inflation``. Before the polyline, fillets within
        ``FILLET_TOLERANCE`` of it keeping ``keep - FILLET_TOLERANCE`` (less than
        ``check_slack``, so its own replan check does not reject it): a
        polyline of centimetre edges along the inflation is otherwise driven
        stopping at every vertex (a benchmark scene's 19 m plan took 101 s).
        """
        cfg = self._config
        limits = cfg.limits if limits is None else limits
        keep = min(inflation, max(cfg.min_inflation, inflation - 0.5 * cfg.plan_margin, cfg.inflation))
        from ptm_drake.occupancy import GridMotionValidator
        from ptm_drake.space import RealVectorSpace

        space = RealVectorSpace(lower, upper)
        status = "off"
        if cfg.refine:
            from ptm_drake.systems.spline_refinement import refine_base_trajectory

            motion = GridMotionValidator(field_, space, inflation=keep)
            # The program uses obstacles within 1.5 m of the required clearance (its
            # ``influence``): the exact nearest-surface search need not look farther.
            def surface_query(points, _cap=keep + 1.5 + field_.resolution):
                return field_.surface_query(points, cap=_cap)

            out = refine_base_trajectory(
                path, surface_query=surface_query, motion_validator=motion, lower=lower, upper=upper,
                safe_distance=keep, limits=limits, start_heading=float(pose[2]), start_speed=speed,
                max_rounds=cfg.refine_rounds)
            status = out.status
            if out.status == "refined" and trajectory_keeps(out.trajectory, field_, space, keep):
                return out.trajectory, keep, out.status, float(out.length)
            if out.status == "refined":
                status = "refined_rejected"
        fillet = max(0.01, 0.25 * cfg.plan_margin)
        traj = BaseTrajectory(path, limits, start_speed=speed, start_heading=float(pose[2]),
                              max_deviation=fillet)
        if trajectory_keeps(traj, field_, space, keep):
            return traj, keep, status, traj.length
        # A path that hugs the inflation (a corner wrapped in centimetre edges, a passage just
        # wide enough) leaves the fillets no room: rounded within FILLET_TOLERANCE, it is driven
        # without stopping at every vertex, and keeps that much less.
        close = keep - FILLET_TOLERANCE
        traj = BaseTrajectory(path, limits, start_speed=speed, start_heading=float(pose[2]),
                              max_deviation=FILLET_TOLERANCE)
        if close > 0 and trajectory_keeps(traj, field_, space, close):
            return traj, close, status + "_close_fillets", traj.length
        traj = BaseTrajectory(path, limits, start_speed=speed, start_heading=float(pose[2]), max_deviation=0.0)
        return traj, keep, status + "_polyline", traj.length

    # ------------------------------------------------------------------ outputs

    def _calc_reference(self, context, output: BasicVector):
        s = self._planner_state(context)
        if s.trajectory is not None:
            if self._clock is None:
                output.SetFromVector(s.trajectory.at_scalar(context.get_time() - s.t0))
            else:  # time-scaled: the pose at tau, the velocities times d tau / dt
                x, y, theta, v, omega = s.trajectory.at_scalar(self._trajectory_time(context, s))
                rate = float(context.get_discrete_state(self._clock).get_value()[2])
                output.SetFromVector([x, y, theta, rate * v, rate * omega])
            return
        hold = s.hold if s.hold is not None else self._start_hold
        if hold is not None:
            output.SetFromVector([hold[0], hold[1], hold[2], 0.0, 0.0])
            return
        base = np.asarray(self._base.Eval(context))  # declared: base_state feeds base_reference
        output.SetFromVector([base[0], base[1], base[2], 0.0, 0.0])

    def _calc_arm(self, context, output: BasicVector):
        output.SetFromVector(context.get_numeric_parameter(self._arm_index).get_value())

    def _calc_replans(self, context, output: BasicVector):
        output.SetAtIndex(0, float(self._planner_state(context).replans))

    def _calc_reached(self, context, output: BasicVector):
        output.SetAtIndex(0, 1.0 if np.isfinite(self._planner_state(context).reached_time) else 0.0)

    # ------------------------------------------------------------------ governed by the safety monitor

    def _declare_clock(self, period: float, offset: float):
        """The trajectory clock's inputs, state and update (``clock_period`` given); its state ticket."""
        if not (period > 0 and offset >= 0):
            raise ValueError("clock_period must be > 0 and clock_offset >= 0")
        self._speed_scale = self.DeclareVectorInputPort("speed_scale", 1)
        self._replan_request = self.DeclareVectorInputPort("replan_request", 1)
        self._limit_scale = self.DeclareVectorInputPort("limit_scale", 1)
        # tau at the last clock update, that update's time, the rate s since then, the last request
        # served, and the limit scale the current trajectory was planned with.
        self._clock = self.DeclareDiscreteState(np.array([0.0, 0.0, 1.0, 0.0, 1.0]))
        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=period, offset_sec=offset, update=self._clock_update)
        return self.discrete_state_ticket(self._clock)

    def _clock_update(self, context, discrete_state):
        tau, t_last, rate, served, sigma = context.get_discrete_state(self._clock).get_value()
        now = context.get_time()
        rate_in = min(max(float(self._speed_scale.Eval(context)[0]), 0.0), 1.0)
        discrete_state.get_mutable_vector(self._clock).SetFromVector(
            [tau + rate * (now - t_last), now, rate_in, served, sigma])
        return EventStatus.Succeeded()

    def _trajectory_time(self, context, s: PlannerState) -> float:
        """The current trajectory's parameter: wall time since the plan, or the governed tau."""
        if self._clock is None:
            return context.get_time() - s.t0
        tau, t_last, rate = context.get_discrete_state(self._clock).get_value()[:3]
        return float(tau + rate * (context.get_time() - t_last))

    def _pending_request(self, context) -> int | None:
        """The governor's replan request not yet served (its count), or None."""
        if self._clock is None:
            return None
        request = int(round(float(self._replan_request.Eval(context)[0])))
        served = int(round(float(context.get_discrete_state(self._clock).get_value()[3])))
        return request if request > served else None

    def _reset_clock(self, context, state, now: float, request: int | None, restart: bool = True) -> None:
        """After a plan at ``now``: tau restarts at 0 (a new trajectory; ``restart``) and the
        trajectory's limit scale is the current one; the request is served."""
        if self._clock is None:
            return
        tau, t_last, rate, served, sigma = context.get_discrete_state(self._clock).get_value()
        served = float(request) if request is not None else served
        # Kept (no new plan): a failed "restore_limits" is not tried again at every check.
        clock = [0.0, now, rate, served, self._limit_scale_now(context)] if restart else \
            [tau, t_last, rate, served, max(sigma, self._limit_scale_now(context))]
        state.get_mutable_discrete_state(self._clock).SetFromVector(clock)

    def _limit_scale_now(self, context) -> float:
        return min(max(float(self._limit_scale.Eval(context)[0]), 0.0), 1.0)

    def _limits_restored(self, context, s: PlannerState) -> str | None:
        """The reason "restore_limits" when the current trajectory was planned with a limit scale
        below 1 and the governor's is back at 1 (plan again at full speed), else None."""
        if self._clock is None or s.trajectory is None:
            return None
        planned = float(context.get_discrete_state(self._clock).get_value()[4])
        return "restore_limits" if planned < 1.0 and self._limit_scale_now(context) >= 1.0 else None

    def _governed_limits(self, context, grid2) -> dict:
        """The replan's speed limit and IRPA step bound, scaled by the governor's ``limit_scale``."""
        if self._clock is None:
            return {}
        sigma = self._limit_scale_now(context)
        if sigma >= 1.0:
            return {}
        out = {"limits": scaled_limits(self._config.limits, sigma)}
        options = self._options
        if dataclasses.is_dataclass(options) and getattr(options, "adaptive_step", False) \
                and hasattr(options, "step_max"):
            from ptm_drake.planners.base import resolve_range
            from ptm_drake.space import RealVectorSpace

            # The space _plan plans in: the footprint's centre keeps the robot's radius from the map's edges.
            r = self._config.robot_radius
            lower = np.asarray(grid2.lower, float) + r
            upper = np.asarray(grid2.lower, float) + np.asarray(grid2.shape) * grid2.resolution - r
            space = RealVectorSpace(lower, upper)
            concrete = options.resolve(space) if hasattr(options, "resolve") else options  # lengths of the scene
            step_max = resolve_range(concrete.step_max, space)
            step_min = min(concrete.step_min, step_max)
            out["options"] = dataclasses.replace(options, step_max=scaled_step_max(step_max, step_min, sigma))
        return out
