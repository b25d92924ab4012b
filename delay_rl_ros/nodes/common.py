"""Small pieces every node shares: process entry point, parameters, diagnostics, bad-input
accounting, QoS, stamps.

Slightly over the project's ~500 lines on purpose: this is the one place for node plumbing
(topic_tools' ToolBaseNode is the model), and splitting it would give every node several
imports for what is one idea; each section below is independent."""

from __future__ import annotations

import importlib
import inspect
import math
import os
import signal
import sys
import threading
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy._rclpy_pybind11 import RCLError
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription
from rclpy.utilities import remove_ros_args

#: The signals that stop a node cleanly (``run_node``).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def check_params_files(argv: list[str]) -> None:
    """Reject an unreadable or non-YAML ``--params-file`` with one line naming the file.

    rcl would refuse it too, but inside ``rclpy.init`` with a multi-line log and a traceback.
    """
    import yaml

    for i, arg in enumerate(argv[:-1]):
        if arg != "--params-file":
            continue
        path = argv[i + 1]
        try:
            with open(path) as f:
                data = yaml.safe_load(f)
        except OSError as exc:
            raise ValueError(f"--params-file {path}: {exc.strerror}") from None
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
            problem = getattr(exc, "problem", None) or type(exc).__name__
            raise ValueError(f"--params-file {path}: not valid YAML{where}: {problem}") from None
        if not isinstance(data, dict):
            raise ValueError(f"--params-file {path}: expected a mapping "
                             "'<node name>: ros__parameters: {...}'")


