"""sim_node: the two-link arm of Schuitema et al. 2010 as a live ROS 2 plant.

A thin adapter around ``core.arm.plant.EventDrivenPlant`` (the plant engines: ``core.plants``,
analytic or MuJoCo) and ``core.timing.sim_clock``; its parameters are ``core.arm.sim_parameters``.
Publishes ``joint_states`` every ``publish_period`` of sim time (stamped at the measurement
instant), ``actuation_echo`` per applied command (stamp = effect instant, ``time_ref`` = the
command's stamp), ``/clock`` when ``real_time_factor`` ≠ 1 and ``/diagnostics``; subscribes
``command`` (JointState effort) and ``effort_controller/commands`` (Float64MultiArray);
service ``~/reset``. Profile ``ros2_control``: the arm as a real one behind ros2_control looks
on the wire (500 Hz states, array commands only, no echo, the last command held). A command
acts the instant it arrives (the plant integrates up to there with the old torque), so a
fractional control delay is simulated exactly. Every topic, parameter, the watchdog, the tick
thread, the reality knobs and the profile in detail: docs/NODES.md, "sim_node in detail".
"""

# About 530 lines on purpose: a fifth is the interface description above and the parameter
# descriptions; the rest is one node class whose state thread and subscription callbacks share the
# plant under one lock, so they are read together. What the node decides (dynamics, command
# checks, watchdog, parameter validation) is already ROS-free in ``core.arm.plant``.
# (A comment, not the docstring: the docstring is the node's --help.)

from __future__ import annotations

import math
import signal
import sys
import threading
import time
from typing import Any

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState, TimeReference
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from delay_rl_ros.core.arm.plant import (
    TRIPPED,
    EventDrivenPlant,
    InvalidCommandError,
    SimConfig,
    clamp,
    torque_from_array,
    torque_from_joint_state,
)
from delay_rl_ros.core.arm.sim_parameters import sim_config, sim_parameter_table
from delay_rl_ros.core.plants import SensorModel
from delay_rl_ros.core.plants.knobs import describe_knobs
from delay_rl_ros.core.timing.sim_clock import (
    JitterStats,
    SimClock,
    TickSchedule,
    seconds_to_ns,
    sleep_until,
)
from delay_rl_ros.nodes.common import (
    DelayRlNode,
    DropCounter,
    apply_realtime,
    clock_qos,
    drain,
    parse_cpu_list,
    run_node,
    sensor_qos,
)

UNSTAMPED_SOURCE = "unstamped"
"""``source`` of the echo of a ``Float64MultiArray`` command (which carries no stamp)."""

TRUTH_SOURCE = "ros2_control"
"""``source`` of a ``sim/actuation_truth`` message (``time_ref`` = the command's arrival)."""

STATE_HISTORY_SECONDS = 0.5
"""Sim seconds of joint_states the reliable writer keeps for a reliable reader that falls
behind (a recorder starved of CPU): a keep-last writer drops what a reader has not acknowledged
once ``depth`` newer states exist, so depth 10 was only 20 ms at 500 Hz (the soak lost states
between sim and bag). Best-effort readers (the learner) are not affected."""


def state_history_depth(publish_period: float) -> int:
    """KEEP_LAST depth of ``joint_states``: ``STATE_HISTORY_SECONDS`` of states, at least 10."""
    return max(10, math.ceil(STATE_HISTORY_SECONDS / publish_period))


GIL_SWITCH_INTERVAL = 0.0005
"""Seconds; shorter than CPython's 5 ms default so the tick thread gets the GIL promptly."""

def _ns_to_time(ns: int) -> Time:
    """Integer nanoseconds → builtin_interfaces/Time, exactly."""
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


