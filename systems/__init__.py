"""Drake systems of ptm-drake: the robot model, diagram builders and collision checking for ddr_arm.

This package imports :mod:`ptm_drake` (never the reverse) and needs pydrake.
:mod:`ptm_drake.systems.robot` holds the robot's names, dimensions and plant helpers
(:func:`~ptm_drake.systems.robot.add_ddr_arm`, index look-ups by joint name);
:mod:`ptm_drake.systems.collision` builds the robot + scene :class:`RobotDiagram`,
wraps Drake's :class:`SceneGraphCollisionChecker` as ptm_drake validity
checker and motion validator, and makes planning problems on the robot.
"""

from ptm_drake.systems.collision import (
    SCENE_URL,
    DrakeMotionValidator,
    DrakeValidityChecker,
    JointSubspace,
    build_robot_diagram,
    make_collision_checker,
    make_drake_problem,
    motion_bound,
)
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
    arm_velocity_indices,
    base_position_indices,
    base_velocity_indices,
    default_configuration,
    wheel_position_indices,
    wheel_velocity_indices,
)

__all__ = [
    "ARM_ACTUATORS", "ARM_JOINTS", "BASE_JOINT", "FOLDED_ARM", "FOOTPRINT_RADIUS", "PACKAGE_XML",
    "ROBOT_HEIGHT", "ROBOT_URL", "SCENE_URL", "TOOL_FRAME", "TRACK_WIDTH", "WHEEL_ACTUATORS",
    "WHEEL_JOINTS", "WHEEL_RADIUS",
    "add_ddr_arm", "arm_position_indices", "arm_velocity_indices", "base_position_indices",
    "base_velocity_indices", "default_configuration", "wheel_position_indices", "wheel_velocity_indices",
    "DrakeMotionValidator", "DrakeValidityChecker", "JointSubspace",
    "build_robot_diagram", "make_collision_checker", "make_drake_problem", "motion_bound",
]
