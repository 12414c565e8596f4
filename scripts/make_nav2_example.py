"""Generate the shipped *synthetic* Nav2 recording: a TurtleBot-4-like run as one bare MCAP file.

Same structure as a real TurtleBot 4 run under Nav2 recorded with
``ros2 bag record -s mcap`` and copied out of its folder (no ``metadata.yaml``):
97 s, ``/amcl_pose`` (PoseWithCovarianceStamped, 135 messages ≈ 1.4 Hz,
offered transient_local depth 1), ``/odom`` (Odometry, 2,639 ≈ 27 Hz, reliable,
volatile), ``/tf`` (5,422 messages: ``map→odom`` ≈ 9.5 Hz, ``odom→base_link``
≈ 27 Hz, the wheel joints), ``/tf_static`` (``base_link→base_footprint`` and
sensor frames); no ``/cmd_vel``, no ``/map``. The robot (differential drive:
turns in place, drives at 0.2 m/s) tours a 10 m × 8 m room at x ∈ [8, 18] m —
a world the shipped TurtleBot3 map does not cover — and passes a shelf at
0.4 m, inside γ + ε of the paper's filter (0.54 m). Odometry drifts (0.4 %/m in
scale, a slow yaw drift); AMCL's estimate has ≈ 3 cm noise; ``map→odom`` is
AMCL's correction, held between its updates. The room's map is written beside
the bag (``map.yaml``, ``map.pgm``, 0.05 m). Deterministic: the same seed gives
the same messages.

Variants for tests (not shipped; the messages above are the same in each):
``--scan`` adds ``/scan`` (sensor_msgs/LaserScan, 5 Hz, 360 beams, frame
``rplidar_link``, ranges cast from the true pose in the true room with 1 cm noise);
``--cmd-vel`` adds ``/cmd_vel`` (geometry_msgs/Twist, no header: the controller's
output, at the odometry's times); ``--sim-time`` makes it a recording made in
simulation with ``use_sim_time``: header stamps on the simulator's clock (from
SIM_T0_S ≈ 924 s), ``/clock`` (rosgraph_msgs/Clock, 20 Hz), and log times on the
recorder's wall clock (from WALL_T0_S ≈ 1.78e9 s) with the simulation running at
REAL_TIME_FACTOR.

    python scripts/make_nav2_example.py [--out sim/data/nav2] [--seed 13]
        [--scan] [--cmd-vel] [--sim-time]
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer
from shapely.geometry import Polygon, box

from safenav.maps import occupancy_from_polygons, save_map_yaml
from safenav.ros2 import channels, convert, wire
from safenav.ros2.tf import Planar, compose, inverse

OUT_DIR = Path(__file__).resolve().parent.parent / "sim" / "data" / "nav2"
BAG_NAME = "turtlebot4_nav2_synthetic.mcap"
T0_NS = 1_731_000_000_000_000_000
DURATION_S = 97.0
N_AMCL, N_ODOM, N_MAP_ODOM = 135, 2639, 922
N_TF = 5422
N_WHEELS = N_TF - N_ODOM - N_MAP_ODOM
ROOM = (8.0, -2.0, 18.0, 6.0)
WALL_M = 0.15
OBSTACLES = [box(12.3, -0.6, 13.3, 2.6), box(15.3, 3.3, 15.9, 3.9)]  # shelf, pillar
ROUTE = [(9.2, -1.0), (11.9, -1.0), (11.9, 4.6), (14.6, 4.6), (14.6, 0.9), (16.8, 0.9)]
SPEED_MPS = 0.2
TURN_RPS = 0.6
START_PAUSE_S = 3.0
#: ``--sim-time``: the simulator's clock at the first message, s; the recorder's wall clock
#: then, s; sim seconds per wall second.
SIM_T0_S = 924.0
WALL_T0_S = 1_780_000_000.0
REAL_TIME_FACTOR = 0.9
#: ``--scan``: rate (Hz), beams, range limits (m), noise (m) of the laser.
SCAN_HZ, SCAN_BEAMS, SCAN_RANGE_M, SCAN_NOISE_M = 5.0, 360, (0.15, 12.0), 0.01
LASER_IN_BASE: tuple[float, float, float] = (-0.04, 0.0, 0.0)
CLOCK_HZ = 20.0

QOS_VOLATILE, QOS_LATCHED_1 = channels.QOS_VOLATILE, channels.QOS_LATCHED  # as rosbag2 offers


def route_pose(t_s: float) -> tuple[Planar, float, float]:
    """The true base pose in the map at ``t_s`` and the body twist ``(v, ω)``."""
    t = t_s - START_PAUSE_S
    heading = 0.0
    x, y = ROUTE[0]
    if t <= 0:
        return (x, y, heading), 0.0, 0.0
    for (x0, y0), (x1, y1) in itertools.pairwise(ROUTE):
        target = math.atan2(y1 - y0, x1 - x0)
        d = math.atan2(math.sin(target - heading), math.cos(target - heading))
        t_turn = abs(d) / TURN_RPS
        if t < t_turn:
            return (
                (x0, y0, heading + math.copysign(TURN_RPS * t, d)),
                0.0,
                math.copysign(TURN_RPS, d),
            )
        t -= t_turn
        heading = target
        length = math.hypot(x1 - x0, y1 - y0)
        if t < length / SPEED_MPS:
            s = SPEED_MPS * t / length
            return (x0 + s * (x1 - x0), y0 + s * (y1 - y0), heading), SPEED_MPS, 0.0
        t -= length / SPEED_MPS
    x, y = ROUTE[-1]
    return (x, y, heading), 0.0, 0.0


def odom_drift(t_s: float) -> Planar:
    """``map→odom`` of the true run: where the odometry frame has drifted to by ``t_s``."""
    return (0.004 * t_s * 0.2, -0.002 * t_s * 0.2, 0.0006 * t_s)


def _stamp(ts_ns: int) -> Any:
    return convert.header(ts_ns, "").stamp


def _transform(ts_ns: int, parent: str, child: str, p: Planar, z: float = 0.0) -> Any:
    ts = wire.typestore("jazzy").types
    return ts["geometry_msgs/msg/TransformStamped"](
        header=convert.header(ts_ns, parent),
        child_frame_id=child,
        transform=ts["geometry_msgs/msg/Transform"](
            translation=ts["geometry_msgs/msg/Vector3"](x=p[0], y=p[1], z=z),
            rotation=convert.quaternion(p[2]),
        ),
    )


def _tf(transforms: list[Any]) -> Any:
    return wire.msg_class("tf2_msgs/msg/TFMessage")(transforms=transforms)


def _odometry(ts_ns: int, p: Planar, v: float, w: float) -> Any:
    ts = wire.typestore("jazzy").types
    v3 = ts["geometry_msgs/msg/Vector3"]
    cov = np.diag([1e-3, 1e-3, 1e6, 1e6, 1e6, 1e-2]).ravel()
    return ts["nav_msgs/msg/Odometry"](
        header=convert.header(ts_ns, "odom"),
        child_frame_id="base_link",
        pose=ts["geometry_msgs/msg/PoseWithCovariance"](pose=convert.pose_msg(*p), covariance=cov),
        twist=ts["geometry_msgs/msg/TwistWithCovariance"](
            twist=ts["geometry_msgs/msg/Twist"](
                linear=v3(x=v, y=0.0, z=0.0), angular=v3(x=0.0, y=0.0, z=w)
            ),
            covariance=cov,
        ),
    )


def _amcl(ts_ns: int, p: Planar, sigma_m: float) -> Any:
    ts = wire.typestore("jazzy").types
    cov = np.zeros(36)
    cov[0] = cov[7] = sigma_m**2
    cov[35] = 0.01
    return ts["geometry_msgs/msg/PoseWithCovarianceStamped"](
        header=convert.header(ts_ns, "map"),
        pose=ts["geometry_msgs/msg/PoseWithCovariance"](pose=convert.pose_msg(*p), covariance=cov),
    )


def _segments() -> np.ndarray:
    """Every edge of the room's walls and obstacles, ``(n, 4)``: x0, y0, x1, y1 (m)."""
    out = []
    for poly in [*_walls(), *OBSTACLES]:
        c = list(poly.exterior.coords)
        out += [(*a, *b) for a, b in itertools.pairwise(c)]
    return np.asarray(out, dtype=np.float64)


