"""Read ROS 2 recordings as users have them: a bare ``.mcap`` file or a rosbag2 folder.

:func:`open_bag` accepts

- a bare MCAP file (``ros2 bag record -s mcap`` output copied out of its folder,
  Foxglove exports, ``safenav up --record``): read with the ``mcap`` package,
  no ``metadata.yaml`` needed, CDR decoded with rosbags' typestore;
- a rosbag2 folder (MCAP or sqlite3 inside, ``metadata.yaml``), a ``.db3`` file
  in such a folder, or a ROS 1 ``.bag``: read with rosbags' ``AnyReader``.

A recording cut short (a robot that crashed or lost power while recording: no
summary, no footer, or cut anywhere) is read front to back instead
(:func:`safenav.ros2.recover.scan`): every complete chunk and message up to the
cut, the bare file's or, when ``AnyReader`` cannot read a folder, its ``.mcap``
files'; :attr:`Bag.recovered` says how much came back (:meth:`Bag.notes`). An
empty file is refused as such.

Every problem is a :class:`~safenav.errors.TrajectoryError` naming the file;
:meth:`Bag.describe` lists the bag's topics with their types and message
counts, for error messages that tell the user what the bag has.
"""

from __future__ import annotations

import logging
import struct
from collections import Counter
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from safenav.errors import TrajectoryError
from safenav.ros2 import recover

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

    #: What front-to-back scans got back from files that could not be read whole (see the
    #: module docstring); empty for a whole recording.
    recovered: tuple[recover.Recovery, ...] = ()
    #: The MCAP files read by scanning (the bare file, or a folder's); empty: read indexed.
    scanned: tuple[Path, ...] = ()

    def notes(self) -> list[str]:
        """What a user must know about how the bag was read: one line per file read front to
        back (``…: cut short: recovered N messages (…) from its first B of S bytes; …``)."""
        return [r.describe() for r in self.recovered]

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
        if self.scanned:
            yield from _scanned_messages(self.scanned, wanted)
        elif self.bare_mcap:
            yield from _mcap_messages(self.path, wanted)
        else:
            yield from _anyreader_messages(self.path, wanted)


def open_bag(path: str | Path) -> Bag:
    """Open ``path`` (see the module docstring); raises TrajectoryError naming it."""
    p = Path(path)
    if not p.exists():
        raise TrajectoryError(f"{p}: no such bag file or folder")
    if p.is_file() and p.suffix == ".mcap":
        indexed = _mcap_topics(p)
        if indexed is None:
            return _scanned_bag(p, (p,), bare_mcap=True)
        return Bag(p, *indexed, bare_mcap=True, start_ns=_mcap_start_ns(p))
    if p.is_file() and p.stat().st_size == 0:
        raise TrajectoryError(f"{p}: empty file (0 bytes)")
    bag_path = p.parent if p.is_file() and p.suffix == ".db3" else p
    from rosbags.highlevel import AnyReader, AnyReaderError  # noqa: PLC0415

    try:
        with AnyReader([bag_path], default_typestore=_typestore()) as reader:
            topics = {c.topic: c.msgtype for c in reader.connections}
            n: Counter[str] = Counter()
            for c in reader.connections:
                n[c.topic] += c.msgcount
            start = int(reader.start_time) if reader.connections else 0
    except (AnyReaderError, OSError, ValueError, struct.error) as exc:
        files = tuple(sorted(bag_path.glob("*.mcap"))) if bag_path.is_dir() else ()
        if not files:
            raise TrajectoryError(f"{p}: not a readable ROS bag: {exc}") from None
        log.info("%s: %s; reading its MCAP files front to back", p, exc)
        return _scanned_bag(bag_path, files, bare_mcap=False)
    return Bag(bag_path, topics, dict(n), bare_mcap=False, start_ns=start)


def _scanned_bag(path: Path, files: tuple[Path, ...], *, bare_mcap: bool) -> Bag:
    """A bag read by scanning ``files`` front to back (:func:`safenav.ros2.recover.scan`)."""
    topics: dict[str, str] = {}
    counts: Counter[str] = Counter()
    found = []
    for f in files:
        s = recover.scan(f)
        topics |= s.topics()
        counts.update(s.topic_counts())
        found.append(s.recovery)
    return Bag(path, topics, dict(counts), bare_mcap, recovered=tuple(found), scanned=files)


