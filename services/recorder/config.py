"""Recorder configuration (frozen, validated at start): where to write and for which ROS 2.

Command line only (``--out FILE.mcap``, ``--distro``); there is no file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict

from safenav.ros2.wire import Distro
from safenav.runtime.config import model_from_dict


class RecorderConfig(BaseModel):
    """``out``: the MCAP file written (its folder is created); ``distro``: the ROS 2
    distribution whose message definitions are the schemas."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    out: Path
    distro: Distro = "jazzy"

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RecorderConfig:
        """Validate the command-line values; ConfigError names the field."""
        return model_from_dict(cls, data, source="command line")
