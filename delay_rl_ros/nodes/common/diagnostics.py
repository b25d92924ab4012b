"""One ``/diagnostics`` convention for every node."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

# ------------------------------------------------------------------------------- diagnostics

#: ``hardware_id`` of every diagnostic status this package publishes.
HARDWARE_ID = "delay_rl_ros"

_LEVELS = {DiagnosticStatus.OK: "OK", DiagnosticStatus.WARN: "WARN",
           DiagnosticStatus.ERROR: "ERROR", DiagnosticStatus.STALE: "STALE"}


class Diagnostics:
    """One ``/diagnostics`` publisher per node, one status per message, one convention.

    Name ``"<fully qualified node name>: <what>"``, ``hardware_id`` ``HARDWARE_ID``. The level
    is the worst of what the node says (``publish(level=..., message=...)``: e.g. a watchdog)
    and of the loss counters it hands in: any counter in ``losses`` above zero (messages
    dropped, commands lost) makes it at least WARN, named in the message, instead of OK.
    """

    def __init__(self, node: Node, what: str) -> None:
        self._node = node
        self.name = f"{node.get_fully_qualified_name()}: {what}"
        self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)

    def status(self, values: Mapping[str, Any], losses: Mapping[str, int] | None = None,
               level: int = DiagnosticStatus.OK, message: str = "ok") -> DiagnosticStatus:
        """The status (not published): ``level``/``message`` raised to WARN by ``losses``."""
        problems = [f"{n} {what}" for what, n in (losses or {}).items() if n]
        level_byte = int.from_bytes(level, "little") if isinstance(level, bytes) else int(level)
        if problems and level_byte < 1:
            level_byte = 1
        text = "; ".join(([message] if message and message != "ok" or not problems else [])
                         + problems)
        status = DiagnosticStatus(level=bytes([level_byte]), name=self.name, message=text,
                                  hardware_id=HARDWARE_ID)
        status.values = [KeyValue(key=str(k), value=f"{v}") for k, v in values.items()]
        return status

    def publish(self, values: Mapping[str, Any], losses: Mapping[str, int] | None = None,
                level: int = DiagnosticStatus.OK, message: str = "ok", stamp=None
                ) -> DiagnosticStatus:
        """Publish one status (``stamp``: a builtin_interfaces Time; default the node clock)."""
        status = self.status(values, losses, level, message)
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = stamp if stamp is not None else self._node.get_clock().now().to_msg()
        self._pub.publish(arr)
        return status


def level_name(level: int | bytes) -> str:
    """'OK', 'WARN', 'ERROR' or 'STALE' of a DiagnosticStatus level."""
    return _LEVELS.get(level if isinstance(level, bytes) else bytes([int(level)]), str(level))
