# The paper's 50 x 30 map: every planner under the fair protocol (docs/benchmarking.md),
# OMPL's through the same validity checker and motion validator, in one interleaved sweep.
#   ptm-drake bench benchmarks/experiments/paper-2d.yaml --out results/bench/paper-2d
name: paper-2d
description: Cui et al. 2024 Fig. 10 map, first solution, every planner at its self-configured range
seed: 2024
runs: 100
mode: first_solution
termination: {time_limit: 5.0}
scenarios:
  - paper-2d
planners:
  - irpa
  - rrt
  - goal_bias_rrt
  - rrt_star
  - rrt_connect
  - dw_rrt
  - bp_rrt_star
  - ompl:RRT
  - ompl:RRTConnect
  - ompl:RRTstar
  - ompl:BITstar
