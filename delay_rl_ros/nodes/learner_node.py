"""learner_node: dSARSA(λ) (or SARSA(λ), dQ(λ), dQ(0), augmented SARSA(λ)) on the live arm.

Subscribes ``joint_states`` (sensor_msgs/JointState, stamped at measurement) and
``actuation_echo`` (sensor_msgs/TimeReference: stamp = effect instant, time_ref = command stamp);
publishes ``command`` (sensor_msgs/JointState, effort, stamp = observation stamp), optionally
``effort_controller/commands`` (std_msgs/Float64MultiArray, for ros2_control),
``learner/control_delay`` and ``learner/episode_return`` (std_msgs/Float64),
``learner/effective_action`` (sensor_msgs/JointState: stamp = step start t_k, effort = â_k, the
mean torque the plant applied during the step) and
``/diagnostics``. Between episodes it calls the simulator's ``reset`` service (std_srvs/Trigger).
All timing and learning logic is in ``delay_rl_ros.core.live_learner``; this node only adapts.
"""

from __future__ import annotations

import math
import time
from array import array
from collections import deque
from pathlib import Path

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState, TimeReference
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

from delay_rl_ros.core.checkpoint import BackgroundSaver, load_checkpoint, save_checkpoint
from delay_rl_ros.core.learner_parameters import LEARNER_PARAMETERS, build_learner, warm_up
from delay_rl_ros.core.live_learner import to_ns
from delay_rl_ros.nodes.common import (
    DropCounter,
    drain,
    run_node,
    sensor_qos,
    stamp_to_seconds,
)


