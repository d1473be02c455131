"""A scenario's obstacles in Drake: SceneGraph geometry, signed distances, planning.

* :func:`add_scenario_geometry` registers a scenario's static obstacles (and,
  for planning snapshots, the dynamic ones frozen at a time) on a
  MultibodyPlant's world body, with proximity and illustration roles.
* :class:`DynamicObstacleGeometry` is a SceneGraph geometry source whose
  frames move as :mod:`ptm_drake.environment` says; it also outputs the true
  obstacles at the current time (an :class:`~ptm_drake.geometry.ObstacleSet`).
* :class:`RobotObstacleDistance` outputs the least signed distance between
  the robot's collision geometry and the obstacles, and its running minimum.
* :func:`make_scenario_drake_problem` plans the robot against a scenario
  file's obstacles with Drake's ``SceneGraphCollisionChecker``.

Shapes. A 2D scenario is extruded: a circle becomes a vertical
:class:`~pydrake.geometry.Cylinder` and a box a :class:`~pydrake.geometry.Box`,
from z = 0 to ``extrude_height``; a 3D scenario's spheres and boxes are used
as they are. The geometry is the real obstacle; the scenario's
``safe_distance`` is not added (the collision checker's padding, and the
distance monitor's reader, supply margins). Drake computes signed distances
(``T = double``) for every pair of these shapes with the robot's boxes,
cylinders and spheres: sphere pairs and box-box analytically (error ~1e-15 m),
pairs involving a cylinder by GJK/EPA (Drake documents a worst error of
6e-6 m for box-cylinder and 2e-5 m for cylinder-cylinder at 2 mm
penetration; tests/test_scene.py measures it). Half-spaces are not obstacles
here: Drake throws for a half-space against anything but a sphere.

Foreign geometry and the plant. A MultibodyPlant throws ("... receives
contact results from SceneGraph that involve GeometryId N, but that ID is not
known to this plant") as soon as one of its geometries touches proximity
geometry registered by another source, with SAP, TAMSI and lagged solvers
alike (tests/test_scene.py shows it). :class:`DynamicObstacleGeometry`
therefore excludes its geometries from contact with every other proximity
geometry (and with each other) by collision filters; the robot passes through
moving obstacles physically, and :class:`RobotObstacleDistance` still
measures them, since per-pair signed-distance queries ignore collision filters.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Box as DrakeBox,
    CollisionFilterDeclaration,
    Cylinder as DrakeCylinder,
    FramePoseVector,
    GeometryFrame,
    GeometryId,
    GeometryInstance,
    GeometrySet,
    HalfSpace as DrakeHalfSpace,
    MakePhongIllustrationProperties,
    ProximityProperties,
    QueryObject,
    Role,
    Sphere as DrakeSphere,
)
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from ptm_drake.geometry import Box, Sphere
from ptm_drake.scenario import Scenario
from ptm_drake.systems.collision import bounding_radius

__all__ = [
    "STATIC_COLOR",
    "DYNAMIC_COLOR",
    "FAR_DISTANCE",
    "obstacle_shape",
    "add_scenario_geometry",
    "DynamicObstacleGeometry",
    "add_dynamic_obstacles",
    "RobotObstacleDistance",
    "make_scenario_drake_problem",
]

STATIC_COLOR = np.array([0.55, 0.55, 0.58, 1.0])
"""Illustration colour (RGBA) of static obstacles: grey."""
DYNAMIC_COLOR = np.array([0.85, 0.15, 0.12, 1.0])
"""Illustration colour (RGBA) of dynamic obstacles: red."""
FAR_DISTANCE = 1e3
"""What :class:`RobotObstacleDistance` reports when no obstacle is within its range (m)."""


# --------------------------------------------------------------------------- shapes


def _check_height(extrude_height: float) -> float:
    h = float(extrude_height)
    if not (math.isfinite(h) and h > 0.0):
        raise ValueError(f"extrude_height must be a positive finite number, got {extrude_height!r}")
    return h


def obstacle_shape(obstacle: Sphere | Box, *, dim: int, extrude_height: float = 1.5):
    """The Drake shape of a scenario obstacle and its centre (3,) in the world.

    2D: a circle becomes a vertical cylinder and a box a box, from z = 0 to
    ``extrude_height``; 3D: a sphere or a box as it is. The shape's frame is
    axis-aligned, at the centre.
    """
    h = _check_height(extrude_height)
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim!r}")
    if isinstance(obstacle, Sphere):
        c = np.asarray(obstacle.center, dtype=float)
        if c.shape != (dim,):
            raise ValueError(f"obstacle {obstacle} does not have dimension {dim}")
        if dim == 2:
            return DrakeCylinder(float(obstacle.radius), h), np.array([c[0], c[1], 0.5 * h])
        return DrakeSphere(float(obstacle.radius)), c
    if isinstance(obstacle, Box):
        lo = np.asarray(obstacle.lower, dtype=float)
        hi = np.asarray(obstacle.upper, dtype=float)
        if lo.shape != (dim,) or hi.shape != (dim,):
            raise ValueError(f"obstacle {obstacle} does not have dimension {dim}")
        size = hi - lo
        centre = 0.5 * (lo + hi)
        if dim == 2:
            return DrakeBox(size[0], size[1], h), np.array([centre[0], centre[1], 0.5 * h])
        return DrakeBox(*size), centre
    raise ValueError(f"obstacle must be a ptm_drake.geometry Sphere or Box, got {type(obstacle).__name__}")


def _snapshot_centre(obstacle, t: float, scenario: Scenario, extrude_height: float) -> np.ndarray:
    """World position (3,) of a dynamic obstacle's frame at time t."""
    c = obstacle.center_at(t, scenario.lower, scenario.upper)
    if scenario.dim == 2:
        return np.array([c[0], c[1], 0.5 * extrude_height])
    return np.asarray(c, dtype=float)


