"""``safenav replay BAG``: the safety filter offline on a ROS 2 recording (the bag tool)."""
