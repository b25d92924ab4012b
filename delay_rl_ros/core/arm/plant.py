"""The simulator's plant: the two-link arm driven by commands at their arrival instants.

Long because it holds everything the simulator decides, ROS-free, in the one module a reader
of sim_node opens next. Over a third is ``SimConfig``, one check per node parameter, kept beside the
plant and the watchdog whose numbers it checks (the engines and knobs are in ``core.plants``).

ROS-free (no rclpy): the simulator node only reads clocks and converts messages; everything it
decides lives here and is unit-tested without DDS.

* ``EventDrivenPlant`` integrates a plant engine (``core.plants``: ``analytic``, the paper's
  ``TwoLinkArm``, or ``mujoco``, with the reality knobs) from event to event. A command is an
  event at its arrival instant: the state is integrated up
  to it with the old torque, then the torque switches. Advancing to a tick instant therefore
  integrates the step piecewise, split exactly at every arrival inside it, so a fractional delay
  is simulated exactly (the same segments as ``arm_integrate_piecewise``), not rounded to a step.
  Events are queued by the node's subscription callbacks and integrated by its tick thread
  (which may integrate a ``clone`` ahead of the tick and adopt it if no event came meanwhile):
  an arrival may be recorded after the state was integrated past it only if the clock went
  backwards; then it takes effect at the plant's current instant, and ``command`` returns that
  instant (the effect instant the node echoes).
  It also accumulates the true change of every angle (``PlantSample.positions``: unwrapped, as
  ``joint_state_broadcaster`` reports a continuous joint) and the applied torque (``motor``,
  which lags the command under ``motor_lag``).
* ``Watchdog``: once no valid command arrived for ``command_timeout`` the torque is zeroed,
  exactly at ``last arrival + command_timeout`` (an event like any other); the next valid command
  resumes. States: ``idle`` (no command since start or reset), ``active``, ``tripped``. Without a
  timeout (the ros2_control profile) the last command holds indefinitely, as
  ``JointGroupEffortController`` holds it.
* Command validation: ``torque_from_joint_state`` (names empty → effort in ``joint_names`` order,
  or any permutation of them) and ``torque_from_array`` (ros2_control's
  ``Float64MultiArray``, joint order). Rejections raise ``InvalidCommandError`` with a stable
  ``reason`` for the drop counters; accepted torques are then clamped to the arm's limits.
* ``SimConfig``: every parameter of the node, validated (``ValueError`` naming the parameter).
"""

from __future__ import annotations

import copy
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from delay_rl_ros.core.envs.two_link_arm import (
    DEFAULT_H,
    DEFAULT_MAX_SUBSTEP,
    TORQUE_LIMITS,
    VELOCITY_LIMIT,
    ArmParameters,
    TwoLinkArm,
    clamp_torque,
    wrap_angle,
)
from delay_rl_ros.core.plants import PLANTS, PlantEngine, PlantKnobs, SensorKnobs
from delay_rl_ros.core.plants.analytic import AnalyticEngine
from delay_rl_ros.core.timing.sim_clock import NS_PER_S, seconds_to_ns
from delay_rl_ros.core.validation import finite_number

N_JOINTS = 2

# ---------------------------------------------------------------------------------------------
# Command validation
# ---------------------------------------------------------------------------------------------


