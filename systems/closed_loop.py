"""The closed loop: ddr_arm, the scenario's obstacles, sensors, IRPA and the trackers in one Diagram.

:func:`build_closed_loop` wires, for a scenario (in metres, or scaled to
metres by ``SimulationConfig.metres_per_unit``):

* a discrete (SAP) :class:`MultibodyPlant` with the robot
  (``urdf/ddr_arm.urdf``) and the scenario's static obstacles on the world
  body, and a :class:`SceneGraph`;
* :class:`~ptm_drake.systems.scene.DynamicObstacleGeometry`: the moving obstacles as a
  geometry source, and the true obstacle set at time t;
* :class:`~ptm_drake.systems.sensor_map.SensorMapSystem`: what the deployed sensors
  (and the robot's onboard sensor) see;
* :class:`~ptm_drake.systems.irpa_planner.IrpaPlannerSystem`: replans on that map and
  outputs the base and arm references;
* the trackers of :mod:`ptm_drake.systems.ddr_drive` (DDR base controller to wheel
  speeds, wheel-ground traction, arm PD with gravity compensation), with
  :class:`~ptm_drake.systems.barrier_torque.BarrierPenaltyTorque` added to the arm's
  actuation;
* :class:`~ptm_drake.systems.scene.RobotObstacleDistance` (Drake signed distances,
  robot vs every obstacle) feeding the
  :class:`~ptm_drake.systems.safety.MarkovSafetyMonitorSystem`, and the
  :class:`~ptm_drake.systems.lstm_predictor.ClassificationLstmPredictor` on the robot's
  recent positions;
* loggers of the base state and the monitors, and optionally a
  :class:`MeshcatVisualizer` (with a recording for a static HTML page).

:func:`simulate` runs it to the goal (or the time limit) with a progress bar
and returns a :class:`SimulationResult` (time to goal, replans, minimum
signed distance over the run, real-time factor, logs).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

_log = logging.getLogger(__name__)

__all__ = ["SimulationConfig", "ClosedLoop", "SimulationResult", "build_closed_loop", "simulate", "map_resolution",
           "MAP_RESOLUTION"]

from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import AffineSystem, LogVectorOutput

from ptm_drake.config import load_config
from ptm_drake.governor import GovernorParams
from ptm_drake.markov import MarkovSafetyParams, SafetyCurveParams
from ptm_drake.obstacle_prediction import ObstaclePredictionConfig
from ptm_drake.scenario import Scenario, build_problem
from ptm_drake.sensors import OccupancyGrid, SensorField
from ptm_drake.systems.barrier_torque import BarrierPenaltyTorque
from ptm_drake.systems.ddr_drive import DriveConfig, add_robot_control, configure_robot_plant
from ptm_drake.systems.governor import SafetyGovernorSystem
from ptm_drake.systems.irpa_planner import IrpaPlannerConfig, IrpaPlannerSystem, PlannerState
from ptm_drake.systems.lstm_predictor import ClassificationLstmPredictor, RobotNextPosition
from ptm_drake.systems.mobile_manipulation import CameraFollower, add_part_distances, carried_arm, robot_envelope
from ptm_drake.systems.robot import add_ddr_arm, default_configuration
from ptm_drake.systems.safety import MarkovSafetyMonitorSystem
from ptm_drake.systems.scene import FAR_DISTANCE, RobotObstacleDistance, add_dynamic_obstacles, add_scenario_geometry
from ptm_drake.systems.sensor_map import SensorMapSystem


@dataclass(frozen=True)
class SimulationConfig:
    """Everything a closed-loop run needs besides the scenario (YAML-loadable, :func:`load`)."""

    metres_per_unit: float = 1.0
    """Scale of the scenario's coordinates (a scenario in map units becomes metres)."""
    duration: float = 60.0
    """Simulated-time limit (s): the run stops there if the goal was not reached."""
    extrude_height: float = 1.5
    """Height (m) of a 2D scenario's obstacles."""
    map_resolution: float | None = None
    """Cell size (m) of the sensor map. None: sized from the scene, ``MAP_RESOLUTION`` (0.25 m)
    unless the bounds then need more than ``ptm_drake.sensors.GRID_CELLS[dim]`` cells (2^16 in
    2D, 2^18 in 3D), else the size that tiles them in that many (:func:`map_resolution`). An
    explicit one needing more than ``ptm_drake.sensors.MAX_GRID_CELLS`` cells is refused."""
    sensor_period: float = 0.2
    onboard_sensor_radius: float = 3.0
    """The robot's own sensor (m); 0 for the paper's fixed sensors only."""
    known_map: bool = True
    """The scenario's static obstacles are known from the start (the sensor map's prior: their
    cells OCCUPIED, the rest UNKNOWN until a sensor sees it), so the first plan avoids them;
    False: the robot knows nothing until its sensors see (docs/simulation.md)."""
    known_obstacles_exact: bool = True
    """With ``known_map``: the planner keeps the known static obstacles' exact footprints, not
    their cells (a rasterized obstacle reaches up to a cell diagonal beyond its surface and
    closes passages the robot fits through); False: their cells, as the sensor map has them."""
    onboard_sensor_height: float = 0.5
    obstacle_pose_period: float = 0.01
    """Moving obstacles' poses are sampled this often (s; zero-order hold, ptm_drake.systems.scene)."""
    planner: IrpaPlannerConfig = field(default_factory=IrpaPlannerConfig)
    drive: DriveConfig = field(default_factory=DriveConfig)
    barrier_gain: float = 20.0
    """P^k (N) of the barrier penalty (arm torques and the base's wheel torques); 0 switches it off."""
    barrier_safe_distance: float = 0.3
    """d_safe (m) of the barrier: its extended areas around obstacles."""
    barrier_on_base: bool = True
    """Add the barrier's wheel torques (the base's share of P(ch(q))) to the wheel motors."""
    arm_pose: tuple[float, ...] | None = None
    """The arm's reference while the base drives (6 joint angles, rad); None: folded. The planner
    plans the base as the disc and height band that hold the robot in this pose (docs/barrier.md)."""
    camera_follow: bool = True
    """In a live Meshcat view, keep the camera behind the robot (a recording keeps the overview)."""
    monitor_period: float = 0.05
    """Markov monitor and distance logging period (s)."""
    markov_margin: float = 0.5
    monitor_acts: bool = True
    """The monitor drives the robot (docs/markov.md, "The monitor acts"): a
    SafetyGovernorSystem time-scales the base trajectory, stops and replans when the
    monitor predicts unsafe, and scales the replans' limits by the safety boundary curve.
    False: the monitor only logs (the ablation)."""
    governor: GovernorParams = field(default_factory=GovernorParams)
    predictor_period: float = 0.2
    predictor: bool = True
    """Run the Classification LSTM on the robot's recent positions."""
    predictor_model: str = "pretrained"
    """The predictor's model: "pretrained" (the shipped one) or a saved model's path stem
    (e.g. one trained on ``ptm-drake dataset --source closed-loop`` data)."""
    predict_obstacles: bool = False
    """Track the moving obstacles the sensors see, predict their motion and let the planner
    replan before a predicted conflict (systems/obstacle_predictor.py); False: the reactive
    loop, the same Diagram without the tracker."""
    obstacle_prediction: ObstaclePredictionConfig = field(default_factory=ObstaclePredictionConfig)
    publish_period: float = 1.0 / 30.0
    """Meshcat publishing (and recording) period (s)."""
    log_period: float = 0.05
    seed: int = 0

    def __post_init__(self):
        for name in ("metres_per_unit", "duration", "extrude_height", "map_resolution", "sensor_period",
                     "monitor_period", "predictor_period", "publish_period", "log_period", "obstacle_pose_period"):
            v = getattr(self, name)
            if v is None and name == "map_resolution":
                continue
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        for name in ("onboard_sensor_radius", "barrier_gain", "barrier_safe_distance", "markov_margin"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0")
        if self.arm_pose is not None:
            object.__setattr__(self, "arm_pose", tuple(float(a) for a in carried_arm(self.arm_pose)))

    @classmethod
    def load(cls, path) -> "SimulationConfig":
        return load_config(cls, path)


@dataclass
class ClosedLoop:
    """A built closed loop: the diagram, its parts, and the scenario (in metres) it runs."""

    diagram: Diagram
    plant: object
    scene_graph: object
    robot: object
    scenario: Scenario
    config: SimulationConfig
    planner: IrpaPlannerSystem
    sensor_map: SensorMapSystem
    distance: RobotObstacleDistance
    monitor: MarkovSafetyMonitorSystem
    predictor: ClassificationLstmPredictor | None
    sensors: SensorField | None
    loggers: dict
    visualizer: MeshcatVisualizer | None = None
    meshcat: Meshcat | None = None
    start_pose: tuple = (0.0, 0.0, 0.0)
    governor: SafetyGovernorSystem | None = None
    """The monitor's governor (``SimulationConfig.monitor_acts``), else None."""
    tracker: object | None = None
    """The ObstacleTrackerSystem (``SimulationConfig.predict_obstacles``), else None."""
    next_position: object | None = None
    """The RobotNextPosition feeding the monitor (``SimulationConfig.predictor``), else None."""


@dataclass
class SimulationResult:
    """What one closed-loop run measured (see docs/simulation.md)."""

    scenario: str
    seed: int
    reached: bool
    time_to_goal: float
    sim_time: float
    wall_time: float
    real_time_factor: float
    replans: int
    plan_failures: int
    min_signed_distance: float
    driven_length: float
    planned_length: float
    refined_length: float
    planning_wall_time: float
    final_distance_to_goal: float
    refined_plans: int
    """Plans whose B-spline refinement passed every check (the others were timed as filleted polylines)."""
    unrefined_plans: int
    refinement_change: float
    """Median over the refined plans of (refined - polyline length) / polyline length."""
    base_log: np.ndarray
    """(T, 7): t, x, y, theta, xdot, ydot, thetadot."""
    distance_log: np.ndarray
    """(T, 2): t, least signed distance robot-obstacles (m)."""
    safety_class_share: tuple
    """Share of monitor samples in Remark 1's classes (absolutely stable, relatively stable, unstable)."""
    predictor_class_share: tuple
    """Share of predictor samples per LSTM class (toward_goal, dead_end, collision, below theta)."""
    events: list
    recording: str | None = None
    monitor_replans: int = 0
    """Plans made at the governor's request (PlanEvent reason "monitor")."""
    mean_speed_scale: float = math.nan
    """Mean of the governor's speed scale over the run (nan when the monitor does not act)."""
    stopped_share: float = math.nan
    """Share of the governor's samples with speed scale 0 (stopped by the monitor)."""
    min_arm_distance: float = math.nan
    """Least signed distance (m) of the arm's bodies to the obstacles over the run."""
    min_base_distance: float = math.nan
    """Least signed distance (m) of the base's bodies (chassis, wheels, casters) to the obstacles."""
    arm_distance_log: np.ndarray | None = None
    """(T, 2): t, least signed distance arm-obstacles (m)."""
    next_position_sources: dict = field(default_factory=dict)
    """With the predictor: how many of the monitor's predicted next positions came from each
    rule of ptm_drake/next_position.py (toward_goal, dead_end, collision, fallback)."""

    def summary(self) -> dict:
        keys = ("scenario", "seed", "reached", "time_to_goal", "sim_time", "wall_time", "real_time_factor",
                "replans", "plan_failures", "min_signed_distance", "driven_length", "planned_length",
                "refined_length", "planning_wall_time", "final_distance_to_goal", "refined_plans",
                "unrefined_plans", "refinement_change", "min_arm_distance", "min_base_distance", "monitor_replans",
                "mean_speed_scale", "stopped_share")
        out = {k: getattr(self, k) for k in keys}
        out["safety_class_share"] = list(self.safety_class_share)
        out["predictor_class_share"] = list(self.predictor_class_share)
        out["recording"] = self.recording
        out["next_position_sources"] = dict(self.next_position_sources)
        return out


MAP_RESOLUTION = 0.25
"""The sensor map's cell size (m) when the scene's cell budget allows it (``SimulationConfig.map_resolution``)."""


def map_resolution(scenario: Scenario, resolution: float | None = None) -> float:
    """The sensor map's cell size for ``scenario`` (in metres): ``resolution`` if it needs at
    most ``MAX_GRID_CELLS`` cells (else :class:`~ptm_drake.sensors.GridBudgetError`, one line),
    or for None ``MAP_RESOLUTION`` when the bounds need at most ``GRID_CELLS[dim]`` cells of
    it (paper-2d: 25,296; paper-3d: 256,000), else the size that tiles them in that many."""
    from ptm_drake.sensors import GRID_CELLS, MAX_GRID_CELLS, GridBudgetError, auto_resolution, grid_cells

    auto = MAP_RESOLUTION  # a finer one would need more cells, so auto_resolution is coarser
    if grid_cells(scenario.lower, scenario.upper, auto) > GRID_CELLS.get(scenario.dim, GRID_CELLS[3]):
        auto = auto_resolution(scenario.lower, scenario.upper)
    if resolution is None:
        return auto
    n = grid_cells(scenario.lower, scenario.upper, resolution)
    if n > MAX_GRID_CELLS:
        raise GridBudgetError(f"map_resolution {resolution:g} m asks for {n:.4g} sensor-map cells over scenario "
                              f"{scenario.name}, more than the {MAX_GRID_CELLS} allowed; leave it out for the "
                              f"automatic one ({auto:.4g} m here) or give a coarser one")
    return float(resolution)


def _grid(scenario: Scenario, resolution: float) -> OccupancyGrid:
    shape = tuple(int(max(1, math.ceil((u - lo) / resolution - 1e-9)))
                  for lo, u in zip(scenario.lower, scenario.upper))
    return OccupancyGrid(np.asarray(scenario.lower, float), float(resolution), shape, np.ones(shape, dtype=bool))


def _selector(rows: int, cols: int, pairs, offset=None) -> AffineSystem:
    """y = D u + y0 with D[i, j] = w for (i, j, w) in pairs (a C++ system: no Python per step)."""
    d = np.zeros((rows, cols))
    for i, j, w in pairs:
        d[i, j] = w
    return AffineSystem(A=np.zeros((0, 0)), B=np.zeros((0, cols)), f0=np.zeros(0), C=np.zeros((rows, 0)),
                        D=d, y0=np.zeros(rows) if offset is None else np.asarray(offset, float))


def _deployed_sensors(scenario: Scenario) -> SensorField | None:
    """The scenario's sensors (an automatic deployment is computed on the map at t = 0). A
    scenario without sensors gets IRPA's count and radius, deployed once, here, on the grid a
    scenario's ``sensors: {count, radius}`` gets (``sensors.CELLS_PER_RADIUS``; IRPA's own
    deployment in 3D, timed in every solve, uses a coarser one, ``irpa.AUTO_CELLS_PER_RADIUS``):
    the planner would otherwise deploy them again at every replan."""
    problem = build_problem(scenario)
    if problem.sensors is not None:
        return problem.sensors
    from ptm_drake.planners.irpa import IRPAOptions
    from ptm_drake.sensors import deploy_greedy, occupancy_grid

    o = IRPAOptions().resolve(problem.space)  # the radius in the scene's length unit, as IRPA's own
    return deploy_greedy(occupancy_grid(problem.validity, scenario.lower, scenario.upper, o.auto_sensor_resolution,
                                        radius=o.auto_sensor_radius), o.auto_sensor_count, o.auto_sensor_radius)


def _known_map(scenario: Scenario, grid: OccupancyGrid, margin: float) -> np.ndarray:
    """The sensor map's prior: the scenario's static obstacles OCCUPIED, the rest UNKNOWN."""
    from ptm_drake.sensors import OCCUPIED, UNKNOWN, rasterize_obstacles

    static = rasterize_obstacles(scenario.environment().static, grid, margin)
    return np.where(static, OCCUPIED, UNKNOWN).astype(np.int8)


def _connect_wheel_barrier(builder, barrier, control, on: bool) -> None:
    """The barrier's wheel torques into the wheel motors (or zeros: the arm's share only)."""
    from pydrake.systems.primitives import ConstantVectorSource

    source = barrier.GetOutputPort("wheel_torque") if on else builder.AddNamedSystem(
        "no_wheel_barrier", ConstantVectorSource(np.zeros(2))).get_output_port()
    builder.Connect(source, control.wheel_torque_offset)


# -- The monitor acts (docs/markov.md): the governor between the monitor and the planner's trajectory clock.

def _clock_kwargs(config: SimulationConfig) -> dict:
    """The planner's trajectory clock, governed by the monitor when it acts (else wall time)."""
    if not config.monitor_acts:
        return {}
    return {"clock_period": config.monitor_period, "clock_offset": 0.6 * config.monitor_period}


def _curve_params(planner_cfg: IrpaPlannerConfig) -> SafetyCurveParams:
    """The monitor's safety boundary curve: k_t's length scale is the distance the robot covers
    at full speed in one planner period (docs/markov.md: "about the distance it covers in one period")."""
    return SafetyCurveParams(step=planner_cfg.limits.v_max * planner_cfg.period)


def _add_governor(builder: DiagramBuilder, *, config: SimulationConfig, monitor: MarkovSafetyMonitorSystem,
                  planner: IrpaPlannerSystem, tracker=None, clearance: float = 0.0) -> SafetyGovernorSystem:
    """The governor, fed by the monitor (and the monitor's position inputs), driving the planner.

    It updates a third of a monitor period after the monitor and the planner's clock a third after
    it, so a new sample reaches the reference within one period; its stop lasts at least one
    planner period, so the requested replan is made while the robot stands. With the obstacle
    ``tracker``, a SweptStopSystem tells it when a stop would stand in a moving obstacle's
    predicted sweep (``clearance``: the planner's inflation), and it does not stop there."""
    dt = config.monitor_period
    params = dataclasses.replace(config.governor, stop_hold=max(config.governor.stop_hold,
                                                                config.planner.period + dt))
    governor = builder.AddNamedSystem("safety_governor", SafetyGovernorSystem(
        params=params, period=dt, offset=0.3 * dt, dim=2, stop_check=tracker is not None))
    for name in ("safety_class", "leave_probability", "predicted_safe", "safety_radius", "equilibrium_error"):
        builder.Connect(monitor.GetOutputPort(name), governor.GetInputPort(name))
    for name in ("position", "predicted_position"):
        builder.ConnectToSame(monitor.GetInputPort(name), governor.GetInputPort(name))
    if tracker is not None:
        from ptm_drake.systems.obstacle_predictor import SweptStopSystem

        p = config.obstacle_prediction
        swept = builder.AddNamedSystem("swept_stop", SweptStopSystem(
            clearance=clearance, horizon=p.horizon, step=p.check_step, dim=2))
        builder.Connect(tracker.GetOutputPort("predicted_obstacles"), swept.GetInputPort("predicted_obstacles"))
        builder.ConnectToSame(monitor.GetInputPort("position"), swept.GetInputPort("position"))
        builder.Connect(swept.GetOutputPort("stop_swept"), governor.GetInputPort("stop_swept"))
    for name in ("speed_scale", "replan_request", "limit_scale"):
        builder.Connect(governor.GetOutputPort(name), planner.GetInputPort(name))
    return governor


def build_closed_loop(scenario: Scenario, *, config: SimulationConfig = SimulationConfig(),
                      meshcat: Meshcat | None = None, record: bool = False) -> ClosedLoop:
    """The closed-loop Diagram for ``scenario`` (see the module docstring)."""
    if scenario.dim not in (2, 3):
        raise ValueError(f"scenario {scenario.name}: dim must be 2 or 3")
    if config.metres_per_unit != 1.0:
        scenario = scenario.scaled(config.metres_per_unit)
    resolution = map_resolution(scenario, config.map_resolution)
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(config.drive.plant_config(), builder)
    robot = add_ddr_arm(plant)
    add_scenario_geometry(plant, scenario=scenario, extrude_height=config.extrude_height)
    configure_robot_plant(plant, robot, config.drive)
    plant.Finalize()
    control = add_robot_control(builder, plant=plant, robot=robot, config=config.drive)
    obstacles = add_dynamic_obstacles(builder, scene_graph=scene_graph, scenario=scenario,
                                      extrude_height=config.extrude_height,
                                      pose_period=config.obstacle_pose_period)
    sensors, grid, sensor_map, sensor_pose, prior = _add_sensor_map(builder, scenario, config, resolution,
                                                                    obstacles, control)
    goal = np.asarray(scenario.goal, float)[:2]
    start = np.asarray(scenario.start, float)[:2]
    start_pose = (float(start[0]), float(start[1]), float(math.atan2(goal[1] - start[1], goal[0] - start[0])))
    planner, planner_cfg, tracker = _add_planner(builder, scenario, config, grid=grid, sensors=sensors,
                                                 obstacles=obstacles, sensor_map=sensor_map, sensor_pose=sensor_pose,
                                                 control=control, start_pose=start_pose, prior=prior)
    _add_barrier(builder, config, plant=plant, robot=robot, scene_graph=scene_graph, control=control,
                 obstacles=obstacles)
    distance = builder.AddNamedSystem("robot_obstacle_distance", RobotObstacleDistance(
        plant=plant, scene_graph=scene_graph, robot=robot, max_distance=5.0, period=config.monitor_period))
    builder.Connect(scene_graph.get_query_output_port(), distance.GetInputPort("geometry_query"))
    monitor, predictor, next_position, governor = _add_monitor(
        builder, scenario, config, planner_cfg=planner_cfg, control=control, distance=distance, planner=planner,
        sensors=sensors, tracker=tracker)
    loggers = _add_loggers(builder, config, control=control, distance=distance, monitor=monitor,
                           governor=governor, predictor=predictor, plant=plant, scene_graph=scene_graph, robot=robot)
    visualizer = None
    if meshcat is not None:
        visualizer = _add_meshcat(builder, scenario, config, meshcat=meshcat, record=record,
                                  scene_graph=scene_graph, control=control)
    diagram = builder.Build()
    diagram.set_name(f"closed_loop[{scenario.name}]")
    loop = ClosedLoop(diagram=diagram, plant=plant, scene_graph=scene_graph, robot=robot, scenario=scenario,
                      config=config, planner=planner, sensor_map=sensor_map, distance=distance, monitor=monitor,
                      predictor=predictor, sensors=sensors, loggers=loggers, visualizer=visualizer,
                      meshcat=meshcat, start_pose=start_pose, governor=governor,
                      tracker=tracker, next_position=next_position)
    loop.record = bool(record and visualizer is not None)
    return loop


def _add_sensor_map(builder, scenario: Scenario, config: SimulationConfig, resolution: float, obstacles, control):
    """The deployed sensors, the map's grid, the SensorMapSystem, the onboard sensor's position
    (None without one) and the map's prior (None without ``known_map``)."""
    dim = scenario.dim
    sensors = _deployed_sensors(scenario)
    grid = _grid(scenario, resolution)
    half_diagonal = 0.5 * resolution * math.sqrt(dim)
    prior = _known_map(scenario, grid, half_diagonal) if config.known_map else None
    sensor_map = builder.AddNamedSystem("sensor_map", SensorMapSystem(
        sensors=sensors if sensors is not None else SensorField(np.zeros((0, dim)), np.zeros(0)),
        grid=grid, period=config.sensor_period, cell_margin=half_diagonal,
        onboard_radius=config.onboard_sensor_radius, prior=prior))
    builder.Connect(obstacles.GetOutputPort("obstacles"), sensor_map.GetInputPort("obstacles"))
    sensor_pose = None
    if config.onboard_sensor_radius > 0:
        pairs = [(0, 0, 1.0), (1, 1, 1.0)]
        offset = [0.0, 0.0] + ([config.onboard_sensor_height] if dim == 3 else [])
        sensor_pose = builder.AddNamedSystem("onboard_sensor_position", _selector(dim, 6, pairs, offset))
        builder.Connect(control.base_state, sensor_pose.get_input_port())
        builder.Connect(sensor_pose.get_output_port(), sensor_map.GetInputPort("sensor_position"))
    return sensors, grid, sensor_map, sensor_pose, prior


def planner_config(config: SimulationConfig, safe_distance: float) -> IrpaPlannerConfig:
    """The loop's planner config: the run's seed, the scenario's d_safe, and the footprint
    radius and height band of the robot carrying its arm (``config.arm_pose``)."""
    radius, height = robot_envelope(config.arm_pose)
    return dataclasses.replace(config.planner, seed=config.seed, safe_distance=safe_distance,
                               robot_radius=max(config.planner.robot_radius, radius),
                               z_band=(0.0, height + safe_distance))


def _add_planner(builder, scenario: Scenario, config: SimulationConfig, *, grid, sensors, obstacles, sensor_map,
                 sensor_pose, control, start_pose, prior):
    """IrpaPlannerSystem (and, with ``predict_obstacles``, its obstacle tracker) driving the robot's
    references: (planner, its config, tracker or None). ``prior``: the sensor map's prior, what
    the robot knows to be static (with the prediction, the planner then tells a moving
    obstacle's cells from a static one's, to weigh waiting for it against a detour)."""
    planner_cfg = planner_config(config, scenario.safe_distance)
    planner = builder.AddNamedSystem("irpa_planner", IrpaPlannerSystem(
        grid=grid, goal=np.asarray(scenario.goal, float)[:2], config=planner_cfg, sensors=sensors,
        arm_configuration=carried_arm(config.arm_pose), start_pose=start_pose, **_clock_kwargs(config),
        prediction=config.obstacle_prediction if config.predict_obstacles else None,
        static_map=prior if config.predict_obstacles or config.known_obstacles_exact else None,
        known_obstacles=scenario.environment().static if prior is not None and config.known_obstacles_exact
        else None))
    tracker = None
    if config.predict_obstacles:
        from ptm_drake.systems.obstacle_predictor import add_obstacle_tracker

        tracker = add_obstacle_tracker(
            builder, scenario=scenario, sensors=sensors, obstacles=obstacles, planner=planner,
            config=config.obstacle_prediction, onboard_radius=config.onboard_sensor_radius,
            sensor_position_port=None if sensor_pose is None else sensor_pose.get_output_port(),
            period=config.sensor_period, z_band=planner_cfg.z_band)
    builder.Connect(sensor_map.GetOutputPort("occupancy_map"), planner.GetInputPort("occupancy_map"))
    builder.Connect(control.base_state, planner.GetInputPort("base_state"))
    builder.Connect(planner.GetOutputPort("base_reference"), control.base_reference)
    builder.Connect(planner.GetOutputPort("arm_reference"), control.arm_reference)
    return planner, planner_cfg, tracker


def _add_barrier(builder, config: SimulationConfig, *, plant, robot, scene_graph, control, obstacles) -> None:
    """The barrier penalty P(ch(q)): its arm torques and (``barrier_on_base``) wheel torques."""
    barrier = builder.AddNamedSystem("barrier_penalty_torque", BarrierPenaltyTorque(
        plant=plant, robot=robot, safe_distance=max(config.barrier_safe_distance, 1e-3),
        gain=config.barrier_gain, period=0.01, filtered_obstacle_ids=obstacles.geometry_ids()))
    builder.Connect(plant.get_state_output_port(), barrier.GetInputPort("plant_state"))
    builder.Connect(scene_graph.get_query_output_port(), barrier.GetInputPort("geometry_query"))
    builder.Connect(barrier.GetOutputPort("arm_torque"), control.arm_torque_offset)
    _connect_wheel_barrier(builder, barrier, control, config.barrier_on_base)


def _add_monitor(builder, scenario: Scenario, config: SimulationConfig, *, planner_cfg, control, distance, planner,
                 sensors, tracker=None):
    """The Markov monitor on the robot's clearance, position and predicted next position (from the
    Classification LSTM's decision with ``predictor``, else constant velocity), and its governor
    (``monitor_acts``): (monitor, predictor or None, next-position system or None, governor or None)."""
    goal = np.asarray(scenario.goal, float)[:2]
    monitor = builder.AddNamedSystem("markov_safety_monitor", MarkovSafetyMonitorSystem(
        params=MarkovSafetyParams(safe_distance=scenario.safe_distance, margin=max(config.markov_margin, 1e-3)),
        period=config.monitor_period, goal=goal, curve=_curve_params(planner_cfg)))
    position = builder.AddNamedSystem("base_position", _selector(2, 6, [(0, 0, 1.0), (1, 1, 1.0)]))
    dt = config.monitor_period
    builder.Connect(control.base_state, position.get_input_port())
    builder.Connect(distance.GetOutputPort("min_signed_distance"), monitor.GetInputPort("clearance"))
    builder.Connect(position.get_output_port(), monitor.GetInputPort("position"))
    if not config.predictor:  # with the predictor, RobotNextPosition below (its fallback is this one)
        predicted = builder.AddNamedSystem("predicted_position", _selector(
            2, 6, [(0, 0, 1.0), (1, 1, 1.0), (0, 3, dt), (1, 4, dt)]))
        builder.Connect(control.base_state, predicted.get_input_port())
        builder.Connect(predicted.get_output_port(), monitor.GetInputPort("predicted_position"))
    predictor = next_position = None
    if config.predictor:
        planar_sensors = None if sensors is None else SensorField(sensors.positions[:, :2], sensors.radii)
        predictor = builder.AddNamedSystem("classification_lstm", ClassificationLstmPredictor(
            model=config.predictor_model, goal=goal, lower=np.asarray(scenario.lower)[:2],
            upper=np.asarray(scenario.upper)[:2],
            step_max=planner_cfg.limits.v_max * config.predictor_period, period=config.predictor_period,
            sensors=planar_sensors, safe_distance=scenario.safe_distance))
        builder.Connect(position.get_output_port(), predictor.GetInputPort("position"))
        builder.Connect(distance.GetOutputPort("min_signed_distance"), predictor.GetInputPort("clearance"))
        # The monitor's predicted next position from the LSTM's decision (ptm_drake/next_position.py).
        next_position = builder.AddNamedSystem("robot_next_position",
                                               RobotNextPosition(dt=dt, period=config.monitor_period))
        builder.Connect(control.base_state, next_position.GetInputPort("base_state"))
        builder.Connect(planner.GetOutputPort("base_reference"), next_position.GetInputPort("base_reference"))
        builder.Connect(predictor.GetOutputPort("predicted_class"), next_position.GetInputPort("predicted_class"))
        builder.Connect(next_position.GetOutputPort("predicted_position"), monitor.GetInputPort("predicted_position"))
    # After the monitor's inputs are all connected: the governor reads the same ones.
    governor = _add_governor(builder, config=config, monitor=monitor, planner=planner, tracker=tracker,
                             clearance=planner_cfg.inflation) if config.monitor_acts else None
    return monitor, predictor, next_position, governor


def _add_loggers(builder, config: SimulationConfig, *, control, distance, monitor, governor, predictor, plant,
                 scene_graph, robot) -> dict:
    loggers = {
        "base": LogVectorOutput(control.base_state, builder, config.log_period),
        "distance": LogVectorOutput(distance.GetOutputPort("min_signed_distance"), builder, config.monitor_period),
        "safety_class": LogVectorOutput(monitor.GetOutputPort("safety_class"), builder, config.monitor_period),
    }
    if governor is not None:
        loggers["speed_scale"] = LogVectorOutput(governor.GetOutputPort("speed_scale"), builder, config.monitor_period)
    loggers.update(add_part_distances(builder, plant=plant, scene_graph=scene_graph, robot=robot,
                                      period=config.monitor_period))
    if predictor is not None:
        loggers["predicted_class"] = LogVectorOutput(predictor.GetOutputPort("predicted_class"), builder,
                                                     config.predictor_period)
    return loggers


def _add_meshcat(builder, scenario: Scenario, config: SimulationConfig, *, meshcat: Meshcat, record: bool,
                 scene_graph, control) -> MeshcatVisualizer:
    """The Meshcat view: the whole map from above one corner, the camera following the robot in a
    live view (``camera_follow``; a recording keeps the overview)."""
    lo, hi = np.asarray(scenario.lower, float), np.asarray(scenario.upper, float)
    centre = np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.0])
    span = float(max(hi[0] - lo[0], hi[1] - lo[1]))
    meshcat.SetCameraPose(camera_in_world=centre + np.array([-0.1 * span, -0.75 * span, 0.6 * span]),
                          target_in_world=centre)
    if config.camera_follow and not record:
        builder.Connect(control.base_state, builder.AddNamedSystem(
            "camera_follower", CameraFollower(meshcat=meshcat, period=config.publish_period)).get_input_port())
    return MeshcatVisualizer.AddToBuilder(
        builder, scene_graph, meshcat,
        MeshcatVisualizerParams(publish_period=config.publish_period, role=Role.kIllustration))