def add_scenario_geometry(
    plant,
    *,
    scenario: Scenario,
    time: float = 0.0,
    include_dynamic: bool = False,
    extrude_height: float = 1.5,
) -> list[GeometryId]:
    """Register the scenario's obstacles on ``plant``'s world body; returns their collision geometry ids.

    Static obstacles always, in the scenario's order, named
    ``scenario/obstacles[i]``; with ``include_dynamic`` the dynamic ones
    frozen at ``time`` follow (``scenario/dynamic_obstacles[i]``), for
    planning snapshots. Each obstacle gets a collision geometry (proximity
    role; the returned ids) and a visual one (illustration role, grey for
    static, red for dynamic, named ``.../visual``). Shapes: see
    :func:`obstacle_shape`. Call before ``plant.Finalize()``.
    """
    if plant.is_finalized():
        raise ValueError("plant must not be finalized (call add_scenario_geometry before Finalize)")
    if not plant.geometry_source_is_registered():
        raise ValueError("plant must be registered with a SceneGraph (e.g. AddMultibodyPlant or RobotDiagramBuilder)")
    h = _check_height(extrude_height)
    t = float(time)
    if not (math.isfinite(t) and t >= 0.0):
        raise ValueError(f"time must be a finite number >= 0, got {time!r}")
    items = [(f"scenario/obstacles[{i}]", o, STATIC_COLOR) for i, o in enumerate(scenario.obstacles)]
    if include_dynamic:
        items += [(f"scenario/dynamic_obstacles[{i}]", d.shape_at(t, scenario.lower, scenario.upper), DYNAMIC_COLOR)
                  for i, d in enumerate(scenario.dynamic_obstacles)]
    world = plant.world_body()
    ids = []
    for name, obstacle, colour in items:
        shape, centre = obstacle_shape(obstacle, dim=scenario.dim, extrude_height=h)
        X_WG = RigidTransform(centre)
        ids.append(plant.RegisterCollisionGeometry(world, X_WG, shape, name, ProximityProperties()))
        plant.RegisterVisualGeometry(world, X_WG, shape, f"{name}/visual", colour)
    return ids


# --------------------------------------------------------------------------- dynamic obstacles


