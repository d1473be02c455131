"""Drake collision checking for the ddr_arm robot, behind ptm_drake's interfaces.

The robot (``urdf/ddr_arm.urdf``, see :mod:`ptm_drake.systems.robot` and
``docs/robot.md``: a differential-drive base on a planar joint with two
driven wheels, carrying a 6-DOF arm) and a scene (by default ``urdf/scene_paper2d.urdf``,
the paper's 50 x 30 map) are loaded into a :class:`RobotDiagram`; a
:class:`SceneGraphCollisionChecker` answers the queries. Two wrappers make it
"just another" validity checker and motion validator, so every planner in
:mod:`ptm_drake.planners` runs on the real robot:

* :class:`DrakeValidityChecker` - ``CheckConfigsCollisionFree`` for batches
  of states, plus clearances from ``CalcRobotClearance`` (the
  :class:`~ptm_drake.space.ClearanceOracle` that IRPA's safety circles and
  gating use);
* :class:`DrakeMotionValidator` - segments certified collision-free at
  every point, not only at its samples: samples spaced so that no robot
  point moves more than a margin between them, each checked with the
  padding raised by that margin, and on long base segments clearance balls
  (see the class and docs/drake.md).

Planning happens in a *subspace* of the plant's 11 positions (x, y, theta of
the base, the two wheel angles, the six arm joints): :class:`JointSubspace`
holds which positions are planned and the values of the others.
:func:`make_drake_problem` builds a :class:`~ptm_drake.problem.Problem` for
``joints="base"`` (arm held folded), ``"arm"`` (base held at a pose) or
``"all"`` (base and arm). The wheel angles are never planned: they are held
at 0, and since a wheel's geometry is a cylinder about its own axle its
spin changes no distance and no collision.

Clearance is a configuration-space distance. IRPA skips the collision check
of a segment shorter than the sum of its endpoints' clearances, so a
clearance must bound how far the *configuration* may move before anything
touches. It is the workspace distance from ``CalcRobotClearance`` divided by
a Lipschitz constant L of the robot's geometry (no robot point moves more than
L * |dq| when the planned coordinates move by dq), computed from the model by
:func:`motion_bound`, after the motion validator's margin is taken off (so a
segment the clearances certify is one the motion validator accepts).
"""

from __future__ import annotations

import functools
import math
import struct
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
from pydrake.common import Parallelism
from pydrake.geometry import Box, Capsule, Cylinder, Ellipsoid, Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.tree import BodyIndex, JointIndex, ModelInstanceIndex
from pydrake.planning import (
    CollisionChecker,
    LinearDistanceAndInterpolationProvider,
    RobotCollisionType,
    RobotDiagram,
    RobotDiagramBuilder,
    SceneGraphCollisionChecker,
)

from ptm_drake.problem import Problem
from ptm_drake.scenario import load_scenario
from ptm_drake.sensors import SensorField
from ptm_drake.space import ClearanceOracle, MotionValidator, RealVectorSpace, StateValidityChecker
from ptm_drake.systems.robot import (
    ARM_ACTUATORS,
    ARM_JOINTS,
    BASE_JOINT,
    FOLDED_ARM,
    FOOTPRINT_RADIUS,
    PACKAGE_XML,
    ROBOT_HEIGHT,
    ROBOT_URL,
    TOOL_FRAME,
    TRACK_WIDTH,
    WHEEL_ACTUATORS,
    WHEEL_JOINTS,
    WHEEL_RADIUS,
    add_ddr_arm,
    arm_position_indices,
    base_position_indices,
    default_configuration,
)

__all__ = [
    # re-exported from ptm_drake.systems.robot, for compatibility
    "PACKAGE_XML",
    "ROBOT_URL",
    "BASE_JOINT",
    "WHEEL_JOINTS",
    "WHEEL_ACTUATORS",
    "ARM_JOINTS",
    "ARM_ACTUATORS",
    "FOLDED_ARM",
    "TOOL_FRAME",
    "WHEEL_RADIUS",
    "TRACK_WIDTH",
    "FOOTPRINT_RADIUS",
    "ROBOT_HEIGHT",
    # defined here
    "SCENE_URL",
    "SCENE_ROOT",
    "JointSubspace",
    "build_robot_diagram",
    "make_collision_checker",
    "motion_bound",
    "DrakeValidityChecker",
    "DrakeMotionValidator",
    "make_drake_problem",
    "robot_validators",
    "ROBOT_LENGTH_UNIT",
]

SCENE_URL = "package://ptm_drake_models/scene_paper2d.urdf"
SCENE_ROOT = "map"
"""The scene's root link, welded to the world."""
PAPER_2D = "paper-2d"
ROBOT_LENGTH_UNIT = 1.0
"""The length unit of every robot planning space: its coordinates are metres (x, y) and radians
(theta, the arm's joints), and the robot's size, padding and edge step are in metres whatever the
map's size; a map's extent says nothing about them (a joint space's is sqrt(sum of joint ranges^2)).
The planners' scene-relative lengths (IRPA's step_min, ...; docs/irpa.md) are then the paper map's
values in metres and radians (docs/drake.md, "Lengths on the robot")."""

Joints = Literal["base", "arm", "all"]


# --------------------------------------------------------------------------- model


def build_robot_diagram(
    *,
    robot_url: str = ROBOT_URL,
    scene_url: str | None = SCENE_URL,
    scene_root: str = SCENE_ROOT,
    package_xml: Path | str = PACKAGE_XML,
) -> tuple[RobotDiagram, ModelInstanceIndex, ModelInstanceIndex | None]:
    """The finalized robot + scene diagram, the robot's and the scene's model instances.

    The package map gets ``package_xml`` (``ptm_drake_models``), so models
    refer to each other by ``package://`` URIs only; the default robot is
    loaded by :func:`ptm_drake.systems.robot.add_ddr_arm`. The scene's frame
    ``scene_root`` is welded to the world; ``scene_url=None`` gives the robot alone.
    """
    builder = RobotDiagramBuilder(time_step=0.0)
    parser: Parser = builder.parser()
    plant = builder.plant()
    parser.package_map().AddPackageXml(str(package_xml))
    if robot_url == ROBOT_URL:
        robot = add_ddr_arm(plant, parser=parser)
    else:
        (robot,) = parser.AddModelsFromUrl(robot_url)
    scene = None
    if scene_url is not None:
        (scene,) = parser.AddModelsFromUrl(scene_url)
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(scene_root, scene), RigidTransform())
    plant.Finalize()
    return builder.Build(), robot, scene


