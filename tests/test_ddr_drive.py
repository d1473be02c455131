"""The robot's traction model, base tracker, wheel servo and arm controller (systems/ddr_drive.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.geometry import Box as DrakeBox
from pydrake.geometry import GeometryInstance, MakePhongIllustrationProperties, ProximityProperties
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, DiscreteContactApproximation, MultibodyPlant
from pydrake.multibody.tree import PrismaticJoint, SpatialInertia, UnitInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, VectorLogSink

from ptm_drake.systems.ddr_drive import (
    ArmController,
    DdrBaseController,
    DdrTractionForces,
    DriveConfig,
    add_robot_control,
    configure_robot_plant,
    wheel_speeds,
)
from ptm_drake.systems.robot import (
    ARM_ACTUATORS,
    ARM_JOINTS,
    FOLDED_ARM,
    TRACK_WIDTH,
    WHEEL_ACTUATORS,
    WHEEL_RADIUS,
    add_ddr_arm,
    arm_position_indices,
    arm_velocity_indices,
    base_position_indices,
    base_velocity_indices,
    default_configuration,
    wheel_velocity_indices,
)

CONFIG = DriveConfig()


def make_plant(config: DriveConfig = CONFIG, *, builder=None, extra_instances: bool = False):
    """A finalized, configured plant (in ``builder`` if given) and the robot's model instance."""
    if builder is None:
        plant = MultibodyPlant(config.time_step)
        plant.set_discrete_contact_approximation(DiscreteContactApproximation.kSap)
        scene_graph = None
    else:
        plant, scene_graph = AddMultibodyPlant(config.plant_config(), builder)
    if extra_instances:
        # A sliding crate in its own model instance, jointed before the robot (so
        # the robot's state indices do not start at 0), and an obstacle on the world body.
        other = plant.AddModelInstance("debris")
        inertia = SpatialInertia(2.0, np.zeros(3), UnitInertia.SolidBox(0.2, 0.2, 0.2))
        crate = plant.AddRigidBody("crate", other, inertia)
        plant.AddJoint(
            PrismaticJoint("crate_slide", plant.world_frame(), crate.body_frame(), [1.0, 0.0, 0.0])
        )
        plant.RegisterCollisionGeometry(
            plant.world_body(), RigidTransform([5.0, 5.0, 0.5]), DrakeBox(1, 1, 1), "wall", ProximityProperties()
        )
    robot = add_ddr_arm(plant)
    configure_robot_plant(plant, robot, config)
    plant.Finalize()
    return plant, robot, scene_graph


def plant_state(plant, robot, *, pose=(0.0, 0.0, 0.0), base_velocity=(0.0, 0.0, 0.0), wheel_rates=(0.0, 0.0)):
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, default_configuration(plant, robot, base_pose=pose))
    v = np.zeros(plant.num_velocities())
    v[base_velocity_indices(plant, robot)] = base_velocity
    v[wheel_velocity_indices(plant, robot)] = wheel_rates
    plant.SetVelocities(context, v)
    return plant.GetPositionsAndVelocities(context)


@pytest.fixture(scope="module")
def bare():
    return make_plant()


def traction(dut, x):
    context = dut.CreateDefaultContext()
    dut.get_input_port().FixValue(context, x)
    return np.asarray(dut.get_output_port().Eval(context))


# --------------------------------------------------------------------------- config


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="c_long"):
        DriveConfig(c_long=-1.0)
    with pytest.raises(ValueError, match="arm_kp"):
        DriveConfig(arm_kp=(1.0, 2.0))
    with pytest.raises(ValueError, match="base_control_period"):
        DriveConfig(time_step=0.01, base_control_period=0.001)


def test_configure_needs_a_discrete_sap_plant():
    plant = MultibodyPlant(0.0)
    robot = add_ddr_arm(plant)
    with pytest.raises(ValueError, match="discrete"):
        configure_robot_plant(plant, robot, CONFIG)


# --------------------------------------------------------------------------- traction


