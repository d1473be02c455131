"""Real-time factor of the robot's closed-loop drive (plant + systems/ddr_drive.py, no Meshcat).

Builds a discrete SAP MultibodyPlant + SceneGraph with the ddr_arm robot,
:func:`ptm_drake.systems.ddr_drive.add_robot_control`, a base reference that follows a
2 m circle at 0.8 m/s from rest (a 5-line LeafSystem, evaluated at the
controller's 100 Hz) and the arm held folded, and simulates ``--duration``
seconds ``--repeats`` times. Prints, for the best repeat, the real-time
factor by wall clock and by process CPU time (the two differ when other
processes share the cores), the time per plant step, the Python cost of one
traction evaluation, the plant alone's time per step for comparison, and
the final tracking error.

    python -m benchmarks.drive_rtf
    python -m benchmarks.drive_rtf --duration 10 --repeats 3 --time-step 0.002 --c-long 150
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from ptm_drake.systems.ddr_drive import DriveConfig, add_robot_control, configure_robot_plant
from ptm_drake.systems.robot import FOLDED_ARM, add_ddr_arm, base_position_indices, default_configuration


class CircleReference(LeafSystem):
    """base_reference(t) on a circle of ``radius`` (m) at ``speed`` (m/s), starting at the origin heading +x."""

    def __init__(self, *, radius: float = 2.0, speed: float = 0.8):
        super().__init__()
        self.radius, self.speed = float(radius), float(speed)
        self.DeclareVectorOutputPort("base_reference", 5, self._calc)

    def at(self, t: float) -> np.ndarray:
        omega = self.speed / self.radius
        a = omega * t
        return np.array([self.radius * math.sin(a), self.radius * (1 - math.cos(a)), a, self.speed, omega])

    def _calc(self, context, output):
        output.SetFromVector(self.at(context.get_time()))


def build(config: DriveConfig):
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(config.plant_config(), builder)
    robot = add_ddr_arm(plant)
    configure_robot_plant(plant, robot, config)
    plant.Finalize()
    ports = add_robot_control(builder, plant=plant, robot=robot, config=config)
    reference = builder.AddSystem(CircleReference())
    builder.Connect(reference.get_output_port(), ports.base_reference)
    arm = builder.AddSystem(ConstantVectorSource(np.array(FOLDED_ARM)))
    builder.Connect(arm.get_output_port(), ports.arm_reference)
    builder.Connect(builder.AddSystem(ConstantVectorSource(np.zeros(6))).get_output_port(), ports.arm_torque_offset)
    diagram = builder.Build()
    return diagram, plant, robot, reference, ports


def traction_cost(plant, robot, ports, repeats: int = 20000) -> float:
    """Seconds per evaluation of the traction output (FixValue's own cost subtracted)."""
    system = ports.traction
    context = system.CreateDefaultContext()
    x = np.asarray(plant.GetPositionsAndVelocities(plant.CreateDefaultContext()))
    port, out = system.get_input_port(), system.get_output_port()
    t0 = time.perf_counter()
    for _ in range(repeats):
        port.FixValue(context, x)
    fix = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(repeats):
        port.FixValue(context, x)
        out.Eval(context)
    return (time.perf_counter() - t0 - fix) / repeats


def plant_alone(config: DriveConfig, duration: float) -> float:
    """Wall seconds to simulate the robot's plant alone (SceneGraph included, inputs fixed: wheels at 0.8 m/s)."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(config.plant_config(), builder)
    robot = add_ddr_arm(plant)
    configure_robot_plant(plant, robot, config)
    plant.Finalize()
    diagram = builder.Build()
    simulator = Simulator(diagram)
    plant_context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    q = default_configuration(plant, robot)
    plant.SetPositions(plant_context, q)
    desired = np.zeros(2 * plant.num_actuators(robot))
    for k, index in enumerate(plant.GetJointActuatorIndices(robot)):
        joint = plant.get_joint_actuator(index).joint()
        desired[k] = q[joint.position_start()]
        if joint.name().endswith("wheel_joint"):
            desired[plant.num_actuators(robot) + k] = 8.0
    plant.get_desired_state_input_port(robot).FixValue(plant_context, desired)
    plant.get_actuation_input_port(robot).FixValue(plant_context, np.zeros(plant.num_actuators(robot)))
    simulator.Initialize()
    wall = time.perf_counter()
    simulator.AdvanceTo(duration)
    return time.perf_counter() - wall


def run_once(config: DriveConfig, duration: float):
    diagram, plant, robot, reference, ports = build(config)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, default_configuration(plant, robot))
    simulator.Initialize()
    wall, cpu = time.perf_counter(), time.process_time()
    simulator.AdvanceTo(duration)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    pose = plant.GetPositions(plant_context)[base_position_indices(plant, robot)]
    error = float(np.hypot(*(pose[:2] - reference.at(duration)[:2])))
    return wall, cpu, error, (plant, robot, ports)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds (default 10)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--time-step", type=float, default=DriveConfig.time_step)
    ap.add_argument("--c-long", type=float, default=DriveConfig.c_long)
    args = ap.parse_args(argv)
    if not args.duration > 0 or args.repeats < 1:
        raise ValueError("duration must be > 0 and repeats >= 1")
    config = DriveConfig(time_step=args.time_step, c_long=args.c_long)
    runs = [run_once(config, args.duration) for _ in range(args.repeats)]
    wall, cpu, error, (plant, robot, ports) = min(runs, key=lambda r: r[0])
    steps = args.duration / config.time_step
    print(f"closed-loop drive, {args.duration:g} s simulated, plant time step {config.time_step:g} s "
          f"({steps:.0f} steps), best of {args.repeats}")
    print(f"  real-time factor (wall):  {args.duration / wall:6.2f}   ({wall:.2f} s)")
    print(f"  real-time factor (CPU):   {args.duration / cpu:6.2f}   ({cpu:.2f} s)")
    print(f"  per plant step (wall):    {wall / steps * 1e6:6.1f} us")
    alone = min(plant_alone(config, args.duration) for _ in range(args.repeats))
    print(f"  plant alone (wall):       {alone / steps * 1e6:6.1f} us per step (SAP + SceneGraph, no controllers)")
    print(f"  traction output (Python): {traction_cost(plant, robot, ports) * 1e6:6.1f} us per step")
    print(f"  final position error:     {error * 1000:6.2f} mm")
    print(f"  explicit traction ratio:  {ports.traction.stability_ratio:6.3f} with the servos (monotone below 1), "
          f"{ports.traction.saturated_stability_ratio:.3f} without (stable below 2)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
