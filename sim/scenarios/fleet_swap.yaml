# Two robots swap the ends of a 12 m x 4 m corridor head on (issue 20): before the
# robots saw each other both printed "reached" and drove through each other (closest
# approach 0.01 m). Each robot's filter now reads the other's announcement; with the
# side preference both turn right and pass. `safenav up fleet_swap`; the network test
# tests/network/test_fleet.py runs it with real processes.
name: fleet_swap
description: Two robots swap the ends of a 12 m x 4 m corridor head on.
map:
  bounds: [0.0, 0.0, 12.0, 4.0]
  resolution_m: 0.05
  walls: true
start: [1.0, 2.0]
goal: [11.0, 2.0]
path: null
robots:
  - {name: r1, start: [1.0, 2.0], goal: [11.0, 2.0]}
  - {name: r2, start: [11.0, 2.0], goal: [1.0, 2.0]}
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
  max_time_s: 80
  seed: 2
stack:
  pose_timeout_s: 0.5
  ref_timeout_s: 0.5
  watchdog_s: 0.5
  planner_inflation_m: 0.6
