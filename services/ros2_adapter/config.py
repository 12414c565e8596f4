"""ROS 2 adapter configuration (frozen, validated at start).

YAML (``--config FILE``), every key optional (:class:`AdapterConfig`)::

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
    tf_static_topic: /tf_static  # where the sources' sensor frames are mounted
    sources:                     # the robot's obstacle topics (the filter's ``sources``,
      - {name: scan, kind: laser_scan, ros_topic: /scan}   # same names: safenav.sources)
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from safenav.runtime.config import load_yaml_mapping, model_from_dict
from safenav.sources import AnySourceSpec, SourceSpec

TopicName = Annotated[str, Field(pattern=r"^/?[A-Za-z_][A-Za-z0-9_/]*$", max_length=200)]
#: A TF frame id as tf2 writes it (no leading ``/``).
FrameName = Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_/]*$", max_length=200)]


class AdapterConfig(BaseModel):
    """Validated adapter settings; ``None`` for a topic disables it."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    domain_id: Annotated[int, Field(ge=0, le=232)] = 0
    distro: Literal["humble", "iron", "jazzy", "kilted"] = "jazzy"
    node_name: Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")] = "safenav_adapter"
    namespace: Annotated[str, Field(pattern=r"^/([A-Za-z_][A-Za-z0-9_/]*)?$")] = "/"
    ros_connect: tuple[str, ...] = ("tcp/localhost:7447",)
    ros_mode: Literal["client", "peer"] = "client"
    cmd_in: TopicName = "/cmd_vel"
    cmd_in_stamped: bool = False
    cmd_out: TopicName = "/cmd_vel_safe"
    cmd_out_stamped: bool = False
    cmd_out_frame: str = "base_link"
    pose_topic: TopicName | None = "/amcl_pose"
    tf_topic: TopicName | None = "/tf"
    odom_topic: TopicName | None = "/odom"
    map_frame: FrameName = "map"
    odom_frame: FrameName = "odom"
    base_frame: FrameName = "base_link"
    localization_timeout_s: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 2.0
    map_topic: TopicName | None = "/map"
    plan_topic: TopicName | None = "/plan"
    zones_topic: TopicName | None = "/keepout_zone"
    diagnostics_topic: TopicName | None = "/diagnostics"
    holonomic: bool = True
    field_from_map: bool = True
    ref_timeout_s: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 0.5
    tf_static_topic: TopicName | None = "/tf_static"
    #: The robot's obstacle topics, each one of the filter's sources (its ``name`` and
    #: ``kind``, the ROS 2 topic ``ros_topic``): published as that source's safenav message.
    sources: tuple[AnySourceSpec, ...] = ()

    @field_validator("sources")
    @classmethod
    def _sources_have_topics(cls, v: tuple[SourceSpec, ...]) -> tuple[SourceSpec, ...]:
        for i, spec in enumerate(v):
            if spec.ros_topic is None:
                raise ValueError(f"sources[{i}] ({spec.name}): needs its ros_topic")
            if spec.name in [s.name for s in v[:i]]:
                raise ValueError(f"sources[{i}]: the name {spec.name!r} appears twice")
        return v

    @property
    def cmd_in_type(self) -> str:
        return (
            "geometry_msgs/msg/TwistStamped" if self.cmd_in_stamped else "geometry_msgs/msg/Twist"
        )

    @property
    def cmd_out_type(self) -> str:
        return (
            "geometry_msgs/msg/TwistStamped" if self.cmd_out_stamped else "geometry_msgs/msg/Twist"
        )


def load_config(
    path: str | Path | None = None, overrides: dict[str, Any] | None = None
) -> AdapterConfig:
    """Defaults, then the YAML file, then ``overrides``; ConfigError names the field."""
    data: dict[str, Any] = load_yaml_mapping(path) if path is not None else {}
    data.update(overrides or {})
    return model_from_dict(AdapterConfig, data, source=path or "command line")
