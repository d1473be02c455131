# IRPA's robustness target: at least 500 runs on the suite's hard scenes (traps, mazes,
# narrow passages, clutter, 3D windows), 5 s each, OMPL's RRTConnect in the same run through
# the same validity checker (docs/benchmarking.md).
#   ptm-drake bench benchmarks/experiments/hard-scenes.yaml --out results/bench/hard-scenes --jobs 2
name: hard-scenes
description: the suite's hard scenes, 34 runs each, IRPA and OMPL RRTConnect
seed: 23
runs: 34
mode: first_solution
termination: {time_limit: 5.0}
scenarios:
  - ../../ptm_drake/bench/suite/bugtrap-cup.yaml
  - ../../ptm_drake/bench/suite/bugtrap-nested.yaml
  - ../../ptm_drake/bench/suite/bugtrap-u-wall.yaml
  - ../../ptm_drake/bench/suite/maze-8x8.yaml
  - ../../ptm_drake/bench/suite/maze-15x15.yaml
  - ../../ptm_drake/bench/suite/maze-corridor-9x9.yaml
  - ../../ptm_drake/bench/suite/narrow-gap-1.5.yaml
  - ../../ptm_drake/bench/suite/narrow-gap-1.0.yaml
  - ../../ptm_drake/bench/suite/narrow-gap-0.6.yaml
  - ../../ptm_drake/bench/suite/narrow-corridor.yaml
  - ../../ptm_drake/bench/suite/clutter-100.yaml
  - ../../ptm_drake/bench/suite/clutter-300.yaml
  - ../../ptm_drake/bench/suite/window-3d.yaml
  - ../../ptm_drake/bench/suite/window-3d-double.yaml
  - ../../ptm_drake/bench/suite/clutter-3d-350.yaml
planners:
  - irpa
  - ompl:RRTConnect
