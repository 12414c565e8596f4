# The case of issue 21: a robot with inertia and weak brakes drives down a corridor toward a
# spill that the external sensor reports well ahead of it (t = 2 s, about 4 m away; the
# robot needs about 1.5 m to stop). The spill leaves gaps beside it too narrow for the robust
# margin, so the planner finds no way past it and keeps its path through it: only the
# certified filter (constraint ball, latency-aware, the braking check) stops the true robot
# in front of the spill. The run ends stuck at max_time_s. The chaos campaign
# (safenav experiment chaos) pauses and cuts the processes of this stack while it brakes.
name: net_spill_ahead_certified
description: Issue 21 - weak brakes, a spill reported well ahead across the route; the certified filter must stop in front of it.
map:
  bounds: [0.0, 0.0, 12.0, 3.0]
  resolution_m: 0.05
  walls: true
start: [1.0, 1.5]
goal: [11.0, 1.5]
path: null                                                  # planned by services/planner
zones:
  - zone_id: spill
    polygon: [[6.0, 0.8], [7.0, 0.8], [7.0, 2.2], [6.0, 2.2]]
    appear_s: 2.0
filter:
  rate_hz: 10
  epsilon_m: 0.25
  beta: 0.0
  gamma_m: 0.29
  alpha_per_s: 1.0
  v_max_mps: 0.8
  constraint: ball
  latency_aware: true
  braking: true
plant:                   # weak brakes: a slow velocity lag and a low acceleration limit
  model: first_order_lag
  tau_s: 0.4
  accel_max_mps2: 0.25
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
  max_time_s: 24
  seed: 1
stack:
  pose_timeout_s: 0.5
  ref_timeout_s: 0.5
  watchdog_s: 0.5
  planner_inflation_m: 0.5
monte_carlo:
  start_jitter_m: 0.3
  goal_jitter_m: 0.3
  zone_time_jitter_s: [-1.0, 1.0]    # reported 1-3 s into the run: always well ahead
  min_clearance_m: 0.6
