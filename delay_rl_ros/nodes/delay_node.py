"""delay_node: relays any topic with a configurable transport delay, jitter and random drop.

Like ``topic_tools``' relay/delay nodes it never deserialises: the message type is taken from the
graph (the publishers on ``input_topic``, or the ``type`` parameter), the subscription is
``raw=True`` and the serialized CDR bytes are republished unchanged. The release schedule
(delay, jitter, order, drop, overflow) is ``delay_rl_ros.core.timing.delay_queue.DelayQueue``.

Timing: release times are on the node clock (so ``use_sim_time`` delays in /clock time) or, with
``use_wall_clock``, on the steady clock. A message is due ``delay`` after DDS received it (the
sample's reception stamp, so the executor's dispatch latency is not added on top). On wall or
system time a release thread sleeps until the next message is due and yield-spins the last
fraction of a millisecond (release error p50 ≈ 0.1 ms here); under ``use_sim_time``, or with
``release_thread:=false``, a ROS timer on the node clock is re-armed for the next due message
(p50 ≈ 0.7 ms late on wall time). Backward clock jumps (a simulator reset) shift the schedule
so held messages keep their remaining wait.

Equalizer (``equalize: fixed | quantile``, ``core.timing.equalizer``): each message (a
stamped one, e.g. the learner's JointState command) leaves at its header stamp + D, D fixed
(``equalize_target``) or a slowly adapted, bounded quantile of the measured delay (stamp to the
time it would leave: DDS receipt plus the injected delay); one that would leave later than that
leaves at once and is counted late, with its lateness in /diagnostics. A ``zero_torque``
command is never held: it brings every held command forward to its own time. With
``output_format: float64_multi_array`` the effort of each JointState goes out as
std_msgs/Float64MultiArray (a ros2_control effort controller's command). The stamps must be on
the node clock (not ``use_wall_clock``).

Parameters (see ``config/delay_node.yaml``): input_topic, output_topic, type, delay, jitter,
drop_probability, keep_order, max_queue, seed, use_wall_clock, release_thread,
release_spin_max, thread_priority, qos_depth, discovery_period, diagnostics_period, equalize,
equalize_target, equalize_quantile, equalize_window, equalize_rate, equalize_min_target,
equalize_max_target, equalize_warmup, output_format. ``delay``, ``jitter`` and
``drop_probability`` can be changed at run time (they apply to messages received afterwards);
the others are read-only.

Diagnostics: one ``diagnostic_msgs/DiagnosticStatus`` on ``/diagnostics`` every
``diagnostics_period`` s (steady clock) with the counters received, relayed, dropped_random,
dropped_overflow, dropped_malformed, publish_errors, the queue depth and the release error
(actual − scheduled send time) p50/p99/max [s] over the last 1000 releases; with the
equalizer also its mode, D, the measured minimum and quantile delay, on_time, late,
late_fraction, late_mean/p99/max [s], warmup, future_stamps, unstamped and zero_torque_flushes.
"""

# One node whose receive callback, release thread (or re-armed timer) and clock-jump handling
# share one queue under one condition variable, so they stay in one class; the schedule itself
# (delay, jitter, order, drops) is ROS-free in ``core.timing.delay_queue``; the topics, type and
# QoS discovery are the mixin ``nodes.delay_connection.RawRelayConnection``, the equalizer mode
# ``nodes.delay_equalize.EqualizerMode``.
# (A comment, not the docstring: the docstring is the node's --help.)

from __future__ import annotations

import sys
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.clock import Clock, ClockType, JumpThreshold, TimeJump
from rclpy.duration import Duration

from delay_rl_ros.core.timing.delay_queue import (
    PARAMETERS,
    RUNTIME_VALIDATORS,
    DelayQueue,
    LatenessStats,
    WakeMargin,
    positive_seconds,
    seconds_to_ns,
    validate_delay,
    validate_max_queue,
    validate_seed,
)
from delay_rl_ros.nodes.common import (
    DropCounter,
    RelayNode,
    apply_realtime,
    declare_parameters,
    run_node,
)
from delay_rl_ros.nodes.delay_connection import RawRelayConnection
from delay_rl_ros.nodes.delay_equalize import EqualizerMode

