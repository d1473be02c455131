"""Scenario obstacles in Drake: geometry, moving frames, signed distances, planning (systems/scene.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Box as DBox,
    Cylinder as DCylinder,
    FramePoseVector,
    GeometryFrame,
    GeometryInstance,
    ProximityProperties,
    Role,
    Sphere as DSphere,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from ptm_drake.geometry import Box, ObstacleSet, Sphere
from ptm_drake.planners import make_planner
from ptm_drake.problem import TimeLimit
from ptm_drake.scenario import build_problem, load_scenario, parse_scenario
from ptm_drake.systems.robot import FOLDED_ARM, add_ddr_arm, default_configuration
from ptm_drake.systems.scene import (
    DYNAMIC_COLOR,
    FAR_DISTANCE,
    STATIC_COLOR,
    DynamicObstacleGeometry,
    RobotObstacleDistance,
    add_dynamic_obstacles,
    add_scenario_geometry,
    make_scenario_drake_problem,
)

# The chassis (urdf/ddr_arm.urdf): box 0.60 x 0.40 x 0.20 centred at (-0.10, 0, 0.15)
# in base_link, so its front face is at x = +0.20 and it spans z in [0.05, 0.25].
CHASSIS_FRONT = 0.20
CHASSIS_HALF = np.array([0.3, 0.2, 0.1])
CHASSIS_CENTRE = np.array([-0.1, 0.0, 0.15])
R_IN = 0.20  # the footprint contains the disc of this radius about the base origin
H = 1.5  # extrude height


def _plant(time_step=0.0, gravity=True):
    builder = DiagramBuilder()
    config = MultibodyPlantConfig(time_step=time_step, discrete_contact_approximation="sap" if time_step else "")
    plant, scene_graph = AddMultibodyPlant(config, builder)
    if not gravity:
        plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
    robot = add_ddr_arm(plant)
    return builder, plant, scene_graph, robot


def _moving_scenario(dim=3, velocity=1.0, obstacle="sphere", x0=-2.0):
    """One obstacle moving along +x through the robot parked at the origin (arm folded)."""
    if dim == 3:
        bounds = [[-20, 20], [-20, 20], [-5, 5]]
        start, goal = [0, 8, 0], [5, 8, 0]
        moving = ({"type": "sphere", "center": [x0, 0.0, 0.15], "radius": 0.3} if obstacle == "sphere" else
                  {"type": "box", "min": [x0 - 0.3, -0.5, 0.0], "max": [x0 + 0.3, 0.5, 1.0]})
        moving["velocity"] = [velocity, 0.0, 0.0]
    else:
        bounds = [[-20, 20], [-20, 20]]
        start, goal = [0, 8], [5, 8]
        moving = {"type": "circle", "center": [x0, 0.0], "radius": 0.3, "velocity": [velocity, 0.0]}
    return parse_scenario({"dim": dim, "bounds": bounds, "start": start, "goal": goal,
                           "dynamic_obstacles": [moving]}, "moving.yaml")


# --------------------------------------------------------------------------- static geometry


@pytest.mark.parametrize("name", ["paper-2d", "paper-3d"])
def test_static_geometry_matches_the_scenario(name):
    scenario = load_scenario(name)
    builder, plant, scene_graph, robot = _plant()
    dut = add_scenario_geometry(plant, scenario=scenario, extrude_height=H)
    plant.Finalize()
    inspector = scene_graph.model_inspector()

    assert len(dut) == len(scenario.obstacles)
    world = inspector.world_frame_id()
    for gid, obstacle in zip(dut, scenario.obstacles):
        assert inspector.GetFrameId(gid) == world
        assert inspector.GetProximityProperties(gid) is not None
        shape = inspector.GetShape(gid)
        p = inspector.GetPoseInFrame(gid).translation()
        if isinstance(obstacle, Sphere) and scenario.dim == 2:
            assert isinstance(shape, DCylinder)
            assert (shape.radius(), shape.length()) == (obstacle.radius, H)
            np.testing.assert_allclose(p, [*obstacle.center, H / 2])
        elif isinstance(obstacle, Sphere):
            assert isinstance(shape, DSphere) and shape.radius() == obstacle.radius
            np.testing.assert_allclose(p, obstacle.center)
        else:
            assert isinstance(shape, DBox)
            lo, hi = np.array(obstacle.lower), np.array(obstacle.upper)
            if scenario.dim == 2:
                lo, hi = np.r_[lo, 0.0], np.r_[hi, H]
            np.testing.assert_allclose(shape.size(), hi - lo)
            np.testing.assert_allclose(p, (lo + hi) / 2)
    # One grey visual (illustration) twin per obstacle, same pose.
    visuals = [g for g in inspector.GetAllGeometryIds(Role.kIllustration)
               if inspector.GetName(g).startswith("scenario/")]
    assert len(visuals) == len(scenario.obstacles)
    for g, gid in zip(visuals, dut):
        assert inspector.GetName(g) == inspector.GetName(gid) + "/visual"
        assert inspector.GetPoseInFrame(g).IsExactlyEqualTo(inspector.GetPoseInFrame(gid))
        np.testing.assert_allclose(inspector.GetIllustrationProperties(g).GetProperty("phong", "diffuse").rgba,
                                   STATIC_COLOR)


def test_planning_snapshot_includes_dynamic_obstacles_frozen_at_time():
    scenario = load_scenario("paper-3d")
    t = 6.5
    _, plant, scene_graph, _ = _plant()
    dut = add_scenario_geometry(plant, scenario=scenario, time=t, include_dynamic=True)
    plant.Finalize()
    inspector = scene_graph.model_inspector()

    n_static = len(scenario.obstacles)
    assert len(dut) == n_static + len(scenario.dynamic_obstacles)
    for gid, d in zip(dut[n_static:], scenario.dynamic_obstacles):
        snapshot = d.shape_at(t, scenario.lower, scenario.upper)
        centre = (np.array(snapshot.center) if isinstance(snapshot, Sphere)
                  else (np.array(snapshot.lower) + np.array(snapshot.upper)) / 2)
        np.testing.assert_allclose(inspector.GetPoseInFrame(gid).translation(), centre)
        assert inspector.GetName(gid).startswith("scenario/dynamic_obstacles[")
    red = [g for g in inspector.GetAllGeometryIds(Role.kIllustration)
           if inspector.GetName(g).startswith("scenario/dynamic_obstacles[")]
    assert len(red) == len(scenario.dynamic_obstacles)
    np.testing.assert_allclose(inspector.GetIllustrationProperties(red[0]).GetProperty("phong", "diffuse").rgba,
                               DYNAMIC_COLOR)


def test_add_scenario_geometry_rejects_bad_calls():
    scenario = load_scenario("paper-2d")
    _, plant, _, _ = _plant()
    with pytest.raises(ValueError, match="extrude_height"):
        add_scenario_geometry(plant, scenario=scenario, extrude_height=0.0)
    with pytest.raises(ValueError, match="time"):
        add_scenario_geometry(plant, scenario=scenario, time=-1.0)
    plant.Finalize()
    with pytest.raises(ValueError, match="finalized"):
        add_scenario_geometry(plant, scenario=scenario)


# --------------------------------------------------------------------------- dynamic obstacles


def _sorted_obstacles(obstacles: ObstacleSet):
    return sorted(obstacles.spheres, key=repr), sorted(obstacles.boxes, key=repr)


def test_dynamic_obstacle_frames_move_as_the_environment_says():
    scenario = load_scenario("paper-3d")
    builder, plant, scene_graph, robot = _plant()
    add_scenario_geometry(plant, scenario=scenario)
    plant.Finalize()
    dut = add_dynamic_obstacles(builder, scene_graph=scene_graph, scenario=scenario)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    inspector = scene_graph.model_inspector()
    env = scenario.environment()

    assert len(dut.frame_ids()) == len(dut.geometry_ids()) == len(scenario.dynamic_obstacles)
    for g in dut.geometry_ids():
        assert inspector.GetProximityProperties(g) is not None
        assert inspector.GetIllustrationProperties(g) is not None
    for t in (0.0, 1.3, 7.9, 33.0, 120.25):
        context.SetTime(t)
        truth = env.obstacles_at(t)
        # The abstract output is the environment's snapshot: static and dynamic obstacles.
        got = dut.GetOutputPort("obstacles").Eval(dut.GetMyContextFromRoot(context))
        assert _sorted_obstacles(got) == _sorted_obstacles(truth)
        # The SceneGraph sees the frames where the snapshot has the moving obstacles.
        query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
        n_spheres = sum(isinstance(o, Sphere) for o in scenario.obstacles)
        n_boxes = len(scenario.obstacles) - n_spheres
        dyn_spheres, dyn_boxes = list(truth.spheres[n_spheres:]), list(truth.boxes[n_boxes:])
        for g, d in zip(dut.geometry_ids(), scenario.dynamic_obstacles):
            p = query.GetPoseInWorld(g).translation()
            if isinstance(d.shape, Sphere):
                want = np.array(dyn_spheres.pop(0).center)
            else:
                b = dyn_boxes.pop(0)
                want = (np.array(b.lower) + np.array(b.upper)) / 2
            np.testing.assert_allclose(p, want, atol=1e-12)


def test_dynamic_obstacles_of_a_2d_scenario_are_extruded_cylinders_at_half_height():
    scenario = _moving_scenario(dim=2, velocity=0.5)
    builder, plant, scene_graph, _ = _plant()
    plant.Finalize()
    dut = DynamicObstacleGeometry(scene_graph=scene_graph, scenario=scenario, extrude_height=H)
    shape = scene_graph.model_inspector().GetShape(dut.geometry_ids()[0])
    assert isinstance(shape, DCylinder) and (shape.radius(), shape.length()) == (0.3, H)
    context = dut.CreateDefaultContext()
    context.SetTime(2.0)
    poses = dut.GetOutputPort("geometry_pose").Eval(context)
    np.testing.assert_allclose(poses.value(dut.frame_ids()[0]).translation(), [-2.0 + 0.5 * 2.0, 0.0, H / 2])


class _UnfilteredObstacle(LeafSystem):
    """A sphere from another geometry source, with no collision filters: what the plant cannot take."""

    def __init__(self, scene_graph, position):
        super().__init__()
        self.source = scene_graph.RegisterSource("unfiltered")
        self.frame = scene_graph.RegisterFrame(self.source, GeometryFrame("ball"))
        instance = GeometryInstance(RigidTransform(), DSphere(0.3), "ball")
        instance.set_proximity_properties(ProximityProperties())
        scene_graph.RegisterGeometry(self.source, self.frame, instance)
        self.position = np.asarray(position, float)
        self.DeclareAbstractOutputPort("geometry_pose", lambda: AbstractValue.Make(FramePoseVector()), self._calc)

    def _calc(self, context, output):
        poses = FramePoseVector()
        poses.set_value(self.frame, RigidTransform(self.position))
        output.set_value(poses)


def _simulate(builder, plant, robot, duration):
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, default_configuration(plant, robot))
    plant.get_actuation_input_port().FixValue(plant_context, np.zeros(plant.num_actuators()))
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(duration)
    return diagram, context, plant.GetPositions(plant_context)


def test_a_sap_plant_throws_on_contact_with_unfiltered_foreign_geometry():
    """Why DynamicObstacleGeometry filters its geometry from contact (Drake 1.51 behaviour)."""
    builder, plant, scene_graph, robot = _plant(time_step=0.01)
    plant.Finalize()
    ball = builder.AddSystem(_UnfilteredObstacle(scene_graph, [0.0, 0.0, 0.15]))
    builder.Connect(ball.get_output_port(), scene_graph.get_source_pose_port(ball.source))
    with pytest.raises(RuntimeError, match="not known to this plant"):
        _simulate(builder, plant, robot, 0.05)


@pytest.mark.parametrize("obstacle", ["sphere", "box"])
def test_a_sap_plant_runs_unchanged_with_dynamic_obstacles_far_and_penetrating(obstacle):
    # The obstacle sweeps from 2 m behind the robot right through it (t ~ 1.5 .. 2.5 s).
    scenario = _moving_scenario(velocity=1.0, obstacle=obstacle)
    builder, plant, scene_graph, robot = _plant(time_step=0.01)
    add_scenario_geometry(plant, scenario=parse_scenario(
        {"dim": 3, "bounds": [[-20, 20]] * 3, "start": [0, 0, 0], "goal": [1, 1, 1],
         "obstacles": [{"type": "box", "min": [-5, 3, 0], "max": [5, 4, 1]}]}, "static.yaml"))
    plant.Finalize()
    add_dynamic_obstacles(builder, scene_graph=scene_graph, scenario=scenario)
    monitor = builder.AddSystem(RobotObstacleDistance(plant=plant, scene_graph=scene_graph, robot=robot))
    builder.Connect(scene_graph.get_query_output_port(), monitor.GetInputPort("geometry_query"))
    diagram, context, q = _simulate(builder, plant, robot, 2.2)

    # The same plant without the obstacle: the moving obstacle is a ghost for contact.
    ref_builder, ref_plant, _, ref_robot = _plant(time_step=0.01)
    ref_plant.Finalize()
    _, _, q_ref = _simulate(ref_builder, ref_plant, ref_robot, 2.2)
    assert np.all(np.isfinite(q))
    np.testing.assert_allclose(q, q_ref, atol=1e-9)
    # ... yet measured: it penetrates the robot now.
    so_far = monitor.GetOutputPort("min_signed_distance_so_far").Eval(monitor.GetMyContextFromRoot(context))[0]
    assert so_far < -0.1


# --------------------------------------------------------------------------- signed distance


class _Rig:
    """The robot (arm folded, no simulation), a scenario's obstacles and a RobotObstacleDistance."""

    def __init__(self, scenario, *, time=0.0, include_dynamic=False, **kwargs):
        builder, self.plant, self.scene_graph, self.robot = _plant()
        self.static = add_scenario_geometry(self.plant, scenario=scenario, time=time, include_dynamic=include_dynamic)
        self.plant.Finalize()
        self.dynamic = add_dynamic_obstacles(builder, scene_graph=self.scene_graph, scenario=scenario)
        self.dut = builder.AddSystem(RobotObstacleDistance(plant=self.plant, scene_graph=self.scene_graph,
                                                           robot=self.robot, **kwargs))
        builder.Connect(self.scene_graph.get_query_output_port(), self.dut.GetInputPort("geometry_query"))
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.context.SetTime(time)

    def at(self, base_pose=(0.0, 0.0, 0.0), time=None):
        """(min_signed_distance, closest_obstacle_point, QueryObject) with the base at base_pose."""
        if time is not None:
            self.context.SetTime(time)
        self.plant.SetPositions(self.plant.GetMyMutableContextFromRoot(self.context),
                                default_configuration(self.plant, self.robot, base_pose=base_pose))
        c = self.dut.GetMyContextFromRoot(self.context)
        query = self.scene_graph.get_query_output_port().Eval(self.scene_graph.GetMyContextFromRoot(self.context))
        return (self.dut.GetOutputPort("min_signed_distance").Eval(c)[0],
                self.dut.GetOutputPort("closest_obstacle_point").Eval(c), query)


