"""Every decoder under random and mutated input: only MessageError ever escapes, bounds hold.

Default size 15,000 payloads × 12 decoders; ``SAFENAV_FUZZ_LONG=1`` runs
120,000. The counts are logged (``-o log_cli=true`` shows them).
"""

from __future__ import annotations

import contextlib
import logging
import math
from collections import Counter
from typing import Any

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mutate import N, payloads, seeds

from safenav.errors import MessageError
from safenav.messages import (
    MAX_COORD_M,
    MAX_POLYGON_VERTICES,
    MAX_SPEED_MPS,
    REGISTRY,
    SCHEMA_VERSION,
    FieldMsg,
    MapMsg,
    MeasuredVelocity,
    Message,
    Path,
    Pose2D,
    VelocityCommand,
    ZoneList,
    decode,
    field_checksum,
)

log = logging.getLogger(__name__)
DECODERS: list[type[Message] | None] = [None, *REGISTRY.values()]


def _floats(obj: Any) -> list[float]:
    if isinstance(obj, float):
        return [obj]
    if isinstance(obj, dict):
        return [f for v in obj.values() for f in _floats(v)]
    if isinstance(obj, list | tuple):
        return [f for v in obj for f in _floats(v)]
    return []


def check_accepted(msg: Message) -> None:
    """What every accepted message guarantees to the nodes."""
    assert msg.schema_version == SCHEMA_VERSION
    dump = msg.model_dump(mode="python")
    assert all(math.isfinite(f) for f in _floats(dump))
    if isinstance(msg, VelocityCommand | MeasuredVelocity):
        assert math.hypot(msg.vx_mps, msg.vy_mps) <= MAX_SPEED_MPS
    if isinstance(msg, Pose2D):
        assert abs(msg.x_m) <= MAX_COORD_M
        assert abs(msg.y_m) <= MAX_COORD_M
    if isinstance(msg, ZoneList):
        assert all(3 <= len(z.polygon) <= MAX_POLYGON_VERTICES for z in msg.zones)
    if isinstance(msg, FieldMsg):
        assert field_checksum(msg.data) == msg.checksum
    if isinstance(msg, MapMsg):
        assert msg.resolution_m > 0.0
        assert len(msg.data) == msg.width * msg.height


def test_every_decoder_accepts_only_valid_messages_and_raises_only_message_error() -> None:
    counts: Counter[str] = Counter()
    for payload in payloads(N, seed=1):
        counts["payloads"] += 1
        for cls in DECODERS:
            try:
                msg = decode(payload, cls)
            except MessageError:
                counts["rejected"] += 1
                continue
            counts["accepted"] += 1
            check_accepted(msg)
    log.warning("decoder fuzz: %s", dict(counts))
    assert counts["payloads"] == N
    assert counts["accepted"] + counts["rejected"] == N * len(DECODERS)
    assert counts["accepted"] > 0  # the corpus does reach the validators
    assert counts["rejected"] > counts["accepted"]


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=256))
def test_random_bytes_never_escape_as_another_exception(data: bytes) -> None:
    for cls in DECODERS:
        with contextlib.suppress(MessageError):
            check_accepted(decode(data, cls))


_VALUE = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**64), max_value=2**64),
    st.text(max_size=8),
    st.none(),
    st.booleans(),
    st.lists(st.floats(), max_size=4),
)


@settings(max_examples=300, deadline=None)
@given(
    tag=st.sampled_from(sorted(REGISTRY)),
    body=st.dictionaries(
        st.sampled_from(
            [
                "schema_version",
                "seq",
                "stamp_s",
                "x_m",
                "y_m",
                "vx_mps",
                "vy_mps",
                "zones",
                "poses",
                "data",
                "checksum",
                "version",
                "width",
                "height",
                "resolution_m",
                "mode",
            ]
        ),
        _VALUE,
        max_size=8,
    ),
)
def test_hostile_bodies_are_rejected_or_valid(tag: str, body: dict[str, Any]) -> None:
    try:
        data = msgpack.packb([tag, body], use_bin_type=True)
    except (OverflowError, TypeError, ValueError):
        return
    with contextlib.suppress(MessageError):
        check_accepted(decode(data, REGISTRY[tag]))


def test_named_hostile_values_are_rejected() -> None:
    def enc(tag: str, body: dict[str, Any]) -> bytes:
        return msgpack.packb([tag, {"schema_version": 1, **body}], use_bin_type=True)

    bow_tie = [[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]
    cases: list[tuple[bytes, type[Message]]] = [
        (enc("velocity_command", {"vx_mps": MAX_SPEED_MPS + 1, "vy_mps": 0.0}), VelocityCommand),
        (enc("velocity_command", {"vx_mps": 15.0, "vy_mps": 15.0}), VelocityCommand),
        (enc("velocity_command", {"vx_mps": math.nan, "vy_mps": 0.0}), VelocityCommand),
        (enc("pose2d", {"x_m": 1e9, "y_m": 0.0}), Pose2D),
        (enc("pose2d", {"x_m": math.inf, "y_m": 0.0}), Pose2D),
        (enc("path", {"poses": [[0.0, math.nan]]}), Path),
        (enc("zone_list", {"zones": [{"zone_id": "z", "polygon": bow_tie}]}), ZoneList),
        (enc("map", {"width": 1, "height": 1, "resolution_m": -0.05, "data": b"\x00"}), MapMsg),
        (enc("map", {"width": 2, "height": 2, "resolution_m": 0.05, "data": b"\x00"}), MapMsg),
        (enc("field", {"version": 1, "checksum": "0" * 64, "data": b"abc"}), FieldMsg),
        (msgpack.packb(["pose2d", {"schema_version": 2, "x_m": 0.0, "y_m": 0.0}]), Pose2D),
    ]
    for data, cls in cases:
        try:
            decode(data, cls)
        except MessageError:
            continue
        raise AssertionError(f"accepted {msgpack.unpackb(data)!r}")


def test_a_caller_can_tighten_the_speed_limit() -> None:
    from safenav.messages import encode

    data = encode(VelocityCommand(vx_mps=0.8, vy_mps=0.0))
    assert decode(data, VelocityCommand).vx_mps == 0.8
    with pytest.raises(MessageError, match=r"exceeds the limit of 0\.5"):
        decode(data, VelocityCommand, max_speed_mps=0.5)


def test_every_registered_message_has_a_valid_seed() -> None:
    """A new message comes with a valid example (docs/design.md §4): the fuzzers mutate the
    seeds, so a message without one would never be fuzzed structurally."""
    assert {type(m) for m in seeds()} == set(REGISTRY.values())