def _typestore() -> Any:
    """The typestore messages are decoded with: Jazzy's, with safenav's own message types
    (a recording of the stack holds them)."""
    from safenav.ros2 import channels  # noqa: PLC0415  (it loads the field code: when used)

    return channels.typestore("jazzy")


def _mcap_reader(fh: Any, p: Path) -> Any:
    from mcap.reader import make_reader  # noqa: PLC0415

    try:
        return make_reader(fh)
    except Exception as exc:  # the mcap package raises several types
        raise TrajectoryError(f"{p}: not a readable MCAP file: {exc}") from None


def _mcap_topics(p: Path) -> tuple[dict[str, str], dict[str, int]] | None:
    """Topics and counts from the file's summary; None when it has none or the indexed
    reader cannot read it (a file cut short: scan it). An empty file or one that is no MCAP
    file is refused."""
    with p.open("rb") as fh:
        recover.check_magic(fh, p, p.stat().st_size)
        fh.seek(0)
        try:
            summary = _mcap_reader(fh, p).get_summary()
        except Exception as exc:  # the mcap package raises several types
            log.info("%s: no readable summary (%s): scanning it", p, exc)
            return None
    if summary is None or not summary.channels or summary.statistics is None:
        return None
    schemas = summary.schemas
    topics = {
        ch.topic: schemas[ch.schema_id].name if ch.schema_id in schemas else "?"
        for ch in summary.channels.values()
    }
    per_channel = summary.statistics.channel_message_counts
    counts: Counter[str] = Counter()
    for cid, ch in summary.channels.items():
        counts[ch.topic] += int(per_channel.get(cid, 0))
    return topics, dict(counts)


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
    store = _typestore()
    with p.open("rb") as fh:
        reader = _mcap_reader(fh, p)
        try:
            for schema, channel, message in reader.iter_messages(
                topics=sorted(wanted), log_time_order=True
            ):
                yield _decoded(store, p, schema, channel, message)
        except TrajectoryError:
            raise
        except Exception as exc:  # truncated or corrupt file
            raise TrajectoryError(f"{p}: not a readable MCAP file: {exc}") from None


def _decoded(store: Any, p: Path, schema: Any, channel: Any, message: Any) -> BagMessage:
    """One MCAP message record deserialized with ``store``; TrajectoryError names it."""
    name = schema.name if schema is not None else ""
    if schema is not None and name not in store.types and schema.encoding == "ros2msg":
        try:  # a type of no distribution: from the file's own definition
            register_schema(store, name, schema.data.decode("utf-8"))
        except Exception as exc:
            raise TrajectoryError(
                f"{p}: topic {channel.topic}: its definition of {name} does not parse: {exc}"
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
    return BagMessage(channel.topic, name, int(message.log_time), msg)


def _scanned_messages(files: tuple[Path, ...], wanted: set[str]) -> Iterator[BagMessage]:
    """The recovered messages on ``wanted`` of ``files``, in log-time order (each file is
    scanned again; only the wanted topics' records are kept, then sorted)."""
    store = _typestore()
    for f in files:
        records: list[Any] = []
        s = recover.scan(f, messages=records, topics=wanted)
        for m in sorted(records, key=_log_time):
            ch = s.channels[m.channel_id]
            yield _decoded(store, f, s.schemas.get(ch.schema_id), ch, m)


def _log_time(m: Any) -> int:
    return int(m.log_time)


def _anyreader_messages(p: Path, wanted: set[str]) -> Iterator[BagMessage]:
    from rosbags.highlevel import AnyReader, AnyReaderError  # noqa: PLC0415

    try:
        with AnyReader([p], default_typestore=_typestore()) as reader:
            conns = [c for c in reader.connections if c.topic in wanted]
            for conn, t_ns, raw in reader.messages(connections=conns):
                yield BagMessage(
                    conn.topic, conn.msgtype, int(t_ns), reader.deserialize(raw, conn.msgtype)
                )
    except (AnyReaderError, OSError, ValueError) as exc:
        raise TrajectoryError(f"{p}: cannot read the bag: {exc}") from None