def test_sideways_motion_meets_a_restoring_lateral_force(bare):
    plant, robot, _ = bare
    dut = DdrTractionForces(plant=plant, robot=robot, config=CONFIG)
    bv = base_velocity_indices(plant, robot)
    # Heading +x, sliding +y at 1 mm/s: the lateral force pushes back along -y, no yaw torque.
    f = traction(dut, plant_state(plant, robot, base_velocity=(0.0, 1e-3, 0.0)))
    assert f[bv[1]] == pytest.approx(-2 * CONFIG.c_lat * 1e-3)
    assert f[bv[0]] == pytest.approx(0.0, abs=1e-9) and f[bv[2]] == pytest.approx(0.0, abs=1e-9)
    # Heading +y (theta = pi/2), world velocity -x is the base's +lateral: force along +x.
    f = traction(dut, plant_state(plant, robot, pose=(0, 0, math.pi / 2), base_velocity=(-1e-3, 0.0, 0.0)))
    assert f[bv[0]] == pytest.approx(2 * CONFIG.c_lat * 1e-3)
    assert f[bv[1]] == pytest.approx(0.0, abs=1e-9)


def test_spinning_wheels_push_a_still_base_forward_and_are_braked(bare):
    plant, robot, _ = bare
    dut = DdrTractionForces(plant=plant, robot=robot, config=CONFIG)
    bv, wv = base_velocity_indices(plant, robot), wheel_velocity_indices(plant, robot)
    rate = 0.2  # rad/s: rim speed 2 cm/s, inside the friction circle
    f = traction(dut, plant_state(plant, robot, wheel_rates=(rate, rate)))
    push = CONFIG.c_long * WHEEL_RADIUS * rate
    assert f[bv[0]] == pytest.approx(2 * push)
    assert f[bv[1]] == pytest.approx(0.0, abs=1e-9) and f[bv[2]] == pytest.approx(0.0, abs=1e-9)
    assert f[wv] == pytest.approx([-WHEEL_RADIUS * push] * 2)
    # The left wheel (y = +L/2) alone turns the base clockwise.
    f = traction(dut, plant_state(plant, robot, wheel_rates=(rate, 0.0)))
    assert f[bv[2]] == pytest.approx(-0.5 * TRACK_WIDTH * push)
    # A base rolling exactly with its wheels feels nothing.
    v = 0.7
    f = traction(dut, plant_state(plant, robot, base_velocity=(v, 0, 0), wheel_rates=(v / WHEEL_RADIUS,) * 2))
    assert np.abs(f).max() < 1e-9


def test_traction_is_clipped_to_the_friction_circle(bare):
    plant, robot, _ = bare
    dut = DdrTractionForces(plant=plant, robot=robot, config=CONFIG)
    bv = base_velocity_indices(plant, robot)
    f = traction(dut, plant_state(plant, robot, base_velocity=(0.0, 0.0, 0.0), wheel_rates=(30.0, 30.0)))
    mass = plant.CalcTotalMass(plant.CreateDefaultContext(), [robot])
    assert dut.normal_force == pytest.approx(CONFIG.wheel_load_fraction * mass * 9.81)
    assert f[bv[0]] == pytest.approx(2 * CONFIG.mu * dut.normal_force)


def test_traction_too_stiff_for_the_time_step_is_refused(bare):
    plant, robot, _ = bare
    assert DdrTractionForces(plant=plant, robot=robot, config=CONFIG).stability_ratio < 0.8
    with pytest.raises(ValueError, match="too stiff"):
        DdrTractionForces(plant=plant, robot=robot, config=DriveConfig(c_long=2000.0))


# --------------------------------------------------------------------------- controllers


def test_wheel_speeds_inverse_kinematics_and_limit():
    left, right = wheel_speeds(1.0, 2.0, limit=100.0)
    assert (left, right) == pytest.approx(((1.0 - 0.45) / 0.1, (1.0 + 0.45) / 0.1))
    left, right = wheel_speeds(3.0, 1.0, limit=20.0)  # right would be 32.25 rad/s
    assert right == pytest.approx(20.0)
    assert left / right == pytest.approx((3.0 - 0.225) / (3.0 + 0.225))  # same curvature


def test_base_controller_feeds_forward_and_corrects_errors():
    dut = DdrBaseController(config=CONFIG)
    context = dut.CreateDefaultContext()
    assert np.all(dut.get_output_port().Eval(context) == 0.0)

    def command(reference, state):
        dut.GetInputPort("base_reference").FixValue(context, reference)
        dut.GetInputPort("base_state").FixValue(context, state)
        return np.asarray(dut.EvalUniquePeriodicDiscreteUpdate(context).get_vector(0).value())

    on_track = command([1.0, 2.0, 0.5, 0.8, 0.4], [1.0, 2.0, 0.5, 0, 0, 0])
    assert on_track == pytest.approx(wheel_speeds(0.8, 0.4, limit=CONFIG.wheel_speed_limit))
    # Reference 10 cm ahead: both wheels faster. Reference to the left: turn left (right wheel faster).
    ahead = command([0.1, 0.0, 0.0, 0.8, 0.0], [0.0, 0.0, 0.0, 0, 0, 0])
    assert ahead == pytest.approx([(0.8 + CONFIG.k_x * 0.1) / WHEEL_RADIUS] * 2)
    left = command([0.0, 0.1, 0.0, 0.8, 0.0], [0.0, 0.0, 0.0, 0, 0, 0])
    assert left[1] > left[0]
    # Heading error wraps: theta_r = pi - 0.1 vs theta = -pi + 0.1 is a -0.2 rad error (turn right).
    wrapped = command([0.0, 0.0, math.pi - 0.1, 0.5, 0.0], [0.0, 0.0, -math.pi + 0.1, 0, 0, 0])
    assert wrapped[0] > wrapped[1]