def _monitor_at(scenario, base_pose=(0.0, 0.0, 0.0), time=0.0, **kwargs):
    d, p, _ = _Rig(scenario, time=time, **kwargs).at(base_pose)
    return d, p


def _scenario_3d(obstacles):
    return parse_scenario({"dim": 3, "bounds": [[-20, 20], [-20, 20], [-5, 5]], "start": [10, 10, 0],
                           "goal": [11, 10, 0], "obstacles": obstacles}, "hand.yaml")


@pytest.mark.parametrize("gap", [0.7, 0.01, -0.03])
def test_signed_distance_to_a_box_ahead_matches_the_hand_computation(gap):
    # A wall ahead of the chassis' front face at x = 3 + 0.20 (base at (3, 1), heading 0); negative: penetrating.
    x0 = 3.0 + CHASSIS_FRONT + gap
    scenario = _scenario_3d([{"type": "box", "min": [x0, -1.0, 0.0], "max": [x0 + 1.0, 3.0, 1.0]}])
    d, p = _monitor_at(scenario, base_pose=(3.0, 1.0, 0.0))
    assert d == pytest.approx(gap, abs=1e-6)
    assert p[0] == pytest.approx(x0, abs=1e-6)


@pytest.mark.parametrize("theta", [0.0, 0.4, math.pi / 2, 2.5])
def test_signed_distance_to_a_sphere_matches_the_hand_computation(theta):
    # A ball at chassis height, 0.9 m from the chassis centre along the heading + 30 degrees.
    c_body = CHASSIS_CENTRE + 0.9 * np.array([math.cos(0.5), math.sin(0.5), 0.0])
    R = np.array([[math.cos(theta), -math.sin(theta), 0], [math.sin(theta), math.cos(theta), 0], [0, 0, 1]])
    base = np.array([2.0, -1.0, 0.0])
    centre = base + R @ c_body
    gap = np.maximum(np.abs(c_body - CHASSIS_CENTRE) - CHASSIS_HALF, 0.0)
    expected = float(np.linalg.norm(gap)) - 0.25
    scenario = _scenario_3d([{"type": "sphere", "center": centre.tolist(), "radius": 0.25}])
    d, p = _monitor_at(scenario, base_pose=(2.0, -1.0, theta))
    assert d == pytest.approx(expected, abs=1e-6)
    assert np.linalg.norm(p - centre) == pytest.approx(0.25, abs=1e-6)


