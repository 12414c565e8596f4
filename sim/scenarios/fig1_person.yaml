# The Fig. 1 room (fig1_room) with what the map does not show: a person crosses the robot's
# path. The planner plans from the map, the EDF server's field is the map's, the external
# sensor reports no zone: only the robot's own lidar (the filter's `scan` source, robot
# frame) sees the person. When the robot is on its last leg, going up past the pillar,
# the person comes from the right-hand wall at 1 m/s, stops in the robot's route for 3 s
# and walks on across it to the shelf: a filter that reads only the map drives into them;
# one that reads the scan stops in front of them and waits. (The person moves: the filter takes each reading as
# standing still for its age, docs/robust_constraint.md § 10.)
name: fig1_person
description: Fig. 1 room, a person crossing the robot's path that only its lidar sees.
map:
  bounds: [0.0, 0.0, 10.0, 6.0]
  resolution_m: 0.05
  walls: true
  polygons:
    - [[2.8, 0.0], [3.4, 0.0], [3.4, 3.6], [2.8, 3.6]]     # shelf from the bottom wall
    - [[6.8, 2.4], [7.4, 2.4], [7.4, 6.0], [6.8, 6.0]]     # shelf from the top wall
  circles:
    - [8.6, 1.0, 0.3]                                       # a pillar
start: [1.0, 1.0]
goal: [9.0, 4.8]
path: null                                                  # planned from the map
obstacles:
  - obstacle_id: person
    circle: [9.7, 3.5, 0.25]
    path: [[9.7, 3.5], [8.6, 3.5], [7.7, 3.5]]              # into the route, then on across
    speed_mps: 1.0
    start_s: 29.5
    dwell_s: 3.0
lidar:
  source: scan
  rate_hz: 10
  beams: 360
  range_min_m: 0.12
  range_max_m: 8.0
  noise_m: 0.01
filter:
  rate_hz: 20
  epsilon_m: 0.25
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
  speed_mps: 0.4
  goal_tolerance_m: 0.15
localization:
  model: random_walk
  epsilon_m: 0.25
  sigma_m_per_sqrt_s: 0.05
run:
  rate_hz: 100
  max_time_s: 90
  seed: 1
stack:
  pose_timeout_s: 0.5
  ref_timeout_s: 0.5
  watchdog_s: 0.5
  planner_inflation_m: 0.6
monte_carlo:
  start_jitter_m: 0.2
  goal_jitter_m: 0.2
  min_clearance_m: 0.6
