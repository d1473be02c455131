"""Drake port hygiene of the LeafSystems of systems/: declared feedthrough, docstring ports,
the closed loop's dependency graph, and Context independence of the planner.

Each system's direct feedthrough is the set of (input index, output index)
pairs for which ``HasDirectFeedthrough`` holds (pydrake has no
``GetDirectFeedthroughs``), compared with an explicit expected set written
with port names, one line of reason per pair or per empty set.
"""

from __future__ import annotations

import dataclasses
import inspect
import re

import numpy as np
import pytest
import yaml
from pydrake.multibody.plant import (
    AddMultibodyPlantSceneGraph,
    DiscreteContactApproximation,
    MultibodyPlant,
)
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder

from ptm_drake.geometry import ObstacleSet, Sphere
from ptm_drake.scenario import parse_scenario
from ptm_drake.sensors import FREE, OCCUPIED, OccupancyGrid, SensorField
from ptm_drake.systems.barrier_torque import BarrierPenaltyTorque
from ptm_drake.systems.ddr_drive import DdrBaseController, DdrTractionForces, DriveConfig, configure_robot_plant
from ptm_drake.systems.governor import SafetyGovernorSystem
from ptm_drake.systems.irpa_planner import IrpaPlannerConfig, IrpaPlannerSystem
from ptm_drake.systems.robot import add_ddr_arm
from ptm_drake.systems.mobile_manipulation import CameraFollower
from ptm_drake.systems.safety import MarkovSafetyMonitorSystem
from ptm_drake.systems.scene import DynamicObstacleGeometry, RobotObstacleDistance, add_dynamic_obstacles
from ptm_drake.systems.sensor_map import SensorMapSystem
from conftest import ROOM



# --------------------------------------------------------------------------- helpers


def feedthroughs(system) -> set[tuple[int, int]]:
    """Every (input index, output index) with direct feedthrough."""
    return {(i, o) for i in range(system.num_input_ports()) for o in range(system.num_output_ports())
            if system.HasDirectFeedthrough(i, o)}


def pairs(system, named) -> set[tuple[int, int]]:
    """(input name, output name) pairs as (input index, output index)."""
    return {(int(system.GetInputPort(i).get_index()), int(system.GetOutputPort(o).get_index())) for i, o in named}


def docstring_ports(cls) -> tuple[list[str], list[str]]:
    """The input and output port names of the class docstring's ``.. pydrake_system::`` block."""
    doc = inspect.getdoc(cls)
    match = re.search(r"\.\. pydrake_system::\n\n((?:    .*\n|\n)+)", doc + "\n")
    assert match, f"{cls.__name__} has no pydrake_system block"
    block = yaml.safe_load(inspect.cleandoc(match.group(1)))
    assert block["name"] == cls.__name__
    return list(block.get("input_ports") or []), list(block.get("output_ports") or [])


def declared_ports(system) -> tuple[list[str], list[str]]:
    return ([system.get_input_port(i).get_name() for i in range(system.num_input_ports())],
            [system.get_output_port(i).get_name() for i in range(system.num_output_ports())])


def planner(**kw) -> IrpaPlannerSystem:
    """As tests/test_closed_loop.py builds it (an 8 m x 6 m map at 0.1 m, goal (7, 4.5))."""
    start_pose = kw.pop("start_pose", (1.0, 1.0, 0.0))
    clock = {"clock_period": kw.pop("clock_period")} if "clock_period" in kw else {}
    grid = OccupancyGrid(np.zeros(2), 0.1, (80, 60), np.ones((80, 60), dtype=bool))
    return IrpaPlannerSystem(grid=grid, goal=[7.0, 4.5], config=IrpaPlannerConfig(**kw),
                             sensors=SensorField(np.zeros((0, 2)), np.zeros(0)), start_pose=start_pose, **clock)


def sensor_map(onboard_radius=0.0) -> SensorMapSystem:
    """As tests/test_sensor_map_system.py builds it."""
    grid = OccupancyGrid(np.zeros(2), 1.0, (20, 10), np.ones((20, 10), dtype=bool))
    return SensorMapSystem(sensors=SensorField([[5.0, 5.0]], [4.0]), grid=grid, period=0.1,
                           onboard_radius=onboard_radius)