#: Shortest CDR payload: the 4-byte encapsulation header. Anything shorter is not a message.
CDR_HEADER_BYTES = 4
#: A DDS reception stamp older than this (system clock stepped?) is ignored for the receipt time.
MAX_RECEIPT_AGE_NS = 1_000_000_000


class DelayNode(RawRelayConnection, EqualizerMode, RelayNode):
    """Raw relay ``input_topic`` → ``output_topic`` through a DelayQueue."""

    def __init__(self, node_name: str = "delay_node", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        p = declare_parameters(self, PARAMETERS, RUNTIME_VALIDATORS, self._on_parameters_changed)
        self._init_topics(p)
        discovery_period = positive_seconds("discovery_period", p["discovery_period"])
        diag_period = positive_seconds("diagnostics_period", p["diagnostics_period"],
                                       allow_zero=True)
        self._queue: DelayQueue[bytes] = DelayQueue(
            delay=p["delay"], jitter=p["jitter"], drop_probability=p["drop_probability"],
            max_queue=validate_max_queue(p["max_queue"]), keep_order=p["keep_order"],
            seed=validate_seed(p["seed"]))
        self._init_equalizer(p)
        self._init_release_state(p)
        self._start_release(p["use_wall_clock"])
        self.start_diagnostics(f"delay {self._input} -> {self._output}", diag_period)
        self.start_discovery(discovery_period)

    def _init_release_state(self, p: dict[str, Any]) -> None:
        """Clocks, counters, the condition variable and the release thread's settings."""
        self._steady = self.steady_clock
        self._system = Clock(clock_type=ClockType.SYSTEM_TIME)
        self._sched_clock = self._steady if p["use_wall_clock"] else self.get_clock()
        self._lateness = LatenessStats()
        self._malformed = DropCounter(self)
        self._overflow_seen = 0
        self._publish_errors = 0
        self._armed_ns: int | None = None
        self._pre_jump_ns: int | None = None
        self._cv = threading.Condition()
        self._running = True
        self._release_thread_enabled = p["release_thread"]
        self._thread_priority = p["thread_priority"]
        if isinstance(self._thread_priority, bool) or not 0 <= self._thread_priority <= 99:
            raise ValueError(f"parameter 'thread_priority' must be 0 (normal) or 1-99, got "
                             f"{self._thread_priority!r}")
        self._wake = WakeMargin(seconds_to_ns(
            validate_delay(p["release_spin_max"], "release_spin_max")))
        self._type_name: str | None = None
        self._sub = None
        self._pub = None
        self._waiting_logged = False

    def _start_release(self, use_wall_clock: bool) -> None:
        """The release timer (idle), the release thread, on the node clock the jump callback."""
        # One timer on the scheduling clock, re-armed for the next due message.
        self._release_timer = self.create_timer(
            1.0, self._on_release_timer, clock=self._sched_clock, autostart=False)
        self._timer_mode = self._use_timer()
        self._thread = threading.Thread(target=self._release_loop, name="delay_release",
                                        daemon=True)
        self._thread.start()
        self._jump_handle = None
        if not use_wall_clock:
            self._jump_handle = self._sched_clock.create_jump_callback(
                JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1),
                              on_clock_change=True),
                pre_callback=self._before_clock_jump, post_callback=self._on_clock_jump)

    # -- parameters ------------------------------------------------------------------------------
    def _on_parameters_changed(self, changes: dict[str, Any]) -> None:
        """delay/jitter/drop_probability set at run time (checked): for messages from now on."""
        with self._cv:
            for name, value in changes.items():
                setattr(self._queue, name, value)

    # -- relay -----------------------------------------------------------------------------------
    # Two ways to release, chosen per clock: with the steady clock or ROS time that follows the
    # system clock, a release thread sleeps on a condition variable until the next message is
    # due (rclpy timers wake ~0.5-0.7 ms late on this VM, cv.wait ~0.25 ms, so the thread
    # wakes early by the learned margin and yield-spins the rest); under use_sim_time (ROS time
    # overridden by /clock) a ROS timer on the node clock is re-armed for the next due message,
    # so releases follow /clock.
    def _use_timer(self) -> bool:
        return not self._release_thread_enabled or (
            self._sched_clock is not self._steady and self._sched_clock.ros_time_is_active)

    def _receipt_ns(self, now: int, info: dict) -> int:
        """When the sample reached this process, on the schedule clock.

        DDS stamps each sample at reception (system clock); counting the delay from there
        instead of from this callback keeps the executor's dispatch latency out of the delay.
        Under sim time the callback's /clock time is used.
        """
        received = info.get("received_timestamp", 0) if isinstance(info, dict) else 0
        if received <= 0 or self._timer_mode and self._sched_clock is not self._steady:
            return now
        age = self._system.now().nanoseconds - received
        return now - age if 0 <= age < MAX_RECEIPT_AGE_NS else now

    def _on_message(self, data: bytes, info: dict) -> None:
        if len(data) < CDR_HEADER_BYTES:
            with self._cv:
                self._queue.counters.received += 1
            self._malformed.drop(f"{len(data)}-byte payload is shorter than a CDR header")
            return
        if self._equalizer.enabled:
            self._on_equalized(data, info)
            return
        with self._cv:
            now = self._sched_clock.now().nanoseconds
            release = self._queue.push(data, self._receipt_ns(now, info))
            is_head = release is not None and self._queue.next_release_ns() == release
            if is_head and not self._timer_mode:
                self._cv.notify()
        self._warn_overflow()
        if is_head and self._timer_mode:
            if release <= now:
                self._release_due()
            else:
                self._arm(now)

    def _warn_overflow(self) -> None:
        if self._queue.counters.dropped_overflow != self._overflow_seen:
            self._overflow_seen = self._queue.counters.dropped_overflow
            self.get_logger().warning(
                f"queue full (max_queue={self._queue.max_queue}): dropped the oldest held "
                f"message ({self._overflow_seen} so far)", throttle_duration_sec=2.0)

    def _publish(self, due: list[tuple[int, bytes]]) -> bool:
        """Send released messages; False once the context is shut down (stop releasing)."""
        late = []
        for scheduled, data in due:
            late.append(self._sched_clock.now().nanoseconds - scheduled)
            try:
                self._pub.publish(data)
            except Exception as exc:  # noqa: BLE001 - a failed send must not stop the relay
                if not self.context.ok():
                    return False
                self._publish_errors += 1
                self.get_logger().error(f"publish on {self._output} failed: {exc} "
                                        f"({self._publish_errors} so far)",
                                        throttle_duration_sec=2.0)
        with self._cv:
            for value in late:
                self._lateness.add(value)
        return True

    def _release_loop(self) -> None:
        """Release thread: sleep until the head message is due, publish what is due, repeat."""
        if self._thread_priority:
            apply_realtime(self, "release", self._thread_priority)
        cv = self._cv
        while True:
            with cv:
                if not self._running:
                    return
                nxt = None if self._timer_mode else self._queue.next_release_ns()
                if nxt is None:
                    cv.wait()
                    continue
                now = self._sched_clock.now().nanoseconds
                margin = self._wake.margin_ns()
                if nxt - now > margin:
                    # Sleep until `margin` before the due time; learn how late wake-ups are.
                    wake_at = nxt - margin
                    if not cv.wait((wake_at - now) * 1e-9):
                        self._wake.add(self._sched_clock.now().nanoseconds - wake_at)
                    continue
                if nxt > now:  # the last `margin`: yield-spin (cv.wait is too coarse here)
                    cv.release()
                    try:
                        time.sleep(0)
                    finally:
                        cv.acquire()
                    continue
                due = self._queue.pop_due(now)
            if not self._publish(due):
                return

    def _on_release_timer(self) -> None:
        self._armed_ns = None
        self._release_due()

    def _release_due(self) -> None:
        """Timer mode: publish every due message from the executor, re-arm for the next one."""
        with self._cv:
            due = self._queue.pop_due(self._sched_clock.now().nanoseconds)
        self._publish(due)
        self._arm(self._sched_clock.now().nanoseconds)

    def _arm(self, now: int) -> None:
        """Timer mode: point the release timer at the next due message (stop it when none)."""
        with self._cv:
            nxt = self._queue.next_release_ns()
        if nxt == self._armed_ns:
            return
        if nxt is None:
            self._release_timer.cancel()
        else:
            self._release_timer.timer_period_ns = max(1, nxt - now)
            self._release_timer.reset()
        self._armed_ns = nxt

    def _before_clock_jump(self) -> None:
        self._pre_jump_ns = self._sched_clock.now().nanoseconds

    def _on_clock_jump(self, jump: TimeJump) -> None:
        """Keep each held message's remaining wait when the clock jumps back or switches source.

        A backward jump (a simulator resetting /clock) or use_sim_time toggling would otherwise
        hold messages for the size of the jump.
        """
        now = self._sched_clock.now().nanoseconds
        delta = now - self._pre_jump_ns if self._pre_jump_ns is not None else 0
        self._pre_jump_ns = None
        with self._cv:
            self._queue.shift(delta)
            self._equalizer.shift(delta)
            self._timer_mode = self._use_timer()
            self._cv.notify()
        self.get_logger().info(f"clock jumped by {delta * 1e-9:+.6f} s "
                               f"({jump.clock_change.name}): held messages keep their wait; "
                               f"releasing by {'timer' if self._timer_mode else 'thread'}")
        self._armed_ns = None
        if self._timer_mode:
            self._arm(now)
        else:
            self._release_timer.cancel()

    # -- diagnostics -----------------------------------------------------------------------------
    def counters(self) -> dict[str, int]:
        """A consistent snapshot of the message counters and the queue depth."""
        with self._cv:
            c = self._queue.counters
            return {"received": c.received, "relayed": c.relayed,
                    "dropped_random": c.dropped_random, "dropped_overflow": c.dropped_overflow,
                    "dropped_malformed": self._malformed.total,
                    "publish_errors": self._publish_errors, "queue_depth": len(self._queue)}

    def diagnostic_status(self):
        counts = self.counters()
        with self._cv:
            late = self._lateness.summary()
        if self._sub is None:
            level, message = DiagnosticStatus.WARN, "waiting for a publisher"
        else:
            level, message = DiagnosticStatus.OK, "relaying"
        values = {"type": self._type_name or "", **counts,
                  "delay": self._queue.delay, "jitter": self._queue.jitter,
                  "drop_probability": self._queue.drop_probability,
                  "release_error_p50": late["p50"], "release_error_p99": late["p99"],
                  "release_error_max": late["max"], "release_error_samples": late["n"]}
        if self._equalizer.enabled:
            with self._cv:
                values |= self._equalizer_values()
            if self._equalizer.below_minimum():
                level = DiagnosticStatus.ERROR
                message = "equalize target below the measured minimum delay: every command late"
        # dropped_random is the fault the user asked for, not a loss
        return values, {"dropped (queue overflow)": counts["dropped_overflow"],
                        "dropped (malformed)": counts["dropped_malformed"],
                        "failed sends": counts["publish_errors"]}, level, message

    def close(self) -> None:
        """Stop the release thread and drop the jump callback before the node is destroyed."""
        with self._cv:
            self._running = False
            self._cv.notify()
        self._thread.join(timeout=2.0)
        if self._jump_handle is not None:
            self._jump_handle.unregister()
            self._jump_handle = None


def main(args: list[str] | None = None) -> int:
    """Entry point (``ros2 run delay_rl_ros delay_node``); exit 2 on bad parameters or YAML."""
    return run_node(DelayNode, args, description=__doc__)


if __name__ == "__main__":
    sys.exit(main())