def simulate(loop: ClosedLoop, *, progress: bool = True, description: str = "", record_path=None,
             chunk: float = 0.2) -> SimulationResult:
    """Run ``loop`` until the base reaches the goal or ``config.duration``; measures the run."""
    from tqdm import tqdm

    cfg = loop.config
    simulator = Simulator(loop.diagram)
    context = simulator.get_mutable_context()
    plant_context = loop.plant.GetMyMutableContextFromRoot(context)
    q0 = default_configuration(loop.plant, loop.robot, base_pose=loop.start_pose, arm=carried_arm(cfg.arm_pose))
    loop.plant.SetPositions(plant_context, q0)
    if loop.record:
        loop.visualizer.StartRecording(False)
    simulator.Initialize()
    planner_port = loop.planner.GetOutputPort("planner_state")
    planner_context = loop.planner.GetMyContextFromRoot(context)
    reached_port = loop.planner.GetOutputPort("goal_reached")
    bar = tqdm(total=round(cfg.duration, 3), desc=description or loop.scenario.name, unit="sim s",
               disable=not progress, bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} sim s [{elapsed}<{remaining}]")
    tic = time.perf_counter()
    t = 0.0
    try:
        while t < cfg.duration - 1e-9:
            t = min(cfg.duration, t + chunk)
            simulator.AdvanceTo(t)
            bar.update(t - bar.n)
            if reached_port.Eval(planner_context)[0] > 0.5:
                break
    finally:
        bar.close()
    wall = time.perf_counter() - tic
    _log.info("closed loop %s: %.2f s simulated in %.2f s wall time", loop.scenario.name, context.get_time(), wall)
    state: PlannerState = planner_port.Eval(planner_context)
    recording = None
    if loop.meshcat is not None:
        from ptm_drake.systems.meshcat_page import draw_run

        animation = None
        if loop.record:
            loop.visualizer.StopRecording()
            animation = loop.visualizer.get_mutable_recording()
        draw_run(loop.meshcat, events=state.events, goal=loop.scenario.goal,
                 goal_radius=loop.scenario.goal_tolerance, sensors=loop.sensors, animation=animation)
    if loop.record:
        loop.visualizer.PublishRecording()
        if record_path is not None:
            from ptm_drake.systems.meshcat_page import save_recording_page

            save_recording_page(loop.meshcat, record_path)
            recording = str(record_path)
    base = loop.loggers["base"].FindLog(context)
    base_log = np.column_stack([base.sample_times(), base.data().T])
    dist = loop.loggers["distance"].FindLog(context)
    distance_log = np.column_stack([dist.sample_times(), dist.data().T])
    governed = _governor_figures(loop, context, state.events)
    classes = loop.loggers["safety_class"].FindLog(context).data().ravel()
    classes = classes[classes >= 0]
    safety_share = tuple(float(np.mean(classes == k)) if classes.size else math.nan for k in range(3))
    if "predicted_class" in loop.loggers:
        pc = loop.loggers["predicted_class"].FindLog(context).data().ravel()
        predictor_share = tuple(float(np.mean(pc == k)) if pc.size else math.nan for k in (0, 1, 2, -1))
    else:
        predictor_share = ()
    sources = {}
    if loop.next_position is not None:
        from ptm_drake.next_position import SOURCES

        counts = loop.next_position.GetOutputPort("source_counts").Eval(
            loop.next_position.GetMyContextFromRoot(context))
        sources = {name: int(n) for name, n in zip(SOURCES, counts)}
    so_far = float(loop.distance.GetOutputPort("min_signed_distance_so_far").Eval(
        loop.distance.GetMyContextFromRoot(context))[0])
    min_sd = min(so_far, float(distance_log[:, 1].min()) if len(distance_log) else FAR_DISTANCE)
    xy = base_log[:, 1:3]
    driven = float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()) if len(xy) > 1 else 0.0
    pose = loop.plant.GetPositions(loop.plant.GetMyContextFromRoot(context))[:2]
    first = next((e for e in state.events if e.status == "exact_solution"), None)
    sim_time = context.get_time()
    made = [e for e in state.events if e.status == "exact_solution"]
    refined = [e for e in made if e.refinement == "refined"]
    change = (float(np.median([(e.refined_length - e.path_length) / e.path_length for e in refined]))
              if refined else math.nan)
    return SimulationResult(
        scenario=loop.scenario.name, seed=cfg.seed, reached=bool(np.isfinite(state.reached_time)),
        time_to_goal=float(state.reached_time), sim_time=sim_time, wall_time=wall,
        real_time_factor=sim_time / wall if wall > 0 else math.inf, replans=state.replans,
        plan_failures=state.failures, min_signed_distance=min_sd, driven_length=driven,
        planned_length=first.path_length if first else math.nan,
        refined_length=first.refined_length if first else math.nan,
        planning_wall_time=float(sum(e.planning_time_s for e in state.events)),
        final_distance_to_goal=float(np.linalg.norm(pose - np.asarray(loop.scenario.goal)[:2])),
        refined_plans=len(refined), unrefined_plans=len(made) - len(refined), refinement_change=change,
        base_log=base_log, distance_log=distance_log, safety_class_share=safety_share,
        predictor_class_share=predictor_share, events=list(state.events), recording=recording,
        min_arm_distance=_least_distance(loop, context, "arm"),
        min_base_distance=_least_distance(loop, context, "base"), arm_distance_log=_distance_log(loop, context, "arm"),
        next_position_sources=sources, **governed)


def _distance_log(loop: ClosedLoop, context, part: str) -> np.ndarray:
    log = loop.loggers[f"{part}_distance"].FindLog(context)
    return np.column_stack([log.sample_times(), log.data().T])


def _least_distance(loop: ClosedLoop, context, part: str) -> float:
    """The least signed distance of ``part`` ("arm" or "base") over the run's samples (every monitor period)."""
    log = loop.loggers[f"{part}_distance"].FindLog(context).data().ravel()
    return float(log.min()) if log.size else FAR_DISTANCE


def _governor_figures(loop: ClosedLoop, context, events) -> dict:
    """The SimulationResult fields of the governor: monitor replans, mean speed scale, stopped share."""
    out = {"monitor_replans": sum(1 for e in events if e.reason == "monitor")}
    if "speed_scale" in loop.loggers:
        s = loop.loggers["speed_scale"].FindLog(context).data().ravel()
        if s.size:
            out.update(mean_speed_scale=float(s.mean()), stopped_share=float(np.mean(s <= 0.0)))
    return out
