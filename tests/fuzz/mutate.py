"""Random and mutated wire messages for the fuzz tests (seeded, no test of its own).

:func:`payloads` yields ``n`` byte strings: a mix of valid messages of every
type, byte-level mutations of them (bit flips, truncation, insertion,
splicing, random bytes) and structure-aware mutations (one field of the
msgpack body replaced by a hostile value: NaN, ±inf, huge, negative, wrong
type, a wrong schema version, an oversized list, a self-intersecting
polygon, a wrong checksum), so most inputs get past msgpack and reach the
validators.
"""

from __future__ import annotations

import math
import os
import random
import struct
from collections.abc import Iterator
from typing import Any

import msgpack
from shapely.geometry import box

from safenav.field import DistanceField
from safenav.messages import (
    Announcement,
    CostmapMsg,
    DiscFootprint,
    FieldDeltaMsg,
    FieldMsg,
    FilterMode,
    FilterStatus,
    FilterStep,
    Goal,
    LaserScanMsg,
    MapMsg,
    MeasuredVelocity,
    Message,
    OccupancyGridMsg,
    Path,
    PointCloudMsg,
    PolygonFootprint,
    Pose2D,
    RunStart,
    TruePose,
    VelocityCommand,
    WorldStatus,
    Zone,
    ZoneList,
    encode,
)

FIELD = DistanceField.from_polygons(
    [box(2.0, -5.0, 3.0, 5.0)], bounds=(-5.0, -5.0, 5.0, 5.0), resolution=0.25
)
FIELD_BYTES = FIELD.to_bytes()


def seeds() -> list[Message]:
    """One or more valid messages of every type."""
    sq = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
    return [
        Pose2D(x_m=0.5, y_m=-0.5, yaw_rad=0.1, seq=3, stamp_s=1.0),
        Pose2D(x_m=1.0, y_m=1.0, covariance=(0.01, 0, 0, 0, 0.01, 0, 0, 0, 0.001), seq=4),
        TruePose(x_m=0.5, y_m=-0.5, seq=3, stamp_s=1.0),
        VelocityCommand(vx_mps=0.3, vy_mps=-0.1, source="path_follower", seq=7, stamp_s=1.0),
        MeasuredVelocity(vx_mps=0.2, vy_mps=0.05, source="sim", seq=8, stamp_s=1.0),
        FilterStatus(mode=FilterMode.FILTERING, h_m=0.4, counts={"commands": 3}, seq=2),
        FilterStep(
            mode=FilterMode.FILTERING,
            command_seq=4,
            x_m=1.0,
            y_m=2.0,
            pose_seq=3,
            pose_age_s=0.02,
            ref=(0.3, -0.1),
            v_now=(0.2, 0.0),
            v_now_age_s=0.01,
            field_version=2,
            field_swaps=1,
            seq=4,
            stamp_s=1.0,
        ),
        FilterStep(mode=FilterMode.STALE_POSE, command_seq=5, seq=5),
        Path(poses=[(0.0, 0.0), (1.0, 0.5), (2.0, 1.0)], plan_id=2, seq=1),
        Goal(x_m=4.0, y_m=1.0, goal_id=1),
        ZoneList(zones=[Zone(zone_id="crate", polygon=sq, appear_s=1.0, expire_s=9.0)], seq=5),
        FieldMsg.from_data(2, FIELD_BYTES, seq=2),
        FieldDeltaMsg.from_data(3, 2, FIELD.checksum, FIELD.zone_delta_bytes(), seq=3),
        MapMsg(width=4, height=2, resolution_m=0.05, data=bytes([0, 100, 255, 0, 0, 0, 50, 0])),
        WorldStatus(t_s=3.0, min_distance_m=0.5, seq=9),
        RunStart(t0_s=1234.5, seq=1),
        LaserScanMsg(
            source="scan", angle_min_rad=-3.14, angle_increment_rad=0.0175, range_max_m=8.0,
            ranges=struct.pack("<4f", 1.0, math.inf, 0.3, 7.5), mount=(0.1, 0.0, 0.0), seq=2,
            stamp_s=1.0,
        ),
        PointCloudMsg(source="depth", points=struct.pack("<6f", 1, 0, 0.2, 2, 1, 0.1), seq=1),
        CostmapMsg(
            source="local", width=3, height=2, resolution_m=0.05, origin=(-0.075, -0.05, 0.0),
            data=bytes([0, 254, 255, 253, 0, 99]),
        ),
        OccupancyGridMsg(source="grid", width=2, height=2, resolution_m=0.1,
                         data=bytes([0, 100, 255, 50])),
        Announcement(
            x_m=1.0,
            y_m=-2.0,
            epsilon_m=0.15,
            pose_age_s=0.01,
            v_max_mps=0.5,
            footprint=DiscFootprint(radius_m=0.2),
            cooperative=True,
            path_m=0.08,
            seq=4,
        ),
        Announcement(
            x_m=-1.0, y_m=2.0, epsilon_m=0.1, v_max_mps=0.4, seq=5,
            footprint=PolygonFootprint(points=[(0.2, 0.15), (-0.2, 0.15), (-0.2, -0.15)],
                                       padding_m=0.05),
        ),
    ]  # fmt: skip


