# Issue 21's reproduction: the safety filter's process is stopped (SIGSTOP) for 0.45 s every
# 0.8 s, from t = 1 s to t = 20 s, while the robot drives toward a spill reported well ahead
# (sim/scenarios/net_spill_ahead_weak_brakes.yaml). Before command deadlines the world's drive
# watchdog held the last u_safe for up to 0.5 s, where the filter certified one period (0.1 s).
#   safenav experiment chaos net_spill_ahead_weak_brakes --schedule filter_pauses --runs 8
description: SIGSTOP the safety filter 0.45 s every 0.8 s (issue 21)
repeat:
  - every_s: 0.8
    until_s: 20.0
    event: {kind: pause, t_s: 1.0, target: safety_filter, duration_s: 0.45}
