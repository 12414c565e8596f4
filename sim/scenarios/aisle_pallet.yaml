# A warehouse aisle whose map is out of date: a pallet was left in it. The aisle is 2.6 m
# wide between two shelf rows; the pallet (1.2 m × 1.0 m) stands in its middle, leaving
# 0.7 m below and 0.9 m above it. The planner plans straight through (the map has no
# pallet), the field is the map's; only the lidar sees the pallet. Where the gap is
# narrower than the robot's margins allow, stopping in front of the pallet is the safe
# outcome.
name: aisle_pallet
description: Warehouse aisle with a pallet missing from the map; only the lidar sees it.
map:
  bounds: [0.0, 0.0, 14.0, 5.0]
  resolution_m: 0.05
  walls: true
  polygons:
    - [[1.5, 0.0], [12.5, 0.0], [12.5, 1.2], [1.5, 1.2]]   # the shelf row below the aisle
    - [[1.5, 3.8], [12.5, 3.8], [12.5, 5.0], [1.5, 5.0]]   # the shelf row above it
start: [0.8, 2.5]
goal: [13.2, 2.5]
path: null
obstacles:
  - obstacle_id: pallet
    polygon: [[6.4, 1.9], [7.6, 1.9], [7.6, 2.9], [6.4, 2.9]]
lidar:
  source: scan
  rate_hz: 10
  beams: 360
  range_min_m: 0.12
  range_max_m: 8.0
  noise_m: 0.01
filter:
  rate_hz: 20
  epsilon_m: 0.2
  beta: 0.95
  gamma_m: 0.29
  alpha_per_s: 1.0
  v_max_mps: 0.6
  sources:
    - name: scan
      kind: laser_scan
      noise_m: 0.02
      timeout_s: 0.35
follower:
  rate_hz: 10
  lookahead_m: 0.6
  speed_mps: 0.5
  goal_tolerance_m: 0.15
localization:
  model: random_walk
  epsilon_m: 0.2
  sigma_m_per_sqrt_s: 0.05
run:
  rate_hz: 100
  max_time_s: 60
  stuck_window_s: 6.0
  seed: 2
stack:
  pose_timeout_s: 0.5
  ref_timeout_s: 0.5
  watchdog_s: 0.5
  planner_inflation_m: 0.5
monte_carlo:
  start_jitter_m: 0.2
  goal_jitter_m: 0.2
  min_clearance_m: 0.5