def test_box_cylinder_signed_distance_is_gjk_accurate():
    """A 2D circle is a Drake Cylinder; box-cylinder distance is GJK/EPA: accurate to ~2e-5 m, not 1e-15."""
    rng = np.random.default_rng(3)
    scenario = parse_scenario({"dim": 2, "bounds": [[-20, 20], [-20, 20]], "start": [10, 10], "goal": [11, 10],
                               "obstacles": [{"type": "circle", "center": [0.0, 0.0], "radius": 0.5}]}, "c.yaml")
    rig = _Rig(scenario)
    chassis = rig.plant.GetCollisionGeometriesForBody(rig.plant.GetBodyByName("base_link"))[0]
    errors = {"separated": [], "penetrating": []}
    for _ in range(200):
        theta = rng.uniform(-math.pi, math.pi)
        rel = rng.uniform(-1.2, 1.2, 2)  # the circle's centre in the chassis frame
        R = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
        origin = -R @ rel - R @ CHASSIS_CENTRE[:2]
        d_robot, _, query = rig.at((origin[0], origin[1], theta))
        d = query.ComputeSignedDistancePairClosestPoints(rig.static[0], chassis).distance
        assert d_robot <= d + 1e-12  # the monitor takes the least over all robot geometry
        gap = np.maximum(np.abs(rel) - CHASSIS_HALF[:2], 0.0)
        if np.all(gap == 0):
            # Centre over the chassis: the cheapest escape is out through a side, or lifting the
            # chassis (z in [0.05, 0.25]) off the cylinder's base plane z = 0 by 0.25.
            expected = -min(float(np.min(CHASSIS_HALF[:2] - np.abs(rel))) + 0.5, 0.25)
            errors["penetrating"].append(abs(d - expected))
        elif np.linalg.norm(gap) > 0.5:
            errors["separated"].append(abs(d - (float(np.linalg.norm(gap)) - 0.5)))
    assert len(errors["separated"]) > 50 and len(errors["penetrating"]) > 3
    assert max(errors["separated"]) < 5e-5 and max(errors["penetrating"]) < 5e-5


