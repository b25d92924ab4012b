"""``DelayRlNode``, the base of every node, and ``RelayNode``, of the nodes that copy topics."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node

from delay_rl_ros.nodes.common.diagnostics import Diagnostics
from delay_rl_ros.nodes.common.messages import DropCounter, import_message_type
from delay_rl_ros.nodes.common.parameters import (
    LiveChecks,
    ParameterTable,
    check_number,
    declare_parameters,
)

#: How long the last zero-torque command may wait for its subscribers' acknowledgement.
ZERO_TORQUE_ACK_S = 0.1


class StopRequested(BaseException):  # noqa: N818 - a request, not an error
    """Raised out of the executor by the stop guard condition: end the spin, then ``close``."""


class DelayRlNode(Node):
    """The base of every node of the package (topic_tools' ToolBaseNode is the model).

    It owns what ``run_node`` relies on — ``fatal_error``/``fatal_exit_code`` (``fail``),
    ``callback_errors``, the stop request of a signal (``request_stop``) and ``close`` — and
    the plumbing each node shares: its parameter table (``declare``), its drop counter and its
    ``/diagnostics`` status on a steady timer of ``diagnostics_period`` s (``start_diagnostics``;
    subclasses return the status from ``diagnostic_status``); and, for a node that commands
    torque (``commands_torque``), zero torque on every way out: ``close`` sends it first and
    waits for its subscribers' acknowledgements (docs/REAL_ARM.md).
    """

    def __init__(self, node_name: str, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.fatal_error: str | None = None
        self.fatal_exit_code = 1
        self.callback_errors = 0
        self.stop_signal: int | None = None
        self.steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self.drops = DropCounter(self)
        self.diagnostics: Diagnostics | None = None
        self._send_zero: Callable[[], None] | None = None
        self._command_pubs: list = []
        self._stop_guard = self.create_guard_condition(self._on_stop_request)

    def declare(self, table: ParameterTable, live: LiveChecks | None = None) -> dict[str, Any]:
        """Declare ``table`` (``declare_parameters``); run-time changes reach
        ``on_parameters_changed``."""
        return declare_parameters(self, table, live, self.on_parameters_changed)

    def on_parameters_changed(self, changes: dict[str, Any]) -> None:
        """Checked run-time parameter changes (``live`` parameters of ``declare``)."""

    def start_diagnostics(self, what: str, period: float) -> None:
        """Publish ``diagnostic_status()`` every ``period`` wall s (0: never, only on demand)."""
        check_number("diagnostics_period", 0.0)(period)
        self.diagnostics = Diagnostics(self, what)
        if period > 0:
            self.create_timer(float(period), self.publish_diagnostics, clock=self.steady_clock)

    def diagnostic_status(self) -> tuple[Mapping[str, Any], Mapping[str, int], int | bytes, str]:
        """(values, losses, level, message) of this node's status."""
        return {"dropped_inputs": self.drops.total}, {"inputs dropped": self.drops.total}, \
            DiagnosticStatus.OK, "ok"

    def diagnostics_stamp(self):
        """The stamp of the next status (a builtin_interfaces Time; None: the node clock)."""
        return None

    def publish_diagnostics(self) -> None:
        """Publish ``diagnostic_status()`` now (the timer's callback; also for news)."""
        if self.diagnostics is not None:
            values, losses, level, message = self.diagnostic_status()
            self.diagnostics.publish(values, losses, level, message,
                                     stamp=self.diagnostics_stamp())

    def commands_torque(self, send_zero: Callable[[], None], publishers: Iterable) -> None:
        """This node commands torque: ``send_zero`` publishes zero torque on ``publishers``
        (None entries are skipped); ``zero_torque`` and ``close`` use it."""
        self._send_zero = send_zero
        self._command_pubs = [p for p in publishers if p is not None]

    def zero_torque(self, wait: bool = False) -> None:
        """Command zero torque now; ``wait``: for each subscriber's acknowledgement, at most
        ``ZERO_TORQUE_ACK_S`` per publisher. Nothing for a node that commands nothing."""
        if self._send_zero is None:
            return
        self._send_zero()
        if wait:
            for pub in self._command_pubs:
                pub.wait_for_all_acked(Duration(seconds=ZERO_TORQUE_ACK_S))

    def fail(self, message: str, exit_code: int = 1) -> None:
        """Stop the node on an unrecoverable error: ``run_node`` prints it and exits."""
        if self.fatal_error is None:
            self.fatal_error, self.fatal_exit_code = str(message), int(exit_code)
        self.request_stop(None)

    def request_stop(self, signum: int | None) -> None:
        """Thread-safe: end the spin after the running callback (a signal, ``fail``)."""
        self.stop_signal = signum
        self._stop_guard.trigger()

    def _on_stop_request(self) -> None:
        raise StopRequested(self.stop_signal)

    def close(self) -> None:
        """Last words before the node is destroyed (the context is still valid): zero torque,
        waited for, where the node commands. A subclass's ``close`` calls this first."""
        self.zero_torque(wait=True)


class RelayNode(DelayRlNode):
    """The base of the nodes that copy topics of the graph (delay_node, recorder_node): the
    topic discovery, once. ``discover`` runs every ``period`` s (steady clock) until the
    subclass calls ``stop_discovery``; ``publishers`` and ``message_type`` are what it uses to
    find a topic's publishers, its type and (``qos_for_publishers``) the QoS to copy."""

    def start_discovery(self, period: float) -> None:
        if not (isinstance(period, (int, float)) and period > 0):
            raise ValueError(f"parameter 'discovery_period' must be > 0, got {period!r}")
        self._discovery_timer = self.create_timer(float(period), self.discover,
                                                  clock=self.steady_clock)
        self.discover()

    def stop_discovery(self) -> None:
        self._discovery_timer.cancel()

    def discover(self) -> None:
        """Look at the graph for the topics this node copies (subclasses)."""
        raise NotImplementedError

    def publishers(self, topic: str, type_name: str | None = None,
                   others_only: bool = True) -> list:
        """The publishers of ``topic`` (of ``type_name`` if given; ``others_only``: not this
        node's own, e.g. a relay's output on its input's name)."""
        return [i for i in self.get_publishers_info_by_topic(topic)
                if not (others_only and i.node_name == self.get_name()
                        and i.node_namespace == self.get_namespace())
                and (type_name is None or i.topic_type == type_name)]

    def message_type(self, topic: str, types: list[str]) -> tuple[str, type]:
        """The one type of ``topic`` (its publishers offer ``types``) and its class; a
        ``ValueError`` naming the topic when there is not exactly one, or it is unknown."""
        if len(set(types)) != 1:
            raise ValueError(f"{topic} has publishers of {len(set(types))} types "
                             f"{sorted(set(types))}")
        (type_name,) = set(types)
        try:
            return type_name, import_message_type(type_name)
        except ValueError as exc:
            raise ValueError(f"{topic}: {exc}") from None
