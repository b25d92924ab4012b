"""learner_node: dSARSA(λ) (or SARSA(λ), dQ(λ), dQ(0), augmented SARSA(λ)) on the live arm.

Subscribes ``joint_states`` (sensor_msgs/JointState, stamped at measurement) and
``actuation_echo`` (sensor_msgs/TimeReference: stamp = effect instant, time_ref = command stamp);
publishes ``command`` (sensor_msgs/JointState, effort, stamp = observation stamp), optionally
``effort_controller/commands`` (std_msgs/Float64MultiArray, for ros2_control),
``learner/control_delay``, ``learner/episode_return`` and ``learner/episode_goal_steps``
(std_msgs/Float64; goal steps: per episode, the steps in the eq. (14) goal region, > 0: the
goal was reached),
``learner/effective_action`` (sensor_msgs/JointState: stamp = step start t_k, effort = â_k, the
mean torque the plant applied during the step), with ``delay_source: identify``
``learner/identified_effect`` (sensor_msgs/TimeReference per identified command: stamp = effect
instant, time_ref = command stamp) and ``/diagnostics``. It acts every ``control_period``
whatever the ``joint_states`` rate (``core.control_sampler``: the first state at or after each
control instant; a gap longer than h is a missed step, no update across it). Between episodes
it calls the simulator's ``reset`` service (std_srvs/Trigger).
All timing and learning logic is in ``delay_rl_ros.core.live_learner``; this node only adapts.

Faults (``delay_rl_ros.core.input_checks``): implausible stamps, malformed states and echoes are
dropped and counted; a gap of more than ``gap_tolerance`` periods ends the episode as
interrupted; a node clock jumping back (a restarted simulator's /clock) resets the timing state
with a warning; a reset call that takes longer than ``reset_timeout`` is given up (a new episode
begins without it, counted); no joint state for ``state_timeout`` (wall) is warned about and
puts ``/diagnostics`` to ERROR.

A little over the project's ~500 lines: the node adapts one ROS-free learner, but the live
path has to handle every fault of a real arm here (input checks, clock jumps, gaps, reset
timeouts, the watchdog, run-time parameters, identification, checkpoints); the science stays in
``core/`` (live_learner, input_checks, control_sampler, delay_identification).
"""

from __future__ import annotations

import math
import time
from array import array
from collections import deque
from pathlib import Path

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.clock import Clock, ClockType, JumpThreshold, TimeJump
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import JointState, TimeReference
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

from delay_rl_ros.core.checkpoint import (
    BackgroundSaver,
    checkpoint_state,
    resume_learner,
    save_checkpoint,
)
from delay_rl_ros.core.control_sampler import ControlSampler
from delay_rl_ros.core.delay_identification import warm_up as warm_up_identification
from delay_rl_ros.core.input_checks import (
    RESTART,
    InputError,
    JointStateReader,
    StampGate,
    check_echo,
)
from delay_rl_ros.core.learner_parameters import (
    LEARNER_PARAMETERS,
    LIVE_LEARNER_PARAMETERS,
    apply_live_parameters,
    build_learner,
    warm_up,
)
from delay_rl_ros.core.live_learner import to_ns
from delay_rl_ros.nodes.common import (
    Diagnostics,
    DropCounter,
    apply_realtime,
    declare_parameters,
    drain,
    parse_cpu_list,
    run_node,
    sensor_qos,
    stamp_to_seconds,
)