def drive_plant():
    """As tests/test_ddr_drive.py's make_plant: a discrete SAP plant with the configured robot."""
    config = DriveConfig()
    plant = MultibodyPlant(config.time_step)
    plant.set_discrete_contact_approximation(DiscreteContactApproximation.kSap)
    robot = add_ddr_arm(plant)
    configure_robot_plant(plant, robot, config)
    plant.Finalize()
    return plant, robot


def scene_plant():
    """The robot in a plant registered with a SceneGraph (as tests/test_barrier_torque.py's build)."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 1e-3)
    robot = add_ddr_arm(plant)
    plant.set_discrete_contact_approximation(DiscreteContactApproximation.kSap)
    plant.Finalize()
    return builder, plant, scene_graph, robot


def moving_scenario():
    return parse_scenario({"dim": 2, "bounds": [[-20, 20], [-20, 20]], "start": [0, 8], "goal": [5, 8],
                           "dynamic_obstacles": [{"type": "circle", "center": [-2.0, 0.0], "radius": 0.3,
                                                  "velocity": [1.0, 0.0]}]}, "moving.yaml")


def lstm_predictor():
    pytest.importorskip("torch")
    from ptm_drake.systems.lstm_predictor import ClassificationLstmPredictor

    return ClassificationLstmPredictor(goal=[18.0, 10.0], lower=[0.0, 0.0], upper=[20.0, 20.0], step_max=0.2)


# --------------------------------------------------------------------------- the systems and their patterns


def _cases():
    """(id, factory, expected feedthrough as (input name, output name) pairs)."""
    return [
        # The planner reads its inputs only in the periodic update; the outputs read state, time, parameters.
        ("irpa_planner", lambda: planner(), set()),
        # Without a start pose the held reference before the first plan is the base's current pose.
        ("irpa_planner_no_start", lambda: planner(start_pose=None), {("base_state", "base_reference")}),
        # Governed: speed_scale is read by the clock's update, replan_request and limit_scale by the
        # planning update; base_reference reads the clock's state.
        ("irpa_planner_governed", lambda: planner(clock_period=0.05), set()),
        # The governor's outputs are its discrete state; the monitor's outputs are read by its update.
        ("safety_governor", lambda: SafetyGovernorSystem(), set()),
        ("safety_governor_stop_check", lambda: SafetyGovernorSystem(stop_check=True), set()),
        # The map is state; obstacles (and the onboard sensor's position) are read by the update only.
        ("sensor_map", lambda: sensor_map(), set()),
        ("sensor_map_onboard", lambda: sensor_map(3.0), set()),
        # Markov outputs read the count state; the safety curve is a pure function of the three inputs.
        ("markov_monitor", lambda: MarkovSafetyMonitorSystem(goal=[10.0, 0.0]),
         {("clearance", "safety_radius"), ("position", "safety_radius"), ("predicted_position", "safety_radius"),
          ("position", "equilibrium_error"), ("predicted_position", "equilibrium_error"),
          ("clearance", "predicted_safe"), ("position", "predicted_safe"), ("predicted_position", "predicted_safe")}),
        # Without a goal k_t is the constant 0: equilibrium_error reads no input.
        ("markov_monitor_no_goal", lambda: MarkovSafetyMonitorSystem(),
         {("clearance", "safety_radius"), ("position", "safety_radius"), ("predicted_position", "safety_radius"),
          ("clearance", "predicted_safe"), ("position", "predicted_safe"), ("predicted_position", "predicted_safe")}),
        # period 0: the torque is computed from the plant state and the geometry query at every evaluation.
        # The three outputs share that one evaluation.
        ("barrier_torque_direct", lambda: _barrier_torque(0.0),
         {(i, o) for i in ("plant_state", "geometry_query") for o in ("arm_torque", "base_force", "wheel_torque")}),
        # period > 0: a zero-order hold, the output is the discrete state.
        ("barrier_torque_held", lambda: _barrier_torque(0.01), set()),
        # The traction force is a function of the plant state.
        ("ddr_traction", lambda: DdrTractionForces(**dict(zip(("plant", "robot"), drive_plant()))),
         {("plant_state", "generalized_force")}),
        # The wheel command is held discrete state.
        ("ddr_base_controller", lambda: DdrBaseController(), set()),
        # No inputs: the poses and the obstacle set are functions of time (or of the sampled state).
        ("dynamic_obstacles", lambda: _dynamic_obstacles(None), set()),
        ("dynamic_obstacles_sampled", lambda: _dynamic_obstacles(0.01), set()),
        # The distance and its witness point come from the query; the running minimum is state.
        ("robot_obstacle_distance", lambda: _robot_obstacle_distance(),
         {("geometry_query", "min_signed_distance"), ("geometry_query", "closest_obstacle_point")}),
        # Measuring only the named bodies changes nothing of that.
        ("robot_obstacle_distance_arm", lambda: _robot_obstacle_distance(bodies=("forearm_link",)),
         {("geometry_query", "min_signed_distance"), ("geometry_query", "closest_obstacle_point")}),
        # No outputs: a publish event sends the camera pose to Meshcat.
        ("camera_follower", lambda: CameraFollower(meshcat=_NoMeshcat()), set()),
        # The LSTM's outputs are functions of its buffer (discrete state).
        ("lstm_predictor", lstm_predictor, set()),
        # The predicted next position is a pure function of the state, the reference and the LSTM's class.
        ("robot_next_position", lambda: _next_position(),
         {("base_state", "predicted_position"), ("base_reference", "predicted_position"),
          ("predicted_class", "predicted_position")}),
        # The predictive planner reads the prediction in its update only, as it reads the map.
        ("irpa_planner_predictive", lambda: _predictive_planner(), set()),
        # The tracks are state; the obstacles and the onboard position are read by the update only.
        ("obstacle_tracker", lambda: _obstacle_tracker(0.0), set()),
        ("obstacle_tracker_onboard", lambda: _obstacle_tracker(3.0), set()),
        # Whether a stop would stand in a predicted sweep: a function of the prediction and the position.
        ("swept_stop", lambda: _swept_stop(),
         {("predicted_obstacles", "stop_swept"), ("position", "stop_swept")}),
    ]


def _swept_stop():
    from ptm_drake.systems.obstacle_predictor import SweptStopSystem

    return SweptStopSystem(clearance=0.65, horizon=1.5, step=0.1)


def _next_position():
    from ptm_drake.systems.lstm_predictor import RobotNextPosition

    return RobotNextPosition(dt=0.05, period=0.05)


def _predictive_planner():
    from ptm_drake.obstacle_prediction import ObstaclePredictionConfig

    grid = OccupancyGrid(np.zeros(2), 0.1, (80, 60), np.ones((80, 60), dtype=bool))
    return IrpaPlannerSystem(grid=grid, goal=[7.0, 4.5], sensors=SensorField(np.zeros((0, 2)), np.zeros(0)),
                             start_pose=(1.0, 1.0, 0.0), prediction=ObstaclePredictionConfig())


def _obstacle_tracker(onboard_radius):
    from ptm_drake.systems.obstacle_predictor import ObstacleTrackerSystem

    return ObstacleTrackerSystem(sensors=SensorField([[5.0, 5.0]], [4.0]), static_spheres=0, static_boxes=0,
                                 dim=2, onboard_radius=onboard_radius)


def _barrier_torque(period):
    _, plant, _, robot = scene_plant()
    return BarrierPenaltyTorque(plant=plant, robot=robot, safe_distance=0.2, gain=50.0, period=period)


def _dynamic_obstacles(pose_period):
    _, plant, scene_graph, _ = scene_plant()
    return DynamicObstacleGeometry(scene_graph=scene_graph, scenario=moving_scenario(), pose_period=pose_period)


def _robot_obstacle_distance(bodies=None):
    builder, plant, scene_graph, robot = scene_plant()
    add_dynamic_obstacles(builder, scene_graph=scene_graph, scenario=moving_scenario())
    return RobotObstacleDistance(plant=plant, scene_graph=scene_graph, robot=robot, bodies=bodies)


class _NoMeshcat:
    """Stands in for a Meshcat (the port tests never publish)."""

    def SetCameraPose(self, **kwargs):
        raise AssertionError("not called by the port tests")


CASES = _cases()


@pytest.mark.parametrize("factory, expected", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_direct_feedthrough_is_what_the_calc_reads(factory, expected):
    system = factory()
    assert feedthroughs(system) == pairs(system, expected)


@pytest.mark.parametrize("factory", [c[1] for c in CASES], ids=[c[0] for c in CASES])
def test_docstring_lists_the_declared_ports(factory):
    system = factory()
    doc_inputs, doc_outputs = docstring_ports(type(system))
    inputs, outputs = declared_ports(system)
    assert outputs == doc_outputs
    # Optional inputs (SensorMapSystem's sensor_position, the governed planner's three, the
    # planner's predicted_obstacles, the governor's stop_swept) are listed but declared only when used.
    assert [name for name in doc_inputs if name in inputs] == inputs
    assert set(doc_inputs) - set(inputs) <= {"sensor_position", "speed_scale", "replan_request", "limit_scale",
                                             "predicted_obstacles", "stop_swept"}


def test_every_leaf_system_of_systems_is_covered():
    from pathlib import Path

    import ptm_drake.systems

    found = {match for path in sorted(Path(ptm_drake.systems.__file__).parent.glob("*.py"))
             for match in re.findall(r"^class (\w+)\((?:\w+\.)*LeafSystem\)", path.read_text(), re.MULTILINE)}
    covered = set()
    for _, factory, _ in CASES:
        try:
            covered.add(type(factory()).__name__)
        except pytest.skip.Exception:
            covered.add("ClassificationLstmPredictor")
    assert found == covered


def test_outputs_without_feedthrough_evaluate_with_no_input_connected():
    # The planner's outputs, the sensor map and the held barrier torque read no input.
    dut = planner()
    context = dut.CreateDefaultContext()
    assert np.allclose(dut.GetOutputPort("base_reference").Eval(context), [1, 1, 0, 0, 0])
    assert np.allclose(dut.GetOutputPort("arm_reference").Eval(context), [0.0, -1.0, 2.6, 0.0, 0.0, 0.0])
    assert dut.GetOutputPort("replan_count").Eval(context)[0] == 0
    assert dut.GetOutputPort("goal_reached").Eval(context)[0] == 0
    assert dut.GetOutputPort("planner_state").Eval(context).trajectory is None
    smap = sensor_map(3.0)
    assert (smap.GetOutputPort("occupancy_map").Eval(smap.CreateDefaultContext()) == -1).all()
    held = _barrier_torque(0.01)
    for name, size in (("arm_torque", 6), ("base_force", 3), ("wheel_torque", 2)):
        assert np.array_equal(held.GetOutputPort(name).Eval(held.CreateDefaultContext()), np.zeros(size))
    governed = planner(clock_period=0.05)
    assert np.allclose(governed.GetOutputPort("base_reference").Eval(governed.CreateDefaultContext()), [1, 1, 0, 0, 0])


def test_the_state_output_ports_return_copies():
    smap = sensor_map()
    context = smap.CreateDefaultContext()
    smap.GetInputPort("obstacles").FixValue(context, ObstacleSet(2, [Sphere((5.0, 5.0), 1.5)]))
    Simulator(smap, context).AdvanceTo(0.05)
    m = smap.GetOutputPort("occupancy_map").Eval(context)
    m[:] = 7  # a consumer scribbling on its input does not reach the state
    assert not (context.get_abstract_state(0).get_value() == 7).any()


# --------------------------------------------------------------------------- the closed loop


def _algebraic_loop(diagram: Diagram):
    """A cycle of (system, port) nodes through connections and direct feedthroughs, or None."""
    edges: dict = {}
    for (dst, i), (src, o) in diagram.connection_map().items():
        edges.setdefault(("out", src.get_name(), int(o)), []).append(("in", dst.get_name(), int(i)))
    for system in diagram.GetSystems():
        for i, o in feedthroughs(system):
            edges.setdefault(("in", system.get_name(), i), []).append(("out", system.get_name(), o))
    return _find_cycle(edges)


def _find_cycle(edges: dict):
    """A cycle [n0, n1, ..., n0] of the directed graph ``edges`` (node -> successors), or None."""
    colour: dict = {}
    path: list = []

    def visit(node):
        colour[node] = 1
        path.append(node)
        for nxt in edges.get(node, ()):
            if colour.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in colour:
                cycle = visit(nxt)
                if cycle:
                    return cycle
        colour[node] = 2
        path.pop()
        return None

    for node in list(edges):
        if node not in colour:
            cycle = visit(node)
            if cycle:
                return cycle
    return None


@pytest.fixture(scope="module")
def closed_loop():
    from ptm_drake.systems.closed_loop import SimulationConfig, build_closed_loop

    config = dataclasses.replace(SimulationConfig(), duration=1.0, map_resolution=0.1,
                                 predictor=_has_torch())
    return build_closed_loop(parse_scenario(ROOM, "room"), config=config)


def _has_torch() -> bool:
    try:
        import torch  # noqa: F401
    except ImportError:
        return False
    return True


def test_the_predictive_closed_loop_has_no_algebraic_loop_and_the_reactive_one_no_tracker(closed_loop):
    from ptm_drake.systems.closed_loop import SimulationConfig, build_closed_loop

    assert closed_loop.tracker is None and not closed_loop.planner.HasInputPort("predicted_obstacles")
    config = dataclasses.replace(SimulationConfig(), duration=1.0, map_resolution=0.1, predictor=_has_torch(),
                                 predict_obstacles=True)
    predictive = build_closed_loop(parse_scenario(ROOM, "room"), config=config)
    assert _algebraic_loop(predictive.diagram) is None
    assert feedthroughs(predictive.tracker) == set()
    def named(loop):  # (loggers have generated names)
        return {s.get_name() for s in loop.diagram.GetSystems() if not s.get_name().startswith("drake/")}

    # The same Diagram, with the tracker (and, the monitor acting, the governor's swept-stop check).
    assert named(predictive) - named(closed_loop) == {"obstacle_tracker", "swept_stop"}
    assert named(closed_loop) <= named(predictive)


def test_the_closed_loop_has_no_algebraic_loop(closed_loop):
    # DiagramBuilder.Build() already refuses algebraic loops; this walks the graph itself.
    assert _algebraic_loop(closed_loop.diagram) is None
    # The planner and the sensor map cut every direct path through them.
    assert feedthroughs(closed_loop.planner) == set()
    assert feedthroughs(closed_loop.sensor_map) == set()
    context = closed_loop.diagram.CreateDefaultContext()
    planner_context = closed_loop.planner.GetMyContextFromRoot(context)
    assert closed_loop.planner.GetOutputPort("base_reference").Eval(planner_context).shape == (5,)


def test_the_graph_walk_finds_a_cycle():
    edges = {"a": ["b"], "b": ["c"], "c": ["a", "d"]}
    assert _find_cycle(edges) == ["a", "b", "c", "a"]
    assert _find_cycle({"a": ["b"], "b": ["c"], "d": ["c"]}) is None


def test_the_planner_cuts_a_loop_through_base_state_only_with_a_start_pose():
    from pydrake.systems.primitives import MatrixGain

    def wire(dut):
        # base_reference fed back as base_state (x, y, theta; speeds from v, omega: nonsense, but a loop).
        builder = DiagramBuilder()
        builder.AddNamedSystem("planner", dut)
        back = builder.AddNamedSystem("back", MatrixGain(np.eye(6, 5)))
        builder.Connect(dut.GetOutputPort("base_reference"), back.get_input_port())
        builder.Connect(back.get_output_port(), dut.GetInputPort("base_state"))
        builder.ExportInput(dut.GetInputPort("occupancy_map"))
        return builder

    assert _algebraic_loop(wire(planner()).Build()) is None
    with pytest.raises(RuntimeError, match="[Aa]lgebraic loop"):
        wire(planner(start_pose=None)).Build()


# --------------------------------------------------------------------------- two contexts, one planner


def _run(dut, context, occupancy, base, until):
    dut.GetInputPort("occupancy_map").FixValue(context, occupancy)
    dut.GetInputPort("base_state").FixValue(context, base)
    simulator = Simulator(dut, context)
    simulator.AdvanceTo(until)
    return simulator


def _summary(dut, context):
    state = dut.GetOutputPort("planner_state").Eval(context)
    return ([(e.reason, e.status, e.refinement, e.path_length, e.refined_length) for e in state.events],
            np.array(dut.GetOutputPort("base_reference").Eval(context)))


def test_two_contexts_of_one_planner_are_independent():
    free = np.full((80, 60), FREE, dtype=np.int8)
    walled = free.copy()
    walled[30:40, 25:60] = OCCUPIED  # a wall x in [3, 4], y in [2.5, 6]: across the route to (7, 4.5)
    base = [1.0, 1.0, 0.0, 0.0, 0.0, 0.0]

    # Each context alone, on its own system.
    solo = []
    for occupancy, goal in ((free, None), (walled, (6.0, 1.0))):
        ref = planner(max_iterations=3000)
        c = ref.CreateDefaultContext()
        if goal is not None:
            ref.set_goal(c, goal)
        _run(ref, c, occupancy, base, 0.1)
        solo.append(_summary(ref, c))

    # Both on one system, interleaved: no value passes between them through the system.
    dut = planner(max_iterations=3000)
    # (Ids, not references: pydrake's ref-cycle bookkeeping in vars() must not gain referrers.)
    before = {name: id(value) for name, value in vars(dut).items()}
    a, b = dut.CreateDefaultContext(), dut.CreateDefaultContext()
    dut.set_goal(b, (6.0, 1.0))
    sim_a = _run(dut, a, free, base, 0.05)
    sim_b = _run(dut, b, walled, base, 0.05)
    sim_a.AdvanceTo(0.1)
    sim_b.AdvanceTo(0.1)
    got = [_summary(dut, a), _summary(dut, b)]
    for (events, ref), (want_events, want_ref) in zip(got, solo):
        assert events == want_events and len(events) == 1
        assert np.array_equal(ref, want_ref)
    assert got[0][0] != got[1][0]  # different maps and goals, different plans
    assert np.allclose(dut.get_goal(a), [7.0, 4.5]) and np.allclose(dut.get_goal(b), [6.0, 1.0])
    # Nothing was stored on the system.
    assert {name: id(value) for name, value in vars(dut).items()} == before
    # Each context keeps its own map cache: evaluating b does not disturb a's.
    field_a = dut._field_cache.Eval(a).field
    dut._field_cache.Eval(b)
    assert dut._field_cache.Eval(a).field is field_a
    assert dut._field_cache.Eval(b).field is not field_a


def test_the_map_cache_keeps_its_field_while_the_map_contents_stay_the_same():
    dut = planner()
    context = dut.CreateDefaultContext()
    free = np.full((80, 60), FREE, dtype=np.int8)
    dut.GetInputPort("occupancy_map").FixValue(context, free)
    first = dut._field_cache.Eval(context).field
    dut.GetInputPort("occupancy_map").FixValue(context, free.copy())  # a new value, the same contents
    assert dut._field_cache.Eval(context).field is first
    changed = free.copy()
    changed[40, 30] = OCCUPIED
    dut.GetInputPort("occupancy_map").FixValue(context, changed)
    assert dut._field_cache.Eval(context).field is not first
    # A cloned context carries a copy of the cache: it answers for its own map.
    clone = context.Clone()
    assert np.array_equal(dut._field_cache.Eval(clone).occupancy, changed)


def test_two_contexts_of_the_barrier_torque_use_their_own_scratch():
    builder, plant, scene_graph, robot = scene_plant()
    dut = builder.AddSystem(BarrierPenaltyTorque(plant=plant, robot=robot, safe_distance=0.2, gain=50.0))
    builder.Connect(plant.get_state_output_port(), dut.GetInputPort("plant_state"))
    builder.Connect(scene_graph.get_query_output_port(), dut.GetInputPort("geometry_query"))
    diagram = builder.Build()
    contexts = [diagram.CreateDefaultContext() for _ in range(2)]
    scratches = [dut._scratch.Eval(dut.GetMyContextFromRoot(c)) for c in contexts]
    assert scratches[0] is not scratches[1]
    assert scratches[0].plant_context is not scratches[1].plant_context
