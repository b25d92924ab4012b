"""A node's process: ``run_node`` (entry point, exit codes, stop signals) and spinning through
bad input."""

from __future__ import annotations

import inspect
import os
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from delay_rl_ros.nodes.common.base import DelayRlNode, StopRequested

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


def _before_dds(argv: list[str], make_node: Callable[[], DelayRlNode],
                description: str | None) -> int | None:
    """The exit code of a run that ends before rclpy starts (bad arguments, --help), else None."""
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
    return None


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
    code = _before_dds(argv, make_node, description)
    if code is not None:
        return code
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


class _StopSignals:
    """SIGINT/SIGTERM for the whole process, taken by one thread (``run_node``)."""

    def __init__(self) -> None:
        self._node: DelayRlNode | None = None
        self._pending: int | None = None
        self._lock = threading.RLock()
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
        # the main thread may take a signal (this handler) while it holds the lock itself:
        # an RLock, and nothing that signals again while holding it
        with self._lock:
            restored = self._pending == -1
            if not restored:
                first, self._pending = self._pending is None, signum
                node = self._node
        if restored:  # a late signal (a second one, or after run_node): the process's again
            if threading.current_thread() is not threading.main_thread():
                os.kill(os.getpid(), signum)  # (this thread waits for none any more)
            return  # (the main thread: restore() is putting the old handlers back; exit follows)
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
