from __future__ import annotations

import pytest

from safenav.bus.base import intersects, validate_key_expr
from safenav.errors import ConfigError
from safenav.topics import ALIVE_ALL, Topics


def test_keys_are_namespaced_per_robot() -> None:
    t = Topics(robot="r1")
    assert t.pose_estimate == "safenav/r1/pose/estimate"
    assert t.pose_true == "safenav/r1/pose/true"
    assert t.cmd_ref == "safenav/r1/cmd_vel/ref"
    assert t.cmd_safe == "safenav/r1/cmd_vel/safe"
    assert t.alive("safety_filter") == "safenav/r1/alive/safety_filter"
    assert Topics(robot="r2").cmd_safe != t.cmd_safe


def test_every_key_is_a_valid_distinct_zenoh_key() -> None:
    t = Topics(robot="robot_1")
    keys = [
        t.pose_estimate, t.pose_true, t.cmd_ref, t.cmd_safe, t.filter_status, t.path,
        t.goal, t.zones, t.field, t.field_query, t.map, t.world_status,
    ]  # fmt: skip
    assert len(set(keys)) == len(keys)
    for k in keys:
        validate_key_expr(k, concrete=True)
    # subscribing to one key never receives another robot-local key
    for a in keys:
        assert [b for b in keys if intersects(a, b)] == [a]


def test_wildcards_cover_the_liveliness_keys() -> None:
    t = Topics(robot="r1")
    assert intersects(t.alive_any, t.alive("planner"))
    assert intersects(ALIVE_ALL, t.alive("planner"))
    assert intersects(t.site_all, t.field_query)
    assert intersects(ALIVE_ALL, t.site_alive("planner"))


@pytest.mark.parametrize("bad", ["", "r/1", "r*", "r$1", "r#", "a b", "-x", "x" * 65, "r?"])
def test_invalid_robot_names_are_rejected(bad: str) -> None:
    with pytest.raises(ConfigError, match="robot"):
        Topics(robot=bad)


def test_invalid_service_name_is_rejected() -> None:
    with pytest.raises(ConfigError, match="service"):
        Topics(robot="r1").alive("a/b")


def test_one_table_declares_every_topic_its_message_and_its_users() -> None:
    from safenav.messages import REGISTRY
    from safenav.ros2.channels import TO_ROS
    from safenav.security.zenoh_config import POLICY

    declared = list(Topics.declared())
    assert {t.name for t in declared} >= {"pose_estimate", "cmd_safe", "field", "field_query"}
    t = Topics("r4")
    for spec in declared:
        key = getattr(t, spec.name)
        ns = "r4" if spec.scope == "robot" else "site"
        assert key == f"safenav/{ns}/{spec.suffix}"
        assert key.message is spec.message
        assert spec.message in REGISTRY.values()  # every topic carries a registered message
        # a topic only the ROS 2 adapter (no identity, not in the policy) publishes names none
        assert spec.publishers or spec.name in {"cloud", "costmap", "occupancy_grid"}
        for who in (*spec.publishers, *spec.subscribers):
            assert who in POLICY, (spec.name, who)  # the access policy comes from the table
    assert set(TO_ROS) == set(REGISTRY.values())  # every message has its ROS form (or None)


def test_a_key_refuses_a_message_of_another_topic() -> None:
    from safenav.errors import MessageError
    from safenav.messages import Pose2D, VelocityCommand

    t = Topics("r1")
    t.cmd_safe.pack(VelocityCommand(vx_mps=0.1, vy_mps=0.0))
    with pytest.raises(MessageError, match="Pose2D on safenav/r1/cmd_vel/safe"):
        t.cmd_safe.pack(Pose2D(x_m=0.0, y_m=0.0))  # type: ignore[arg-type]


def test_a_concrete_key_names_its_declared_topic() -> None:
    declared = list(Topics.declared())
    assert len({t.suffix for t in declared}) == len(declared)  # suffixes are unique
    for robot in ("r1", "robot_7"):
        t = Topics(robot, site="hall")
        for spec in declared:
            found = Topics.topic_of(getattr(t, spec.name))
            assert found is not None
            assert found.name == spec.name
    assert Topics.topic_of("safenav/r1/cmd_vel") is None
    assert Topics.topic_of("other/r1/cmd_vel/safe") is None
    assert Topics.topic_of("safenav/r1") is None
