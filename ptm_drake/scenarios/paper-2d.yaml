# The paper's 2D static map (50 x 30), identical to the zhm-real/PathPlanning
# rrt_2D environment the paper evidently used: boundary walls, four
# rectangles, five circles; collision margin 0.5 as the safe distance.
name: paper-2d
description: Cui et al. 2024, Fig. 10 / Table 3 map (50 x 30, walls included)
dim: 2
bounds: [[0, 51], [0, 31]]
start: [2, 2]
goal: [49, 24]
goal_tolerance: 0.5
safe_distance: 0.5
obstacles:
  # boundary walls (x, y, w, h): [0,0,1,30] [0,30,50,1] [1,0,50,1] [50,1,1,30]
  - {type: box, min: [0, 0], max: [1, 30]}
  - {type: box, min: [0, 30], max: [50, 31]}
  - {type: box, min: [1, 0], max: [51, 1]}
  - {type: box, min: [50, 1], max: [51, 31]}
  # rectangles
  - {type: box, min: [14, 12], max: [22, 14]}
  - {type: box, min: [18, 22], max: [26, 25]}
  - {type: box, min: [26, 7], max: [28, 19]}
  - {type: box, min: [32, 14], max: [42, 16]}
  # circles
  - {type: circle, center: [7, 12], radius: 3}
  - {type: circle, center: [46, 20], radius: 2}
  - {type: circle, center: [15, 5], radius: 2}
  - {type: circle, center: [37, 7], radius: 3}
  - {type: circle, center: [37, 23], radius: 3}
# Sensor coverage radius 5 as in the paper's 2D study; the paper gives no
# count, we deploy 12 greedily (about half the free area covered).
sensors: {count: 12, radius: 5}
