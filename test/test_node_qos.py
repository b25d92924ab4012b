"""nodes/common: one message-type import and one rule for copying the publishers' QoS (delay_node,
recorder_node, replay_node), and the ROS clock QoS of /clock."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from delay_rl_ros.nodes.common import clock_qos, import_message_type, qos_for_publishers
from delay_rl_ros.nodes.replay_node import publisher_qos

R, B = ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT
T, V = DurabilityPolicy.TRANSIENT_LOCAL, DurabilityPolicy.VOLATILE


def offer(reliability, durability):
    return SimpleNamespace(reliability=reliability, durability=durability)


def test_import_message_type():
    assert import_message_type("sensor_msgs/msg/JointState") is JointState
    assert import_message_type("std_msgs/String") is String
    for bad in ("JointState", "sensor_msgs/msg/NoSuchType", "nopkg/msg/X", "a//b", "a/b/c/d"):
        with pytest.raises(ValueError, match="message type"):
            import_message_type(bad)


@pytest.mark.parametrize("publisher", [False, True])
def test_qos_is_reliable_or_latched_only_if_every_publisher_is(publisher):
    q = qos_for_publishers([offer(R, T), offer(R, T)], depth=7, publisher=publisher)
    assert (q.reliability, q.durability, q.depth, q.history) == (R, T, 7, HistoryPolicy.KEEP_LAST)
    q = qos_for_publishers([offer(R, T), offer(B, V)], depth=7, publisher=publisher)
    assert (q.reliability, q.durability) == (B, V)
    q = qos_for_publishers([offer(R, V), offer(R, T)], depth=7, publisher=publisher)
    assert (q.reliability, q.durability) == (R, V)
    # endpoint info carries real QoSProfiles
    q = qos_for_publishers([QoSProfile(depth=1, reliability=B)], depth=3, publisher=publisher)
    assert (q.reliability, q.durability) == (B, V)


def test_with_no_publisher_a_subscription_is_best_effort_and_a_publisher_reliable():
    """Nothing to copy: each side takes the QoS that matches every counterpart."""
    sub = qos_for_publishers([], depth=5)
    pub = qos_for_publishers([], depth=5, publisher=True)
    assert (sub.reliability, sub.durability, sub.depth) == (B, V, 5)
    assert (pub.reliability, pub.durability, pub.depth) == (R, V, 5)


def test_replay_copies_the_recorded_offers_by_the_same_rule():
    reliable = {"reliability": "reliable", "durability": "volatile"}
    latched = {"reliability": "reliable", "durability": "transient_local"}
    default = {"reliability": "system_default", "durability": "system_default"}
    best = {"reliability": "best_effort", "durability": "volatile"}
    q = publisher_qos((latched, latched), depth=4)
    assert (q.reliability, q.durability, q.depth) == (R, T, 4)
    assert (publisher_qos((reliable, best), 4).reliability) == B
    assert (publisher_qos((default,), 4).reliability, publisher_qos((default,), 4).durability) \
        == (R, V)
    assert (publisher_qos((), 4).reliability, publisher_qos((), 4).durability) == (R, V)


def test_clock_qos_is_the_ros_clock_qos():
    """rclcpp's ClockQoS; rclpy's TimeSource subscribes /clock best effort with depth 1, so a
    reliable /clock publisher would buy nothing and queue stale times."""
    q = clock_qos()
    assert (q.reliability, q.durability, q.history, q.depth) == (B, V, HistoryPolicy.KEEP_LAST, 1)


def test_the_sims_state_writer_keeps_half_a_second_of_states():
    """A reliable keep-last writer drops what a lagging reliable reader (the recorder) has not
    acknowledged once ``depth`` newer states exist: the depth scales with the rate."""
    from delay_rl_ros.nodes.sim_node import state_history_depth

    assert state_history_depth(0.002) == 250  # 500 Hz: 0.5 s, not 20 ms
    assert state_history_depth(0.001) == 500
    assert state_history_depth(0.05) == 10  # 20 Hz: the ROS default depth, 0.5 s already
