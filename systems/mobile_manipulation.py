"""Mobile manipulation in the closed loop: the arm carried in a pose while the base drives.

* :func:`robot_envelope`: the vertical cylinder about the base origin that
  holds the whole robot with its arm in a given pose (radius and height,
  from the collision geometry's support functions). The planner plans the
  base as a disc of that radius, on the footprint of the map's band from
  the ground to that height plus d_safe (``IrpaPlannerConfig.z_band``): an
  overhang is driven under only when the robot, arm included, fits below it.
* :func:`add_part_distances`: the least signed distance of the arm's and of
  the base's geometries to the obstacles, logged separately (the study
  studies/mobile_manipulation.py reports both).
* :class:`CameraFollower`: keeps Meshcat's camera behind the robot.

docs/barrier.md ("A mobile-manipulation task") has the reading.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from pydrake.geometry import Box, Cylinder, Sphere
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import EventStatus, LeafSystem
from pydrake.systems.primitives import LogVectorOutput

from ptm_drake.systems.robot import (ARM_JOINTS, FOLDED_ARM, FOOTPRINT_RADIUS, ROBOT_HEIGHT, add_ddr_arm,
                                     default_configuration)
from ptm_drake.systems.scene import RobotObstacleDistance

__all__ = ["robot_envelope", "carried_arm", "add_part_distances", "CameraFollower", "ARM_BODIES", "BASE_BODIES"]

ARM_BODIES = ("shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link")
"""The arm's bodies with collision geometry (tool0 has none)."""
BASE_BODIES = ("base_link", "left_wheel", "right_wheel", "caster_rear", "caster_front")


def carried_arm(arm_pose) -> np.ndarray:
    """The arm's reference while the base drives: ``arm_pose`` (6 joint angles), or the folded
    carry pose when it is None."""
    if arm_pose is None:
        return np.array(FOLDED_ARM)
    arm = np.asarray(arm_pose, dtype=float)
    if arm.shape != (len(ARM_JOINTS),) or not np.isfinite(arm).all():
        raise ValueError(f"arm_pose must be {len(ARM_JOINTS)} finite joint angles (rad), got {arm_pose!r}")
    return arm


def _support(shape, X_WG, u) -> float:
    """max of p . u over the shape posed at X_WG (u a unit vector in the world)."""
    c = float(X_WG.translation() @ u)
    u_G = X_WG.rotation().matrix().T @ u
    if isinstance(shape, Sphere):
        return c + shape.radius()
    if isinstance(shape, Box):
        return c + 0.5 * float(np.abs(u_G) @ np.asarray(shape.size()))
    if isinstance(shape, Cylinder):
        a = min(1.0, abs(float(u_G[2])))
        return c + shape.radius() * math.sqrt(1.0 - a * a) + 0.5 * shape.length() * a
    raise TypeError(f"robot_envelope: unsupported shape {type(shape).__name__}")


@lru_cache(maxsize=32)
def _envelope(arm: tuple) -> tuple[float, float]:
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    robot = add_ddr_arm(plant)
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, default_configuration(plant, robot, arm=np.array(arm)))
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    inspector = query.inspector()
    angles = np.linspace(0.0, 2.0 * math.pi, 720, endpoint=False)
    directions = np.column_stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)])
    radius, height = 0.0, 0.0
    for b in plant.GetBodyIndices(robot):
        for g in plant.GetCollisionGeometriesForBody(plant.get_body(b)):
            shape, X_WG = inspector.GetShape(g), query.GetPoseInWorld(g)
            radius = max(radius, max(_support(shape, X_WG, u) for u in directions))
            height = max(height, _support(shape, X_WG, np.array([0.0, 0.0, 1.0])))
    # 720 directions under-estimate a polygonal support by at most 1 - cos(pi / 720) (< 1e-5).
    return radius * (1.0 + 1e-5), height


def robot_envelope(arm_pose=None) -> tuple[float, float]:
    """(radius, height) (m) of the vertical cylinder about the base origin that holds the whole
    robot, arm at ``arm_pose`` (None: folded, then exactly :data:`FOOTPRINT_RADIUS` and
    :data:`ROBOT_HEIGHT`, the constants the closed loop always used). Never smaller than those."""
    if arm_pose is None:
        return FOOTPRINT_RADIUS, ROBOT_HEIGHT
    radius, height = _envelope(tuple(float(a) for a in carried_arm(arm_pose)))
    return max(radius, FOOTPRINT_RADIUS), max(height, ROBOT_HEIGHT)


def add_part_distances(builder, *, plant: MultibodyPlant, scene_graph, robot, period: float,
                       max_distance: float = 5.0) -> dict:
    """Loggers of the least signed distance arm-obstacles and base-obstacles (each a
    :class:`RobotObstacleDistance` on those bodies, sampled every ``period`` s), keyed
    ``"arm_distance"`` and ``"base_distance"``."""
    out = {}
    for name, bodies in (("arm", ARM_BODIES), ("base", BASE_BODIES)):
        system = builder.AddNamedSystem(f"{name}_obstacle_distance", RobotObstacleDistance(
            plant=plant, scene_graph=scene_graph, robot=robot, max_distance=max_distance, period=period,
            bodies=bodies))
        builder.Connect(scene_graph.get_query_output_port(), system.GetInputPort("geometry_query"))
        out[f"{name}_distance"] = LogVectorOutput(system.GetOutputPort("min_signed_distance"), builder, period)
    return out


class CameraFollower(LeafSystem):
    """Keeps Meshcat's camera behind the robot, looking at it.

    .. pydrake_system::

        name: CameraFollower
        input_ports:
        - base_state
        output_ports: []

    ``base_state`` (6: x, y, theta, ...). Every ``period`` seconds (a
    periodic publish event: no state, no output) the camera goes
    ``distance`` m behind the base along its heading and ``height`` m up,
    looking at a point ``look_height`` m above the base origin
    (``Meshcat.SetCameraPose``). In a live view the camera follows the
    robot; a recording (Meshcat's animation) does not keep camera poses, so
    a saved page starts at the last pose sent (docs/barrier.md).
    """

    def __init__(self, *, meshcat, period: float = 0.1, distance: float = 3.5, height: float = 2.5,
                 look_height: float = 0.6):
        super().__init__()
        if not (math.isfinite(period) and period > 0):
            raise ValueError(f"period must be finite and > 0, got {period!r}")
        self._meshcat = meshcat
        self._offset = (float(distance), float(height), float(look_height))
        self._base = self.DeclareVectorInputPort("base_state", 6)
        self.DeclarePeriodicPublishEvent(period_sec=float(period), offset_sec=0.0, publish=self._publish)
        self.DeclareInitializationPublishEvent(publish=self._publish)
        self.DeclareForcedPublishEvent(publish=self._publish)

    def CameraPose(self, base) -> tuple[np.ndarray, np.ndarray]:
        """(camera position, target) in the world for a base state (x, y, theta, ...)."""
        x, y, theta = (float(v) for v in np.asarray(base)[:3])
        distance, height, look = self._offset
        camera = np.array([x - distance * math.cos(theta), y - distance * math.sin(theta), height])
        return camera, np.array([x, y, look])

    def _publish(self, context):
        camera, target = self.CameraPose(self._base.Eval(context))
        self._meshcat.SetCameraPose(camera_in_world=camera, target_in_world=target)
        return EventStatus.Succeeded()
