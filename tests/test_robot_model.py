"""systems/robot.py and urdf/ddr_arm.urdf: the robot model is complete and physically plausible."""

import math
import re
from pathlib import Path

import numpy as np
import pytest
from pydrake.geometry import Box, Cylinder, SceneGraph, Sphere
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import CalcSpatialInertia, JointActuatorIndex

from ptm_drake.systems.collision import build_robot_diagram, make_collision_checker
from ptm_drake.systems.robot import (
    ARM_ACTUATORS,
    ARM_JOINTS,
    BASE_JOINT,
    BASE_LINK,
    FOLDED_ARM,
    FOOTPRINT_RADIUS,
    PACKAGE_NAME,
    PACKAGE_XML,
    ROBOT_HEIGHT,
    TOOL_FRAME,
    TRACK_WIDTH,
    WHEEL_ACTUATORS,
    WHEEL_JOINTS,
    WHEEL_LINKS,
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

URDF = Path(PACKAGE_XML).parent / "ddr_arm.urdf"


@pytest.fixture(scope="module")
def model():
    diagram, robot, _ = build_robot_diagram(scene_url=None)
    return diagram, diagram.plant(), robot, diagram.scene_graph().model_inspector()


def _robot_bodies(plant, robot):
    return [plant.get_body(b) for b in plant.GetBodyIndices(robot)]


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
    raise TypeError(type(shape).__name__)


def test_positions_velocities_and_actuators_in_the_stated_order(model):
    _, dut, robot, _ = model
    assert dut.num_positions() == dut.num_velocities() == 11
    assert dut.num_actuators() == 8
    assert dut.GetJointByName(BASE_JOINT, robot).type_name() == "planar"
    assert base_position_indices(dut, robot).tolist() == [0, 1, 2]
    assert base_velocity_indices(dut, robot).tolist() == [0, 1, 2]
    assert wheel_position_indices(dut, robot).tolist() == [3, 4]
    assert wheel_velocity_indices(dut, robot).tolist() == [3, 4]
    assert arm_position_indices(dut, robot).tolist() == list(range(5, 11))
    assert arm_velocity_indices(dut, robot).tolist() == list(range(5, 11))
    names = [dut.get_joint_actuator(JointActuatorIndex(i)).name() for i in range(dut.num_actuators())]
    assert names == list(WHEEL_ACTUATORS + ARM_ACTUATORS)
    for actuator_name, joint_name in zip(WHEEL_ACTUATORS + ARM_ACTUATORS, WHEEL_JOINTS + ARM_JOINTS):
        actuator = dut.GetJointActuatorByName(actuator_name, robot)
        assert actuator.joint().name() == joint_name
        assert actuator.input_start() == names.index(actuator_name)
    for name in WHEEL_JOINTS:  # continuous: unlimited angle
        joint = dut.GetJointByName(name, robot)
        assert joint.type_name() == "revolute"
        assert joint.position_lower_limits()[0] == -np.inf and joint.position_upper_limits()[0] == np.inf
    dut.GetFrameByName(TOOL_FRAME, robot)


def test_every_actuated_joint_has_effort_and_velocity_limits(model):
    _, dut, robot, _ = model
    for i in dut.GetJointActuatorIndices(robot):
        actuator = dut.get_joint_actuator(i)
        joint = actuator.joint()
        assert 0 < actuator.effort_limit() < np.inf, actuator.name()
        vmax = joint.velocity_upper_limits()[0]
        assert 0 < vmax < np.inf and joint.velocity_lower_limits()[0] == -vmax, joint.name()
        assert joint.default_damping_vector()[0] > 0, joint.name()
    for name in WHEEL_ACTUATORS:
        assert dut.GetJointActuatorByName(name, robot).effort_limit() == 20.0


def test_every_link_has_mass_and_a_physically_valid_inertia(model):
    _, dut, robot, _ = model
    for body in _robot_bodies(dut, robot):
        if body.name() == TOOL_FRAME:
            assert body.default_mass() == 0.0  # a massless frame, welded
            continue
        M = body.default_spatial_inertia()
        assert body.default_mass() > 0 and M.IsPhysicallyValid(), body.name()
        moments = np.sort(M.Shift(M.get_com()).CalcRotationalInertia().CalcPrincipalMomentsOfInertia())
        assert moments[0] > 0, body.name()
        assert moments[0] + moments[1] >= moments[2] * (1 - 1e-9), body.name()  # triangle inequality
    assert dut.CalcTotalMass(dut.CreateDefaultContext()) == pytest.approx(28.9)


def test_inertias_are_those_of_the_solid_collision_primitives(model):
    # The URDF's comment says so; a wrong hand-computed entry would show here.
    _, dut, robot, inspector = model
    for body in _robot_bodies(dut, robot):
        (g,) = dut.GetCollisionGeometriesForBody(body) or (None,)
        if g is None:
            continue
        shape, X_BG = inspector.GetShape(g), inspector.GetPoseInFrame(g)
        unit = CalcSpatialInertia(shape, 1.0)
        expected = CalcSpatialInertia(shape, body.default_mass() / unit.get_mass())
        expected = expected.ReExpress(X_BG.rotation()).Shift(-X_BG.translation())  # about Bo, in B
        got = body.default_spatial_inertia().CopyToFullMatrix6()
        np.testing.assert_allclose(got, expected.CopyToFullMatrix6(), rtol=1e-4, atol=1e-7, err_msg=body.name())


def test_every_link_but_the_tool_frame_has_visual_and_collision_geometry(model):
    _, dut, robot, inspector = model
    for body in _robot_bodies(dut, robot):
        if body.name() == TOOL_FRAME:
            assert not dut.GetCollisionGeometriesForBody(body)
            continue
        collision, visual = dut.GetCollisionGeometriesForBody(body), dut.GetVisualGeometriesForBody(body)
        assert len(collision) == 1 and len(visual) == 1, body.name()
        # visual = collision, as the URDF says
        assert inspector.GetShape(visual[0]).__class__ is inspector.GetShape(collision[0]).__class__
        assert inspector.GetPoseInFrame(visual[0]).IsExactlyEqualTo(inspector.GetPoseInFrame(collision[0]))


def test_wheels_match_the_constants_and_positive_spin_drives_forward(model):
    _, dut, robot, inspector = model
    context = dut.CreateDefaultContext()
    for side, (joint_name, link) in zip((+1, -1), zip(WHEEL_JOINTS, WHEEL_LINKS)):
        joint = dut.GetJointByName(joint_name, robot)
        assert joint.child_body().name() == link and joint.parent_body().name() == BASE_LINK
        np.testing.assert_allclose(joint.revolute_axis(), [0, 1, 0])
        X_PJ = joint.frame_on_parent().GetFixedPoseInBodyFrame()
        np.testing.assert_allclose(X_PJ.translation(), [0.0, side * TRACK_WIDTH / 2, WHEEL_RADIUS], atol=1e-12)
        (g,) = dut.GetCollisionGeometriesForBody(joint.child_body())
        shape = inspector.GetShape(g)
        assert isinstance(shape, Cylinder) and shape.radius() == WHEEL_RADIUS
        axis_in_wheel = inspector.GetPoseInFrame(g).rotation().matrix()[:, 2]
        np.testing.assert_allclose(np.abs(axis_in_wheel), [0, 1, 0], atol=1e-6)  # the cylinder's axis is the axle
        # Spin at 1 rad/s with the base still: the wheel's lowest point moves
        # backwards at r, so rolling without slip drives the base forward (+x).
        v = np.zeros(dut.num_velocities())
        v[joint.velocity_start()] = 1.0
        dut.SetVelocities(context, v)
        X_WW = dut.EvalBodyPoseInWorld(context, joint.child_body())
        p_contact_W = np.array([0.0, side * TRACK_WIDTH / 2, 0.0])
        V = dut.EvalBodySpatialVelocityInWorld(context, joint.child_body())
        v_contact = V.Shift(p_contact_W - X_WW.translation()).translational()
        np.testing.assert_allclose(v_contact, [-WHEEL_RADIUS, 0.0, 0.0], atol=1e-6)
    # Wheels and both casters stand on z = 0 (the base frame's plane).
    dut.SetVelocities(context, np.zeros(dut.num_velocities()))
    dut.SetPositions(context, default_configuration(dut, robot))
    for name in WHEEL_LINKS + ("caster_rear", "caster_front"):
        body = dut.GetBodyByName(name, robot)
        (g,) = dut.GetCollisionGeometriesForBody(body)
        X_WG = dut.EvalBodyPoseInWorld(context, body).multiply(inspector.GetPoseInFrame(g))
        assert -_support(inspector.GetShape(g), X_WG, np.array([0.0, 0.0, -1.0])) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("theta", [0.0, 0.7])
def test_footprint_radius_and_height_with_the_arm_folded(model, theta):
    _, dut, robot, inspector = model
    context = dut.CreateDefaultContext()
    dut.SetPositions(context, default_configuration(dut, robot, base_pose=(1.0, -2.0, theta)))
    angles = np.linspace(0.0, 2 * math.pi, 3600, endpoint=False)
    directions = np.column_stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)])
    radius, top = 0.0, 0.0
    for body in _robot_bodies(dut, robot):
        X_WB = dut.EvalBodyPoseInWorld(context, body)
        for g in dut.GetCollisionGeometriesForBody(body) + dut.GetVisualGeometriesForBody(body):
            X = X_WB.multiply(inspector.GetPoseInFrame(g))
            X = type(X)(X.rotation(), X.translation() - np.array([1.0, -2.0, 0.0]))  # about the base axis
            shape = inspector.GetShape(g)
            radius = max(radius, max(_support(shape, X, u) for u in directions))
            top = max(top, _support(shape, X, np.array([0.0, 0.0, 1.0])))
    assert radius == pytest.approx(FOOTPRINT_RADIUS, abs=1e-4) and FOOTPRINT_RADIUS == pytest.approx(0.447, abs=5e-4)
    assert ROBOT_HEIGHT - 0.01 < top <= ROBOT_HEIGHT