class DynamicObstacleGeometry(LeafSystem):
    """The scenario's moving obstacles as a SceneGraph geometry source, and the true obstacles.

    .. pydrake_system::

        name: DynamicObstacleGeometry
        output_ports:
        - geometry_pose
        - obstacles

    Construction registers a geometry source (``source_name``) with
    ``scene_graph`` and, per dynamic obstacle ``i``, a frame
    ``dynamic_obstacles[i]`` with one geometry (proximity and illustration
    roles, red; shapes as :func:`obstacle_shape`). ``geometry_pose`` (a
    ``FramePoseVector``; connect it to ``scene_graph.get_source_pose_port(
    source_id())``, as :func:`add_dynamic_obstacles` does) places each frame
    at the obstacle's centre at the context's time, by
    :meth:`ptm_drake.environment.DynamicObstacle.center_at`; the frames only
    translate. ``obstacles`` (abstract :class:`~ptm_drake.geometry.ObstacleSet`)
    is ``scenario.environment().obstacles_at(t)``: static and dynamic
    obstacles in scenario coordinates, the truth the sensors observe.

    Contact: the new geometries are excluded, by collision filters, from
    contact with each other and with every proximity geometry registered
    before this system is constructed (a MultibodyPlant throws on contact
    with geometry it does not own; see the module docstring). So construct
    it after the plant's geometry is registered (after ``Finalize``).
    Signed-distance queries per pair (:class:`RobotObstacleDistance`) still see them.

    ``pose_period``: None computes the poses at every evaluation (SceneGraph
    asks at every plant step); a period samples them into abstract state by a
    periodic event (a zero-order hold: an obstacle moving at speed u is at
    most u * pose_period from its drawn pose), which takes the Python
    callback out of the plant's step (then ``geometry_pose`` is a state
    output port). No inputs; both outputs depend on time only (or the
    sampled state). The motion tables are built once, at construction.
    """

    def __init__(self, *, scene_graph, scenario: Scenario, extrude_height: float = 1.5,
                 source_name: str = "scenario_dynamic_obstacles", pose_period: float | None = None):
        super().__init__()
        h = _check_height(extrude_height)
        self._scenario = scenario
        self._environment = scenario.environment()
        self._height = h
        inspector = scene_graph.model_inspector()
        others = inspector.GetAllGeometryIds(Role.kProximity)
        self._source_id = scene_graph.RegisterSource(source_name)
        frames, geometries = [], []
        for i, d in enumerate(scenario.dynamic_obstacles):
            shape, _ = obstacle_shape(d.shape, dim=scenario.dim, extrude_height=h)
            frame = scene_graph.RegisterFrame(self._source_id, GeometryFrame(f"dynamic_obstacles[{i}]"))
            instance = GeometryInstance(RigidTransform(), shape, f"dynamic_obstacles[{i}]")
            instance.set_proximity_properties(ProximityProperties())
            instance.set_illustration_properties(MakePhongIllustrationProperties(DYNAMIC_COLOR))
            geometries.append(scene_graph.RegisterGeometry(self._source_id, frame, instance))
            frames.append(frame)
        self._frames = tuple(frames)
        self._geometries = tuple(geometries)
        if geometries:
            mine = GeometrySet(list(geometries))
            declaration = CollisionFilterDeclaration().ExcludeWithin(mine)
            if others:
                declaration = declaration.ExcludeBetween(mine, GeometrySet(list(others)))
            scene_graph.collision_filter_manager().Apply(declaration)
        self._linear, self._others = self._linear_tables()
        self._waypoints = self._waypoint_tables()
        if pose_period is None:
            self.DeclareAbstractOutputPort("geometry_pose", lambda: AbstractValue.Make(FramePoseVector()),
                                           self._calc_poses, prerequisites_of_calc={self.time_ticket()})
        else:
            if not (math.isfinite(pose_period) and pose_period > 0):
                raise ValueError(f"pose_period must be None or a positive finite number, got {pose_period!r}")
            # Sampled poses in abstract state, output by Drake without a Python callback.
            initial = FramePoseVector()
            for frame, p in zip(self._frames, self._fast_centres(0.0)):
                initial.set_value(frame, RigidTransform(p))
            self._pose_index = self.DeclareAbstractState(AbstractValue.Make(initial))
            self.DeclarePeriodicUnrestrictedUpdateEvent(period_sec=float(pose_period), offset_sec=0.0,
                                                        update=self._sample_poses)
            self.DeclareStateOutputPort("geometry_pose", self._pose_index)
        self.DeclareAbstractOutputPort("obstacles", lambda: AbstractValue.Make(self._environment.obstacles_at(0.0)),
                                       self._calc_obstacles, prerequisites_of_calc={self.time_ticket()})

    def source_id(self):
        return self._source_id

    def frame_ids(self) -> tuple:
        """One frame per dynamic obstacle, in the scenario's order."""
        return self._frames

    def geometry_ids(self) -> tuple:
        """One geometry per dynamic obstacle, in the scenario's order."""
        return self._geometries

    def centre_at(self, t: float) -> np.ndarray:
        """(n, 3) world positions of the frames at time t."""
        return np.array([_snapshot_centre(d, t, self._scenario, self._height)
                         for d in self._scenario.dynamic_obstacles]).reshape(-1, 3)

    def _fast_centres(self, t: float) -> np.ndarray:
        """:meth:`centre_at`, vectorised over the linearly moving obstacles.

        SceneGraph asks for the poses at every plant step (the plant's contact
        query updates every source), so this runs ~1000 times per simulated
        second; the reflection is the same fold as ptm_drake.environment's.
        """
        rows, c0, vel, lo, hi = self._linear
        n = len(self._scenario.dynamic_obstacles)
        out = np.empty((n, 3))
        if len(rows):
            x = c0 + vel * t
            span = hi - lo
            period = np.where(span > 0, 2.0 * span, 1.0)
            r = np.mod(x - lo, period)
            c = np.where(span > 0, lo + np.where(r <= span, r, period - r), lo)
            if self._scenario.dim == 2:
                c = np.column_stack([c, np.full(len(rows), 0.5 * self._height)])
            out[rows] = c
        for k, (loop, cum, speed) in self._waypoints.items():
            total = cum[-1]
            if total == 0.0 or speed == 0.0:
                c = loop[0]
            else:
                arc = (speed * t) % total
                i = min(int(np.searchsorted(cum, arc, side="right")) - 1, len(cum) - 2)
                seg = cum[i + 1] - cum[i]
                c = loop[i] + (0.0 if seg == 0.0 else (arc - cum[i]) / seg) * (loop[i + 1] - loop[i])
            out[k] = c if self._scenario.dim == 3 else (c[0], c[1], 0.5 * self._height)
        return out

    def _linear_tables(self):
        """The linearly moving obstacles, vectorised: (rows, c0, velocity, lower, upper), and the
        indices of the others (waypoint motions)."""
        lower, upper = np.asarray(self._scenario.lower, float), np.asarray(self._scenario.upper, float)
        rows, c0s, vels, los, his = [], [], [], [], []
        for k, d in enumerate(self._scenario.dynamic_obstacles):
            if hasattr(d.motion, "velocity"):
                c0, half = d._reference()
                rows.append(k)
                c0s.append(c0)
                vels.append(np.asarray(d.motion.velocity, float))
                los.append(np.minimum(lower + half, c0))
                his.append(np.maximum(upper - half, c0))
        d = self._scenario.dim
        linear = (np.array(rows, dtype=np.int64), np.array(c0s).reshape(len(rows), d),
                  np.array(vels).reshape(len(rows), d), np.array(los).reshape(len(rows), d),
                  np.array(his).reshape(len(rows), d))
        others = [k for k, d in enumerate(self._scenario.dynamic_obstacles) if k not in set(rows)]
        return linear, others

    def _waypoint_tables(self) -> dict:
        """Per waypoint-moving obstacle: the closed polyline, its cumulative lengths and the speed."""
        tables = {}
        for k in self._others:
            motion = self._scenario.dynamic_obstacles[k].motion
            pts = np.asarray(motion.waypoints, dtype=float)
            loop = np.vstack([pts, pts[:1]])
            cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(loop, axis=0), axis=1))])
            tables[k] = (loop, cum, float(motion.speed))
        return tables

    def _sample_poses(self, context, state):
        poses = state.get_mutable_abstract_state(self._pose_index).get_mutable_value()
        for frame, p in zip(self._frames, self._fast_centres(context.get_time())):
            poses.set_value(frame, RigidTransform(p))

    def _calc_poses(self, context, output):
        poses = output.get_mutable_value()
        for frame, p in zip(self._frames, self._fast_centres(context.get_time())):
            poses.set_value(frame, RigidTransform(p))

    def _calc_obstacles(self, context, output):
        output.set_value(self._environment.obstacles_at(context.get_time()))


