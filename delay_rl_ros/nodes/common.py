"""Small pieces every node shares: process entry point, bad-input accounting, QoS, stamps."""

from __future__ import annotations

import inspect
import sys
from collections.abc import Callable
from pathlib import Path

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from rclpy.subscription import Subscription
from rclpy.utilities import remove_ros_args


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


def run_node(make_node: Callable[[], Node], args: list[str] | None = None,
             description: str | None = None) -> int:
    """Init rclpy, spin the node until Ctrl-C/SIGTERM or shutdown, clean up; exit code.

    ``-h``/``--help`` (outside ``--ros-args``) prints ``description`` (default: the docstring of
    ``make_node``, usually the node class) and exits 0 without touching DDS, as ``ros2 run``
    users expect. A bad ``--params-file``, a malformed ``-p`` or a parameter error raised by
    the node's constructor (``ValueError``, rclpy's ``ParameterException``) is printed as one
    line and gives exit code 2 instead of a traceback. A node that stops itself sets
    ``fatal_error`` (and optionally ``fatal_exit_code``, default 1): printed as one line.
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
    try:
        rclpy.init(args=argv)
    except RCLError as exc:
        print("error: " + " ".join(str(exc).split()), file=sys.stderr)
        return 2
    node = None
    fatal: str | None = None
    try:
        node = make_node()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError as exc:
        # Ctrl-C/SIGTERM race in rclpy: the signal handler invalidates the context while the
        # node is being built or the executor builds one more wait set: a normal shutdown.
        if "context is not valid" not in str(exc) and "context is invalid" not in str(exc):
            raise
    except RuntimeError:
        # The same race one step later: the signal handler shut the context down while the
        # executor was taking a message ("Unable to convert call argument"); after a shutdown
        # that is the end of the run, while rclpy is still ok it is a real error.
        if rclpy.ok():
            raise
    except (ValueError, ParameterException) as exc:
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            fatal = getattr(node, "fatal_error", None)
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    if fatal:  # the node stopped itself on an unrecoverable error (disk full, corrupt bag)
        print(f"error: {' '.join(str(fatal).split())}", file=sys.stderr)
        return int(getattr(node, "fatal_exit_code", 1))
    return 0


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
