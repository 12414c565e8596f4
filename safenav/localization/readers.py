"""Trajectory files: TUM text, CSV with a header, ROS 1/2 bags (via ``rosbags``).

Every reader returns a :class:`~safenav.localization.trajectory.Trajectory`
or raises :class:`safenav.errors.TrajectoryError` naming the file and the
line (text formats) or the topic (bags).
"""

from __future__ import annotations

import csv
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np

from safenav.errors import TrajectoryError
from safenav.localization.trajectory import Trajectory
from safenav.ros2.bag import open_bag

log = logging.getLogger(__name__)

Format = Literal["tum", "csv", "bag"]

#: Message types a bag topic may carry, and how to reach their position.
BAG_TYPES = {
    "geometry_msgs/msg/PoseStamped": ("pose",),
    "geometry_msgs/msg/PoseWithCovarianceStamped": ("pose", "pose"),
    "nav_msgs/msg/Odometry": ("pose", "pose"),
}

#: Accepted CSV column names (lower case, after stripping ``#``, spaces and units).
CSV_COLUMNS: dict[str, tuple[str, ...]] = {
    "t": ("t", "t_s", "time", "time_s", "timestamp", "stamp", "sec", "seconds"),
    "x": ("x", "x_m", "tx", "px", "pos_x", "position_x", "p_x", "field.pose.position.x"),
    "y": ("y", "y_m", "ty", "py", "pos_y", "position_y", "p_y", "field.pose.position.y"),
    "z": ("z", "z_m", "tz", "pz", "pos_z", "position_z", "p_z", "field.pose.position.z"),
}


def _lines_array(lines: Sequence[int]) -> np.ndarray[Any, np.dtype[np.int64]]:
    return np.asarray(lines, dtype=np.int64)


def _finish(src: str, t: list[float], p: list[list[float]], lines: list[int]) -> Trajectory:
    if not t:
        raise TrajectoryError(f"{src}: no poses in the file")
    ta = np.asarray(t, dtype=np.float64)
    pa = np.asarray(p, dtype=np.float64)
    return Trajectory(ta, pa, source=src, lines=_lines_array(lines))


