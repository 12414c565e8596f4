"""ROS 2 adapter configuration (frozen, validated at start).

YAML (``--config FILE``), every key optional (see
:class:`services.ros2_adapter.node.AdapterConfig`)::

    domain_id: 0                 # ROS_DOMAIN_ID
    distro: jazzy                # humble | iron | jazzy | kilted (type hashes differ)
    node_name: safenav_adapter
    namespace: /
    ros_connect: [tcp/localhost:7447]   # rmw_zenohd
    cmd_in: /cmd_vel             # Nav2 controller output (remap it away from the base)
    cmd_in_stamped: false        # TwistStamped (Nav2 Kilted+ enable_stamped_cmd_vel)
    cmd_out: /cmd_vel_safe       # what the base listens to
    cmd_out_stamped: false
    pose_topic: /amcl_pose       # subscribed as AMCL offers it: transient local, depth 1
    tf_topic: /tf                # map→odom ∘ odom→base_link between AMCL updates
    odom_topic: /odom            # twist → MeasuredVelocity (map frame) on Topics.velocity
    map_frame: map
    odom_frame: odom
    base_frame: base_link
    localization_timeout_s: 2.0  # oldest map→odom composed with odometry
    map_topic: /map
    plan_topic: /plan
    zones_topic: /keepout_zone
    diagnostics_topic: /diagnostics
    holonomic: true
    field_from_map: true         # build the distance field from /map here
    ref_timeout_s: 0.5
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from safenav.runtime.config import load_yaml_mapping, model_from_dict
from services.ros2_adapter.node import AdapterConfig

__all__ = ["AdapterConfig", "load_config"]


def load_config(
    path: str | Path | None = None, overrides: dict[str, Any] | None = None
) -> AdapterConfig:
    """Defaults, then the YAML file, then ``overrides``; ConfigError names the field."""
    data: dict[str, Any] = load_yaml_mapping(path) if path is not None else {}
    data.update(overrides or {})
    return model_from_dict(AdapterConfig, data, source=path or "command line")