class SimNode(DelayRlNode):
    """The simulated arm: joint_states out, commands in, echoes, watchdog, reset, /clock."""

    def __init__(self, node_name: str = "sim_node", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.config = self._read_parameters()
        cfg = self.config
        parse_cpu_list(cfg.cpu_affinity)  # a bad list is a start-up error, not a warning

        self._engine = cfg.engine()
        self.config = cfg = cfg.with_model_joints(self._engine)  # a model's own joint names
        n = self._engine.n_joints
        # Load the jitted kernels now, not at the first tick or command (that takes ~0.1 s).
        self._engine.advance(np.zeros(2 * n), np.zeros(n), np.zeros(n), cfg.publish_period)
        clamp(np.zeros(n), self._engine.torque_limits)
        self._rng = np.random.default_rng(None if cfg.seed < 0 else cfg.seed)
        # drive latency and measurement noise: their own streams (the start states stay as
        # they were for a given seed)
        self._drive_rng = np.random.default_rng(None if cfg.seed < 0 else cfg.seed + 1)
        self._noise_rng = np.random.default_rng(None if cfg.seed < 0 else cfg.seed + 2)
        self._sensor = SensorModel(cfg.sensor_knobs, self._noise_rng, self._engine.continuous)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._start_state = cfg.start(self._rng, self._engine)
        self._begin_run()
        self._jitter = JitterStats(seconds_to_ns(cfg.publish_period / cfg.real_time_factor))
        self._drops = DropCounter(self, throttle_s=cfg.drop_warn_period)
        self._clamped = 0
        self._states_published = 0

        self._state_pub = self.create_publisher(
            JointState, "joint_states", QoSProfile(depth=state_history_depth(cfg.publish_period)))
        # ros2_control: no echo on any topic the learner reads; the truth apart, for tests
        self._echo_pub = self.create_publisher(
            TimeReference, "sim/actuation_truth" if cfg.ros2_control else "actuation_echo",
            QoSProfile(depth=50))
        self._clock_pub = (self.create_publisher(ClockMsg, "/clock", clock_qos())
                           if self._clock.publishes_clock else None)
        self._command_sub = (None if cfg.ros2_control else
                             self.create_subscription(JointState, "command", self._on_commands,
                                                      sensor_qos(10)))
        self._array_sub = self.create_subscription(Float64MultiArray,
                                                   "effort_controller/commands",
                                                   self._on_array_commands, sensor_qos(10))
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.start_diagnostics("two-link arm simulation", cfg.diagnostics_period)

        self._msg = JointState()
        self._msg.name = list(cfg.joint_names)
        self._thread = threading.Thread(target=self._tick_loop, name="sim_ticks", daemon=True)
        self._thread.start()
        self.get_logger().info(
            f"two-link arm ({cfg.plant} plant): h={cfg.publish_period} s, "
            f"command_timeout={cfg.command_timeout if not cfg.ros2_control else 'none'} s, "
            f"real_time_factor={cfg.real_time_factor}, profile {cfg.hardware_profile}"
            f"{' (publishing /clock)' if self._clock_pub else ''}, start state "
            f"{list(cfg.start_state) if cfg.start_state else 'random, ' + cfg.start_distribution}"
            f"; reality knobs: {describe_knobs(cfg.plant_knobs, cfg.sensor_knobs)}")

    def _begin_run(self) -> None:
        """Sim time, plant (at the start state) and tick schedule, starting now."""
        cfg = self.config
        clock = SimClock(cfg.real_time_factor)
        now = clock.now_ns()
        plant = EventDrivenPlant(self._engine, self._start_state.copy(), now,
                                 cfg.watchdog_timeout_ns)
        period_ns = cfg.period_ns
        schedule = TickSchedule((now // period_ns + 1) * period_ns, period_ns,
                                cfg.clock_period_ns if clock.publishes_clock else None,
                                catch_up_ns=cfg.late_tick_window_ns)
        with self._lock:
            self._clock, self._plant, self._schedule = clock, plant, schedule

    def _wait_for_subscribers(self) -> bool:
        """Hold the run until joint_states and actuation_echo each have ``wait_for_subscribers``
        subscribers, then begin it: DDS gives a reader that matches late none of what was sent
        before. False: the node stopped while waiting."""
        wanted = self.config.wait_for_subscribers
        # the truth topic is not waited for: no learner reads it
        outputs = ((self._state_pub,) if self.config.ros2_control
                   else (self._state_pub, self._echo_pub))

        def ready() -> bool:
            return all(pub.get_subscription_count() >= wanted for pub in outputs)

        topics = ("joint_states" if self.config.ros2_control
                  else "joint_states and actuation_echo")
        if not ready():
            self.get_logger().info(f"waiting for {wanted} subscribers on {topics}")
            while not ready():
                if self._stop.wait(0.005):
                    return False
            self._begin_run()  # the start state at the instant the run begins
            self.get_logger().info(f"{wanted} subscribers on {topics}: run begins")
        return True

    # -- parameters ------------------------------------------------------------------------

    def _read_parameters(self) -> SimConfig:
        profile = getattr(self, "_parameter_overrides", {}).get("hardware_profile")
        return sim_config(self.declare(sim_parameter_table(
            profile.value if profile is not None else SimConfig.hardware_profile)))

    # -- commands and reset (executor thread) -------------------------------------------------

    def _on_commands(self, msg: JointState) -> None:
        """Subscription callback: this command, then any already queued (each applied at the
        instant it is taken, as the executor would)."""
        self._on_command(msg)
        self._drain()

    def _on_array_commands(self, msg: Float64MultiArray) -> None:
        self._on_array_command(msg)
        self._drain()

    def _drain(self) -> None:
        if self._command_sub is None:
            drain((self._array_sub, self._on_array_command))
        else:
            drain((self._command_sub, self._on_command),
                  (self._array_sub, self._on_array_command))

    def _on_command(self, msg: JointState) -> None:
        try:
            torque = torque_from_joint_state(msg.name, msg.effort, self.config.joint_names)
        except InvalidCommandError as exc:
            self._drops.drop(f"command: {exc.reason}")
            return
        self._apply(torque, msg.header.stamp, self.get_name())

    def _on_array_command(self, msg: Float64MultiArray) -> None:
        try:
            torque = torque_from_array(msg.data, len(self.config.joint_names))
        except InvalidCommandError as exc:
            self._drops.drop(f"effort_controller/commands: {exc.reason}")
            return
        self._apply(torque, Time(), UNSTAMPED_SOURCE)

    def _apply(self, torque: np.ndarray, time_ref: Time, source: str) -> None:
        torque, clamped = clamp(torque, self._engine.torque_limits)
        latency_ns = self.config.drive_latency_ns(self._drive_rng)
        with self._lock:
            arrival_ns = self._clock.now_ns()
            effect_ns = self._plant.command(arrival_ns + latency_ns, torque)
        if clamped:
            self._clamped += 1
        echo = TimeReference()
        echo.header.stamp = _ns_to_time(effect_ns)
        if self.config.ros2_control:  # the truth: time_ref = the arrival at the "hardware"
            echo.time_ref = _ns_to_time(arrival_ns)
            echo.source = TRUTH_SOURCE
        else:
            echo.time_ref = time_ref
            echo.source = source
        self._echo_pub.publish(echo)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        x = self.config.start(self._rng, self._engine)
        with self._lock:
            t_ns = self._plant.reset(self._clock.now_ns(), x)
        response.success = True
        response.message = (f"reset to [{', '.join(f'{v:.6g}' for v in x)}] at "
                            f"t={t_ns / 1e9:.6f} s, torque zeroed")
        self.get_logger().info(response.message)
        return response

    # -- state ticks (own thread) -------------------------------------------------------------

    def _tick_loop(self) -> None:
        # Signals belong to the main thread (rclpy's shutdown handling runs there).
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        cfg = self.config
        apply_realtime(self, "tick", cfg.thread_priority, cfg.cpu_affinity, cfg.lock_memory)
        if not self._wait_for_subscribers():
            return
        margin_ns = self.config.spin_margin_ns
        clock, schedule = self._clock, self._schedule
        msg, n = self._msg, self._engine.n_joints
        try:
            while not self._stop.is_set():
                due = schedule.next_tick()
                deadline = clock.to_base(due.t_ns)
                ahead = None
                if due.state and margin_ns > 0:
                    # Integrate a copy up to the tick while still early, so that at the deadline
                    # only publishing is left (code run right after a wake-up is slow and
                    # irregular); adopted below only if no command or reset came meanwhile.
                    if not sleep_until(deadline - margin_ns, clock.base_ns, 0, self._stop):
                        break
                    with self._lock:
                        version, spec = self._plant.version, self._plant.clone()
                    ahead = (version, spec, spec.advance_to(due.t_ns))
                if not sleep_until(deadline, clock.base_ns, margin_ns, self._stop):
                    break
                tick = schedule.consume(clock.now_ns())
                if tick.clock and self._clock_pub is not None:
                    self._clock_pub.publish(ClockMsg(clock=_ns_to_time(tick.t_ns)))
                if not tick.state:
                    continue
                with self._lock:
                    if (ahead is not None and ahead[0] == self._plant.version
                            and ahead[2].t_ns == tick.t_ns):
                        self._plant, sample = ahead[1], ahead[2]
                    else:
                        sample = self._plant.advance_to(tick.t_ns)
                msg.header.stamp = _ns_to_time(sample.t_ns)
                msg.position, msg.velocity = self._sensor.measure(
                    sample.x[:n], sample.positions, sample.x[n:])
                msg.effort = sample.motor.tolist()
                self._jitter.add(time.monotonic_ns())
                self._state_pub.publish(msg)
                self._states_published += 1
                for tr in sample.transitions:
                    self._log_transition(tr.kind, tr.t_ns)
        except Exception as exc:  # noqa: BLE001 - the thread must not die silently
            if rclpy.ok(context=self.context) and not self._stop.is_set():
                self.get_logger().error(f"tick thread stopped: {exc!r}")

    def _log_transition(self, kind: str, t_ns: int) -> None:
        if kind == "tripped":
            self.get_logger().warning(
                f"watchdog: no valid command for {self.config.command_timeout} s: torque zeroed "
                f"at t={t_ns / 1e9:.6f}")
        elif kind == "resumed":
            self.get_logger().info(f"watchdog: commands resumed at t={t_ns / 1e9:.6f}")
        else:
            self.get_logger().info(f"watchdog: first valid command at t={t_ns / 1e9:.6f}")

    # -- diagnostics --------------------------------------------------------------------------

    def diagnostics_stamp(self):
        """Statuses are stamped on the simulation's clock."""
        with self._lock:
            return _ns_to_time(self._clock.now_ns())

    def diagnostic_status(self):
        with self._lock:
            wd = self._plant.watchdog
            watchdog_state, trips = wd.state, wd.trips
            applied, pending = self._plant.commands_applied, self._plant.pending
        jitter = self._jitter.summary()
        tripped = watchdog_state == TRIPPED
        level = DiagnosticStatus.WARN if tripped else DiagnosticStatus.OK
        message = "watchdog tripped (no valid command)" if tripped else "ok"

        def fmt(v: float) -> str:
            return "nan" if math.isnan(v) else f"{v:.6g}"

        values = [
            ("watchdog_state", watchdog_state),
            ("watchdog_trips", str(trips)),
            ("commands_applied", str(applied)),
            ("commands_clamped", str(self._clamped)),
            ("commands_pending", str(pending)),
            ("dropped_total", str(self._drops.total)),
            *((f"dropped: {reason}", str(n))
              for reason, n in sorted(self._drops.by_reason.items())),
            ("states_published", str(self._states_published)),
            ("ticks_skipped", str(self._schedule.skipped)),
            ("publish_period_s", fmt(self.config.publish_period)),
            ("real_time_factor", fmt(self.config.real_time_factor)),
            ("period_samples", str(int(jitter["count"]))),
            ("period_mean_s", fmt(jitter["mean_period_s"])),
            ("period_jitter_p50_us", fmt(jitter["p50_us"])),
            ("period_jitter_p99_us", fmt(jitter["p99_us"])),
            ("period_jitter_max_us", fmt(jitter["max_us"])),
        ]
        return dict(values), {"commands dropped": self._drops.total}, level, message

    def close(self) -> None:
        """Stop the tick thread (called by run_node before the node is destroyed)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)


def main(args: list[str] | None = None) -> int:
    """Entry point: ``sim_node --ros-args -p publish_period:=0.02 ...``."""
    sys.setswitchinterval(GIL_SWITCH_INTERVAL)
    return run_node(SimNode, args, description=__doc__)


if __name__ == "__main__":
    sys.exit(main())
