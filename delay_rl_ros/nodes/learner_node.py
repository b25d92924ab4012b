"""learner_node: dSARSA(λ) (or SARSA(λ), dQ(λ), dQ(0), augmented SARSA(λ)) on the live arm.

Subscribes ``joint_states`` (sensor_msgs/JointState, stamped at measurement),
``actuation_echo`` (sensor_msgs/TimeReference: stamp = effect instant, time_ref = command stamp)
and ``estop`` (std_msgs/Bool: true latches zero torque until re-armed); publishes ``command``
(sensor_msgs/JointState, effort, stamp = observation stamp), optionally
``effort_controller/commands`` (std_msgs/Float64MultiArray, for ros2_control),
``learner/control_delay``, ``learner/episode_return``, ``learner/episode_goal_steps``
(std_msgs/Float64), ``learner/effective_action`` (sensor_msgs/JointState: stamp = step start
t_k, effort = â_k), with ``delay_source: identify`` ``learner/identified_effect``
(sensor_msgs/TimeReference), ``learner/journal`` (std_msgs/Int64MultiArray: every call of the
learner loop with its clock readings, so that a bag replays bit for bit; core/live/journal.py) and
``/diagnostics``. Service ``~/arm`` (std_srvs/SetBool) disarms and re-arms. Between episodes it
calls the simulator's ``reset`` service (std_srvs/Trigger).

Everything between a message and a command is ``core.live.learner_loop.LearnerLoop``; this node
only adapts messages, timers and services to it and publishes its outbox.

Zero torque (docs/REAL_ARM.md): commanded at each episode's end, when no state came for
``state_timeout``, on disarm, e-stop, a position or speed limit, and on the way out — SIGINT,
SIGTERM or an uncaught error (published reliably and waited for, ``run_node`` keeps the context
alive for it). Against SIGKILL only a hardware watchdog helps.
"""

from __future__ import annotations

import time
from array import array
from pathlib import Path

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.clock import JumpThreshold, TimeJump
from rclpy.duration import Duration
from sensor_msgs.msg import JointState, TimeReference
from std_msgs.msg import Bool, Float64, Float64MultiArray, Int64MultiArray
from std_srvs.srv import SetBool, Trigger

from delay_rl_ros.core.identification.delay_identification import warm_up as warm_up_identification
from delay_rl_ros.core.live import journal
from delay_rl_ros.core.live.checkpoint import (
    BackgroundSaver,
    checkpoint_state,
    describe_arm,
    resume_learner,
    save_checkpoint,
)
from delay_rl_ros.core.live.learner_loop import ZERO_TORQUE_FRAME, LoopIO
from delay_rl_ros.core.live.learner_parameters import (
    LEARNER_PARAMETERS,
    LIVE_LEARNER_PARAMETERS,
    LearnerParameters,
    build_loop,
    warm_up,
)
from delay_rl_ros.graph import COMMAND_HISTORY
from delay_rl_ros.nodes.common import (
    ZERO_TORQUE_ACK_S,
    DelayRlNode,
    apply_realtime,
    drain,
    parse_cpu_list,
    run_node,
    sensor_qos,
)

NS = 1_000_000_000


def _time(ns: int) -> Time:
    sec, nanosec = divmod(int(ns), NS)
    return Time(sec=sec, nanosec=nanosec)