def test_distance_is_far_value_when_nothing_is_in_range_and_obstacles_can_be_chosen():
    scenario = _scenario_3d([{"type": "sphere", "center": [8.0, 0.0, 0.5], "radius": 0.5},
                             {"type": "sphere", "center": [0.0, 3.0, 0.5], "radius": 0.5}])
    d, p = _monitor_at(scenario, max_distance=2.0)
    assert d == FAR_DISTANCE and np.isnan(p).all()
    rig = _Rig(scenario, max_distance=10.0)
    d, p, _ = rig.at()
    assert 7.0 > d > 2.0
    # Only the first sphere, by id: a standalone system fed the same query (FixValue + Eval).
    dut = RobotObstacleDistance(plant=rig.plant, scene_graph=rig.scene_graph, robot=rig.robot,
                                obstacle_ids=rig.static[:1], max_distance=10.0)
    context = dut.CreateDefaultContext()
    dut.GetInputPort("geometry_query").FixValue(context, rig.at()[2])
    assert dut.GetOutputPort("min_signed_distance").Eval(context)[0] > 7.0
    assert dut.obstacle_geometry_ids == tuple(rig.static[:1])


def test_robot_obstacle_distance_sees_dynamic_obstacles_at_the_context_time():
    # A ball at chassis height moving at 1 m/s along +x from x = -2 towards the back face at x = -0.40.
    rig = _Rig(_moving_scenario(velocity=1.0))
    for t in (0.0, 0.5, 1.0):
        d, p, _ = rig.at(time=t)
        assert d == pytest.approx((-0.40 - 0.3) - (-2.0 + t), abs=1e-6)
        np.testing.assert_allclose(p, [-2.0 + t + 0.3, 0.0, 0.15], atol=1e-6)
    assert len(rig.dut.obstacle_geometry_ids) == 1 and len(rig.dut.robot_geometry_ids) == 11


