"""BarrierPenaltyTorque (systems/barrier_torque.py): FixValue/Eval on a plant with
obstacles, finite differences against the plant's own geometry, and two
Simulator runs of a falling arm."""

import time

import numpy as np
import pytest
from pydrake.geometry import GeometryInstance, ProximityProperties, Sphere, Box
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, CoulombFriction, DiscreteContactApproximation
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import MatrixGain

from ptm_drake.barrier import complex_obstacle_value
from ptm_drake.systems.barrier_torque import BarrierPenaltyTorque
from ptm_drake.systems.robot import (
    ARM_ACTUATORS,
    ARM_JOINTS,
    BASE_JOINT,
    WHEEL_JOINTS,
    add_ddr_arm,
    arm_position_indices,
    default_configuration,
)

D_SAFE = 0.2
# With the arm straight up (all arm joints 0) the forearm is a vertical
# cylinder r 0.04 on the line x = -0.05, z in [0.70, 1.00]; a sphere r 0.1 at
# (0.30, 0, 0.85) is 0.21 m from it and farther from every other arm link.
ARM_UP = np.zeros(6)
SIDE_SPHERE = (Sphere(0.1), (0.30, 0.0, 0.85))


def build(obstacles=(), *, anchored=(), obstacles_first=False, time_step=1e-3, **dut_args):
    """Robot + obstacles on the world body (+ `anchored`: obstacles of another SceneGraph source); the DUT wired.

    `obstacles_first` registers the obstacles before the robot, so Drake reports the pairs the
    other way round (obstacle as geometry A, the arm as B)."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step)

    def add_obstacles():
        for i, (shape, xyz) in enumerate(obstacles):
            plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform(xyz), shape, f"obstacle_{i}",
                                            CoulombFriction(0.5, 0.5))

    if obstacles_first:
        add_obstacles()
    robot = add_ddr_arm(plant)
    if not obstacles_first:
        add_obstacles()
    if anchored:
        source = scene_graph.RegisterSource("other_source")
        for i, (shape, xyz) in enumerate(anchored):
            instance = GeometryInstance(RigidTransform(xyz), shape, f"anchored_{i}")
            instance.set_proximity_properties(ProximityProperties())
            scene_graph.RegisterAnchoredGeometry(source, instance)
    plant.set_discrete_contact_approximation(DiscreteContactApproximation.kSap)
    plant.Finalize()
    args = dict(safe_distance=D_SAFE, gain=50.0, period=0.0)
    args.update(dut_args)
    dut = builder.AddSystem(BarrierPenaltyTorque(plant=plant, robot=robot, **args))
    builder.Connect(plant.get_state_output_port(), dut.GetInputPort("plant_state"))
    builder.Connect(scene_graph.get_query_output_port(), dut.GetInputPort("geometry_query"))
    return builder, plant, scene_graph, robot, dut


class Scene:
    """A built diagram with helpers to set q and read the DUT and the geometry."""

    def __init__(self, obstacles=(), **kwargs):
        builder, self.plant, self.scene_graph, self.robot, self.dut = build(obstacles, **kwargs)
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = self.plant.GetMyContextFromRoot(self.context)
        self.arm_q = arm_position_indices(self.plant, self.robot)
        self.robot_frames = {self.plant.GetBodyFrameIdIfExists(b)
                             for b in self.plant.GetBodyIndices(self.robot)}

    def set(self, arm=ARM_UP, base=(0.0, 0.0, 0.0)):
        q = default_configuration(self.plant, self.robot, base_pose=base, arm=arm)
        self.plant.SetPositions(self.plant_context, q)
        return q

    def torque(self):
        return np.array(self.dut.GetOutputPort("arm_torque").Eval(self.dut.GetMyContextFromRoot(self.context)))

    def base_force(self):
        return np.array(self.dut.GetOutputPort("base_force").Eval(self.dut.GetMyContextFromRoot(self.context)))

    def wheel_torque(self):
        return np.array(self.dut.GetOutputPort("wheel_torque").Eval(self.dut.GetMyContextFromRoot(self.context)))

    def query(self):
        return self.scene_graph.get_query_output_port().Eval(self.scene_graph.GetMyContextFromRoot(self.context))

    def arm_obstacle_pairs(self, max_distance=np.inf):
        """(arm geometry, obstacle geometry, phi) for every pair, found independently of the DUT."""
        query = self.query()
        inspector = query.inspector()
        arm_bodies = set(self.dut.counted_bodies)
        out = []
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(max_distance):
            ids = (pair.id_A, pair.id_B)
            on_robot = [inspector.GetFrameId(g) in self.robot_frames for g in ids]
            if on_robot[0] == on_robot[1]:
                continue
            arm, obstacle = ids if on_robot[0] else ids[::-1]
            if self.plant.GetBodyFromFrameId(inspector.GetFrameId(arm)).name() in arm_bodies:
                out.append((arm, obstacle, pair.distance))
        return out

    def pair_distance(self, arm, obstacle):
        return self.query().ComputeSignedDistancePairClosestPoints(arm, obstacle).distance


def penalty_value(phi, d_safe=D_SAFE, d=2 * D_SAFE):
    """The term c(phi) of docs/barrier.md: the paper's ch_q term of ptm_drake.barrier with the
    virtual obstacle point q_i = p_R - (rho + phi) n, rho = d - d_safe, phi clamped at -rho."""
    rho = d - d_safe
    p_R, n = np.array([0.3, -0.2, 0.9]), np.array([0.6, 0.0, 0.8])
    q_i = p_R - (rho + max(phi, -rho)) * n
    return complex_obstacle_value(p_R, q_i[None, :], d)


def test_output_port_and_counted_bodies():
    scene = Scene([SIDE_SPHERE])
    assert scene.dut.GetOutputPort("arm_torque").size() == 6
    nx = scene.plant.num_positions() + scene.plant.num_velocities()
    assert scene.dut.GetInputPort("plant_state").size() == nx
    assert scene.dut.GetOutputPort("base_force").size() == 3
    assert scene.dut.GetOutputPort("wheel_torque").size() == 2
    # By default the whole robot counts: base, wheels, casters and arm.
    assert set(scene.dut.counted_bodies) == {scene.plant.get_body(b).name()
                                             for b in scene.plant.GetBodyIndices(scene.robot)}
    assert {"base_link", "left_wheel", "shoulder_link", "forearm_link", "tool0"} <= set(scene.dut.counted_bodies)
    assert [scene.plant.GetJointActuatorByName(a, scene.robot).joint().name() for a in ARM_ACTUATORS] == list(ARM_JOINTS)


def test_zero_torque_when_every_obstacle_is_farther_than_d_safe():
    scene = Scene([SIDE_SPHERE, (Box(0.3, 0.3, 0.3), (1.5, 0.0, 0.5))])
    scene.set()
    pairs = scene.arm_obstacle_pairs()
    assert min(phi for _, _, phi in pairs) == pytest.approx(0.21, abs=1e-6)
    assert np.array_equal(scene.torque(), np.zeros(6))
    scene.set(base=(0.02, 0.0, 0.0))  # now 0.19 < d_safe: the same scene gives a torque
    assert np.linalg.norm(scene.torque()) > 0


def test_ignores_robot_robot_pairs_and_the_bases_obstacles():
    # The robot alone, arm folded: robot-robot pairs inside d_safe are reported but ignored.
    scene = Scene([])
    scene.set(arm=np.array([0.0, -1.0, 2.6, 0.0, 0.0, 0.0]))
    query = scene.query()
    self_pairs = [p for p in query.ComputeSignedDistancePairwiseClosestPoints(D_SAFE) if p.distance < D_SAFE]
    assert len(self_pairs) > 0
    assert np.array_equal(scene.torque(), np.zeros(6))
    assert np.array_equal(scene.base_force(), np.zeros(3))
    assert np.array_equal(scene.wheel_torque(), np.zeros(2))
    # An obstacle near the chassis only: no arm torque (no arm joint moves the chassis), a base force.
    scene = Scene([(Box(0.2, 0.2, 0.1), (0.35, 0.0, 0.05))])  # 5 cm in front of the chassis
    scene.set()
    query = scene.query()
    inspector = query.inspector()
    near = [p.distance for p in query.ComputeSignedDistancePairwiseClosestPoints(D_SAFE)
            if "obstacle_0" in (inspector.GetName(p.id_A), inspector.GetName(p.id_B))]
    assert near and min(near) == pytest.approx(0.05, abs=1e-6)
    assert np.array_equal(scene.torque(), np.zeros(6))


FRONT_BALL = (Sphere(0.1), (0.35, 0.0, 0.15))  # 5 cm in front of the chassis, 7 cm from the front caster


def test_base_force_points_away_from_a_nearby_obstacle():
    # In front: pushed straight back, both wheels brake equally.
    scene = Scene([FRONT_BALL])
    scene.set()
    f = scene.base_force()
    assert f[0] < 0 and abs(f[1]) < 1e-9 * abs(f[0]) and abs(f[2]) < 1e-9 * abs(f[0])
    tau = scene.wheel_torque()
    assert tau[0] < 0 and tau[1] == pytest.approx(tau[0], rel=1e-9)
    assert tau.sum() == pytest.approx(0.1 * f[0], rel=1e-9)  # r (tau_l + tau_r) / r^2 ... = r F_f
    # The same obstacle seen from a base turned by 90 degrees (box on the robot's right, 5 cm
    # from the right wheel): the force points away (+y in the world, the robot's left), along the
    # axle, so the wheels' share of it is only the moment.
    scene = Scene([(Box(0.2, 0.2, 0.1), (0.0, -0.40, 0.05))])
    scene.set(base=(0.0, 0.0, 0.0))
    f = scene.base_force()
    assert f[1] > 0 and abs(f[0]) < 1e-6 * f[1]
    tau = scene.wheel_torque()
    assert tau.sum() == pytest.approx(0.0, abs=1e-9 * f[1])  # no forward push from a lateral force
    assert tau[1] - tau[0] == pytest.approx(2 * 0.1 / 0.45 * f[2], rel=1e-9)


def test_base_force_matches_the_finite_difference_gradient_over_the_base_pose():
    # Every counted body (chassis, wheel, arm) contributes: f = P^k sum c(phi) d phi / d (x, y, theta).
    scene = Scene([FRONT_BALL, SIDE_SPHERE])
    base = np.array([0.03, 0.02, 0.1])
    scene.set(base=base)
    pairs = [(a, o) for a, o, phi in scene.arm_obstacle_pairs(D_SAFE) if phi < D_SAFE]
    assert len(pairs) >= 2
    expected = np.zeros(3)
    h = 1e-6
    for a, o in pairs:
        phi = scene.pair_distance(a, o)
        grad = np.zeros(3)
        for k in range(3):
            step = np.zeros(3)
            step[k] = h
            scene.set(base=base + step)
            up = scene.pair_distance(a, o)
            scene.set(base=base - step)
            grad[k] = (up - scene.pair_distance(a, o)) / (2 * h)
        scene.set(base=base)
        expected += 50.0 * penalty_value(phi) * grad
    assert np.allclose(scene.base_force(), expected, rtol=1e-5, atol=1e-6)


def test_base_force_vanishes_beyond_d_safe_and_with_gain_zero():
    scene = Scene([FRONT_BALL])
    scene.set(base=(-0.15 - 1e-3, 0.0, 0.0))  # 0.201 m from the chassis, the nearest robot geometry
    assert min(phi for _, _, phi in scene.arm_obstacle_pairs()) > D_SAFE
    assert np.array_equal(scene.base_force(), np.zeros(3))
    assert np.array_equal(scene.wheel_torque(), np.zeros(2))
    scene.set(base=(-0.15 + 1e-2, 0.0, 0.0))
    assert scene.base_force()[0] < 0
    off = Scene([FRONT_BALL], gain=0.0)
    off.set()
    assert np.array_equal(off.base_force(), np.zeros(3)) and np.array_equal(off.wheel_torque(), np.zeros(2))


@pytest.mark.parametrize("obstacles_first", [False, True])
def test_torque_matches_the_finite_difference_gradient_of_the_signed_distance(obstacles_first):
    # A generic arm pose; a sphere placed next to the middle of the forearm.
    arm = np.array([0.3, 0.4, 0.6, -0.5, 0.7, 0.2])
    probe = Scene([])
    probe.set(arm=arm)
    forearm = probe.plant.GetBodyByName("forearm_link", probe.robot)
    X_WF = probe.plant.EvalBodyPoseInWorld(probe.plant_context, forearm)
    axis = X_WF.rotation().matrix()[:, 2]
    side = np.cross(axis, [0.0, 1.0, 0.0])
    side /= np.linalg.norm(side)
    centre = X_WF.multiply([0.0, 0.0, 0.15]) + (0.04 + 0.1 + 0.12) * side
    scene = Scene([(Sphere(0.1), tuple(centre))], gain=30.0, obstacles_first=obstacles_first)
    q = scene.set(arm=arm)
    pairs = scene.arm_obstacle_pairs(D_SAFE)
    query = scene.query()
    inspector = query.inspector()
    on_robot = [(inspector.GetFrameId(p.id_A) in scene.robot_frames, inspector.GetFrameId(p.id_B) in scene.robot_frames)
                for p in query.ComputeSignedDistancePairwiseClosestPoints(D_SAFE)]
    assert {a for a, b in on_robot if a != b} == {not obstacles_first}  # both branches of the DUT are exercised
    assert pairs and min(phi for _, _, phi in pairs) == pytest.approx(0.12, abs=1e-3)
    tau = scene.torque()

    def distances(q_arm_delta):
        qq = q.copy()
        qq[scene.arm_q] += q_arm_delta
        scene.plant.SetPositions(scene.plant_context, qq)
        out = np.array([scene.pair_distance(a, o) for a, o, _ in pairs])
        scene.plant.SetPositions(scene.plant_context, q)
        return out

    h = 1e-6
    grads = np.zeros((len(pairs), 6))
    for j in range(6):
        e = np.zeros(6)
        e[j] = h
        grads[:, j] = (distances(e) - distances(-e)) / (2 * h)
    expected = 30.0 * sum(penalty_value(phi) * g for (_, _, phi), g in zip(pairs, grads))
    assert np.allclose(tau, expected, rtol=1e-4, atol=1e-6)
    # A small joint move along the torque increases the signed distance.
    step = 1e-3 * tau / np.linalg.norm(tau)
    assert distances(step).min() > distances(np.zeros(6)).min() + 1e-4


def test_torque_grows_as_the_arm_gets_closer_and_stays_bounded_in_penetration():
    # The base moves towards the sphere: the arm's Jacobian is unchanged, phi = 0.21 - x. Only the
    # forearm counts here (the wrist also comes within d_safe of the sphere for large x).
    # rho = 0.05: the term is clamped at 1 below phi = -0.05.
    scene = Scene([SIDE_SPHERE], influence_distance=0.25, bodies=["forearm_link"])
    norms, phis = [], []
    for x in (0.03, 0.08, 0.13, 0.18, 0.21, 0.24, 0.27, 0.29):
        scene.set(base=(x, 0.0, 0.0))
        (pair,) = scene.arm_obstacle_pairs(D_SAFE)
        phis.append(pair[2])
        tau = scene.torque()
        norms.append(np.linalg.norm(tau))
        assert tau[ARM_JOINTS.index("shoulder_lift")] < 0  # tilts the arm away from +x
    assert np.allclose(phis, 0.21 - np.array([0.03, 0.08, 0.13, 0.18, 0.21, 0.24, 0.27, 0.29]), atol=1e-6)
    assert all(b > a for a, b in zip(norms[:6], norms[1:6]))  # strictly growing down to phi = -0.03
    assert norms[6] == pytest.approx(norms[7], rel=1e-9)  # phi = -0.06, -0.08: clamped at value 1
    # Force P^k c along -x at height 0.85; shoulder_lift axis at 0.35, elbow axis at 0.70.
    levers = np.hypot(0.85 - 0.35, 0.85 - 0.70)
    for phi, norm in zip(phis, norms):
        assert norm == pytest.approx(50.0 * penalty_value(phi, d=0.25) * levers, rel=1e-6)
    assert norms[7] == pytest.approx(50.0 * levers, rel=1e-6)


def test_gain_zero_gives_zero_and_the_torque_is_linear_in_the_gain():
    torques = {}
    for gain in (0.0, 10.0, 25.0):
        scene = Scene([SIDE_SPHERE], gain=gain)
        scene.set(base=(0.1, 0.0, 0.0))
        torques[gain] = scene.torque()
    assert np.array_equal(torques[0.0], np.zeros(6))
    assert np.linalg.norm(torques[10.0]) > 0
    assert np.allclose(torques[25.0], 2.5 * torques[10.0], rtol=1e-12, atol=0)


def test_obstacles_of_another_geometry_source_count():
    shape, xyz = SIDE_SPHERE
    on_plant = Scene([SIDE_SPHERE])
    other = Scene([], anchored=[(shape, xyz)])
    for scene in (on_plant, other):
        scene.set(base=(0.1, 0.0, 0.0))
    assert np.linalg.norm(other.torque()) > 0
    assert np.allclose(other.torque(), on_plant.torque())


def _robot_and_obstacle_ids(plant, scene_graph, robot):
    """(the robot's collision geometry ids, the other proximity geometries' ids in SceneGraph's order)."""
    from pydrake.geometry import Role

    robot_ids = {g for b in plant.GetBodyIndices(robot) for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))}
    return robot_ids, tuple(g for g in scene_graph.model_inspector().GetAllGeometryIds(Role.kProximity)
                            if g not in robot_ids)


