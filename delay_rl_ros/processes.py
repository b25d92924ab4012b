"""Processes: children that end with their parent, and signals that stop a run in order.

``delay-rl bringup``, the benchmarks and the test harness start each node in its own session, so
a terminal's Ctrl-C reaches only the parent, which then stops its nodes in order. When the parent
dies without that clean-up (SIGKILL, a crash, an out-of-memory kill) its nodes would run on: a
learner commanding an arm nobody watches, a simulator loading the machine under the next
benchmark. :func:`spawn` asks Linux to send the child SIGTERM when its parent dies
(``prctl(PR_SET_PDEATHSIG)``, kept across ``exec``); rclpy nodes shut down cleanly on SIGTERM, so
the recorder still closes its bag.

The setting is made in a small ``python -m delay_rl_ros.processes`` step that then ``exec``s
the command (same pid), not in a ``preexec_fn``, which is unsafe in a process with DDS threads.
Linux sends the signal when the *thread* that started the child ends: call :func:`spawn` from the
main thread. Elsewhere than Linux, :func:`spawn` only starts the new session.

A long run turns termination signals into :class:`Interrupted` (:func:`raise_interrupted_on`)
so that they stop it as Ctrl-C does: children stopped in order, finished results kept, exit
code 128 + the signal (``delay-rl bringup``: SIGINT, SIGTERM, SIGHUP; ``delay-rl experiment``:
SIGINT, SIGTERM).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import sys
from collections.abc import Sequence

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
PARENT_DEATH_SIGNAL = signal.SIGTERM
RUN_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)  # what stops an experiment, sweep or train


def spawn(cmd: Sequence[str], **popen_kwargs) -> subprocess.Popen:
    """``subprocess.Popen(cmd)`` in a new session; the child gets SIGTERM when this process dies."""
    cmd = [str(c) for c in cmd]
    if sys.platform.startswith("linux"):
        cmd = [sys.executable, "-m", __name__, str(os.getpid()), "--", *cmd]
    return subprocess.Popen(cmd, start_new_session=True, **popen_kwargs)


def stop_process_group(proc: subprocess.Popen, timeout: float = 5.0) -> int | None:
    """SIGINT to ``proc``'s process group (a clean rclpy shutdown), wait ``timeout``; SIGKILL
    what is left. Returns the exit code, or None if it had to be killed."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)
            return None
    return proc.returncode


def interrupt_and_read(proc: subprocess.Popen, timeout: float = 10.0) -> str:
    """SIGINT to ``proc`` (a child that prints its result when interrupted, started with
    ``stdout=PIPE``), then what it printed; SIGKILL if it has not ended within ``timeout``."""
    proc.send_signal(signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return out


def exec_bound_to_parent(parent_pid: int, cmd: Sequence[str]) -> None:
    """Set the parent-death signal, check the parent is still ``parent_pid``, then exec ``cmd``."""
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, int(PARENT_DEATH_SIGNAL), 0, 0, 0) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"prctl(PR_SET_PDEATHSIG): {os.strerror(err)}")
    if os.getppid() != parent_pid:  # the parent died before the setting took effect
        raise SystemExit(f"processes: parent {parent_pid} ended before {cmd[0]} started")
    os.execvp(cmd[0], list(cmd))


class Interrupted(Exception):  # noqa: N818 - a signal, not an error
    """Raised in the main thread by a termination signal; ``signum`` names which."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


_received: list[int] = []  # the stop signals raised since raise_interrupted_on
_deferring: list[int] = []  # non-empty inside deferred_interrupts(); the signals held back


def _raise_interrupted(signum: int, _frame) -> None:
    _received.append(int(signum))
    if _deferring:
        _deferring.append(int(signum))
        return
    raise Interrupted(signum)


@contextlib.contextmanager
def deferred_interrupts():
    """A block that a stop signal does not cut: :class:`Interrupted` is raised on leaving it.

    Blocking the signal in the main thread (``pthread_sigmask``) is not enough: the kernel
    hands a process-directed signal (Ctrl-C, ``kill``) to any thread that does not block it
    (a pool's or a timer's), and Python then runs the handler in the main thread between two
    bytecodes anyway, e.g. between writing a run's rows and recording that run.
    """
    _deferring.append(0)
    try:
        yield
    finally:
        held = _deferring[1:]
        _deferring.clear()
    if held:
        raise Interrupted(held[-1])


def raise_interrupted_on(*signums: int) -> None:
    """From now on each of ``signums`` raises :class:`Interrupted` in the main thread."""
    _received.clear()
    for signum in signums:
        signal.signal(signum, _raise_interrupted)


def interrupted_by() -> int | None:
    """The last stop signal raised since :func:`raise_interrupted_on` (None: none). A signal
    that lands inside a C extension's call (rclpy's ``take_message``) comes back wrapped as a
    ``RuntimeError`` by pybind11, not as :class:`Interrupted`: this tells the two apart."""
    return _received[-1] if _received else None


def ignore_signals(*signums: int) -> None:
    """While stopping: a second Ctrl-C must not leave children running or a file half written."""
    for signum in signums:
        signal.signal(signum, signal.SIG_IGN)


def main(argv: Sequence[str] | None = None) -> None:
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) < 3 or args[1] != "--" or not args[0].isdigit():
        raise SystemExit("usage: python -m delay_rl_ros.processes PARENT_PID -- COMMAND...")
    try:
        exec_bound_to_parent(int(args[0]), args[2:])
    except OSError as exc:
        raise SystemExit(f"processes: cannot run {args[2]}: {exc.strerror or exc}") from exc


if __name__ == "__main__":
    main()
