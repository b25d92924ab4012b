"""sim_node: the two-link arm of Schuitema et al. 2010 as a live ROS 2 plant.

A thin adapter around ``delay_rl_ros.core.plant.EventDrivenPlant`` (dynamics:
``delay_rl_ros.core.envs.two_link_arm``) and ``delay_rl_ros.core.sim_clock``.

Topics (relative names, remappable; ``/clock`` and ``/diagnostics`` are global by ROS convention)

* publishes ``joint_states`` (``sensor_msgs/JointState``, reliable, depth 10) every
  ``publish_period`` of sim time: names = ``joint_names``, position, velocity, effort = torque
  applied at that instant; ``header.stamp`` = the sim time the state was integrated to (the
  measurement instant). Stamps lie exactly on a grid of multiples of ``publish_period``.
* subscribes ``command`` (``sensor_msgs/JointState``, effort; ``name`` empty = ``joint_names``
  order, or any permutation of them) and ``effort_controller/commands``
  (``std_msgs/Float64MultiArray``, joint order, as ros2_control's JointGroupEffortController
  takes it). Best-effort QoS, so both reliable and best-effort publishers match.
* publishes ``actuation_echo`` (``sensor_msgs/TimeReference``) per applied command:
  ``header.stamp`` = the instant the torque took effect at the plant (the command's arrival),
  ``time_ref`` = the command's ``header.stamp``, ``source`` = this node's name. A
  ``Float64MultiArray`` has no stamp: its echo has ``time_ref`` = 0 and ``source`` =
  ``"unstamped"``.
* publishes ``/clock`` (``rosgraph_msgs/Clock``) when ``real_time_factor`` ≠ 1: before every
  state and every ``clock_period`` of sim time in between. Run the other nodes with
  ``use_sim_time:=true`` then.
* publishes ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``) every
  ``diagnostics_period`` (wall time): dropped commands by reason, watchdog state and trips,
  commands applied/clamped, skipped ticks, publish-period jitter (``|period − h|``, p50/p99/max
  over the run, measured at the real publish instants on the steady clock).
* service ``~/reset`` (``std_srvs/Trigger``): jump to ``start_state`` (or, if empty, a random
  state: angles U[−π, π), velocities 0, from a generator seeded by ``seed``) with zero torque.

Timing: a command is applied at the instant its callback runs (read from the sim clock): the
plant integrates up to there with the old torque and switches, so a fractional control delay is
simulated exactly. Commands that fail validation (NaN/inf, wrong length, unknown/duplicate/
missing joint names) are dropped, counted and warned about (throttled); accepted torques are
clamped to ±1.5/±1 Nm. Watchdog: no valid command for ``command_timeout`` (sim s) → zero
torque from exactly that instant, logged; the next valid command resumes (logged). The states
are produced by a dedicated thread that sleeps to absolute deadlines and busy-waits the last
``spin_margin`` (rclpy timers drift and jitter by a few 100 µs up to ms); it publishes directly
(rclpy publishers are thread-safe) and shares the plant with the callbacks under a lock. When
the thread gets the CPU late, the ticks it missed are published late but stamped at their own
instants (the plant integrates lazily, so their states are exact) if at most
``late_tick_window`` old; older ones are skipped and counted (``ticks_skipped``).

At ``real_time_factor`` 1 sim time is the system clock; otherwise it starts at the system time
of the run's start and runs ``real_time_factor`` times as fast as the steady clock. The run
starts with the node, or with ``wait_for_subscribers`` > 0 once ``joint_states`` and
``actuation_echo`` each have that many subscribers (a recorder then gets the first state too;
no state is published before).
"""

from __future__ import annotations

import math
import os
import signal
import sys
import threading
import time
from typing import Any

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState, TimeReference
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from delay_rl_ros.core.envs.two_link_arm import ArmParameters, TwoLinkArm
from delay_rl_ros.core.plant import (
    TRIPPED,
    EventDrivenPlant,
    InvalidCommandError,
    SimConfig,
    clamp,
    torque_from_array,
    torque_from_joint_state,
)
from delay_rl_ros.core.sim_clock import (
    JitterStats,
    SimClock,
    TickSchedule,
    seconds_to_ns,
    sleep_until,
)
from delay_rl_ros.nodes.common import DropCounter, drain, run_node, sensor_qos

UNSTAMPED_SOURCE = "unstamped"
"""``source`` of the echo of a ``Float64MultiArray`` command (which carries no stamp)."""

GIL_SWITCH_INTERVAL = 0.0005
"""Seconds; shorter than CPython's 5 ms default so the tick thread gets the GIL promptly."""

_DEFAULTS = SimConfig()
_ARM_DEFAULTS = ArmParameters()

