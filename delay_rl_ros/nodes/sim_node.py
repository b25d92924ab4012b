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
  state and every ``clock_period`` of sim time in between, with the ROS clock QoS (best
  effort, depth 1: ``nodes.common.clock_qos``). Run the other nodes with ``use_sim_time:=true``
  then.
* publishes ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``) every
  ``diagnostics_period`` (wall time): dropped commands by reason, watchdog state and trips,
  commands applied/clamped, skipped ticks, publish-period jitter (``|period − h|``, p50/p99/max
  over the run, measured at the real publish instants on the steady clock).
* service ``~/reset`` (``std_srvs/Trigger``): jump to ``start_state`` (or, if empty, a random
  state: angles U[−π, π), velocities 0, from a generator seeded by ``seed``) with zero torque.

Hardware profile ``ros2_control`` (``hardware_profile``): the arm as a real one behind
ros2_control looks on the wire — ``joint_states`` every ``publish_period`` (default 2 ms here, a
500 Hz controller manager), stamped at the simulated read; commands only as
``Float64MultiArray`` on ``effort_controller/commands`` (``joint_names`` order: the
controller's ``joints``); no ``command`` subscription and **no actuation echo on any topic a
learner reads**. The true effect instant of every applied command goes to
``sim/actuation_truth`` (``TimeReference``: stamp = effect instant, ``time_ref`` = the arrival at
the node, ``source`` = ``ros2_control``) for tests, benchmarks and bags only. The last command
holds indefinitely, as JointGroupEffortController holds it (no ``command_timeout`` watchdog).
In both profiles ``actuation_latency`` (± ``actuation_jitter``) delays each command inside the
drive, after its arrival.

Plant (``plant``): ``analytic``, the paper's arm (``arm.*``), or ``mujoco``, a MuJoCo model
(``model``: an MJCF or URDF file, or a shipped model's name; ``joints``: the actuated joints).
Reality knobs, all off by default, for either plant: ``mass_scale``, ``damping_scale``,
``coulomb_friction``, ``armature``, ``motor_lag`` (the physics), ``position_noise``,
``velocity_noise``, ``encoder_bits`` (what the encoders report), and ``velocity_output``
(``none``/``nan_filled``: no velocities, as position-only hardware) and ``unwrapped_positions``
(accumulated angles, as joint_state_broadcaster reports continuous joints). ``effort`` is the
applied torque (it lags the command under ``motor_lag``).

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

# About 530 lines on purpose: a fifth is the interface description above and the parameter
# descriptions; the rest is one node class whose state thread and subscription callbacks share the
# plant under one lock, so they are read together. What the node decides (dynamics, command
# checks, watchdog, parameter validation) is already ROS-free in ``core.plant``.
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
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState, TimeReference
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from delay_rl_ros.core.envs.two_link_arm import ArmParameters
from delay_rl_ros.core.plant import (
    ROS2_CONTROL_PUBLISH_PERIOD,
    TRIPPED,
    EventDrivenPlant,
    InvalidCommandError,
    SimConfig,
    clamp,
    torque_from_array,
    torque_from_joint_state,
)
from delay_rl_ros.core.plants import SensorModel
from delay_rl_ros.core.sim_clock import (
    JitterStats,
    SimClock,
    TickSchedule,
    seconds_to_ns,
    sleep_until,
)
from delay_rl_ros.nodes.common import (
    DelayRlNode,
    Diagnostics,
    DropCounter,
    apply_realtime,
    clock_qos,
    declare_parameters,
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

_DEFAULTS = SimConfig()
_ARM_DEFAULTS = ArmParameters()

_DESCRIPTIONS: dict[str, str] = {
    "hardware_profile": "sim: stamped JointState commands and an actuation echo; ros2_control: "
                        "like a real arm behind ros2_control (joint_states every publish_period, "
                        "default 2 ms; commands only as Float64MultiArray on "
                        "effort_controller/commands; no echo: the true effect instants go to "
                        "sim/actuation_truth, for tests and benchmarks only).",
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
    "cpu_affinity": "CPUs the tick thread may run on, as taskset lists them ('1', '0,2-3'); "
                    "empty = no change. Falls back with a warning.",
    "lock_memory": "mlockall the process (current and future pages) once the tick thread "
                   "starts, so it never waits for a page-in. Falls back with a warning.",
    "late_tick_window": "Sim seconds: a tick the thread reaches late (no CPU in time) is still "
                        "published, stamped at its instant, if at most this old; older ones "
                        "are skipped and counted (0 = always jump to the latest tick).",
    "actuation_latency": "Sim seconds from a command's arrival to its effect inside the drive "
                         "(a serial bus, a motor driver); the learner is not told.",
    "actuation_jitter": "Uniform ± jitter (sim s) on actuation_latency, clipped at 0; the drive "
                        "keeps the commands' order.",
    "position_noise": "Standard deviation (rad) of Gaussian noise on the published joint "
                      "positions (the plant itself is noise-free).",
    "plant": "Plant engine: analytic (the paper's arm, arm.*) or mujoco (model, joints).",
    "model": "plant mujoco: MJCF or URDF file, or a shipped model's name (two_link_arm.xml, "
             "vertical_two_link_arm.xml); empty = two_link_arm.xml.",
    "joints": "plant mujoco: the model's joints to actuate, in joint_names order; empty = all.",
    "mass_scale": "Reality knob: every link's mass and inertia times this (a payload); 1 = off.",
    "damping_scale": "Reality knob: every joint's viscous damping times this; 1 = off.",
    "coulomb_friction": "Reality knob: Coulomb friction (N m) at every joint; 0 = off.",
    "armature": "Reality knob: rotor inertia (kg m^2) reflected at every joint; 0 = off.",
    "motor_lag": "Reality knob: time constant (s) of a first-order lag from commanded to "
                 "applied torque; 0 = off.",
    "velocity_noise": "Standard deviation (rad/s) of Gaussian noise on the published joint "
                      "velocities.",
    "encoder_bits": "Encoder resolution: positions quantized to 2 pi / 2^bits (12 = 1.5 mrad); "
                    "0 = not quantized.",
    "velocity_output": "joint_states.velocity: measured, none (empty array) or nan_filled (NaN "
                       "per joint, as joint_state_broadcaster without a velocity interface).",
    "unwrapped_positions": "Publish accumulated angles of continuous joints (as "
                           "joint_state_broadcaster does) instead of angles in [-pi, pi).",
    "wait_for_subscribers": "Start the run (sim time, first state) only once joint_states and "
                            "actuation_echo each have this many subscribers, so a recorder and "
                            "the learner both get the first state; 0 = at once.",
}


def _ns_to_time(ns: int) -> Time:
    """Integer nanoseconds → builtin_interfaces/Time, exactly."""
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def parameter_table(hardware_profile: str = _DEFAULTS.hardware_profile
                    ) -> dict[str, tuple[Any, str]]:
    """The sim's parameters: name → (default, description); all read-only at run time (the
    plant, clock and schedule are built from them once). ``publish_period``'s default depends
    on the profile: 2 ms (a 500 Hz controller manager) for ``ros2_control``."""
    table: dict[str, tuple[Any, str]] = {}
    for name, text in _DESCRIPTIONS.items():
        default = getattr(_DEFAULTS, name)
        if name == "publish_period" and hardware_profile == "ros2_control":
            default = ROS2_CONTROL_PUBLISH_PERIOD
        if name == "joint_names":
            default = list(default)
        elif name == "start_state":
            default = Parameter.Type.DOUBLE_ARRAY  # unset = empty = random
        elif name == "joints":
            default = Parameter.Type.STRING_ARRAY  # unset = empty = all of the model's
        table[name] = (default, text)
    for field in ("l1", "m1", "m2", "I1", "I2", "c1", "c2", "b1", "b2"):
        table[f"arm.{field}"] = (getattr(_ARM_DEFAULTS, field),
                                 f"Arm parameter {field} (SI units; docs/DESIGN.md §4).")
    return table


class SimNode(DelayRlNode):
    """The simulated arm: joint_states out, commands in, echoes, watchdog, reset, /clock."""

    def __init__(self, node_name: str = "sim_node", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.config = self._read_parameters()
        cfg = self.config
        parse_cpu_list(cfg.cpu_affinity)  # a bad list is a start-up error, not a warning

        self._engine = cfg.engine()
        # Load the jitted kernels now, not at the first tick or command (that takes ~0.1 s).
        self._engine.advance(np.zeros(4), np.zeros(2), np.zeros(2), cfg.publish_period)
        clamp(np.zeros(2))
        self._rng = np.random.default_rng(None if cfg.seed < 0 else cfg.seed)
        # drive latency and measurement noise: their own streams (the start states stay as
        # they were for a given seed)
        self._drive_rng = np.random.default_rng(None if cfg.seed < 0 else cfg.seed + 1)
        self._noise_rng = np.random.default_rng(None if cfg.seed < 0 else cfg.seed + 2)
        self._sensor = SensorModel(cfg.sensor_knobs, self._noise_rng, self._engine.continuous)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._start_state = cfg.start(self._rng)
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
        self._diagnostics = Diagnostics(self, "two-link arm simulation")
        self._command_sub = (None if cfg.ros2_control else
                             self.create_subscription(JointState, "command", self._on_commands,
                                                      sensor_qos(10)))
        self._array_sub = self.create_subscription(Float64MultiArray,
                                                   "effort_controller/commands",
                                                   self._on_array_commands, sensor_qos(10))
        self.create_service(Trigger, "~/reset", self._on_reset)
        self._diag_timer = self.create_timer(cfg.diagnostics_period, self.publish_diagnostics,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))

        self._msg = JointState()
        self._msg.name = list(cfg.joint_names)
        self._thread = threading.Thread(target=self._tick_loop, name="sim_ticks", daemon=True)
        self._thread.start()
        self.get_logger().info(
            f"two-link arm ({cfg.plant} plant): h={cfg.publish_period} s, "
            f"command_timeout={cfg.command_timeout if not cfg.ros2_control else 'none'} s, "
            f"real_time_factor={cfg.real_time_factor}, profile {cfg.hardware_profile}"
            f"{' (publishing /clock)' if self._clock_pub else ''}, start state "
            f"{'random' if not cfg.start_state else list(cfg.start_state)}")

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
        values = declare_parameters(self, parameter_table(
            profile.value if profile is not None else _DEFAULTS.hardware_profile))
        arm = {field: values.pop(f"arm.{field}") for field in
               ("l1", "m1", "m2", "I1", "I2", "c1", "c2", "b1", "b2")}
        values["joint_names"] = tuple(values["joint_names"])
        values["start_state"] = tuple(values["start_state"] or ())
        values["joints"] = tuple(values["joints"] or ())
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
        cfg = self.config
        apply_realtime(self, "tick", cfg.thread_priority, cfg.cpu_affinity, cfg.lock_memory)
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
                msg.position, msg.velocity = self._sensor.measure(
                    sample.x[:2], sample.positions, sample.x[2:])
                msg.effort = [float(sample.motor[0]), float(sample.motor[1])]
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

    def publish_diagnostics(self) -> None:
        with self._lock:
            wd = self._plant.watchdog
            watchdog_state, trips = wd.state, wd.trips
            applied, pending = self._plant.commands_applied, self._plant.pending
            sim_now = self._clock.now_ns()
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
        self._diagnostics.publish(dict(values), {"commands dropped": self._drops.total},
                                  level, message, stamp=_ns_to_time(sim_now))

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
