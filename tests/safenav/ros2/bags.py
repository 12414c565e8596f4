"""Test helper: a bare MCAP recording copied into a rosbag2 folder, as ``ros2 bag`` leaves one."""

from __future__ import annotations

from pathlib import Path

from mcap.reader import make_reader
from rosbags.rosbag2 import StoragePlugin, Writer

from safenav.ros2 import wire


def rosbag2_folder(src: Path, folder: Path, storage: StoragePlugin = StoragePlugin.SQLITE3) -> Path:
    """Every message of the bare MCAP ``src`` into the new rosbag2 folder ``folder``."""
    ts = wire.typestore("jazzy")
    with src.open("rb") as fh, Writer(folder, version=9, storage_plugin=storage) as w:
        conns: dict[str, object] = {}
        for schema, channel, message in make_reader(fh).iter_messages():
            assert schema is not None
            if channel.topic not in conns:
                conns[channel.topic] = w.add_connection(channel.topic, schema.name, typestore=ts)
            w.write(conns[channel.topic], message.log_time, message.data)  # type: ignore[arg-type]
    return folder
