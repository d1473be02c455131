"""systems/mobile_manipulation.py: the robot's envelope in a carried arm pose, the planner's
disc and height band from it in the closed loop, the camera follower's pose."""

import math

import numpy as np
import pytest

from ptm_drake.scenario import parse_scenario
from ptm_drake.systems.mobile_manipulation import CameraFollower, carried_arm, robot_envelope
from ptm_drake.systems.robot import FOLDED_ARM, FOOTPRINT_RADIUS, ROBOT_HEIGHT

CARRY = (0.0, 0.8, 0.4, -1.2, 0.0, 0.0)


def test_folded_envelope_is_the_constants_and_a_carried_pose_is_larger():
    assert robot_envelope(None) == (FOOTPRINT_RADIUS, ROBOT_HEIGHT)
    radius, height = robot_envelope(tuple(FOLDED_ARM))
    assert radius == pytest.approx(FOOTPRINT_RADIUS, abs=1e-4) and height == ROBOT_HEIGHT  # never below the constants
    radius, height = robot_envelope(CARRY)
    assert radius == pytest.approx(0.522, abs=0.005) and height == pytest.approx(0.923, abs=0.005)
    up_radius, up_height = robot_envelope((0.0, 0.0, 0.0, 0.0, 0.0, 0.0))  # arm straight up
    assert up_height > 1.1 and up_radius == pytest.approx(FOOTPRINT_RADIUS, abs=1e-4)


def test_carried_arm_checks_its_argument():
    assert np.array_equal(carried_arm(None), FOLDED_ARM)
    assert np.array_equal(carried_arm(CARRY), CARRY)
    with pytest.raises(ValueError, match="arm_pose"):
        carried_arm((0.0, 1.0))
    with pytest.raises(ValueError, match="arm_pose"):
        carried_arm((0.0, math.nan, 0.0, 0.0, 0.0, 0.0))


ROOM_3D = parse_scenario({
    "name": "room3d", "dim": 3, "bounds": [[0, 6], [0, 4], [0, 2]], "start": [1, 1, 0.3], "goal": [5, 3, 0.3],
    "safe_distance": 0.1, "obstacles": [{"type": "box", "min": [2.5, 0, 0.75], "max": [3.5, 4, 0.85]}]})


@pytest.mark.parametrize("arm_pose", [None, CARRY])
def test_the_planner_plans_the_robot_in_its_carried_pose(arm_pose):
    from ptm_drake.systems.closed_loop import SimulationConfig, build_closed_loop

    loop = build_closed_loop(ROOM_3D, config=SimulationConfig(arm_pose=arm_pose, predictor=False))
    radius, height = robot_envelope(arm_pose)
    cfg = loop.planner._config
    assert cfg.robot_radius == pytest.approx(max(0.45, radius))
    assert cfg.z_band == pytest.approx((0.0, height + 0.1))
    # The overhang (underside 0.75 m) is under the band of the carried pose only: the folded
    # robot plans under it, the carrying one does not.
    assert (cfg.z_band[1] > 0.75) == (arm_pose is not None)
    context = loop.diagram.CreateDefaultContext()
    arm = loop.planner.GetOutputPort("arm_reference").Eval(loop.planner.GetMyContextFromRoot(context))
    assert np.allclose(arm, carried_arm(arm_pose))


def test_camera_goes_behind_the_robot_and_looks_at_it():
    sent = []

    class Recorder:
        def SetCameraPose(self, *, camera_in_world, target_in_world):
            sent.append((np.array(camera_in_world), np.array(target_in_world)))

    dut = CameraFollower(meshcat=Recorder(), distance=3.0, height=2.0, look_height=0.5)
    camera, target = dut.CameraPose([1.0, 2.0, math.pi / 2, 0, 0, 0])
    assert np.allclose(camera, [1.0, -1.0, 2.0]) and np.allclose(target, [1.0, 2.0, 0.5])
    context = dut.CreateDefaultContext()
    dut.get_input_port().FixValue(context, [4.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    dut.ForcedPublish(context)
    assert len(sent) == 1 and np.allclose(sent[0][0], [1.0, 0.0, 2.0])


@pytest.mark.parametrize("arm_pose, under", [(None, True), (CARRY, False)])
def test_the_first_plan_goes_under_the_overhang_only_when_the_robot_fits(arm_pose, under):
    # studies/scenarios/mobile_manipulation.yaml: the short route (y < 3) runs under an overhang
    # 1.0 m up, the long one (y > 3.3) past the shelf and through the doorway.
    from pathlib import Path

    from pydrake.systems.analysis import Simulator

    from ptm_drake.scenario import load_scenario
    from ptm_drake.systems.closed_loop import SimulationConfig, build_closed_loop

    scenario = load_scenario(Path(__file__).parents[1] / "studies" / "scenarios" / "mobile_manipulation.yaml")
    loop = build_closed_loop(scenario, config=SimulationConfig(arm_pose=arm_pose, predictor=False))
    simulator = Simulator(loop.diagram)
    simulator.AdvanceTo(0.01)
    state = loop.planner.GetOutputPort("planner_state").Eval(loop.planner.GetMyContextFromRoot(simulator.get_context()))
    plan = next(e for e in state.events if e.status == "exact_solution")
    route = np.asarray(plan.route)
    middle = route[(route[:, 0] > 4.5) & (route[:, 0] < 7.5)]
    assert len(middle) > 0
    assert (middle[:, 1].max() < 3.0) if under else (middle[:, 1].min() > 3.3)
