"""Read ROS 2 recordings as users have them: a bare ``.mcap`` file or a rosbag2 folder.

:func:`open_bag` accepts

- a bare MCAP file (``ros2 bag record -s mcap`` output copied out of its folder,
  Foxglove exports, ``safenav up --record``): read with the ``mcap`` package,
  no ``metadata.yaml`` needed, CDR decoded with rosbags' typestore;
- a rosbag2 folder (MCAP or sqlite3 inside, ``metadata.yaml``), a ``.db3`` file
  in such a folder, or a ROS 1 ``.bag``: read with rosbags' ``AnyReader``.

Every problem is a :class:`~safenav.errors.TrajectoryError` naming the file;
:meth:`Bag.describe` lists the bag's topics with their types and message
counts, for error messages that tell the user what the bag has.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from safenav.errors import TrajectoryError
from safenav.ros2 import wire

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BagMessage:
    """One deserialized message: ``log_time_ns`` is the recorder's receive time (ns)."""

    topic: str
    msgtype: str
    log_time_ns: int
    msg: Any


@dataclass(frozen=True)
class Bag:
    """A recording: its topics (name → type) and message counts; messages read on demand."""

    path: Path
    topics: dict[str, str]
    counts: dict[str, int]
    bare_mcap: bool
    #: The log time of the bag's first message (ns; 0 when the bag does not say).
    start_ns: int = 0

    def describe(self) -> str:
        """``/odom (nav_msgs/msg/Odometry, 2639), …`` for every topic, sorted."""
        if not self.topics:
            return "no topics"
        return ", ".join(
            f"{t} ({m}, {self.counts.get(t, 0)})" for t, m in sorted(self.topics.items())
        )

    def of_type(self, *msgtypes: str) -> list[str]:
        """The topics carrying one of ``msgtypes``, sorted."""
        return sorted(t for t, m in self.topics.items() if m in msgtypes)

    def messages(self, topics: Collection[str]) -> Iterator[BagMessage]:
        """Deserialized messages on ``topics`` in log-time order."""
        wanted = set(topics)
        if self.bare_mcap:
            yield from _mcap_messages(self.path, wanted)
        else:
            yield from _anyreader_messages(self.path, wanted)


def open_bag(path: str | Path) -> Bag:
    """Open ``path`` (see the module docstring); raises TrajectoryError naming it."""
    p = Path(path)
    if not p.exists():
        raise TrajectoryError(f"{p}: no such bag file or folder")
    if p.is_file() and p.suffix == ".mcap":
        topics, counts = _mcap_topics(p)
        return Bag(p, topics, counts, bare_mcap=True, start_ns=_mcap_start_ns(p))
    bag_path = p.parent if p.is_file() and p.suffix == ".db3" else p
    from rosbags.highlevel import AnyReader, AnyReaderError  # noqa: PLC0415

    try:
        with AnyReader([bag_path], default_typestore=wire.typestore("jazzy")) as reader:
            topics = {c.topic: c.msgtype for c in reader.connections}
            n: Counter[str] = Counter()
            for c in reader.connections:
                n[c.topic] += c.msgcount
            start = int(reader.start_time) if reader.connections else 0
    except (AnyReaderError, OSError, ValueError) as exc:
        raise TrajectoryError(f"{p}: not a readable ROS bag: {exc}") from None
    return Bag(bag_path, topics, dict(n), bare_mcap=False, start_ns=start)


def _mcap_reader(fh: Any, p: Path) -> Any:
    from mcap.reader import make_reader  # noqa: PLC0415

    try:
        return make_reader(fh)
    except Exception as exc:  # the mcap package raises several types
        raise TrajectoryError(f"{p}: not a readable MCAP file: {exc}") from None


def _mcap_topics(p: Path) -> tuple[dict[str, str], dict[str, int]]:
    try:
        with p.open("rb") as fh:
            reader = _mcap_reader(fh, p)
            summary = reader.get_summary()
            if summary is not None and summary.channels:
                schemas = summary.schemas
                topics = {
                    ch.topic: schemas[ch.schema_id].name if ch.schema_id in schemas else "?"
                    for ch in summary.channels.values()
                }
                stats = summary.statistics
                per_channel = stats.channel_message_counts if stats is not None else {}
                counts: Counter[str] = Counter()
                for cid, ch in summary.channels.items():
                    counts[ch.topic] += int(per_channel.get(cid, 0))
                return topics, dict(counts)
            # no summary (an unfinished or streamed file): scan it
            topics, counts = {}, Counter()
            for schema, channel, _message in reader.iter_messages():
                topics[channel.topic] = schema.name if schema is not None else "?"
                counts[channel.topic] += 1
            return topics, dict(counts)
    except TrajectoryError:
        raise
    except Exception as exc:
        raise TrajectoryError(f"{p}: not a readable MCAP file: {exc}") from None