def make_collision_checker(
    *,
    diagram: RobotDiagram,
    robot: ModelInstanceIndex,
    distance_weights: np.ndarray | None = None,
    edge_step_size: float = 0.05,
    padding: float = 0.05,
) -> SceneGraphCollisionChecker:
    """A :class:`SceneGraphCollisionChecker` for ``robot``; it takes ownership of ``diagram``.

    The configuration distance is the weighted Euclidean norm
    ``|w * (q1 - q2)|`` over the plant's positions (Drake's
    ``LinearDistanceAndInterpolationProvider``: the same metric as a Python
    ``configuration_distance_function`` but evaluated in C++, with no
    callback into Python per edge step); ``edge_step_size`` is in its units.
    ``padding`` (m) inflates every robot-environment pair: a configuration
    closer than that to an obstacle is in collision.
    """
    plant = diagram.plant()
    if distance_weights is None:
        distance_weights = np.ones(plant.num_positions())
    provider = LinearDistanceAndInterpolationProvider(plant, np.asarray(distance_weights, dtype=float))
    return SceneGraphCollisionChecker(
        model=diagram,
        robot_model_instances=[robot],
        distance_and_interpolation_provider=provider,
        edge_step_size=float(edge_step_size),
        env_collision_padding=float(padding),
        self_collision_padding=0.0,
    )


# --------------------------------------------------------------------------- subspace


class JointSubspace:
    """Planning coordinates as a subset of the plant's positions.

    ``indices`` are the plant position indices being planned, in the order of
    the planning state; ``nominal`` is a full plant configuration that gives
    every other position its fixed value.
    """

    def __init__(self, *, indices: Sequence[int], nominal: np.ndarray, names: Sequence[str] = ()):
        self.indices = np.asarray(indices, dtype=np.int64)
        self.nominal = np.asarray(nominal, dtype=float).copy()
        self.names = tuple(names)
        if self.nominal.ndim != 1 or np.any(self.indices < 0) or np.any(self.indices >= self.nominal.size):
            raise ValueError("indices must index into the nominal configuration")
        if len(set(self.indices.tolist())) != self.indices.size:
            raise ValueError("indices must be distinct")

    @property
    def dim(self) -> int:
        return int(self.indices.size)

    def full(self, states) -> np.ndarray:
        """Plant configurations (N, nq) for planning states (N, dim)."""
        s = np.asarray(states, dtype=float)
        if s.ndim == 1:
            s = s[None]
        q = np.empty((s.shape[0], self.nominal.size))
        q[:] = self.nominal
        q[:, self.indices] = s
        return q


# --------------------------------------------------------------------------- motion bound


def bounding_radius(shape) -> float:
    """Radius of a ball about the shape's frame origin that contains it (primitive shapes)."""
    if isinstance(shape, Sphere):
        return shape.radius()
    if isinstance(shape, Box):
        return 0.5 * float(np.linalg.norm(shape.size()))
    if isinstance(shape, Cylinder):
        return math.hypot(shape.radius(), 0.5 * shape.length())
    if isinstance(shape, Capsule):
        return shape.radius() + 0.5 * shape.length()
    if isinstance(shape, Ellipsoid):
        return max(shape.a(), shape.b(), shape.c())
    raise ValueError(f"no bounding radius for {type(shape).__name__} geometry")


def _body_balls(plant, inspector, body) -> list[tuple[np.ndarray, float]]:
    """(centre in the body frame, radius) of balls bounding the body's collision geometries."""
    balls = []
    for g in plant.GetCollisionGeometriesForBody(body):
        balls.append((inspector.GetPoseInFrame(g).translation(), bounding_radius(inspector.GetShape(g))))
    return balls


def motion_bound(
    checker: CollisionChecker, subspace: JointSubspace, *, base_joint: str = BASE_JOINT
) -> tuple[float, np.ndarray]:
    """A Lipschitz constant L of the robot's motion, and per-position lever arms.

    Moving the planned coordinates by dq (straight line) moves no point of the
    robot's collision geometry by more than ``L * |dq|``. Per coordinate:

    * base x, y: 1 (a translation moves every point by |dxy|);
    * a revolute joint J: the largest distance from J's axis to any geometry
      outboard of J, bounded configuration-independently along the kinematic
      tree (joint-to-joint offsets plus each link's bounding balls);
    * base theta: the same tree bound about the base origin, or, when only
      base coordinates are planned, the horizontal reach of the (then rigid)
      robot at the held configuration (each geometry bounded by a ball).

    The drive wheels are revolute children of the base like the arm's
    shoulder: they enter the tree bounds of the base (and get lever arms of
    their own, about 0.10 m, used only if a caller plans them;
    :func:`make_drake_problem` never does).

    Then |displacement| <= |dxy| + sum_k c_k |dq_k| <= sqrt(1 + sum c_k^2) |dq|
    (Cauchy-Schwarz); the 1 is dropped when the base does not translate.
    Returns ``(L, c)`` with ``c`` the lever arm of every plant position
    (1 for x and y): a natural choice of configuration distance weights.
    """
    plant = checker.plant()
    inspector = checker.model().scene_graph().model_inspector()
    robot_instances = set(checker.robot_model_instances())
    children: dict[int, list] = {}
    for i in range(plant.num_joints()):
        joint = plant.get_joint(JointIndex(i))
        children.setdefault(int(joint.parent_body().index()), []).append(joint)

    def reach(body, origin) -> float:
        r = 0.0
        for centre, radius in _body_balls(plant, inspector, body):
            r = max(r, float(np.linalg.norm(centre - origin)) + radius)
        for joint in children.get(int(body.index()), []):
            if joint.child_body().model_instance() not in robot_instances:
                continue
            if joint.type_name() not in ("revolute", "weld"):
                raise ValueError(f"motion_bound: joint {joint.name()!r} of type {joint.type_name()} inside the robot")
            p_parent = joint.frame_on_parent().GetFixedPoseInBodyFrame().translation()
            p_child = joint.frame_on_child().GetFixedPoseInBodyFrame().translation()
            r = max(r, float(np.linalg.norm(p_parent - origin)) + reach(joint.child_body(), p_child))
        return r

    base = plant.GetJointByName(base_joint)
    base_start = base.position_start()
    planned = set(subspace.indices.tolist())
    # Anything but the base planned: the robot is not rigid, use the tree bound for theta.
    articulated = any(not (base_start <= i < base_start + 3) for i in planned)
    lever = np.ones(plant.num_positions())
    for i in range(plant.num_joints()):
        joint = plant.get_joint(JointIndex(i))
        if joint.num_positions() == 0 or joint.child_body().model_instance() not in robot_instances:
            continue
        if joint.index() == base.index():
            body = base.child_body()
            origin = base.frame_on_child().GetFixedPoseInBodyFrame().translation()
            if articulated:
                lever[base_start + 2] = reach(body, origin)
            else:
                lever[base_start + 2] = _horizontal_reach(checker, subspace, body, origin, robot_instances)
        elif joint.type_name() == "revolute":
            lever[joint.position_start()] = reach(
                joint.child_body(), joint.frame_on_child().GetFixedPoseInBodyFrame().translation())
        else:
            raise ValueError(f"motion_bound: unsupported joint type {joint.type_name()} ({joint.name()!r})")
    translation = {base_start, base_start + 1} & planned
    rotations = [lever[i] for i in planned if i not in translation]
    lipschitz = math.sqrt((1.0 if translation else 0.0) + float(np.sum(np.square(rotations))))
    return lipschitz, lever