class InvalidCommandError(ValueError):
    """A command that is not applied; ``reason`` is a stable key for the drop counters."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail


def _finite_efforts(values: Sequence[float]) -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InvalidCommandError("not numeric", repr(values)) from exc
    if not np.all(np.isfinite(arr)):
        raise InvalidCommandError("non-finite effort", str(arr.tolist()))
    return arr


def torque_from_joint_state(names: Sequence[str], effort: Sequence[float],
                            joint_names: Sequence[str]) -> np.ndarray:
    """Effort of a ``JointState`` command in ``joint_names`` order (float64[n], not clamped).

    ``names`` empty: ``effort`` is already in ``joint_names`` order. Otherwise ``names`` must be
    a permutation of ``joint_names`` (no unknown, missing or repeated name) with one effort each.
    """
    n = len(joint_names)
    names = list(names)
    if names:
        if len(names) != len(effort):
            raise InvalidCommandError("wrong length",
                                  f"{len(names)} names but {len(effort)} efforts")
        unknown = [nm for nm in names if nm not in joint_names]
        if unknown:
            raise InvalidCommandError("unknown joint name", ", ".join(map(repr, unknown)))
        if len(set(names)) != len(names):
            raise InvalidCommandError("duplicate joint name", ", ".join(map(repr, names)))
        if len(names) != n:
            missing = [nm for nm in joint_names if nm not in names]
            raise InvalidCommandError("missing joint", ", ".join(map(repr, missing)))
    elif len(effort) != n:
        raise InvalidCommandError("wrong length", f"{len(effort)} efforts for {n} joints")
    values = _finite_efforts(effort)
    if not names:
        return values
    order = [names.index(jn) for jn in joint_names]
    return values[order]


def torque_from_array(data: Sequence[float], n_joints: int = N_JOINTS) -> np.ndarray:
    """Effort of a ``Float64MultiArray`` command (joint order, float64[n], not clamped)."""
    if len(data) != n_joints:
        raise InvalidCommandError("wrong length", f"{len(data)} values for {n_joints} joints")
    return _finite_efforts(data)


def clamp(torque: np.ndarray, limits: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
    """The torque clamped to ``limits`` (default: the paper arm's), and whether clamping
    changed it."""
    torque = np.asarray(torque, dtype=np.float64)
    out = clamp_torque(torque) if limits is None else np.clip(torque, -limits, limits)
    return out, bool(np.any(out != torque))


# ---------------------------------------------------------------------------------------------
# Watchdog
# ---------------------------------------------------------------------------------------------

IDLE, ACTIVE, TRIPPED = "idle", "active", "tripped"


class Watchdog:
    """Zero torque once no valid command arrived for ``timeout_ns``; the next one resumes.

    The plant asks for ``deadline()`` and calls ``trip`` when it reaches it, ``feed`` at every
    applied command and ``disarm`` at reset. ``timeout_ns`` None: never trips (the last command
    holds, as ros2_control's JointGroupEffortController holds it).
    """

    def __init__(self, timeout_ns: int | None) -> None:
        if timeout_ns is not None and timeout_ns <= 0:
            raise ValueError(f"timeout_ns must be > 0 or None, got {timeout_ns}")
        self.timeout_ns = None if timeout_ns is None else int(timeout_ns)
        self.last_command_ns: int | None = None
        self.state = IDLE
        self.trips = 0

    def deadline(self) -> int | None:
        """When the torque is zeroed unless a valid command arrives first (None: nothing to do)."""
        if self.state != ACTIVE or self.last_command_ns is None or self.timeout_ns is None:
            return None
        return self.last_command_ns + self.timeout_ns

    def feed(self, t_ns: int) -> str:
        """A valid command arrived at ``t_ns``; returns the state before (``active``: no change)."""
        before = self.state
        self.last_command_ns = int(t_ns)
        self.state = ACTIVE
        return before

    def trip(self) -> None:
        """The deadline was reached: from now on zero torque."""
        self.state = TRIPPED
        self.trips += 1

    def disarm(self) -> None:
        """Reset: no command active, nothing to time out."""
        self.state = IDLE
        self.last_command_ns = None


# ---------------------------------------------------------------------------------------------
# Event-driven plant
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Transition:
    """A watchdog transition at sim time ``t_ns``: ``"started"`` (first command since start or
    reset), ``"tripped"`` (torque zeroed) or ``"resumed"`` (a command after a trip)."""

    kind: str
    t_ns: int


@dataclass
class PlantSample:
    """The plant at instant ``t_ns``: state (angles wrapped), commanded torque at that instant,
    what happened, the accumulated (unwrapped) positions and the applied torque."""

    t_ns: int
    x: np.ndarray
    torque: np.ndarray
    transitions: list[Transition] = field(default_factory=list)
    positions: np.ndarray | None = None
    motor: np.ndarray | None = None


_CMD, _RESET = 0, 1


class EventDrivenPlant:
    """The arm integrated from event to event: commands and resets at their arrival instants.

    ``command``/``reset`` queue an event (cheap, for the subscription callbacks);
    ``advance_to(t)`` integrates through every queued event and watchdog expiry up to ``t``
    (for the tick thread) and returns the state there. ``segments`` (when ``record_segments``)
    lists ``(duration_s, torque)`` of every constant-torque piece integrated, for tests.
    ``arm``: a ``TwoLinkArm`` (the analytic engine of its parameters) or any plant engine;
    ``command_timeout_ns`` None: no watchdog timeout.
    """

    def __init__(self, arm: TwoLinkArm | PlantEngine, x0: Sequence[float] | np.ndarray,
                 t0_ns: int, command_timeout_ns: int | None,
                 record_segments: bool = False) -> None:
        self.arm = arm
        self.engine: PlantEngine = (AnalyticEngine(arm.params, max_substep=arm.max_substep)
                                    if isinstance(arm, TwoLinkArm) else arm)
        n = self.engine.n_joints
        self.x = np.asarray(x0, dtype=np.float64).reshape(2 * n).copy()
        self.positions = self.x[:n].copy()
        """Accumulated angles: the true change of each angle since the start (or reset)."""
        self.t_ns = int(t0_ns)
        self.torque = np.zeros(n)
        self.motor = np.zeros(n)
        """Applied torque (the command once any ``motor_lag`` has settled)."""
        self.watchdog = Watchdog(command_timeout_ns)
        self._queue: deque[tuple[int, int, Any]] = deque()
        self._last_event_ns = self.t_ns
        self.commands_applied = 0
        self.version = 0
        """Events queued so far: a clone with the same version has seen the same inputs."""
        self.record_segments = record_segments
        self.segments: list[tuple[float, np.ndarray]] = []

    def _event_time(self, t_ns: int) -> int:
        # Never before the plant's present or a queued event: the timeline only moves forward.
        t = max(int(t_ns), self._last_event_ns, self.t_ns)
        self._last_event_ns = t
        self.version += 1
        return t

    def command(self, t_ns: int, torque: np.ndarray) -> int:
        """Queue a (validated, clamped) torque arriving at ``t_ns``; returns its effect instant."""
        t = self._event_time(t_ns)
        self._queue.append((t, _CMD, np.asarray(torque, dtype=np.float64).copy()))
        return t

    def reset(self, t_ns: int, x: Sequence[float] | np.ndarray) -> int:
        """Queue a jump to state ``x`` with zero torque at ``t_ns``; returns the instant used."""
        t = self._event_time(t_ns)
        self._queue.append((t, _RESET, np.asarray(x, dtype=np.float64).reshape(-1).copy()))
        return t

    def clone(self) -> EventDrivenPlant:
        """An independent copy, to integrate ahead speculatively (adopted if no event came)."""
        c = copy.copy(self)
        c.x = self.x.copy()
        c.torque = self.torque.copy()
        c.motor = self.motor.copy()
        c.positions = self.positions.copy()
        c.watchdog = copy.copy(self.watchdog)
        c._queue = deque(self._queue)
        c.segments = list(self.segments)
        return c

    @property
    def pending(self) -> int:
        """Events queued but not yet integrated."""
        return len(self._queue)

    def _integrate_to(self, t_ns: int) -> None:
        if t_ns > self.t_ns:
            duration = (t_ns - self.t_ns) / NS_PER_S
            self.x, self.motor, dq = self.engine.advance(self.x, self.motor, self.torque,
                                                         duration)
            self.positions = self.positions + dq
            if self.record_segments:
                self.segments.append((duration, self.torque.copy()))
            self.t_ns = t_ns

    def advance_to(self, t_ns: int) -> PlantSample:
        """Integrate through the events up to ``t_ns``; the state and torque at ``t_ns``.

        An instant before the plant's present returns the present state (time never runs back).
        """
        transitions: list[Transition] = []
        t_ns = int(t_ns)
        while True:
            next_event = self._queue[0][0] if self._queue else None
            if next_event is not None and next_event > t_ns:
                next_event = None
            deadline = self.watchdog.deadline()
            if deadline is not None and deadline > t_ns:
                deadline = None
            if deadline is not None and (next_event is None or deadline < next_event):
                # Nothing valid arrived for command_timeout: zero torque from the deadline on.
                self._integrate_to(deadline)
                self.torque = np.zeros(self.engine.n_joints)
                self.watchdog.trip()
                transitions.append(Transition("tripped", deadline))
                continue
            if next_event is None:
                break
            t, kind, value = self._queue.popleft()
            self._integrate_to(t)
            if kind == _CMD:
                self.torque = value
                self.commands_applied += 1
                before = self.watchdog.feed(t)
                if before == TRIPPED:
                    transitions.append(Transition("resumed", t))
                elif before == IDLE:
                    transitions.append(Transition("started", t))
            else:
                self.x = value
                self.positions = value[:self.engine.n_joints].copy()
                self.torque = np.zeros(self.engine.n_joints)
                self.motor = np.zeros(self.engine.n_joints)
                self.watchdog.disarm()
        self._integrate_to(t_ns)
        return PlantSample(self.t_ns, self.x.copy(), self.torque.copy(), transitions,
                           self.positions.copy(), self.motor.copy())


# ---------------------------------------------------------------------------------------------
# Start states and configuration
# ---------------------------------------------------------------------------------------------


def random_start_state(rng: np.random.Generator, n_joints: int = N_JOINTS) -> np.ndarray:
    """The env's convention: every angle uniform in [−π, π), every velocity zero."""
    angles = rng.uniform(-math.pi, math.pi, size=n_joints)
    return np.array([wrap_angle(a) for a in angles] + [0.0] * n_joints)


def _positive(name: str, value: Any, unit: str = " s") -> float:
    v = finite_number(name, value)
    if v <= 0.0:
        raise ValueError(f"parameter '{name}' must be > 0{unit}, got {value!r}")
    return v


HARDWARE_PROFILES = ("sim", "ros2_control")
START_DISTRIBUTIONS = ("uniform", "model")
"""``start_distribution``: angles uniform in [−π, π) at rest, or the model's (the start
distribution ``ArmDescription.from_engine`` reads: its ``home`` keyframe ± 0.1 rad, at rest,
what ``train arm --plant mujoco`` trains from)."""
"""``sim``: stamped commands and an actuation echo; ``ros2_control``: what a real arm behind
ros2_control offers (joint_states, Float64MultiArray commands, no echo)."""

ROS2_CONTROL_PUBLISH_PERIOD = 0.002
"""The ros2_control profile's default joint_states period (a 500 Hz controller manager)."""

MIN_WALL_PERIOD = 1e-4
"""Shortest wall-clock period (s) of the tick thread: 10 kHz is beyond what Python keeps up."""


def _in_ns(name: str) -> property:
    """A read-only property: the field ``name`` (seconds) in integer nanoseconds."""
    return property(lambda self: seconds_to_ns(getattr(self, name)),
                    doc=f"``{name}`` in integer nanoseconds.")


def _checked_start_state(value, n_joints: int = N_JOINTS) -> tuple[float, ...]:
    """``start_state`` as () (random) or (φ1..φn wrapped to ±π, φ̇1..φ̇n within ±2π rad/s)."""
    start = value if value is not None else ()
    n = 2 * n_joints
    try:
        start = tuple(finite_number("start_state", v) for v in start)
    except TypeError as exc:
        raise ValueError(f"parameter 'start_state' must be empty or {n} numbers, "
                         f"got {value!r}") from exc
    if not start:
        return start
    if len(start) != n:
        example = "[phi1, phi2, dphi1, dphi2]" if n_joints == 2 else "positions, velocities"
        raise ValueError(f"parameter 'start_state' must be empty (random) or {n} numbers "
                         f"{example}, got {list(start)!r}")
    if max(abs(v) for v in start[n_joints:]) > VELOCITY_LIMIT:
        raise ValueError(f"parameter 'start_state' velocities must be within ±2π rad/s, "
                         f"got {list(start[n_joints:])!r}")
    return tuple(wrap_angle(v) for v in start[:n_joints]) + start[n_joints:]


@dataclass(frozen=True)
class SimConfig:
    """The simulator node's parameters, validated on construction (ValueError names the one)."""

    joint_names: tuple[str, ...] = ("joint1", "joint2")
    publish_period: float = DEFAULT_H
    command_timeout: float = 0.25
    real_time_factor: float = 1.0
    clock_period: float = 0.01
    start_state: tuple[float, ...] = ()
    start_distribution: str = "uniform"
    seed: int = -1
    max_substep: float = DEFAULT_MAX_SUBSTEP
    diagnostics_period: float = 1.0
    spin_margin: float = 0.0003
    drop_warn_period: float = 2.0
    thread_priority: int = 50
    cpu_affinity: str = ""
    lock_memory: bool = False
    late_tick_window: float = 0.1
    wait_for_subscribers: int = 0
    hardware_profile: str = "sim"
    actuation_latency: float = 0.0
    actuation_jitter: float = 0.0
    position_noise: float = 0.0
    plant: str = "analytic"
    model: str = ""
    joints: tuple[str, ...] = ()
    mass_scale: float = 1.0
    damping_scale: float = 1.0
    coulomb_friction: float = 0.0
    armature: float = 0.0
    motor_lag: float = 0.0
    velocity_noise: float = 0.0
    encoder_bits: int = 0
    velocity_output: str = "measured"
    unwrapped_positions: bool = False
    arm: ArmParameters = field(default_factory=ArmParameters)

    def __post_init__(self) -> None:
        """Check every parameter (a one-line ValueError naming it); normalise names and start."""
        names = tuple(self.joint_names)
        if (not names or not all(isinstance(n, str) and n for n in names)
                or len(set(names)) != len(names)):
            raise ValueError(f"parameter 'joint_names' must be distinct non-empty names, one "
                             f"per joint, got {list(names)!r}")
        if self.plant != "mujoco" and len(names) != N_JOINTS:
            raise ValueError(f"parameter 'joint_names' must name {N_JOINTS} joints for plant "
                             f"{self.plant!r} (the paper's arm), got {list(names)!r}; plant "
                             f"mujoco takes a model of any number")
        object.__setattr__(self, "joint_names", names)
        h = _positive("publish_period", self.publish_period)
        _positive("command_timeout", self.command_timeout)
        rtf = _positive("real_time_factor", self.real_time_factor, unit="")
        if h / rtf < MIN_WALL_PERIOD:
            raise ValueError(f"parameter 'publish_period' / real_time_factor must be >= "
                             f"{MIN_WALL_PERIOD} s of wall time, got {h} / {rtf}")
        c = _positive("clock_period", self.clock_period)
        if c / rtf < MIN_WALL_PERIOD:
            raise ValueError(f"parameter 'clock_period' / real_time_factor must be >= "
                             f"{MIN_WALL_PERIOD} s of wall time, got {c} / {rtf}")
        object.__setattr__(self, "start_state",
                           _checked_start_state(self.start_state, len(names)))
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < -1:
            raise ValueError(f"parameter 'seed' must be -1 (random) or an integer >= 0, "
                             f"got {self.seed!r}")
        _positive("max_substep", self.max_substep)
        _positive("diagnostics_period", self.diagnostics_period)
        if not 0.0 <= finite_number("spin_margin", self.spin_margin) < 1.0:
            raise ValueError(f"parameter 'spin_margin' must be in [0, 1) s, "
                             f"got {self.spin_margin!r}")
        if finite_number("drop_warn_period", self.drop_warn_period) < 0:
            raise ValueError(f"parameter 'drop_warn_period' must be >= 0 s, "
                             f"got {self.drop_warn_period!r}")
        if (isinstance(self.thread_priority, bool) or not isinstance(self.thread_priority, int)
                or not 0 <= self.thread_priority <= 99):
            raise ValueError(f"parameter 'thread_priority' must be an integer in [0, 99], "
                             f"got {self.thread_priority!r}")
        if finite_number("late_tick_window", self.late_tick_window) < 0:
            raise ValueError(f"parameter 'late_tick_window' must be >= 0 s, "
                             f"got {self.late_tick_window!r}")
        if (isinstance(self.wait_for_subscribers, bool)
                or not isinstance(self.wait_for_subscribers, int) or self.wait_for_subscribers < 0):
            raise ValueError(f"parameter 'wait_for_subscribers' must be an integer >= 0, "
                             f"got {self.wait_for_subscribers!r}")
        if self.hardware_profile not in HARDWARE_PROFILES:
            raise ValueError(f"parameter 'hardware_profile' must be one of "
                             f"{', '.join(HARDWARE_PROFILES)}, got {self.hardware_profile!r}")
        for name in ("actuation_latency", "actuation_jitter", "position_noise"):
            if finite_number(name, getattr(self, name)) < 0:
                raise ValueError(f"parameter '{name}' must be >= 0, got {getattr(self, name)!r}")
        self._check_plant()

    def _check_plant(self) -> None:
        """The plant engine and what goes with it: model, joints, arm numbers, knobs, start."""
        if not isinstance(self.arm, ArmParameters):
            raise ValueError("parameter 'arm' must be an ArmParameters")
        if self.plant not in PLANTS:
            raise ValueError(f"parameter 'plant' must be one of {', '.join(PLANTS)}, "
                             f"got {self.plant!r}")
        object.__setattr__(self, "joints", tuple(self.joints))
        if self.plant == "analytic" and (self.model or self.joints):
            raise ValueError("parameters 'model' and 'joints' need plant 'mujoco' (plant "
                             "'analytic' is the paper's arm, set by arm.*)")
        if self.plant == "mujoco" and self.arm != ArmParameters():
            raise ValueError("parameters 'arm.*' are for plant 'analytic'; plant 'mujoco' takes "
                             "its numbers from 'model' (scale them with the reality knobs)")
        if self.start_distribution not in START_DISTRIBUTIONS:
            raise ValueError(f"parameter 'start_distribution' must be one of "
                             f"{', '.join(START_DISTRIBUTIONS)}, got {self.start_distribution!r}")
        if self.start_distribution == "model" and self.plant != "mujoco":
            raise ValueError("parameter 'start_distribution' model needs plant 'mujoco' (the "
                             "model's home keyframe)")
        self.plant_knobs  # noqa: B018 - validates the knobs (ValueError names the parameter)
        self.sensor_knobs  # noqa: B018

    @property
    def plant_knobs(self) -> PlantKnobs:
        """The physics knobs (payload, damping, friction, armature, motor lag)."""
        return PlantKnobs(self.mass_scale, self.damping_scale, self.coulomb_friction,
                          self.armature, self.motor_lag)

    @property
    def sensor_knobs(self) -> SensorKnobs:
        """What joint_states reports (noise, quantization, velocities, unwrapped angles)."""
        return SensorKnobs(self.position_noise, self.velocity_noise, self.encoder_bits,
                           self.velocity_output, self.unwrapped_positions)

    @property
    def watchdog_timeout_ns(self) -> int | None:
        """``command_timeout``, or None in the ros2_control profile: there the last command
        holds indefinitely, as JointGroupEffortController holds it."""
        return None if self.ros2_control else self.command_timeout_ns

    def engine(self) -> PlantEngine:
        """The plant engine these parameters choose, with the physics knobs."""
        from delay_rl_ros.core.plants import make_engine

        engine = make_engine(self.plant, self.model, self.joints, self.plant_knobs, self.arm,
                             self.max_substep)
        n = len(self.joint_names)
        if self._model_names(engine):
            n = engine.n_joints
        if engine.n_joints != n or len(engine.continuous) != n:
            raise ValueError(f"parameter 'model': the sim needs {n} joints, all actuated; "
                             f"{self.model or 'the model'} has {len(engine.continuous)} with "
                             f"{engine.n_joints} actuated")
        return engine

    def _model_names(self, engine: PlantEngine) -> bool:
        """Whether ``joint_names`` were left at the paper arm's default for a model with
        another number of joints: the sim then names them as the model does."""
        return (self.plant == "mujoco" and self.joint_names == SimConfig.joint_names
                and engine.n_joints != len(self.joint_names))

    def with_model_joints(self, engine: PlantEngine) -> SimConfig:
        """These parameters, with ``joint_names`` the model's own where ``_model_names``."""
        if not self._model_names(engine):
            return self
        return replace(self, joint_names=tuple(engine.joint_names))

    @staticmethod
    def arm_from(values: dict[str, Any]) -> ArmParameters:
        """``ArmParameters`` from ``{"l1": ..., ...}``; errors name ``arm.<field>``."""
        clean = {}
        for k, v in values.items():
            v = finite_number(f"arm.{k}", v)
            if k in ("b1", "b2"):
                if v < 0.0:
                    raise ValueError(f"parameter 'arm.{k}' must be >= 0, got {v!r}")
            elif v <= 0.0:
                raise ValueError(f"parameter 'arm.{k}' must be > 0, got {v!r}")
            clean[k] = v
        return ArmParameters(**clean)

    @property
    def spin_margin_ns(self) -> int:
        """The busy-wait margin, at most half the wall period (the rest of it is slept)."""
        wall_period = self.publish_period / self.real_time_factor
        if self.real_time_factor != 1.0:
            wall_period = min(wall_period, self.clock_period / self.real_time_factor)
        return seconds_to_ns(min(self.spin_margin, wall_period / 2))

    @property
    def ros2_control(self) -> bool:
        """The ros2_control-shaped profile: arrays in, no echo, the truth on its own topic."""
        return self.hardware_profile == "ros2_control"

    def drive_latency_ns(self, rng: np.random.Generator) -> int:
        """Arrival → effect inside the drive: ``actuation_latency`` + U(±``actuation_jitter``),
        clipped at 0 (a serial bus keeps the order: the plant never applies one before an
        earlier one)."""
        d = self.actuation_latency
        if self.actuation_jitter > 0:
            d += rng.uniform(-self.actuation_jitter, self.actuation_jitter)
        return seconds_to_ns(max(0.0, d))

    period_ns = _in_ns("publish_period")
    late_tick_window_ns = _in_ns("late_tick_window")
    clock_period_ns = _in_ns("clock_period")
    command_timeout_ns = _in_ns("command_timeout")

    def start(self, rng: np.random.Generator, engine: PlantEngine | None = None) -> np.ndarray:
        """The configured start state, or a random one: angles U[−π, π) at rest, or with
        ``start_distribution`` model the description's of ``engine`` (``this.engine()``)."""
        if self.start_state:
            return np.array(self.start_state, dtype=np.float64)
        if self.start_distribution == "model":
            from delay_rl_ros.core.arm.arm_description import ArmDescription

            if engine is None:
                raise ValueError("start_distribution model: the start needs the plant engine")
            return ArmDescription.from_engine(engine).start_states(1, rng)[0]
        return random_start_state(rng, len(self.joint_names))


__all__ = [
    "ACTIVE",
    "IDLE",
    "N_JOINTS",
    "TORQUE_LIMITS",
    "TRIPPED",
    "InvalidCommandError",
    "EventDrivenPlant",
    "HARDWARE_PROFILES",
    "ROS2_CONTROL_PUBLISH_PERIOD",
    "PlantSample",
    "SimConfig",
    "Transition",
    "Watchdog",
    "clamp",
    "random_start_state",
    "torque_from_array",
    "torque_from_joint_state",
]
