"""Recordings cut short (a robot that crashed or lost power): every complete chunk and
message up to the cut is read back, and how much is said."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from rosbags.rosbag2 import StoragePlugin

from safenav.errors import TrajectoryError
from safenav.ros2 import convert, recover, wire
from safenav.ros2.bag import open_bag
from tests.safenav.ros2.bags import rosbag2_folder

ROOT = Path(__file__).resolve().parents[3]
SHIPPED = ROOT / "sim" / "data" / "nav2" / "turtlebot4_nav2_synthetic.mcap"
TWIST = "geometry_msgs/msg/Twist"
N = 3000


def _write(path: Path, compression: CompressionType, chunk_size: int = 16_000) -> None:
    """N Twist messages on /cmd_vel (vx = its index / 1000) in chunks of about chunk_size."""
    store = wire.typestore("jazzy")
    with path.open("wb") as fh:
        w = Writer(fh, compression=compression, chunk_size=chunk_size)
        w.start(profile="ros2", library="test")
        text, _ = store.generate_msgdef(TWIST, ros_version=2)
        sid = w.register_schema(name=TWIST, encoding="ros2msg", data=text.encode())
        cid = w.register_channel(topic="/cmd_vel", message_encoding="cdr", schema_id=sid)
        for k in range(N):
            data = wire.serialize(convert.twist_msg(k / 1000, 0.0, 0.0), TWIST)
            w.add_message(cid, log_time=10**18 + k * 10**7, publish_time=0, data=data)
        w.finish()  # type: ignore[no-untyped-call]


def _original(path: Path) -> list[tuple[int, bytes]]:
    with path.open("rb") as fh:
        return [(m.log_time, m.data) for _s, _c, m in make_reader(fh).iter_messages()]


def _read_back(path: Path) -> list[tuple[int, bytes]]:
    bag = open_bag(path)
    return [(m.log_time_ns, wire.serialize(m.msg, TWIST)) for m in bag.messages(["/cmd_vel"])]


def _chunk_ends(path: Path) -> list[tuple[int, int]]:
    """Per chunk of a whole file: the byte its record ends at, and how many messages it holds
    (from the summary's chunk index and the messages' times)."""
    times = [t for t, _ in _original(path)]
    with path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    return [
        (
            ci.chunk_start_offset + ci.chunk_length,
            sum(ci.message_start_time <= t <= ci.message_end_time for t in times),
        )
        for ci in summary.chunk_indexes
    ]


def _chunk_spans(path: Path) -> list[tuple[int, int]]:
    """Per chunk: the byte its record ends at and its length."""
    with path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    return [(c.chunk_start_offset + c.chunk_length, c.chunk_length) for c in summary.chunk_indexes]


@pytest.mark.parametrize("compression", [CompressionType.NONE, CompressionType.ZSTD])
def test_a_cut_in_the_middle_of_a_chunk(tmp_path: Path, compression: CompressionType) -> None:
    whole = tmp_path / "whole.mcap"
    _write(whole, compression)
    end, length = _chunk_spans(whole)[3]
    part = tmp_path / "cut.mcap"
    part.write_bytes(whole.read_bytes()[: end - length // 2])
    before = sum(n for e, n in _chunk_ends(whole)[:3])
    got = _read_back(part)
    assert got == _original(whole)[: len(got)]
    (rec,) = open_bag(part).recovered
    assert rec.chunks == 3
    assert "cut inside a chunk record" in rec.stopped
    if compression == CompressionType.NONE:
        n4 = _chunk_ends(whole)[3][1]
        assert before < len(got) < before + n4  # about half of the cut chunk's messages
        assert rec.cut_chunk_messages == len(got) - before
    else:
        assert len(got) == before
        assert "its messages are lost" in rec.stopped


CUTS = {"footer removed": -200, "90 %": 0.9, "50 %": 0.5}


def _cut(src: Path, dst: Path, how: float) -> None:
    data = src.read_bytes()
    n = len(data) + int(how) if how < 0 else int(how * len(data))
    dst.write_bytes(data[:n])


@pytest.mark.parametrize("compression", [CompressionType.NONE, CompressionType.ZSTD])
@pytest.mark.parametrize("cut", list(CUTS))
def test_a_cut_mcap_gives_back_every_complete_chunk_and_message(
    tmp_path: Path, compression: CompressionType, cut: str
) -> None:
    whole = tmp_path / "whole.mcap"
    _write(whole, compression)
    original = _original(whole)
    part = tmp_path / "cut.mcap"
    _cut(whole, part, CUTS[cut])
    size = part.stat().st_size
    got = _read_back(part)
    assert got == original[: len(got)]  # a prefix, message for message, bytes and times
    in_complete_chunks = sum(n for end, n in _chunk_ends(whole) if end <= size)
    bag = open_bag(part)
    (rec,) = bag.recovered
    assert rec.chunks == sum(1 for end, _ in _chunk_ends(whole) if end <= size)
    if cut == "footer removed":  # the data section is whole: nothing is lost
        assert len(got) == N
        assert rec.complete
        assert "no summary or footer" in bag.notes()[0]
        return
    assert not rec.complete
    in_a_chunk = "inside a chunk" in rec.stopped
    assert in_a_chunk == any(end - ci_len < size < end for end, ci_len in _chunk_spans(whole))
    if compression == CompressionType.NONE and in_a_chunk:  # the cut chunk's messages too
        assert len(got) > in_complete_chunks
        assert rec.cut_chunk_messages == len(got) - in_complete_chunks
    else:  # a compressed chunk cut in two is lost, as `mcap recover` loses it
        assert len(got) == in_complete_chunks
        assert ("compressed chunk" in rec.stopped) == in_a_chunk
    assert len(got) < N
    note = bag.notes()[0]
    assert f"recovered {len(got)} messages" in note
    assert f"of {size:,} bytes" in note
    assert bag.counts == {"/cmd_vel": len(got)}


def test_the_indexed_reader_fails_where_the_scan_reads(tmp_path: Path) -> None:
    """The issue's error: without the footer, the indexed reader reads garbage as a record."""
    part = tmp_path / "cut.mcap"
    _cut(SHIPPED, part, -200)
    with part.open("rb") as fh, pytest.raises(Exception, match="record"):
        make_reader(fh).get_summary()
    assert open_bag(part).counts == open_bag(SHIPPED).counts


