"""Meshcat playback of a planned base path for the DDR + arm robot in the paper-2d scene.

Kinematic playback: the planned waypoints become a first-order-hold
trajectory of the robot's positions, which a ``MultibodyPositionToGeometryPose``
sends to SceneGraph; ``MeshcatVisualizer`` records the run and
``meshcat.StaticHtml()`` gives a self-contained page. (Recordings hold
poses, not geometry changes, so pages stay small.) The wheels are held at 0
and nothing is simulated: for dynamics see ``docs/robot.md``.
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, SceneGraph
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.systems.rendering import MultibodyPositionToGeometryPose
from pydrake.trajectories import PiecewisePolynomial

from ptm_drake.systems.collision import SCENE_ROOT, SCENE_URL
from ptm_drake.systems.robot import BASE_JOINT, FOLDED_ARM, add_ddr_arm, base_position_indices, default_configuration

__all__ = ["base_path_positions", "record_base_path"]


def base_path_positions(plant, path, arm_configuration=FOLDED_ARM, *, robot=None) -> np.ndarray:
    """Full plant positions (nq, N) for base waypoints (N, 3) = (x, y, theta).

    The arm is held at ``arm_configuration`` and the wheels at 0 (a wheel's
    spin is invisible: it is a cylinder about its axle). ``robot`` is the
    ddr_arm model instance; by default the one that has the joint ``base_planar``.
    """
    path = np.asarray(path, dtype=float)
    if path.ndim != 2 or path.shape[1] != 3 or len(path) < 1:
        raise ValueError(f"path must be (N, 3) base poses (x, y, theta), got shape {path.shape}")
    if robot is None:
        robot = plant.GetJointByName(BASE_JOINT).model_instance()
    q0 = default_configuration(plant, robot, arm=arm_configuration)
    q = np.repeat(q0[:, None], len(path), axis=1)
    q[base_position_indices(plant, robot), :] = path.T
    return q


def record_base_path(path, *, meshcat: Meshcat, speed: float = 5.0, arm_configuration=FOLDED_ARM) -> float:
    """Play ``path`` (N, 3) at ``speed`` (map units / s) into ``meshcat``'s recording; returns the duration."""
    if not speed > 0:
        raise ValueError("speed must be > 0")
    builder = DiagramBuilder()
    # A plant outside the diagram: only its geometry is registered, and the
    # trajectory (not the plant's dynamics) poses it.
    scene_graph = builder.AddSystem(SceneGraph())
    plant = MultibodyPlant(time_step=0.0)
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    parser = Parser(plant)
    robot = add_ddr_arm(plant, parser=parser)
    (scene,) = parser.AddModelsFromUrl(SCENE_URL)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(SCENE_ROOT, scene), RigidTransform())
    plant.Finalize()
    q = base_path_positions(plant, path, arm_configuration, robot=robot)
    xy = np.asarray(path, dtype=float)[:, :2]
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1) / speed
    times = np.concatenate([[0.0], np.cumsum(np.maximum(seg, 1e-3))])
    if len(times) == 1:
        times, q = np.array([0.0, 1e-3]), np.repeat(q, 2, axis=1)
    source = builder.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold(times, q)))
    to_pose = builder.AddSystem(MultibodyPositionToGeometryPose(plant, input_multibody_state=False))
    builder.Connect(source.get_output_port(), to_pose.get_input_port())
    builder.Connect(to_pose.get_output_port(), scene_graph.get_source_pose_port(plant.get_source_id()))
    visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    # Look down on the 51 x 31 map from its south side.
    meshcat.SetCameraPose(np.array([25.5, -18.0, 30.0]), np.array([25.5, 15.5, 0.0]))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    visualizer.StartRecording()
    simulator.AdvanceTo(float(times[-1]))
    visualizer.PublishRecording()
    return float(times[-1])
