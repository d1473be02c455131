# What each IRPA component is worth on the paper's map, under the fair protocol.
#   ptm-drake bench benchmarks/experiments/irpa-ablation.yaml --out results/bench/irpa-ablation
name: irpa-ablation
seed: 7
runs: 30
mode: first_solution
termination: {time_limit: 5.0}
scenarios:
  - paper-2d
planners:
  - irpa
  - {name: irpa, label: no-adaptive_step, options: {adaptive_step: false}}
  - {name: irpa, label: no-gating, options: {gating: false}}
  - {name: irpa, label: no-barrier_marks, options: {barrier_marks: false}}
  - {name: irpa, label: no-goal_connect, options: {goal_connect: false}}
  - {name: irpa, label: no-certify, options: {certify: false}}
  - {name: irpa, label: no-use_sensors, options: {use_sensors: false}}
  - {name: irpa, label: no-backtracking, options: {backtracking: false}}
  - {name: irpa, label: no-dead_zone_simplification, options: {dead_zone_simplification: false}}
  - {name: irpa, label: no-dead_zone_backtracking, options: {dead_zone_backtracking: false}}
  - {name: irpa, label: no-escape, options: {escape: "off"}}
  - name: irpa
    label: all-off
    options: {adaptive_step: false, gating: false, barrier_marks: false, goal_connect: false, certify: false,
              use_sensors: false, backtracking: false, dead_zone_simplification: false,
              dead_zone_backtracking: false, escape: "off"}
  - {name: goal_bias_rrt, label: goal_bias_rrt-0.1, options: {goal_bias: 0.1}}
  - {name: irpa, label: screening-pretrained, options: {screening: pretrained}}