def add_dynamic_obstacles(builder, *, scene_graph, scenario: Scenario, extrude_height: float = 1.5,
                          source_name: str = "scenario_dynamic_obstacles",
                          pose_period: float | None = None) -> DynamicObstacleGeometry:
    """Add a :class:`DynamicObstacleGeometry` to ``builder`` and connect its poses to ``scene_graph``."""
    system = builder.AddSystem(DynamicObstacleGeometry(scene_graph=scene_graph, scenario=scenario,
                                                       extrude_height=extrude_height, source_name=source_name,
                                                       pose_period=pose_period))
    system.set_name(source_name)
    builder.Connect(system.GetOutputPort("geometry_pose"), scene_graph.get_source_pose_port(system.source_id()))
    return system


# --------------------------------------------------------------------------- distance monitor


def _local_half_extent(shape, X_FG: RigidTransform) -> tuple[np.ndarray, np.ndarray]:
    """(centre, half extent) in frame F of an axis-aligned box containing the shape."""
    R = X_FG.rotation().matrix()
    c = X_FG.translation()
    if isinstance(shape, DrakeBox):
        return c, np.abs(R) @ (0.5 * np.asarray(shape.size()))
    if isinstance(shape, DrakeCylinder):
        axis = np.abs(R[:, 2])
        return c, shape.radius() * np.sqrt(np.maximum(1.0 - axis**2, 0.0)) + 0.5 * shape.length() * axis
    return c, np.full(3, bounding_radius(shape))


