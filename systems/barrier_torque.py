"""The paper's complex-obstacle penalty as joint torques on the real arm.

:class:`BarrierPenaltyTorque` evaluates the high-dimensional complex obstacle
function ch_q (``ptm_drake.barrier``; paper, "Complex barrier function") for
the arm of the ddr_arm robot among workspace obstacles, from Drake
signed-distance queries, and outputs the penalty as arm torques to be added
to the arm's actuation. The reading is written out in ``docs/barrier.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.tree import BodyIndex, JacobianWrtVariable, ModelInstanceIndex
from pydrake.systems.framework import EventStatus, LeafSystem, ValueProducer

from ptm_drake.systems.collision import bounding_radius
from ptm_drake.systems.robot import (ARM_ACTUATORS, ARM_JOINTS, TRACK_WIDTH, WHEEL_RADIUS, base_position_indices,
                                     base_velocity_indices)

__all__ = ["BarrierPenaltyTorque", "wheel_torques"]


class _Scratch:
    """Per-Context scratch of :class:`BarrierPenaltyTorque` (a cache entry with no prerequisites).

    ``plant_context``: the plant context the Jacobians are computed in (its
    positions are overwritten from ``plant_state`` on every evaluation);
    ``rows``: GeometryId -> -1 (obstacle), -2 (robot geometry the penalty
    ignores) or the row of a counted arm geometry in ``bodies`` (its body),
    ``R_BG`` and ``p_BG`` (its pose in the body frame), filled on first sight
    from the Context's SceneGraph inspector; ``radius``: GeometryId ->
    bounding radius. Nothing in it is state: every entry is a pure function
    of the geometry, fixed once SceneGraph has it.
    """

    __slots__ = ("plant_context", "rows", "bodies", "R_BG", "p_BG", "radius")

    def __init__(self, plant_context):
        self.plant_context = plant_context
        self.rows: dict = {}
        self.bodies: list = []
        self.R_BG = np.zeros((0, 3, 3))
        self.p_BG = np.zeros((0, 3))
        self.radius: dict = {}


class BarrierPenaltyTorque(LeafSystem):
    """Arm torques from the paper's complex obstacle function, pulled back to joint space.

    .. pydrake_system::

        name: BarrierPenaltyTorque
        input_ports:
        - plant_state
        - geometry_query
        output_ports:
        - arm_torque
        - base_force
        - wheel_torque

    ``plant_state`` is the plant's full state (``plant.get_state_output_port()``,
    size nq + nv); ``geometry_query`` is ``scene_graph.get_query_output_port()``;
    ``arm_torque`` (size 6) is in the order of the arm actuators
    ``shoulder_pan_motor`` .. ``wrist_3_motor`` and is meant to be *added* to
    the arm's actuation. ``base_force`` (size 3) is the same penalty's
    generalised force on the planar joint's velocities (xdot, ydot in the
    world, thetadot): (F_x, F_y) in N and the moment M_z about the base
    origin in N m. ``wheel_torque`` (size 2, left, right, N m) is what the
    DDR's wheels can do of it: tau = G(theta)^T base_force with G the
    rolling map (xdot, ydot, thetadot) = G (phidot_l, phidot_r), i.e.
    tau_l,r = r/2 F_f -+ (r/L) M_z with F_f = F_x cos(theta) + F_y sin(theta);
    the lateral part of the force is absorbed by the non-holonomic
    constraint (docs/barrier.md, "The base"). It is meant to be *added* to
    the wheel actuation.

    **Reading.** The paper's ch_q(q) = sum_i (d^2 - |q - q_i|^2) / d^2 (each
    term clipped at 0) is pulled back into joint space through the forward
    kinematics. Every pair (counted arm geometry R, obstacle geometry O) with
    signed distance phi < d_safe is one term: with p_R(q) the witness point
    on R, n the unit normal out of O towards R, and rho = d - d_safe, a
    virtual obstacle point q_i = p_R - (rho + phi) n lies rho behind O's
    witness point, so |p_R - q_i| = rho + phi and the term is
    c(phi) = (d^2 - (rho + phi)^2) / d^2 (``complex_obstacle_value(p_R, [q_i], d)``,
    written out here for speed; d is ``influence_distance``): 0 at
    the edge of the extended area O' (phi = d_safe), growing as the arm gets
    closer, 1 - rho^2/d^2 at contact and 1 at phi = -rho. Deeper penetration
    is clamped at phi = -rho, so a term never exceeds 1.

    The penalty of the paper is P = P^k ch I: a magnitude P^k times the
    function. We give each term that magnitude and the direction of
    -grad ch (away from q_i, i.e. along n): the workspace force on the arm
    at p_R is F = P^k c(phi) n, mapped to joint space with the translational
    Jacobian J of p_R with respect to v restricted to the arm's velocities:

        arm_torque = sum over pairs of J_arm^T F = -dU/dq_arm,
        U(q) = P^k * sum over pairs of the integral of c(s) ds from phi(q) to d_safe,

    since grad_q phi = J^T n: a conservative (potential) generalised force.

    On the left-hand side of M qdd + C qd + G + h + P = tau it is -arm_torque;
    added to the actuation it pushes the arm out of the extended area. It is
    continuous (0 at phi = d_safe), grows monotonically as phi falls and is
    bounded by P^k per pair (N; the torque by P^k times the lever arm). We do
    not use P^k grad c itself (as ``ptm_drake.barrier.barrier_penalty`` does
    in q coordinates): its magnitude 2 P^k (rho + phi) / d^2 jumps to
    2 P^k / d at the edge of O' and *falls* as the arm gets closer.

    Pairs: the counted bodies (default: every body of ``robot``, the base and
    the arm: the paper's P(ch(q)) on all the degrees of freedom its dynamics
    have) are the ones the penalty acts on; a geometry on any body of
    ``robot`` is part of the robot, so robot-robot pairs (and pairs of
    uncounted robot bodies with obstacles) are ignored; everything else in the scene graph with a
    proximity role (the world body, other model instances, other geometry
    sources such as the dynamic obstacles) is an obstacle. Collision filters
    apply. Drake computes the pairs with
    ``ComputeSignedDistancePairwiseClosestPoints(max_distance=d_safe)``, so
    every geometry pair within d_safe anywhere in the scene must be a
    supported shape pair (a HalfSpace ground against non-spheres is not; use
    a box floor). A touching pair (phi = 0) whose normal Drake reports as NaN
    is skipped for that evaluation.

    **Timing.** ``period = 0`` (default): the output is computed from the
    inputs whenever it is evaluated (direct feedthrough, no state; a discrete
    plant evaluates it once per step; no algebraic loop, as neither input
    depends on the actuation). ``period > 0``: the torque is sampled every
    ``period`` s (and at initialization) into discrete state and held
    (zero-order hold, no feedthrough); cheaper, but the delay feeds energy
    into the arm when the penalty is stiff (docs/barrier.md has figures).

    Caches (no state lives in them), per Context in a scratch cache entry
    (no prerequisites): a plant context for the Jacobians, whose positions
    are overwritten from ``plant_state`` on every evaluation, and a memo of
    each geometry's body and pose in the body frame (fixed once SceneGraph
    has the geometry). So one instance serves several Contexts at once;
    one Context is not to be evaluated from several threads at once.

    Args:
        plant: the finalized MultibodyPlant, registered with the SceneGraph
            whose query port feeds ``geometry_query``.
        robot: the ddr_arm model instance (its arm actuators
            ``shoulder_pan_motor`` .. ``wrist_3_motor`` give the output order).
        safe_distance: d_safe (m) > 0; pairs closer than this are penalised.
        gain: P^k (N) >= 0, the force of one term at value 1.
        influence_distance: the paper's d (m) > d_safe, the radius of each
            term's ball about its virtual point; rho = d - d_safe is how far
            behind the obstacle surface the point lies. Default 2 d_safe.
        period: 0 for direct feedthrough, else the zero-order-hold period (s).
        bodies: names of the robot's bodies the penalty acts on; default every
            body of ``robot`` (chassis, wheels, casters and arm). A pair on a
            body no arm joint moves gives no arm torque, only base force.
        filtered_obstacle_ids: obstacle geometries that collision filters hide
            from the scene-wide pairwise query (e.g. the moving obstacles of
            ``ptm_drake.systems.scene.DynamicObstacleGeometry``, filtered from contact);
            they are queried pair by pair against the counted geometries,
            after a bounding-ball cull.
    """

    def __init__(
        self,
        *,
        plant,
        robot: ModelInstanceIndex,
        safe_distance: float,
        gain: float,
        influence_distance: float | None = None,
        period: float = 0.0,
        bodies: Sequence[str] | None = None,
        filtered_obstacle_ids: Sequence = (),
    ):
        super().__init__()
        if not plant.is_finalized():
            raise ValueError("plant must be finalized")
        if not plant.geometry_source_is_registered():
            raise ValueError("plant must be registered with a SceneGraph (geometry source)")
        if not isinstance(robot, ModelInstanceIndex) or not 0 <= int(robot) < plant.num_model_instances():
            raise ValueError(f"robot must be a model instance of plant, got {robot!r}")
        if not (math.isfinite(safe_distance) and safe_distance > 0):
            raise ValueError(f"safe_distance must be finite and > 0, got {safe_distance!r}")
        if not (math.isfinite(gain) and gain >= 0):
            raise ValueError(f"gain must be finite and >= 0, got {gain!r}")
        if influence_distance is None:
            influence_distance = 2.0 * safe_distance
        if not (math.isfinite(influence_distance) and influence_distance > safe_distance):
            raise ValueError(
                f"influence_distance must be finite and > safe_distance ({safe_distance}), got {influence_distance!r}"
            )
        if not (math.isfinite(period) and period >= 0):
            raise ValueError(f"period must be finite and >= 0 (0: direct feedthrough), got {period!r}")

        self._plant = plant
        self._d_safe = float(safe_distance)
        self._gain = float(gain)
        self._d = float(influence_distance)
        self._rho = self._d - self._d_safe

        # Output order: the arm actuators; each drives one arm joint's velocity.
        self._arm_v = []
        for actuator_name, joint_name in zip(ARM_ACTUATORS, ARM_JOINTS):
            if not plant.HasJointActuatorNamed(actuator_name, robot):
                raise ValueError(f"robot has no actuator {actuator_name!r}")
            joint = plant.GetJointActuatorByName(actuator_name, robot).joint()
            if joint.name() != joint_name or joint.num_velocities() != 1:
                raise ValueError(f"actuator {actuator_name!r} must drive the 1-dof joint {joint_name!r}")
            self._arm_v.append(joint.velocity_start())
        self._arm_v = np.asarray(self._arm_v, dtype=np.int64)

        robot_bodies = [plant.get_body(b) for b in plant.GetBodyIndices(robot)]
        if bodies is None:
            counted = {int(body.index()) for body in robot_bodies}
        elif isinstance(bodies, str):
            raise ValueError(f"bodies must be a sequence of body names, not the string {bodies!r}")
        else:
            counted = set()
            for name in bodies:
                if not plant.HasBodyNamed(name, robot):
                    raise ValueError(f"bodies: robot has no body {name!r}")
                counted.add(int(plant.GetBodyByName(name, robot).index()))
            if not counted:
                raise ValueError("bodies must name at least one body of robot, got none")
        # Frame id of every robot body -> the body if it is counted, else None.
        self._robot_frames = {}
        for body in robot_bodies:
            frame_id = plant.GetBodyFrameIdIfExists(body.index())
            if frame_id is not None:
                self._robot_frames[frame_id] = body if int(body.index()) in counted else None
        self._counted_names = tuple(plant.get_body(BodyIndex(b)).name() for b in sorted(counted))

        # Obstacles that collision filters hide from the pairwise query (the moving obstacles of
        # ptm_drake.systems.scene.DynamicObstacleGeometry): asked pair by pair, which ignores filters.
        self._filtered = tuple(filtered_obstacle_ids)
        self._counted_ids = tuple(g for body in robot_bodies if int(body.index()) in counted
                                  for g in plant.GetCollisionGeometriesForBody(body))
        # The planar joint: its (x, y, theta) position and velocity indices.
        self._base_q = base_position_indices(plant, robot)
        self._base_v = base_velocity_indices(plant, robot)
        self._nq = plant.num_positions()
        self._world = plant.world_frame()

        nx = plant.num_positions() + plant.num_velocities()
        self._state = self.DeclareVectorInputPort("plant_state", nx)
        self._query = self.DeclareAbstractInputPort("geometry_query", plant.get_geometry_query_input_port().Allocate())
        self._scratch = self.DeclareCacheEntry(
            "scratch: plant context for the Jacobians, geometry memo",
            ValueProducer(allocate=lambda: AbstractValue.Make(_Scratch(plant.CreateDefaultContext())),
                          calc=lambda context, value: None),
            prerequisites_of_calc={self.nothing_ticket()},
        )
        self._period = float(period)
        sizes = {"arm_torque": len(self._arm_v), "base_force": 3, "wheel_torque": 2}
        if self._period > 0:
            # One discrete group per output, all sampled by the same events.
            self._held = {name: self.DeclareDiscreteState(n) for name, n in sizes.items()}
            self.DeclarePeriodicDiscreteUpdateEvent(period_sec=self._period, offset_sec=0.0, update=self._sample)
            self.DeclareInitializationDiscreteUpdateEvent(update=self._sample)
            for name, group in self._held.items():
                self.DeclareStateOutputPort(name, group)
        else:
            self._held = None
            inputs = {self.input_port_ticket(self._state.get_index()), self.input_port_ticket(self._query.get_index())}
            # The three outputs share one evaluation of the penalty per input change.
            self._penalty_cache = self.DeclareCacheEntry(
                "penalty: arm torque, base force, wheel torque",
                ValueProducer(allocate=lambda: AbstractValue.Make(None),
                              calc=lambda context, value: value.set_value(self.Penalty(context))),
                prerequisites_of_calc=inputs)
            for k, (name, n) in enumerate(sizes.items()):
                self.DeclareVectorOutputPort(
                    name, n, lambda context, output, k=k: output.SetFromVector(self._penalty_cache.Eval(context)[k]),
                    prerequisites_of_calc={self._penalty_cache.ticket()})

    @property
    def counted_bodies(self) -> tuple[str, ...]:
        """Names of the robot bodies whose geometries the penalty acts on."""
        return self._counted_names

    def ArmTorque(self, context) -> np.ndarray:
        """The penalty torque (6,) for the current inputs (not the held value)."""
        return self.Penalty(context)[0]

    def Penalty(self, context) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(arm_torque (6,), base_force (3,), wheel_torque (2,)) for the current inputs (not held)."""
        x = np.asarray(self._state.Eval(context))
        tau = self._generalized_force(x, self._query.Eval(context), self._scratch.Eval(context))
        base = tau[self._base_v]
        return tau[self._arm_v], base, wheel_torques(base, float(x[self._base_q[2]]))

    def _geometry(self, scratch: _Scratch, inspector, geometry_id):
        """-1 for an obstacle, -2 for a robot geometry the penalty ignores, else the row of a
        counted arm geometry in the scratch's memo arrays; memoized per id."""
        row = scratch.rows.get(geometry_id)
        if row is None:
            frame_id = inspector.GetFrameId(geometry_id)
            if frame_id not in self._robot_frames:
                row = -1
            elif self._robot_frames[frame_id] is None:
                row = -2
            else:
                X_BG = inspector.GetPoseInFrame(geometry_id)
                row = len(scratch.bodies)
                scratch.bodies.append(self._robot_frames[frame_id])
                scratch.R_BG = np.concatenate([scratch.R_BG, X_BG.rotation().matrix()[None]])
                scratch.p_BG = np.concatenate([scratch.p_BG, X_BG.translation()[None]])
            scratch.rows[geometry_id] = row
        return row

    def _generalized_force(self, x: np.ndarray, query, scratch: _Scratch) -> np.ndarray:
        """The penalty's generalised force (nv,): sum over pairs of J^T F (docs/barrier.md)."""
        out = np.zeros(self._plant.num_velocities())
        if self._gain == 0.0:
            return out
        inspector = query.inspector()

        def geometry(inspector, geometry_id):
            return self._geometry(scratch, inspector, geometry_id)

        # Active (arm geometry, obstacle) pairs: the arm geometry's row, the witness point on it
        # (geometry frame), the normal out of the obstacle (world frame) and the signed distance.
        rows, points, normals, phis = [], [], [], []
        try:
            pairs = query.ComputeSignedDistancePairwiseClosestPoints(max_distance=self._d_safe)
        except RuntimeError as error:
            raise RuntimeError(
                f"BarrierPenaltyTorque: the signed-distance query over the scene failed ({error}); every geometry "
                f"pair within safe_distance must be a supported shape pair (e.g. a Box floor, not a HalfSpace)"
            ) from error
        if self._filtered:
            pairs = list(pairs) + self._filtered_pairs(query, inspector, scratch.radius)
        for pair in pairs:
            phi = pair.distance
            if not phi < self._d_safe:
                continue
            row_a, row_b = geometry(inspector, pair.id_A), geometry(inspector, pair.id_B)
            if row_a >= 0 and row_b == -1:
                rows.append(row_a)
                points.append(pair.p_ACa)
                normals.append(pair.nhat_BA_W)
            elif row_b >= 0 and row_a == -1:
                rows.append(row_b)
                points.append(pair.p_BCb)
                normals.append(-pair.nhat_BA_W)
            else:
                continue  # self pair, obstacle-obstacle, or a robot body the penalty ignores
            phis.append(phi)
        if not rows:
            return out
        rows, normals, phis = np.asarray(rows), np.asarray(normals), np.asarray(phis)
        ok = np.isfinite(normals).all(axis=1)  # Drake gives NaN normals for some touching pairs
        # The paper's term for each pair: c = (d^2 - |p_R - q_i|^2) / d^2 with the virtual
        # obstacle point q_i = p_R - (rho + phi) n, phi clamped at -rho (docs/barrier.md).
        distance = self._rho + np.maximum(phis, -self._rho)
        value = np.clip((self._d**2 - distance**2) / self._d**2, 0.0, None)
        ok &= value > 0.0
        if not ok.any():
            return out
        rows, normals, value = rows[ok], normals[ok], value[ok]
        points = np.asarray(points)[ok]
        p_BC = np.einsum("kij,kj->ki", scratch.R_BG[rows], points) + scratch.p_BG[rows]
        forces = (self._gain * value)[:, None] * normals  # (k, 3), world frame
        plant_context = scratch.plant_context
        self._plant.SetPositions(plant_context, x[: self._nq])
        tau = out
        bodies = np.array([int(scratch.bodies[r].index()) for r in rows])
        for body_index in np.unique(bodies):
            mine = bodies == body_index
            body = self._plant.get_body(BodyIndex(int(body_index)))
            J = self._plant.CalcJacobianTranslationalVelocity(
                plant_context, JacobianWrtVariable.kV, body.body_frame(), p_BC[mine].T, self._world, self._world
            )  # (3k, nv), point-major rows
            tau += J.T @ forces[mine].ravel()
        return tau

    def _filtered_pairs(self, query, inspector, radius: dict) -> list:
        """Signed-distance pairs (counted geometry, filtered obstacle) that may be within d_safe
        (``radius``: the bounding-radius memo), obstacle by obstacle, each one's geometries in
        order. The bounding-ball test is one array operation (it was a Python loop over every
        pair: 13 % of a paper-200 closed-loop run's wall time)."""
        for g in (*self._counted_ids, *self._filtered):
            if g not in radius:
                radius[g] = bounding_radius(inspector.GetShape(g))
        p_g = np.array([query.GetPoseInWorld(g).translation() for g in self._counted_ids]).reshape(-1, 3)
        p_o = np.array([query.GetPoseInWorld(o).translation() for o in self._filtered]).reshape(-1, 3)
        r_g = np.array([radius[g] for g in self._counted_ids])
        r_o = np.array([radius[o] for o in self._filtered])
        # Bounding balls farther apart than d_safe: the pair cannot be active.
        apart = np.linalg.norm(p_o[:, None, :] - p_g[None, :, :], axis=-1) - r_o[:, None] - r_g[None, :]
        near_o, near_g = np.nonzero(apart < self._d_safe)
        return [query.ComputeSignedDistancePairClosestPoints(self._counted_ids[g], self._filtered[o])
                for o, g in zip(near_o.tolist(), near_g.tolist())]

    def _sample(self, context, discrete_state):
        for group, value in zip(self._held.values(), self.Penalty(context)):
            discrete_state.get_mutable_vector(group).SetFromVector(value)
        return EventStatus.Succeeded()


def wheel_torques(base_force, theta: float, *, wheel_radius: float = WHEEL_RADIUS,
                  track_width: float = TRACK_WIDTH) -> np.ndarray:
    """(tau_left, tau_right) (N m) equivalent to the planar generalised force ``base_force``
    (F_x, F_y, M_z) on a DDR at heading ``theta``: tau = G(theta)^T f, with G the rolling map
    (xdot, ydot, thetadot) = G (phidot_l, phidot_r) (equal power). The force along the axle
    (F_y in the base frame) has no image: the wheels cannot push sideways, the non-holonomic
    constraint (the ground's lateral traction) absorbs it."""
    f_x, f_y, m_z = (float(v) for v in base_force)
    forward = f_x * math.cos(theta) + f_y * math.sin(theta)
    r, half = wheel_radius, 0.5 * wheel_radius
    return np.array([half * forward - r / track_width * m_z, half * forward + r / track_width * m_z])
