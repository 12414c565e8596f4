"""Generate the shipped Foxglove layout: one layout for a live run and for a recording.

The panels' configurations are built with the Foxglove SDK's layout model
(``foxglove.layouts``: the panel settings as Foxglove defines them) and written in
the layout file format the Foxglove app exports and imports (``configById``,
``layout`` as a split tree, ``globalVariables``, ``userNodes``, ``playbackConfig``).
Every topic it names is a channel of :class:`safenav.ros2.channels.Scene` for the
robot ``r1`` (the default robot, and the first of a fleet) and its site:

- a 3D panel, top-down on the map frame: the map and the field in use as grids,
  the zones, the path, x̂ with its ε disc and γ circle, x with its γ disc, u_ref and
  u_safe as arrows;
- plots of the filter's h(x̂) and slack, of its input ages, and of u_ref / u_safe;
- the filter's mode and field version as state transitions, and its status as a
  raw message.

    python scripts/make_foxglove_layout.py [--out docs/foxglove/safenav_layout.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import foxglove.layouts as fl

from safenav.messages import FieldMsg, FilterStatus, Message, Pose2D, TruePose, VelocityCommand
from safenav.messages import ZoneList as ZoneListMsg
from safenav.ros2 import channels
from safenav.topics import Topics

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "foxglove" / "safenav_layout.json"
T = Topics("r1")


def view(source: type[Message], suffix: str, on: str | None = None) -> str:
    """The channel of the declared view of ``source`` with ``suffix`` (for robot r1)."""
    for v in channels.VIEWS:
        if v.source is source and v.suffix == suffix and v.on == on:
            key = getattr(T, v.on) if v.on is not None else _key_of(source)
            return v.topic(key, key.split("/")[1])
    raise KeyError(f"no view {suffix} of {source.__name__}")


def _key_of(source: type[Message]) -> str:
    return next(getattr(T, t.name) for t in Topics.declared() if t.message is source)


def base(key: str) -> str:
    """The channel of a message's own ROS form."""
    return "/" + key


def _dict(obj: Any) -> dict[str, Any]:
    out: dict[str, Any] = json.loads(obj.to_json())
    return out


def three_d() -> dict[str, Any]:
    marker = fl.BaseRendererRosMarkerTopicSettings(visible=True)
    topics: dict[str, Any] = {
        channels.MAP_TOPIC: fl.BaseRendererRosOccupancyGridTopicSettings(
            visible=True, color_mode="map", alpha=1.0, draw_behind=True
        ),
        view(FieldMsg, "/grid"): fl.BaseRendererRosOccupancyGridTopicSettings(
            visible=True, color_mode="costmap", alpha=0.45
        ),
        view(ZoneListMsg, "/markers"): marker,
        base(T.path): fl.BaseRendererPosesTopicSettings(
            visible=True, type="line", line_width=0.03, gradient=("#7b61ffff", "#7b61ffff")
        ),
        view(Pose2D, "/epsilon"): marker,
        view(Pose2D, "/footprint"): marker,
        view(TruePose, "/footprint"): marker,
        base(T.pose_estimate): fl.BaseRendererPoseTopicSettings(
            visible=True, type="arrow", color="#3380ffff", show_covariance=False
        ),
        base(T.pose_true): fl.BaseRendererPoseTopicSettings(
            visible=True, type="arrow", color="#262626ff"
        ),
        view(VelocityCommand, "/arrow", "cmd_ref"): marker,
        view(VelocityCommand, "/arrow", "cmd_safe"): marker,
    }
    cfg = fl.ThreeDeeConfig(
        follow_tf="map",
        camera_state=fl.ThreeDeeCameraState(
            perspective=False, distance=14.0, phi=0.0, theta_offset=0.0, target=(5.0, 3.0, 0.0)
        ),
        layers={
            "grid": fl.BaseRendererGridLayerSettings(
                visible=True, instance_id="grid", frame_id="map", size=20.0, divisions=20.0
            )
        },
        topics=topics,
    )
    return _dict(cfg)


def _series(path: str, label: str) -> fl.PlotSeries:
    return fl.PlotSeries(value=path, label=label, enabled=True, timestamp_method="receiveTime")