class RobotObstacleDistance(LeafSystem):
    """Least signed distance between the robot and the obstacles, and its running minimum.

    .. pydrake_system::

        name: RobotObstacleDistance
        input_ports:
        - geometry_query
        output_ports:
        - min_signed_distance
        - min_signed_distance_so_far
        - closest_obstacle_point

    ``geometry_query`` comes from ``scene_graph.get_query_output_port()``.
    The robot's geometry is every collision geometry of ``robot``'s bodies in
    ``plant`` (or of the bodies named in ``bodies`` only); the obstacles are ``obstacle_ids``, or by default every
    proximity geometry in ``scene_graph`` at construction time that is not
    the robot's (the world body's static obstacles, other sources' geometry
    such as :class:`DynamicObstacleGeometry`'s), half-spaces excepted (a
    ground plane is no obstacle, and Drake has no half-space signed distance
    but to spheres). Pass the ids explicitly when the scene holds other
    geometry that is no obstacle (a ground box, a second robot).

    ``min_signed_distance`` (1): the least signed distance (m; negative when
    penetrating) over every robot-obstacle pair, or :data:`FAR_DISTANCE`
    when no pair is within ``max_distance``. Pairs are culled exactly
    (robot geometry bounding balls against obstacle bounding boxes), then
    queried one by one with ``ComputeSignedDistancePairClosestPoints``,
    nearest bound first, until no remaining pair can be closer; per-pair
    queries ignore collision filters, so obstacles filtered from contact
    are measured too. ``closest_obstacle_point`` (3): the witness point on
    that obstacle, in the world frame (NaN when none is in range).
    ``min_signed_distance_so_far`` (1): discrete state, the minimum of
    ``min_signed_distance`` over the samples of a periodic update every
    ``period`` seconds from t = 0 (:data:`FAR_DISTANCE` before the first).
    """

    def __init__(self, *, plant, scene_graph, robot, obstacle_ids: Sequence[GeometryId] | None = None,
                 max_distance: float = 5.0, period: float = 0.01, bodies: Sequence[str] | None = None):
        super().__init__()
        if not (math.isfinite(max_distance) and max_distance >= 0.0):
            raise ValueError(f"max_distance must be a finite number >= 0, got {max_distance!r}")
        if not (math.isfinite(period) and period > 0.0):
            raise ValueError(f"period must be a positive finite number, got {period!r}")
        if not plant.is_finalized():
            raise ValueError("plant must be finalized")
        self._max_distance = float(max_distance)
        inspector = scene_graph.model_inspector()

        robot_ids, robot_frames = [], []
        if bodies is not None and (isinstance(bodies, str) or any(not plant.HasBodyNamed(n, robot) for n in bodies)):
            raise ValueError(f"bodies must name bodies of robot, got {bodies!r}")
        for b in plant.GetBodyIndices(robot):
            body = plant.get_body(b)
            if bodies is not None and body.name() not in bodies:
                continue  # measured: only the named bodies (the obstacles are still everything but the robot)
            for g in plant.GetCollisionGeometriesForBody(body):
                robot_ids.append(g)
                robot_frames.append(plant.GetBodyFrameIdOrThrow(b))
        if not robot_ids:
            raise ValueError("robot has no collision geometry")
        if obstacle_ids is None:
            robot_set = {g for b in plant.GetBodyIndices(robot)
                         for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))}
            obstacle_ids = [g for g in inspector.GetAllGeometryIds(Role.kProximity)
                            if g not in robot_set and not isinstance(inspector.GetShape(g), DrakeHalfSpace)]
        else:
            obstacle_ids = list(obstacle_ids)
            registered = set(inspector.GetAllGeometryIds())
            for g in obstacle_ids:
                if g not in registered:
                    raise ValueError(f"obstacle_ids: geometry {g} is not registered in scene_graph")
                if inspector.GetProximityProperties(g) is None:
                    raise ValueError(f"obstacle_ids: geometry {g} has no proximity role")
                if isinstance(inspector.GetShape(g), DrakeHalfSpace):
                    raise ValueError(f"obstacle_ids: geometry {g} is a half-space (unsupported signed distance)")
                if g in set(robot_ids):
                    raise ValueError(f"obstacle_ids: geometry {g} belongs to the robot")
        self._robot_ids = tuple(robot_ids)
        self._obstacle_ids = tuple(obstacle_ids)

        # Robot geometry: a ball per geometry, centre in its body frame.
        self._robot_frame_list = list(dict.fromkeys(robot_frames))
        frame_index = {f: k for k, f in enumerate(self._robot_frame_list)}
        self._robot_frame_of = np.array([frame_index[f] for f in robot_frames], dtype=np.int64)
        self._robot_centre_F = np.array([inspector.GetPoseInFrame(g).translation() for g in robot_ids])
        self._robot_radius = np.array([bounding_radius(inspector.GetShape(g)) for g in robot_ids])

        # Obstacles: an axis-aligned box each, in its frame; anchored ones fixed in the world.
        world = inspector.world_frame_id()
        frames = [inspector.GetFrameId(g) for g in self._obstacle_ids]
        self._obstacle_frame_list = list(dict.fromkeys(f for f in frames if f != world))
        obstacle_index = {f: k for k, f in enumerate(self._obstacle_frame_list)}
        self._obstacle_frame_of = np.array([obstacle_index.get(f, -1) for f in frames], dtype=np.int64)
        boxes = [_local_half_extent(inspector.GetShape(g), inspector.GetPoseInFrame(g)) for g in self._obstacle_ids]
        self._obstacle_centre_F = np.array([c for c, _ in boxes]).reshape(-1, 3)
        self._obstacle_half_F = np.array([h for _, h in boxes]).reshape(-1, 3)

        self._query = self.DeclareAbstractInputPort("geometry_query", AbstractValue.Make(QueryObject()))
        self._closest = self.DeclareCacheEntry(
            "closest robot-obstacle pair",
            ValueProducer(allocate=lambda: AbstractValue.Make((FAR_DISTANCE, np.full(3, np.nan))),
                          calc=self._calc_closest),
            prerequisites_of_calc={self.input_port_ticket(self._query.get_index())},
        )
        self._so_far = self.DeclareDiscreteState(BasicVector([FAR_DISTANCE]))
        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=float(period), offset_sec=0.0, update=self._update)
        self.DeclareVectorOutputPort("min_signed_distance", 1, self._calc_distance,
                                     prerequisites_of_calc={self._closest.ticket()})
        self.DeclareStateOutputPort("min_signed_distance_so_far", self._so_far)
        self.DeclareVectorOutputPort("closest_obstacle_point", 3, self._calc_point,
                                     prerequisites_of_calc={self._closest.ticket()})

    @property
    def robot_geometry_ids(self) -> tuple:
        return self._robot_ids

    @property
    def obstacle_geometry_ids(self) -> tuple:
        return self._obstacle_ids

    def _calc_closest(self, context, value):
        value.set_value(self.closest(self._query.Eval(context)))

    def closest(self, query) -> tuple[float, np.ndarray]:
        """(least signed distance, witness point on the obstacle in the world) for a QueryObject."""
        if not self._obstacle_ids:
            return FAR_DISTANCE, np.full(3, np.nan)
        X = [query.GetPoseInWorld(f) for f in self._robot_frame_list]
        R = np.array([x.rotation().matrix() for x in X])
        p = np.array([x.translation() for x in X])
        k = self._robot_frame_of
        centres = np.einsum("nij,nj->ni", R[k], self._robot_centre_F) + p[k]

        lo_c, half = self._obstacle_centre_F.copy(), self._obstacle_half_F.copy()
        moving = self._obstacle_frame_of >= 0
        if moving.any():
            Xo = [query.GetPoseInWorld(f) for f in self._obstacle_frame_list]
            Ro = np.array([x.rotation().matrix() for x in Xo])
            po = np.array([x.translation() for x in Xo])
            j = self._obstacle_frame_of[moving]
            lo_c[moving] = np.einsum("nij,nj->ni", Ro[j], self._obstacle_centre_F[moving]) + po[j]
            half[moving] = np.einsum("nij,nj->ni", np.abs(Ro[j]), self._obstacle_half_F[moving])
        gap = np.maximum(np.abs(centres[:, None, :] - lo_c[None]) - half[None], 0.0)
        bound = np.sqrt(np.einsum("roi,roi->ro", gap, gap)) - self._robot_radius[:, None]
        rows, cols = np.nonzero(bound <= self._max_distance)
        best, point = math.inf, None
        for n in np.argsort(bound[rows, cols], kind="stable"):
            r, o = rows[n], cols[n]
            if bound[r, o] >= best:
                break
            pair = query.ComputeSignedDistancePairClosestPoints(self._obstacle_ids[o], self._robot_ids[r])
            if pair.distance < best:
                best = pair.distance
                if pair.id_A == self._obstacle_ids[o]:
                    point = query.GetPoseInWorld(pair.id_A).multiply(pair.p_ACa)
                else:
                    point = query.GetPoseInWorld(pair.id_B).multiply(pair.p_BCb)
        if point is None or best > self._max_distance:
            return FAR_DISTANCE, np.full(3, np.nan)
        return float(best), np.asarray(point, dtype=float)

    def _calc_distance(self, context, output):
        output.SetAtIndex(0, self._closest.Eval(context)[0])

    def _calc_point(self, context, output):
        output.SetFromVector(self._closest.Eval(context)[1])

    def _update(self, context, discrete_state):
        previous = context.get_discrete_state(self._so_far).GetAtIndex(0)
        discrete_state.get_mutable_vector(self._so_far).SetAtIndex(0, min(previous, self._closest.Eval(context)[0]))