_DESCRIPTIONS: dict[str, str] = {
    "joint_names": "Names of the two joints in joint_states and accepted in command (order: "
                   "shoulder, elbow).",
    "publish_period": "Sim seconds between joint_states (the control step h); >= 1 ms works.",
    "command_timeout": "Sim seconds without a valid command after which the torque is zeroed "
                       "(watchdog).",
    "real_time_factor": "Sim seconds per wall second; != 1 publishes /clock (others then run "
                        "with use_sim_time).",
    "clock_period": "Sim seconds between /clock messages (besides one before every state) "
                    "when real_time_factor != 1.",
    "start_state": "[phi1, phi2, dphi1, dphi2] at start and ~/reset; empty: random angles in "
                   "[-pi, pi), at rest.",
    "seed": "Seed of the random start states; -1 seeds from the OS.",
    "max_substep": "Longest RK4 sub-step in sim seconds (0.01 = 5 per 0.05 s step).",
    "diagnostics_period": "Wall seconds between /diagnostics messages.",
    "spin_margin": "Wall seconds the tick thread busy-waits before each deadline for a "
                   "regular period (0 = sleep only; capped at half the wall period; costs CPU).",
    "drop_warn_period": "Seconds between warnings about dropped commands (throttle).",
    "thread_priority": "SCHED_FIFO priority (1-99) of the tick thread, for a regular period on "
                       "a loaded machine; 0 = normal scheduling. Falls back with a warning.",
    "late_tick_window": "Sim seconds: a tick the thread reaches late (no CPU in time) is still "
                        "published, stamped at its instant, if at most this old; older ones "
                        "are skipped and counted (0 = always jump to the latest tick).",
    "wait_for_subscribers": "Start the run (sim time, first state) only once joint_states and "
                            "actuation_echo each have this many subscribers, so a recorder and "
                            "the learner both get the first state; 0 = at once.",
}


def _ns_to_time(ns: int) -> Time:
    """Integer nanoseconds → builtin_interfaces/Time, exactly."""
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def _coerce(name: str, value: Any, default: Any) -> Any:
    """A YAML integer where a double is expected (``1`` for ``1.0``) is accepted; else error."""
    want_float = isinstance(default, float) or default is Parameter.Type.DOUBLE_ARRAY
    if want_float and not isinstance(value, bool):
        if isinstance(value, int):
            return float(value)
        if isinstance(value, (list, tuple)) and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            return [float(v) for v in value]
    expected = {bool: "a bool", int: "an integer", float: "a number", str: "a string",
                list: "a list"}.get(type(default), "a list of numbers")
    raise ValueError(f"parameter '{name}' must be {expected}, got {value!r}")


