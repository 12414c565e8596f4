"""ROS 2 on the wire without ROS: rmw_zenoh's format, conversions, bags, recorded channels.

- :mod:`safenav.ros2.wire` — key expressions, liveliness tokens, attachments,
  type names and hashes, CDR (via the rosbags typestore).
- :mod:`safenav.ros2.convert` — ROS messages ↔ safenav messages (pure).
- :mod:`safenav.ros2.graph` — a raw Zenoh session that speaks rmw_zenoh.
- ``safenav replay BAG`` (:mod:`app.replay`) runs the filter offline on a recording.
- :mod:`safenav.ros2.channels` — what a bus sample becomes in a recording: its ROS 2 message,
  channel and schema (the recorder process is :mod:`services.recorder`).
"""
