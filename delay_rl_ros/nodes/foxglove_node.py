"""foxglove_node: the live loop in Foxglove (or Lichtblick) over the Foxglove WebSocket protocol.

A thin adapter: it subscribes to every topic of the loop (``view.channels.LOOP_TOPICS``) with
``raw=True`` best-effort subscriptions and, every ``poll_period``, hands the CDR bytes queued on
them (``nodes.common.drain``, in reception order) to
:class:`delay_rl_ros.view.server.LoopView`, which serves them under their ros2msg schemas
together with the URDF (``/robot_description``), the arm's frames computed from the joint states
(``/tf``) and the goal region (``/goal_region``). Best effort means no publisher of the loop ever
waits for this node (no acknowledgements, no resends); a client that is slow or gone only loses
its own oldest messages in the server's per-client queue. The subscriptions belong to a second,
executor-less node (``<name>_readers``) and are polled: at 500 Hz an executor dispatch per message
(~0.3-0.5 ms of Python each, five topics) took half a core from the two the loop shares; a poll
every 10 ms takes what arrived in one go. Listens on ``host`` = 127.0.0.1 unless
told otherwise; serves nothing a client could send back (no publish, services or parameters).

Diagnostics: one status ``"<node>: foxglove view"`` every ``diagnostics_period`` s with the URL,
the messages forwarded, the client subscriptions and the joint states that did not decode.

Parameters: see ``config/foxglove_node.yaml`` (``ros2 run delay_rl_ros foxglove_node --help``).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node

from delay_rl_ros.core.envs.two_link_arm import GOAL_ANGLE
from delay_rl_ros.graph import share_dir
from delay_rl_ros.nodes.common import (
    DelayRlNode,
    check_number,
    declare_parameters,
    drain,
    import_message_type,
    run_node,
    sensor_qos,
)
from delay_rl_ros.view.channels import DEFAULT_HOST, DEFAULT_PORT, LOOP_TOPICS
from delay_rl_ros.view.server import (
    DEFAULT_BACKLOG,
    DEFAULT_STATIC_PERIOD,
    DEFAULT_TRANSFORM_PERIOD,
    LoopView,
)

URDF_FILE = "two_link_arm.urdf"
TICK_PERIOD = 0.1  # [s] how soon a new subscriber gets the robot description
DEFAULT_POLL_PERIOD = 0.01  # [s] a display refreshes at ~60 Hz; batches the 500 Hz topics

# name → (default, description)
PARAMETERS: dict[str, tuple[Any, str]] = {
    "host": (DEFAULT_HOST, "Address to listen on; 127.0.0.1 = this machine only. Anything else "
             "(e.g. 0.0.0.0) exposes the view to the network: an explicit choice."),
    "port": (DEFAULT_PORT, "TCP port of the WebSocket server (0 = any free port)."),
    "urdf": ("", "Robot description file; empty = the installed two_link_arm.urdf."),
    "goal_angle": (GOAL_ANGLE, "Eq. (14)'s goal region |φ1|, |φ2| < this [rad], drawn on "
                   "/goal_region."),
    "transform_period": (DEFAULT_TRANSFORM_PERIOD, "Shortest seconds between two /tf messages "
                         "(0 = one per joint state)."),
    "static_period": (DEFAULT_STATIC_PERIOD, "Seconds between re-sends of the robot "
                      "description and the goal region (new subscribers get them at once)."),
    "backlog": (DEFAULT_BACKLOG, "Messages queued per client before its oldest are dropped."),
    "poll_period": (DEFAULT_POLL_PERIOD, "Seconds between two takes of what arrived on the "
                    "subscriptions (forwarded in reception order)."),
    "qos_depth": (50, "KEEP_LAST depth of each best-effort subscription: what may arrive on "
                  "one topic between two polls (0.1 s at 500 Hz)."),
    "diagnostics_period": (1.0, "Seconds between /diagnostics messages (0 disables)."),
}


class FoxgloveNode(DelayRlNode):
    """Serve the loop's topics, the URDF, the arm's frames and the goal region to Foxglove."""

    def __init__(self, node_name: str = "foxglove_node", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        p = declare_parameters(self, PARAMETERS)
        if not 0 <= p["port"] <= 65535:
            raise ValueError(f"parameter 'port' must be in [0, 65535], got {p['port']}")
        for name in ("transform_period", "static_period", "diagnostics_period"):
            check_number(name, 0.0)(p[name])
        check_number("poll_period", 0.0, low_open=True)(p["poll_period"])
        for name in ("backlog", "qos_depth"):
            if p[name] < 1:
                raise ValueError(f"parameter '{name}' must be >= 1, got {p[name]}")
        urdf = Path(p["urdf"]) if p["urdf"] else share_dir("urdf") / URDF_FILE
        try:
            self.view = LoopView(urdf, host=p["host"], port=p["port"],
                                 goal_angle=p["goal_angle"], resolve=self.resolve_topic_name,
                                 transform_period=p["transform_period"],
                                 static_period=p["static_period"], backlog=p["backlog"])
        except (OSError, RuntimeError) as exc:  # host:port (or the SDK's own) cannot be bound
            raise ValueError(f"cannot serve on {p['host']}:{p['port']}: {exc}") from None
        qos = sensor_qos(p["qos_depth"])
        self._depth = int(p["qos_depth"])
        # no executor spins this node: its subscriptions are taken from by the poll timer. It
        # takes no command-line arguments (a `__node:=` remap would rename it too): its topics
        # are the names this node resolved, remappings included
        self._readers = Node(f"{self.get_name()}_readers", namespace=self.get_namespace(),
                             context=self.context, start_parameter_services=False,
                             use_global_arguments=False)
        self._queues = []
        for topic in LOOP_TOPICS:
            name = self.resolve_topic_name(topic.name)
            sub = self._readers.create_subscription(
                import_message_type(topic.type), name, lambda _data: None, qos, raw=True)
            self._queues.append((sub, lambda data, name=name: self._on_message(name, data)))
        self.create_timer(p["poll_period"], self._poll)
        self.create_timer(TICK_PERIOD, self.view.tick)
        self.start_diagnostics("foxglove view", p["diagnostics_period"])
        self.get_logger().info(f"serving the loop on {self.view.url} "
                               f"({len(self.view.channels) + 2} channels)")

    def _poll(self) -> None:
        drain(*self._queues, limit=self._depth)

    def _on_message(self, topic: str, data: bytes) -> None:
        if not isinstance(data, bytes) or len(data) < 4:
            self.drops.drop(f"{topic}: not a CDR payload")
            return
        if not self.view.forward(topic, data):
            self.drops.drop(f"{topic}: joint state does not decode; frames not moved")

    def diagnostic_status(self):
        return ({"url": self.view.url, "forwarded": self.view.forwarded,
                 "subscriptions": self.view.subscriptions},
                {"inputs dropped": self.drops.total}, DiagnosticStatus.OK, "ok")

    def close(self) -> None:
        """Stop the server; run_node calls this on shutdown."""
        self.view.close()
        self._readers.destroy_node()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run delay_rl_ros foxglove_node``."""
    return run_node(FoxgloveNode, args, description=__doc__)


if __name__ == "__main__":
    sys.exit(main())