def test_base_controller_tracks_a_reference_driven_backwards():
    """Backing (v_r < 0) along the x axis from a pose 0.1 m off the line and 0.2 rad off its
    heading: the unicycle under the tracking law comes onto the line, facing +x. (With v_r in
    the heading term, not |v_r|, the heading error grows while the base backs.)"""
    dut = DdrBaseController(config=CONFIG)
    x, y, th, dt = 0.0, 0.1, 0.2, 0.01
    for k in range(600):
        t = k * dt
        reference = np.array([-0.4 * t, 0.0, 0.0, -0.4, 0.0])
        v, omega = dut.body_command(reference, np.array([x, y, th]))
        x, y, th = x + v * math.cos(th) * dt, y + v * math.sin(th) * dt, th + omega * dt
    assert abs(y) < 0.01 and abs(th) < 0.01 and x == pytest.approx(-0.4 * 6.0, abs=0.02)


def test_arm_controller_compensates_gravity_and_adds_the_offset(bare):
    plant, robot, _ = bare
    dut = ArmController(plant=plant, robot=robot, config=CONFIG)
    context = dut.CreateDefaultContext()
    plant_context = plant.CreateDefaultContext()
    plant.SetPositions(plant_context, default_configuration(plant, robot))
    offset = np.array([1.0, -2.0, 3.0, -4.0, 5.0, -6.0])
    reference = np.array([0.1, -0.2, 0.3, -0.4, 0.5, -0.6])
    dut.GetInputPort("arm_reference").FixValue(context, reference)
    dut.GetInputPort("plant_state").FixValue(context, plant.GetPositionsAndVelocities(plant_context))
    dut.GetInputPort("arm_torque_offset").FixValue(context, offset)
    order = [plant.get_joint_actuator(i).name() for i in plant.GetJointActuatorIndices(robot)]
    # Gravity compensation is held between samples: zero until the first one.
    u0 = np.asarray(dut.GetOutputPort("actuation").Eval(context))
    assert [u0[order.index(name)] for name in ARM_ACTUATORS] == pytest.approx(offset)
    context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context))
    u = np.asarray(dut.GetOutputPort("actuation").Eval(context))
    desired = np.asarray(dut.GetOutputPort("desired_state").Eval(context))
    nu = plant.num_actuators(robot)
    assert desired.shape == (2 * nu,) and np.all(desired[nu:] == 0.0)
    gravity = -plant.CalcGravityGeneralizedForces(plant_context)  # torque that holds the arm still
    arm_v = arm_velocity_indices(plant, robot)
    for name, joint, k in zip(ARM_ACTUATORS, ARM_JOINTS, range(6)):
        actuator = plant.GetJointActuatorByName(name, robot)
        assert actuator.joint().name() == joint
        assert u[order.index(name)] == pytest.approx(gravity[arm_v[k]] + offset[k])
        assert desired[order.index(name)] == reference[k]
    assert abs(gravity[arm_v[1]]) > 1.0  # the shoulder really carries the arm
    for name in WHEEL_ACTUATORS:
        assert u[order.index(name)] == 0.0
        assert desired[order.index(name)] == 0.0


# --------------------------------------------------------------------------- closed loop


class AnalyticReference(LeafSystem):
    """base_reference(t) = fn(t) (5,)."""

    def __init__(self, fn):
        super().__init__()
        self._fn = fn
        self.DeclareVectorOutputPort("base_reference", 5, lambda c, out: out.SetFromVector(fn(c.get_time())))


def straight_line(t):
    return np.array([1.0 * t, 0.0, 0.0, 1.0, 0.0])


