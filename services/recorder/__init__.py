"""The MCAP recorder as its own process; what it writes is :mod:`safenav.ros2.channels`'s."""