def _float(src: str, lineno: int, text: str, what: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise TrajectoryError(f"{src}: line {lineno}: {what} is not a number: {text!r}") from None


def read_tum(path: str | Path) -> Trajectory:
    """Read a TUM file: ``timestamp tx ty tz qx qy qz qw`` per line, ``#`` comments.

    Fields are separated by spaces (or commas). Times are in s, positions in m.
    """
    p = Path(path)
    src = str(p)
    text = _read_text(p)
    t: list[float] = []
    pos: list[list[float]] = []
    lines: list[int] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        if len(parts) != 8:
            raise TrajectoryError(
                f"{src}: line {lineno}: a TUM line has 8 fields "
                f"(timestamp tx ty tz qx qy qz qw), found {len(parts)}"
            )
        vals = [_float(src, lineno, s, "a field") for s in parts]
        t.append(vals[0])
        pos.append(vals[1:4])
        lines.append(lineno)
    return _finish(src, t, pos, lines)


def _norm_name(name: str) -> str:
    n = name.strip().lstrip("#").strip().lower()
    for unit in ("[m]", "[s]", "(m)", "(s)", "[ns]"):
        n = n.replace(unit, "")
    return n.strip()


def read_csv(path: str | Path) -> Trajectory:
    """Read a CSV file whose first non-comment row is a header naming the columns.

    Needed columns: a time (``t``, ``time``, ``timestamp``, ``t_s`` …, in s) and
    ``x``, ``y`` (m); ``z`` is optional (0 when absent). Other columns are ignored.
    """
    p = Path(path)
    src = str(p)
    text = _read_text(p)
    rows = list(csv.reader(text.splitlines()))
    hdr_i = next(
        (i for i, r in enumerate(rows) if r and "".join(r).strip() and not _is_comment(r)), None
    )
    if hdr_i is None:
        raise TrajectoryError(f"{src}: empty CSV file (needs a header row)")
    header = [_norm_name(c) for c in rows[hdr_i]]
    col: dict[str, int] = {}
    for key, names in CSV_COLUMNS.items():
        for j, h in enumerate(header):
            if h in names:
                col[key] = j
                break
    missing = [k for k in ("t", "x", "y") if k not in col]
    if missing:
        if all(_looks_numeric(c) for c in rows[hdr_i]):
            raise TrajectoryError(
                f"{src}: line {hdr_i + 1}: the first row must be a header naming the columns "
                f"(e.g. t,x,y,z); found numbers"
            )
        raise TrajectoryError(
            f"{src}: line {hdr_i + 1}: header has no column for {', '.join(missing)} "
            f"(header: {rows[hdr_i]!r}; accepted: "
            + "; ".join(f"{k}: {'/'.join(CSV_COLUMNS[k][:4])}" for k in missing)
            + ")"
        )
    need = max(col.values()) + 1
    t: list[float] = []
    pos: list[list[float]] = []
    lines: list[int] = []
    for i in range(hdr_i + 1, len(rows)):
        r = rows[i]
        lineno = i + 1
        if not r or not "".join(r).strip() or _is_comment(r):
            continue
        if len(r) < need:
            raise TrajectoryError(
                f"{src}: line {lineno}: {len(r)} columns, the header needs at least {need}"
            )
        t.append(_float(src, lineno, r[col["t"]], f"column {rows[hdr_i][col['t']]!r}"))
        z = _float(src, lineno, r[col["z"]], "column z") if "z" in col else 0.0
        pos.append(
            [
                _float(src, lineno, r[col["x"]], f"column {rows[hdr_i][col['x']]!r}"),
                _float(src, lineno, r[col["y"]], f"column {rows[hdr_i][col['y']]!r}"),
                z,
            ]
        )
        lines.append(lineno)
    return _finish(src, t, pos, lines)


def _is_comment(row: list[str]) -> bool:
    return row[0].lstrip().startswith("#") and _norm_name(row[0]) not in CSV_COLUMNS["t"]


def _looks_numeric(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def _read_text(p: Path) -> str:
    try:
        return p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise TrajectoryError(f"{p}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryError(f"{p}: cannot read: {exc}") from None


def _stamp_s(msg: Any) -> float:
    st = msg.header.stamp
    return float(st.sec) + float(st.nanosec) * 1e-9


def read_bag(path: str | Path, topic: str | None) -> Trajectory:
    """Read the positions on ``topic`` of a ROS 2 (or ROS 1) bag.

    The topic must carry ``geometry_msgs/msg/PoseStamped``,
    ``geometry_msgs/msg/PoseWithCovarianceStamped`` or ``nav_msgs/msg/Odometry``;
    times are the messages' header stamps (s). ``path`` is a bare ``.mcap``
    file (no ``metadata.yaml`` needed), a rosbag2 folder (or its ``.db3``), or
    a ROS 1 ``.bag`` (:func:`safenav.ros2.bag.open_bag`).
    """
    p = Path(path)
    bag = open_bag(p)
    usable = {t: m for t, m in bag.topics.items() if m in BAG_TYPES}
    if topic is None:
        if len(usable) != 1:
            raise TrajectoryError(
                f"{p}: name the topic with --topic; pose topics in the bag: "
                f"{_topic_list(usable)}; all topics: {bag.describe()}"
            )
        topic = next(iter(usable))
    if topic not in bag.topics:
        raise TrajectoryError(
            f"{p}: unknown topic {topic!r}; pose topics in the bag: {_topic_list(usable)}; "
            f"all topics: {bag.describe()}"
        )
    msgtype = bag.topics[topic]
    if msgtype not in BAG_TYPES:
        raise TrajectoryError(
            f"{p}: topic {topic!r} carries {msgtype}, not one of {', '.join(BAG_TYPES)}"
        )
    src = f"{p} [{topic}]"
    t: list[float] = []
    pos: list[list[float]] = []
    for m in bag.messages([topic]):
        pose: Any = m.msg
        for attr in BAG_TYPES[msgtype]:
            pose = getattr(pose, attr)
        q = pose.position
        t.append(_stamp_s(m.msg))
        pos.append([float(q.x), float(q.y), float(q.z)])
    if not t:
        raise TrajectoryError(f"{src}: the topic has no messages")
    # "pose i" in messages = the i-th message on the topic
    return Trajectory(np.asarray(t), np.asarray(pos), source=src, notes=tuple(bag.notes()))


def _topic_list(usable: dict[str, str]) -> str:
    if not usable:
        return "none"
    return ", ".join(f"{k} ({v.rsplit('/', 1)[-1]})" for k, v in sorted(usable.items()))


def guess_format(path: str | Path) -> Format:
    """``bag`` for a directory or ``.bag/.mcap/.db3``, ``csv`` for ``.csv``, else ``tum``."""
    p = Path(path)
    if p.is_dir() or p.suffix in (".bag", ".mcap", ".db3"):
        return "bag"
    if p.suffix.lower() == ".csv":
        return "csv"
    return "tum"


def read_trajectory(
    path: str | Path, fmt: Format | None = None, topic: str | None = None
) -> Trajectory:
    """Read ``path`` in format ``fmt`` (guessed from the name when ``None``)."""
    f = fmt or guess_format(path)
    if f == "tum":
        return read_tum(path)
    if f == "csv":
        return read_csv(path)
    if f == "bag":
        return read_bag(path, topic)
    raise TrajectoryError(f"{path}: unknown format {f!r} (tum, csv or bag)")
