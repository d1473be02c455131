# Held-out scenes: what the bundled suite measures, on scenes nobody tuned on.
# New draws of the suite's random families (seeds 7 and 8), the fixed scenes
# with start and goal exchanged (held-out/, made by studies/make_held_out_scenes.py),
# and other buckets of the suite's three MovingAI maps (the suite's are 2, 7, 12;
# 4, 6; 4, 6). Same protocol as the suite: first solution, 3 s limit, 20 runs.
#   python -m studies.make_held_out_scenes
#   ptm-drake bench benchmarks/experiments/held-out.yaml --out results/bench/held-out --jobs 2
name: held-out
description: held-out draws, reversed queries and other MovingAI buckets
seed: 29
runs: 20
mode: first_solution
termination: {time_limit: 3.0}
scenarios:
  - held-out/bugtrap-cup-reversed.yaml
  - held-out/bugtrap-nested-reversed.yaml
  - held-out/bugtrap-u-wall-reversed.yaml
  - held-out/maze-8x8-s7.yaml
  - held-out/maze-8x8-s8.yaml
  - held-out/maze-15x15-s7.yaml
  - held-out/maze-15x15-s8.yaml
  - held-out/maze-corridor-9x9-s7.yaml
  - held-out/maze-corridor-9x9-s8.yaml
  - held-out/narrow-gap-1.5-reversed.yaml
  - held-out/narrow-gap-1.0-reversed.yaml
  - held-out/narrow-gap-0.6-reversed.yaml
  - held-out/narrow-corridor-reversed.yaml
  - held-out/clutter-100-s7.yaml
  - held-out/clutter-100-s8.yaml
  - held-out/clutter-300-s7.yaml
  - held-out/clutter-300-s8.yaml
  - held-out/window-3d-reversed.yaml
  - held-out/window-3d-double-reversed.yaml
  - held-out/clutter-3d-350-s7.yaml
  - held-out/clutter-3d-350-s8.yaml
  - {movingai: ../../ptm_drake/bench/suite/maps/arena.map, scen: ../../ptm_drake/bench/suite/maps/arena.map.scen, buckets: [4, 9, 11], per_bucket: 2}
  - {movingai: ../../ptm_drake/bench/suite/maps/random-32-32-20.map, scen: ../../ptm_drake/bench/suite/maps/random-32-32-20.map.scen, buckets: [5, 8], per_bucket: 2}
  - {movingai: ../../ptm_drake/bench/suite/maps/room-32-32-4.map, scen: ../../ptm_drake/bench/suite/maps/room-32-32-4.map.scen, buckets: [5, 7], per_bucket: 2}
planners:
  - irpa
  - rrt_connect
  - ompl:RRTConnect
