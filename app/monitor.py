"""What the launcher hears on the bus while the stack runs, and the live status line."""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
from pydantic import ValidationError

from robot.safety_filter.config import FilterConfig
from safenav.errors import MessageError
from safenav.messages import (
    FilterStatus,
    Message,
    TruePose,
    VelocityCommand,
    WorldStatus,
    decode,
)
from safenav.messages import Path as PathMsg

log = logging.getLogger(__name__)

#: Samples of each high-rate stream the monitor keeps (u_safe 20 Hz, true pose 50 Hz).
HISTORY = 20_000


M = TypeVar("M", bound=Message)


@dataclass
class Monitor:
    """What the launcher hears on the bus while the stack runs.

    ``world`` / ``filter`` / ``path`` / ``true_pose`` are the latest messages;
    the ``*_history`` deques hold ``(arrival time s, message)`` pairs (arrival
    on ``time.monotonic()``). Read histories with :meth:`since` (a copy, taken
    under the lock: callbacks run on Zenoh threads). ``goal`` is the robot's (map
    frame, m; for the status line), ``driven_m`` the length of the true path so far.
    """

    goal: tuple[float, float] | None = None
    driven_m: float = 0.0
    world: WorldStatus | None = None
    filter: FilterStatus | None = None
    path: PathMsg | None = None
    true_pose: TruePose | None = None
    filter_history: deque[tuple[float, FilterStatus]] = field(
        default_factory=lambda: deque(maxlen=HISTORY)
    )
    cmd_history: deque[tuple[float, VelocityCommand]] = field(
        default_factory=lambda: deque(maxlen=HISTORY)
    )
    pose_history: deque[tuple[float, TruePose]] = field(
        default_factory=lambda: deque(maxlen=HISTORY)
    )
    path_history: deque[tuple[float, PathMsg]] = field(default_factory=lambda: deque(maxlen=1000))
    done: threading.Event = field(default_factory=threading.Event)
    #: Arrival time (monotonic s) of the world's first ``done`` status: its run ended then
    #: (the world exits, estimates stop, and the filter goes ``stale_pose`` — as it should).
    done_at: float | None = None
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def since(
        self, history: deque[tuple[float, M]], t_s: float = -math.inf
    ) -> list[tuple[float, M]]:
        """A copy of the entries of ``history`` that arrived at or after ``t_s``."""
        with self.lock:
            return [(t, m) for t, m in history if t >= t_s]

    def _decode(self, payload: bytes, cls: type[M]) -> M | None:
        try:
            return decode(payload, cls)
        except MessageError as exc:
            log.debug("monitor: undecodable %s: %s", cls.__name__, exc)
            return None

    def on_world(self, _key: str, payload: bytes) -> None:
        msg = self._decode(payload, WorldStatus)
        if msg is None:
            return
        self.world = msg
        if msg.done and self.done_at is None:
            self.done_at = time.monotonic()
        if msg.done:
            self.done.set()

    def on_filter(self, _key: str, payload: bytes) -> None:
        msg = self._decode(payload, FilterStatus)
        if msg is not None:
            with self.lock:
                self.filter = msg
                self.filter_history.append((time.monotonic(), msg))

    def on_cmd(self, _key: str, payload: bytes) -> None:
        msg = self._decode(payload, VelocityCommand)
        if msg is not None:
            with self.lock:
                self.cmd_history.append((time.monotonic(), msg))

    def on_true_pose(self, _key: str, payload: bytes) -> None:
        msg = self._decode(payload, TruePose)
        if msg is not None:
            with self.lock:
                last = self.true_pose
                if last is not None:
                    self.driven_m += math.hypot(msg.x_m - last.x_m, msg.y_m - last.y_m)
                self.true_pose = msg
                self.pose_history.append((time.monotonic(), msg))

    def on_path(self, _key: str, payload: bytes) -> None:
        msg = self._decode(payload, PathMsg)
        if msg is not None:
            with self.lock:
                if self.path is None or msg.plan_id != self.path.plan_id:
                    self.path_history.append((time.monotonic(), msg))
                self.path = msg


def filter_config_reported(f: FilterStatus | None) -> dict[str, Any] | None:
    """The filter configuration a FilterStatus says the node runs (its plant keys aside)."""
    if f is None or not f.config:
        return None
    return {k: v for k, v in f.config.items() if not k.startswith("plant_")}


def option_set(f: FilterStatus) -> str:
    """The option set a FilterStatus reports, e.g. ``ball+latency_aware+braking``."""
    try:
        cfg = FilterConfig.model_validate(filter_config_reported(f) or {})
    except ValidationError:
        return "?"
    return "+".join(cfg.option_names()) or "paper beta"


def remaining_m(position: tuple[float, float], path: list[tuple[float, float]]) -> float:
    """The length of ``path`` (a polyline, m) from its point nearest to ``position`` to its
    end; the straight distance to it for a path of one point; 0 for none."""
    if not path:
        return 0.0
    p = np.asarray(position, dtype=float)
    pts = np.asarray(path, dtype=float)
    if len(pts) == 1:
        return float(np.hypot(*(pts[0] - p)))
    a, b = pts[:-1], pts[1:]
    ab = b - a
    seg = np.hypot(ab[:, 0], ab[:, 1])
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(seg * seg, 1e-18), 0.0, 1.0)
    near = a + t[:, None] * ab
    i = int(np.argmin(np.hypot(near[:, 0] - p[0], near[:, 1] - p[1])))
    return float((1.0 - t[i]) * seg[i] + seg[i + 1 :].sum())


def progress(m: Monitor) -> tuple[tuple[float, float], float | None, float | None] | None:
    """``(position, distance to goal, progress)`` of the robot ``m`` hears, or None before
    its first true pose. Progress (0…1) is the way driven over the way driven plus the
    current path's rest (from its point nearest the robot; the straight line to the goal
    without a path): it survives replanning and reaches 1 at the goal. None without a goal."""
    with m.lock:
        pose, path, driven = m.true_pose, m.path, m.driven_m
    if pose is None:
        return None
    xy = (pose.x_m, pose.y_m)
    if m.goal is None:
        return xy, None, None
    to_goal = math.hypot(m.goal[0] - xy[0], m.goal[1] - xy[1])
    rest = remaining_m(xy, list(path.poses)) if path is not None and path.poses else to_goal
    way = driven + rest
    return xy, to_goal, (driven / way if way > 0.0 else 1.0)


def status_line(m: Monitor, t_s: float) -> str:
    w, f = m.world, m.filter
    parts = [f"t = {t_s:5.1f} s"]
    where = progress(m)
    if where is not None:
        (x, y), to_goal, done = where
        text = f"x ({x:5.2f}, {y:5.2f})"
        if to_goal is not None and done is not None:
            text += f", goal {to_goal:5.2f} m, {100.0 * done:3.0f} %"
        parts.append(text)
    if w is not None:
        parts.append(f"world {w.t_s:5.1f} s, min d(x) {w.min_distance_m or math.nan:5.2f} m")
    if f is not None:
        parts.append(
            f"filter [{option_set(f)}] {f.mode.value}:"
            f" h {f.h_m if f.h_m is not None else math.nan:+.2f} m,"
            f" field v{f.field_version}, slack {f.slack:.3f}"
        )
    return " | ".join(parts)