def _wired_barrier(builder, plant, scene_graph, robot, filtered):
    """A second BarrierPenaltyTorque, counting ``filtered`` pair by pair, wired into ``build``'s
    diagram; (that system, the built diagram, its context)."""
    dut = builder.AddSystem(BarrierPenaltyTorque(plant=plant, robot=robot, safe_distance=D_SAFE, gain=50.0,
                                                 filtered_obstacle_ids=filtered))
    builder.Connect(plant.get_state_output_port(), dut.GetInputPort("plant_state"))
    builder.Connect(scene_graph.get_query_output_port(), dut.GetInputPort("geometry_query"))
    diagram = builder.Build()
    return dut, diagram, diagram.CreateDefaultContext()


def test_filtered_obstacles_count_when_named():
    """A moving obstacle is filtered from contact (systems/scene.py): the scene-wide query
    misses it, the per-pair queries for ``filtered_obstacle_ids`` do not."""
    from pydrake.geometry import CollisionFilterDeclaration, GeometrySet

    shape, xyz = SIDE_SPHERE
    reference = Scene([], anchored=[(shape, xyz)])
    reference.set(base=(0.1, 0.0, 0.0))
    torques = []
    for name in (False, True):
        builder, plant, scene_graph, robot, _ = build([], anchored=[(shape, xyz)])
        robot_ids, (obstacle,) = _robot_and_obstacle_ids(plant, scene_graph, robot)
        scene_graph.collision_filter_manager().Apply(
            CollisionFilterDeclaration().ExcludeBetween(GeometrySet(list(robot_ids)), GeometrySet([obstacle])))
        dut, _diagram, context = _wired_barrier(builder, plant, scene_graph, robot, (obstacle,) if name else ())
        plant.SetPositions(plant.GetMyContextFromRoot(context),
                           default_configuration(plant, robot, base_pose=(0.1, 0.0, 0.0), arm=ARM_UP))
        torques.append(np.array(dut.GetOutputPort("arm_torque").Eval(dut.GetMyContextFromRoot(context))))
    assert np.allclose(torques[0], 0.0)  # hidden by the filter
    assert np.allclose(torques[1], reference.torque()) and np.linalg.norm(torques[1]) > 0


