# The paper's numerical experiment (Fig. 5/6), rebuilt in simulation.
#
# A room corner with a board leaning against the wall at 30°: the room's wall
# above (y ≥ 1 m) and the board form an acute wedge, and the inflated safe set
# {d ≥ γ + ε} has an acute inside corner there. The path is deliberately bad
# (as in the paper): it runs 0.3 m from the wall and the board — closer than
# γ + ε — into the corner, back along the board, around its lower end through
# a 1.1 m opening between the board and a square pillar, to the goal. The estimate is
# biased by −ε in x₂ (x̂ = x − (0, 0.25)), so the true robot is always 0.25 m
# closer to the wall above than the filter thinks.
name: beta_sweep
description: >-
  Paper's numerical setting: single integrator, filter and simulation at 100 Hz,
  eps = 0.25 m, gamma = 0.29 m, estimate biased by -eps in x2, 1.1 m narrowest
  opening, a path that violates safety if followed.
map:
  bounds: [-1.0, -3.0, 8.0, 1.1]   # room walls 0.1 m thick: the wall above is y >= 1.0
  resolution_m: 0.05
  walls: true
  polygons:
    - [[6.025, 0.9567], [3.4269, -0.5433], [3.3769, -0.4567], [5.975, 1.0433]]  # board at 30°
    # square pillar (0.6 m, turned 30°): its face is 1.100 m from the board's end face
    - [[2.0797, -1.6098], [2.5993, -1.3098], [2.2993, -0.7902], [1.7797, -1.0902]]
start: [0.3, 0.2]
goal: [3.9, -1.7]
path:
  - [0.0, 0.7]
  - [4.8804, 0.7]
  - [3.2519, -0.2402]
  - [2.8, -0.8]
  - [3.9, -1.7]
filter:
  rate_hz: 100
  epsilon_m: 0.25
  gamma_m: 0.29
  alpha_per_s: 1.0
  beta: 0.95
follower:
  rate_hz: 100
  lookahead_m: 0.75
  speed_mps: 0.5
  goal_tolerance_m: 0.1
  # progress check: after 3 s within 5 cm of one point the follower skips one
  # look-ahead of the path (the part the filter does not let it follow)
  blocked_time_s: 3.0
localization:
  model: constant_bias
  bias_m: [0.0, -0.25]
run:
  rate_hz: 100
  max_time_s: 120
  stuck_window_s: 10
  stuck_distance_m: 0.05
sweep:
  betas: [0.0, 0.5, 0.8, 0.9, 0.95, 1.0, 1.05, 2.0]
  zoom: [2.0, -2.2, 6.2, 1.1]
