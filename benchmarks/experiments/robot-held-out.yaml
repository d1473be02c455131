# The robot target on scenes nobody tuned on: ddr_arm's base (x, y, theta) planned with Drake's
# SceneGraphCollisionChecker among the obstacles of held-out scenes (held-out/, made by
# studies/make_held_out_scenes.py; the robot is about 1 m across, so the scenes whose free
# gaps it fits through). The scenes carry no sensors: IRPA deploys its own by Drake state
# checks in every solve, a cost the paper maps (which list their sensors) do not show.
#   ptm-drake bench benchmarks/experiments/robot-held-out.yaml --out results/bench/robot-held-out --jobs 2
name: robot-held-out
description: ddr_arm's base with Drake's collision checker on held-out scenes
seed: 37
runs: 10
mode: first_solution
termination: {time_limit: 20.0}
scenarios:
  - {scenario: held-out/bugtrap-cup-reversed.yaml, robot: {joints: base}}
  - {scenario: held-out/bugtrap-nested-reversed.yaml, robot: {joints: base}}
  - {scenario: held-out/bugtrap-u-wall-reversed.yaml, robot: {joints: base}}
  - {scenario: held-out/narrow-gap-1.5-reversed.yaml, robot: {joints: base}}
  - {scenario: held-out/maze-8x8-s7.yaml, robot: {joints: base}}
  - {scenario: held-out/maze-8x8-s8.yaml, robot: {joints: base}}
  - {scenario: held-out/clutter-100-s7.yaml, robot: {joints: base}}
  - {scenario: held-out/clutter-100-s8.yaml, robot: {joints: base}}
planners:
  - irpa
  - rrt_connect
  - ompl:RRTConnect