def test_an_empty_file_says_empty_file(tmp_path: Path) -> None:
    empty = tmp_path / "run.mcap"
    empty.write_bytes(b"")
    with pytest.raises(TrajectoryError, match="empty file"):
        open_bag(empty)
    (tmp_path / "not.mcap").write_bytes(b"hello world, not mcap")
    with pytest.raises(TrajectoryError, match="not an MCAP file"):
        open_bag(tmp_path / "not.mcap")


def _folder(tmp_path: Path) -> tuple[Path, Path]:
    """The shipped recording as a rosbag2 folder (MCAP storage); its .mcap file."""
    folder = rosbag2_folder(SHIPPED, tmp_path / "bag", StoragePlugin.MCAP)
    return folder, next(folder.glob("*.mcap"))


@pytest.mark.parametrize("cut", [*CUTS, "empty"])
def test_a_rosbag2_folder_with_a_cut_mcap_is_recovered(tmp_path: Path, cut: str) -> None:
    folder, mcap = _folder(tmp_path)
    whole = open_bag(folder).counts
    keep = tmp_path / "whole.mcap"
    shutil.copy(mcap, keep)
    if cut == "empty":
        mcap.write_bytes(b"")
        with pytest.raises(TrajectoryError, match="empty file"):
            open_bag(folder)
        return
    _cut(keep, mcap, CUTS[cut])
    bag = open_bag(folder)
    assert bag.scanned == (mcap,)
    assert set(bag.counts) == set(whole)
    odom = [m.log_time_ns for m in bag.messages(["/odom"])]
    assert len(odom) == bag.counts["/odom"]
    assert odom == sorted(odom)
    if cut == "footer removed":
        assert bag.counts == whole
    else:
        assert 0 < bag.counts["/odom"] < whole["/odom"]
        assert "cut short" in bag.notes()[0]


def test_a_folder_left_without_its_metadata_is_read_from_its_mcap(tmp_path: Path) -> None:
    """A recorder that crashed never wrote metadata.yaml."""
    folder, _mcap = _folder(tmp_path)
    (folder / "metadata.yaml").unlink()
    assert open_bag(folder).counts == open_bag(SHIPPED).counts


def test_a_recovery_scan_stops_at_a_cut_record_header(tmp_path: Path) -> None:
    whole = tmp_path / "w.mcap"
    _write(whole, CompressionType.NONE)
    data = whole.read_bytes()
    first = recover.scan(whole)
    assert first.recovery.complete
    (tmp_path / "c.mcap").write_bytes(data[: len(recover.MAGIC) + 4])
    s = recover.scan(tmp_path / "c.mcap")
    assert s.recovery.messages == 0
    assert "cut inside a record's header" in s.recovery.stopped


def test_localization_reads_a_cut_bag_and_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from safenav.localization.cli import localization_main

    part = tmp_path / "cut.mcap"
    _cut(SHIPPED, part, 0.5)
    argv = ["analyze", "--format", "bag", "--estimate", str(part), "--reference", str(part)]
    argv += ["--topic", "/amcl_pose", "--reference-topic", "/odom", "--max-diff", "0.02"]
    assert localization_main(argv) == 0
    out = capsys.readouterr().out
    assert f"note: {part}: cut short: recovered" in out
    assert "associated pairs: 48 " in out  # the AMCL poses of the part recovered (135 in all)
    assert out.count("cut short") == 1  # one note for the one file
