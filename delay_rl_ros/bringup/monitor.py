"""An in-process probe node of the closed loop: episode returns and goal steps, the learner's
delay estimate, the per-command delay from the sim's echoes."""

from __future__ import annotations

import math
import time

from delay_rl_ros.bringup.node_processes import Processes
from delay_rl_ros.bringup.probe import ProbeNode


class LoopError(ValueError):
    """The loop did not come up or a node died: one message with the nodes' last log lines."""


class Monitor(ProbeNode):
    """Subscribes to the loop's outputs on ``domain_id`` (its own rclpy context)."""

    spin_step = 0.05

    def __init__(self, domain_id: int) -> None:
        from sensor_msgs.msg import JointState, TimeReference
        from std_msgs.msg import Float64

        from delay_rl_ros.nodes.common import sensor_qos, stamp_to_seconds

        super().__init__("bringup_monitor", domain_id)
        self.t0 = time.monotonic()
        self.returns: list[tuple[float, float]] = []
        self.goal_steps: list[tuple[float, float]] = []
        self.estimates: list[tuple[float, float]] = []
        self.truth: list[tuple[float, float]] = []
        self.joint_states = 0
        n = self.node
        n.create_subscription(Float64, "learner/episode_return",
                              lambda m: self.returns.append((self._t(), m.data)), 100)
        n.create_subscription(Float64, "learner/episode_goal_steps",
                              lambda m: self.goal_steps.append((self._t(), m.data)), 100)
        n.create_subscription(Float64, "learner/control_delay",
                              lambda m: self.estimates.append((self._t(), m.data)), 100)
        n.create_subscription(
            TimeReference, "actuation_echo",
            lambda m: self.truth.append((self._t(), stamp_to_seconds(m.header.stamp)
                                         - stamp_to_seconds(m.time_ref))), 100)
        n.create_subscription(JointState, "joint_states", self._on_joint_state, sensor_qos())

    def _t(self) -> float:
        return time.monotonic() - self.t0

    def recorder_reads(self, topics) -> bool:
        """Whether the recorder has subscribed to each of ``topics``."""
        return all(any(i.node_name == "recorder_node"
                       for i in self.node.get_subscriptions_info_by_topic(t)) for t in topics)

    def wait_for(self, condition, deadline: float, failure: str, procs: Processes) -> None:
        """Spin until ``condition()``; a node dying or the deadline passing is a LoopError
        saying ``failure``, with the last lines of the dead nodes' logs (else all of them)."""
        while not condition():
            if procs.dead() or time.monotonic() > deadline:
                names = procs.dead() or [spec.name for spec, _, _ in procs.procs]
                logs = "\n".join(f"--- {n} ---\n{procs.tail(n)}" for n in names)
                raise LoopError(f"{failure} (dead: {procs.dead() or 'none'}):\n{logs}")
            self.spin(0.05)

    def _on_joint_state(self, _msg) -> None:
        self.joint_states += 1

    def status(self) -> str:
        last = f"{self.returns[-1][1]:.0f}" if self.returns else "-"
        est = self.estimates[-1][1] if self.estimates else math.nan
        return (f"t={self._t():5.1f}s  episodes {len(self.returns):4d}  last return {last:>6}  "
                f"control delay {est * 1e3:5.1f} ms")
