# net_zone_on_route with the certified filter the project proves (constraint ball, latency-aware,
# the braking check) on a base with inertia (first-order lag 0.3 s, 0.5 m/s^2):
# tests/network runs every edge fault with it too. Otherwise as net_zone_on_route.yaml:
# Network test (tests/network/): a forbidden zone appears at t = 1.5 s right on
# the straight route of an 8 m x 3 m corridor. In the test the planner's zone
# input is partitioned, so its path keeps crossing the zone; only the EDF
# server and the onboard filter learn of it, and the filter alone must keep
# the true robot out (it stops in front: the gaps beside the zone are too
# narrow for the robust margin). The run ends stuck at max_time_s.
name: net_zone_on_route_certified
description: Network tests - zone appearing at t = 1.5 s across the planned route. Certified filter (ball+latency+braking) on a base with inertia.
map:
  bounds: [0.0, 0.0, 8.0, 3.0]
  resolution_m: 0.05
  walls: true
  circles:
    - [7.6, 2.6, 0.1]                                       # a post in the far corner
start: [1.0, 1.5]
goal: [7.0, 1.5]
path: null                                                  # planned by services/planner
zones:
  - zone_id: spill
    polygon: [[3.6, 0.9], [4.4, 0.9], [4.4, 2.1], [3.6, 2.1]]
    appear_s: 1.5
filter:
  rate_hz: 20
  epsilon_m: 0.25
  beta: 0.0
  gamma_m: 0.29
  alpha_per_s: 1.0
  v_max_mps: 0.8
  constraint: ball
  latency_aware: true
  braking: true
plant:                   # a base with inertia: velocity lag and an acceleration limit
  model: first_order_lag
  tau_s: 0.3
  accel_max_mps2: 0.5
follower:
  rate_hz: 10
  lookahead_m: 0.6
  speed_mps: 0.7
  goal_tolerance_m: 0.2
localization:
  model: random_walk
  epsilon_m: 0.25
  sigma_m_per_sqrt_s: 0.05
run:
  rate_hz: 50
  max_time_s: 22
  seed: 1
stack:
  pose_timeout_s: 0.5
  ref_timeout_s: 0.5
  watchdog_s: 0.5
  planner_inflation_m: 0.5
