what: 'collision_monitor-style stop test: a lethal cell under the robot'
cmd_topic: /cmd_vel
obstacle_topic: /local_costmap/costmap
obstacle_window_s:
- 3.0
- 8.0
time_base: log time since the bag's first message
