"""Read what a damaged MCAP file still holds: every complete record up to the cut.

A robot that crashed or lost power while recording leaves an MCAP file without its
summary and footer (the last few hundred bytes), or cut anywhere in its data section.
The indexed reader (``mcap.reader.make_reader``) starts from the footer and fails on
such a file; :func:`scan` reads it front to back instead, record by record, the way
``mcap recover`` (the MCAP command line's recovery) does:

- the magic and the header first (an empty file, or one without MCAP's magic, is
  refused with that said);
- every schema, channel and message record of the data section, and every *complete*
  chunk (its CRC checked when it has one: a chunk that fails it, or does not
  decompress, is skipped and counted, as ``mcap recover`` skips invalid chunks);
- the chunk the cut falls into: an uncompressed one (safenav's recorder writes those)
  gives every message record that is complete before the cut; a compressed one is lost;
- the scan ends at the data section's end (``DataEnd``: the summary after it is not
  needed), at the footer, or at the cut.

:class:`Recovery` says how much came back and why the scan stopped. Pure file
reading: no decoding of the messages (:mod:`safenav.ros2.bag` does that).
"""

from __future__ import annotations

import struct
from collections import Counter
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import IO

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import breakup_chunk

from safenav.errors import TrajectoryError

#: The 8 bytes every MCAP file starts (and ends) with.
MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = 9  # opcode (1 byte) + length (8 bytes, little endian)
#: The fixed part of a chunk record before its compression name: start and end times,
#: uncompressed size (8 bytes each) and CRC (4).
_CHUNK_FIXED = 28


@dataclass
class Recovery:
    """What :func:`scan` got back from one file (counts of complete records)."""

    path: Path
    size_bytes: int
    #: Bytes of the file the complete records span (from its start).
    read_bytes: int = 0
    messages: int = 0
    chunks: int = 0
    #: Chunks skipped whole: a CRC that does not match, or data that does not decompress.
    invalid_chunks: int = 0
    #: Messages recovered from the (uncompressed) chunk the cut falls into.
    cut_chunk_messages: int = 0
    #: Why the scan stopped: ``data end``, ``footer``, or the cut (what it fell into).
    stopped: str = ""
    #: Whether the file is whole (its data section ended properly).
    complete: bool = False

    def describe(self) -> str:
        """One line: how much was recovered and where the file ends."""
        chunks = f"{self.chunks} complete chunk{'s' if self.chunks != 1 else ''}"
        if self.cut_chunk_messages:
            chunks += f" and {self.cut_chunk_messages} messages of the chunk the cut falls into"
        if self.invalid_chunks:
            chunks += f"; {self.invalid_chunks} invalid chunk(s) skipped"
        if self.complete:
            return (
                f"{self.path}: no summary or footer (the recording was not closed): read front to"
                f" back, its data section is whole: {self.messages} messages ({chunks})"
            )
        return (
            f"{self.path}: cut short: recovered {self.messages} messages ({chunks}) from its"
            f" first {self.read_bytes:,} of {self.size_bytes:,} bytes; {self.stopped}"
        )


@dataclass
class Scan:
    """The records of a scan, in file order: schemas and channels by id, and every message
    ``(channel_id, log_time_ns, data)`` (only of the channels asked for, if any)."""

    recovery: Recovery
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    counts: Counter[int] = field(default_factory=Counter)

    def topics(self) -> dict[str, str]:
        """Topic → message type (the schema's name; ``?`` without one)."""
        return {
            ch.topic: self.schemas[ch.schema_id].name if ch.schema_id in self.schemas else "?"
            for ch in self.channels.values()
        }

    def topic_counts(self) -> dict[str, int]:
        """Topic → number of messages recovered."""
        n: Counter[str] = Counter()
        for cid, k in self.counts.items():
            ch = self.channels.get(cid)
            n[ch.topic if ch is not None else f"<channel {cid}>"] += k
        return dict(n)


def check_magic(fh: IO[bytes], path: Path, size: int) -> None:
    """Refuse an empty file, or one that does not start with MCAP's magic."""
    if size == 0:
        raise TrajectoryError(f"{path}: empty file (0 bytes)")
    head = fh.read(len(MAGIC))
    if head != MAGIC[: len(head)] or len(head) < len(MAGIC):
        what = f"only {size} bytes" if len(head) < len(MAGIC) else "no MCAP magic at its start"
        raise TrajectoryError(f"{path}: not an MCAP file ({what})")