def _seconds_to_time(t: float) -> Time:
    sec, nanosec = divmod(to_ns(t), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


class LearnerNode(Node):
    """Learns to control the arm under control delay; see the module docstring for topics."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__("learner_node", **node_kwargs)  # kwargs: context, overrides (bench)
        p = declare_parameters(self, LEARNER_PARAMETERS, LIVE_LEARNER_PARAMETERS,
                               self._on_parameters_changed)
        self.learner = build_learner(p)  # the same construction as learn-from-bag
        warm_up(p)  # load the jitted kernels now, not at the first observation
        if self.learner.identifier is not None:
            warm_up_identification()
        if p["qos_depth"] < 1:
            raise ValueError(f"qos_depth must be >= 1, got {p['qos_depth']}")
        if not 0 <= p["thread_priority"] <= 99:
            raise ValueError(f"thread_priority must be in [0, 99], got {p['thread_priority']}")
        parse_cpu_list(p["cpu_affinity"])
        self.joint_names = list(p["joint_names"])
        agent, config = self.learner.agent, self.learner.config
        self.period = config.h
        self.checkpoint = Path(p["checkpoint"]).expanduser() if p["checkpoint"] else None
        if self.checkpoint is not None and self.checkpoint.exists():
            self._load_checkpoint(self.checkpoint)
        self.drops = DropCounter(self)
        self.observations = 0
        self.received = 0
        self.stamps = StampGate(config.h, config.gap_tolerance, p["stamp_tolerance"])
        self.states = JointStateReader(self.joint_names)
        # its own control period whatever the joint_states rate (core/control_sampler.py)
        self._sampler = ControlSampler(to_ns(config.h))
        self.state_timeout = _positive("state_timeout", p["state_timeout"])
        self._silence_reported = False  # the watchdog published this silence's ERROR
        self.reset_timeout = _positive("reset_timeout", p["reset_timeout"])
        self.reset_timeouts = 0
        self.clock_resets = 0
        self._reset_future = None
        self._reset_deadline = math.inf
        self._clock_seen = 0.0  # node clock after the last command sent (s)
        self._last_state_wall: float | None = None  # monotonic time of the last accepted state
        self._reported = (0, 0, 0, 0)  # drops, interrupts, reset timeouts, clock resets
        self.compute_times: list[float] = []
        self.waiting_reset = False
        self._clock = self.get_clock()
        self._step_stamps: deque[tuple[int, Time]] = deque(maxlen=4096)  # bounded: train=false
        self._grid_efforts = [array("d", row) for row in self.learner.grid.tolist()]
        self._command_msg = JointState(name=self.joint_names)
        self._ros2_control_msg = Float64MultiArray()

        self.command_pub = self.create_publisher(JointState, "command", 10)
        self.ros2_control_pub = (self.create_publisher(Float64MultiArray,
                                                       "effort_controller/commands", 10)
                                 if p["publish_ros2_control"] else None)
        self.delay_pub = self.create_publisher(Float64, "learner/control_delay", 10)
        self.return_pub = self.create_publisher(Float64, "learner/episode_return", 10)
        self.goal_steps_pub = self.create_publisher(Float64, "learner/episode_goal_steps", 10)
        self.effective_pub = self.create_publisher(JointState, "learner/effective_action", 50)
        # identify: each identified effect instant, shaped like an echo (stamp = effect instant,
        # time_ref = the command's stamp), for checks and bags; no node acts on it
        self.identified_pub = (self.create_publisher(TimeReference, "learner/identified_effect",
                                                     50)
                               if self.learner.identifier is not None else None)
        self.diagnostics = Diagnostics(self, "learner")
        self._state_sub = self.create_subscription(JointState, "joint_states",
                                                   self._on_joint_states,
                                                   sensor_qos(p["qos_depth"]))
        self._echo_sub = self.create_subscription(TimeReference, "actuation_echo",
                                                  self._on_echoes, p["qos_depth"])
        self.reset_client = (self.create_client(Trigger, p["reset_service"])
                             if p["reset_service"] else None)
        steady = Clock(clock_type=ClockType.STEADY_TIME)  # also while /clock has stopped
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self.create_timer(min(0.5, self.state_timeout / 2), self._watchdog, clock=steady)
        # a /clock that jumps back (a restarted sim): the stamps begin a new time line
        self._jump_handle = self._clock.create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-to_ns(self.period)),
                          on_clock_change=False), post_callback=self._on_clock_jump)
        self._saver = BackgroundSaver()
        self._snapshot_weights: np.ndarray | None = None
        if self.checkpoint is not None and p["checkpoint_period"] > 0 and config.train:
            # touched once here, while idle: a later snapshot is a plain copy (~10 ms)
            self._snapshot_weights = agent.q.weights.copy()
            # wall time: a sim-time timer made before /clock starts would fire at its first jump
            self.create_timer(p["checkpoint_period"], self._save_checkpoint_in_background,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        # the executor's thread, which serves every observation (run_node spins in this one)
        self.realtime = apply_realtime(self, "observation", p["thread_priority"],
                                       p["cpu_affinity"], p["lock_memory"])
        self.get_logger().info(
            f"{agent.method.name} alpha={agent.alpha} gamma={agent.gamma} epsilon={agent.epsilon} "
            f"h={config.h}s delay_source={config.delay_source} "
            f"episode={config.episode_steps} steps train={config.train}")

    # ------------------------------------------------------------------ parameters
    def _on_parameters_changed(self, changes: dict) -> None:
        """α, ε, train set at run time (checked by declare_parameters): from the next step."""
        apply_live_parameters(self.learner, changes)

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
        # tens of µs (docs/BENCHMARKS.md). The clock is read after the command is out.
        wall0 = time.perf_counter()
        self.received += 1
        stamp = stamp_to_seconds(msg.header.stamp)
        # plausible names, arrays and stamp first (core/input_checks.py): one bad stamp must not
        # reach the sampler, which would then take every later state for a stale one
        x = self._checked_state(msg, stamp)
        if x is None:
            return
        # the sampler sees every state, also while a reset runs: its grid has no gap there
        sample = self._sampler.offer(to_ns(stamp))
        if sample.stale:
            self.drops.drop("observation stamp not after the previous one")
            return
        if sample.missed_steps:
            self._on_gap(stamp, sample.missed_steps)
        if self.waiting_reset and not self._reset_given_up():
            return
        identify = self.learner.identifier is not None
        if not (sample.control or identify):
            return
        if identify:  # every state, whatever the rate: the identifier wants them all
            for res in self.learner.measurement(stamp, x):
                if res.effect_time is not None:
                    self._publish_identified(res.stamp, res.effect_time)
            if not sample.control:
                return
        try:
            decision = self.learner.observe(stamp, x)
        except ValueError as exc:  # the reason without its values: one counter key
            self.drops.drop("joint_states refused by the learner")
            self.get_logger().warning(f"joint_states refused: {exc}", throttle_duration_sec=2.0)
            return
        self._last_state_wall = time.monotonic()
        if decision.interrupted is not None:
            self._after_updates(decision.interrupted)
            self.get_logger().warning(
                f"no joint_states for more than gap_tolerance "
                f"({self.learner.config.gap_tolerance:g} periods) before {stamp:.3f}: episode "
                f"interrupted, no update across the gap "
                f"({self.learner.interrupted_episodes} so far)", throttle_duration_sec=2.0)
        # the exact stamp (float seconds of ~1.8e9 s resolve only ~0.24 µs) for the step's
        # effective action, so it joins joint_states on equal stamps
        self._step_stamps.append((to_ns(stamp), msg.header.stamp))
        if decision.episode_over:  # s_T only bootstraps the last update: nothing is sent
            self._end_episode(self._clock.now().nanoseconds * 1e-9)
            return
        self._publish_command(msg.header.stamp, decision.action_index)
        compute = time.perf_counter() - wall0
        sent = self._clock_seen = self._clock.now().nanoseconds * 1e-9
        self.learner.command_sent(stamp, sent - compute, sent)
        self.compute_times.append(compute)
        if len(self.compute_times) > 1000:
            del self.compute_times[:500]
        self.observations += 1
        self._after_updates(self.learner.process(sent))

    def _publish_identified(self, stamp: float, effect_time: float) -> None:
        msg = TimeReference(source="identified")
        msg.header.stamp = _seconds_to_time(effect_time)
        msg.time_ref = _seconds_to_time(stamp)
        self.identified_pub.publish(msg)

    def _on_gap(self, stamp: float, missed: int) -> None:
        """No state for longer than a control period (``ControlSampler``): the steps in it are
        lost; the episode ends as interrupted (``LiveLearner.interrupt``: the steps before the
        gap are updated, none across it) and a fresh step sequence begins."""
        self.get_logger().warning(
            f"no joint state for {missed} control step(s) before t={stamp:.6f}: no update "
            f"across the gap", throttle_duration_sec=2.0)
        if self.learner.steps:  # (the watchdog may have interrupted it during the silence)
            self._after_updates(self.learner.interrupt())  # the steps before it, none across

    def _on_echo(self, msg: TimeReference) -> None:
        command_stamp, effect = stamp_to_seconds(msg.time_ref), stamp_to_seconds(msg.header.stamp)
        try:
            check_echo(command_stamp, effect, self._recent_now(effect),
                       self.stamps.future_tolerance)
        except InputError as exc:
            self.drops.drop(str(exc))
            return
        self.learner.echo(command_stamp, effect)

    def _now(self) -> float:
        return self._clock.now().nanoseconds * 1e-9

    def _recent_now(self, stamp: float) -> float:
        """The node clock for the stamp checks: the reading taken after the last command (no
        extra clock read on the observation→command path), read afresh only when ``stamp``
        looks ahead of it."""
        if stamp > self._clock_seen + self.stamps.future_tolerance or self._clock_seen <= 0:
            self._clock_seen = self._now()
        return self._clock_seen

    def _checked_state(self, msg: JointState, stamp: float
                       ) -> tuple[float, float, float, float] | None:
        """(φ1, φ2, φ̇1, φ̇2) in ``joint_names`` order if the state and its stamp are plausible
        (``core.input_checks``), else None (dropped, counted, warned). A restarted source
        (stamps far back) ends the episode first, without an update across."""
        try:
            x = self.states.read(msg.name, msg.position, msg.velocity)
            verdict = self.stamps.check(stamp, self._recent_now(stamp))
        except InputError as exc:
            self.drops.drop(str(exc))
            return None
        if verdict == RESTART:
            self._restart_timing(f"joint_states stamps went back to {stamp:.3f}")
        return x

    @property
    def missed_observations(self) -> int:
        return self.stamps.missed

    def _restart_timing(self, why: str) -> None:
        """A new time line (restarted source, clock jumped back): interrupt the episode."""
        if self.learner.steps:  # (else the watchdog ended the episode during the silence)
            self._after_updates(self.learner.interrupt())
        self._sampler.reset()  # a new control grid on the new time line
        self._step_stamps.clear()  # the new stamps may lie before the old ones
        self.get_logger().warning(f"{why}: timing state reset, episode interrupted "
                                  f"({self.learner.interrupted_episodes} so far)")

    def _on_clock_jump(self, jump: TimeJump) -> None:
        if jump.delta.nanoseconds >= 0:
            return
        self.clock_resets += 1
        self.stamps.reset()
        self._clock_seen = 0.0
        self._restart_timing(f"the node clock jumped back {-jump.delta.nanoseconds * 1e-9:.3f} s")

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
        ret, goal = self.learner.episode_return, self.learner.episode_goal_steps
        self._after_updates(self.learner.finish_episode(now))
        self.return_pub.publish(Float64(data=float(ret)))
        self.goal_steps_pub.publish(Float64(data=float(goal)))
        self.get_logger().info(f"episode {self.learner.episode} return {ret:.1f} "
                               f"goal steps {goal} delay "
                               f"{self.learner.delay_estimate * 1e3:.1f} ms")
        if self.reset_client is None:
            return
        if self.learner.identifier is not None:
            self.learner.identifier.reset()  # the reset zeroes the torque: a fresh history
        if not self.reset_client.service_is_ready():
            self.drops.drop("reset service not available; continuing without reset")
            return
        self.waiting_reset = True
        self._reset_deadline = time.monotonic() + self.reset_timeout
        self._reset_future = self.reset_client.call_async(Trigger.Request())
        self._reset_future.add_done_callback(self._reset_done)

    def _reset_given_up(self) -> bool:
        """Whether a reset call outlived ``reset_timeout``: then it is abandoned (warned,
        counted) and the learner goes on, a new episode beginning without reset."""
        if time.monotonic() <= self._reset_deadline:
            return False
        future, self._reset_future = self._reset_future, None
        self.waiting_reset, self._reset_deadline = False, math.inf
        if future is not None:
            self.reset_client.remove_pending_request(future)
        self.reset_timeouts += 1
        self.get_logger().warning(f"reset call got no answer within reset_timeout "
                                  f"({self.reset_timeout:g} s): new episode without reset "
                                  f"({self.reset_timeouts} so far)")
        return True

    def _reset_done(self, future) -> None:
        if future is not self._reset_future:  # given up already
            return
        self.waiting_reset, self._reset_future, self._reset_deadline = False, None, math.inf
        result = future.result()
        if result is None or not result.success:
            self.drops.drop(f"reset failed: {getattr(result, 'message', 'no response')}")

    def _publish_diagnostics(self) -> None:
        ct = np.array(self.compute_times) * 1e6 if self.compute_times else np.zeros(1)
        values = {
            "received": self.received, "observations": self.observations,
            "missed_observations": self.missed_observations,
            "control_steps": self._sampler.control_steps,
            "missed_control_steps": self._sampler.missed_steps,
            "state_gaps": self._sampler.gaps,
            "updates": self.learner.agent.updates,  # continues from a checkpoint
            "episodes": self.learner.episode, "dropped_inputs": self.drops.total,
            "interrupted_episodes": self.learner.interrupted_episodes,
            "reset_timeouts": self.reset_timeouts, "clock_resets": self.clock_resets,
            "stamp_restarts": self.stamps.restarts,
            "unmatched_echoes": self.learner.unmatched_echoes,
            "callback_errors": getattr(self, "callback_errors", 0),
            "seconds_since_state": self._seconds_since_state(),
            "lost_commands": self.learner.lost_commands,
            "queue_depth": self.learner.queue_depth,
            "control_delay_s": self.learner.delay_estimate,
            "tau_estimate": self.learner.delay_estimate / self.learner.config.h,
            **self._identify_counts(),
            "compute_time_us_p50": float(np.median(ct)),
            "compute_time_us_p99": float(np.percentile(ct, 99)),
            "alpha": self.learner.agent.alpha, "epsilon": self.learner.agent.epsilon,
            "train": self.learner.config.train,
        }
        losses = {"inputs dropped": self.drops.total,
                  "commands lost": self.learner.lost_commands}
        level, message = self._health()
        self.diagnostics.publish(values, losses, level, message)

    def _identify_counts(self) -> dict:
        ident = self.learner.identifier
        if ident is None:
            return {}
        return {"identified": ident.identified, "identify_rejected": ident.rejected,
                "identify_no_torque_change": ident.unchanged}

    def _seconds_since_state(self) -> float:
        if self._last_state_wall is None:
            return math.nan
        return time.monotonic() - self._last_state_wall

    def _health(self) -> tuple[bytes, str]:
        """ERROR: no state for ``state_timeout``; WARN: no state yet, or inputs dropped, an
        episode interrupted or a reset given up since the last report; else OK."""
        silent = self._seconds_since_state()
        counts = (self.drops.total, self.learner.interrupted_episodes, self.reset_timeouts,
                  self.clock_resets)
        news = [n - o for n, o in zip(counts, self._reported, strict=True)]
        self._reported = counts
        if silent > self.state_timeout:
            return DiagnosticStatus.ERROR, f"no joint_states for {silent:.1f} s"
        if math.isnan(silent):
            return DiagnosticStatus.WARN, "waiting for joint_states"
        if any(news):
            parts = [f"{n} {what}" for n, what in zip(news, (
                "inputs dropped", "episodes interrupted", "resets given up", "clock resets"),
                strict=True) if n]
            return DiagnosticStatus.WARN, ", ".join(parts) + " in the last period"
        return DiagnosticStatus.OK, "learning" if self.learner.config.train else "greedy"

    def _watchdog(self) -> None:
        silent = self._seconds_since_state()
        if silent > self.state_timeout:
            self.get_logger().warning(f"no joint_states for {silent:.1f} s "
                                      f"(state_timeout {self.state_timeout:g} s)",
                                      throttle_duration_sec=max(2.0, self.state_timeout))
            if self.learner.steps:  # end the episode now, not when states come back
                self._after_updates(self.learner.interrupt())
            if not self._silence_reported:  # ERROR is news: on /diagnostics now, not in ≤ 1 s
                self._silence_reported = True
                self._publish_diagnostics()
        else:
            self._silence_reported = False  # states again: the next silence is news again
        if self.waiting_reset:
            self._reset_given_up()

    # ------------------------------------------------------------------ checkpoints
    def _state(self, weights_out: np.ndarray | None = None) -> dict:
        return checkpoint_state(self.learner, weights_out)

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
        resume_learner(self.learner, path)
        self.learner.update_count = self.learner.agent.updates
        self.get_logger().info(f"resumed from {path}: {self.learner.agent.updates} updates, "
                               f"episode {self.learner.episode}")

    def close(self) -> None:
        self._jump_handle.unregister()
        if self.checkpoint is not None and self.learner.config.train:  # greedy: the input
            self.save_checkpoint()


def _positive(name: str, value: float) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"parameter '{name}' must be > 0, got {value!r}")
    return float(value)


def main(args: list[str] | None = None) -> int:
    return run_node(LearnerNode, args, description=__doc__)


if __name__ == "__main__":
    raise SystemExit(main())