def test_filtered_pairs_are_every_pair_whose_bounding_balls_are_within_d_safe_in_order():
    """The bounding-ball test over (filtered obstacle, counted geometry) in one array
    operation keeps exactly the pairs, in the order, of the pair-by-pair test it replaced."""
    from ptm_drake.systems.barrier_torque import bounding_radius

    spheres = [(Sphere(0.1), (0.30, 0.0, 0.85)), (Sphere(0.05), (0.0, 0.35, 0.6)), (Box(0.2, 0.2, 0.2), (2.0, 0.0, 0.5)),
               (Sphere(0.08), (-0.25, -0.1, 0.9))]
    builder, plant, scene_graph, robot, _ = build([], anchored=spheres)
    _, obstacles = _robot_and_obstacle_ids(plant, scene_graph, robot)
    dut, _diagram, context = _wired_barrier(builder, plant, scene_graph, robot, obstacles)
    seen = set()
    for base in ((0.1, 0.0, 0.0), (0.0, 0.1, 1.2), (1.7, 0.0, 0.0), (-0.1, 0.0, 2.5)):
        plant.SetPositions(plant.GetMyContextFromRoot(context),
                           default_configuration(plant, robot, base_pose=base, arm=ARM_UP))
        query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
        inspector = query.inspector()
        expected = []
        for o in obstacles:
            p_o = query.GetPoseInWorld(o).translation()
            for g in dut._counted_ids:
                gap = (np.linalg.norm(p_o - query.GetPoseInWorld(g).translation())
                       - bounding_radius(inspector.GetShape(o)) - bounding_radius(inspector.GetShape(g)))
                if gap < D_SAFE:
                    expected.append((g, o))
        got = [(pair.id_A, pair.id_B) for pair in dut._filtered_pairs(query, inspector, {})]
        assert got == expected
        seen.add(len(got))
    assert len(seen) > 2  # poses with different numbers of candidate pairs, some near none


