"""identify_node: ``delay-rl identify``'s ROS side — excite a ros2_control arm, read its states.

Publishes ``effort_controller/commands`` (std_msgs/Float64MultiArray, the controller's joint
order) and reads ``joint_states``; everything else is ``identify_run.IdentifyRun``. It
stops itself when the run is over (``report`` then holds the result), on ``timeout`` without
states or without a subscriber, and on SIGINT/SIGTERM; on every way out its last command is
zero torque, published reliably and waited for (``run_node`` keeps the context alive for it).
"""

from __future__ import annotations

import time

from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from delay_rl_ros.core.identification.delay_identification import IdentifierConfig
from delay_rl_ros.core.identification.identify_run import IdentifyPlan, IdentifyRun
from delay_rl_ros.nodes.common import DelayRlNode, sensor_qos


class IdentifyNode(DelayRlNode):
    """One identification run on the arm (module docstring)."""

    def __init__(self, plan: IdentifyPlan, config: IdentifierConfig, timeout: float,
                 **kwargs) -> None:
        super().__init__("delay_identify", **kwargs)
        self.run = IdentifyRun(plan, config)
        self.timeout = timeout
        self.report: dict | None = None
        self._pub = self.create_publisher(Float64MultiArray, "effort_controller/commands", 10)
        zero = [0.0] * len(plan.joint_names)
        self.commands_torque(lambda: self._send(zero), [self._pub])
        self._start = time.monotonic()
        self._first: float | None = None
        self.create_subscription(JointState, "joint_states", self._on_state, sensor_qos(1000))
        self.create_timer(0.01, self._check, clock=self.steady_clock)

    def _send(self, torque) -> None:
        self._pub.publish(Float64MultiArray(data=[float(v) for v in torque]))

    def _on_state(self, msg: JointState) -> None:
        s = msg.header.stamp
        if self._first is None:
            self._first = time.monotonic()
        torque = self.run.state(s.sec + s.nanosec * 1e-9, msg.name, msg.position,
                                msg.velocity, msg.effort,
                                may_send=self._pub.get_subscription_count() > 0)
        if torque is not None:
            self._send(torque)
        if self.run.done:
            self.request_stop(None)

    def _check(self) -> None:
        waited = time.monotonic() - self._start
        if self._first is None and waited > self.timeout:
            self.fail(f"no joint_states within --timeout {self.timeout} s", 2)
        elif (self.run.sent == 0 and self._first is not None
              and time.monotonic() - self._first > self.timeout):
            self.fail(f"nothing subscribes to {self._pub.topic_name} within --timeout "
                      f"{self.timeout} s", 2)

    def close(self) -> None:
        """Zero torque (waited for: the base), then the report."""
        super().close()
        self.report = self.run.summary()