def cast(pose: Planar, angles_rad: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """The distance along each ray from ``pose`` (its heading + angle) to the nearest segment
    (inf where none is hit), m."""
    d = np.stack([np.cos(pose[2] + angles_rad), np.sin(pose[2] + angles_rad)], axis=1)[:, None]
    a, e = segments[None, :, :2], segments[None, :, 2:] - segments[None, :, :2]
    w = a - np.asarray(pose[:2])
    den = d[..., 0] * e[..., 1] - d[..., 1] * e[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[..., 0] * e[..., 1] - w[..., 1] * e[..., 0]) / den
        u = (w[..., 0] * d[..., 1] - w[..., 1] * d[..., 0]) / den
    hit = (np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
    return np.asarray(np.where(hit, t, np.inf).min(axis=1))


def _scan(ts_ns: int, ranges: np.ndarray) -> Any:
    ts = wire.typestore("jazzy").types
    inc = 2 * math.pi / SCAN_BEAMS
    return ts["sensor_msgs/msg/LaserScan"](
        header=convert.header(ts_ns, "rplidar_link"),
        angle_min=-math.pi,
        angle_max=math.pi - inc,
        angle_increment=inc,
        time_increment=0.0,
        scan_time=1.0 / SCAN_HZ,
        range_min=SCAN_RANGE_M[0],
        range_max=SCAN_RANGE_M[1],
        ranges=ranges.astype(np.float32),
        intensities=np.zeros(0, np.float32),
    )


def scans(seed: int, t0_ns: int = T0_NS) -> list[tuple[str, str, int, Any]]:
    """``/scan``: the laser at LASER_IN_BASE on the true pose, cast in the true room."""
    rng = np.random.default_rng(seed + 1)  # its own stream: the other messages stay the same
    seg = _segments()
    angles = -math.pi + np.arange(SCAN_BEAMS) * (2 * math.pi / SCAN_BEAMS)
    out = []
    for k in range(int(DURATION_S * SCAN_HZ)):
        t_ns = t0_ns + round((0.02 + k / SCAN_HZ) * 1e9)
        laser = compose(route_pose((t_ns - t0_ns) * 1e-9)[0], LASER_IN_BASE)
        r = cast(laser, angles, seg) + rng.normal(0, SCAN_NOISE_M, SCAN_BEAMS)
        r = np.where(r > SCAN_RANGE_M[1], np.inf, r)
        out.append(("/scan", "sensor_msgs/msg/LaserScan", t_ns, _scan(t_ns, r)))
    return out


def commands(t0_ns: int = T0_NS) -> list[tuple[str, str, int, Any]]:
    """``/cmd_vel``: the controller's Twist (no header) at the odometry's times."""
    out = []
    for k in range(N_ODOM):
        t_ns = t0_ns + round(k * DURATION_S / N_ODOM * 1e9)
        _, v, w = route_pose((t_ns - t0_ns) * 1e-9)
        out.append(("/cmd_vel", "geometry_msgs/msg/Twist", t_ns, convert.twist_msg(v, 0.0, w)))
    return out


def clock(t0_ns: int) -> list[tuple[str, str, int, Any]]:
    """``/clock``: the simulator's time, CLOCK_HZ."""
    ts = wire.typestore("jazzy").types
    out = []
    for k in range(int(DURATION_S * CLOCK_HZ) + 1):
        t_ns = t0_ns + round(k / CLOCK_HZ * 1e9)
        out.append(("/clock", "rosgraph_msgs/msg/Clock", t_ns, ts["rosgraph_msgs/msg/Clock"](
            clock=_stamp(t_ns))))  # fmt: skip
    return out


def messages(seed: int, t0_ns: int = T0_NS) -> list[tuple[str, str, int, Any]]:
    """Every message: ``(topic, type, stamp ns, message)``, in stamp order; stamps from
    ``t0_ns``."""
    rng = np.random.default_rng(seed)
    out: list[tuple[str, str, int, Any]] = []
    ns = 1_000_000_000

    def at(k: int, n: int, offset_s: float = 0.0) -> int:
        return t0_ns + round((offset_s + k * DURATION_S / n) * ns)

    amcl_t = [at(k, N_AMCL, 0.3) for k in range(N_AMCL)]
    # AMCL's estimate of the base, and the map→odom correction it implies
    corrections: list[tuple[int, Planar]] = []
    for t_ns in amcl_t:
        t = (t_ns - t0_ns) / ns
        true, _, _ = route_pose(t)
        est = (
            true[0] + rng.normal(0, 0.03),
            true[1] + rng.normal(0, 0.03),
            true[2] + rng.normal(0, 0.01),
        )
        odom_base = compose(inverse(odom_drift(t)), true)
        corrections.append((t_ns, compose(est, inverse(odom_base))))
        out.append(
            (
                "/amcl_pose",
                "geometry_msgs/msg/PoseWithCovarianceStamped",
                t_ns,
                _amcl(t_ns, est, 0.03),
            )
        )
    first_correction = compose(
        route_pose(0.0)[0], inverse(compose(inverse(odom_drift(0.0)), route_pose(0.0)[0]))
    )
    for k in range(N_MAP_ODOM):
        t_ns = at(k, N_MAP_ODOM, 0.05)
        held = [c for tc, c in corrections if tc <= t_ns]
        m_o = held[-1] if held else first_correction
        out.append(
            ("/tf", "tf2_msgs/msg/TFMessage", t_ns, _tf([_transform(t_ns, "map", "odom", m_o)]))
        )
    for k in range(N_ODOM):
        t_ns = at(k, N_ODOM)
        t = (t_ns - t0_ns) / ns
        true, v, w = route_pose(t)
        o_b = compose(inverse(odom_drift(t)), true)
        vm = v * (1.0 + rng.normal(0, 0.01))
        out.append(("/odom", "nav_msgs/msg/Odometry", t_ns, _odometry(t_ns, o_b, vm, w)))
        out.append(
            (
                "/tf",
                "tf2_msgs/msg/TFMessage",
                t_ns,
                _tf([_transform(t_ns, "odom", "base_link", o_b)]),
            )
        )
    for k in range(N_WHEELS):
        t_ns = at(k, N_WHEELS, 0.01)
        a = 2 * math.pi * ((t_ns - t0_ns) / ns) * 0.3
        wheels = [
            _transform(t_ns, "base_link", "wheel_left_link", (0.0, 0.117, 0.0), 0.036),
            _transform(t_ns, "base_link", "wheel_right_link", (0.0, -0.117, 0.0), 0.036),
        ]
        wheels[0].transform.rotation = wire.msg_class("geometry_msgs/msg/Quaternion")(
            x=0.0, y=math.sin(a / 2), z=0.0, w=math.cos(a / 2)
        )
        out.append(("/tf", "tf2_msgs/msg/TFMessage", t_ns, _tf(wheels)))
    static = [
        _transform(t0_ns, "base_link", "base_footprint", (0.0, 0.0, 0.0), -0.0125),
        _transform(t0_ns, "base_link", "rplidar_link", (-0.04, 0.0, 0.0), 0.19),
        _transform(t0_ns, "base_link", "oakd_link", (0.06, 0.0, 0.0), 0.24),
    ]
    out.append(("/tf_static", "tf2_msgs/msg/TFMessage", t0_ns, _tf(static)))
    out.sort(key=lambda m: (m[2], m[0]))
    return out


def write_bag(
    path: Path, seed: int, *, scan: bool = False, cmd_vel: bool = False, sim_time: bool = False
) -> int:
    """Write the bare MCAP file (with the variants of the module docstring); returns the
    number of messages."""
    store = wire.typestore("jazzy")
    qos = {"/amcl_pose": QOS_LATCHED_1, "/tf_static": QOS_LATCHED_1}
    t0 = round(SIM_T0_S * 1e9) if sim_time else T0_NS
    msgs = messages(seed, t0)
    msgs += scans(seed, t0) if scan else []
    msgs += commands(t0) if cmd_vel else []
    msgs += clock(t0) if sim_time else []
    msgs.sort(key=lambda m: (m[2], m[0]))

    def log_time(t_ns: int) -> int:
        """The recorder receives 3 ms later, on its wall clock."""
        if not sim_time:
            return t_ns + 3_000_000
        return round(WALL_T0_S * 1e9 + (t_ns - t0) / REAL_TIME_FACTOR) + 3_000_000

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".mcap.tmp")
    with tmp.open("wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="safenav make_nav2_example")
        schemas: dict[str, int] = {}
        channels: dict[str, int] = {}
        seq: dict[int, int] = {}
        for topic, ros_type, t_ns, msg in msgs:
            if ros_type not in schemas:
                text, _ = store.generate_msgdef(ros_type, ros_version=2)
                schemas[ros_type] = w.register_schema(
                    name=ros_type, encoding="ros2msg", data=text.encode()
                )
            if topic not in channels:
                channels[topic] = w.register_channel(
                    topic=topic,
                    message_encoding="cdr",
                    schema_id=schemas[ros_type],
                    metadata={"offered_qos_profiles": qos.get(topic, QOS_VOLATILE)},
                )
            ch = channels[topic]
            seq[ch] = seq.get(ch, 0) + 1
            w.add_message(
                channel_id=ch,
                log_time=log_time(t_ns),
                publish_time=t_ns,
                data=bytes(store.serialize_cdr(msg, ros_type)),
                sequence=seq[ch],
            )
        w.finish()  # type: ignore[no-untyped-call]
    tmp.replace(path)
    return len(msgs)


def _walls() -> list[Polygon]:
    x0, y0, x1, y1 = ROOM
    return [
        box(x0, y0, x1, y0 + WALL_M),
        box(x0, y1 - WALL_M, x1, y1),
        box(x0, y0, x0 + WALL_M, y1),
        box(x1 - WALL_M, y0, x1, y1),
    ]


def write_map(out: Path) -> None:
    """The room's map (walls, shelf, pillar) as ``map.yaml`` + ``map.pgm`` at 0.05 m."""
    occ = occupancy_from_polygons([*_walls(), *OBSTACLES], bounds=ROOM, resolution_m=0.05)
    save_map_yaml(out / "map.yaml", occ)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=OUT_DIR)
    ap.add_argument("--seed", type=int, default=13)
    ap.add_argument("--scan", action="store_true", help="add /scan (LaserScan)")
    ap.add_argument("--cmd-vel", action="store_true", help="add /cmd_vel (Twist, no header)")
    ap.add_argument(
        "--sim-time", action="store_true", help="stamps on /clock's time, log times wall clock"
    )
    args = ap.parse_args(argv)
    n = write_bag(
        args.out / BAG_NAME, args.seed, scan=args.scan, cmd_vel=args.cmd_vel, sim_time=args.sim_time
    )
    write_map(args.out)
    print(f"wrote {n} messages to {args.out / BAG_NAME} and {args.out / 'map.yaml'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
