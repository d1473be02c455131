"""The ddr_arm robot model: names, dimensions and plant helpers.

``urdf/ddr_arm.urdf`` (package ``ptm_drake_models``) is a differential-drive
base carrying a 6-DOF arm; see ``docs/robot.md``. In a plant it has 11
positions and 11 velocities, in this order:

* ``base_planar`` (planar joint, world -> ``base_link``): x, y, theta; its
  velocities are xdot, ydot (world frame) and thetadot;
* ``left_wheel_joint``, ``right_wheel_joint`` (continuous, axis +y of
  ``base_link``; positive spin drives the base forward);
* the arm joints :data:`ARM_JOINTS`;

and 8 actuators: the wheel motors :data:`WHEEL_ACTUATORS`, then the arm
motors :data:`ARM_ACTUATORS`. The order above is what the URDF gives when the
robot is the first model in its plant; code must still look indices up by
joint name (the helpers below), never hard-code them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.tree import ModelInstanceIndex

__all__ = [
    "PACKAGE_NAME",
    "PACKAGE_XML",
    "ROBOT_URL",
    "BASE_JOINT",
    "BASE_LINK",
    "WHEEL_JOINTS",
    "WHEEL_LINKS",
    "WHEEL_ACTUATORS",
    "ARM_JOINTS",
    "ARM_ACTUATORS",
    "FOLDED_ARM",
    "TOOL_FRAME",
    "WHEEL_RADIUS",
    "TRACK_WIDTH",
    "FOOTPRINT_RADIUS",
    "ROBOT_HEIGHT",
    "add_ddr_arm",
    "base_position_indices",
    "base_velocity_indices",
    "wheel_position_indices",
    "wheel_velocity_indices",
    "arm_position_indices",
    "arm_velocity_indices",
    "default_configuration",
]

PACKAGE_NAME = "ptm_drake_models"
def _package_xml() -> Path:
    # A checkout has urdf/ beside systems/; an installed wheel carries the same
    # files as the data-only Python package ptm_drake_models.
    checkout = Path(__file__).resolve().parents[1] / "urdf" / "package.xml"
    if checkout.is_file():
        return checkout
    from importlib import resources

    return Path(str(resources.files("ptm_drake_models") / "package.xml"))


PACKAGE_XML = _package_xml()
"""The ``ptm_drake_models`` package (robot and scene models)."""
ROBOT_URL = f"package://{PACKAGE_NAME}/ddr_arm.urdf"

BASE_JOINT = "base_planar"
"""The base's planar joint: positions x, y, theta (plant positions 0, 1, 2)."""
BASE_LINK = "base_link"
WHEEL_JOINTS = ("left_wheel_joint", "right_wheel_joint")
"""Continuous joints of the drive wheels (left at y = +0.225, right at y = -0.225)."""
WHEEL_LINKS = ("left_wheel", "right_wheel")
WHEEL_ACTUATORS = ("left_wheel_motor", "right_wheel_motor")
"""Actuators 0 and 1."""
ARM_JOINTS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
ARM_ACTUATORS = tuple(f"{name}_motor" for name in ARM_JOINTS)
"""Actuators 2..7, in :data:`ARM_JOINTS` order."""
FOLDED_ARM = np.array([0.0, -1.0, 2.6, 0.0, 0.0, 0.0])
"""Carry pose: the arm tucked over the chassis, inside the base's footprint, 6 cm self-clearance."""
FOLDED_ARM.setflags(write=False)
TOOL_FRAME = "tool0"

WHEEL_RADIUS = 0.10
"""Drive wheel radius (m); the wheel centres are at (0, +-TRACK_WIDTH / 2, WHEEL_RADIUS) in base_link."""
TRACK_WIDTH = 0.45
"""Distance between the drive wheels' mid-planes (m): the L of the DDR kinematics."""
FOOTPRINT_RADIUS = math.hypot(0.40, 0.20)
"""0.447 m: radius of the vertical cylinder about the base origin that contains the robot, arm folded.

The chassis' rear corners (-0.40, +-0.20) in base_link set it; every other
part is inside (tests/test_robot_model.py measures it from the collision
geometry)."""
ROBOT_HEIGHT = 0.58
"""Height (m) above the ground that the robot stays below with the arm folded (its top: 0.579 m)."""


