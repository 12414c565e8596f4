"""The ROS 2 (rmw_zenoh) adapter as its own process: Nav2 on one side, the stack on the other."""