HOSTILE: list[Any] = [
    math.nan,
    math.inf,
    -math.inf,
    1e308,
    -1e308,
    1e7,
    -1.0,
    0.0,
    2**63,
    -(2**63) - 1,
    -1,
    "",
    "x" * 100,
    "../../etc",
    b"\x00" * 16,
    None,
    True,
    [],
    {},
    [1.0] * 5,
    [[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]],  # a bow tie: self-intersecting
    [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]],  # collinear: zero area
    [[float(i), 0.0] for i in range(1001)],  # too many vertices
    {"a": 1},
    "0" * 64,  # a well-formed but wrong checksum
]


def _hostile_value(rng: random.Random) -> Any:
    if rng.random() < 0.7:
        return rng.choice(HOSTILE)
    return rng.choice([rng.uniform(-1e3, 1e3), rng.randint(-10, 10**6), rng.random() * 30.0])


def mutate_structure(msg: Message, rng: random.Random) -> bytes:
    """``msg`` re-encoded with one to three body entries replaced (or removed/added)."""
    body: dict[str, Any] = msg.model_dump(mode="python")
    for _ in range(rng.randint(1, 3)):
        key = rng.choice([*body.keys(), "schema_version", "unexpected"])
        r = rng.random()
        if r < 0.1:
            body.pop(key, None)
        elif key == "schema_version":
            body[key] = rng.choice([0, 2, -1, "1", 1.0, None, 2**70])
        elif (
            key == "zones"
            and isinstance(body.get("zones"), list)
            and body["zones"]
            and isinstance(body["zones"][0], dict)
            and r < 0.6
        ):
            z = dict(body["zones"][0])
            z[rng.choice(["polygon", "zone_id", "appear_s", "expire_s", "x"])] = _hostile_value(rng)
            body["zones"] = [z]
        elif key in ("poses", "polygon") and r < 0.5:
            body[key] = [[_hostile_value(rng), 0.0]] * rng.randint(1, 4)
        else:
            body[key] = _hostile_value(rng)
    tag = msg.TAG if rng.random() < 0.9 else rng.choice(["pose2d", "nope", "", "field"])
    try:
        return msgpack.packb([tag, body], use_bin_type=True)
    except Exception:  # e.g. an int too large for msgpack: fall back to bytes
        return encode(msg)[: rng.randint(0, 8)]


def mutate_bytes(data: bytes, rng: random.Random) -> bytes:
    """One to four byte-level mutations of ``data``."""
    b = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        op = rng.randrange(6)
        if op == 0 and b:  # bit flip
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
        elif op == 1 and b:  # truncate
            del b[rng.randrange(len(b)) :]
        elif op == 2:  # insert random bytes
            i = rng.randrange(len(b) + 1)
            b[i:i] = rng.randbytes(rng.randint(1, 8))
        elif op == 3 and b:  # overwrite with a msgpack marker byte
            b[rng.randrange(len(b))] = rng.choice([0xC0, 0xC1, 0xC4, 0xCB, 0xDC, 0xDE, 0xFF, 0x7F])
        elif op == 4 and len(b) > 2:  # duplicate a slice
            i, j = sorted(rng.sample(range(len(b)), 2))
            b[j:j] = b[i:j]
        elif b:
            del b[rng.randrange(len(b))]
    return bytes(b)


def payloads(n: int, seed: int = 0, *, corpus: list[Message] | None = None) -> Iterator[bytes]:
    """``n`` payloads: ~10 % valid, ~45 % structure-mutated, ~35 % byte-mutated, ~10 % random."""
    rng = random.Random(seed)
    base = corpus if corpus is not None else seeds()
    encoded = [encode(m) for m in base]
    for _ in range(n):
        r = rng.random()
        k = rng.randrange(len(base))
        if r < 0.10:
            yield encoded[k]
        elif r < 0.55:
            yield mutate_structure(base[k], rng)
        elif r < 0.90:
            yield mutate_bytes(encoded[k], rng)
        else:
            yield rng.randbytes(rng.randint(0, 64))


#: True when the long fuzz run was asked for (``SAFENAV_FUZZ_LONG=1``).
LONG = os.environ.get("SAFENAV_FUZZ_LONG", "") not in ("", "0")
#: Messages per fuzz test (``SAFENAV_FUZZ_N`` overrides).
N = int(os.environ.get("SAFENAV_FUZZ_N", "120000" if LONG else "15000"))