def circle(t, radius=2.0, speed=0.8):
    omega = speed / radius
    a = omega * t
    return np.array([radius * math.sin(a), radius * (1.0 - math.cos(a)), a, speed, omega])


def simulate(reference, duration, *, arm_reference=FOLDED_ARM, extra_instances=False, offset=np.zeros(6),
             wheel_offset=np.zeros(2)):
    builder = DiagramBuilder()
    plant, robot, scene_graph = make_plant(builder=builder, extra_instances=extra_instances)
    if extra_instances:
        source = scene_graph.RegisterSource("other_geometry")
        box = GeometryInstance(RigidTransform([-5.0, 0.0, 0.5]), DrakeBox(0.5, 0.5, 1.0), "pillar")
        box.set_illustration_properties(MakePhongIllustrationProperties([0.5, 0.5, 0.5, 1.0]))
        scene_graph.RegisterAnchoredGeometry(source, box)
    ports = add_robot_control(builder, plant=plant, robot=robot, config=CONFIG)
    sources = {
        ports.base_reference: AnalyticReference(reference),
        ports.arm_reference: ConstantVectorSource(np.array(arm_reference)),
        ports.arm_torque_offset: ConstantVectorSource(np.array(offset)),
        ports.wheel_torque_offset: ConstantVectorSource(np.array(wheel_offset, float)),
    }
    for port, source in sources.items():
        builder.Connect(builder.AddSystem(source).get_output_port(), port)
    state_log = builder.AddSystem(VectorLogSink(plant.num_multibody_states(), publish_period=CONFIG.time_step))
    builder.Connect(plant.get_state_output_port(), state_log.get_input_port())
    u_log = builder.AddSystem(VectorLogSink(plant.num_actuators(), publish_period=CONFIG.time_step))
    builder.Connect(plant.get_net_actuation_output_port(), u_log.get_input_port())
    base_log = builder.AddSystem(VectorLogSink(6, publish_period=0.01))
    builder.Connect(ports.base_state, base_log.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), robot, _robot_q(plant, robot))
    simulator.AdvanceTo(duration)
    x_log, u = state_log.FindLog(context), u_log.FindLog(context)
    return plant, robot, x_log.sample_times(), x_log.data().T, u.data().T, base_log.FindLog(context).data().T


def _robot_q(plant, robot):
    return plant.GetPositionsFromArray(robot, default_configuration(plant, robot))


def kinematics(plant, robot, x):
    """Per sample: pose (x, y, theta), body speed, lateral speed, yaw rate, wheel rates (l, r)."""
    nq = plant.num_positions()
    pose = x[:, base_position_indices(plant, robot)]
    xd, yd, wd = (x[:, nq + i] for i in base_velocity_indices(plant, robot))
    wheels = x[:, nq + wheel_velocity_indices(plant, robot)]
    th = pose[:, 2]
    forward = np.cos(th) * xd + np.sin(th) * yd
    lateral = -np.sin(th) * xd + np.cos(th) * yd
    return pose, forward, lateral, wd, wheels


@pytest.fixture(scope="module")
def line_run():
    return simulate(straight_line, 4.0)


@pytest.fixture(scope="module")
def circle_run():
    return simulate(circle, 6.0)


def check_tracking(run, reference, *, settle, tolerance):
    plant, robot, t, x, _, _ = run
    pose, *_ = kinematics(plant, robot, x)
    ref = np.array([reference(s) for s in t])
    error = np.hypot(pose[:, 0] - ref[:, 0], pose[:, 1] - ref[:, 1])
    assert error[0] == 0.0 and error[t > 0.3].max() > 0.01  # it really starts from rest behind the reference
    assert error[t > settle].max() < tolerance
    heading = np.abs(np.remainder(ref[:, 2] - pose[:, 2] + math.pi, 2 * math.pi) - math.pi)
    assert heading[t > settle].max() < 0.01


def test_wheel_torque_offset_reaches_the_wheel_motors_and_the_tracker_resists_it():
    # Holding the origin, a forward wheel torque offset of 1 N m per wheel is met by the speed
    # servo (Kd 5 N m s/rad) and the pose tracker (k_x 4/s): the base settles r tau / (Kd k_x) = 5 mm
    # ahead; the net wheel actuation carries the offset's sign while it moves.
    hold = lambda t: np.zeros(5)  # noqa: E731
    ends = {}
    for tau in (1.0, -1.0):
        plant, robot, t, x, u, _ = simulate(hold, 1.5, wheel_offset=(tau, tau))
        pose, *_ = kinematics(plant, robot, x)
        ends[tau] = pose[-1]
    assert ends[1.0][0] == pytest.approx(0.005, abs=0.002) and ends[-1.0][0] == pytest.approx(-0.005, abs=0.002)
    assert abs(ends[1.0][1]) < 1e-4 and abs(ends[1.0][2]) < 1e-3
    # Opposite torques turn the base (right wheel forward: counter-clockwise).
    plant, robot, t, x, u, _ = simulate(hold, 1.5, wheel_offset=(-1.0, 1.0))
    pose, *_ = kinematics(plant, robot, x)
    assert pose[-1][2] > 0.005 and abs(pose[-1][0]) < 1e-3