def _mcap_start_ns(p: Path) -> int:
    """The log time of an MCAP file's first message (its summary's, else scanned; ns)."""
    try:
        with p.open("rb") as fh:
            reader = _mcap_reader(fh, p)
            summary = reader.get_summary()
            if summary is not None and summary.statistics is not None:
                return int(summary.statistics.message_start_time)
            return min((int(m.log_time) for _s, _c, m in reader.iter_messages()), default=0)
    except TrajectoryError:
        raise
    except Exception:  # the topics' scan reports an unreadable file
        return 0


def register_schema(store: Any, name: str, text: str) -> None:
    """Register the types of a ``ros2msg`` schema (a type's definition, then each dependency
    after a line of ``=`` and ``MSG: pkg/Type``) that ``store`` does not know: what a bag
    written by ``ros2 bag record`` carries for types of no distribution (``nav2_msgs``)."""
    from rosbags.typesys import get_types_from_msg  # noqa: PLC0415

    parts = [p.strip("\n") for p in text.split("=" * 80)]
    types: dict[str, Any] = {}
    for i, part in enumerate(parts):
        lines = part.strip().splitlines()
        if i == 0:
            typ, body = name, part
        elif lines and lines[0].startswith("MSG: "):
            typ, body = lines[0][5:].strip(), "\n".join(lines[1:])
        else:
            continue
        if "/msg/" not in typ:
            typ = typ.replace("/", "/msg/", 1)
        if typ not in store.types:
            types.update(get_types_from_msg(body, typ))
    if types:
        store.register(types)


def _mcap_messages(p: Path, wanted: set[str]) -> Iterator[BagMessage]:
    store = wire.typestore("jazzy")
    with p.open("rb") as fh:
        reader = _mcap_reader(fh, p)
        try:
            for schema, channel, message in reader.iter_messages(
                topics=sorted(wanted), log_time_order=True
            ):
                name = schema.name if schema is not None else ""
                if schema is not None and name not in store.types and schema.encoding == "ros2msg":
                    try:  # a type of no distribution: from the file's own definition
                        register_schema(store, name, schema.data.decode("utf-8"))
                    except Exception as exc:
                        raise TrajectoryError(
                            f"{p}: topic {channel.topic}: its definition of {name} does not"
                            f" parse: {exc}"
                        ) from None
                if channel.message_encoding != "cdr" or name not in store.types:
                    raise TrajectoryError(
                        f"{p}: topic {channel.topic}: cannot decode {name or 'no schema'} "
                        f"({channel.message_encoding})"
                    )
                try:
                    msg = store.deserialize_cdr(message.data, name)
                except Exception as exc:
                    raise TrajectoryError(
                        f"{p}: topic {channel.topic}: message at {message.log_time} ns "
                        f"does not decode as {name}: {exc}"
                    ) from None
                yield BagMessage(channel.topic, name, int(message.log_time), msg)
        except TrajectoryError:
            raise
        except Exception as exc:  # truncated or corrupt file
            raise TrajectoryError(f"{p}: not a readable MCAP file: {exc}") from None


def _anyreader_messages(p: Path, wanted: set[str]) -> Iterator[BagMessage]:
    from rosbags.highlevel import AnyReader, AnyReaderError  # noqa: PLC0415

    try:
        with AnyReader([p], default_typestore=wire.typestore("jazzy")) as reader:
            conns = [c for c in reader.connections if c.topic in wanted]
            for conn, t_ns, raw in reader.messages(connections=conns):
                yield BagMessage(
                    conn.topic, conn.msgtype, int(t_ns), reader.deserialize(raw, conn.msgtype)
                )
    except (AnyReaderError, OSError, ValueError) as exc:
        raise TrajectoryError(f"{p}: cannot read the bag: {exc}") from None
