"""Low-level dynamics and trackers of the ddr_arm robot for the closed-loop simulation.

The plant (``urdf/ddr_arm.urdf``, :mod:`ptm_drake.systems.robot`) moves its base on a
planar joint, which by itself would let the base slide sideways. What makes
it a differential-drive robot (DDR) here is :class:`DdrTractionForces`, a
linear tyre model at the two wheel-ground contacts: the ground pushes back
against every slip of the contact point, longitudinal (the base moving
faster or slower than the wheel's rim) and lateral (the base sliding along
the axle). With stiff enough coefficients the base obeys the DDR kinematics

    xdot = v cos(theta), ydot = v sin(theta), thetadot = omega,
    v = r (phidot_r + phidot_l) / 2, omega = r (phidot_r - phidot_l) / L

up to a small slip (tests/test_ddr_drive.py measures it).

Control, from the lead's ``base_reference`` / ``arm_reference`` inward:

* :class:`DdrBaseController` (100 Hz): Kanayama et al. (1990) tracking law
  on the base pose, then inverse DDR kinematics to wheel speeds;
* the wheel speed servo and the arm's joint PD are the plant's own implicit
  PD controllers (:func:`configure_robot_plant`), solved inside SAP's
  convex step;
* :class:`ArmController`: gravity compensation (Drake's C++
  ``InverseDynamics``) plus the ``arm_torque_offset`` (the barrier penalty),
  fed forward to the arm actuators.

:func:`add_robot_control` adds and wires all of them. Per plant step the only
Python code that runs is :class:`DdrTractionForces`' output (a few dozen
float operations); everything else per step is C++.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import DiscreteContactSolver, MultibodyPlantConfig
from pydrake.multibody.tree import ModelInstanceIndex, PdControllerGains
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import (
    BasicVector,
    Diagram,
    DiagramBuilder,
    EventStatus,
    InputPort,
    LeafSystem,
    OutputPort,
)
from pydrake.systems.primitives import Adder, MatrixGain, Multiplexer, ZeroOrderHold

from ptm_drake.systems.robot import (
    ARM_ACTUATORS,
    ARM_JOINTS,
    BASE_LINK,
    TRACK_WIDTH,
    WHEEL_ACTUATORS,
    WHEEL_JOINTS,
    WHEEL_RADIUS,
    arm_velocity_indices,
    base_position_indices,
    base_velocity_indices,
    default_configuration,
    wheel_velocity_indices,
)

__all__ = [
    "DriveConfig",
    "configure_robot_plant",
    "DdrTractionForces",
    "DdrBaseController",
    "ArmController",
    "RobotControlPorts",
    "add_robot_control",
    "base_state_selector",
    "wheel_speeds",
]


@dataclass(frozen=True)
class DriveConfig:
    """Parameters of the robot's simulated dynamics and low-level control.

    Plant:

    * ``time_step`` (s): the discrete (SAP) plant's step. 2 ms: the
      closed-loop drive runs 10-14x faster than real time on one core
      (benchmarks/drive_rtf.py; 1 ms: about 6.5x) and tracks as well as at
      1 ms (2 m circle at 0.8 m/s: 3 mm, 2 mrad), as long as the explicit
      traction update is stable (see ``c_long`` and :class:`DdrTractionForces`).

    Traction (per drive wheel; :class:`DdrTractionForces`):

    * ``c_long`` (N per m/s): longitudinal slip coefficient. 300: a 1 m/s^2
      acceleration of the 29 kg robot slips each wheel by about 5 cm/s.
      Bounded by the explicit update's stability, c dt / m_eff < 1: the
      longitudinal m_eff is dominated by the wheel's spin inertia, 1.5 kg
      with the implicit servo's damping (dt Kd) at 2 ms, 0.5 kg (I / r^2)
      without; 300 gives c dt / m_eff of about 0.45 and 1.3 (stable, < 2,
      even while the servo saturates).
    * ``c_lat`` (N per m/s): lateral slip coefficient. 4000: the 9 N of
      centripetal force on a 2 m circle at 0.8 m/s costs about 1 mm/s of
      sideways slip (the lateral m_eff is the base's, ~20 kg).
    * ``mu``: wheel-ground friction coefficient; the traction force of a
      wheel is clipped to the friction circle mu N.
    * ``wheel_load_fraction``: share of the robot's weight on each drive
      wheel (N = fraction * m g); the two ball casters carry the rest.

    Wheels:

    * ``wheel_speed_limit`` (rad/s): the base controller scales both wheel
      speeds down together when one exceeds it (URDF limit: 25 rad/s).
    * ``wheel_kd`` (N m per rad/s): the velocity servo's gain (the plant's
      implicit PD with Kp = 0); torque saturates at the URDF effort, 20 N m.

    Base tracking (Kanayama et al. 1990; robot-frame errors e_x, e_y, e_th):
    v = v_r cos(e_th) + k_x e_x, omega = omega_r + v_r k_y e_y + |v_r| k_th sin(e_th)
    (the law for a reference driven backwards, v_r < 0, is the forward law of the base
    turned by pi: the heading term keeps its sign).

    * ``k_x`` (1/s), ``k_y`` (1/m^2), ``k_theta`` (1/m); k_theta = 2 sqrt(k_y)
      damps the lateral error critically (natural frequency v_r sqrt(k_y)).
    * ``base_control_period`` (s): the controller's update period.

    * ``gravity_compensation_period`` (s): how often the arm's gravity
      compensation is recomputed (and held in between; :class:`ArmController`).

    Arm (the plant's implicit joint PD, in :data:`~ptm_drake.systems.robot.ARM_JOINTS` order):

    * ``arm_kp`` (N m/rad), ``arm_kd`` (N m s/rad). Efforts saturate at the
      URDF limits (56, 56, 28, 12, 12, 12 N m).
    """

    time_step: float = 2e-3
    c_long: float = 300.0
    c_lat: float = 4000.0
    mu: float = 0.8
    wheel_load_fraction: float = 0.4
    wheel_speed_limit: float = 20.0
    wheel_kd: float = 5.0
    k_x: float = 4.0
    k_y: float = 16.0
    k_theta: float = 8.0
    base_control_period: float = 0.01
    gravity_compensation_period: float = 0.01
    arm_kp: tuple[float, ...] = (1500.0, 1500.0, 800.0, 200.0, 200.0, 100.0)
    arm_kd: tuple[float, ...] = (60.0, 60.0, 30.0, 6.0, 6.0, 3.0)

    def __post_init__(self):
        positive = (
            "time_step",
            "c_long",
            "c_lat",
            "mu",
            "wheel_speed_limit",
            "wheel_kd",
            "base_control_period",
            "gravity_compensation_period",
        )
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        for name in ("k_x", "k_y", "k_theta"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not 0 < self.wheel_load_fraction <= 0.5:
            raise ValueError(f"wheel_load_fraction must be in (0, 0.5], got {self.wheel_load_fraction!r}")
        for name in ("arm_kp", "arm_kd"):
            gains = getattr(self, name)
            if len(gains) != len(ARM_JOINTS) or not all(math.isfinite(g) and g >= 0 for g in gains):
                raise ValueError(f"{name} must be {len(ARM_JOINTS)} finite gains >= 0, got {gains!r}")
        for name in ("base_control_period", "gravity_compensation_period"):
            if getattr(self, name) < self.time_step:
                raise ValueError(f"{name} must be >= time_step")

    def plant_config(self) -> MultibodyPlantConfig:
        """A discrete SAP plant at :attr:`time_step` (for ``AddMultibodyPlant``), without sampled output ports.

        With sampled output ports (Drake's default) the plant's step is an
        unrestricted update, which the Simulator applies before the
        controllers' discrete updates at the same instant: a controller
        sampling at t would see the state of t + dt next to the reference of
        t, a bias of v dt in the position error (2 mm at 1 m/s). Unsampled,
        all updates at t see the same state, and the plant step is cheaper.
        """
        return MultibodyPlantConfig(
            time_step=self.time_step, discrete_contact_approximation="sap", use_sampled_output_ports=False
        )


def configure_robot_plant(plant, robot: ModelInstanceIndex, config: DriveConfig = DriveConfig()) -> None:
    """Give the robot's actuators their implicit PD gains; call before ``plant.Finalize()``.

    Wheel speed servo: the plant's PD with Kp = 0 and Kd = ``wheel_kd``
    (Drake allows a zero gain as long as not both are zero), driven by the
    desired wheel speeds on the plant's desired-state input. SAP solves the
    PD torque implicitly, at the end-of-step velocity, and clamps it to the
    actuator's effort limit, so a stiff servo costs no stability and no
    Python per step; an explicit servo would need Kd dt / I < 1 (wheel
    I = 0.005 kg m^2), i.e. Kd < 2.5 N m s/rad at 2 ms, and a LeafSystem
    evaluated every step. The implicit damping also adds dt Kd to the
    wheel's inertia, which is what lets the explicit traction be stiff
    (:class:`DdrTractionForces`). No desired wheel angle is needed (Kp = 0
    ignores qd).

    Arm: PD with ``arm_kp`` / ``arm_kd`` toward ``arm_reference``, also
    implicit; gravity compensation and the barrier torque are fed forward
    through the actuation input (:class:`ArmController`); SAP clamps
    PD + feed-forward to the URDF effort limits.

    The plant must be discrete with the SAP solver (PD controllers are a
    SAP feature), at ``config.time_step``.
    """
    if plant.is_finalized():
        raise ValueError("plant must not be finalized: configure_robot_plant sets actuator gains")
    if plant.time_step() <= 0:
        raise ValueError("plant must be discrete (time_step > 0): implicit PD control needs a discrete plant")
    if abs(plant.time_step() - config.time_step) > 1e-12:
        raise ValueError(f"plant time_step {plant.time_step()} differs from config.time_step {config.time_step}")
    if plant.get_discrete_contact_solver() != DiscreteContactSolver.kSap:
        raise ValueError("plant must use the SAP discrete solver (discrete_contact_approximation 'sap')")
    for name in WHEEL_ACTUATORS:
        plant.GetJointActuatorByName(name, robot).set_controller_gains(PdControllerGains(p=0.0, d=config.wheel_kd))
    for name, kp, kd in zip(ARM_ACTUATORS, config.arm_kp, config.arm_kd):
        plant.GetJointActuatorByName(name, robot).set_controller_gains(PdControllerGains(p=kp, d=kd))


def wheel_speeds(v: float, omega: float, *, limit: float) -> tuple[float, float]:
    """Inverse DDR kinematics: (phidot_l, phidot_r) in rad/s for body speed ``v`` (m/s) and turn rate ``omega`` (rad/s).

    phidot_l = (v - omega L / 2) / r, phidot_r = (v + omega L / 2) / r; when
    one exceeds ``limit`` both are scaled by the same factor, which keeps
    the path's curvature omega / v.
    """
    left = (v - 0.5 * omega * TRACK_WIDTH) / WHEEL_RADIUS
    right = (v + 0.5 * omega * TRACK_WIDTH) / WHEEL_RADIUS
    peak = max(abs(left), abs(right))
    if peak > limit:
        scale = limit / peak
        left, right = left * scale, right * scale
    return left, right


def base_state_selector(plant, robot: ModelInstanceIndex) -> np.ndarray:
    """The (6, nq + nv) matrix that picks (x, y, theta, xdot, ydot, thetadot) from the plant's state."""
    nq = plant.num_positions()
    rows = list(base_position_indices(plant, robot)) + [nq + int(i) for i in base_velocity_indices(plant, robot)]
    select = np.zeros((6, plant.num_multibody_states()))
    select[np.arange(6), rows] = 1.0
    return select


def _wheel_contact_points(plant, robot) -> list[tuple[float, float]]:
    """(x, y) in base_link of the ground contact below each wheel centre, (left, right)."""
    base = plant.GetBodyByName(BASE_LINK, robot)
    points = []
    for name in WHEEL_JOINTS:
        joint = plant.GetJointByName(name, robot)
        if joint.frame_on_parent().body().index() != base.index():
            raise ValueError(f"wheel joint {name!r} is not attached to {BASE_LINK!r}")
        p = joint.frame_on_parent().GetFixedPoseInBodyFrame().translation()
        points.append((float(p[0]), float(p[1])))
    return points


class DdrTractionForces(LeafSystem):
    """Wheel-ground traction of the two drive wheels (a linear tyre model with a friction circle).

    .. pydrake_system::

        name: DdrTractionForces
        input_ports:
        - plant_state
        output_ports:
        - generalized_force

    ``plant_state`` is the plant's full state (nq + nv); ``generalized_force``
    (nv) goes to the plant's applied generalized force input. Per wheel, at
    the contact point C below the wheel centre (base frame (0, +-L/2, 0)),
    with e_f, e_l the base's forward and lateral axes and v_C the material
    velocity of base_link at C (from the planar joint's xdot, ydot, thetadot):

        slip_long = v_C . e_f - r phidot,   slip_lat = v_C . e_l,
        F = -(c_long slip_long e_f + c_lat slip_lat e_l),  |F| <= mu N,

    with N = ``wheel_load_fraction`` m g. F acts on the base at C: on the
    planar joint (F_x, F_y, tau_z = ((p_C - p_base) x F)_z); its reaction on
    the wheel is the torque -r (F . e_f) about the axle (+y): the ground
    grips the rim at (0, 0, -r) from the wheel centre. So when a wheel spins
    faster than the base rolls (slip_long < 0), the base is pushed forward
    (F . e_f > 0) and the wheel braked (torque < 0).

    The force is explicit (computed from the state at the start of the
    step). The slips s respond to F = -C s through the Delassus operator
    W = J M_eff^-1 J^T, so one step maps s to (I - dt W C) s. The
    constructor computes the largest eigenvalue of dt W C twice, with the
    robot's mass matrix (arm folded):

    * :attr:`stability_ratio`: M_eff = M + dt (Kd + dt Kp), the inertia the
      plant's implicit PD servos add (the wheel servo turns the wheel's
      0.005 kg m^2 into 0.015 at 2 ms); must be < 1: the slip decays
      monotonically, without overshoot, in normal operation;
    * :attr:`saturated_stability_ratio`: M_eff = M, as if every servo were
      saturated at its effort limit (then its torque is constant and adds
      no inertia); must be < 2: the update stays stable (it may overshoot
      for the few steps a motor saturates).

    It raises ValueError otherwise. With the defaults (2 ms, c_long 300,
    c_lat 4000) the ratios are about 0.7 (the lateral mode) and 1.3 (the
    bare wheel's spin inertia, I / r^2 = 0.5 kg, dominates).

    Stateless: ``generalized_force`` is a function of ``plant_state`` alone
    (direct feedthrough; no algebraic loop, as a plant's state output does
    not depend on its inputs).
    """

    def __init__(self, *, plant, robot: ModelInstanceIndex, config: DriveConfig = DriveConfig()):
        super().__init__()
        if not plant.is_finalized():
            raise ValueError("plant must be finalized")
        self._nq, self._nv = plant.num_positions(), plant.num_velocities()
        qi = base_position_indices(plant, robot)
        vi = base_velocity_indices(plant, robot)
        self._i_theta = int(qi[2])
        self._i_xd, self._i_yd, self._i_wd = (self._nq + int(i) for i in vi)
        self._v_xd, self._v_yd, self._v_wd = (int(i) for i in vi)
        self._v_wheel = [int(i) for i in wheel_velocity_indices(plant, robot)]
        self._x_wheel = [self._nq + i for i in self._v_wheel]
        self._contacts = _wheel_contact_points(plant, robot)
        self._r = WHEEL_RADIUS
        self._c_long, self._c_lat = float(config.c_long), float(config.c_lat)
        g = float(np.linalg.norm(plant.gravity_field().gravity_vector()))
        mass = plant.CalcTotalMass(plant.CreateDefaultContext(), [robot])
        self.normal_force = config.wheel_load_fraction * mass * g
        """N of each drive wheel (N)."""
        self._f_max = config.mu * self.normal_force
        self.stability_ratio, self.saturated_stability_ratio = self._explicit_stability_ratios(plant, robot, config)
        """Largest eigenvalue of dt W C with the servos' implicit inertia (< 1), and without it (< 2)."""
        if not (self.stability_ratio < 1.0 and self.saturated_stability_ratio < 2.0):
            raise ValueError(
                f"traction coefficients too stiff for time_step {config.time_step}: dt W C has eigenvalue "
                f"{self.stability_ratio:.3f} (must be < 1) with the servos, {self.saturated_stability_ratio:.3f} "
                "(must be < 2) without; lower c_long / c_lat or the time step"
            )
        self._state = self.DeclareVectorInputPort("plant_state", self._nq + self._nv)
        self.DeclareVectorOutputPort("generalized_force", self._nv, self._calc_force,
                                     prerequisites_of_calc={self.input_port_ticket(self._state.get_index())})

    def _slip_jacobian(self, theta: float) -> np.ndarray:
        """J (4, nv): (slip_long_l, slip_lat_l, slip_long_r, slip_lat_r) = J v."""
        c, s = math.cos(theta), math.sin(theta)
        jac = np.zeros((4, self._nv))
        for k, ((cx, cy), vw) in enumerate(zip(self._contacts, self._v_wheel)):
            jac[2 * k, [self._v_xd, self._v_yd, self._v_wd, vw]] = (c, s, -cy, -self._r)
            jac[2 * k + 1, [self._v_xd, self._v_yd, self._v_wd]] = (-s, c, cx)
        return jac

    def _explicit_stability_ratios(self, plant, robot, config: DriveConfig) -> tuple[float, float]:
        dt = config.time_step
        context = plant.CreateDefaultContext()
        plant.SetPositions(context, default_configuration(plant, robot))
        mass_matrix = plant.CalcMassMatrix(context)
        servo = np.zeros(self._nv)  # implicit PD: dt (Kd + dt Kp) per actuated velocity
        servo[self._v_wheel] = dt * config.wheel_kd
        servo[arm_velocity_indices(plant, robot)] = dt * (np.array(config.arm_kd) + dt * np.array(config.arm_kp))
        jac = self._slip_jacobian(0.0)
        gains = np.sqrt(np.array([self._c_long, self._c_lat] * 2))
        ratios = []
        for inertia in (mass_matrix + np.diag(servo), mass_matrix):
            delassus = jac @ np.linalg.solve(inertia, jac.T)
            sym = dt * (gains[:, None] * delassus * gains[None, :])
            ratios.append(float(np.max(np.linalg.eigvalsh(0.5 * (sym + sym.T)))))
        return ratios[0], ratios[1]

    def _calc_force(self, context, output: BasicVector):
        # Python floats, not numpy scalars: this runs every plant step (about 5 us).
        x = self._state.Eval(context).tolist()
        theta = x[self._i_theta]
        c, s = math.cos(theta), math.sin(theta)
        xd, yd, wd = x[self._i_xd], x[self._i_yd], x[self._i_wd]
        u = c * xd + s * yd  # base origin velocity, base frame
        w = -s * xd + c * yd
        r, c_long, c_lat, f_max = self._r, self._c_long, self._c_lat, self._f_max
        force = output.get_mutable_value()
        force[:] = 0.0
        ff_sum = fl_sum = tau = 0.0
        for (cx, cy), iw, vw in zip(self._contacts, self._x_wheel, self._v_wheel):
            f_f = -c_long * (u - wd * cy - r * x[iw])
            f_l = -c_lat * (w + wd * cx)
            n2 = f_f * f_f + f_l * f_l
            if n2 > f_max * f_max:
                scale = f_max / math.sqrt(n2)
                f_f *= scale
                f_l *= scale
            ff_sum += f_f
            fl_sum += f_l
            tau += cx * f_l - cy * f_f
            force[vw] = -r * f_f
        force[self._v_xd] = c * ff_sum - s * fl_sum
        force[self._v_yd] = s * ff_sum + c * fl_sum
        force[self._v_wd] = tau


class DdrBaseController(LeafSystem):
    """Base pose tracking (Kanayama et al. 1990) and inverse DDR kinematics, at a fixed rate.

    .. pydrake_system::

        name: DdrBaseController
        input_ports:
        - base_reference
        - base_state
        output_ports:
        - wheel_velocity_command

    ``base_reference`` (5) is (x_r, y_r, theta_r, v_r, omega_r);
    ``base_state`` (6) is (x, y, theta, xdot, ydot, thetadot) in the world
    frame (:func:`base_state_selector`; only the pose is used);
    ``wheel_velocity_command`` (2) is (phidot_l, phidot_r) in rad/s.

    Every ``config.base_control_period`` seconds, with the errors in the
    robot frame, e_x = cos(th) dx + sin(th) dy, e_y = -sin(th) dx + cos(th) dy,
    e_th = wrap(theta_r - theta):

        v = v_r cos(e_th) + k_x e_x,  omega = omega_r + v_r k_y e_y + |v_r| k_th sin(e_th),

    then :func:`wheel_speeds` (limit ``wheel_speed_limit``). The command is
    discrete state (zero at start) held between updates, a real
    controller's zero-order hold: Python runs at 100 Hz, not at every plant
    step (500 Hz), and the output port is a C++ state port. (A
    feedthrough controller would run at every step and gain nothing: the
    10 ms hold costs less than 1 mm of tracking.)
    """

    def __init__(self, *, config: DriveConfig = DriveConfig()):
        super().__init__()
        self._config = config
        self._reference = self.DeclareVectorInputPort("base_reference", 5)
        self._base_state = self.DeclareVectorInputPort("base_state", 6)
        self._command = self.DeclareDiscreteState(2)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=config.base_control_period, offset_sec=0.0, update=self._update
        )
        self.DeclareStateOutputPort("wheel_velocity_command", self._command)

    def body_command(self, reference: np.ndarray, pose: np.ndarray) -> tuple[float, float]:
        """(v, omega) of the tracking law for ``reference`` (5) and base ``pose`` (x, y, theta)."""
        cfg = self._config
        x_r, y_r, th_r, v_r, w_r = (float(a) for a in reference)
        x, y, th = (float(a) for a in pose[:3])
        c, s = math.cos(th), math.sin(th)
        dx, dy = x_r - x, y_r - y
        e_x = c * dx + s * dy
        e_y = -s * dx + c * dy
        e_th = math.remainder(th_r - th, 2.0 * math.pi)
        v = v_r * math.cos(e_th) + cfg.k_x * e_x
        # Backwards (v_r < 0) the heading error is corrected the same way round: |v_r|.
        omega = w_r + v_r * cfg.k_y * e_y + abs(v_r) * cfg.k_theta * math.sin(e_th)
        return v, omega

    def _update(self, context, discrete_state):
        reference = self._reference.Eval(context)
        if not np.all(np.isfinite(reference)):
            raise ValueError(f"base_reference must be finite, got {reference}")
        v, omega = self.body_command(reference, self._base_state.Eval(context))
        left, right = wheel_speeds(v, omega, limit=self._config.wheel_speed_limit)
        discrete_state.get_mutable_vector(self._command).SetFromVector(np.array([left, right]))
        return EventStatus.Succeeded()


class ArmController(Diagram):
    """The arm's commands to the plant: the PD's desired state, gravity compensation and a torque offset.

    .. pydrake_system::

        name: ArmController
        input_ports:
        - arm_reference
        - plant_state
        - arm_torque_offset
        output_ports:
        - desired_state
        - actuation

    ``arm_reference`` (6, rad) and ``arm_torque_offset`` (6, N m) are in
    :data:`~ptm_drake.systems.robot.ARM_JOINTS` order; ``plant_state`` is the plant's
    full state. Both outputs are in the robot model instance's layout
    (actuators in JointActuatorIndex order), zero on the wheel motors:
    ``desired_state`` (2 nu: qd = ``arm_reference``, vd = 0) for the plant's
    desired-state input (summed with the wheels' part by
    :func:`add_robot_control`), ``actuation`` (nu: gravity compensation plus
    ``arm_torque_offset``, where the barrier penalty goes) for its actuation
    input.

    The PD itself is the plant's implicit PD (gains set by
    :func:`configure_robot_plant`), solved inside SAP's step: stable for any
    gains, no Python per step. Gravity compensation is Drake's
    ``InverseDynamics`` in kGravityCompensation mode on the whole plant
    (C++), sampled by a ``ZeroOrderHold`` every
    ``config.gravity_compensation_period`` (it costs about 35 us, a third of
    a plant step; the arm's gravity torques barely change in 10 ms; the
    hold starts at zero, so the plant step at t = 0 runs without it), with a
    ``MatrixGain`` picking the arm joints' entries. SAP adds
    the feed-forward to the PD torque and clamps the sum to the URDF effort
    limits (tests/test_ddr_drive.py checks the clamp). Everything inside is C++.
    """

    def __init__(self, *, plant, robot: ModelInstanceIndex, config: DriveConfig = DriveConfig()):
        super().__init__()
        if not plant.is_finalized():
            raise ValueError("plant must be finalized")
        actuators = list(plant.GetJointActuatorIndices(robot))
        nu, n_arm = len(actuators), len(ARM_JOINTS)
        arm_v = [int(i) for i in arm_velocity_indices(plant, robot)]
        gravity_to_actuation = np.zeros((nu, plant.num_velocities()))
        offset_to_actuation = np.zeros((nu, n_arm))
        reference_to_desired = np.zeros((2 * nu, n_arm))
        for k, index in enumerate(actuators):
            actuator = plant.get_joint_actuator(index)
            if actuator.name() in ARM_ACTUATORS:
                v = actuator.joint().velocity_start()
                gravity_to_actuation[k, v] = 1.0
                offset_to_actuation[k, arm_v.index(v)] = 1.0
                reference_to_desired[k, ARM_ACTUATORS.index(actuator.name())] = 1.0
        builder = DiagramBuilder()
        desired = builder.AddNamedSystem("arm_desired_state", MatrixGain(reference_to_desired))
        gravity = builder.AddNamedSystem(
            "gravity_compensation", InverseDynamics(plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation)
        )
        hold = builder.AddNamedSystem(
            "gravity_hold", ZeroOrderHold(config.gravity_compensation_period, plant.num_velocities())
        )
        mux = builder.AddNamedSystem("feedforward_mux", Multiplexer([plant.num_velocities(), n_arm]))
        gain = builder.AddNamedSystem(
            "to_actuation", MatrixGain(np.hstack([gravity_to_actuation, offset_to_actuation]))
        )
        builder.Connect(gravity.get_output_port(), hold.get_input_port())
        builder.Connect(hold.get_output_port(), mux.get_input_port(0))
        builder.Connect(mux.get_output_port(), gain.get_input_port())
        builder.ExportInput(desired.get_input_port(), "arm_reference")
        builder.ExportInput(gravity.get_input_port_estimated_state(), "plant_state")
        builder.ExportInput(mux.get_input_port(1), "arm_torque_offset")
        builder.ExportOutput(desired.get_output_port(), "desired_state")
        builder.ExportOutput(gain.get_output_port(), "actuation")
        builder.BuildInto(self)


@dataclass(frozen=True)
class RobotControlPorts:
    """Ports of the systems :func:`add_robot_control` added (for ``builder.Connect``).

    Inputs (left unconnected): ``base_reference`` (5: x, y, theta, v, omega),
    ``arm_reference`` (6 joint positions), ``arm_torque_offset`` (6, N m),
    ``wheel_torque_offset`` (2: left, right, N m; added to the wheel motors'
    actuation, on top of their speed servo).
    Outputs: ``base_state`` (6: x, y, theta, xdot, ydot, thetadot),
    ``wheel_velocity_command`` (2, rad/s), ``traction_force`` (plant nv).
    The added systems themselves: ``traction``, ``base_controller``, ``arm_controller``.
    """

    base_reference: InputPort
    arm_reference: InputPort
    arm_torque_offset: InputPort
    wheel_torque_offset: InputPort
    base_state: OutputPort
    wheel_velocity_command: OutputPort
    traction_force: OutputPort
    traction: DdrTractionForces
    base_controller: DdrBaseController
    arm_controller: ArmController


def _wheel_to_actuation(plant, actuators) -> np.ndarray:
    """(nu, 2): (left, right) wheel torques into the robot's actuation vector."""
    out = np.zeros((len(actuators), 2))
    for k, index in enumerate(actuators):
        name = plant.get_joint_actuator(index).name()
        if name in WHEEL_ACTUATORS:
            out[k, WHEEL_ACTUATORS.index(name)] = 1.0
    return out


def add_robot_control(
    builder: DiagramBuilder, *, plant, robot: ModelInstanceIndex, config: DriveConfig = DriveConfig()
) -> RobotControlPorts:
    """Add the robot's traction, base controller, wheel servo command and arm controller to ``builder``.

    ``plant`` (in ``builder``, finalized, configured with
    :func:`configure_robot_plant`) may hold other model instances and share
    its SceneGraph with other sources. Wires:

    * plant state -> :class:`DdrTractionForces` -> the plant's applied
      generalized force input (so nothing else may drive that port);
    * plant state -> ``base_state`` selector (MatrixGain) -> :class:`DdrBaseController`;
    * ``arm_reference``, plant state, ``arm_torque_offset`` -> :class:`ArmController`,
      plus ``wheel_torque_offset`` on the wheel motors (MatrixGain, Adder)
      -> the robot's actuation input, and its desired state (arm qd, vd = 0)
      + the wheel command as wheel vd (MatrixGain, Adder) -> the robot's
      desired-state input.

    Returns the ports the caller connects or reads (:class:`RobotControlPorts`).
    """
    if not plant.is_finalized():
        raise ValueError("plant must be finalized (call configure_robot_plant before Finalize)")
    if abs(plant.time_step() - config.time_step) > 1e-12:
        raise ValueError(f"plant time_step {plant.time_step()} differs from config.time_step {config.time_step}")
    for name in WHEEL_ACTUATORS + ARM_ACTUATORS:
        if not plant.GetJointActuatorByName(name, robot).has_controller():
            raise ValueError(f"actuator {name!r} has no PD gains: call configure_robot_plant before Finalize")
    state = plant.get_state_output_port()

    traction = builder.AddNamedSystem("ddr_traction", DdrTractionForces(plant=plant, robot=robot, config=config))
    builder.Connect(state, traction.get_input_port())
    builder.Connect(traction.get_output_port(), plant.get_applied_generalized_force_input_port())

    selector = builder.AddNamedSystem("base_state", MatrixGain(base_state_selector(plant, robot)))
    builder.Connect(state, selector.get_input_port())
    base = builder.AddNamedSystem("ddr_base_controller", DdrBaseController(config=config))
    builder.Connect(selector.get_output_port(), base.GetInputPort("base_state"))

    arm = builder.AddNamedSystem("arm_controller", ArmController(plant=plant, robot=robot, config=config))
    builder.Connect(state, arm.GetInputPort("plant_state"))
    actuators = list(plant.GetJointActuatorIndices(robot))
    nu = len(actuators)
    wheel_offset = builder.AddNamedSystem("wheel_torque_offset", MatrixGain(_wheel_to_actuation(plant, actuators)))
    actuation = builder.AddNamedSystem("robot_actuation", Adder(2, nu))
    builder.Connect(arm.GetOutputPort("actuation"), actuation.get_input_port(0))
    builder.Connect(wheel_offset.get_output_port(), actuation.get_input_port(1))
    builder.Connect(actuation.get_output_port(), plant.get_actuation_input_port(robot))

    wheel_to_desired = np.zeros((2 * nu, 2))
    for k, index in enumerate(actuators):
        name = plant.get_joint_actuator(index).name()
        if name in WHEEL_ACTUATORS:
            wheel_to_desired[nu + k, WHEEL_ACTUATORS.index(name)] = 1.0  # vd = wheel command (Kp = 0: qd unused)
    wheels = builder.AddNamedSystem("wheel_desired_state", MatrixGain(wheel_to_desired))
    desired = builder.AddNamedSystem("robot_desired_state", Adder(2, 2 * nu))
    builder.Connect(base.get_output_port(), wheels.get_input_port())
    builder.Connect(wheels.get_output_port(), desired.get_input_port(0))
    builder.Connect(arm.GetOutputPort("desired_state"), desired.get_input_port(1))
    builder.Connect(desired.get_output_port(), plant.get_desired_state_input_port(robot))

    return RobotControlPorts(
        base_reference=base.GetInputPort("base_reference"),
        arm_reference=arm.GetInputPort("arm_reference"),
        arm_torque_offset=arm.GetInputPort("arm_torque_offset"),
        wheel_torque_offset=wheel_offset.get_input_port(),
        base_state=selector.get_output_port(),
        wheel_velocity_command=base.get_output_port(),
        traction_force=traction.get_output_port(),
        traction=traction,
        base_controller=base,
        arm_controller=arm,
    )