def test_bodies_argument_and_bad_arguments():
    # At base x = 0.1 the sphere is within d_safe of several arm links: the torque is the sum of
    # the parts of the links, each counted alone.
    scene = Scene([SIDE_SPHERE])
    scene.set(base=(0.1, 0.0, 0.0))
    total = scene.torque()
    inspector = scene.query().inspector()
    names = sorted({scene.plant.GetBodyFromFrameId(inspector.GetFrameId(a)).name()
                    for a, _, _ in scene.arm_obstacle_pairs(D_SAFE)})
    assert len(names) >= 2 and "forearm_link" in names
    parts = []
    for name in names:
        alone = Scene([SIDE_SPHERE], bodies=[name])
        alone.set(base=(0.1, 0.0, 0.0))
        assert alone.dut.counted_bodies == (name,)
        parts.append(alone.torque())
        assert np.linalg.norm(parts[-1]) > 0
    assert np.allclose(total, np.sum(parts, axis=0), rtol=1e-12, atol=1e-12)
    _, plant, _, robot, _ = build([SIDE_SPHERE])
    bad = [dict(safe_distance=0.0), dict(gain=-1.0), dict(influence_distance=D_SAFE), dict(period=-0.1),
           dict(bodies=["no_such_link"]), dict(bodies="forearm_link"), dict(bodies=[]), dict(gain=float("nan"))]
    for override in bad:
        args = dict(plant=plant, robot=robot, safe_distance=D_SAFE, gain=50.0)
        args.update(override)
        with pytest.raises(ValueError, match=next(iter(override))):
            BarrierPenaltyTorque(**args)


