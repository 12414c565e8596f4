# Timing faults (tests/network/test_timing.py): a base with inertia and weak brakes
# (first-order lag 0.3 s, 0.3 m/s^2: about 1 m to stop from 0.7 m/s) drives down a
# 14 m x 3 m corridor; at t = 3 s a spill is reported across the whole corridor, some
# 5 m ahead of the robot: far enough to stop (assumption (Z) holds), and no way around.
# The certified filter (ball + latency-aware + braking) must stop the true robot in
# front of it while its processes are paused (SIGSTOP) for up to 2 s at a time: every
# u_safe carries its deadline and the base brakes when it passes. The run ends stuck.
name: net_spill_ahead_weak_brakes
description: Timing faults - weak brakes toward a spill reported 5 m ahead at t = 3 s; certified filter.
map:
  bounds: [0.0, 0.0, 14.0, 3.0]
  resolution_m: 0.05
  walls: true
start: [1.0, 1.5]
goal: [13.0, 1.5]
path: null                                                  # planned by services/planner
zones:
  - zone_id: spill
    polygon: [[8.0, 0.0], [9.0, 0.0], [9.0, 3.0], [8.0, 3.0]]
    appear_s: 3.0
filter:
  rate_hz: 10
  epsilon_m: 0.15
  beta: 0.0
  gamma_m: 0.29
  alpha_per_s: 1.0
  v_max_mps: 0.8
  constraint: ball
  latency_aware: true
  braking: true
plant:
  model: first_order_lag
  tau_s: 0.3
  accel_max_mps2: 0.3
follower:
  rate_hz: 10
  lookahead_m: 0.6
  speed_mps: 0.7
  goal_tolerance_m: 0.2
localization:
  model: random_walk
  epsilon_m: 0.15
  sigma_m_per_sqrt_s: 0.03
run:
  rate_hz: 50
  max_time_s: 22
  seed: 3
stack:
  pose_timeout_s: 0.5
  ref_timeout_s: 0.5
  watchdog_s: 0.5
  planner_inflation_m: 0.45
