"""The live view: the running stack served to Foxglove over its WebSocket protocol.

``python -m services.live`` (started by ``safenav up --live``, or attached to a
running stack by ``safenav view``) subscribes to the stack's topics, turns each
sample into the channels of :class:`safenav.ros2.channels.Scene` — the recording's
channels: same topics, ROS 2 types and frames — and serves them with the Foxglove SDK.
"""

from __future__ import annotations

from typing import Final

#: Where the live view serves without an address: Foxglove's default port, this host only
#: (``0.0.0.0:8765`` serves every interface). Here, light, for the command line.
DEFAULT_ADDRESS: Final = "127.0.0.1:8765"