def _horizontal_reach(checker, subspace, base_body, origin, robot_instances) -> float:
    """Largest horizontal distance of robot geometry from the base axis, robot held rigid."""
    plant = checker.plant()
    inspector = checker.model().scene_graph().model_inspector()
    context = checker.UpdatePositions(subspace.nominal)
    X_WBase = plant.EvalBodyPoseInWorld(context, base_body)
    X_BaseW = X_WBase.inverse()
    r = 0.0
    for b in (b for instance in robot_instances for b in plant.GetBodyIndices(instance)):
        body = plant.get_body(b)
        X_BaseB = X_BaseW.multiply(plant.EvalBodyPoseInWorld(context, body))
        for centre, radius in _body_balls(plant, inspector, body):
            p = X_BaseB.multiply(centre) - origin
            r = max(r, math.hypot(p[0], p[1]) + radius)
    return r


# --------------------------------------------------------------------------- wrappers


class DrakeValidityChecker(StateValidityChecker, ClearanceOracle):
    """Valid = inside the space's bounds and collision-free under the Drake checker.

    States are planning coordinates (see :class:`JointSubspace`). Batches go
    through ``CheckConfigsCollisionFree``, serial unless ``parallelize``: on
    two cores the parallel batches cut a robot solve's wall time by 9-17 % for
    IRPA and 18-33 % for OMPL's RRTConnect (docs/drake.md), and a serial run
    keeps to one core, as the benchmark's worker processes expect.

    Clearances come from ``CalcRobotClearance(q, influence_distance)``: per
    obstacle body of the scene (one column each, in body order, named by
    :attr:`obstacle_names`) the least padded distance d to any robot body,
    less the motion validator's ``motion_margin`` m, divided by the Lipschitz
    constant ``lipschitz``: (d - m) / L, a distance in the planning space
    (see :func:`motion_bound`). A state x with clearance r > 0 certifies the
    ball |y - x| < r: every robot point at y is within L |y - x| < d - m of
    where it is at x, so y is farther than padding + m from the obstacle, and
    :class:`DrakeMotionValidator` with margin m accepts any segment inside
    such balls. Obstacles farther than ``influence_distance`` (padded) report
    ``(influence_distance - m) / L`` (a lower bound). When the planned joints
    move the robot's bodies relative to one another (``self_collision=True``),
    one more column, ``"self"``, holds (d_self - m) / L for the least padded
    self-collision distance d_self: two robot points move relative to each
    other by at most L |dq| too (see :class:`DrakeMotionValidator`). A valid
    state closer than m to contact has clearance <= 0: it certifies nothing,
    and the motion validator rejects every segment through it.
    """

    def __init__(
        self,
        *,
        checker: CollisionChecker,
        space: RealVectorSpace,
        subspace: JointSubspace,
        lipschitz: float,
        influence_distance: float = 3.0,
        self_collision: bool = False,
        motion_margin: float = 0.0,
        parallelize: bool = False,
    ):
        super().__init__()
        if space.dim != subspace.dim:
            raise ValueError(f"space has {space.dim} dimensions, subspace {subspace.dim}")
        if not lipschitz > 0:
            raise ValueError("lipschitz must be > 0")
        if not influence_distance > 0:
            raise ValueError("influence_distance must be > 0")
        if not (math.isfinite(motion_margin) and 0.0 <= motion_margin < influence_distance):
            raise ValueError(f"motion_margin must be in [0, influence_distance), got {motion_margin!r}")
        self.checker = checker
        self.space = space
        self.subspace = subspace
        self.lipschitz = float(lipschitz)
        self.influence_distance = float(influence_distance)
        self.self_collision = bool(self_collision)
        self.motion_margin = float(motion_margin)
        self._parallelism = Parallelism(bool(parallelize))
        plant = checker.plant()
        robot_instances = set(checker.robot_model_instances())
        bodies = [
            plant.get_body(BodyIndex(i)) for i in range(plant.num_bodies())
            if plant.get_body(BodyIndex(i)).model_instance() not in robot_instances
            and plant.GetCollisionGeometriesForBody(plant.get_body(BodyIndex(i)))
        ]
        self.obstacle_names = tuple(b.name() for b in bodies) + (("self",) if self.self_collision else ())
        self._column = np.full(plant.num_bodies(), -1, dtype=np.int64)
        self._robot_body = np.array([checker.IsPartOfRobot(BodyIndex(i)) for i in range(plant.num_bodies())])
        for k, b in enumerate(bodies):
            self._column[int(b.index())] = k
        self._n_env = len(bodies)
        self._column_list, self._robot_body_list = self._column.tolist(), self._robot_body.tolist()
        # Least distances without per-pair bookkeeping: with a rigid robot its self pairs are
        # filtered out, else every reported pair counts (the "self" column is a column too).
        self._distance = checker if self.self_collision else _environment_only(checker)
        if self.self_collision:  # IRPA's query near obstacles: the two kinds of pairs apart
            self._env_distance = _environment_only(checker)
            self._self_distance = _robot_only(checker)
        self._probes: dict[bytes, tuple[float, float]] = {}
        self.distance_listener = None
        """Called as ``(state, d)`` with the least padded robot-environment distance d (m) of
        every :meth:`clearance_and_inhibition` query of a rigid robot: the motion validator's
        clearance balls reuse them (:func:`robot_validators`)."""

    _SELF_FIRST = 0.1
    """Influence distance (m) of the first self-distance query of :meth:`_near_values`."""

    def _clearance_and_inhibition(self, states, band):
        """IRPA's query, the same values as from :meth:`obstacle_clearances`, without sorting
        pairs into obstacles when none is within the inhibition band (pairs are then just
        distances: converting their body indices costs more than the distance query).

        With the arm planned the folded arm's own links are centimetres apart, so some pair is
        nearly always within the band: the query asks first for the pairs within it (padded
        distance below ``motion_margin + lipschitz * band``), a few instead of every pair within
        ``influence_distance``. When one is reported, the least distance is among them and so
        is every obstacle that inhibits (the others' clearances are >= band: no inhibition), the
        same two values; when none is, the full query follows."""
        q = self.subspace.full(states)
        clearance = np.empty(len(q))
        inhibition = np.zeros(len(q))
        for n in range(len(q)):
            key = states[n].tobytes() + struct.pack("d", band)
            values = self._probes.get(key)
            if values is None:
                if len(self._probes) >= self._PROBE_MEMORY:
                    self._probes.clear()
                values = self._probes[key] = self._probe(states[n], q[n], band)
            clearance[n], inhibition[n] = values
        return clearance, inhibition

    _PROBE_MEMORY = 1 << 16
    """IRPA's probes remembered per state and band: 6-7 % of them repeat one (the goal-biased
    step from the same node), on every robot problem."""

    def _probe(self, state, q, band) -> tuple[float, float]:
        """(clearance, inhibition) at one state (plant configuration q): see
        :meth:`_clearance_and_inhibition`."""
        cap = self.influence_distance
        far = (cap - self.motion_margin) / self.lipschitz >= band
        near = self.motion_margin + self.lipschitz * band  # padded distance below which a pair inhibits
        if self.self_collision and far and near > 0.0:
            values = self._near_values(q, near, band)
            if values is not None:
                return values
        rc = self._distance.CalcRobotClearance(q, cap)
        least = min(float(np.min(rc.distances())), cap) if rc.size() else cap
        if self.distance_listener is not None:
            self.distance_listener(state, least)
        c = (least - self.motion_margin) / self.lipschitz
        if far and c >= band:
            return c, 0.0
        full = self._columns(rc)
        return (float(full.min()) if full.size else math.inf), float(np.maximum(band - full, 0.0).sum())

    def _near_values(self, q, near, band):
        """(clearance, inhibition) at plant configuration q from the pairs closer than ``near``
        (padded), asked of two clones, robot-environment and robot-robot pairs apart (the
        robot-robot distances need no sorting into obstacles); None when no pair is that close."""
        # The least self distance is nearly always a few centimetres (the folded arm): asked
        # within _SELF_FIRST first (about 60 instead of 150 us), within ``near`` only when no
        # pair is that close. The same least distance either way.
        rc_self = self._self_distance.CalcRobotClearance(q, min(near, self._SELF_FIRST))
        if not rc_self.size() and near > self._SELF_FIRST:
            rc_self = self._self_distance.CalcRobotClearance(q, near)
        rc_env = self._env_distance.CalcRobotClearance(q, near)
        d_self = float(np.min(rc_self.distances())) if rc_self.size() else math.inf
        env = np.full(self._n_env, math.inf)
        if rc_env.size():
            other = np.array(list(map(int, rc_env.other_indices())), dtype=np.int64)
            col = self._column[other]
            keep = col >= 0
            np.minimum.at(env, col[keep], np.asarray(rc_env.distances(), dtype=float).reshape(-1)[keep])
        least = min(d_self, float(env.min()) if env.size else math.inf)
        if not least < near:
            return None
        c = (np.append(env, d_self) - self.motion_margin) / self.lipschitz
        return (least - self.motion_margin) / self.lipschitz, float(np.maximum(band - c, 0.0).sum())

    def _is_valid(self, states):
        out = self.space.contains(states)
        rows = np.nonzero(out)[0]
        if rows.size:
            q = self.subspace.full(states[rows])
            free = self.checker.CheckConfigsCollisionFree(list(q), parallelize=self._parallelism)
            out[rows] = np.asarray(free, dtype=bool)
        return out

    def _obstacle_clearances(self, states) -> np.ndarray:
        """(N, M) clearance to each obstacle (and ``"self"``) in planning-space units."""
        q = self.subspace.full(states)
        out = np.stack([self._columns(self.checker.CalcRobotClearance(x, self.influence_distance)) for x in q]) \
            if len(q) else np.zeros((0, self._n_env + (1 if self.self_collision else 0)))
        return out

    def _columns(self, rc) -> np.ndarray:
        """(M,) clearances from one ``CalcRobotClearance`` result (of the plain checker, or of
        :attr:`_distance`, which reports the same robot-environment pairs)."""
        m = self._n_env + (1 if self.self_collision else 0)
        out = [self.influence_distance] * m
        if rc.size():
            # A plain loop: a result holds a dozen or so pairs, too few for numpy to pay.
            column, robot_body = self._column_list, self._robot_body_list
            for dist, other in zip(np.asarray(rc.distances(), dtype=float).reshape(-1).tolist(),
                                   map(int, rc.other_indices())):
                # A robot-robot pair names a robot body as its other body (cheaper than its type).
                k = -1 if robot_body[other] else column[other]
                if k < 0 and robot_body[other] and self.self_collision:
                    k = m - 1
                if k >= 0 and dist < out[k]:
                    out[k] = dist
        return (np.array(out) - self.motion_margin) / self.lipschitz

    def _clearance(self, states) -> np.ndarray:
        """(N,) least clearance in planning-space units; > 0 means no contact within it."""
        c = self._obstacle_clearances(states)
        return c.min(axis=1) if c.shape[1] else np.full(c.shape[0], np.inf)


