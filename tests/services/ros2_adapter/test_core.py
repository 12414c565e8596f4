"""The adapter's rules without a bus: what goes back to the base, and which maps give a field."""

from __future__ import annotations

import math

import pytest

from safenav.messages import FilterMode, MapMsg, Pose2D, VelocityCommand
from safenav.ros2 import channels, convert
from services.ros2_adapter.config import AdapterConfig
from services.ros2_adapter.core import AdapterCore


def _core(**config: object) -> AdapterCore:
    core = AdapterCore(AdapterConfig.model_validate(config))
    amcl = channels.to_ros(Pose2D(x_m=1.0, y_m=2.0, yaw_rad=math.pi / 2))[0][1]
    assert core.pose_from_ros(amcl, now=0.0) is not None
    return core


def test_the_reference_turn_rate_goes_back_only_while_fresh_and_filtering() -> None:
    core = _core()
    ref = core.reference_from_ros(convert.twist_msg(0.4, 0.0, 0.3), now=10.0)
    assert ref is not None
    assert (ref.vx_mps, ref.vy_mps) == pytest.approx((0.0, 0.4))  # body x = map y at 90°
    safe = VelocityCommand(vx_mps=0.0, vy_mps=0.2)
    assert core.command_out(safe, now=10.1)[2] == 0.0  # no filter status yet
    core.filter_mode = FilterMode.FILTERING
    vx, vy, wz = core.command_out(safe, now=10.1)
    assert (vx, vy, wz) == pytest.approx((0.2, 0.0, 0.3))
    assert core.command_out(safe, now=10.6)[2] == 0.0  # older than ref_timeout_s (0.5 s)
    core.filter_mode = FilterMode.STALE_POSE
    assert core.command_out(safe, now=10.1)[2] == 0.0


def test_a_differential_base_gets_no_lateral_command() -> None:
    core = _core(holonomic=False)
    vx, vy, _ = core.command_out(VelocityCommand(vx_mps=0.3, vy_mps=0.0), now=0.0)
    assert vy == 0.0  # body-frame lateral part (−0.3 at 90°) dropped
    assert vx == pytest.approx(0.0, abs=1e-12)


def test_a_rotated_map_gives_no_field() -> None:
    core = _core()
    grid = bytes(16)
    flat = MapMsg(width=4, height=4, resolution_m=0.5, origin=(0.0, 0.0, 0.0), data=grid)
    turned = MapMsg(width=4, height=4, resolution_m=0.5, origin=(0.0, 0.0, 0.1), data=grid)
    assert core.field_of(flat, version=7, now=1.0) is not None
    assert core.field_of(turned, version=8, now=1.0) is None
    assert core.counts["rejected"] == 1
