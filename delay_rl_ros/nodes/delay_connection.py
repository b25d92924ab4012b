"""The delay node's connection: its input and output topics from the parameters, and the input
type and QoS from the graph (``discover``), then the raw subscription and the publisher.

``RawRelayConnection`` is a mixin of ``delay_rl_ros.nodes.delay_node.DelayNode`` (a ``RelayNode``),
not a node of its own; ``discover`` runs from the node's discovery timer until a type is known.
"""

from __future__ import annotations

from typing import Any

from delay_rl_ros.core.timing.delay_queue import validate_max_queue
from delay_rl_ros.nodes.common import import_message_type, qos_for_publishers


class RawRelayConnection:
    """Topics, message type and QoS of ``DelayNode``'s raw relay (see the module docstring)."""

    def _init_topics(self, p: dict[str, Any]) -> None:
        """Input and output topic, the explicit message type (if any) and the QoS depth, checked."""
        self._input = self._resolve("input_topic", p["input_topic"])
        self._output = self._resolve("output_topic", p["output_topic"])
        if self._input == self._output:
            raise ValueError(f"parameters 'input_topic' and 'output_topic' both resolve to "
                             f"'{self._input}'")
        self._explicit_type = None
        if p["type"]:
            try:
                self._explicit_type = (p["type"], import_message_type(p["type"]))
            except ValueError as exc:
                raise ValueError(f"parameter 'type': {exc}") from None
        self._depth = validate_max_queue(p["qos_depth"], "qos_depth")

    def _resolve(self, param: str, topic: str) -> str:
        try:
            return self.resolve_topic_name(topic)
        except Exception as exc:  # noqa: BLE001 - rclpy raises several name-validation types
            raise ValueError(f"parameter '{param}': invalid topic name '{topic}' "
                             f"({str(exc).splitlines()[0]})") from None

    # -- from the graph ------------------------------------------------------------------------
    def discover(self) -> None:
        """Find the input type and QoS from the graph; create the relay once it is known."""
        if self._sub is not None:
            return
        infos = self.publishers(self._input)
        types = sorted({i.topic_type for i in infos})
        if self._explicit_type is not None:
            type_name, msg_type = self._explicit_type
            infos = [i for i in infos if i.topic_type == type_name]
            if types and not infos:
                self.get_logger().warning(
                    f"publishers on {self._input} have type(s) {types}, not '{type_name}': "
                    "they will not match", throttle_duration_sec=10.0)
        elif not types:
            if not self._waiting_logged:
                self.get_logger().info(f"waiting for a publisher on {self._input} "
                                       "(or set the 'type' parameter)")
                self._waiting_logged = True
            return
        else:
            if len(types) > 1:
                self.get_logger().warning(f"{self._input} has publishers of several types "
                                          f"{types}; relaying '{types[0]}'")
                infos = [i for i in infos if i.topic_type == types[0]]
            try:
                type_name, msg_type = self.message_type(self._input, types[:1])
            except ValueError as exc:
                self.get_logger().error(f"cannot relay {exc}", throttle_duration_sec=10.0)
                return
        offered = [i.qos_profile for i in infos]
        sub_qos = qos_for_publishers(offered, self._depth)
        pub_qos = qos_for_publishers(offered, self._depth, publisher=True)
        if infos:
            self.get_logger().info(
                f"relaying {self._input} -> {self._output} as {type_name} "
                f"(QoS from {len(infos)} publisher(s): {sub_qos.reliability.name}, "
                f"{sub_qos.durability.name})")
        else:
            self.get_logger().info(
                f"relaying {self._input} -> {self._output} as {type_name}: no publisher yet, "
                "QoS falls back to defaults (subscription BEST_EFFORT, publisher RELIABLE, "
                "both VOLATILE)")
        self._type_name = type_name
        out_type = msg_type
        if self._to_float64_array:
            from std_msgs.msg import Float64MultiArray

            out_type = self._float64_array = Float64MultiArray
        self._pub = self.create_publisher(out_type, self._output, pub_qos)
        self._sub = self.create_subscription(msg_type, self._input, self._on_message, sub_qos,
                                             raw=True)
        self.stop_discovery()
