"""The live view: the running stack served to Foxglove over its WebSocket protocol.

``python -m services.live`` (started by ``safenav up --live``, or attached to a
running stack by ``safenav view``) subscribes to the stack's topics, turns each
sample into the channels of :class:`safenav.ros2.channels.Scene` — the recording's
channels: same topics, ROS 2 types and frames — and serves them with the Foxglove SDK.
"""
