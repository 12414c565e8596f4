# net_corridor with the certified filter the project proves (constraint ball, latency-aware,
# the braking check) on a base with inertia (first-order lag 0.3 s, 0.5 m/s^2):
# tests/network runs every edge fault with it too. Otherwise as net_corridor.yaml:
# A short run of the networked stack for the network tests (tests/network/):
# a 10 m x 4 m room with one shelf from the bottom wall that the planned path
# goes around, about 10 m of path at 0.7 m/s. At t = 10 s the external sensor
# reports a zone in the far corner, off the route: harmless, but it makes the
# EDF server publish a new field and the planner replan, so the tests can see
# field and path updates cross the (faulty) edge links mid-run.
name: net_corridor_certified
description: Network tests - short room run, an off-route zone appearing at t = 10 s. Certified filter (ball+latency+braking) on a base with inertia.
map:
  bounds: [0.0, 0.0, 10.0, 4.0]
  resolution_m: 0.05
  walls: true
  polygons:
    - [[4.6, 0.0], [5.4, 0.0], [5.4, 2.0], [4.6, 2.0]]     # shelf from the bottom wall
  circles:
    - [8.0, 3.3, 0.2]                                       # a pillar near the top wall
start: [1.0, 1.2]
goal: [9.0, 1.2]
path: null                                                  # planned by services/planner
zones:
  - zone_id: pallet
    polygon: [[0.3, 3.0], [1.2, 3.0], [1.2, 3.7], [0.3, 3.7]]
    appear_s: 10.0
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
  max_time_s: 50
  seed: 1
stack:
  pose_timeout_s: 0.5
  ref_timeout_s: 0.5
  watchdog_s: 0.5
  planner_inflation_m: 0.6
