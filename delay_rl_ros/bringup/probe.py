"""``ProbeNode``: one rclpy node in its own context on a given domain, spun by the caller.

The in-process observers of a running stack — bringup's ``Monitor``, the fault benchmarks'
``bench.stack.Probe``, ``bench live``'s probe, the probes (and publishers) of ``bench
delay_node``, ``sim_node``, ``replay`` and ``recorder`` — are this plus their subscriptions and
publishers; the benchmarks and bringup write no rclpy node of their own. It lives
here, beside the ``Monitor`` that started it, and not in ``nodes/common/``: that package is the
plumbing of the node executables (and imports rclpy at import time), while a probe is a helper
for the driver process (a command, a benchmark, a test) that watches those nodes from outside.
rclpy is imported only when a probe is made, so importing ``delay_rl_ros.bringup`` needs no ROS.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class ProbeNode:
    """A node named ``name`` in a fresh ``rclpy`` ``Context`` on ``domain_id``, with its own
    ``SingleThreadedExecutor``; subclasses and callers add subscriptions and publishers to
    ``self.node`` (``watch_diagnostics``: every node's last ``/diagnostics``).

    ``spin_step``: the longest single wait of the executor in ``spin``/``spin_until`` [s].
    """

    spin_step = 0.05

    def __init__(self, name: str, domain_id: int) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def watch_diagnostics(self, depth: int = 100) -> None:
        """Subscribe to ``/diagnostics`` and keep, per node (the fully qualified name of its
        status without the leading ``/``: one status per node, ``nodes.common.Diagnostics``),
        its last key/values in ``self.diag[node]`` and level in ``self.levels[node]``, every
        (wall, node, level) in ``self.level_log``; ``self.diag_count``: statuses received."""
        from diagnostic_msgs.msg import DiagnosticArray

        self.diag: dict[str, dict[str, str]] = {}
        self.levels: dict[str, int] = {}
        self.level_log: list[tuple[float, str, int]] = []
        self.diag_count = 0
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics,
                                      depth)

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            name = status.name.split(":")[0].strip().lstrip("/")
            self.diag[name] = {kv.key: kv.value for kv in status.values}
            self.levels[name] = int.from_bytes(status.level, "little")
            self.level_log.append((time.monotonic(), name, self.levels[name]))
            self.diag_count += 1

    def spin(self, seconds: float) -> None:
        """Run the callbacks for ``seconds`` (wall time)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(
                timeout_sec=max(0.0, min(self.spin_step, end - time.monotonic())))

    def spin_until(self, condition: Callable[[], bool], timeout: float) -> bool:
        """Run the callbacks until ``condition()`` holds or ``timeout`` s pass; whether it held."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=self.spin_step)
        return bool(condition())

    def close(self) -> None:
        """Stop the executor, destroy the node, shut the context down."""
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