def test_running_minimum_is_monotone_and_the_minimum_of_the_samples():
    # No gravity: the robot stays still while the ball passes through it and leaves.
    scenario = _moving_scenario(velocity=2.0)
    builder, plant, scene_graph, robot = _plant(time_step=0.01, gravity=False)
    plant.Finalize()
    add_dynamic_obstacles(builder, scene_graph=scene_graph, scenario=scenario)
    dut = builder.AddSystem(RobotObstacleDistance(plant=plant, scene_graph=scene_graph, robot=robot, period=0.01))
    builder.Connect(scene_graph.get_query_output_port(), dut.GetInputPort("geometry_query"))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), default_configuration(plant, robot))
    plant.get_actuation_input_port().FixValue(plant.GetMyMutableContextFromRoot(context), np.zeros(8))
    simulator = Simulator(diagram, context)
    dut_context = dut.GetMyContextFromRoot(context)
    assert dut.GetOutputPort("min_signed_distance_so_far").Eval(dut_context)[0] == FAR_DISTANCE
    samples, so_far = [], []
    for k in range(161):
        simulator.AdvanceTo(0.01 * k)
        so_far.append(dut.GetOutputPort("min_signed_distance_so_far").Eval(dut_context)[0])
        samples.append(dut.GetOutputPort("min_signed_distance").Eval(dut_context)[0])
    samples, so_far = np.array(samples), np.array(so_far)
    assert np.all(np.diff(so_far) <= 0.0)
    # The update at t_k samples the distance seen at t_k; it shows from t_k+1 on.
    np.testing.assert_allclose(so_far[1:], np.minimum.accumulate(samples)[:-1], atol=1e-12)
    assert samples.min() < -0.2 < samples[-1]
    assert so_far[-1] == pytest.approx(samples.min())