# --------------------------------------------------------------------------- planning


def _collision_report(checker, q: np.ndarray, padding: float) -> str:
    """Why configuration q collides: the nearest obstacle geometry and its signed distance."""
    context = checker.MakeStandaloneModelContext()
    checker.UpdateContextPositions(context, q)
    query = context.GetQueryObject()
    inspector = query.inspector()
    plant = checker.plant()
    robot = set(checker.robot_model_instances())

    def is_robot(g):
        body = plant.GetBodyFromFrameId(inspector.GetFrameId(g))
        return body is not None and body.model_instance() in robot

    best = None
    for pair in query.ComputeSignedDistancePairwiseClosestPoints(max_distance=padding):
        a, b = is_robot(pair.id_A), is_robot(pair.id_B)
        if a != b and (best is None or pair.distance < best.distance):
            best = pair
    if best is None:
        return "in self-collision"
    obstacle = best.id_B if is_robot(best.id_A) else best.id_A
    part = best.id_A if obstacle == best.id_B else best.id_B
    body = plant.GetBodyFromFrameId(inspector.GetFrameId(part))
    shape = type(inspector.GetShape(part)).__name__.lower()
    return (f"the robot's {body.name()} ({shape}) is {best.distance:.3g} m from {inspector.GetName(obstacle)} "
            f"(in collision below the padding, {padding:g} m)")


