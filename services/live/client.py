"""A Foxglove WebSocket protocol client: subscribe to every channel, decode what arrives.

It speaks the protocol itself (with ``websockets``; not the SDK's client): it offers
the subprotocols ``foxglove.sdk.v1`` (the SDK server's) and
``foxglove.websocket.v1`` (older servers'), reads the server's ``serverInfo``
and every ``advertise`` (text frames, JSON), subscribes to each advertised
channel by its id (``{"op": "subscribe", "subscriptions": [{"id", "channelId"}]}``),
and parses the binary *Message Data* frames: opcode ``0x01``, the subscription id
(uint32 LE), the log time (uint64 LE, ns), the payload. Each payload is decoded
as its channel advertises: ``cdr`` with a ``ros2msg`` schema (the schema text
alone, :func:`safenav.ros2.channels.schema_reader`) or ``json`` (with a
``jsonschema``, its ``required`` keys checked); another encoding counts as an
error. The tests and ``bench_stack`` use it; from a terminal::

    python -m services.live.client ws://127.0.0.1:8765 [--seconds 5] [--stall S]

prints each channel, its schema and how many messages arrived and decoded
(``--stall``: a slow client, as below; ``bench_stack`` runs it so).

:func:`watch` reads for a while and reports (:class:`Report`); ``stall_s``
makes it a *slow client*: it subscribes, then reads nothing for that long, with
a 4 KiB receive buffer, so the server's buffers for it fill (and the server must
drop, not wait), then reads again.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import socket
import struct
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Final
from urllib.parse import urlparse

SUBPROTOCOLS: Final = ("foxglove.sdk.v1", "foxglove.websocket.v1")
#: Binary opcode of a Message Data frame (server → client).
MESSAGE_DATA: Final = 0x01
_HEAD: Final = struct.Struct("<BIQ")  # opcode, subscription id, log time (ns)


@dataclass(frozen=True)
class ChannelInfo:
    """One advertised channel, as the server described it."""

    id: int
    topic: str
    encoding: str
    schema_name: str
    schema_encoding: str
    schema: str


@dataclass
class Received:
    """What arrived on one channel: message count, decoded ones, errors, the last decoded
    message, the arrival times (monotonic s) and log times (ns) of each, and the header
    stamps (ns) of the decoded ones that have a ROS header."""

    count: int = 0
    decoded: int = 0
    errors: list[str] = field(default_factory=list)
    last: Any = None
    arrivals_s: list[float] = field(default_factory=list)
    log_times_ns: list[int] = field(default_factory=list)
    stamps_ns: list[int] = field(default_factory=list)


@dataclass
class Report:
    """The session: the subprotocol agreed, ``serverInfo``, channels by id, what was
    received per channel id (only subscribed channels), and whether it was cut short."""

    subprotocol: str | None = None
    server_info: dict[str, Any] = field(default_factory=dict)
    channels: dict[int, ChannelInfo] = field(default_factory=dict)
    received: dict[int, Received] = field(default_factory=dict)
    #: Why the session ended before its time (the server closed it), or None.
    closed: str | None = None

    def by_topic(self) -> dict[str, tuple[ChannelInfo, Received]]:
        """Channels and what they delivered, by topic."""
        return {
            c.topic: (c, self.received.get(cid, Received())) for cid, c in self.channels.items()
        }


Decoder = Callable[[bytes], Any]


def decoder(ch: ChannelInfo) -> Decoder:
    """A decoder of ``ch``'s messages from what it advertises (ValueError if none is known)."""
    if ch.encoding == "cdr" and ch.schema_encoding == "ros2msg":
        from safenav.ros2.channels import schema_reader  # noqa: PLC0415

        return schema_reader(ch.schema_name, ch.schema)
    if ch.encoding == "json":
        required: list[str] = []
        if ch.schema_encoding == "jsonschema" and ch.schema:
            required = list(json.loads(ch.schema).get("required", []))

        def read_json(data: bytes) -> Any:
            obj = json.loads(data)
            missing = [k for k in required if k not in obj]
            if missing:
                raise ValueError(f"missing required keys {missing}")
            return obj

        return read_json
    raise ValueError(f"no decoder for encoding {ch.encoding!r} / schema {ch.schema_encoding!r}")