def run_node(make_node: Callable[[], DelayRlNode], args: list[str] | None = None,
             description: str | None = None) -> int:
    """Init rclpy, spin the node until SIGINT/SIGTERM or shutdown, close it; the exit code.

    ``-h``/``--help`` (outside ``--ros-args``) prints ``description`` (default: the docstring of
    ``make_node``, usually the node class) and exits 0 without touching DDS, as ``ros2 run``
    users expect. A bad ``--params-file``, a malformed ``-p`` or a parameter error raised by
    the node's constructor (``ValueError``, rclpy's ``ParameterException``) is printed as one
    line and gives exit code 2 instead of a traceback. A node that stops itself sets
    ``fatal_error`` (``DelayRlNode.fail``): printed as one line, exit ``fatal_exit_code``.

    Stop signals: rclpy's own handler would shut the context down at once, before the node
    could publish its last words (a learner's zero torque). Here SIGINT and SIGTERM are blocked
    in every thread (before rclpy starts its DDS threads) and taken by one thread with
    ``sigwait``, which wakes the executor through the node's guard condition: the running
    callback finishes, ``close`` runs with the context still valid, then rclpy shuts down.
    """
    argv = sys.argv if args is None else args
    try:
        check_params_files(argv)
        user_args = remove_ros_args(argv)[1:]
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except RCLError as exc:  # rcl rejected the --ros-args (e.g. a malformed -p value)
        print("error: " + " ".join(str(exc).split()), file=sys.stderr)
        return 2
    if "-h" in user_args or "--help" in user_args:
        text = description or getattr(make_node, "__doc__", None) or "ROS 2 node of delay_rl_ros"
        prog = Path(argv[0]).name if argv else "node"
        print(f"usage: ros2 run delay_rl_ros {prog} [--ros-args -p NAME:=VALUE "
              f"--params-file FILE -r FROM:=TO ...]\n\n{inspect.cleandoc(text)}")
        return 0
    signals = _StopSignals()
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:
        print("error: " + " ".join(str(exc).split()), file=sys.stderr)
        return 2
    node: DelayRlNode | None = None
    try:
        node = make_node()
        signals.deliver_to(node)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        spin_through_bad_input(executor, node)
    except (StopRequested, KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError as exc:
        # the context shut down (a node's own try_shutdown) while the executor built a wait set
        if "context is not valid" not in str(exc) and "context is invalid" not in str(exc):
            raise
    except RuntimeError:
        # the same one step later: the executor was taking a message ("Unable to convert call
        # argument"); after a shutdown that is the end of the run, while rclpy is ok an error
        if rclpy.ok():
            raise
    except (ValueError, ParameterException) as exc:
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    finally:
        try:
            if node is not None:
                node.close()
                node.destroy_node()
            rclpy.try_shutdown()
        finally:
            signals.restore()
    if node is not None and node.fatal_error:  # stopped itself (disk full, corrupt bag)
        print(f"error: {' '.join(str(node.fatal_error).split())}", file=sys.stderr)
        return node.fatal_exit_code
    return 0


class StopRequested(BaseException):  # noqa: N818 - a request, not an error
    """Raised out of the executor by the stop guard condition: end the spin, then ``close``."""


class _StopSignals:
    """SIGINT/SIGTERM for the whole process, taken by one thread (``run_node``)."""

    def __init__(self) -> None:
        self._node: DelayRlNode | None = None
        self._pending: int | None = None
        self._lock = threading.Lock()
        # blocked here, before rclpy.init: every thread started later inherits the mask, so
        # the kernel hands these signals to the sigwait thread alone
        signal.pthread_sigmask(signal.SIG_BLOCK, set(STOP_SIGNALS))
        # threads that libraries started at import time (OpenBLAS) do not block them: a signal
        # the kernel hands to one of those reaches this handler in the main thread instead
        # (at its next wake-up, within a timer period), never the default action
        self._previous = {signum: signal.signal(signum, self._handler)
                          for signum in STOP_SIGNALS}
        threading.Thread(target=self._wait, name="stop-signals", daemon=True).start()

    def restore(self) -> None:
        """The process's signal handling as it was (a CLI that ran a node goes on)."""
        with self._lock:
            self._node, self._pending = None, -1  # a late signal finds no node to stop
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, set(STOP_SIGNALS))

    def _wait(self) -> None:
        self._stop(signal.sigwait(set(STOP_SIGNALS)))

    def _handler(self, signum: int, _frame) -> None:
        self._stop(signum)

    def _stop(self, signum: int) -> None:
        with self._lock:
            if self._pending == -1:  # restored: a late signal goes to the process again
                os.kill(os.getpid(), signum)  # (this thread no longer waits for it)
                return
            first, self._pending = self._pending is None, signum
            node = self._node
        if node is not None:
            if first:
                node.request_stop(signum)
        elif threading.current_thread() is threading.main_thread():
            raise KeyboardInterrupt  # before the node exists (rclpy.init, its constructor)

    def deliver_to(self, node: DelayRlNode) -> None:
        with self._lock:
            self._node, pending = node, self._pending
        if pending is not None:
            node.request_stop(pending)


