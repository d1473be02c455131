"""Drake systems of ptm-drake: diagram builders and collision checking for ddr_arm.

This package imports :mod:`ptm_drake` (never the reverse) and needs pydrake.
:mod:`systems.collision` builds the robot + scene :class:`RobotDiagram`,
wraps Drake's :class:`SceneGraphCollisionChecker` as ptm_drake validity
checker and motion validator, and makes planning problems on the robot.
"""

from systems.collision import (
    ARM_JOINTS,
    BASE_JOINT,
    FOLDED_ARM,
    PACKAGE_XML,
    ROBOT_URL,
    SCENE_URL,
    TOOL_FRAME,
    DrakeMotionValidator,
    DrakeValidityChecker,
    JointSubspace,
    build_robot_diagram,
    make_collision_checker,
    make_drake_problem,
    motion_bound,
)

__all__ = [
    "ARM_JOINTS", "BASE_JOINT", "FOLDED_ARM", "PACKAGE_XML", "ROBOT_URL", "SCENE_URL", "TOOL_FRAME",
    "DrakeMotionValidator", "DrakeValidityChecker", "JointSubspace",
    "build_robot_diagram", "make_collision_checker", "make_drake_problem", "motion_bound",
]