def test_robot_obstacle_distance_rejects_bad_arguments():
    _, plant, scene_graph, robot = _plant()
    with pytest.raises(ValueError, match="finalized"):
        RobotObstacleDistance(plant=plant, scene_graph=scene_graph, robot=robot)
    plant.Finalize()
    with pytest.raises(ValueError, match="period"):
        RobotObstacleDistance(plant=plant, scene_graph=scene_graph, robot=robot, period=0.0)
    with pytest.raises(ValueError, match="belongs to the robot"):
        ids = plant.GetCollisionGeometriesForBody(plant.GetBodyByName("base_link"))
        RobotObstacleDistance(plant=plant, scene_graph=scene_graph, robot=robot, obstacle_ids=ids)


# --------------------------------------------------------------------------- planning


def _edges_free_at_a_finer_step(problem, path, step=0.01) -> bool:
    """Every edge again through the checker's CheckEdgeCollisionFree, with a 5x finer step."""
    checker, subspace = problem.validity.checker, problem.validity.subspace
    coarse = checker.edge_step_size()
    checker.set_edge_step_size(step)
    try:
        return all(checker.CheckEdgeCollisionFree(subspace.full(a)[0], subspace.full(b)[0])
                   for a, b in zip(path[:-1], path[1:]))
    finally:
        checker.set_edge_step_size(coarse)


