"""``LoopView``: a Foxglove WebSocket server (``foxglove-sdk``) serving the loop. ROS-free.

The caller (``nodes/foxglove_node.py``, or a test) hands it each message as the CDR bytes DDS
delivered (:meth:`LoopView.forward`) and calls :meth:`LoopView.tick` now and then. The server runs
in the SDK's own threads: ``log`` only queues a message for each subscribed client (at most
``backlog`` per client, the oldest dropped first), so a slow or vanished client never blocks the
caller, and a client connecting or leaving changes nothing for the others. The server advertises
no capability: clients can watch, not publish, call services or set parameters. It listens on
loopback only; clients connect to :class:`~delay_rl_ros.view.front.SubprotocolFront` on
``host:port``, which also accepts the protocol's original name ``foxglove.websocket.v1``.

Served: every :data:`~delay_rl_ros.view.channels.LOOP_TOPICS` topic (ros2msg + cdr),
``/robot_description`` (the URDF, re-sent on each subscription and every ``static_period`` s:
the protocol has no latching), ``/tf`` (``foxglove.FrameTransforms`` from each joint state, at
most one per ``transform_period`` s) and ``/goal_region`` (``foxglove.SceneUpdate``).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

import foxglove
from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel

from delay_rl_ros.analysis.cdr import CdrError, decode_joint_state, encode_string
from delay_rl_ros.view.channels import (
    DEFAULT_HOST,
    DEFAULT_PORT,
    GOAL_REGION_TOPIC,
    JOINT_STATES_TOPIC,
    LOOP_TOPICS,
    ROBOT_DESCRIPTION_TOPIC,
    STRING,
    TF_TOPIC,
    ChannelSpec,
    LoopTopic,
    absolute,
    ros2_channel,
)
from delay_rl_ros.view.front import SubprotocolFront
from delay_rl_ros.view.kinematics import joint_transforms, load_urdf
from delay_rl_ros.view.scene import frame_transforms, goal_region_scene

DEFAULT_TRANSFORM_PERIOD = 1 / 60  # [s] a display refreshes at ~60 Hz; 500 Hz states need not
DEFAULT_STATIC_PERIOD = 2.0  # [s] between re-sends of the robot description and goal region
DEFAULT_BACKLOG = 1024  # messages queued per client before the oldest are dropped
SERVER_NAME = "delay_rl_ros"


class _Listener(foxglove.websocket.ServerListener):
    """Counts subscriptions; a new subscriber to a static topic gets it at the next tick."""

    def __init__(self, static_topics: set[str]) -> None:
        self.static_topics = static_topics
        self.lock = threading.Lock()
        self.subscriptions = 0
        self.resend: set[str] = set()

    def on_subscribe(self, client, channel) -> None:
        with self.lock:
            self.subscriptions += 1
            if channel.topic in self.static_topics:
                self.resend.add(channel.topic)

    def on_unsubscribe(self, client, channel) -> None:
        with self.lock:
            self.subscriptions -= 1

    def take_resend(self) -> set[str]:
        with self.lock:
            topics, self.resend = self.resend, set()
        return topics


class LoopView:
    """The view of one loop: the server on ``host:port`` (0: any free port) and its channels.

    ``resolve`` turns the names of ``topics`` into the served ones (the node passes its own
    name resolution, remappings included; default: relative names in ``/``).
    Raises ``ValueError`` for a bad URDF or goal angle, ``OSError`` when ``host:port`` cannot
    be bound (``RuntimeError`` from the SDK if even its loopback port cannot).
    """

    def __init__(self, urdf: str | Path, *, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 goal_angle: float, resolve: Callable[[str], str] = absolute,
                 topics: tuple[LoopTopic, ...] = LOOP_TOPICS,
                 transform_period: float = DEFAULT_TRANSFORM_PERIOD,
                 static_period: float = DEFAULT_STATIC_PERIOD,
                 backlog: int = DEFAULT_BACKLOG) -> None:
        self.urdf_text, self.joints = load_urdf(urdf)
        self.goal_angle = float(goal_angle)
        goal_region_scene(self.joints, self.goal_angle, 0)  # ValueError now, not at a tick
        self.transform_period_ns = int(transform_period * 1e9)
        self.static_period_ns = int(static_period * 1e9)
        self.joint_states_topic = resolve(JOINT_STATES_TOPIC)
        self.specs: dict[str, ChannelSpec] = {
            resolve(t.name): ros2_channel(resolve(t.name), t.type) for t in topics}
        self.specs[ROBOT_DESCRIPTION_TOPIC] = ros2_channel(ROBOT_DESCRIPTION_TOPIC, STRING)
        self.context = foxglove.Context()
        self.channels = {topic: foxglove.Channel(
            topic, schema=foxglove.Schema(name=s.schema_name, encoding=s.schema_encoding,
                                          data=s.schema_text.encode()),
            message_encoding=s.message_encoding, context=self.context)
            for topic, s in self.specs.items()}
        self.tf = FrameTransformsChannel(TF_TOPIC, context=self.context)
        self.goal = SceneUpdateChannel(GOAL_REGION_TOPIC, context=self.context)
        self.listener = _Listener({ROBOT_DESCRIPTION_TOPIC, GOAL_REGION_TOPIC})
        self.server = foxglove.start_server(
            name=SERVER_NAME, host="127.0.0.1", port=0, context=self.context,
            server_listener=self.listener, capabilities=[], message_backlog_size=backlog)
        try:
            self.front = SubprotocolFront(host, port, self.server.port)
        except OSError:
            self.server.stop()
            raise
        self.host = host
        self.forwarded = 0
        self.undecodable = 0
        self._last_tf_ns = -self.transform_period_ns
        self._last_static_ns = 0
        self._description = encode_string(self.urdf_text)
        self.tick()

    @property
    def port(self) -> int:
        """The port clients connect to (the one bound when asked for 0)."""
        return self.front.port

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def forward(self, topic: str, data: bytes, log_time_ns: int | None = None) -> bool:
        """Serve ``data`` (CDR) on ``topic``; a joint state also moves ``/tf``. False: a joint
        state that does not decode (it is still forwarded, the transforms are not moved)."""
        now = time.time_ns() if log_time_ns is None else log_time_ns
        self.channels[topic].log(data, log_time=now)
        self.forwarded += 1
        if topic != self.joint_states_topic or now - self._last_tf_ns < self.transform_period_ns \
                or not self.tf.has_sinks():
            return True
        try:
            state = decode_joint_state(data)
        except CdrError:
            self.undecodable += 1
            return False
        self._last_tf_ns = now
        positions = dict(zip(state.name, state.position, strict=False))
        self.tf.log(frame_transforms(joint_transforms(self.joints, positions), now),
                    log_time=now)
        return True

    def tick(self, now_ns: int | None = None) -> None:
        """Send the robot description and the goal region to new subscribers, and to everyone
        every ``static_period`` s."""
        now = time.time_ns() if now_ns is None else now_ns
        due = self.listener.take_resend()
        if now - self._last_static_ns >= self.static_period_ns:
            due = {ROBOT_DESCRIPTION_TOPIC, GOAL_REGION_TOPIC}
            self._last_static_ns = now
        if ROBOT_DESCRIPTION_TOPIC in due:
            self.channels[ROBOT_DESCRIPTION_TOPIC].log(self._description, log_time=now)
        if GOAL_REGION_TOPIC in due:
            self.goal.log(goal_region_scene(self.joints, self.goal_angle, now), log_time=now)

    @property
    def subscriptions(self) -> int:
        """Channel subscriptions of the connected clients."""
        return self.listener.subscriptions

    def close(self) -> None:
        """Stop the server (clients are disconnected)."""
        self.front.close()
        self.server.stop()
