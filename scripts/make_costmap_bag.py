"""Generate the shipped *synthetic* stand-in of collision_monitor's test recordings.

The kind of recording Nav2's collision_monitor is tested on, made without ROS: a rosbag2
folder (``metadata.yaml`` version 9, MCAP storage, zstd file compression) of 12 s with

- ``/local_costmap/costmap`` (``nav2_msgs/msg/Costmap``, 20 Hz): a 5 m × 5 m robot-centred
  costmap at 0.05 m (100 × 100 cells) in ``base_footprint``, all free except one lethal
  cell (254) under the robot from 3 s to 8 s;
- ``/cmd_vel`` (``geometry_msgs/msg/Twist``, 20 Hz): 0.2 m/s straight ahead throughout;
- ``/clock`` (``rosgraph_msgs/msg/Clock``, 100 Hz): the simulation's time, which the
  costmaps' header stamps are on.

``nav2_msgs`` is not in the distributions' typestores: its definitions go into the bag
(the MCAP schemas, as ``ros2 bag record`` writes them), where a reader finds them. The
obstacle window is in the folder's ``expected.yaml`` (what a scorer compares against).
Deterministic: the same arguments give the same messages.

    python scripts/make_costmap_bag.py [--out sim/data/nav2/collision_monitor_costmap]
"""

from __future__ import annotations

import argparse
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from safenav.ros2.channels import NAV2_TYPES

OUT = Path(__file__).resolve().parent.parent / "sim" / "data" / "nav2" / "collision_monitor_costmap"
T0_NS = 1_700_000_000_000_000_000  # the recorder's clock at the first message
SIM_T0_S = 100.0  # the simulation clock (/clock) at the first message
DURATION_S = 12.0
RATE_HZ = 20.0
CLOCK_HZ = 100.0
SIZE_M, RES_M = 5.0, 0.05
SPEED_MPS = 0.2
LETHAL_FROM_S, LETHAL_TO_S = 3.0, 8.0
LETHAL = 254
COSTMAP_TOPIC, CMD_TOPIC = "/local_costmap/costmap", "/cmd_vel"


def _store():  # type: ignore[no-untyped-def]
    store = get_typestore(Stores.ROS2_JAZZY)
    for name, text in NAV2_TYPES.items():
        store.register(get_types_from_msg(text, name))
    return store


def write(out: Path) -> Path:
    """Write the bag folder ``out`` (replaced if it exists); returns it."""
    if out.exists():
        shutil.rmtree(out)
    store = _store()
    T = store.types
    n = round(SIZE_M / RES_M)

    def stamp(t: float):  # type: ignore[no-untyped-def]
        s = SIM_T0_S + t
        return T["builtin_interfaces/msg/Time"](sec=int(s), nanosec=round((s % 1.0) * 1e9))

    writer = Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.FILE, CompressionFormat.ZSTD)
    with writer:
        c_map = writer.add_connection(COSTMAP_TOPIC, "nav2_msgs/msg/Costmap", typestore=store)
        c_cmd = writer.add_connection(CMD_TOPIC, "geometry_msgs/msg/Twist", typestore=store)
        c_clk = writer.add_connection("/clock", "rosgraph_msgs/msg/Clock", typestore=store)
        events: list[tuple[int, int, object]] = []  # (log time ns, order, message)
        for k in range(int(DURATION_S * CLOCK_HZ)):
            t = k / CLOCK_HZ
            events.append((T0_NS + round(t * 1e9), 0, (c_clk, "rosgraph_msgs/msg/Clock",
                           T["rosgraph_msgs/msg/Clock"](clock=stamp(t)))))  # fmt: skip
        origin = T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=-SIZE_M / 2, y=-SIZE_M / 2, z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        )
        for k in range(int(DURATION_S * RATE_HZ)):
            t = k / RATE_HZ
            cells = np.zeros((n, n), dtype=np.uint8)
            if LETHAL_FROM_S <= t < LETHAL_TO_S:
                cells[n // 2, n // 2] = LETHAL  # the cell the robot's origin is in
            meta = T["nav2_msgs/msg/CostmapMetaData"](
                map_load_time=stamp(0.0), update_time=stamp(t), layer="master",
                resolution=RES_M, size_x=n, size_y=n, origin=origin,
            )  # fmt: skip
            header = T["std_msgs/msg/Header"](stamp=stamp(t), frame_id="base_footprint")
            cm = T["nav2_msgs/msg/Costmap"](header=header, metadata=meta, data=cells.ravel())
            # the costmap is published a little after its stamp; the command after it
            events.append(
                (T0_NS + round((t + 0.004) * 1e9), 1, (c_map, "nav2_msgs/msg/Costmap", cm))
            )
            v3 = T["geometry_msgs/msg/Vector3"]
            tw = T["geometry_msgs/msg/Twist"](
                linear=v3(x=SPEED_MPS, y=0.0, z=0.0), angular=v3(x=0.0, y=0.0, z=0.0)
            )
            events.append(
                (T0_NS + round((t + 0.010) * 1e9), 2, (c_cmd, "geometry_msgs/msg/Twist", tw))
            )
        for ts, _order, (conn, msgtype, msg) in sorted(events, key=lambda e: (e[0], e[1])):
            writer.write(conn, ts, store.serialize_cdr(msg, msgtype))
    (out / "expected.yaml").write_text(
        yaml.safe_dump(
            {
                "what": "collision_monitor-style stop test: a lethal cell under the robot",
                "cmd_topic": CMD_TOPIC,
                "obstacle_topic": COSTMAP_TOPIC,
                "obstacle_window_s": [LETHAL_FROM_S, LETHAL_TO_S],
                "time_base": "log time since the bag's first message",
            },
            sort_keys=False,
        ),
        encoding="utf-8",
    )
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=OUT, help="the bag folder to write")
    args = ap.parse_args(argv)
    print(f"wrote {write(args.out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
