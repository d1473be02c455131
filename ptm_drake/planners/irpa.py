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
* ``dead_zone_simplification`` - dead-zone path simplification (Table 2),
  and pruning of tree nodes in dead zones that failed to expand
  ``dead_end_failures`` times (closed dead zones) from later nearest-node
  selection.

Both sensor strategies run on the path resampled every ``backtrack_step``
and repeat until the path length changes by less than ``refine_tolerance``
(the paper's Path_er and its 0.01 threshold).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ptm_drake.learning.features import LABELS, branch_sequence, expansion_features
from ptm_drake.planners.base import Planner, SearchOutcome, Tree, UniformBatchSampler, resolve_range, check_options
from ptm_drake.postprocess import refine
from ptm_drake.problem import Problem, Progress, Status, TerminationCondition
from ptm_drake.sensors import SensorField, deploy_greedy, occupancy_grid
from ptm_drake.space import ClearanceOracle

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
    step_min: float = 0.5
    """Shortest adaptive step (a length in the space's units); at most ``step_max``."""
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
    inhibition_band: float = 1.0
    """rho: obstacles inhibit within this clearance."""
    inhibition_weight: float = 1.0
    """w: weight of the inhibition term in Phi (a length per length)."""
    max_rejections: int = 10
    """After this many consecutive gated rejections one expansion is accepted."""
    barrier_marks: bool = True
    """Complex obstacle function on explored positions (reject re-exploration)."""
    barrier_radius: float = 0.25
    """Radius of the extended area around each explored node (at most half the
    shortest step, step_min, so that a shortest move is never marked by its own parent)."""
    goal_connect: bool = True
    """A new closest-to-goal node tries the straight line to the goal."""
    use_sensors: bool = True
    """Use the visual sensors (the problem's, or an automatic deployment)."""
    auto_sensor_count: int = 12
    auto_sensor_radius: float = 5.0
    auto_sensor_resolution: float = 1.0
    backtracking: bool = True
    """Path-marking backtracking from sensor-marked waypoints."""
    dead_zone_simplification: bool = True
    """Dead-zone path simplification and dead-end pruning."""
    dead_end_failures: int = 3
    """Failed expansions after which a dead-zone node is pruned."""
    backtrack_step: float = 0.2
    """Resampling step of the path for backtracking (paper: 0.2)."""
    refine_tolerance: float = 0.01
    """Stop refining when the length changes less than this (paper: 0.01)."""
    max_refine_rounds: int = 30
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

    def __post_init__(self):
        check_options(self, step="length", goal_bias="fraction", adaptive_step="flag", step_min="length", step_max="length", equilibrium_gain="nonnegative", certify="flag", gating="flag", inhibition_band="nonnegative", inhibition_weight="nonnegative", max_rejections="count0", barrier_marks="flag", barrier_radius="nonnegative", goal_connect="flag", use_sensors="flag", auto_sensor_count="count", auto_sensor_radius="length", auto_sensor_resolution="length", backtracking="flag", dead_zone_simplification="flag", dead_end_failures="count", backtrack_step="length", refine_tolerance="nonnegative", max_refine_rounds="count0", screen_theta="fraction", screen_batch="count", screen_max_rejections="count0")


@dataclass(frozen=True, slots=True)
class _Candidate:
    """An expansion proposed by IRPA's ``propose`` and decided by its ``commit``."""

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
        if self.options.screening:
            from ptm_drake.learning.screening import load_screener

            self.screener = load_screener(self.options.screening)
            unknown = [c for c in self.options.screen_classes.split(",") if c.strip() and c.strip() not in LABELS]
            if unknown:
                raise ValueError(f"IRPAOptions.screen_classes: unknown class {unknown[0]!r} (classes: {', '.join(LABELS)})")
        if self.options.potential not in ("length", "ratio"):
            raise ValueError(f"IRPAOptions.potential must be 'length' or 'ratio', got {self.options.potential!r}")

    def _sensors(self, problem: Problem) -> SensorField | None:
        o = self.options
        if not o.use_sensors:
            return None
        if problem.sensors is not None:
            return problem.sensors
        if problem.space.dim > 3:
            # Visual sensors cover a 2D/3D workspace; a joint space has none to deploy.
            return None
        grid = occupancy_grid(problem.validity, problem.space.lower, problem.space.upper, o.auto_sensor_resolution)
        return deploy_greedy(grid, o.auto_sensor_count, o.auto_sensor_radius)

    def _search(self, problem: Problem, termination: TerminationCondition, progress: Progress) -> SearchOutcome:
        o = self.options
        dim = problem.space.dim
        goal = problem.goal
        motion = problem.motion
        space = problem.space
        recorder = self.recorder
        track = recorder is not None
        # Clearances are asked for only by the components that use them: with every
        # component off, IRPA asks exactly what Goal-bias RRT asks.
        wants_clearance = o.adaptive_step or o.gating or o.certify or track or self.screener is not None
        oracle = problem.validity if wants_clearance and isinstance(problem.validity, ClearanceOracle) else None
        sensors = self._sensors(problem)
        adaptive = o.adaptive_step and oracle is not None
        gating = o.gating and oracle is not None
        certify = o.certify and oracle is not None
        prune = o.dead_zone_simplification and sensors is not None
        step_max = resolve_range(o.step_max, space)
        step_min = min(o.step_min, step_max)
        step_fixed = resolve_range(o.step, space)
        # Nodes other than the closest so far try the goal within one (shortest) step.
        connect_radius = step_min if adaptive else step_fixed

        tree = Tree(dim)
        tree.add(problem.start, -1, 0.0)
        c_start = self._clearances(oracle, problem.start)
        r_goal = self._radius(self._clearances(oracle, goal))
        radii = [self._radius(c_start)]  # per node: clearance R of the safety circle
        goal_dist = [float(np.linalg.norm(goal - problem.start))]
        phi = [self._phi(goal_dist[0], c_start)]
        failures = [0]
        dead_pen = np.zeros(1024)  # +inf once a node is pruned
        in_dead_zone = [bool(sensors is not None and sensors.dead_zone(problem.start)[0])]
        if track:
            recorder.begin(problem)
        node_features = []
        if track or self.screener is not None:
            node_features = [expansion_features(
                problem.start, problem.start, goal, space.lower, space.upper, radius_near=radii[0],
                clearances_new=c_start, covered=not in_dead_zone[0], step_max=step_max,
                inhibition_band=o.inhibition_band)]
        best_goal_dist = float(np.linalg.norm(goal - problem.start))
        sampler = UniformBatchSampler(self.rng, space.lower, space.upper)
        extra = {"gated_rejections": 0, "barrier_rejections": 0, "certified_motions": 0, "pruned_nodes": 0}

        def finish(i_last: int, with_goal: bool) -> SearchOutcome:
            if track:
                recorder.end(tree.parents.copy(), i_last)
            if with_goal:  # the goal joins the tree, as in every RRT of the project
                i_last = tree.add(goal, i_last, tree.costs[i_last] + float(np.linalg.norm(goal - tree.nodes[i_last])))
            raw = tree.path_to(i_last)
            search_time = progress.elapsed
            progress.solved = True
            path = raw
            if sensors is not None and (o.backtracking or o.dead_zone_simplification):
                path, lengths = refine(
                    raw, motion, covered=sensors.covered, backtracking=o.backtracking,
                    dead_zone_simplification=o.dead_zone_simplification,
                    backtrack_step=o.backtrack_step, tolerance=o.refine_tolerance,
                    max_rounds=o.max_refine_rounds,
                )
                extra["refine_lengths"] = lengths
            extra["sensors"] = 0 if sensors is None else len(sensors)
            return SearchOutcome(Status.EXACT_SOLUTION, path, [tree], search_time, raw_path=raw, extra=extra,
                                 certified_motions=extra["certified_motions"])

        if o.goal_connect and motion.check_motion(problem.start, goal):
            return finish(0, True)

        lower, upper = space.lower, space.upper
        length_potential = o.potential == "length"
        screener = self.screener
        drop_classes = {LABELS.index(c.strip()) for c in o.screen_classes.split(",") if c.strip()}
        need_seq = track or screener is not None
        seq_len = recorder.seq_len if track else (screener.seq_len if screener is not None else 0)
        state = {"rejections": 0, "screen_rejections": 0, "n_dead": 0, "dead_pen": dead_pen,
                 "best_goal_dist": best_goal_dist}

        # The marks may not cover the shortest step: a move of step_min from x_near
        # would land in x_near's own mark, and near obstacles (where the adaptive
        # step is step_min) the tree could never grow.
        barrier_r2 = min(o.barrier_radius, 0.5 * (step_min if adaptive else step_fixed)) ** 2

        def propose():
            """One iteration up to the motion decision: a :class:`_Candidate`, or None."""
            x_rand = goal if (o.goal_bias > 0 and sampler.coin() < o.goal_bias) else sampler.uniform()
            d2 = tree.sq_distances(x_rand)
            if prune and state["n_dead"]:
                d2 = d2 + state["dead_pen"][: tree.size]
            i_near = int(np.argmin(d2))
            if d2[i_near] == np.inf:  # every node pruned: fall back to all of them
                i_near = int(np.argmin(tree.sq_distances(x_rand)))
            x_near = tree.nodes[i_near]
            direction = x_rand - x_near
            dist = math.sqrt(float(direction @ direction))
            if dist == 0.0:
                return None
            direction = direction / dist
            # R: the real-time safety radius (0 when no clearance is known).
            radius = radii[i_near]
            if adaptive:
                ng = goal_dist[i_near]
                cos_goal = float(direction @ (goal - x_near)) / ng if ng > 0 else 0.0
                step = min(max(radius + o.equilibrium_gain * step_min * cos_goal, step_min), step_max)
            else:
                step = step_fixed
            if dist <= step:
                x_new, length = x_rand.copy(), dist
            else:
                x_new, length = x_near + (x_rand - x_near) * (step / dist), step  # as base.steer
            d_goal = math.dist(x_new, goal)
            gate_open = state["rejections"] >= o.max_rejections
            # Phi >= goal distance, so this cheap test rejects most bad moves early.
            if gating and not gate_open and length_potential and d_goal >= phi[i_near]:
                state["rejections"] += 1
                extra["gated_rejections"] += 1
                return None
            if o.barrier_marks and tree.size > 1:
                if float(tree.sq_distances(x_new).min()) < barrier_r2:
                    extra["barrier_rejections"] += 1
                    return None
            c_new = self._clearances(oracle, x_new)
            phi_new = self._phi(d_goal, c_new)
            if gating and not gate_open and phi_new >= phi[i_near]:
                state["rejections"] += 1
                extra["gated_rejections"] += 1
                return None
            r_new = self._radius(c_new)
            new_in_dead_zone = bool(sensors is not None and sensors.dead_zone(x_new)[0])
            f_new = seq = None
            # x_new inside an extended area is known invalid: no decision to learn or screen.
            trivial = oracle is not None and r_new <= 0.0
            if need_seq and not trivial:
                f_new = expansion_features(
                    x_near, x_new, goal, lower, upper, radius_near=radius, clearances_new=c_new,
                    covered=not new_in_dead_zone, step_max=step_max, inhibition_band=o.inhibition_band)
                seq = branch_sequence(node_features, tree.parents, i_near, f_new, seq_len)
            return _Candidate(i_near=i_near, x_new=x_new, length=length, radius_near=radius, goal_distance=d_goal,
                              clearances=c_new, potential=phi_new, radius_new=r_new, in_dead_zone=new_in_dead_zone,
                              known_invalid=trivial, features=f_new, sequence=seq, iteration=progress.iterations)

        def commit(cand):
            """The motion decision for a candidate; a finished outcome, or None."""
            i_near, x_new, length, radius = cand.i_near, cand.x_new, cand.length, cand.radius_near
            d_goal, phi_new, r_new, new_in_dead_zone = cand.goal_distance, cand.potential, cand.radius_new, cand.in_dead_zone
            trivial, f_new, seq, iteration = cand.known_invalid, cand.features, cand.sequence, cand.iteration
            x_near = tree.nodes[i_near]
            # The safety circles of x_near and x_new are obstacle-free; when
            # together they cover the segment it needs no collision check.
            in_bounds = bool(np.all((x_new >= lower) & (x_new <= upper)))
            if certify and in_bounds and length < radius + r_new:
                extra["certified_motions"] += 1
            elif trivial or not motion.check_motion(x_near, x_new):
                if track and not trivial:
                    recorder.candidate(seq, i_near, -1, iteration)
                failures[i_near] += 1
                if prune and in_dead_zone[i_near] and failures[i_near] >= o.dead_end_failures and i_near != 0:
                    if state["dead_pen"][i_near] == 0.0:
                        extra["pruned_nodes"] += 1
                        state["n_dead"] += 1
                    state["dead_pen"][i_near] = np.inf
                return None
            state["rejections"] = 0
            i_new = tree.add(x_new, i_near, tree.costs[i_near] + length)
            radii.append(r_new)
            goal_dist.append(d_goal)
            phi.append(phi_new)
            failures.append(0)
            if i_new >= len(state["dead_pen"]):
                state["dead_pen"] = np.concatenate([state["dead_pen"], np.zeros(len(state["dead_pen"]))])
            in_dead_zone.append(new_in_dead_zone)
            if need_seq:
                node_features.append(f_new)
            if track:
                recorder.candidate(seq, i_near, i_new, iteration)
            if d_goal <= problem.goal_tolerance:
                return finish(i_new, False)
            if o.goal_connect and d_goal < state["best_goal_dist"]:
                state["best_goal_dist"] = d_goal
                certified_goal = certify and d_goal < r_new + r_goal
                if certified_goal or motion.check_motion(x_new, goal):
                    extra["certified_motions"] += int(certified_goal)
                    return finish(i_new, True)
            elif d_goal <= connect_radius and motion.check_motion(x_new, goal):
                return finish(i_new, True)
            return None

        while not termination(progress):
            if screener is None:
                if progress.iterations:
                    self._notify(progress, [tree])
                progress.iterations += 1
                cand = propose()
                if cand is not None:
                    done = commit(cand)
                    if done is not None:
                        return done
                continue
            # Learned screening: propose a batch against the current tree, ask
            # the Classification LSTM once, then decide the survivors in order.
            batch = []
            while len(batch) < o.screen_batch and not termination(progress):
                if progress.iterations:
                    self._notify(progress, [tree])
                progress.iterations += 1
                cand = propose()
                if cand is not None:
                    batch.append(cand)
            if not batch:
                continue
            real = [k for k, c in enumerate(batch) if c.sequence is not None]
            verdict = np.full(len(batch), -1)
            if real:
                verdict[real] = screener.predict(np.stack([batch[k].sequence for k in real]), theta=o.screen_theta)
            extra["screened"] = extra.get("screened", 0) + len(real)
            for cand, v in zip(batch, verdict):
                if v in drop_classes and state["screen_rejections"] < o.screen_max_rejections:
                    state["screen_rejections"] += 1
                    extra["screen_rejections"] = extra.get("screen_rejections", 0) + 1
                    continue
                state["screen_rejections"] = 0
                done = commit(cand)
                if done is not None:
                    return done
        if track:
            recorder.end(tree.parents.copy(), None)
        return SearchOutcome(Status.TIMEOUT, np.zeros((0, dim)), [tree], progress.elapsed, extra=extra,
                             certified_motions=extra["certified_motions"])

    @staticmethod
    def _clearances(oracle, x):
        if oracle is None:
            return None
        return oracle.obstacle_clearances(x)[0]

    @staticmethod
    def _radius(clearances) -> float:
        """Safety radius from per-obstacle clearances (0 when unknown)."""
        if clearances is None:
            return 0.0
        return float(clearances.min()) if clearances.size else math.inf

    def _phi(self, goal_distance: float, clearances) -> float:
        """Gating potential: goal distance (excitation) plus obstacle inhibition."""
        o = self.options
        if o.potential == "ratio":
            q = 0.0 if clearances is None else float((1.0 / (np.maximum(clearances, 0.0) + 1e-6)).sum())
            return -(1.0 / (goal_distance + 1e-6) - q)
        if clearances is None or clearances.size == 0:
            return goal_distance
        return goal_distance + o.inhibition_weight * float(np.maximum(o.inhibition_band - clearances, 0.0).sum())
