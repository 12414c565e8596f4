# Four robots cross an 8 m x 8 m hall to the opposite side through its centre (issue 20):
# every path meets at the centre at the same time. `safenav up fleet_cross`.
name: fleet_cross
description: Four robots cross an 8 m x 8 m hall through its centre.
map:
  bounds: [0.0, 0.0, 8.0, 8.0]
  resolution_m: 0.05
  walls: true
start: [0.8, 4.0]
goal: [7.2, 4.0]
path: null
robots:
  - {name: r1, start: [0.8, 4.0], goal: [7.2, 4.0]}
  - {name: r2, start: [4.0, 0.8], goal: [4.0, 7.2]}
  - {name: r3, start: [7.2, 4.0], goal: [0.8, 4.0]}
  - {name: r4, start: [4.0, 7.2], goal: [4.0, 0.8]}
filter:
  rate_hz: 10
  epsilon_m: 0.15
  beta: 0.95
  gamma_m: 0.29
  alpha_per_s: 1.0
  v_max_mps: 0.5
  neighbours: true
follower:
  rate_hz: 10
  lookahead_m: 0.6
  speed_mps: 0.45
  goal_tolerance_m: 0.2
localization:
  model: random_walk
  epsilon_m: 0.15
  sigma_m_per_sqrt_s: 0.05
run:
  rate_hz: 50
  max_time_s: 90
  seed: 2
stack:
  pose_timeout_s: 0.5
  ref_timeout_s: 0.5
  watchdog_s: 0.5
  planner_inflation_m: 0.6