def scan(
    path: str | Path, *, messages: list[Message] | None = None, topics: Collection[str] = ()
) -> Scan:
    """Scan ``path`` front to back (see the module docstring); with ``messages`` (a list),
    every recovered message record on one of ``topics`` is appended to it, in file order."""
    p = Path(path)
    size = p.stat().st_size
    out = Scan(Recovery(p, size))
    with p.open("rb") as fh:
        check_magic(fh, p, size)
        out.recovery.read_bytes = len(MAGIC)
        for rec in _records(fh, out, size):
            _take(out, rec, messages, topics)
    return out


def _take(
    out: Scan,
    rec: Schema | Channel | Message,
    messages: list[Message] | None,
    topics: Collection[str],
) -> None:
    if isinstance(rec, Schema):
        out.schemas[rec.id] = rec
    elif isinstance(rec, Channel):
        out.channels[rec.id] = rec
    else:
        out.counts[rec.channel_id] += 1
        out.recovery.messages += 1
        ch = out.channels.get(rec.channel_id)
        if messages is not None and ch is not None and ch.topic in topics:
            messages.append(rec)


def _records(fh: IO[bytes], out: Scan, size: int) -> Iterator[Schema | Channel | Message]:
    """The data section's schema, channel and message records (those inside complete chunks
    included), up to its end or the cut; updates ``out.recovery`` as it goes."""
    r = out.recovery
    while True:
        at = r.read_bytes
        head = fh.read(_RECORD_HEAD)
        if not head:
            r.stopped = (
                f"the file ends after a complete record at byte {at:,} (no summary, no footer)"
            )
            return
        if len(head) < _RECORD_HEAD:
            r.stopped = f"cut inside a record's header at byte {at:,}"
            return
        opcode, length = struct.unpack("<BQ", head)
        if length > size - at - _RECORD_HEAD:
            yield from _cut_record(fh, out, opcode, at, size - at - _RECORD_HEAD)
            return
        body = fh.read(length)
        r.read_bytes = at + _RECORD_HEAD + length
        if opcode in (Opcode.DATA_END, Opcode.FOOTER):
            r.complete = True
            r.stopped = "its data section is whole"
            return
        if opcode == Opcode.CHUNK:
            yield from _chunk(body, out)
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
            rec = _parse(opcode, body)
            if rec is not None:
                yield rec


def _parse(opcode: int, body: bytes) -> Schema | Channel | Message | None:
    stream = ReadDataStream(BytesIO(body))
    rec: Schema | Channel | Message | None = None
    if opcode == Opcode.SCHEMA:
        rec = Schema.read(stream)
    elif opcode == Opcode.CHANNEL:
        rec = Channel.read(stream)
    elif opcode == Opcode.MESSAGE:
        rec = Message.read(stream, len(body))
    return rec


def _chunk(body: bytes, out: Scan) -> Iterator[Schema | Channel | Message]:
    try:
        chunk = Chunk.read(ReadDataStream(BytesIO(body)))
        records = breakup_chunk(chunk, validate_crc=chunk.uncompressed_crc != 0)
    except Exception:  # a CRC that does not match, a compression that fails: skip it whole
        out.recovery.invalid_chunks += 1
        return
    out.recovery.chunks += 1
    for rec in records:
        if isinstance(rec, Schema | Channel | Message):
            yield rec


def _cut_record(
    fh: IO[bytes], out: Scan, opcode: int, at: int, available: int
) -> Iterator[Schema | Channel | Message]:
    """The record the cut falls into: what an uncompressed chunk still holds."""
    r = out.recovery
    try:
        name = Opcode(opcode).name.lower().replace("_", " ")
    except ValueError:
        name = f"unknown (opcode {opcode})"
    r.stopped = f"cut inside a {name} record at byte {at:,}"
    if opcode != Opcode.CHUNK or available < _CHUNK_FIXED + 4:
        return
    body = fh.read(available)
    (n_name,) = struct.unpack_from("<I", body, _CHUNK_FIXED)
    start = _CHUNK_FIXED + 4 + n_name + 8  # the records follow their 8-byte length
    if body[_CHUNK_FIXED + 4 : _CHUNK_FIXED + 4 + n_name] != b"" or start > len(body):
        r.stopped += " (a compressed chunk: its messages are lost)"
        return
    records = body[start:]
    pos = 0
    while pos + _RECORD_HEAD <= len(records):
        op, length = struct.unpack_from("<BQ", records, pos)
        if pos + _RECORD_HEAD + length > len(records):
            break
        rec = _parse(op, records[pos + _RECORD_HEAD : pos + _RECORD_HEAD + length])
        pos += _RECORD_HEAD + length
        if rec is not None:
            if isinstance(rec, Message):
                r.cut_chunk_messages += 1
            yield rec
    r.read_bytes = at + _RECORD_HEAD + start + pos