class LearnerNode(DelayRlNode):
    """Learns to control the arm under control delay; see the module docstring for topics."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__("learner_node", **node_kwargs)  # kwargs: context, overrides (bench)
        # one typed, validated set (a bad one: one line, exit 2); an arm_description supplies
        # the joints, grid and goal, so everything below reads them from here
        p = LearnerParameters.from_dict(self.declare(LEARNER_PARAMETERS, LIVE_LEARNER_PARAMETERS))
        self._init_learner(p)
        self._make_publishers(p)
        self.start_diagnostics("learner", p["diagnostics_period"])
        self._make_subscriptions(p)
        self._make_timers(p)
        # the executor's thread, which serves every observation (run_node spins in this one)
        self.realtime = apply_realtime(self, "observation", p["thread_priority"],
                                       p["cpu_affinity"], p["lock_memory"])
        agent, config = self.learner.agent, self.learner.config
        self.get_logger().info(
            f"{agent.method.name} alpha={agent.alpha} gamma={agent.gamma} epsilon={agent.epsilon} "
            f"h={config.h}s delay_source={config.delay_source} "
            f"episode={config.episode_steps} steps train={config.train}")

    def _init_learner(self, p: LearnerParameters) -> None:
        """The loop and its learner (as learn-from-bag builds them), checked settings, the
        checkpoint loaded, the reusable command messages."""
        self._clock = self.get_clock()
        # the same construction as learn-from-bag: build_loop
        self.loop = build_loop(p, LoopIO(node_clock_ns=lambda: self._clock.now().nanoseconds,
                                         send=self._send))
        learner = self.loop.learner
        warm_up(p)  # load the jitted kernels now, not at the first observation
        if learner.identifier is not None:
            warm_up_identification()
        if p["qos_depth"] < 1:
            raise ValueError(f"qos_depth must be >= 1, got {p['qos_depth']}")
        if not 0 <= p["thread_priority"] <= 99:
            raise ValueError(f"thread_priority must be in [0, 99], got {p['thread_priority']}")
        parse_cpu_list(p["cpu_affinity"])
        self.joint_names = list(p["joint_names"])
        self.learner = learner
        self.checkpoint = Path(p["checkpoint"]).expanduser() if p["checkpoint"] else None
        if self.checkpoint is not None and self.checkpoint.exists():
            self._load_checkpoint(self.checkpoint)
        self._grid_efforts = [array("d", row) for row in learner.grid.tolist()]
        self._zero = array("d", [0.0] * len(self.joint_names))
        self._command_msg = JointState(name=self.joint_names)
        self._ros2_control_msg = Float64MultiArray()
        self._reported = (0, 0, 0, 0)  # drops, interrupts, reset timeouts, clock resets

    def _make_publishers(self, p: LearnerParameters) -> None:
        """Commands (and their ros2_control copy), the learner/* reports."""
        learner = self.learner
        # a deep history: a starved reliable reader (the delay node) loses no command
        self.command_pub = self.create_publisher(JointState, "command", COMMAND_HISTORY)
        self.ros2_control_pub = (self.create_publisher(Float64MultiArray,
                                                       "effort_controller/commands", 10)
                                 if p["publish_ros2_control"] else None)
        self.commands_torque(self._send_zero_torque, [self.command_pub, self.ros2_control_pub])
        self.delay_pub = self.create_publisher(Float64, "learner/control_delay", 10)
        self.return_pub = self.create_publisher(Float64, "learner/episode_return", 10)
        self.goal_steps_pub = self.create_publisher(Float64, "learner/episode_goal_steps", 10)
        self.effective_pub = self.create_publisher(JointState, "learner/effective_action", 50)
        self.journal_pub = self.create_publisher(Int64MultiArray, "learner/journal", 100)
        self.identified_pub = (self.create_publisher(TimeReference, "learner/identified_effect",
                                                     50)
                               if learner.identifier is not None else None)

    def _make_subscriptions(self, p: LearnerParameters) -> None:
        """Joint states, actuation echoes, the e-stop, the ~/arm service and the reset client."""
        self._state_sub = self.create_subscription(JointState, "joint_states",
                                                   self._on_joint_states,
                                                   sensor_qos(p["qos_depth"]))
        self._echo_sub = self.create_subscription(TimeReference, "actuation_echo",
                                                  self._on_echoes, p["qos_depth"])
        self.create_subscription(Bool, "estop", self._on_estop, 10)
        self.create_service(SetBool, "~/arm", self._on_arm)
        self.reset_client = (self.create_client(Trigger, p["reset_service"])
                             if p["reset_service"] else None)
        self._reset_future = None

    def _make_timers(self, p: LearnerParameters) -> None:
        """The steady tick, the clock-jump callback and the periodic checkpoint save."""
        learner = self.learner
        self.create_timer(min(0.05, self.loop.config.state_timeout / 4), self._tick,
                          clock=self.steady_clock)
        # a /clock that jumps back (a restarted sim): the stamps begin a new time line
        self._jump_handle = self._clock.create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(
                nanoseconds=-round(learner.config.h * NS)), on_clock_change=False),
            post_callback=self._on_clock_jump)
        self._saver = BackgroundSaver()
        self._snapshot_weights: np.ndarray | None = None
        if self.checkpoint is not None and p["checkpoint_period"] > 0 and learner.config.train:
            # touched once here, while idle: a later snapshot is a plain copy (~10 ms)
            self._snapshot_weights = learner.agent.q.weights.copy()
            self.create_timer(p["checkpoint_period"], self._save_checkpoint_in_background,
                              clock=self.steady_clock)

    # ------------------------------------------------------------------ inputs
    def on_parameters_changed(self, changes: dict) -> None:
        """α, ε, train set at run time (checked by declare_parameters): from the next step."""
        self.loop.set_parameters(changes)
        self._publish_outbox()

    def _on_joint_states(self, msg: JointState) -> None:
        """Subscription callback: this observation, then what is already queued behind it."""
        self._on_joint_state(msg)
        drain((self._state_sub, self._on_joint_state), (self._echo_sub, self._on_echo))

    def _on_echoes(self, msg: TimeReference) -> None:
        self._on_echo(msg)
        drain((self._state_sub, self._on_joint_state), (self._echo_sub, self._on_echo))

    def _on_joint_state(self, msg: JointState) -> None:
        s = msg.header.stamp
        self.loop.state(s.sec * NS + s.nanosec, msg.name, msg.position, msg.velocity,
                        msg.effort)
        self._publish_outbox()

    def _on_echo(self, msg: TimeReference) -> None:
        ref, eff = msg.time_ref, msg.header.stamp
        self.loop.echo(ref.sec * NS + ref.nanosec, eff.sec * NS + eff.nanosec)
        self._publish_outbox()

    def _on_clock_jump(self, jump: TimeJump) -> None:
        if jump.delta.nanoseconds < 0:
            self.loop.clock_jumped(jump.delta.nanoseconds)
            self._publish_outbox()

    def _on_estop(self, msg: Bool) -> None:
        if msg.data:
            self.loop.arm(False, "estop")
            self._publish_outbox()

    def _on_arm(self, request: SetBool.Request, response: SetBool.Response):
        self.loop.arm(bool(request.data))
        self._publish_outbox()
        response.success = self.loop.armed == bool(request.data)
        response.message = "armed" if self.loop.armed else f"disarmed ({self.loop.disarm_reason})"
        return response

    def _tick(self) -> None:
        self.loop.tick()
        self._publish_outbox()

    # ------------------------------------------------------------------ outputs
    def _send(self, stamp_ns: int, action_index: int, limited=None) -> None:
        """The command of the observation stamped ``stamp_ns``: grid action ``action_index``
        (``limited``: the torque the slew limit lets through instead)."""
        self._publish_effort(_time(stamp_ns), self._grid_efforts[action_index] if limited is None
                             else array("d", limited))

    def _publish_effort(self, stamp: Time, effort: array) -> None:
        self._command_msg.header.stamp = stamp
        self._command_msg.effort = effort
        self.command_pub.publish(self._command_msg)
        if self.ros2_control_pub is not None:
            self._ros2_control_msg.data = effort
            self.ros2_control_pub.publish(self._ros2_control_msg)

    def _send_zero_torque(self) -> None:
        """Zero torque now, stamped with the node clock; ``frame_id`` ``ZERO_TORQUE_FRAME``: it
        answers no observation (the base's ``zero_torque`` and ``close`` call it)."""
        self._command_msg.header.frame_id = ZERO_TORQUE_FRAME
        self._publish_effort(self._clock.now().to_msg(), self._zero)
        self._command_msg.header.frame_id = ""

    def _publish_outbox(self) -> None:
        out, loop = self.loop.out, self.loop
        if out.zero_torque:
            self.zero_torque()
        log = self.get_logger()
        for reason in out.drops:
            self.drops.drop(reason)
        for text in out.warnings:
            log.warning(text, throttle_duration_sec=2.0)
        for text in out.errors:
            log.error(text)
        for text in out.infos:
            log.info(text)
        for stamp_ns, effort in out.identified:
            m = TimeReference(source="identified")
            m.header.stamp, m.time_ref = _time(effort), _time(stamp_ns)
            self.identified_pub.publish(m)
        for stamp_ns, effective in out.effective:
            m = JointState(name=self.joint_names, effort=[float(v) for v in effective])
            m.header.stamp = _time(stamp_ns)
            self.effective_pub.publish(m)
        if out.delay is not None:
            self.delay_pub.publish(Float64(data=out.delay))
        for episode, ret, goal in out.episodes:
            self.return_pub.publish(Float64(data=ret))
            self.goal_steps_pub.publish(Float64(data=float(goal)))
            log.info(f"episode {episode} return {ret:.1f} goal steps {goal} delay "
                     f"{loop.learner.delay_estimate * 1e3:.1f} ms")
        data = loop.journal.take()
        if data is not None:
            self.journal_pub.publish(Int64MultiArray(data=data))
        if out.errors:
            self.publish_diagnostics()  # ERROR is news: on /diagnostics now, not in ≤ 1 s
        if self._reset_future is not None and not loop.waiting_reset:  # given up
            self.reset_client.remove_pending_request(self._reset_future)
            self._reset_future = None
        reset = out.reset
        out.clear()  # before the reset call: what it adds is published once, not again
        if reset:
            self._call_reset()

    def _call_reset(self) -> None:
        """Start the reset call; with no server ready the episode goes on without reset (the
        outbox was cleared first, so publishing that news cannot ask for a reset again)."""
        if self.reset_client is None or not self.reset_client.service_is_ready():
            self.loop.reset_result(journal.RESET_UNAVAILABLE)
            self._publish_outbox()
            return
        future = self._reset_future = self.reset_client.call_async(Trigger.Request())
        future.add_done_callback(self._reset_done)

    def _reset_done(self, future) -> None:
        if future is not self._reset_future:
            return
        self._reset_future = None
        result = future.result()
        self.loop.reset_result(journal.RESET_DONE if result is not None and result.success
                               else journal.RESET_FAILED)
        self._publish_outbox()

    # ------------------------------------------------------------------ diagnostics
    @property
    def observations(self) -> int:
        return self.loop.observations

    @property
    def compute_times(self) -> list[float]:
        return self.loop.compute_times

    def _seconds_since_state(self) -> float:
        last = self.loop.last_state_wall
        return float("nan") if last is None else time.monotonic() - last

    def diagnostic_status(self):
        learner = self.learner
        values = {**self.loop.counters(), "dropped_inputs": self.drops.total,
                  "callback_errors": self.callback_errors,
                  "seconds_since_state": self._seconds_since_state()}
        losses = {"inputs dropped": self.drops.total, "commands lost": learner.lost_commands}
        return values, losses, *self._health()

    def _health(self) -> tuple[bytes, str]:
        """ERROR: disarmed, or no state for ``state_timeout``; WARN: no state yet, or inputs
        dropped, an episode interrupted or a reset given up since the last report; else OK."""
        loop, silent = self.loop, self._seconds_since_state()
        counts = (self.drops.total, self.learner.interrupted_episodes, loop.reset_timeouts,
                  loop.clock_resets)
        news = [n - o for n, o in zip(counts, self._reported, strict=True)]
        self._reported = counts
        if not loop.armed:
            return DiagnosticStatus.ERROR, f"disarmed ({loop.disarm_reason}): zero torque"
        if silent > loop.config.state_timeout:
            return DiagnosticStatus.ERROR, f"no joint_states for {silent:.1f} s"
        if silent != silent:
            return DiagnosticStatus.WARN, "waiting for joint_states"
        if any(news):
            parts = [f"{n} {what}" for n, what in zip(news, (
                "inputs dropped", "episodes interrupted", "resets given up", "clock resets"),
                strict=True) if n]
            return DiagnosticStatus.WARN, ", ".join(parts) + " in the last period"
        return DiagnosticStatus.OK, "learning" if self.learner.config.train else "greedy"

    # ------------------------------------------------------------------ checkpoints, close
    def save_checkpoint(self) -> None:
        """Weights, counters and RNG state, written atomically (temp file + rename), now."""
        if self.checkpoint is not None:
            self._saver.wait()
            save_checkpoint(self.checkpoint, checkpoint_state(self.learner))

    def _save_checkpoint_in_background(self) -> None:
        """Periodic checkpoint: a snapshot here, the write on the saver's thread."""
        if self._saver.error is not None:
            self.get_logger().warning(f"checkpoint {self.checkpoint} not written: "
                                      f"{self._saver.error}", throttle_duration_sec=60.0)
        if not self._saver.busy:  # else the snapshot buffer is still being written
            self._saver.submit(self.checkpoint,
                               checkpoint_state(self.learner, self._snapshot_weights))

    def _load_checkpoint(self, path: Path) -> None:
        resume_learner(self.learner, path)
        self.learner.update_count = self.learner.agent.updates
        arm = describe_arm(self.learner.arm)
        self.get_logger().info(f"resumed from {path}: {self.learner.agent.updates} updates, "
                               f"episode {self.learner.episode}{'; ' + arm if arm else ''}")

    def close(self) -> None:
        """Zero torque first (the base, waited for), the journal's tail, then the checkpoint."""
        try:
            super().close()  # zero torque first, waited for
            data = self.loop.journal.take()
            if data is not None:
                self.journal_pub.publish(Int64MultiArray(data=data))
                self.journal_pub.wait_for_all_acked(Duration(seconds=ZERO_TORQUE_ACK_S))
        finally:
            self._jump_handle.unregister()
            if self.checkpoint is not None and self.learner.config.train:  # greedy: input
                self.save_checkpoint()


def main(args: list[str] | None = None) -> int:
    return run_node(LearnerNode, args, description=__doc__)


if __name__ == "__main__":
    raise SystemExit(main())