def panels() -> dict[str, dict[str, Any]]:
    """The panels by id (``<type>!<name>``, as the app names them)."""
    state = view(FilterStatus, "/state")
    plot_h = fl.PlotConfig(
        paths=[_series(f"{state}.h_m", "h(x̂) m"), _series(f"{state}.slack", "slack")],
        show_legend=True,
    )
    plot_ages = fl.PlotConfig(
        paths=[
            _series(f"{state}.field_age_s", "field age s"),
            _series(f"{state}.pose_age_s", "pose age s"),
            _series(f"{state}.ref_age_s", "u_ref age s"),
        ],
        show_legend=True,
    )
    plot_u = fl.PlotConfig(
        paths=[
            _series(f"{base(T.cmd_ref)}.twist.linear.x", "u_ref x"),
            _series(f"{base(T.cmd_safe)}.twist.linear.x", "u_safe x"),
            _series(f"{base(T.cmd_ref)}.twist.linear.y", "u_ref y"),
            _series(f"{base(T.cmd_safe)}.twist.linear.y", "u_safe y"),
        ],
        show_legend=True,
    )
    modes = fl.StateTransitionsConfig(
        paths=[
            fl.StateTransitionsSeries(
                value=f"{state}.mode", label="mode", timestamp_method="receiveTime"
            ),
            fl.StateTransitionsSeries(
                value=f"{state}.field_version",
                label="field version",
                timestamp_method="receiveTime",
            ),
        ]
    )
    raw = fl.RawMessagesConfig(topic_path=state)
    return {
        "3D!safenav": three_d(),
        "Plot!safenav_h": _dict(plot_h),
        "Plot!safenav_ages": _dict(plot_ages),
        "Plot!safenav_u": _dict(plot_u),
        "StateTransitions!safenav_mode": _dict(modes),
        "RawMessages!safenav_state": _dict(raw),
    }


def layout() -> dict[str, Any]:
    """The whole layout file."""
    return {
        "configById": panels(),
        "globalVariables": {},
        "userNodes": {},
        "linkedGlobalVariables": [],
        "playbackConfig": {"speed": 1.0},
        "layout": {
            "first": "3D!safenav",
            "second": {
                "first": {
                    "first": "Plot!safenav_h",
                    "second": "Plot!safenav_u",
                    "direction": "column",
                },
                "second": {
                    "first": "Plot!safenav_ages",
                    "second": {
                        "first": "StateTransitions!safenav_mode",
                        "second": "RawMessages!safenav_state",
                        "direction": "column",
                        "splitPercentage": 40,
                    },
                    "direction": "column",
                },
                "direction": "column",
            },
            "direction": "row",
            "splitPercentage": 60,
        },
    }


def _panel_ids(node: Any) -> Iterator[str]:
    if isinstance(node, str):
        yield node
        return
    yield from _panel_ids(node["first"])
    yield from _panel_ids(node["second"])


def topics_of(doc: dict[str, Any]) -> set[str]:
    """Every topic a layout file's panels name (3D topics, plot and state paths, raw
    messages' topic paths: a message path is ``/topic.field…``)."""
    out: set[str] = set()
    for cfg in doc["configById"].values():
        out |= set(cfg.get("topics", {}))
        for p in cfg.get("paths", []):
            out.add(str(p["value"]).split(".", 1)[0])
        if "topicPath" in cfg:
            out.add(str(cfg["topicPath"]).split(".", 1)[0])
    return out


def problems(doc: dict[str, Any]) -> list[str]:
    """What keeps ``doc`` from being a layout file the app imports (empty: none found)."""
    keys = ("configById", "layout", "globalVariables", "userNodes", "playbackConfig")
    out = [f"no {key}" for key in keys if key not in doc]
    ids = list(_panel_ids(doc.get("layout", "")))
    known = {"3D", "Plot", "StateTransitions", "RawMessages"}
    for pid in ids:
        if pid not in doc.get("configById", {}):
            out.append(f"panel {pid} of the layout tree has no config")
        if pid.split("!", 1)[0] not in known or "!" not in pid:
            out.append(f"panel id {pid} is not <type>!<name> of a known type")
    out += [
        f"config {pid} is in no panel of the layout tree"
        for pid in doc.get("configById", {})
        if pid not in ids
    ]
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    doc = layout()
    bad = problems(doc)
    if bad:
        print("layout: " + "; ".join(bad), file=sys.stderr)
        return 1
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    print(f"{args.out}: {len(doc['configById'])} panels, {len(topics_of(doc))} topics")
    return 0


if __name__ == "__main__":
    sys.exit(main())