@functools.lru_cache(maxsize=4096)
def _bisection_order(n: int) -> np.ndarray:
    """Sample indices 0..n, both ends first, then coarse-to-fine (0, n, n/2, n/4, 3n/4, ...).

    A segment that hits an obstacle usually shows it at a coarse sample, so
    rejections need few checks (OMPL's DiscreteMotionValidator does the same)."""
    inner = np.arange(1, n, dtype=np.int64)
    lowbit = inner & -inner
    order = np.concatenate([[0, n], inner[np.argsort(-lowbit, kind="stable")]]).astype(np.int64)
    order.flags.writeable = False  # shared by every segment of n gaps (cached)
    return order


class DrakeMotionValidator(MotionValidator):
    """Straight segments certified collision-free at every point, not only at samples.

    The guarantee (argued in docs/drake.md): for a segment dq the robot's
    points move at most D = |dxy| + sum_k c_k |dq_k| (the lever arms c_k of
    :func:`motion_bound`; |dxy| only when the base translates). The segment
    is sampled at n + 1 evenly spaced configurations, n = ceil(D /
    ``edge_step_size``); every configuration of the segment is within half a
    sample gap of a sample, where the robot's points are at most
    ``margin = edge_step_size / 2`` away from where they are at the sample.
    Each sample is checked with the robot-environment padding raised by
    ``margin`` (and, when the planned joints move bodies relative to one
    another, the robot-robot padding too), on a clone of the validity
    checker's ``checker``. For a robot-robot pair the bound holds as well:
    distances are the same in every frame, so take the frame of the pair's
    common ancestor body; there a point of either body moves only through
    the joints between that ancestor and its body, at most c_k |dq_k| each,
    and the two bodies' joint sets are disjoint, so the pair's relative
    displacement is at most sum_k c_k |dq_k| <= D. A sample free under the
    raised padding leaves every configuration within half a gap free under
    the validity checker's own padding, so an accepted segment has no
    configuration in collision anywhere along it.

    Samples are checked in batches (``CheckConfigsCollisionFree``), both ends
    first then coarse to fine, and a segment stops at its first colliding
    sample. A long segment (base only: ``clearance_balls`` > 0) is covered,
    after its coarsest samples, by clearance balls: ``CalcRobotClearance`` on
    the validity checker's own padding gives the least distance d at a
    configuration, and every configuration within robot motion d of it is
    free; what the balls leave uncovered is sampled a gap apart
    (:meth:`_check_segment`). Verdicts are cached per segment (the direction
    does not matter): asking again about a segment, as post-processing and
    the final path check do, costs no geometry. :attr:`samples_checked`
    counts the configurations sent to Drake, :attr:`clearances_checked` the
    clearance balls.

    Pieces of accepted segments. Post-processing splits segments (a jump
    that ends inside a segment, a cut corner): such a piece is collision-free
    because its parent is, but its own samples fall elsewhere and one may
    land within the margin of an obstacle the parent grazes. So a segment
    that lies on one of the last ``registry_size`` segments this validator
    certified (both ends within ``_ON_SEGMENT`` m of it, measured by the
    displacement bound) is accepted before any sampling, and is not
    registered itself (pieces of pieces would drift). Samples are spaced for
    ``margin - _ON_SEGMENT`` and balls shrunk by 2 ``_ON_SEGMENT``, so every
    configuration of a certified segment is free under the padding plus
    ``_ON_SEGMENT``, which covers such a piece.
    """

    _ON_SEGMENT = 1e-6
    """How far (m, robot displacement) a piece may lie off the accepted segment it belongs to."""

    expensive = True
    """Declared capability (ptm_drake.space.MotionValidator): a segment costs many Drake
    queries, so post-processing asks for the farthest valid link one segment at a time."""
    _CACHE_LIMIT = 1 << 18
    _COARSE_SAMPLES = 14
    """Samples (both ends and the coarsest levels) checked before clearance balls are used."""
    _BALLS_FROM = 48
    """Segments with fewer samples than this are only sampled (a clearance query costs about
    three sample checks)."""
    _FILL_GAPS = 4
    """An uncovered stretch of at most this many gaps is sampled instead of bisected further."""
    _BALL_MEMORY = 256
    """Measured distances kept as balls that bound the distance near them (:meth:`_distance_at`)."""
    _FIRST_BATCH = 1
    """Coarse samples in the first batch after the ends and hints (then 2, 4, ...): a segment
    that collides there stops after one sample instead of four (a batch costs the same per sample)."""
    _HITS = 16
    """Colliding samples remembered: a segment passing near one checks that place first."""
    _HINTS = 4
    _HINT_RADIUS = 0.5
    """How near (m of robot motion) a remembered colliding sample must be to a segment."""
    _REUSE_FRACTION = 0.5
    """A remembered ball's bound is used at x when it keeps at least this fraction of its distance."""

    def __init__(
        self,
        *,
        checker: CollisionChecker,
        space: RealVectorSpace,
        subspace: JointSubspace,
        lever: np.ndarray,
        translation: Sequence[int] = (),
        edge_step_size: float = 0.05,
        self_collision: bool = False,
        parallelize: bool = False,
        registry_size: int = 8192,
        clearance_balls: float = 3.0,
    ):
        super().__init__()
        if not (math.isfinite(clearance_balls) and clearance_balls >= 0):
            raise ValueError(f"clearance_balls must be a finite number >= 0, got {clearance_balls!r}")
        if space.dim != subspace.dim:
            raise ValueError(f"space has {space.dim} dimensions, subspace {subspace.dim}")
        if registry_size < 1:
            raise ValueError(f"registry_size must be >= 1, got {registry_size!r}")
        lever = np.asarray(lever, dtype=float).reshape(-1)
        if lever.shape != (space.dim,) or not np.all(np.isfinite(lever)) or np.any(lever < 0):
            raise ValueError(f"lever must be {space.dim} finite numbers >= 0, got {lever!r}")
        if not (math.isfinite(edge_step_size) and edge_step_size > 0):
            raise ValueError(f"edge_step_size must be a finite number > 0, got {edge_step_size!r}")
        self.space = space
        self.subspace = subspace
        self.edge_step_size = float(edge_step_size)
        self.margin = 0.5 * self.edge_step_size
        # Sample spacing (robot displacement): half a gap moves the robot <= margin - _ON_SEGMENT.
        self._gap = self.edge_step_size - 2.0 * self._ON_SEGMENT
        self._translation = np.asarray(translation, dtype=np.int64)
        self._rotation = np.setdiff1d(np.arange(space.dim), self._translation)
        self._lever = lever[self._rotation]
        self._parallelism = Parallelism(bool(parallelize))
        self.checker = checker.Clone()
        self.checker.SetPaddingMatrix(_raised_padding(self.checker, self.margin, self_collision))
        self.samples_checked = 0
        self._cache: dict[bytes, bool] = {}
        self._config_free: dict[bytes, bool] = {}  # raised-padding verdicts of segment ends
        self._config_distance: dict[bytes, float] = {}  # least distances (m), measured here or shared
        # The last measured distances as balls (centre, distance): a lower bound anywhere near them.
        self._ball_centres = np.zeros((self._BALL_MEMORY, space.dim))
        self._ball_distances = np.zeros(self._BALL_MEMORY)
        self._ball_next = 0
        self._ball_used = 0
        self.clearances_reused = 0
        self._hits = np.zeros((self._HITS, space.dim))  # the last colliding samples, a ring buffer
        self._hit_next = 0
        self._hits_used = 0
        # The last accepted segments, a ring buffer: start points, directions, |direction|^2.
        self._registry_size = int(registry_size)
        self._accepted_a = np.zeros((self._registry_size, space.dim))
        self._accepted_u = np.zeros((self._registry_size, space.dim))
        self._accepted_uu = np.zeros(self._registry_size)
        self._accepted_next = 0
        self._accepted_used = 0  # slots filled so far (the ring buffer fills from slot 0)
        self.pieces_accepted = 0
        self.clearances_checked = 0
        self._balls = float(clearance_balls)
        # Clearance balls measure robot-environment pairs and, when the planned joints move robot
        # bodies relative to each other, robot-robot pairs; on the validity checker's padding.
        self._distance = checker if self_collision else _environment_only(checker)
        # displacement_bound's two terms as one row product and one slice (no fancy indexing).
        self._rotation_weights = np.zeros(space.dim)
        self._rotation_weights[self._rotation] = self._lever
        t = self._translation
        contiguous = t.size and np.array_equal(t, np.arange(t[0], t[0] + t.size))
        self._translation_slice = slice(int(t[0]), int(t[0]) + t.size) if contiguous else t
        # Robot displacement per unit of planning-space distance (Cauchy-Schwarz, for the on-segment test).
        self._unit_bound = float(np.linalg.norm(self._lever)) + (1.0 if self._translation.size else 0.0)
        self._bounds = (space.lower.tolist(), space.upper.tolist())

    def displacement_bound(self, a, b) -> np.ndarray:
        """(N,) upper bound on how far any robot point moves along each segment (m)."""
        return self._displacement(np.abs(np.atleast_2d(b) - np.atleast_2d(a)))

    def _span(self, d) -> float:
        """displacement_bound of one segment a -> a + d, in plain floats (the same sum, in the
        same order as :meth:`_displacement`'s row product, up to rounding of the last bit)."""
        w = np.abs(d)
        out = float(w @ self._rotation_weights)
        if self._translation.size:
            t = w[self._translation_slice]
            out += math.sqrt(float(t @ t))
        return out

    def _displacement(self, w) -> np.ndarray:
        """displacement_bound for absolute coordinate differences w (N, dim)."""
        out = w @ self._rotation_weights
        if self._translation.size:
            t = w[:, self._translation_slice]
            out += np.sqrt(np.einsum("ij,ij->i", t, t))
        return out

    def _check_motions(self, a, b):
        out = self.space.contains(a) & self.space.contains(b)
        for i in np.nonzero(out)[0]:
            out[i] = self._decide(a[i], b[i])
        return out

    def _check_motion(self, a, b):
        """One segment (the planners' inner loop): the bounds compared on floats."""
        x, y = a[0], b[0]
        lower, upper = self._bounds
        for lo, hi, p, q in zip(lower, upper, x.tolist(), y.tolist()):
            if not (lo <= p <= hi and lo <= q <= hi):
                return False
        return self._decide(x, y)

    def _decide(self, x, y) -> bool:
        """The verdict on x -> y (both inside the bounds): cached per segment, either direction."""
        kx, ky = x.tobytes(), y.tobytes()
        key = kx + ky if kx <= ky else ky + kx
        ok = self._cache.get(key)
        if ok is not None:
            return ok
        # Known without geometry: a piece of a segment already accepted (see the class
        # docstring). Such pieces are not registered themselves (no drift of pieces of pieces).
        if self._on_accepted_segment(x, y):
            ok = True
            self.pieces_accepted += 1
        else:
            ok = self._check_segment(x, y)
            if ok:
                self._register(x, y)
        if len(self._cache) >= self._CACHE_LIMIT:
            self._cache.clear()
        self._cache[key] = ok
        return ok

    def _register(self, a, b) -> None:
        k = self._accepted_next
        self._accepted_a[k] = a
        self._accepted_u[k] = b - a
        self._accepted_uu[k] = max(float((b - a) @ (b - a)), 1e-300)  # a divisor
        self._accepted_next = (k + 1) % self._registry_size
        self._accepted_used = max(self._accepted_used, k + 1)

    def _on_accepted_segment(self, c, d) -> bool:
        """Do c and d both lie on one accepted segment (within ``_ON_SEGMENT`` m of robot motion)?"""
        used = self._accepted_used
        if not used or self._unit_bound == 0.0:
            return False
        a, u, uu = self._accepted_a[:used], self._accepted_u[:used], self._accepted_uu[:used]
        tol2 = (self._ON_SEGMENT / self._unit_bound) ** 2
        for p in (c, d):  # the segments near c, then which of those are near d too
            w = p - a
            t = np.minimum(np.maximum(np.einsum("kd,kd->k", w, u) / uu, 0.0), 1.0)
            off = w - t[:, None] * u
            near = np.flatnonzero(np.einsum("kd,kd->k", off, off) <= tol2)
            if not near.size:
                return False
            a, u, uu = a[near], u[near], uu[near]
        return True

    def _free(self, states) -> list[bool]:
        """Raised-padding checks of sample configurations (planning coordinates), one batch."""
        self.samples_checked += len(states)
        return self.checker.CheckConfigsCollisionFree(list(self.subspace.full(states)),
                                                      parallelize=self._parallelism)

    def _check_segment(self, a, b) -> bool:
        """Is every configuration of a -> b free under the padding plus ``_ON_SEGMENT``?

        Two certificates, each argued in docs/drake.md: a *sample* free under the raised
        padding covers the configurations within half a gap of it; a *clearance ball*, the
        least padded distance d at a configuration (``CalcRobotClearance`` on the validity
        checker's own padding), covers those within displacement d - 2 ``_ON_SEGMENT``.
        Samples first, coarse to fine (a colliding segment usually shows it at one of them);
        a long segment then gets clearance balls by bisection, and the stretches the balls
        leave uncovered (near obstacles, where balls are small) get samples a gap apart.
        """
        # One canonical direction, so a -> b and b -> a get the same samples.
        if a.tobytes() > b.tobytes():
            a, b = b, a
        d = b - a
        span = self._span(d)  # robot motion (m) along the whole segment
        gap = self._gap
        n = max(1, math.ceil(span / gap))
        order = _bisection_order(n)
        coarse = order if n + 1 <= self._BALLS_FROM or self._balls == 0 else order[: self._COARSE_SAMPLES]
        # Balls already known at the ends (IRPA's probes measure every node): when they cover
        # the segment between them it needs no query, else a short one is sampled between them.
        known = self._known_end_balls(a, b, span) if self._balls else None
        if known is not None and known[0] >= known[1]:
            return True
        # Both ends first (order[:2]), asked per configuration: a farthest-first search asks
        # many links from one origin, a path's segments share their ends.
        if not (self._free_at(a) and self._free_at(b)):
            return False
        # Then the samples nearest to where recent segments collided: the links of a
        # farthest-first search fan out from one origin and mostly hit the same obstacle.
        hints = self._hint_samples(a, d, n)
        for k in hints:  # one at a time: the nearest hit's sample usually collides
            if not self._all_free((a + (k / n) * d)[None]):
                return False
        if known is not None and coarse.size == order.size:
            return self._sample_stretch(a, d, span, *known)
        if hints:
            rest = coarse[2:][~np.isin(coarse[2:], hints)]  # the hints are checked already
        else:
            rest = coarse[2:]
        first, chunk = 0, self._FIRST_BATCH
        while first < rest.size:
            t = rest[first: first + chunk] / n
            if not self._all_free(a + t[:, None] * d):
                return False
            first += chunk
            chunk = min(2 * chunk, 1024)
        if coarse.size == order.size:
            return True
        return self._cover_with_balls(a, b, span, gap)

    def _all_free(self, states) -> bool:
        """Are all these samples free (raised padding)? The first colliding one is remembered."""
        free = self._free(states)
        if all(free):
            return True
        self._remember_hit(states[free.index(False)])
        return False

    def _remember_hit(self, x) -> None:
        k = self._hit_next
        self._hits[k] = x
        self._hit_next = (k + 1) % self._HITS
        self._hits_used = max(self._hits_used, k + 1)

    def _hint_samples(self, a, d, n) -> list[int]:
        """Interior sample indices (of 0..n) nearest to the remembered colliding samples that lie
        within ``_HINT_RADIUS`` m of robot motion of the segment a -> a + d, at most ``_HINTS``,
        the sample of the hit nearest the segment first."""
        used = self._hits_used
        if not used or n < 2:
            return []
        h = self._hits[:used]
        dd = float(d @ d)
        t = np.minimum(np.maximum((h - a) @ d / dd, 0.0), 1.0) if dd > 0 else np.zeros(used)
        off = self._displacement(np.abs(a + t[:, None] * d - h))
        near = np.flatnonzero(off < self._HINT_RADIUS)
        if not near.size:
            return []
        near = near[np.argsort(off[near], kind="stable")]  # the nearest hit first
        hints: list[int] = []
        for k in np.rint(t[near] * n).astype(np.int64).tolist():
            k = min(max(k, 1), n - 1)
            if k not in hints:
                hints.append(k)
                if len(hints) == self._HINTS:
                    break
        return hints

    def _free_at(self, x) -> bool:
        """The raised-padding check of one configuration, remembered."""
        key = x.tobytes()
        ok = self._config_free.get(key)
        if ok is None:
            if len(self._config_free) >= self._CACHE_LIMIT:
                self._config_free.clear()
            ok = self._config_free[key] = bool(self._free(x[None])[0])
            if not ok:
                self._remember_hit(x)
        return ok

    def _distance_at(self, x) -> float:
        """A lower bound (m) on :meth:`_least_distance` at one configuration (planning
        coordinates): the distance measured there, remembered; else the bound a remembered
        ball gives, d(p) - D(x - p) (no robot point at x is farther than D(x - p) from where
        it is at p, docs/drake.md), when it keeps at least ``_REUSE_FRACTION`` of d(p);
        else measured now."""
        key = x.tobytes()
        dist = self._config_distance.get(key)
        if dist is not None:
            return dist
        bound, source = self._ball_bound(x)
        if bound > 0.0 and bound >= self._REUSE_FRACTION * source:
            self.clearances_reused += 1
            return bound
        self.clearances_checked += 1
        dist = self._least_distance(self.subspace.full(x)[0])
        self.remember_distance(x, dist)
        return dist

    def remember_distance(self, x, dist: float) -> None:
        """Keep a least distance (m, on the validity checker's padding) measured at x, here or
        by the validity checker's clearance query (:func:`robot_validators` connects them)."""
        key = x.tobytes()
        if key in self._config_distance:
            return
        if len(self._config_distance) >= self._CACHE_LIMIT:
            self._config_distance.clear()
        self._config_distance[key] = dist
        k = self._ball_next
        self._ball_centres[k] = x
        self._ball_distances[k] = dist
        self._ball_next = (k + 1) % self._BALL_MEMORY
        self._ball_used = max(self._ball_used, k + 1)

    def _ball_bound(self, x) -> tuple[float, float]:
        """(best lower bound d(p) - D(x - p) at x over the remembered balls, that ball's d(p))."""
        used = self._ball_used
        if not used:
            return 0.0, 0.0
        bound = self._ball_distances[:used] - self._displacement(np.abs(self._ball_centres[:used] - x))
        k = int(bound.argmax())
        return float(bound[k]), float(self._ball_distances[k])

    def _known_end_balls(self, a, b, span) -> tuple[float, float] | None:
        """(u0, u1): the stretch of a -> b, in t, that the balls of the distances remembered at a
        and b (no query) leave uncovered (u0 >= u1: none); None unless both are remembered and
        certify something."""
        da, db = self._config_distance.get(a.tobytes()), self._config_distance.get(b.tobytes())
        eps = 2.0 * self._ON_SEGMENT
        if da is None or db is None or da <= eps or db <= eps:
            return None
        self.clearances_reused += 2
        return (da - eps) / span, 1.0 - (db - eps) / span

    def _sample_stretch(self, a, d, span, u0, u1) -> bool:
        """Samples a gap apart on [u0, u1] of a -> a + d (both ends included), coarse to fine,
        in batches of 4, 8, ...: the stretch between two end balls."""
        k = max(1, math.ceil((u1 - u0) * span / self._gap))
        t = u0 + (u1 - u0) * _bisection_order(k) / k
        first, chunk = 0, 4
        while first < t.size:
            if not self._all_free(a + t[first: first + chunk, None] * d):
                return False
            first += chunk
            chunk = min(2 * chunk, 1024)
        return True

    def _least_distance(self, q) -> float:
        """The least padded distance (m, the validity checker's padding) between the robot and
        the environment and, when the planned joints move robot bodies relative to each other,
        between robot bodies; ``clearance_balls`` when nothing is that close."""
        rc = self._distance.CalcRobotClearance(q, self._balls)
        return min(float(np.min(rc.distances())), self._balls) if rc.size() else self._balls

    def _cover_with_balls(self, a, b, span, gap) -> bool:
        """Clearance balls by bisection of [0, 1], then samples on what they leave uncovered."""
        eps = 2.0 * self._ON_SEGMENT
        d = b - a
        radius = {}  # t -> ball radius in t units

        def ball(t: float) -> float:
            r = radius.get(t)
            if r is None:
                x = a if t == 0.0 else b if t == 1.0 else a + t * d
                r = radius[t] = (self._distance_at(x) - eps) / span
            return r

        if ball(0.0) <= 0.0 or ball(1.0) <= 0.0:
            return False
        fill = []  # uncovered stretches (lo, hi) in t, to be sampled a gap apart
        stack = [(0.0, 1.0)]
        short = self._FILL_GAPS * gap / span  # a stretch this short is sampled, not bisected
        while stack:
            lo, hi = stack.pop()
            u0, u1 = lo + radius[lo], hi - radius[hi]
            if u0 >= u1:
                continue
            if u1 - u0 <= short:
                fill.append((u0, u1))
                continue
            mid = 0.5 * (lo + hi)
            if ball(mid) <= 0.0:
                return False
            stack.append((mid, hi))
            stack.append((lo, mid))
        if not fill:
            return True
        t = []
        for u0, u1 in fill:
            k = max(1, math.ceil((u1 - u0) * span / gap))
            t.append(u0 + (u1 - u0) * np.arange(k + 1) / k)
        t = np.concatenate(t)
        return self._all_free(a + t[:, None] * d)