def test_held_output_equals_the_direct_value_after_initialization():
    builder, plant, _, robot, dut = build([SIDE_SPHERE], period=0.01)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyContextFromRoot(context)
    plant.SetPositions(plant_context, default_configuration(plant, robot, base_pose=(0.1, 0.0, 0.0), arm=ARM_UP))
    dut_context = dut.GetMyContextFromRoot(context)
    assert np.array_equal(dut.GetOutputPort("arm_torque").Eval(dut_context), np.zeros(6))  # before init
    simulator.Initialize()
    held = np.array(dut.GetOutputPort("arm_torque").Eval(dut_context))
    assert np.linalg.norm(held) > 0 and np.allclose(held, dut.ArmTorque(dut_context))


def falling_arm_run(gain, *, period=0.0, duration=1.0):
    """Base and all arm joints but shoulder_lift locked; the arm falls (no actuation but the penalty)
    from 1.0 rad towards +x onto a box whose top is 0.1 m below the shoulder axis. Returns the final
    and the minimum distance between the arm and the box, and the wall time per DUT evaluation."""
    box = (Box(0.8, 0.6, 0.2), (0.65, 0.0, 0.15))  # x in [0.25, 1.05], top at z = 0.25; shoulder axis z = 0.35
    builder, plant, scene_graph, robot, dut = build([box], gain=gain, period=period, safe_distance=0.15)
    # arm_torque (6, arm actuator order) -> the plant's full actuation vector.
    B = np.zeros((plant.num_actuated_dofs(), 6))
    for k, name in enumerate(ARM_ACTUATORS):
        B[plant.GetJointActuatorByName(name, robot).input_start(), k] = 1.0
    to_actuation = builder.AddSystem(MatrixGain(B))
    builder.Connect(dut.GetOutputPort("arm_torque"), to_actuation.get_input_port())
    builder.Connect(to_actuation.get_output_port(), plant.get_actuation_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyContextFromRoot(context)
    plant.SetPositions(plant_context, default_configuration(plant, robot, arm=[0.0, 1.0, 0.0, 0.0, 0.0, 0.0]))
    for name in (BASE_JOINT, *WHEEL_JOINTS, *[j for j in ARM_JOINTS if j != "shoulder_lift"]):
        plant.GetJointByName(name, robot).Lock(plant_context)
    query_port = scene_graph.get_query_output_port()
    sg_context = scene_graph.GetMyContextFromRoot(context)
    frames = {plant.GetBodyFrameIdIfExists(b) for b in plant.GetBodyIndices(robot)}
    arm_frames = {plant.GetBodyFrameIdIfExists(plant.GetBodyByName(name, robot).index()) for name in dut.counted_bodies}

    def arm_box_distance():
        query = query_port.Eval(sg_context)
        inspector = query.inspector()
        best = np.inf
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(1.0):
            fa, fb = inspector.GetFrameId(pair.id_A), inspector.GetFrameId(pair.id_B)
            if (fa in frames) != (fb in frames) and (fa in arm_frames or fb in arm_frames):
                best = min(best, pair.distance)
        return best

    simulator.Initialize()
    lowest = np.inf
    t = 0.0
    while t < duration - 1e-9:
        t += 0.01
        simulator.AdvanceTo(t)
        lowest = min(lowest, arm_box_distance())
    evals = 200
    dut_context = dut.GetMyContextFromRoot(context)
    start = time.perf_counter()
    for _ in range(evals):
        dut.ArmTorque(dut_context)
    per_eval = (time.perf_counter() - start) / evals
    return arm_box_distance(), lowest, per_eval


def test_a_falling_arm_with_the_penalty_ends_farther_from_the_obstacle():
    start = time.perf_counter()
    free_final, free_lowest, _ = falling_arm_run(0.0)
    free_time = time.perf_counter() - start
    start = time.perf_counter()
    held_final, held_lowest, per_eval = falling_arm_run(400.0)
    held_time = time.perf_counter() - start
    print(f"\nfalling arm, 1 s: without penalty final {free_final:.4f} m (lowest {free_lowest:.4f}) in {free_time:.2f} s;"
          f" with P^k = 400 N final {held_final:.4f} m (lowest {held_lowest:.4f}) in {held_time:.2f} s;"
          f" {per_eval * 1e3:.3f} ms per evaluation")
    assert free_final < 0.01  # it lies on the box
    assert held_final > free_final + 0.03 and held_lowest > free_lowest + 0.02
    assert held_final < 0.15  # held inside the extended area, where the penalty balances gravity