def _channel(obj: dict[str, Any]) -> ChannelInfo:
    return ChannelInfo(
        id=int(obj["id"]),
        topic=str(obj["topic"]),
        encoding=str(obj["encoding"]),
        schema_name=str(obj.get("schemaName", "")),
        schema_encoding=str(obj.get("schemaEncoding", "")),
        schema=str(obj.get("schema", "")),
    )


def _small_socket(url: str) -> socket.socket:
    """A connected TCP socket with a 4 KiB receive buffer (a slow client's)."""
    u = urlparse(url)
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.settimeout(10.0)
    sock.connect((u.hostname or "127.0.0.1", u.port or 80))
    sock.setblocking(False)
    return sock


class _Session:
    """One connection's state: the report, a decoder per channel, subscriptions by id."""

    def __init__(
        self, topics: set[str] | None, until: Callable[[Report], bool] | None = None
    ) -> None:
        self.rep = Report()
        self.topics = topics
        self.until = until
        self.decoders: dict[int, Decoder] = {}
        self.by_sub: dict[int, int] = {}  # subscription id → channel id

    async def run(self, url: str, seconds: float, stall_s: float) -> Report:
        from websockets.exceptions import ConnectionClosed  # noqa: PLC0415

        try:
            await self._run(url, seconds, stall_s)
        except ConnectionClosed as exc:  # the server ended it: what arrived is the report
            self.rep.closed = f"{type(exc).__name__}: {exc}"
        return self.rep

    async def _run(self, url: str, seconds: float, stall_s: float) -> None:
        from websockets.asyncio.client import connect  # noqa: PLC0415

        sock = _small_socket(url) if stall_s > 0 else None
        async with connect(
            url,
            subprotocols=list(SUBPROTOCOLS),  # type: ignore[arg-type]
            max_size=None,
            max_queue=1 if stall_s > 0 else 64,
            proxy=None,
            compression=None,
            ping_interval=None,  # no keepalive: a deliberate stall must not end the session
            sock=sock,
        ) as ws:
            self.rep.subprotocol = ws.subprotocol
            t_end = time.monotonic() + seconds
            t_stall = time.monotonic() + min(1.0, seconds / 2) if stall_s > 0 else None
            while (left := t_end - time.monotonic()) > 0:
                if t_stall is not None and time.monotonic() >= t_stall:
                    t_stall = None
                    await asyncio.sleep(stall_s)  # read nothing: the server's queue for us fills
                    t_end += stall_s
                    continue
                wait = left if t_stall is None else max(0.0, t_stall - time.monotonic())
                try:
                    frame = await asyncio.wait_for(ws.recv(), timeout=max(wait, 0.01))
                except TimeoutError:
                    continue
                if isinstance(frame, str):
                    subs = self.on_text(json.loads(frame))
                    if subs:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                else:
                    self.on_binary(frame)
                    if self.until is not None and self.until(self.rep):
                        return

    def on_text(self, msg: dict[str, Any]) -> list[dict[str, int]]:
        """Take a JSON message in; the subscriptions to send (for new channels)."""
        op = msg.get("op")
        subs: list[dict[str, int]] = []
        if op == "serverInfo":
            self.rep.server_info = msg
        elif op == "advertise":
            for obj in msg.get("channels", []):
                ch = _channel(obj)
                self.rep.channels[ch.id] = ch
                if self.topics is not None and ch.topic not in self.topics:
                    continue
                rec = self.rep.received.setdefault(ch.id, Received())
                try:
                    self.decoders[ch.id] = decoder(ch)
                except Exception as exc:  # a schema this client cannot read: the channel's error
                    rec.errors.append(f"schema: {type(exc).__name__}: {exc}")
                sub_id = len(self.by_sub) + 1
                self.by_sub[sub_id] = ch.id
                subs.append({"id": sub_id, "channelId": ch.id})
        elif op == "unadvertise":
            for cid in msg.get("channelIds", []):
                self.rep.channels.pop(int(cid), None)
        return subs

    def on_binary(self, frame: bytes) -> None:
        """Take a binary frame in: a Message Data frame is counted and decoded."""
        if len(frame) < _HEAD.size or frame[0] != MESSAGE_DATA:
            return  # time, service responses, …: not messages
        _, sub_id, log_ns = _HEAD.unpack_from(frame, 0)
        cid = self.by_sub.get(sub_id)
        if cid is None:
            return
        rec = self.rep.received.setdefault(cid, Received())
        rec.count += 1
        rec.arrivals_s.append(time.monotonic())
        rec.log_times_ns.append(log_ns)
        dec = self.decoders.get(cid)
        if dec is None:
            return
        try:
            rec.last = dec(frame[_HEAD.size :])
            rec.decoded += 1
            stamp = getattr(getattr(rec.last, "header", None), "stamp", None)
            if stamp is not None:
                rec.stamps_ns.append(int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec))
        except Exception as exc:  # undecodable: the channel's error, the session goes on
            if len(rec.errors) < 5:
                rec.errors.append(f"{type(exc).__name__}: {exc}")