class SimNode(Node):
    """The simulated arm: joint_states out, commands in, echoes, watchdog, reset, /clock."""

    def __init__(self, node_name: str = "sim_node", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.config = self._read_parameters()
        cfg = self.config

        self._arm = TwoLinkArm(cfg.arm, cfg.max_substep)
        # Load the jitted kernels now, not at the first tick or command (that takes ~0.1 s).
        self._arm.integrate(np.zeros(4), np.zeros(2), cfg.publish_period)
        clamp(np.zeros(2))
        self._rng = np.random.default_rng(None if cfg.seed < 0 else cfg.seed)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._start_state = cfg.start(self._rng)
        self._begin_run()
        self._jitter = JitterStats(seconds_to_ns(cfg.publish_period / cfg.real_time_factor))
        self._drops = DropCounter(self, throttle_s=cfg.drop_warn_period)
        self._clamped = 0
        self._states_published = 0

        self._state_pub = self.create_publisher(JointState, "joint_states", QoSProfile(depth=10))
        self._echo_pub = self.create_publisher(TimeReference, "actuation_echo",
                                               QoSProfile(depth=50))
        self._clock_pub = (self.create_publisher(ClockMsg, "/clock", QoSProfile(depth=10))
                           if self._clock.publishes_clock else None)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics",
                                               QoSProfile(depth=10))
        self._command_sub = self.create_subscription(JointState, "command", self._on_commands,
                                                     sensor_qos(10))
        self._array_sub = self.create_subscription(Float64MultiArray,
                                                   "effort_controller/commands",
                                                   self._on_array_commands, sensor_qos(10))
        self.create_service(Trigger, "~/reset", self._on_reset)
        self._diag_timer = self.create_timer(cfg.diagnostics_period, self._publish_diagnostics,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))

        self._msg = JointState()
        self._msg.name = list(cfg.joint_names)
        self._thread = threading.Thread(target=self._tick_loop, name="sim_ticks", daemon=True)
        self._thread.start()
        self.get_logger().info(
            f"two-link arm: h={cfg.publish_period} s, command_timeout={cfg.command_timeout} s, "
            f"real_time_factor={cfg.real_time_factor}"
            f"{' (publishing /clock)' if self._clock_pub else ''}, start state "
            f"{'random' if not cfg.start_state else list(cfg.start_state)}")

    def _begin_run(self) -> None:
        """Sim time, plant (at the start state) and tick schedule, starting now."""
        cfg = self.config
        clock = SimClock(cfg.real_time_factor)
        now = clock.now_ns()
        plant = EventDrivenPlant(self._arm, self._start_state.copy(), now,
                                 cfg.command_timeout_ns)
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
        outputs = (self._state_pub, self._echo_pub)

        def ready() -> bool:
            return all(pub.get_subscription_count() >= wanted for pub in outputs)

        if not ready():
            self.get_logger().info(f"waiting for {wanted} subscribers on joint_states and "
                                   "actuation_echo")
            while not ready():
                if self._stop.wait(0.005):
                    return False
            self._begin_run()  # the start state at the instant the run begins
            self.get_logger().info(f"{wanted} subscribers on joint_states and actuation_echo: "
                                   "run begins")
        return True

    # -- parameters ------------------------------------------------------------------------

    def _declare(self, name: str, default: Any, description: str) -> Any:
        descriptor = ParameterDescriptor(description=description, read_only=True)
        try:
            return self.declare_parameter(name, default, descriptor).value
        except InvalidParameterTypeException:
            value = self.declare_parameter(
                name, None, ParameterDescriptor(description=description, read_only=True,
                                                dynamic_typing=True)).value
            return _coerce(name, value, default)

    def _read_parameters(self) -> SimConfig:
        d = _DEFAULTS
        values: dict[str, Any] = {}
        for name in _DESCRIPTIONS:
            default = getattr(d, name)
            if name == "joint_names":
                default = list(default)
            elif name == "start_state":
                default = Parameter.Type.DOUBLE_ARRAY  # unset = empty = random
            values[name] = self._declare(name, default, _DESCRIPTIONS[name])
        values["joint_names"] = tuple(values["joint_names"])
        values["start_state"] = tuple(values["start_state"] or ())
        arm = {}
        for field in ("l1", "m1", "m2", "I1", "I2", "c1", "c2", "b1", "b2"):
            arm[field] = self._declare(f"arm.{field}", getattr(_ARM_DEFAULTS, field),
                                       f"Arm parameter {field} (SI units; DESIGN §4).")
        values["arm"] = SimConfig.arm_from(arm)
        return SimConfig(**values)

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
        drain((self._command_sub, self._on_command), (self._array_sub, self._on_array_command))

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
        torque, clamped = clamp(torque)
        with self._lock:
            effect_ns = self._plant.command(self._clock.now_ns(), torque)
        if clamped:
            self._clamped += 1
        echo = TimeReference()
        echo.header.stamp = _ns_to_time(effect_ns)
        echo.time_ref = time_ref
        echo.source = source
        self._echo_pub.publish(echo)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        x = self.config.start(self._rng)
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
        self._set_thread_priority(self.config.thread_priority)
        if not self._wait_for_subscribers():
            return
        margin_ns = self.config.spin_margin_ns
        clock, schedule = self._clock, self._schedule
        msg = self._msg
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
                msg.position = [float(sample.x[0]), float(sample.x[1])]
                msg.velocity = [float(sample.x[2]), float(sample.x[3])]
                msg.effort = [float(sample.torque[0]), float(sample.torque[1])]
                self._jitter.add(time.monotonic_ns())
                self._state_pub.publish(msg)
                self._states_published += 1
                for tr in sample.transitions:
                    self._log_transition(tr.kind, tr.t_ns)
        except Exception as exc:  # noqa: BLE001 - the thread must not die silently
            if rclpy.ok(context=self.context) and not self._stop.is_set():
                self.get_logger().error(f"tick thread stopped: {exc!r}")

    def _set_thread_priority(self, priority: int) -> None:
        if priority <= 0:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))  # this thread
        except (OSError, AttributeError) as exc:
            self.get_logger().warning(
                f"thread_priority {priority}: cannot use SCHED_FIFO ({exc}); the tick thread "
                f"runs with normal scheduling (grant CAP_SYS_NICE or an rtprio limit)")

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

    def _publish_diagnostics(self) -> None:
        with self._lock:
            wd = self._plant.watchdog
            watchdog_state, trips = wd.state, wd.trips
            applied, pending = self._plant.commands_applied, self._plant.pending
            sim_now = self._clock.now_ns()
        jitter = self._jitter.summary()
        status = DiagnosticStatus()
        status.name = f"{self.get_name()}: two-link arm simulation"
        status.hardware_id = "two_link_arm_sim"
        problems = []
        if watchdog_state == TRIPPED:
            problems.append("watchdog tripped (no valid command)")
        if self._drops.total:
            problems.append(f"{self._drops.total} commands dropped")
        status.level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
        status.message = "; ".join(problems) if problems else "ok"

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
        status.values = [KeyValue(key=k, value=v) for k, v in values]
        arr = DiagnosticArray()
        arr.header.stamp = _ns_to_time(sim_now)
        arr.status = [status]
        self._diag_pub.publish(arr)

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