def add_ddr_arm(plant, *, parser: Parser | None = None, model_name: str | None = None) -> ModelInstanceIndex:
    """Load ``ddr_arm.urdf`` into the (unfinalized) ``plant``; returns its model instance.

    The model is loaded by its ``package://`` URL (:data:`ROBOT_URL`);
    :data:`PACKAGE_XML` is added to the parser's package map unless the map
    already has ``ptm_drake_models``. Nothing is downloaded. ``parser``
    defaults to a new ``Parser(plant)`` (it must parse into ``plant``);
    ``model_name`` renames the model instance (default ``"ddr_arm"``), so
    several robots can share a plant.
    """
    if plant.is_finalized():
        raise ValueError("plant must not be finalized")
    if parser is None:
        parser = Parser(plant)
    elif parser.plant() is not plant:
        raise ValueError("parser must parse into plant")
    if model_name is not None and (not model_name or plant.HasModelInstanceNamed(model_name)):
        raise ValueError(f"model_name {model_name!r} is empty or already used in the plant")
    package_map = parser.package_map()
    if not package_map.Contains(PACKAGE_NAME):
        package_map.AddPackageXml(str(PACKAGE_XML))
    renaming = parser.GetAutoRenaming()
    parser.SetAutoRenaming(renaming or model_name is not None)
    try:
        (robot,) = parser.AddModelsFromUrl(ROBOT_URL)
    finally:
        parser.SetAutoRenaming(renaming)
    if model_name is not None:
        plant.RenameModelInstance(robot, model_name)
    return robot


def _joint(plant, robot, name):
    if not plant.HasJointNamed(name, robot):
        raise ValueError(f"robot model instance {int(robot)} has no joint {name!r}")
    return plant.GetJointByName(name, robot)


def _positions(plant, robot, names: Sequence[str]) -> np.ndarray:
    out = []
    for name in names:
        j = _joint(plant, robot, name)
        out.extend(range(j.position_start(), j.position_start() + j.num_positions()))
    return np.asarray(out, dtype=np.int64)


def _velocities(plant, robot, names: Sequence[str]) -> np.ndarray:
    out = []
    for name in names:
        j = _joint(plant, robot, name)
        out.extend(range(j.velocity_start(), j.velocity_start() + j.num_velocities()))
    return np.asarray(out, dtype=np.int64)


def base_position_indices(plant, robot: ModelInstanceIndex) -> np.ndarray:
    """Plant position indices of the base's (x, y, theta)."""
    return _positions(plant, robot, (BASE_JOINT,))


def base_velocity_indices(plant, robot: ModelInstanceIndex) -> np.ndarray:
    """Plant velocity indices of the base's (xdot, ydot) in the world frame and thetadot."""
    return _velocities(plant, robot, (BASE_JOINT,))


def wheel_position_indices(plant, robot: ModelInstanceIndex) -> np.ndarray:
    """Plant position indices of the (left, right) wheel angles."""
    return _positions(plant, robot, WHEEL_JOINTS)


def wheel_velocity_indices(plant, robot: ModelInstanceIndex) -> np.ndarray:
    """Plant velocity indices of the (left, right) wheel spin rates."""
    return _velocities(plant, robot, WHEEL_JOINTS)


def arm_position_indices(plant, robot: ModelInstanceIndex) -> np.ndarray:
    """Plant position indices of the arm joints, in :data:`ARM_JOINTS` order."""
    return _positions(plant, robot, ARM_JOINTS)


def arm_velocity_indices(plant, robot: ModelInstanceIndex) -> np.ndarray:
    """Plant velocity indices of the arm joints, in :data:`ARM_JOINTS` order."""
    return _velocities(plant, robot, ARM_JOINTS)


def default_configuration(plant, robot: ModelInstanceIndex, *, base_pose=(0.0, 0.0, 0.0), arm=FOLDED_ARM) -> np.ndarray:
    """The full plant position vector: the robot's base at ``base_pose`` (x, y, theta), arm at ``arm``, wheels at 0.

    Positions of other model instances keep the plant's defaults (the plant
    must be finalized).
    """
    if not plant.is_finalized():
        raise ValueError("plant must be finalized")
    pose = np.asarray(base_pose, dtype=float)
    arm = np.asarray(arm, dtype=float)
    if pose.shape != (3,) or not np.isfinite(pose).all():
        raise ValueError(f"base_pose must be 3 finite numbers (x, y, theta), got {base_pose!r}")
    if arm.shape != (len(ARM_JOINTS),) or not np.isfinite(arm).all():
        raise ValueError(f"arm must be {len(ARM_JOINTS)} finite joint angles, got {arm!r}")
    q = np.asarray(plant.GetDefaultPositions(), dtype=float).copy()
    q[base_position_indices(plant, robot)] = pose
    q[wheel_position_indices(plant, robot)] = 0.0
    q[arm_position_indices(plant, robot)] = arm
    return q