def watch(
    url: str,
    seconds: float,
    *,
    stall_s: float = 0.0,
    topics: Sequence[str] | None = None,
    until: Callable[[Report], bool] | None = None,
) -> Report:
    """Connect to ``url``, subscribe to every advertised channel (or to ``topics``), read
    and decode for ``seconds`` (plus ``stall_s`` without reading, after the first second or
    half of ``seconds``), or until ``until(report)`` holds after a message;
    the report of the session. Raises OSError / websockets' errors if it cannot connect."""
    session = _Session(None if topics is None else set(topics), until)
    return asyncio.run(session.run(url, seconds, stall_s))


def connect_when_up(url: str, timeout_s: float) -> None:
    """Wait until ``url``'s TCP port accepts connections; TimeoutError after ``timeout_s``."""
    u = urlparse(url)
    deadline = time.monotonic() + timeout_s
    while True:
        with (
            contextlib.suppress(OSError),
            socket.create_connection((u.hostname or "127.0.0.1", u.port or 80), timeout=0.5),
        ):
            return
        if time.monotonic() > deadline:
            raise TimeoutError(f"nothing listens at {url} after {timeout_s:g} s")
        time.sleep(0.1)


def main(argv: Sequence[str] | None = None) -> int:
    """Print each channel of a live server and what it delivered; 1 if any failed to decode."""
    ap = argparse.ArgumentParser(prog="python -m services.live.client", description=__doc__)
    ap.add_argument("url", help="ws://HOST:PORT")
    ap.add_argument("--seconds", type=float, default=5.0, help="how long to listen")
    ap.add_argument(
        "--stall", type=float, default=0.0, metavar="S", help="then read nothing for S seconds"
    )
    args = ap.parse_args(argv)
    rep = watch(args.url, args.seconds, stall_s=args.stall)
    print(f"{args.url}: subprotocol {rep.subprotocol}, {len(rep.channels)} channels")
    bad = 0
    for topic, (ch, rec) in sorted(rep.by_topic().items()):
        state = "ok" if rec.decoded and not rec.errors else "FAILED"
        bad += state != "ok"
        print(f"  {topic:45s} {ch.schema_name:45s} {rec.count:6d} msgs, {rec.decoded:6d} decoded"
              f"  {state} {'; '.join(rec.errors[:1])}")  # fmt: skip
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
