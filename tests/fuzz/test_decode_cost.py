"""Messages at the size limits: the decoder's cost is bounded before the expensive steps.

Each case is decoded once and its time recorded (logged, and written to
``.pytest_cache/d/decode_cost/decode_cost.json``): information, not an
assertion, since the machine is shared. What is asserted is the structure
that bounds the cost: the tag and the class's size are checked before the
body is unpacked, the total vertex count of a ZoneList before any polygon is
validated, and a distance field nested at any depth raises FieldFormatError.
"""

from __future__ import annotations

import hashlib
import logging
import math
import time
from collections.abc import Callable, Iterator
from typing import Any

import msgpack
import pytest
from mutate import FIELD

from safenav import messages
from safenav.errors import FieldFormatError, MessageError
from safenav.field import _HEADER, FORMAT_VERSION, MAGIC, DistanceField
from safenav.io import atomic_write_json
from safenav.messages import (
    MAX_GRID_BYTES,
    MAX_POLYGON_VERTICES,
    MAX_ZONE_VERTICES_TOTAL,
    MAX_ZONES,
    FieldMsg,
    Zone,
    ZoneList,
    decode,
    encode,
)

log = logging.getLogger(__name__)
TIMES: dict[str, dict[str, Any]] = {}


@pytest.fixture(scope="module", autouse=True)
def _report(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[None]:
    yield
    if TIMES:
        cache = getattr(request.config, "cache", None)  # None with -p no:cacheprovider
        folder = cache.mkdir("decode_cost") if cache else tmp_path_factory.mktemp("decode_cost")
        atomic_write_json(folder / "decode_cost.json", TIMES)
        log.warning("decode cost per case (ms): %s -> %s", _summary(), folder / "decode_cost.json")


def _summary() -> dict[str, float]:
    return {k: v["ms"] for k, v in TIMES.items()}


def _timed(case: str, fn: Callable[[], Any], size: int) -> tuple[Any, BaseException | None]:
    t0 = time.perf_counter()
    try:
        out, err = fn(), None
    except (MessageError, FieldFormatError) as exc:
        out, err = None, exc
    ms = (time.perf_counter() - t0) * 1e3
    TIMES[case] = {
        "ms": round(ms, 3),
        "bytes": size,
        "result": "accepted" if err is None else f"{type(err).__name__}: {str(err)[:120]}",
    }
    return out, err


def _ring(n: int, cx: float) -> list[tuple[float, float]]:
    return [(cx + math.cos(2 * math.pi * k / n), math.sin(2 * math.pi * k / n)) for k in range(n)]


def _zone_list_bytes(n_zones: int, n_vertices: int) -> bytes:
    """A valid-looking ZoneList body packed directly (no validation on the way)."""
    zones = [
        {"zone_id": f"z{i}", "polygon": [list(p) for p in _ring(n_vertices, 3.0 * i)]}
        for i in range(n_zones)
    ]
    return msgpack.packb(["zone_list", {"schema_version": 1, "zones": zones}], use_bin_type=True)


@pytest.mark.parametrize(
    ("n_zones", "n_vertices"),
    [(MAX_ZONES, MAX_ZONE_VERTICES_TOTAL // MAX_ZONES), (10, MAX_POLYGON_VERTICES), (MAX_ZONES, 3)],
)
def test_largest_accepted_zone_lists_decode(n_zones: int, n_vertices: int) -> None:
    zl = ZoneList(
        zones=[Zone(zone_id=f"z{i}", polygon=_ring(n_vertices, 3.0 * i)) for i in range(n_zones)]
    )
    data = encode(zl)
    assert len(data) <= ZoneList.MAX_BYTES
    msg, err = _timed(
        f"accept {n_zones} zones x {n_vertices} vertices", lambda: decode(data, ZoneList), len(data)
    )
    assert err is None
    assert len(msg.zones) == n_zones


def test_the_old_worst_case_is_refused_by_its_size() -> None:
    """1,000 zones × 1,000 vertices (≈ 19 MB, once accepted after seconds of validation)."""
    data = _zone_list_bytes(1000, 1000)
    assert len(data) > 18_000_000
    _, err = _timed("1000 zones x 1000 vertices (19 MB)", lambda: decode(data, ZoneList), len(data))
    assert isinstance(err, MessageError)
    assert "exceeds the limit of" in str(err)


def test_vertex_cap_is_checked_before_any_polygon_is_validated(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    calls = 0
    real = messages.polygon_problem

    def counting(vertices: list[tuple[float, float]]) -> str | None:
        nonlocal calls
        calls += 1
        return real(vertices)

    monkeypatch.setattr(messages, "polygon_problem", counting)
    # just over the cap, small enough in bytes: packed as small integers
    n = MAX_ZONE_VERTICES_TOTAL // 100 + 1
    zones = [
        {"zone_id": f"z{i}", "polygon": [[k % 9, k // 9] for k in range(100)]} for i in range(n)
    ]
    zones = zones[:MAX_ZONES]
    while sum(len(z["polygon"]) for z in zones) <= MAX_ZONE_VERTICES_TOTAL:
        zones[0]["polygon"].append([0, 0])
    data = msgpack.packb(["zone_list", {"schema_version": 1, "zones": zones}], use_bin_type=True)
    assert len(data) <= ZoneList.MAX_BYTES
    _, err = _timed("over the vertex cap (small ints)", lambda: decode(data, ZoneList), len(data))
    assert isinstance(err, MessageError)
    assert f"more than {MAX_ZONE_VERTICES_TOTAL} vertices per message" in str(err)
    assert calls == 0
    # at the cap the polygons are validated
    ok = encode(ZoneList(zones=[Zone(zone_id="a", polygon=_ring(MAX_POLYGON_VERTICES, 0.0))]))
    calls = 0
    many = _zone_list_bytes(MAX_ZONES + 1, 3)
    _, err = _timed(
        f"{MAX_ZONES + 1} zones x 3 vertices", lambda: decode(many, ZoneList), len(many)
    )
    assert isinstance(err, MessageError)
    assert f"exceed the limit of {MAX_ZONES} zones per message" in str(err)
    assert calls == 0
    calls = 0
    decode(ok, ZoneList)
    assert calls == 1


def test_densest_bytes_within_the_size_bound_are_cheap_to_refuse() -> None:
    """As many vertices as ZoneList.MAX_BYTES holds (3-byte small-int pairs)."""
    per_zone = MAX_POLYGON_VERTICES
    zones, size = [], 0
    while size < ZoneList.MAX_BYTES - 4 * per_zone and len(zones) < MAX_ZONES:
        zones.append(
            {"zone_id": f"z{len(zones)}", "polygon": [[k % 100, 1] for k in range(per_zone)]}
        )
        size += 3 * per_zone + 20
    data = msgpack.packb(["zone_list", {"schema_version": 1, "zones": zones}], use_bin_type=True)
    assert len(data) <= ZoneList.MAX_BYTES
    _, err = _timed(
        f"densest within the size bound ({len(zones) * per_zone} vertices)",
        lambda: decode(data, ZoneList),
        len(data),
    )
    assert isinstance(err, MessageError)
    assert "vertices per message" in str(err)


def test_a_wrong_tag_is_refused_before_the_body_is_unpacked(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    blob = b"\x00" * (MAX_GRID_BYTES - 1024)
    data = msgpack.packb(["zone_list", {"schema_version": 1, "data": blob}], use_bin_type=True)
    assert len(data) <= FieldMsg.MAX_BYTES

    def no_unpack(*_a: object, **_k: object) -> None:
        raise AssertionError("the body was unpacked before the tag was checked")

    monkeypatch.setattr(messages.msgpack, "unpackb", no_unpack)
    _, err = _timed(
        "48 MB under a wrong tag, decode(data, FieldMsg)", lambda: decode(data, FieldMsg), len(data)
    )
    assert isinstance(err, MessageError)
    assert "expected FieldMsg, got ZoneList" in str(err)
    # and a tag of a class whose bound the data exceeds, with no class expected
    _, err = _timed("48 MB tagged zone_list, decode(data)", lambda: decode(data), len(data))
    assert isinstance(err, MessageError)
    assert f"ZoneList of {len(data)} bytes exceeds the limit of {ZoneList.MAX_BYTES}" in str(err)


def test_declared_lengths_are_bounded_per_class() -> None:
    """A byte string where a pose has none, a 2**32-long declared list: refused unread."""
    pose = msgpack.packb(
        ["pose2d", {"schema_version": 1, "x_m": 0.0, "y_m": 0.0, "frame": b"x" * 1000}],
        use_bin_type=True,
    )
    _, err = _timed("pose2d with a 1000-byte bin", lambda: decode(pose), len(pose))
    assert isinstance(err, MessageError)
    assert "a byte string of length 1000 exceeds" in str(err)
    lie = b"\x92\xa4path\x81\xa5poses\xdd\xff\xff\xff\xff"  # declares 4 G poses, has none
    _, err = _timed("path declaring 2**32-1 poses", lambda: decode(lie), len(lie))
    assert isinstance(err, MessageError)


def _field_bytes(body: bytes) -> bytes:
    return _HEADER.pack(MAGIC, FORMAT_VERSION, 0, hashlib.sha256(body).digest(), len(body)) + body


#: ``{"kind": "union", "children": [`` … ``]}`` around one child, as msgpack bytes.
_UNION_PREFIX = b"\x82\xa4kind\xa5union\xa8children\x91"


@pytest.mark.parametrize("depth", [2, 9, 511, 900])
def test_nested_unions_raise_only_the_field_error(depth: int) -> None:
    data = _field_bytes(_UNION_PREFIX * depth + msgpack.packb(FIELD._wire_obj(), use_bin_type=True))
    field, err = _timed(
        f"field union nested {depth} deep", lambda: DistanceField.from_bytes(data), len(data)
    )
    if depth <= 2:
        assert err is None
        assert field.query(0.0, 0.0)[0] == pytest.approx(FIELD.query(0.0, 0.0)[0])
    else:
        assert isinstance(err, FieldFormatError)
        # deeper than msgpack's own stack (≈ 1,000 levels) it is msgpack that refuses
        assert "nested deeper than" in str(err) or "undecodable body" in str(err)
        if depth == 511:
            assert "nested deeper than" in str(err)


def test_deep_plain_nesting_is_a_field_error() -> None:
    data = _field_bytes(b"\x91" * 100_000 + b"\xc0")
    _, err = _timed(
        "field body nested 100000 lists deep", lambda: DistanceField.from_bytes(data), len(data)
    )
    assert isinstance(err, FieldFormatError)