def test_tracks_a_straight_line_at_1_m_per_s(line_run):
    # Measured (2 ms step): 0.5 mm after the transient (8 cm behind at the peak of the start).
    check_tracking(line_run, straight_line, settle=1.5, tolerance=0.01)


def test_tracks_a_2_m_circle_at_0_8_m_per_s(circle_run):
    # Measured (2 ms step): 3.8 mm after 1 s, 3.1 mm after 3 s; heading error 2 mrad.
    check_tracking(circle_run, circle, settle=1.5, tolerance=0.02)


def test_ddr_kinematics_hold_up_to_a_small_slip(circle_run):
    plant, robot, t, x, _, _ = circle_run
    _, forward, lateral, yaw_rate, wheels = kinematics(plant, robot, x)
    # Velocity aligned with heading: lateral slip measured 2.5 mm/s at most (1.2 mm/s in the steady turn).
    assert np.abs(lateral).max() < 5e-3
    assert np.abs(forward[t > 1.5] - 0.8).max() < 0.01
    settled = t > 1.5
    v_wheels = WHEEL_RADIUS * wheels.mean(axis=1)
    omega_wheels = WHEEL_RADIUS * (wheels[:, 1] - wheels[:, 0]) / TRACK_WIDTH
    # Longitudinal slip after the transient: |v - v_wheels| measured 0.85 mm/s; |omega - omega_wheels|
    # 0.03 rad/s: the centripetal force acts at the axle, 9 cm ahead of the centre of mass, and the
    # differential wheel forces that cancel its yaw moment slip each wheel by ~6 mm/s.
    assert np.abs(forward - v_wheels)[settled].max() < 5e-3
    assert np.abs(yaw_rate - omega_wheels)[settled].max() < 0.05


def test_arm_holds_its_pose_and_wheel_torques_stay_bounded(line_run, circle_run):
    for plant, robot, t, x, u, _ in (line_run, circle_run):
        arm_error = np.abs(x[:, arm_position_indices(plant, robot)] - FOLDED_ARM)
        assert arm_error.max() < 0.02  # measured 2.6 mrad while the base accelerates from rest
        wheel_u = u[:, [plant.GetJointActuatorByName(n, robot).input_start() for n in WHEEL_ACTUATORS]]
        assert np.abs(wheel_u).max() <= 20.0 + 1e-9
        assert np.abs(wheel_u).max() > 5.0  # the start from rest loads the motors (measured 14.9 N m peak)


def test_base_state_output_matches_the_plant(line_run):
    plant, robot, t, x, _, base = line_run
    nq = plant.num_positions()
    assert base.shape[1] == 6
    last = x[-1]
    expected = np.r_[last[base_position_indices(plant, robot)], last[nq + base_velocity_indices(plant, robot)]]
    assert base[-1] == pytest.approx(expected, abs=1e-9)


def test_efforts_saturate_at_the_urdf_limits():
    # Arm reference far from the start: PD + feed-forward saturate; SAP clamps to the effort limits.
    far = np.array([2.0, 1.5, -2.0, 2.0, 2.0, 2.0])
    plant, robot, t, x, u, _ = simulate(lambda s: np.zeros(5), 0.05, arm_reference=far, offset=np.full(6, 100.0))
    for name in ARM_ACTUATORS:
        actuator = plant.GetJointActuatorByName(name, robot)
        column = np.abs(u[:, actuator.input_start()])
        assert column.max() == pytest.approx(actuator.effort_limit())


def test_works_beside_other_model_instances_and_geometry_sources():
    plant, robot, t, x, _, _ = simulate(straight_line, 2.0, extra_instances=True)
    assert base_position_indices(plant, robot)[0] != 0  # the crate's slide comes first
    pose, *_ = kinematics(plant, robot, x)
    assert abs(pose[-1, 0] - 2.0) < 0.01 and abs(pose[-1, 1]) < 1e-3
