from __future__ import annotations

import math
from typing import Any

import msgpack
import pytest
from pydantic import ValidationError

from safenav.errors import MessageError
from safenav.messages import (
    MAX_PATH_POSES,
    MAX_POLYGON_VERTICES,
    SCHEMA_VERSION,
    FieldMsg,
    FilterMode,
    FilterStatus,
    Goal,
    MapMsg,
    Message,
    Path,
    Pose2D,
    TruePose,
    VelocityCommand,
    WorldStatus,
    Zone,
    ZoneList,
    decode,
    encode,
)

SAMPLES: list[Message] = [
    Pose2D(x_m=1.0, y_m=-2.5, yaw_rad=0.3, seq=7, stamp_s=12.5, covariance=(1.0,) * 9),
    TruePose(x_m=1.0, y_m=2.0),
    VelocityCommand(vx_mps=0.2, vy_mps=-0.1, source="path_follower"),
    FilterStatus(
        mode=FilterMode.FILTERING, h_m=0.4, slack=0.0, field_version=3, field_age_s=0.1,
        counts={"commands": 10, "stops": 1},
    ),
    Path(poses=[(0.0, 0.0), (1.0, 2.0)], plan_id=4),
    Goal(x_m=3.0, y_m=4.0, goal_id=1),
    ZoneList(zones=[Zone(zone_id="z1", polygon=[(0, 0), (1, 0), (1, 1)], appear_s=1.0)]),
    FieldMsg.from_data(5, b"\x00\x01field-bytes"),
    MapMsg(width=3, height=2, resolution_m=0.05, data=bytes([0, 100, 0xFF, 0, 0, 50])),
    WorldStatus(t_s=10.0, done=True, outcome="goal"),
]  # fmt: skip


def _raw(tag: str, **body: Any) -> bytes:
    return msgpack.packb([tag, {"schema_version": SCHEMA_VERSION, **body}], use_bin_type=True)


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_every_message_round_trips(msg: Message) -> None:
    data = encode(msg)
    assert decode(data) == msg
    assert decode(data, type(msg)) == msg


def test_messages_are_frozen_and_forbid_extra_fields() -> None:
    p = Pose2D(x_m=1.0, y_m=2.0)
    with pytest.raises(ValidationError, match="frozen"):
        p.x_m = 3.0
    with pytest.raises(MessageError, match="z_m: Extra"):
        decode(_raw("pose2d", x_m=1.0, y_m=2.0, z_m=0.0))


def test_decode_rejects_wrong_expected_type() -> None:
    with pytest.raises(MessageError, match="expected VelocityCommand"):
        decode(encode(Pose2D(x_m=0.0, y_m=0.0)), VelocityCommand)


@pytest.mark.parametrize(
    "data",
    [
        b"",
        b"\xc1",
        b"not msgpack at all \xff\xfe",
        msgpack.packb({"a": 1}),
        msgpack.packb(["pose2d"]),
        msgpack.packb(["nope", {}]),
        msgpack.packb(["pose2d", [1, 2]]),
        msgpack.packb(["pose2d", {"schema_version": 2, "x_m": 1.0, "y_m": 1.0}]),
        msgpack.packb(["pose2d", {"x_m": 1.0, "y_m": 1.0}]),
        _raw("pose2d", x_m=math.nan, y_m=0.0),
        _raw("pose2d", x_m=math.inf, y_m=0.0),
        _raw("pose2d", x_m="1.0", y_m=0.0),
        _raw("pose2d", x_m=1.0, y_m=0.0, seq=-1),
        _raw("pose2d", x_m=1.0, y_m=0.0, covariance=[1.0, 2.0]),
        _raw("filter_status", mode="flying"),
        _raw("filter_status", mode="filtering", counts={"stops": -1}),
        _raw("filter_status", mode="filtering", slack=-0.1),
        _raw("zone_list", zones=[{"zone_id": "z", "polygon": [[0, 0], [1, 1]]}]),
        _raw("zone_list", zones=[{"zone_id": "z", "polygon": [[0, 0], [1, 0], [1, 1]],
                                  "appear_s": 5.0, "expire_s": 1.0}]),
        _raw("field", version=1, checksum="0" * 64, data=b"abc"),
        _raw("map", width=2, height=2, resolution_m=0.05, data=b"\x00\x00\x00"),
        _raw("map", width=1, height=1, resolution_m=0.05, data=b"\x80"),
        _raw("map", width=1, height=1, resolution_m=0.0, data=b"\x00"),
        _raw("world_status", t_s=1.0, done=1),
        msgpack.packb(["pose2d", {"schema_version": 1, 1: 2}]),
        msgpack.packb([b"pose2d", {}]),
    ],
)  # fmt: skip
def test_decode_raises_only_message_error_on_bad_input(data: bytes) -> None:
    with pytest.raises(MessageError):
        decode(data)


def test_decode_rejects_non_bytes() -> None:
    with pytest.raises(MessageError):
        decode("pose")  # type: ignore[call-overload]


def test_size_is_bounded_before_unpacking() -> None:
    huge = b"\x00" * (Pose2D.MAX_BYTES + 1)  # would be a valid msgpack int stream
    with pytest.raises(MessageError, match="exceeds"):
        decode(huge, Pose2D)


def test_list_lengths_are_bounded() -> None:
    poly = [[float(i), float(i % 7)] for i in range(MAX_POLYGON_VERTICES + 1)]
    too_long = r"ZoneList: a list of length 1001 exceeds this message's limit of 1000"
    with pytest.raises(MessageError, match=too_long):
        decode(_raw("zone_list", zones=[{"zone_id": "z", "polygon": poly}]))
    path = [[0.0, 0.0]] * (MAX_PATH_POSES + 1)
    with pytest.raises(MessageError):
        decode(_raw("path", poses=path))
    ok = Path(poses=[(0.0, float(i)) for i in range(MAX_PATH_POSES)])
    assert len(decode(encode(ok), Path).poses) == MAX_PATH_POSES


def test_field_message_checks_its_checksum() -> None:
    msg = FieldMsg.from_data(2, b"payload", seq=1, stamp_s=3.0)
    assert decode(encode(msg), FieldMsg).data == b"payload"
    with pytest.raises(ValueError, match="checksum"):
        FieldMsg(version=2, checksum=msg.checksum, data=b"tampered")


def test_error_message_names_field_and_value() -> None:
    with pytest.raises(MessageError, match=r"Pose2D: x_m: .*finite.*nan"):
        decode(_raw("pose2d", x_m=math.nan, y_m=0.0))


def test_other_encoders_headers_are_read() -> None:
    """Array 16/32 headers and str 8/16/32 tags (other msgpack encoders) decode alike."""
    body = msgpack.packb({"schema_version": 1, "x_m": 1.0, "y_m": 2.0}, use_bin_type=True)
    for arr in (b"\x92", b"\xdc\x00\x02", b"\xdd\x00\x00\x00\x02"):
        for tag in (b"\xa6pose2d", b"\xd9\x06pose2d", b"\xda\x00\x06pose2d"):
            assert decode(arr + tag + body, Pose2D).y_m == 2.0
    for bad in (b"\x93\xa6pose2d" + body, b"\x92\xc4\x06pose2d" + body, b"\x92\xd9\xffpose2d"):
        with pytest.raises(MessageError, match="tag"):
            decode(bad)