def _footprint_clear(scenario, path, padding=0.05) -> bool:
    """Independent check: the base origin keeps R_IN + padding from every obstacle at chassis height."""
    lo, hi = [], []
    for o in scenario.obstacles:
        if isinstance(o, Box) and (scenario.dim == 2 or (o.lower[2] <= 0.25 and o.upper[2] >= 0.05)):
            lo.append(o.lower[:2])
            hi.append(o.upper[:2])
    spheres = [Sphere(o.center[:2], o.radius) for o in scenario.obstacles
               if isinstance(o, Sphere) and scenario.dim == 2]
    obstacles = ObstacleSet(2, spheres, [Box(tuple(a), tuple(b)) for a, b in zip(lo, hi)], R_IN + padding - 1e-6)
    xy = np.asarray(path)[:, :2]
    return bool(np.all(obstacles.segment_clearance(xy[:-1], xy[1:]) > 0.0))


@pytest.fixture(scope="module")
def paper_2d_problem():
    return make_scenario_drake_problem(load_scenario("paper-2d").scaled(1.0))


@pytest.fixture(scope="module")
def paper_3d_problem():
    return make_scenario_drake_problem(load_scenario("paper-3d"), time=0.0)


@pytest.mark.parametrize("planner", ["irpa", "rrt_connect"])
@pytest.mark.parametrize("which", ["paper-2d", "paper-3d"])
def test_planners_solve_base_problems_on_scenarios(planner, which, paper_2d_problem, paper_3d_problem):
    problem = paper_2d_problem if which == "paper-2d" else paper_3d_problem
    scenario = load_scenario(which)
    np.testing.assert_array_equal(problem.start, [*scenario.start[:2], 0.0])
    np.testing.assert_array_equal(problem.goal, [*scenario.goal[:2], 0.0])
    # IRPA's sensor strategies cost a backtracking pass of many long Drake-checked links; off here.
    options = {"use_sensors": False} if planner == "irpa" else {}
    result = make_planner(planner, rng=np.random.default_rng(0), **options).solve(problem, TimeLimit(15.0))
    assert result.success, result.status
    path = np.asarray(result.path)
    np.testing.assert_allclose(path[0], problem.start)
    assert np.linalg.norm(path[-1] - problem.goal) <= problem.goal_tolerance
    assert problem.space.contains(path).all()
    assert _edges_free_at_a_finer_step(problem, path)
    assert _footprint_clear(scenario, path)


def test_irpa_deploys_on_the_bases_x_and_y_when_the_scenario_lists_no_sensors():
    from pathlib import Path

    from ptm_drake.planners.irpa import IRPAOptions, auto_sensor_deployment
    from ptm_drake.sensors import grid_resolution, grid_shape

    scene = Path(__file__).resolve().parents[1] / "benchmarks" / "experiments" / "held-out" / "bugtrap-u-wall-reversed.yaml"
    problem = make_scenario_drake_problem(scene)
    assert problem.sensors is None and problem.workspace_axes == (0, 1)
    checks = problem.validity.state_checks

    field = auto_sensor_deployment(problem, IRPAOptions())

    assert field.axes == (0, 1) and len(field) == 12
    assert problem.space.contains(np.c_[field.positions, np.zeros(12)]).all()
    radius = IRPAOptions().resolve(problem.space).auto_sensor_radius
    lower, upper = problem.space.lower[:2], problem.space.upper[:2]
    cells = int(np.prod(grid_shape(lower, upper, grid_resolution(lower, upper, radius=radius))))
    assert problem.validity.state_checks - checks == cells  # Drake checks of the (x, y) grid alone
    arm = make_scenario_drake_problem(scene, joints="arm", goal=[-1.57, 1.3, 0.3, 0.0, 0.0, 0.0])
    assert arm.workspace_axes is None


def test_a_base_problem_carries_the_scenarios_sensors_on_x_and_y(paper_2d_problem):
    field = paper_2d_problem.sensors
    toy = build_problem(load_scenario("paper-2d")).sensors
    assert field.axes == (0, 1) and len(field) == len(toy) > 0
    np.testing.assert_array_equal(field.positions, toy.positions[:, :2])
    x = toy.positions[0, :2]
    assert field.covered(np.array([[x[0], x[1], 2.0]]))[0]