def _checked_endpoint(label: str, value, *, space, names, subspace, checker, padding: float, where: str) -> np.ndarray:
    """A start or goal as planning coordinates, refused (ValueError saying why) when it has the
    wrong size, is not finite, lies outside the space or collides."""
    p = np.asarray(value, dtype=float)
    if p.shape != (space.dim,) or not np.isfinite(p).all():
        raise ValueError(f"{label} must be {space.dim} finite numbers ({', '.join(names)}), got {value!r}")
    if not space.contains(p[None])[0]:
        raise ValueError(f"{label} {p.tolist()} lies outside the planning space "
                         f"[{space.lower.tolist()}, {space.upper.tolist()}]")
    q = subspace.full(p)[0]
    if not checker.CheckConfigCollisionFree(q):
        raise ValueError(f"{label} configuration {p.tolist()} collides with {where}: "
                         f"{_collision_report(checker, q, padding)}")
    return p


def _checked_robot_arguments(joints, padding, arm_configuration, base_pose) -> tuple[np.ndarray, np.ndarray]:
    """The arm configuration and base pose as arrays, once every argument is known to be sane."""
    from ptm_drake.systems.robot import ARM_JOINTS

    if joints not in ("base", "arm", "all"):
        raise ValueError(f"joints must be 'base', 'arm' or 'all', got {joints!r}")
    if not (math.isfinite(padding) and padding >= 0.0):
        raise ValueError(f"padding must be a finite number >= 0, got {padding!r}")
    arm_q = np.asarray(arm_configuration, dtype=float)
    if arm_q.shape != (len(ARM_JOINTS),) or not np.isfinite(arm_q).all():
        raise ValueError(f"arm_configuration must be {len(ARM_JOINTS)} finite joint angles, got {arm_configuration!r}")
    pose = np.asarray(base_pose, dtype=float)
    if pose.shape != (3,) or not np.isfinite(pose).all():
        raise ValueError(f"base_pose must be 3 finite numbers (x, y, theta), got {base_pose!r}")
    return arm_q, pose