def _environment_only(checker: CollisionChecker) -> CollisionChecker:
    """A clone of ``checker`` with every robot-robot pair filtered: its ``CalcRobotClearance``
    reports robot-environment pairs only (for a rigid robot, whose self distances never change)."""
    clone = checker.Clone()
    plant = clone.plant()
    robot = [BodyIndex(i) for i in range(plant.num_bodies()) if clone.IsPartOfRobot(BodyIndex(i))]
    for i, a in enumerate(robot):
        for b in robot[i + 1:]:
            clone.SetCollisionFilteredBetween(a, b, True)
    return clone


def _robot_only(checker: CollisionChecker) -> CollisionChecker:
    """A clone of ``checker`` with every robot-environment pair filtered: its
    ``CalcRobotClearance`` reports robot-robot pairs only."""
    clone = checker.Clone()
    plant = clone.plant()
    bodies = [BodyIndex(i) for i in range(plant.num_bodies())]
    robot = [b for b in bodies if clone.IsPartOfRobot(b)]
    for a in robot:
        for b in bodies:
            if not clone.IsPartOfRobot(b):
                clone.SetCollisionFilteredBetween(a, b, True)
    return clone


def _raised_padding(checker: CollisionChecker, margin: float, self_collision: bool) -> np.ndarray:
    """The checker's padding matrix with robot-environment pairs and, with
    ``self_collision``, robot-robot pairs raised by ``margin``."""
    plant = checker.plant()
    padding = np.array(checker.GetPaddingMatrix(), dtype=float)
    robot = np.array([checker.IsPartOfRobot(BodyIndex(i)) for i in range(plant.num_bodies())], dtype=bool)
    env_pairs = robot[:, None] ^ robot[None, :]
    robot_pairs = robot[:, None] & robot[None, :] & ~np.eye(robot.size, dtype=bool)
    padding[env_pairs] += margin
    if self_collision:
        padding[robot_pairs] += margin
    return padding


