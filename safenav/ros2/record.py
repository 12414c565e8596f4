"""Record every ``safenav/**`` message of a run to MCAP with ROS 2 schemas (Foxglove-ready).

``python -m safenav.ros2.record --out FILE.mcap --connect tcp/127.0.0.1:7447
[--robot r1] [--mode client] [--tls-dir DIR [--identity recorder]]``
subscribes to ``safenav/<robot>/**`` and writes each
sample, converted to a standard ROS 2 message, as CDR with a ``ros2msg``
schema (the full ``.msg`` text with its dependencies, as rosbag2 writes it),
on the topic ``/<key>`` (e.g. ``/safenav/r1/pose/estimate``), log time = the
receive time (ns since the epoch). Foxglove Studio and ``ros2 bag`` open the
file without plug-ins.

What is written for each sample (its ROS 2 form, and the views derived from it:
the field as a grid, the zones, the ε disc, footprints, u_ref/u_safe arrows, the
filter's status as numbers) is :class:`safenav.ros2.channels.Scene`'s, the same
channels the live view serves (``safenav up --live``), so one Foxglove layout opens
both. Undecodable samples are not written; they are counted in
:attr:`McapRecorder.counts`. The file is finished (summary and index written) on
close — on SIGINT/SIGTERM for the process.
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import IO

from mcap.writer import CompressionType, Writer

from safenav.bus import Bus
from safenav.errors import MessageError
from safenav.messages import decode
from safenav.ros2 import wire
from safenav.ros2.channels import Scene, _ns, schema_text, serialize
from safenav.runtime.node import NodeBase
from safenav.topics import ALL, DEFAULT_ROBOT

log = logging.getLogger(__name__)

SERVICE = "recorder"


class McapRecorder:
    """Writes converted samples to one MCAP file; :meth:`close` finishes it."""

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
        #: The views' state (ε, γ, the last estimate, the field's base): one per file.
        self.scene = Scene(distro=self.distro)
        self._lock = threading.Lock()
        self._closed = False

    def _channel(self, topic: str, ros_type: str) -> int:
        ch = self._channels.get((topic, ros_type))
        if ch is not None:
            return ch
        sid = self._schemas.get(ros_type)
        if sid is None:
            text = schema_text(ros_type, self.distro)
            sid = self._w.register_schema(name=ros_type, encoding="ros2msg", data=text.encode())
            self._schemas[ros_type] = sid
        ch = self._w.register_channel(topic=topic, message_encoding="cdr", schema_id=sid)
        self._channels[(topic, ros_type)] = ch
        return ch

    def write(self, key: str, payload: bytes, log_time_ns: int | None = None) -> int:
        """Convert and write one sample on ``key``; returns the number of messages written."""
        try:
            msg = decode(payload)
        except MessageError:
            self.counts["undecodable"] += 1
            return 0
        now = time.time_ns() if log_time_ns is None else log_time_ns
        with self._lock:
            if self._closed:
                return 0
            out = self.scene.convert(key, msg)
            for o in out:
                ch = self._channel(o.topic, o.ros_type)
                data = serialize(o.obj, o.ros_type, self.distro)
                self._seq[ch] += 1
                pub = _ns(msg.stamp_s) or now
                self._w.add_message(
                    channel_id=ch, log_time=now, publish_time=pub, data=data, sequence=self._seq[ch]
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


class RecorderNode(NodeBase):
    """Subscribes ``safenav/**`` on ``bus`` and writes every sample to ``recorder``."""

    SERVICE = SERVICE

    def __init__(self, bus: Bus, recorder: McapRecorder, *, robot: str | None = None) -> None:
        super().__init__(bus, robot=robot or DEFAULT_ROBOT)
        self.recorder = recorder
        self.robot = robot

    def on_start(self) -> None:
        # one robot's namespace when it is given (all an access-controlled
        # router lets the recorder identity see), else every robot
        if self.robot is None:
            self.subscribe(ALL, self._on_sample)
        else:  # the robot's namespace and its site's
            self.subscribe(self.topics.all, self._on_sample)
            self.subscribe(self.topics.site_all, self._on_sample)
        if self.robot is not None:
            self.declare_alive()

    def _on_sample(self, key: str, payload: bytes) -> None:
        self.recorder.write(key, payload)

    def on_close(self) -> None:
        self.recorder.close()


PROG = "python -m safenav.ros2.record"


def main(argv: Sequence[str] | None = None) -> int:
    """Record until SIGINT/SIGTERM; 0 on success, 2 on a bad option."""
    from safenav.runtime.main import cli_main, run_node  # noqa: PLC0415 (light start)
    from safenav.runtime.options import CommonOptions, add_common_args  # noqa: PLC0415

    ap = argparse.ArgumentParser(prog=PROG, description=__doc__)
    ap.add_argument("--out", required=True, help="MCAP file to write")
    ap.add_argument("--distro", default="jazzy")
    add_common_args(ap)  # --robot, --mode, --connect, --tls-dir/--identity, …
    ap.set_defaults(mode="client")

    def run(args: argparse.Namespace, opts: CommonOptions) -> int:
        def make(bus: Bus) -> RecorderNode:
            return RecorderNode(bus, McapRecorder(args.out, distro=args.distro), robot=opts.robot)

        return run_node(SERVICE, opts, make)

    # only --fault rules given here: $SAFENAV_FAULTS is meant for the services
    return cli_main(PROG, argv, ap, run, environ={})


if __name__ == "__main__":
    sys.exit(main())
