"""The MCAP writer: bus samples in, a ROS 2 MCAP file out (no bus, no Zenoh).

:meth:`McapRecorder.write` decodes one bus sample and writes what
:func:`safenav.ros2.channels.samples` makes of it — each ROS 2 message as CDR on
its channel ``/<key>`` with a ``ros2msg`` schema, and the views derived from it
(the field and the map as grids, the zones, the ε disc, footprints, u_ref/u_safe
arrows, the filter's status as numbers: the channels the live view serves, one
:class:`~safenav.ros2.channels.Scene` per file), log time = the receive time (ns
since the epoch), publish time = the message's stamp; a latched channel (the map on
``/map``, the field, the zones, the path, the filter's config) is offered transient local
(its ``offered_qos_profiles``, as rosbag2 writes them), the others volatile. A recording
holds what a replay needs to filter again exactly (the filter's config, every step's
inputs on ``…/filter/step``, the fields' data: :mod:`app.replay.recorded`). Messages
with neither and undecodable samples are not written; they are counted in
:attr:`McapRecorder.counts` (``skipped:<Message>``, ``undecodable``). The file
is finished (summary and index written) on :meth:`~McapRecorder.close`.
"""

from __future__ import annotations

import logging
import threading
from collections import Counter
from pathlib import Path
from typing import IO

from mcap.writer import CompressionType, Writer

from safenav.clock import wall_time_ns
from safenav.errors import MessageError
from safenav.messages import decode
from safenav.ros2 import channels, wire

log = logging.getLogger(__name__)


class McapRecorder:
    """Writes converted samples to one MCAP file; :meth:`close` finishes it (thread-safe)."""

    def __init__(self, path: str | Path, *, distro: str = "jazzy") -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.distro = wire.check_distro(distro)
        self._fh: IO[bytes] = self.path.open("wb")
        self._w = Writer(self._fh, compression=CompressionType.NONE)
        self._w.start(profile="ros2", library="safenav")
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._seq: Counter[int] = Counter()
        self.counts: Counter[str] = Counter()
        #: What the views remember across samples (the last estimate, ε, γ, the field's
        #: base): one per file.
        self.scene = channels.Scene(distro=self.distro, recording=True)
        self._lock = threading.Lock()
        self._closed = False

    def _channel(self, topic: str, ros_type: str, latched: bool) -> int:
        ch = self._channels.get((topic, ros_type))
        if ch is not None:
            return ch
        sid = self._schemas.get(ros_type)
        if sid is None:
            sid = self._w.register_schema(
                name=ros_type,
                encoding=channels.SCHEMA_ENCODING,
                data=channels.schema(ros_type, self.distro),
            )
            self._schemas[ros_type] = sid
        ch = self._w.register_channel(
            topic=topic,
            message_encoding=channels.MESSAGE_ENCODING,
            schema_id=sid,
            metadata={"offered_qos_profiles": channels.qos_profile(latched)},
        )
        self._channels[(topic, ros_type)] = ch
        return ch

    def write(self, key: str, payload: bytes, log_time_ns: int | None = None) -> int:
        """Convert and write one sample on ``key``; returns the number of messages written."""
        try:
            msg = decode(payload)
        except MessageError:
            self.counts["undecodable"] += 1
            return 0
        if not channels.recorded(type(msg)):
            self.counts[f"skipped:{type(msg).__name__}"] += 1
            return 0
        now = wall_time_ns() if log_time_ns is None else log_time_ns
        with self._lock:
            if self._closed:
                return 0
            out = channels.samples(key, msg, self.distro, scene=self.scene)
            for s in out:
                ch = self._channel(s.topic, s.ros_type, s.latched)
                self._seq[ch] += 1
                self._w.add_message(
                    channel_id=ch,
                    log_time=now,
                    publish_time=s.publish_time_ns or now,
                    data=s.data,
                    sequence=self._seq[ch],
                )
                self.counts["written"] += 1
        return len(out)

    def close(self) -> None:
        """Write the summary and close the file; idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._w.finish()  # type: ignore[no-untyped-call]
            self._fh.close()
        log.info("recorded %d messages to %s", self.counts["written"], self.path)