def robot_validators(
    *,
    checker: CollisionChecker,
    space: RealVectorSpace,
    subspace: JointSubspace,
    joints: "Joints",
    edge_step_size: float = 0.05,
    influence_distance: float = 3.0,
    parallelize: bool = False,
) -> tuple[DrakeValidityChecker, DrakeMotionValidator]:
    """The validity checker and the motion validator of a robot problem, consistent with each other.

    Sets the checker's configuration distance weights to the lever arms of
    :func:`motion_bound` (for Drake's own edge functions; ours sample by the
    displacement bound). With ``joints="base"`` the robot is rigid: its
    self-collision is decided once, here (ValueError when the held arm is in
    self-collision), and no self-collision column or margin is used.
    """
    if not (math.isfinite(edge_step_size) and edge_step_size > 0):
        raise ValueError(f"edge_step_size must be a finite number > 0, got {edge_step_size!r}")
    lipschitz, lever = motion_bound(checker, subspace)
    checker.SetDistanceAndInterpolationProvider(LinearDistanceAndInterpolationProvider(checker.plant(), lever))
    self_collision = joints != "base"
    if not self_collision:
        rc = checker.CalcRobotClearance(subspace.nominal, 0.01)
        touching = [d for d, t in zip(rc.distances(), rc.collision_types())
                    if t == RobotCollisionType.kSelfCollision and d <= 0.0]
        if touching:
            arm = arm_position_indices(checker.plant(), checker.robot_model_instances()[0])
            raise ValueError(f"arm_configuration {subspace.nominal[arm]} is in self-collision")
    base_start = checker.plant().GetJointByName(BASE_JOINT).position_start()
    translation = [j for j, i in enumerate(subspace.indices.tolist()) if i in (base_start, base_start + 1)]
    motion = DrakeMotionValidator(checker=checker, space=space, subspace=subspace, lever=lever[subspace.indices],
                                  translation=translation, edge_step_size=edge_step_size,
                                  self_collision=self_collision, parallelize=parallelize,
                                  # Balls pay on the rigid base (metres of clearance); with the arm
                                  # planned, the folded arm's own links are centimetres apart.
                                  clearance_balls=0.0 if self_collision else 3.0)
    validity = DrakeValidityChecker(checker=checker, space=space, subspace=subspace, lipschitz=lipschitz,
                                    influence_distance=influence_distance, self_collision=self_collision,
                                    motion_margin=motion.margin, parallelize=parallelize)
    if not self_collision:
        # Both measure the rigid robot's robot-environment distances on the same padding.
        validity.distance_listener = motion.remember_distance
    return validity, motion


