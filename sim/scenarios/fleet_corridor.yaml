# Two robots on one edge (docker-compose.fleet.yml, tests/network): the 10 m x 4 m
# room of net_corridor.yaml, r1 from the left to the right over the shelf, r2 along
# the top wall in the left half. They see each other (filter.neighbours: each filter
# reads the other's announcement; behind their own router in docker-compose.fleet.yml,
# so a cut link to the edge does not blind them). At t = 10 s the external sensor reports
# a zone in the far corner, off both routes: the one EDF server publishes one new field
# for both.
name: fleet_corridor
description: Two robots sharing one edge in the net_corridor room.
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
path: null
robots:
  - {name: r1, start: [1.0, 1.2], goal: [9.0, 1.2]}
  - {name: r2, start: [0.7, 2.2], goal: [3.0, 3.1]}
zones:
  - zone_id: pallet
    polygon: [[0.3, 0.2], [1.2, 0.2], [1.2, 0.6], [0.3, 0.6]]
    appear_s: 10.0
filter:
  rate_hz: 20
  epsilon_m: 0.25
  beta: 0.95
  gamma_m: 0.29
  alpha_per_s: 1.0
  v_max_mps: 0.8
  neighbours: true
follower:
  rate_hz: 10
  lookahead_m: 0.6
  speed_mps: 0.5
  goal_tolerance_m: 0.2
localization:
  model: random_walk
  epsilon_m: 0.25
  sigma_m_per_sqrt_s: 0.05
run:
  rate_hz: 50
  max_time_s: 80
  seed: 1
stack:
  pose_timeout_s: 0.5
  ref_timeout_s: 0.5
  watchdog_s: 0.5
  planner_inflation_m: 0.6