def test_the_problem_is_the_scenario_snapshot_at_time():
    # A circle moving onto the start: fine at t = 0, the start collides at t = 4.
    scenario = parse_scenario({"dim": 2, "bounds": [[0, 20], [0, 10]], "start": [5, 5], "goal": [15, 5],
                               "dynamic_obstacles": [{"type": "circle", "center": [1, 5], "radius": 0.5,
                                                      "velocity": [1, 0]}]}, "snap.yaml")
    dut = make_scenario_drake_problem(scenario, time=0.0)
    assert dut.validity.is_valid(np.array([[5.0, 5.0, 0.0]]))[0]
    assert not dut.validity.is_valid(np.array([[1.0, 5.0, 0.0]]))[0]
    with pytest.raises(ValueError, match=r"start configuration .* collides .* t = 4: .*dynamic_obstacles\[0\]"):
        make_scenario_drake_problem(scenario, time=4.0)


def test_a_colliding_start_or_goal_is_a_clear_error():
    with pytest.raises(ValueError, match=r"start configuration \[7.0, 12.0, 0.0\] collides .* scenario/obstacles\[8\]"):
        make_scenario_drake_problem("paper-2d", start=[7.0, 12.0, 0.0])
    with pytest.raises(ValueError, match=r"goal configuration .* collides .* scenario/obstacles\[0\]"):
        make_scenario_drake_problem("paper-2d", goal=[1.2, 5.0, 0.0])
    with pytest.raises(ValueError, match="outside the planning space"):
        make_scenario_drake_problem("paper-2d", start=[-1.0, 5.0, 0.0])
    with pytest.raises(ValueError, match="goal is required"):
        make_scenario_drake_problem("paper-2d", joints="arm")


def test_arm_and_all_problems_have_the_right_spaces():
    arm = make_scenario_drake_problem("paper-2d", joints="arm", base_pose=(5.0, 5.0, 0.0),
                                      goal=[0.5, -1.0, 2.6, 0.0, 0.0, 0.0])
    assert arm.space.dim == 6 and arm.goal_tolerance == 0.1
    np.testing.assert_allclose(arm.start, FOLDED_ARM)
    both = make_scenario_drake_problem("paper-3d", joints="all")
    assert both.space.dim == 9
    np.testing.assert_allclose(both.start, [1.0, 1.0, 0.0, *FOLDED_ARM])
    np.testing.assert_allclose(both.space.lower[:2], [0.0, 0.0])
    np.testing.assert_allclose(both.space.upper[:2], [20.0, 20.0])


def test_sampled_poses_hold_the_last_sample():
    from pydrake.geometry import SceneGraph
    from pydrake.systems.analysis import Simulator

    from ptm_drake.scenario import load_scenario
    from ptm_drake.systems.scene import DynamicObstacleGeometry

    scenario = load_scenario("paper-3d")
    dut = DynamicObstacleGeometry(scene_graph=SceneGraph(), scenario=scenario, pose_period=0.1)
    simulator = Simulator(dut)
    simulator.AdvanceTo(0.25)  # samples at 0, 0.1, 0.2
    context = simulator.get_context()
    poses = dut.GetOutputPort("geometry_pose").Eval(context)
    held = np.array([poses.value(f).translation() for f in dut.frame_ids()])
    assert np.allclose(held, dut.centre_at(0.2)) and not np.allclose(held, dut.centre_at(0.25))
    assert np.allclose(dut._fast_centres(0.25), dut.centre_at(0.25))


def test_sampled_poses_with_no_moving_obstacle():
    from pydrake.geometry import SceneGraph
    from pydrake.systems.analysis import Simulator

    from ptm_drake.scenario import load_scenario
    from ptm_drake.systems.scene import DynamicObstacleGeometry

    dut = DynamicObstacleGeometry(scene_graph=SceneGraph(), scenario=load_scenario("paper-2d"), pose_period=0.1)
    simulator = Simulator(dut)
    simulator.AdvanceTo(0.25)
    assert dut.frame_ids() == () and dut._fast_centres(0.25).shape == (0, 3)
    assert dut.GetOutputPort("obstacles").Eval(simulator.get_context()).count == 13
