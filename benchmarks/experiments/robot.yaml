# The robot target: ddr_arm planned with Drake's SceneGraphCollisionChecker (base, arm and
# all joints), IRPA against OMPL's RRTConnect and our RRT-Connect through the same checker,
# in one interleaved run (docs/benchmarking.md). Problems per second = solved / total time.
#   ptm-drake bench benchmarks/experiments/robot.yaml --out results/bench/robot --jobs 1
name: robot
description: ddr_arm with Drake's collision checker; base, arm and all joints
seed: 31
runs: 10
mode: first_solution
termination: {time_limit: 20.0}
scenarios:
  - {scenario: paper-2d, robot: {joints: base}}
  - {scenario: paper-3d, robot: {joints: base}}
  # The base parked in front of paper-2d's box_1: the arm swings over it.
  - scenario: paper-2d
    robot: {joints: arm, base_pose: [18.0, 11.5, 1.5707963], start: [1.57, 1.3, 0.3, 0.0, 0.0, 0.0],
            goal: [-1.57, 1.3, 0.3, 0.0, 0.0, 0.0]}
  - scenario: paper-2d
    robot: {joints: all, start: [3.0, 8.0, 0.0, 1.57, 1.3, 0.3, 0.0, 0.0, 0.0],
            goal: [11.0, 16.0, 1.0, -1.57, 1.3, 0.3, 0.0, 0.0, 0.0]}
planners:
  - irpa
  - rrt_connect
  - ompl:RRTConnect