def make_scenario_drake_problem(
    scenario: Scenario | str,
    *,
    joints: str = "base",
    start=None,
    goal=None,
    time: float = 0.0,
    base_pose=None,
    arm_configuration=None,
    extrude_height: float = 1.5,
    padding: float = 0.05,
    goal_tolerance: float | None = None,
    sensors="scenario",
    edge_step_size: float = 0.05,
    influence_distance: float = 3.0,
    parallelize: bool = False,
):
    """A :class:`~ptm_drake.problem.Problem`: the ddr_arm robot among a scenario's obstacles, checked by Drake.

    ``scenario`` is a :class:`~ptm_drake.scenario.Scenario` (in metres; see
    :meth:`~ptm_drake.scenario.Scenario.scaled`) or a name/path for
    :func:`~ptm_drake.scenario.load_scenario`. The robot and the scenario's
    obstacles, the dynamic ones frozen at ``time``
    (:func:`add_scenario_geometry`, ``include_dynamic=True``), go into a
    ``RobotDiagramBuilder``; Drake's ``SceneGraphCollisionChecker`` with the
    wrappers of :mod:`ptm_drake.systems.collision` answers validity and motion queries.

    ``joints``: ``"base"`` plans (x, y, theta) with the arm held at
    ``arm_configuration`` (default folded); ``"arm"`` plans the six arm
    joints with the base held at ``base_pose``; ``"all"`` plans both (9
    coordinates). Defaults: ``base_pose`` is the scenario's start (x, y),
    heading 0; the base start and goal are the scenario's start and goal
    (x, y; theta 0), the arm's start and goal ``arm_configuration`` (an
    ``"arm"`` problem needs an explicit ``goal``). The space: x and y within
    the scenario's bounds, theta in [-pi, pi], the arm joints within their
    limits. ``goal_tolerance`` defaults to the scenario's for ``"base"`` and
    0.1 otherwise. ``padding`` (m) is the robot-obstacle margin,
    ``edge_step_size`` the edge-check resolution (see
    :func:`ptm_drake.systems.collision.make_drake_problem`). ``sensors``: ``"scenario"``
    (default) attaches the scenario's visual sensors (its list, or its
    ``{count, radius}`` deployment on its own obstacle geometry) seeing the
    base position (x, y) when the base is planned, and none for ``"arm"``;
    a :class:`~ptm_drake.sensors.SensorField` in planning coordinates is
    attached as given; None attaches none (IRPA then deploys its own, by
    Drake state checks over the base's (x, y), the problem's
    ``workspace_axes``; none when only the arm is planned). A start or goal
    outside the space or in collision raises ValueError saying which
    obstacle it hits.
    """
    from pydrake.planning import RobotDiagramBuilder

    from ptm_drake.problem import Problem
    from ptm_drake.scenario import load_scenario
    from ptm_drake.space import RealVectorSpace
    from ptm_drake.systems.collision import (ROBOT_LENGTH_UNIT, JointSubspace, make_collision_checker, robot_validators,
                                             workspace_axes)
    from ptm_drake.systems.robot import (
        ARM_JOINTS,
        FOLDED_ARM,
        add_ddr_arm,
        arm_position_indices,
        base_position_indices,
        default_configuration,
    )

    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    start_pose = np.array([scenario.start[0], scenario.start[1], 0.0])
    goal_pose = np.array([scenario.goal[0], scenario.goal[1], 0.0])
    arm_q, pose = _checked_robot_arguments(joints, padding, FOLDED_ARM if arm_configuration is None
                                           else arm_configuration, start_pose if base_pose is None else base_pose)

    builder = RobotDiagramBuilder(time_step=0.0)
    plant = builder.plant()
    robot = add_ddr_arm(plant, parser=builder.parser())
    add_scenario_geometry(plant, scenario=scenario, time=time, include_dynamic=True, extrude_height=extrude_height)
    plant.Finalize()
    diagram = builder.Build()

    base_idx = base_position_indices(plant, robot).tolist()
    arm_idx = arm_position_indices(plant, robot).tolist()
    arm_joints = [plant.GetJointByName(n, robot) for n in ARM_JOINTS]
    arm_lo = np.array([j.position_lower_limits()[0] for j in arm_joints])
    arm_hi = np.array([j.position_upper_limits()[0] for j in arm_joints])
    if np.any(arm_q < arm_lo) or np.any(arm_q > arm_hi):
        raise ValueError(f"arm_configuration {arm_q} is outside the joint limits")
    nominal = default_configuration(plant, robot, base_pose=pose, arm=arm_q)
    base_lo = np.array([scenario.lower[0], scenario.lower[1], -math.pi])
    base_hi = np.array([scenario.upper[0], scenario.upper[1], math.pi])
    xyt = ("x", "y", "theta")
    indices, names, lower, upper, default_start, default_goal = {
        "base": (base_idx, xyt, base_lo, base_hi, start_pose, goal_pose),
        "arm": (arm_idx, ARM_JOINTS, arm_lo, arm_hi, arm_q, None),
        "all": (base_idx + arm_idx, xyt + ARM_JOINTS, np.r_[base_lo, arm_lo], np.r_[base_hi, arm_hi],
                np.r_[start_pose, arm_q], np.r_[goal_pose, arm_q]),
    }[joints]
    subspace = JointSubspace(indices=indices, nominal=nominal, names=names)
    space = RealVectorSpace(lower, upper, unit=ROBOT_LENGTH_UNIT)  # metres and radians

    checker = make_collision_checker(diagram=diagram, robot=robot, edge_step_size=edge_step_size, padding=padding)
    validity, motion = robot_validators(checker=checker, space=space, subspace=subspace, joints=joints,
                                        edge_step_size=edge_step_size, influence_distance=influence_distance,
                                        parallelize=parallelize)

    if start is None:
        start = default_start
    if goal is None:
        if default_goal is None:
            raise ValueError("goal is required for joints='arm' (the six arm joint angles)")
        goal = default_goal
    where = f"scenario {scenario.name!r} at t = {time:g}"
    endpoints = {label: _checked_endpoint(label, value, space=space, names=names, subspace=subspace,
                                          checker=checker, padding=padding, where=where)
                 for label, value in (("start", start), ("goal", goal))}
    if goal_tolerance is None:
        goal_tolerance = scenario.goal_tolerance if joints == "base" else 0.1
    if isinstance(sensors, str):
        sensors = _scenario_sensors(scenario, time, sensors, joints)
    return Problem(space, validity, motion, endpoints["start"], endpoints["goal"], goal_tolerance,
                   sensors=sensors, name=f"{scenario.name}/ddr_arm-{joints}", workspace_axes=workspace_axes(joints))


def _scenario_sensors(scenario: Scenario, time: float, spec: str, joints: str):
    """The scenario's sensors (as its toy problem deploys them) seeing the base's (x, y); none
    when only the arm is planned."""
    from ptm_drake.scenario import build_problem

    if spec != "scenario":
        raise ValueError(f"sensors must be 'scenario', a SensorField or None, got {spec!r}")
    if joints == "arm":
        return None
    from ptm_drake.sensors import SensorField

    field = build_problem(scenario, time).sensors
    if field is None or field.positions.shape[1] < 2:
        return None
    return SensorField(field.positions[:, :2], field.radii, axes=(0, 1))