class DelayRlNode(Node):
    """The base of every node of the package (topic_tools' ToolBaseNode is the model).

    It owns what ``run_node`` relies on — ``fatal_error``/``fatal_exit_code`` (``fail``),
    ``callback_errors``, the stop request of a signal (``request_stop``) and ``close`` — and
    the plumbing each node shares: its parameter table (``declare``), its drop counter and its
    ``/diagnostics`` status on a steady timer of ``diagnostics_period`` s (``start_diagnostics``;
    subclasses return the status from ``diagnostic_status``).
    """

    def __init__(self, node_name: str, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.fatal_error: str | None = None
        self.fatal_exit_code = 1
        self.callback_errors = 0
        self.stop_signal: int | None = None
        self.steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self.drops = DropCounter(self)
        self.diagnostics: Diagnostics | None = None
        self._stop_guard = self.create_guard_condition(self._on_stop_request)

    def declare(self, table: ParameterTable, live: LiveChecks | None = None) -> dict[str, Any]:
        """Declare ``table`` (``declare_parameters``); run-time changes reach
        ``on_parameters_changed``."""
        return declare_parameters(self, table, live, self.on_parameters_changed)

    def on_parameters_changed(self, changes: dict[str, Any]) -> None:
        """Checked run-time parameter changes (``live`` parameters of ``declare``)."""

    def start_diagnostics(self, what: str, period: float) -> None:
        """Publish ``diagnostic_status()`` every ``period`` wall s (0: never, only on demand)."""
        check_number("diagnostics_period", 0.0)(period)
        self.diagnostics = Diagnostics(self, what)
        if period > 0:
            self.create_timer(float(period), self.publish_diagnostics, clock=self.steady_clock)

    def diagnostic_status(self) -> tuple[Mapping[str, Any], Mapping[str, int], int | bytes, str]:
        """(values, losses, level, message) of this node's status."""
        return {"dropped_inputs": self.drops.total}, {"inputs dropped": self.drops.total}, \
            DiagnosticStatus.OK, "ok"

    def publish_diagnostics(self) -> None:
        if self.diagnostics is not None:
            values, losses, level, message = self.diagnostic_status()
            self.diagnostics.publish(values, losses, level, message)

    def fail(self, message: str, exit_code: int = 1) -> None:
        """Stop the node on an unrecoverable error: ``run_node`` prints it and exits."""
        if self.fatal_error is None:
            self.fatal_error, self.fatal_exit_code = str(message), int(exit_code)
        self.request_stop(None)

    def request_stop(self, signum: int | None) -> None:
        """Thread-safe: end the spin after the running callback (a signal, ``fail``)."""
        self.stop_signal = signum
        self._stop_guard.trigger()

    def _on_stop_request(self) -> None:
        raise StopRequested(self.stop_signal)

    def close(self) -> None:
        """Last words before the node is destroyed (the context is still valid)."""


class RelayNode(DelayRlNode):
    """The base of the nodes that copy topics of the graph (delay_node, recorder_node): the
    topic discovery, once. ``discover`` runs every ``period`` s (steady clock) until the
    subclass calls ``stop_discovery``; ``publishers`` and ``message_type`` are what it uses to
    find a topic's publishers, its type and (``qos_for_publishers``) the QoS to copy."""

    def start_discovery(self, period: float) -> None:
        if not (isinstance(period, (int, float)) and period > 0):
            raise ValueError(f"parameter 'discovery_period' must be > 0, got {period!r}")
        self._discovery_timer = self.create_timer(float(period), self.discover,
                                                  clock=self.steady_clock)
        self.discover()

    def stop_discovery(self) -> None:
        self._discovery_timer.cancel()

    def discover(self) -> None:
        """Look at the graph for the topics this node copies (subclasses)."""
        raise NotImplementedError

    def publishers(self, topic: str, type_name: str | None = None,
                   others_only: bool = True) -> list:
        """The publishers of ``topic`` (of ``type_name`` if given; ``others_only``: not this
        node's own, e.g. a relay's output on its input's name)."""
        return [i for i in self.get_publishers_info_by_topic(topic)
                if not (others_only and i.node_name == self.get_name()
                        and i.node_namespace == self.get_namespace())
                and (type_name is None or i.topic_type == type_name)]

    def message_type(self, topic: str, types: list[str]) -> tuple[str, type]:
        """The one type of ``topic`` (its publishers offer ``types``) and its class; a
        ``ValueError`` naming the topic when there is not exactly one, or it is unknown."""
        if len(set(types)) != 1:
            raise ValueError(f"{topic} has publishers of {len(set(types))} types "
                             f"{sorted(set(types))}")
        (type_name,) = set(types)
        try:
            return type_name, import_message_type(type_name)
        except ValueError as exc:
            raise ValueError(f"{topic}: {exc}") from None


#: What a callback raises on an input nobody validated: rclpy's own /clock subscription on a
#: negative time (ValueError), a deserialised field of an unexpected type or size.
INPUT_ERRORS = (ValueError, TypeError, IndexError, KeyError, ArithmeticError)


def spin_through_bad_input(executor, node: Node) -> None:
    """``executor.spin()``, but a callback failing on one message (``INPUT_ERRORS``) is logged
    (throttled), counted in ``node.callback_errors`` and the node spins on: no node dies on a
    message, also not on one that rclpy's internals (the ``/clock`` time source) choke on."""
    while True:
        try:
            executor.spin()
            return
        except INPUT_ERRORS as exc:
            node.callback_errors += 1
            node.get_logger().error(
                f"a callback failed on its input and was skipped: {type(exc).__name__}: "
                f"{' '.join(str(exc).split())} ({node.callback_errors} so far)",
                throttle_duration_sec=2.0)


class DropCounter:
    """Counts rejected inputs per reason and warns, throttled, naming what was wrong."""

    def __init__(self, node: Node, throttle_s: float = 2.0) -> None:
        self._node = node
        self._throttle = throttle_s
        self.by_reason: dict[str, int] = {}

    @property
    def total(self) -> int:
        return sum(self.by_reason.values())

    def drop(self, reason: str) -> None:
        self.by_reason[reason] = self.by_reason.get(reason, 0) + 1
        self._node.get_logger().warning(
            f"dropped input: {reason} (dropped so far: {self.total})",
            throttle_duration_sec=self._throttle)


def drain(*queues: tuple[Subscription, Callable], limit: int = 100) -> int:
    """Hand each ``(subscription, callback)`` pair the messages already queued on it, all of
    them in the order DDS received them (across the subscriptions); how many there were.

    rclpy's executor takes one message per wait-set rebuild, which costs ~0.3-0.5 ms of Python
    on a small VM: at 500 Hz a node that fell behind once never catches up. A callback that
    ends with ``drain`` empties the queues in one go, so a backlog costs one executor round
    instead of one per message, and events still reach the node in the order they happened
    (a state and an echo queued together are not reordered). At most ``limit`` per
    subscription. ``take_message`` is what rclpy's own ``wait_for_message`` uses.
    """
    pending: list[tuple[int, int, Callable, object]] = []
    for subscription, callback in queues:
        for _ in range(limit):
            with subscription.handle:
                taken = subscription.handle.take_message(subscription.msg_type,
                                                         subscription.raw)
            if taken is None:
                break
            message, info = taken
            pending.append((info.get("received_timestamp", 0), len(pending), callback, message))
    pending.sort(key=lambda item: item[:2])  # reception order; ties keep the take order
    for _, _, callback, message in pending:
        callback(message)
    return len(pending)


def sensor_qos(depth: int = 10) -> QoSProfile:
    """Best-effort, volatile, keep-last: the sensor-data profile for high-rate joint states."""
    qos = QoSProfile(depth=depth)
    qos.reliability = qos_profile_sensor_data.reliability
    qos.durability = qos_profile_sensor_data.durability
    qos.history = qos_profile_sensor_data.history
    return qos


def clock_qos() -> QoSProfile:
    """The ROS clock QoS (rclcpp's ``ClockQoS``): best effort, volatile, keep last 1.

    What rclpy's ``TimeSource`` subscribes ``/clock`` with (and rosbag2 playback and Gazebo
    publish it with): a late clock message is worthless, so it is never resent or queued.
    """
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


def qos_for_publishers(offered: list, depth: int, *, publisher: bool = False) -> QoSProfile:
    """The QoS to copy the publishers of a topic with (topic_tools' relays, rosbag2's
    ``adapt_request_to_offers``): the one rule of delay_node, recorder_node and replay_node.

    ``offered`` holds the publishers' QoS profiles (anything with ``.reliability`` and
    ``.durability``: ``TopicEndpointInfo.qos_profile``). Reliable only if every publisher is
    reliable, transient-local only if every one is, so that the endpoint matches all of them.
    With no publisher known there is nothing to copy: a subscription is best effort (it matches
    any publisher), a ``publisher`` reliable (it matches any subscriber); both volatile.
    """
    if offered:
        reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
        latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    else:
        reliable, latched = publisher, False
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def import_message_type(type_name: str) -> type:
    """'pkg/msg/Type' (or 'pkg/Type') → the generated Python class; ValueError if unknown.

    The wheels have no ``rosidl_runtime_py``; this is its ``get_message``.
    """
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise ValueError(f"'{type_name}' is not a message type name like 'pkg/msg/Type'")
    pkg, kind, name = parts
    try:
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"message type '{type_name}' is not installed ({exc})") from None