class LearnerNode(Node):
    """Learns to control the arm under control delay; see the module docstring for topics."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__("learner_node", **node_kwargs)  # kwargs: context, overrides (bench)
        p = self._declare_parameters()
        self.learner = build_learner(p)  # the same construction as learn-from-bag
        warm_up(p)  # load the jitted kernels now, not at the first observation
        if p["qos_depth"] < 1:
            raise ValueError(f"qos_depth must be >= 1, got {p['qos_depth']}")
        self.joint_names = list(p["joint_names"])
        agent, config = self.learner.agent, self.learner.config
        self.period = config.h
        self.checkpoint = Path(p["checkpoint"]).expanduser() if p["checkpoint"] else None
        if self.checkpoint is not None and self.checkpoint.exists():
            self._load_checkpoint(self.checkpoint)
        self.drops = DropCounter(self)
        self.observations = 0
        self.received = 0
        self.missed_observations = 0
        self._last_stamp: float | None = None
        self.compute_times: list[float] = []
        self.waiting_reset = False
        self._clock = self.get_clock()
        self._step_stamps: deque[tuple[int, Time]] = deque(maxlen=4096)  # bounded: train=false
        self._seen_names: list[str] = []
        self._seen_order = (0, 1)
        self._grid_efforts = [array("d", row) for row in self.learner.grid.tolist()]
        self._command_msg = JointState(name=self.joint_names)
        self._ros2_control_msg = Float64MultiArray()

        self.command_pub = self.create_publisher(JointState, "command", 10)
        self.ros2_control_pub = (self.create_publisher(Float64MultiArray,
                                                       "effort_controller/commands", 10)
                                 if p["publish_ros2_control"] else None)
        self.delay_pub = self.create_publisher(Float64, "learner/control_delay", 10)
        self.return_pub = self.create_publisher(Float64, "learner/episode_return", 10)
        self.effective_pub = self.create_publisher(JointState, "learner/effective_action", 50)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._state_sub = self.create_subscription(JointState, "joint_states",
                                                   self._on_joint_states,
                                                   sensor_qos(p["qos_depth"]))
        self._echo_sub = self.create_subscription(TimeReference, "actuation_echo",
                                                  self._on_echoes, p["qos_depth"])
        self.reset_client = (self.create_client(Trigger, p["reset_service"])
                             if p["reset_service"] else None)
        self.create_timer(1.0, self._publish_diagnostics)
        self._saver = BackgroundSaver()
        self._snapshot_weights: np.ndarray | None = None
        if self.checkpoint is not None and p["checkpoint_period"] > 0:
            # touched once here, while idle: a later snapshot is a plain copy (~10 ms)
            self._snapshot_weights = agent.q.weights.copy()
            # wall time: a sim-time timer made before /clock starts would fire at its first jump
            self.create_timer(p["checkpoint_period"], self._save_checkpoint_in_background,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f"{agent.method.name} alpha={agent.alpha} gamma={agent.gamma} epsilon={agent.epsilon} "
            f"h={config.h}s delay_source={config.delay_source} "
            f"episode={config.episode_steps} steps train={config.train}")

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> dict:
        values = {}
        for name, (default, doc) in LEARNER_PARAMETERS.items():
            self.declare_parameter(name, default, ParameterDescriptor(description=doc))
            values[name] = self.get_parameter(name).value
        return values

    # ------------------------------------------------------------------ callbacks
    def _on_joint_states(self, msg: JointState) -> None:
        """Subscription callback: this observation, then what is already queued behind it."""
        self._on_joint_state(msg)
        self._drain()

    def _on_echoes(self, msg: TimeReference) -> None:
        self._on_echo(msg)
        self._drain()

    def _drain(self) -> None:
        drain((self._state_sub, self._on_joint_state), (self._echo_sub, self._on_echo))

    def _on_joint_state(self, msg: JointState) -> None:
        # The observation→command path: as little distinct code as possible, because on a
        # machine whose caches go cold between observations every extra library call costs
        # tens of µs (README "Benchmarks"). The clock is read after the command is out.
        wall0 = time.perf_counter()
        self.received += 1
        stamp = stamp_to_seconds(msg.header.stamp)
        if self._last_stamp is not None and stamp - self._last_stamp > 1.5 * self.period:
            self.missed_observations += round((stamp - self._last_stamp) / self.period) - 1
        self._last_stamp = stamp
        if self.waiting_reset:
            return
        x = self._state_of(msg)
        if x is None:
            return
        try:
            decision = self.learner.observe(stamp, x)
        except ValueError as exc:
            self.drops.drop(str(exc))
            return
        # the exact stamp (float seconds of ~1.8e9 s resolve only ~0.24 µs) for the step's
        # effective action, so it joins joint_states on equal stamps
        self._step_stamps.append((to_ns(stamp), msg.header.stamp))
        if decision.episode_over:  # s_T only bootstraps the last update: nothing is sent
            self._end_episode(self._clock.now().nanoseconds * 1e-9)
            return
        self._publish_command(msg.header.stamp, decision.action_index)
        compute = time.perf_counter() - wall0
        sent = self._clock.now().nanoseconds * 1e-9
        self.learner.command_sent(stamp, sent - compute, sent)
        self.compute_times.append(compute)
        if len(self.compute_times) > 1000:
            del self.compute_times[:500]
        self.observations += 1
        self._after_updates(self.learner.process(sent))

    def _on_echo(self, msg: TimeReference) -> None:
        self.learner.echo(stamp_to_seconds(msg.time_ref), stamp_to_seconds(msg.header.stamp))

    def _state_of(self, msg: JointState) -> tuple[float, float, float, float] | None:
        """(φ1, φ2, φ̇1, φ̇2) in ``joint_names`` order, or None (dropped, counted, warned)."""
        position, velocity = msg.position, msg.velocity
        if len(position) != 2 or len(velocity) != 2:
            self.drops.drop(f"joint_states needs 2 positions and 2 velocities, got "
                            f"{len(position)} and {len(velocity)}")
            return None
        i, j = 0, 1
        if msg.name:
            if msg.name != self._seen_names:  # the order is looked up once per name list
                try:
                    order = [list(msg.name).index(n) for n in self.joint_names]
                except ValueError:
                    self.drops.drop(f"joint_states names {list(msg.name)} do not contain "
                                    f"{self.joint_names}")
                    return None
                self._seen_names, self._seen_order = list(msg.name), tuple(order)
            i, j = self._seen_order
        x = (position[i], position[j], velocity[i], velocity[j])
        if not all(map(math.isfinite, x)):
            self.drops.drop("joint_states contains NaN or inf")
            return None
        return x

    def _publish_command(self, stamp, action_index: int) -> None:
        """Send grid action ``action_index``; the messages and effort arrays are built once."""
        effort = self._grid_efforts[action_index]
        self._command_msg.header.stamp = stamp
        self._command_msg.effort = effort
        self.command_pub.publish(self._command_msg)
        if self.ros2_control_pub is not None:
            self._ros2_control_msg.data = effort
            self.ros2_control_pub.publish(self._ros2_control_msg)

    def _exact_stamp(self, stamp: float) -> Time:
        """The header stamp of the observation at ``stamp``; older entries are dropped."""
        key, queue = to_ns(stamp), self._step_stamps
        while queue and queue[0][0] < key:
            queue.popleft()
        if queue and queue[0][0] == key:
            return queue.popleft()[1]
        sec, nanosec = divmod(key, 1_000_000_000)
        return Time(sec=sec, nanosec=nanosec)

    def _after_updates(self, steps) -> None:
        for s in steps:
            stamp = self._exact_stamp(s.stamp)
            if s.effective is not None:
                msg = JointState()
                msg.header.stamp = stamp
                msg.name = self.joint_names
                msg.effort = [float(v) for v in s.effective]
                self.effective_pub.publish(msg)
        est = self.learner.delay_estimate
        if np.isfinite(est):
            self.delay_pub.publish(Float64(data=float(est)))

    def _end_episode(self, now: float) -> None:
        ret = self.learner.episode_return
        self._after_updates(self.learner.finish_episode(now))
        self.return_pub.publish(Float64(data=float(ret)))
        self.get_logger().info(f"episode {self.learner.episode} return {ret:.1f} "
                               f"delay {self.learner.delay_estimate * 1e3:.1f} ms")
        if self.reset_client is None:
            return
        if not self.reset_client.service_is_ready():
            self.drops.drop("reset service not available; continuing without reset")
            return
        self.waiting_reset = True
        self.reset_client.call_async(Trigger.Request()).add_done_callback(self._reset_done)

    def _reset_done(self, future) -> None:
        self.waiting_reset = False
        result = future.result()
        if result is None or not result.success:
            self.drops.drop(f"reset failed: {getattr(result, 'message', 'no response')}")

    def _publish_diagnostics(self) -> None:
        ct = np.array(self.compute_times) * 1e6 if self.compute_times else np.zeros(1)
        values = {
            "received": self.received, "observations": self.observations,
            "missed_observations": self.missed_observations,
            "updates": self.learner.update_count,
            "episodes": self.learner.episode, "dropped_inputs": self.drops.total,
            "lost_commands": self.learner.lost_commands,
            "queue_depth": self.learner.queue_depth,
            "control_delay_s": self.learner.delay_estimate,
            "tau_estimate": self.learner.delay_estimate / self.learner.config.h,
            "compute_time_us_p50": float(np.median(ct)),
            "compute_time_us_p99": float(np.percentile(ct, 99)),
        }
        status = DiagnosticStatus(level=DiagnosticStatus.OK, name=self.get_fully_qualified_name(),
                                  message="learning" if self.learner.config.train else "greedy",
                                  hardware_id="delay_rl_ros")
        status.values = [KeyValue(key=k, value=f"{v}") for k, v in values.items()]
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(arr)

    # ------------------------------------------------------------------ checkpoints
    def _state(self, weights_out: np.ndarray | None = None) -> dict:
        return (self.learner.agent.state_dict(weights_out)
                | {"episode": self.learner.episode})

    def save_checkpoint(self) -> None:
        """Weights, counters and RNG state, written atomically (temp file + rename), now."""
        if self.checkpoint is not None:
            self._saver.wait()
            save_checkpoint(self.checkpoint, self._state())

    def _save_checkpoint_in_background(self) -> None:
        """Periodic checkpoint: a snapshot here, the write on the saver's thread."""
        if self._saver.error is not None:
            self.get_logger().warning(f"checkpoint {self.checkpoint} not written: "
                                      f"{self._saver.error}", throttle_duration_sec=60.0)
        if not self._saver.busy:  # else the snapshot buffer is still being written
            self._saver.submit(self.checkpoint, self._state(self._snapshot_weights))

    def _load_checkpoint(self, path: Path) -> None:
        state = load_checkpoint(path)
        self.learner.agent.load_state_dict(state)
        self.learner.episode = int(state.get("episode", 0))
        self.get_logger().info(f"resumed from {path}: {self.learner.agent.updates} updates, "
                               f"episode {self.learner.episode}")

    def close(self) -> None:
        if self.checkpoint is not None:
            self.save_checkpoint()


def main(args: list[str] | None = None) -> int:
    return run_node(LearnerNode, args, description=__doc__)


if __name__ == "__main__":
    raise SystemExit(main())