# --------------------------------------------------------------------------- problem


def make_drake_problem(
    *,
    joints: Joints,
    start,
    goal,
    base_pose=(2.0, 2.0, 0.0),
    arm_configuration=FOLDED_ARM,
    goal_tolerance: float | None = None,
    bounds=None,
    padding: float = 0.05,
    edge_step_size: float = 0.05,
    influence_distance: float = 3.0,
    robot_url: str = ROBOT_URL,
    scene_url: str | None = SCENE_URL,
    sensors: SensorField | None = None,
    parallelize: bool = False,
    name: str | None = None,
) -> Problem:
    """A planning problem for ddr_arm in the scene, checked by Drake.

    ``joints`` selects the planning coordinates:

    * ``"base"``: (x, y, theta) of the planar base; the arm is held at
      ``arm_configuration`` (folded by default). ``start``/``goal`` have 3 entries.
    * ``"arm"``: the six arm joints, in :data:`ARM_JOINTS` order; the base is
      held at ``base_pose`` (x, y, theta). 6 entries.
    * ``"all"``: base then arm, 9 entries.

    The wheel angles are held at 0 in every mode (a wheel's spin moves no
    geometry: it is a cylinder about its axle).

    The space is the box of the selected joints' limits: the arm joints' URDF
    limits, theta in [-pi, pi], and x, y within ``bounds`` (default: the
    paper-2d scenario's bounds, [0, 51] x [0, 31]); ``bounds`` may instead be
    a (dim, 2) array for the whole planning space. ``goal_tolerance``
    defaults to the scenario's 0.5 for ``"base"`` and 0.1 otherwise.
    ``padding`` (m) is the robot-environment safety margin, ``edge_step_size``
    the motion check resolution in the configuration distance (weights: 1 m
    per m for x and y, and each joint's lever arm from :func:`motion_bound`
    per radian, so a step of 0.05 moves the robot by roughly 5 cm).
    ``sensors``, if given, are attached to the problem (IRPA deploys its own
    otherwise, on a grid over the base's (x, y), the problem's ``workspace_axes``;
    none when only the arm is planned).
    """
    if joints not in ("base", "arm", "all"):
        raise ValueError(f"joints must be 'base', 'arm' or 'all', got {joints!r}")
    if np.shape(base_pose) != (3,):
        raise ValueError(f"base_pose must be (x, y, theta), got {base_pose!r}")
    if np.shape(arm_configuration) != (len(ARM_JOINTS),):
        raise ValueError(f"arm_configuration must have {len(ARM_JOINTS)} joint angles, got {arm_configuration!r}")
    diagram, robot, _ = build_robot_diagram(robot_url=robot_url, scene_url=scene_url)
    plant = diagram.plant()
    arm = [plant.GetJointByName(n, robot) for n in ARM_JOINTS]
    base_idx = base_position_indices(plant, robot).tolist()
    arm_idx = arm_position_indices(plant, robot).tolist()
    nominal = default_configuration(plant, robot, base_pose=base_pose, arm=arm_configuration)
    indices = {"base": base_idx, "arm": arm_idx, "all": base_idx + arm_idx}[joints]
    names = {"base": ("x", "y", "theta"), "arm": ARM_JOINTS, "all": ("x", "y", "theta") + ARM_JOINTS}[joints]
    subspace = JointSubspace(indices=indices, nominal=nominal, names=names)

    paper = load_scenario(PAPER_2D)
    arm_lo = np.array([j.position_lower_limits()[0] for j in arm])
    arm_hi = np.array([j.position_upper_limits()[0] for j in arm])
    if bounds is not None and np.asarray(bounds).shape == (len(indices), 2):
        lower, upper = np.asarray(bounds, float)[:, 0], np.asarray(bounds, float)[:, 1]
    else:
        xy = np.asarray(bounds, float) if bounds is not None else paper.bounds
        base_lo = np.array([xy[0, 0], xy[1, 0], -math.pi])
        base_hi = np.array([xy[0, 1], xy[1, 1], math.pi])
        lower = {"base": base_lo, "arm": arm_lo, "all": np.concatenate([base_lo, arm_lo])}[joints]
        upper = {"base": base_hi, "arm": arm_hi, "all": np.concatenate([base_hi, arm_hi])}[joints]
    space = RealVectorSpace(lower, upper, unit=ROBOT_LENGTH_UNIT)
    if np.any(nominal[arm_idx] < arm_lo) or np.any(nominal[arm_idx] > arm_hi):
        raise ValueError(f"arm_configuration {nominal[arm_idx]} is outside the joint limits")

    checker = make_collision_checker(diagram=diagram, robot=robot, edge_step_size=edge_step_size, padding=padding)
    validity, motion = robot_validators(checker=checker, space=space, subspace=subspace, joints=joints,
                                        edge_step_size=edge_step_size, influence_distance=influence_distance,
                                        parallelize=parallelize)
    if goal_tolerance is None:
        goal_tolerance = paper.goal_tolerance if joints == "base" else 0.1
    return Problem(space, validity, motion, start, goal, goal_tolerance, sensors=sensors,
                   name=name or f"ddr_arm-{joints}", workspace_axes=workspace_axes(joints))


def workspace_axes(joints: Joints) -> tuple[int, ...] | None:
    """The planning coordinates that are the base's position (x, y), the workspace the visual
    sensors see (``Problem.workspace_axes``); None when only the arm is planned."""
    return None if joints == "arm" else (0, 1)
