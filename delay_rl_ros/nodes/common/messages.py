"""Messages in and out: bad-input accounting, draining a subscription's queue, the QoS rules,
message types by name, stamps."""

from __future__ import annotations

import importlib
from collections.abc import Callable

from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from rclpy.subscription import Subscription


class DropCounter:
    """Counts rejected inputs per reason and warns, throttled, naming what was wrong."""

    def __init__(self, node: Node, throttle_s: float = 2.0) -> None:
        self._node = node
        self._throttle = throttle_s
        self.by_reason: dict[str, int] = {}

    @property
    def total(self) -> int:
        return sum(self.by_reason.values())

    def drop(self, reason: str) -> None:
        self.by_reason[reason] = self.by_reason.get(reason, 0) + 1
        self._node.get_logger().warning(
            f"dropped input: {reason} (dropped so far: {self.total})",
            throttle_duration_sec=self._throttle)


def drain(*queues: tuple[Subscription, Callable], limit: int = 100) -> int:
    """Hand each ``(subscription, callback)`` pair the messages already queued on it, all of
    them in the order DDS received them (across the subscriptions); how many there were.

    rclpy's executor takes one message per wait-set rebuild, which costs ~0.3-0.5 ms of Python
    on a small VM: at 500 Hz a node that fell behind once never catches up. A callback that
    ends with ``drain`` empties the queues in one go, so a backlog costs one executor round
    instead of one per message, and events still reach the node in the order they happened
    (a state and an echo queued together are not reordered). At most ``limit`` per
    subscription. ``take_message`` is what rclpy's own ``wait_for_message`` uses.
    """
    pending: list[tuple[int, int, Callable, object]] = []
    for subscription, callback in queues:
        for _ in range(limit):
            with subscription.handle:
                taken = subscription.handle.take_message(subscription.msg_type,
                                                         subscription.raw)
            if taken is None:
                break
            message, info = taken
            pending.append((info.get("received_timestamp", 0), len(pending), callback, message))
    pending.sort(key=lambda item: item[:2])  # reception order; ties keep the take order
    for _, _, callback, message in pending:
        callback(message)
    return len(pending)


def sensor_qos(depth: int = 10) -> QoSProfile:
    """Best-effort, volatile, keep-last: the sensor-data profile for high-rate joint states."""
    qos = QoSProfile(depth=depth)
    qos.reliability = qos_profile_sensor_data.reliability
    qos.durability = qos_profile_sensor_data.durability
    qos.history = qos_profile_sensor_data.history
    return qos


def clock_qos() -> QoSProfile:
    """The ROS clock QoS (rclcpp's ``ClockQoS``): best effort, volatile, keep last 1.

    What rclpy's ``TimeSource`` subscribes ``/clock`` with (and rosbag2 playback and Gazebo
    publish it with): a late clock message is worthless, so it is never resent or queued.
    """
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


def qos_for_publishers(offered: list, depth: int, *, publisher: bool = False) -> QoSProfile:
    """The QoS to copy the publishers of a topic with (topic_tools' relays, rosbag2's
    ``adapt_request_to_offers``): the one rule of delay_node, recorder_node and replay_node.

    ``offered`` holds the publishers' QoS profiles (anything with ``.reliability`` and
    ``.durability``: ``TopicEndpointInfo.qos_profile``). Reliable only if every publisher is
    reliable, transient-local only if every one is, so that the endpoint matches all of them.
    With no publisher known there is nothing to copy: a subscription is best effort (it matches
    any publisher), a ``publisher`` reliable (it matches any subscriber); both volatile.
    """
    if offered:
        reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
        latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    else:
        reliable, latched = publisher, False
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def import_message_type(type_name: str) -> type:
    """'pkg/msg/Type' (or 'pkg/Type') → the generated Python class; ValueError if unknown.

    The wheels have no ``rosidl_runtime_py``; this is its ``get_message``.
    """
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise ValueError(f"'{type_name}' is not a message type name like 'pkg/msg/Type'")
    pkg, kind, name = parts
    try:
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"message type '{type_name}' is not installed ({exc})") from None


def stamp_to_seconds(stamp) -> float:
    """builtin_interfaces/Time → float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def seconds_to_stamp(t: float, msg_type):
    """Float seconds → builtin_interfaces/Time (``msg_type`` is the Time class)."""
    sec = int(t // 1)
    nanosec = int(round((t - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return msg_type(sec=sec, nanosec=nanosec)