def test_folded_arm_is_within_limits_and_clear_of_the_robot(model):
    diagram, dut, robot, _ = model
    for name, angle in zip(ARM_JOINTS, FOLDED_ARM):
        joint = dut.GetJointByName(name, robot)
        assert joint.position_lower_limits()[0] < angle < joint.position_upper_limits()[0]
    assert not FOLDED_ARM.flags.writeable
    fresh, fresh_robot, _ = build_robot_diagram(scene_url=None)
    checker = make_collision_checker(diagram=fresh, robot=fresh_robot)
    rc = checker.CalcRobotClearance(default_configuration(checker.plant(), fresh_robot), 0.5)
    assert rc.size() > 0 and min(rc.distances()) > 0.06  # the 6 cm self-clearance of docs/robot.md


def test_urdf_uses_package_uris_only_and_loads_from_anywhere(tmp_path, monkeypatch):
    text = URDF.read_text()
    for uri in re.findall(r"""(?:filename|uri)\s*=\s*["']([^"']*)["']""", text):
        assert uri.startswith("package://"), uri
    assert "file://" not in text and "/work/" not in text
    monkeypatch.chdir(tmp_path)  # no relative-path luck
    plant = MultibodyPlant(0.0)
    scene_graph = SceneGraph()  # kept alive: the plant holds a pointer to it
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    parser = Parser(plant)
    assert not parser.package_map().Contains(PACKAGE_NAME)
    dut = add_ddr_arm(plant, parser=parser)
    assert parser.package_map().Contains(PACKAGE_NAME)
    assert Path(parser.package_map().GetPath(PACKAGE_NAME)) == URDF.parent
    # A second robot under another name; the helpers find each one's indices by name.
    other = add_ddr_arm(plant, parser=parser, model_name="ddr_arm_2")
    assert plant.GetModelInstanceName(other) == "ddr_arm_2" and plant.GetModelInstanceName(dut) == "ddr_arm"
    with pytest.raises(ValueError, match="model_name"):
        add_ddr_arm(plant, parser=parser, model_name="ddr_arm_2")
    other_plant = MultibodyPlant(0.0)
    with pytest.raises(ValueError, match="parser"):
        add_ddr_arm(plant, parser=Parser(other_plant))
    plant.Finalize()
    assert plant.num_positions() == 22 and plant.num_actuators() == 16
    assert arm_position_indices(plant, other).tolist() == list(range(16, 22))
    assert wheel_velocity_indices(plant, other).tolist() == [14, 15]
    with pytest.raises(ValueError, match="finalized"):
        add_ddr_arm(plant)


def test_default_configuration(model):
    _, dut, robot, _ = model
    q = default_configuration(dut, robot, base_pose=(3.0, 4.0, -1.0), arm=np.arange(6) * 0.1)
    assert q.shape == (11,)
    np.testing.assert_array_equal(q[base_position_indices(dut, robot)], [3.0, 4.0, -1.0])
    np.testing.assert_array_equal(q[wheel_position_indices(dut, robot)], [0.0, 0.0])
    np.testing.assert_array_equal(q[arm_position_indices(dut, robot)], np.arange(6) * 0.1)
    np.testing.assert_array_equal(default_configuration(dut, robot)[5:], FOLDED_ARM)
    with pytest.raises(ValueError, match="base_pose"):
        default_configuration(dut, robot, base_pose=(1.0, 2.0))
    with pytest.raises(ValueError, match="arm"):
        default_configuration(dut, robot, arm=[0.0, np.nan, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="no joint"):
        base_position_indices(dut, dut.world_body().model_instance())
    unfinalized = MultibodyPlant(0.0)
    with pytest.raises(ValueError, match="finalized"):
        default_configuration(unfinalized, add_ddr_arm(unfinalized))
