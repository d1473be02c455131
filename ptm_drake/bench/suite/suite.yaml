# The bundled benchmark suite: the paper's maps, hard scenes of our own design
# (ptm_drake/bench/suite/*.yaml, made by studies/make_suite_scenes.py), and real
# MovingAI benchmark maps with their reference lengths (maps/, see maps/README.md).
#   ptm-drake bench --suite --out results/bench/suite
#   ptm-drake bench report results/bench/suite
name: suite
description: paper maps, traps, mazes, narrow passages, clutter, 3D windows, MovingAI maps
seed: 11
runs: 20
mode: first_solution
termination: {time_limit: 3.0}
scenarios:
  - paper-2d
  - paper-3d
  - bugtrap-cup.yaml
  - bugtrap-nested.yaml
  - bugtrap-u-wall.yaml
  - maze-8x8.yaml
  - maze-15x15.yaml
  - maze-corridor-9x9.yaml
  - narrow-gap-1.5.yaml
  - narrow-gap-1.0.yaml
  - narrow-gap-0.6.yaml
  - narrow-corridor.yaml
  - clutter-100.yaml
  - clutter-300.yaml
  - window-3d.yaml
  - window-3d-double.yaml
  - clutter-3d-350.yaml
  - {movingai: maps/arena.map, scen: maps/arena.map.scen, buckets: [2, 7, 12], per_bucket: 1}
  - {movingai: maps/random-32-32-20.map, scen: maps/random-32-32-20.map.scen, buckets: [4, 6], per_bucket: 1}
  - {movingai: maps/room-32-32-4.map, scen: maps/room-32-32-4.map.scen, buckets: [4, 6], per_bucket: 1}
planners:
  - irpa
  - rrt_connect
  - goal_bias_rrt
  - rrt_star
  - ompl:RRTConnect
  - ompl:RRT
