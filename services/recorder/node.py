"""The recorder node: every sample of its robot and its site (or of every robot) to MCAP.

With a robot (``--robot``, the launcher always gives one) it subscribes to
``safenav/<robot>/**`` and ``safenav/<site>/**`` — all an access-controlled
router lets the ``recorder`` identity see — and declares its liveliness token
``Topics.alive("recorder")``; without one, to ``safenav/**``. The file is
finished when the node closes (SIGINT/SIGTERM for the process).
"""

from __future__ import annotations

from safenav.bus import Bus
from safenav.roster import Roster
from safenav.runtime.node import NodeBase
from safenav.topics import ALL, DEFAULT_ROBOT
from services.recorder.core import McapRecorder

SERVICE = Roster.recorder.name


class RecorderNode(NodeBase):
    """Subscribes on ``bus`` and writes every sample to ``recorder``."""

    SERVICE = SERVICE

    def __init__(self, bus: Bus, recorder: McapRecorder, *, robot: str | None = None) -> None:
        super().__init__(bus, robot=robot or DEFAULT_ROBOT)
        self.recorder = recorder
        self.robot = robot

    def on_start(self) -> None:
        if self.robot is None:
            self.subscribe(ALL, self._on_sample)
            return
        self.subscribe(self.topics.all, self._on_sample)
        self.subscribe(self.topics.site_all, self._on_sample)
        self.declare_alive()

    def _on_sample(self, key: str, payload: bytes) -> None:
        self.recorder.write(key, payload)

    def on_close(self) -> None:
        self.recorder.close()
