# The mobile-manipulation task of studies/mobile_manipulation.py (docs/barrier.md, "A mobile-manipulation task").
# A 12 m x 8 m hall in metres, two routes from start to goal:
# * the short one (y < 3) runs under a low overhang, its underside 1.0 m up: the robot with its arm
#   folded (0.58 m, + d_safe 0.1) fits under it, the robot carrying its arm forward (0.92 m + 0.1) does not;
# * the long one (y > 3.3) runs past a shelf whose board sticks out at arm height (0.70-0.78 m) over
#   the base's route, and through a doorway whose beam is 1.5 m up: above the carried robot's band
#   even after the sensor map's 0.25 m cells and their 0.22 m margin (a beam at 1.25 m would block
#   the doorway's cells), so the planner drives under it.
name: mobile_manipulation
description: carry the arm forward past an overhang, a shelf board and a doorway beam
dim: 3
bounds: [[0, 12], [0, 8], [0, 2.5]]
start: [1.0, 1.5, 0.3]
goal: [11.0, 1.5, 0.3]
goal_tolerance: 0.3
safe_distance: 0.1
obstacles:
  - {type: box, min: [4.0, 0.0, 1.0], max: [8.0, 3.0, 1.1]}      # low overhang over the short route
  - {type: box, min: [3.0, 3.0, 0.0], max: [9.0, 3.3, 2.0]}      # wall between the routes
  - {type: box, min: [4.5, 7.0, 0.0], max: [7.5, 8.0, 2.0]}      # shelf against the far wall
  - {type: box, min: [4.5, 6.2, 0.70], max: [7.5, 7.0, 0.78]}    # its board, at arm height, over the route
  - {type: box, min: [8.5, 3.3, 0.0], max: [8.8, 4.0, 2.0]}      # doorway: wall left of the opening
  - {type: box, min: [8.5, 6.8, 0.0], max: [8.8, 8.0, 2.0]}      # doorway: wall right of the opening
  - {type: box, min: [8.5, 4.0, 1.5], max: [8.8, 6.8, 1.65]}     # doorway: the beam over the opening
sensors: {count: 6, radius: 5}
