# A 20 m x 12 m warehouse for fleets (benchmarks/bench_fleet.py, safenav up --robots N):
# two rows of racks with aisles between them, a pillar. `--robots N` places the
# robots on free starts and goals (deterministic from run.seed). At t = 8 s the
# external sensor reports a spill in the middle aisle: the one EDF server computes
# one field for the whole fleet, every robot's filter swaps it in, the planner
# replans every robot whose path crossed it.
name: fleet_warehouse
description: Fleet warehouse - racks, aisles, a spill reported at t = 8 s.
map:
  bounds: [0.0, 0.0, 20.0, 12.0]
  resolution_m: 0.05
  walls: true
  polygons:
    - [[3.0, 2.0], [9.0, 2.0], [9.0, 3.0], [3.0, 3.0]]      # racks, lower row
    - [[11.0, 2.0], [17.0, 2.0], [17.0, 3.0], [11.0, 3.0]]
    - [[3.0, 9.0], [9.0, 9.0], [9.0, 10.0], [3.0, 10.0]]    # racks, upper row
    - [[11.0, 9.0], [17.0, 9.0], [17.0, 10.0], [11.0, 10.0]]
  circles:
    - [10.0, 6.0, 0.4]                                        # a pillar mid-floor
start: [1.0, 1.0]
goal: [19.0, 11.0]
path: null
zones:
  - zone_id: spill
    polygon: [[5.0, 5.5], [6.5, 5.5], [6.5, 6.5], [5.0, 6.5]]
    appear_s: 8.0
filter:
  rate_hz: 10
  epsilon_m: 0.25
  beta: 0.95
  gamma_m: 0.29
  alpha_per_s: 1.0
  v_max_mps: 0.8
follower:
  rate_hz: 10
  lookahead_m: 0.6
  speed_mps: 0.6
  goal_tolerance_m: 0.25
localization:
  model: random_walk
  epsilon_m: 0.25
  sigma_m_per_sqrt_s: 0.05
run:
  rate_hz: 20
  max_time_s: 45
  seed: 3
stack:
  pose_timeout_s: 0.5
  ref_timeout_s: 0.5
  watchdog_s: 0.5
  planner_inflation_m: 0.6
monte_carlo:
  min_clearance_m: 0.7