def stamp_to_seconds(stamp) -> float:
    """builtin_interfaces/Time → float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def seconds_to_stamp(t: float, msg_type):
    """Float seconds → builtin_interfaces/Time (``msg_type`` is the Time class)."""
    sec = int(t // 1)
    nanosec = int(round((t - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return msg_type(sec=sec, nanosec=nanosec)


# ------------------------------------------------------------------------------- parameters

#: name → (default, description[, (low, high)]): a node's parameter table; the optional bounds
#: become the descriptor's FloatingPointRange/IntegerRange. A default may be a
#: ``Parameter.Type`` (e.g. ``STRING_ARRAY``) for a list parameter that is unset by default.
ParameterTable = Mapping[str, tuple[Any, str]]
#: name → check of a parameter that may change at run time: returns the value to use (e.g. the
#: float of an int) or raises ``ValueError`` with a one-line reason naming the parameter.
LiveChecks = Mapping[str, Callable[[Any], Any]]


def _wants_float(default: Any) -> bool:
    if isinstance(default, bool):
        return False
    if isinstance(default, float) or default is Parameter.Type.DOUBLE_ARRAY:
        return True
    return (isinstance(default, (list, tuple)) and bool(default)
            and all(isinstance(v, float) for v in default))


def coerce_float(default: Any, value: Any) -> Any:
    """An integer (or integer list) where ``default`` is a float (float list) → float(s).

    The one int → float rule of every node: ``-p alpha:=1`` (or ``alpha: 1`` in YAML, or
    ``ros2 param set ... alpha 1``) means 1.0, as learn-from-bag reads it. Anything else is
    returned unchanged (rclpy's type check or the node's checks then judge it).
    """
    if not _wants_float(default) or isinstance(value, bool):
        return value
    if isinstance(value, int):
        return float(value)
    if (isinstance(value, (list, tuple)) and value
            and all(isinstance(v, int) and not isinstance(v, bool) for v in value)):
        return [float(v) for v in value]
    return value


def declare_parameters(node: Node, table: ParameterTable, live: LiveChecks | None = None,
                       on_change: Callable[[dict[str, Any]], None] | None = None
                       ) -> dict[str, Any]:
    """Declare every parameter of ``table`` on ``node``; their start-up values by name.

    * Types are static (inferred from the defaults); an integer given for a float parameter is
      taken as that float (``coerce_float``), at start-up and at run time.
    * Parameters named in ``live`` may be set at run time: every new value goes through the
      same check as at start-up (a failure refuses the whole set with the check's reason) and
      the accepted values are handed to ``on_change`` after rclpy stored them. All other
      parameters are declared ``read_only``: rclpy refuses to set them at run time, with a
      reason naming the parameter.
    * A declaration rclpy refuses (wrong type) raises ``ValueError`` naming the parameter, so
      ``run_node`` prints one line and exits 2.
    """
    live = dict(live or {})
    unknown = set(live) - set(table)
    if unknown:
        raise KeyError(f"live parameters not in the table: {sorted(unknown)}")
    overrides = getattr(node, "_parameter_overrides", {})  # -p / --params-file values
    values: dict[str, Any] = {}
    for name, (default, description, *bounds) in table.items():
        descriptor = ParameterDescriptor(description=description, read_only=name not in live)
        if bounds:  # shown by `ros2 param describe`, enforced by rclpy at start and at run time
            low, high = bounds[0]
            if isinstance(default, int) and not isinstance(default, bool):
                descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high),
                                                         step=1)]
            else:
                descriptor.floating_point_range = [FloatingPointRange(
                    from_value=float(low), to_value=float(high), step=0.0)]
        unset_list = getattr(default, "ros_type", None)  # core.validation.EmptyList
        if unset_list is not None:
            default = Parameter.Type[unset_list]
        try:
            override = overrides.get(name)
            coerced = (coerce_float(default, override.value) if override is not None
                       else None)
            if override is not None and coerced is not override.value:
                value = node.declare_parameter(name, coerced, descriptor,
                                               ignore_override=True).value
            else:
                value = node.declare_parameter(name, default, descriptor).value
        except ParameterException as exc:
            raise ValueError(f"parameter '{name}': {str(exc).splitlines()[0]}") from None
        if name in live:
            value = live[name](value)
        values[name] = [] if value is None and unset_list is not None else value
    if not live:
        return values

    def coerce_before_set(params: list[Parameter]) -> list[Parameter]:
        out = []
        for param in params:
            entry = table.get(param.name)
            value = coerce_float(entry[0], param.value) if entry is not None else param.value
            out.append(param if value is param.value else Parameter(param.name, value=value))
        return out

    accepted: dict[str, Any] = {}

    def check(params: list[Parameter]) -> SetParametersResult:
        accepted.clear()
        for param in params:
            if param.name not in live:
                continue  # read-only ones never get here (rclpy refuses them first)
            try:
                accepted[param.name] = live[param.name](param.value)
            except (ValueError, TypeError) as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def apply(params: list[Parameter]) -> None:
        changes = {p.name: accepted.get(p.name, p.value) for p in params if p.name in live}
        if changes:
            node.get_logger().info("set at run time: " + ", ".join(
                f"{k}={v}" for k, v in changes.items()))
            if on_change is not None:
                on_change(changes)

    node.add_pre_set_parameters_callback(coerce_before_set)
    node.add_on_set_parameters_callback(check)
    node.add_post_set_parameters_callback(apply)
    return values


def check_number(name: str, low: float = -math.inf, high: float = math.inf,
                 low_open: bool = False, high_open: bool = False) -> Callable[[Any], float]:
    """A live check: a finite number in the given interval (ints accepted), else ValueError."""
    def check(value: Any) -> float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        v = float(value) if ok else math.nan
        ok = ok and math.isfinite(v) and (v > low if low_open else v >= low) and (
            v < high if high_open else v <= high)
        if not ok:
            lo, hi = "(" if low_open else "[", ")" if high_open else "]"
            raise ValueError(f"parameter '{name}' must be a finite number in {lo}{low:g}, "
                             f"{high:g}{hi}, got {value!r}")
        return v
    return check


def check_bool(name: str) -> Callable[[Any], bool]:
    """A live check: a bool, else ValueError."""
    def check(value: Any) -> bool:
        if not isinstance(value, bool):
            raise ValueError(f"parameter '{name}' must be true or false, got {value!r}")
        return value
    return check


# ------------------------------------------------------------------------------- diagnostics

#: ``hardware_id`` of every diagnostic status this package publishes.
HARDWARE_ID = "delay_rl_ros"

_LEVELS = {DiagnosticStatus.OK: "OK", DiagnosticStatus.WARN: "WARN",
           DiagnosticStatus.ERROR: "ERROR", DiagnosticStatus.STALE: "STALE"}


class Diagnostics:
    """One ``/diagnostics`` publisher per node, one status per message, one convention.

    Name ``"<fully qualified node name>: <what>"``, ``hardware_id`` ``HARDWARE_ID``. The level
    is the worst of what the node says (``publish(level=..., message=...)``: e.g. a watchdog)
    and of the loss counters it hands in: any counter in ``losses`` above zero (messages
    dropped, commands lost) makes it at least WARN, named in the message, instead of OK.
    """

    def __init__(self, node: Node, what: str) -> None:
        self._node = node
        self.name = f"{node.get_fully_qualified_name()}: {what}"
        self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)

    def status(self, values: Mapping[str, Any], losses: Mapping[str, int] | None = None,
               level: int = DiagnosticStatus.OK, message: str = "ok") -> DiagnosticStatus:
        """The status (not published): ``level``/``message`` raised to WARN by ``losses``."""
        problems = [f"{n} {what}" for what, n in (losses or {}).items() if n]
        level_byte = int.from_bytes(level, "little") if isinstance(level, bytes) else int(level)
        if problems and level_byte < 1:
            level_byte = 1
        text = "; ".join(([message] if message and message != "ok" or not problems else [])
                         + problems)
        status = DiagnosticStatus(level=bytes([level_byte]), name=self.name, message=text,
                                  hardware_id=HARDWARE_ID)
        status.values = [KeyValue(key=str(k), value=f"{v}") for k, v in values.items()]
        return status

    def publish(self, values: Mapping[str, Any], losses: Mapping[str, int] | None = None,
                level: int = DiagnosticStatus.OK, message: str = "ok", stamp=None
                ) -> DiagnosticStatus:
        """Publish one status (``stamp``: a builtin_interfaces Time; default the node clock)."""
        status = self.status(values, losses, level, message)
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = stamp if stamp is not None else self._node.get_clock().now().to_msg()
        self._pub.publish(arr)
        return status


def level_name(level: int | bytes) -> str:
    """'OK', 'WARN', 'ERROR' or 'STALE' of a DiagnosticStatus level."""
    return _LEVELS.get(level if isinstance(level, bytes) else bytes([int(level)]), str(level))


# ------------------------------------------------------------------------------- real time

_MCL_CURRENT, _MCL_FUTURE = 1, 2


def parse_cpu_list(text: str) -> set[int]:
    """taskset's list syntax: ``""`` (all: no change) → empty set, ``"0,2-3"`` → {0, 2, 3}."""
    cpus: set[int] = set()
    for part in (p.strip() for p in str(text).split(",") if p.strip()):
        low, _, high = part.partition("-")
        try:
            first, last = int(low), int(high) if high else int(low)
        except ValueError:
            raise ValueError(f"parameter 'cpu_affinity' must be a CPU list like '1' or "
                             f"'0,2-3', got {text!r}") from None
        if first < 0 or last < first:
            raise ValueError(f"parameter 'cpu_affinity': bad range {part!r} in {text!r}")
        cpus.update(range(first, last + 1))
    return cpus


def apply_realtime(node: Node, thread: str, priority: int = 0, cpus: str = "",
                   lock_memory: bool = False) -> dict[str, bool]:
    """Real-time settings for the calling thread, as ros2_control's control thread takes them,
    each optional: SCHED_FIFO ``priority`` (1-99; 0 = leave as is), CPU affinity ``cpus`` (a
    CPU list; ``""`` = leave as is) and ``mlockall`` (whole process, current and future
    pages). What the OS refuses (no CAP_SYS_NICE / rtprio limit, no such CPU, RLIMIT_MEMLOCK)
    is a warning naming the setting and the fix; the node runs on without it. Which were
    applied, by name."""
    log = node.get_logger()
    applied = {"thread_priority": False, "cpu_affinity": False, "lock_memory": False}
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            applied["thread_priority"] = True
        except (OSError, AttributeError) as exc:
            log.warning(f"thread_priority {priority}: the {thread} thread cannot use SCHED_FIFO "
                        f"({exc}); it runs with normal scheduling (grant CAP_SYS_NICE or an "
                        "rtprio limit, e.g. '@realtime - rtprio 98' in limits.conf)")
    wanted = parse_cpu_list(cpus)
    if wanted:
        try:
            os.sched_setaffinity(0, wanted)
            applied["cpu_affinity"] = True
        except (OSError, AttributeError) as exc:
            log.warning(f"cpu_affinity '{cpus}': the {thread} thread keeps CPUs "
                        f"{sorted(os.sched_getaffinity(0))} ({exc})")
    if lock_memory:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
            applied["lock_memory"] = True
        else:
            err = ctypes.get_errno()
            log.warning(f"lock_memory: mlockall failed ({os.strerror(err)}); pages may be "
                        "swapped out (raise RLIMIT_MEMLOCK, e.g. '@realtime - memlock "
                        "unlimited' in limits.conf, or grant CAP_IPC_LOCK)")
    if any(applied.values()):
        log.info(f"{thread} thread real-time settings applied: "
                 + ", ".join(k for k, v in applied.items() if v))
    return applied
