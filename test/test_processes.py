"""Children that end with their parent (delay_rl_ros.processes), in real processes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import psutil
import pytest

from delay_rl_ros.processes import (
    Interrupted,
    deferred_interrupts,
    raise_interrupted_on,
    spawn,
)

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="PR_SET_PDEATHSIG is Linux's")

# A child that notes SIGTERM in a file and then exits, else sleeps for a minute.
CHILD = textwrap.dedent("""
    import signal, sys, time
    def on_term(signum, frame):
        open(sys.argv[1], "w").write("SIGTERM")
        sys.exit(0)
    signal.signal(signal.SIGTERM, on_term)
    print("ready", flush=True)
    time.sleep(60)
""")


def _wait_gone(pid: int, timeout: float) -> bool:
    try:
        psutil.Process(pid).wait(timeout)
    except psutil.NoSuchProcess:
        pass
    except psutil.TimeoutExpired:
        return False
    return True


def test_spawn_runs_the_command_itself_in_its_own_session():
    proc = spawn([sys.executable, "-c", "import os; print(os.getpid(), os.getsid(0))"],
                 stdout=subprocess.PIPE, text=True)
    out, _ = proc.communicate(timeout=30)
    pid, sid = map(int, out.split())
    assert pid == proc.pid == sid  # exec'd in place: the Popen's pid is the command's
    assert proc.returncode == 0


def test_exit_code_and_arguments_pass_through():
    proc = spawn([sys.executable, "-c", "import sys; print(sys.argv[1:]); sys.exit(3)",
                  "a b", "--", "-p"], stdout=subprocess.PIPE, text=True)
    out, _ = proc.communicate(timeout=30)
    assert out.strip() == "['a b', '--', '-p']" and proc.returncode == 3


def test_child_gets_sigterm_when_its_parent_is_killed(tmp_path: Path):
    marker = tmp_path / "child_got"
    parent_code = textwrap.dedent(f"""
        import subprocess, sys, time
        from delay_rl_ros.processes import spawn
        child = spawn([sys.executable, "-c", {CHILD!r}, {str(marker)!r}],
                      stdout=subprocess.PIPE, text=True)
        assert child.stdout.readline().strip() == "ready"
        print(child.pid, flush=True)
        time.sleep(60)
    """)
    parent = subprocess.Popen([sys.executable, "-c", parent_code], stdout=subprocess.PIPE,
                              text=True)
    child_pid = None
    try:
        child_pid = int(parent.stdout.readline())
        parent.kill()  # SIGKILL: no clean-up of its own can run
        parent.wait(10)
        assert _wait_gone(child_pid, 10), "the child outlived its killed parent"
        assert marker.read_text() == "SIGTERM"
    finally:
        parent.kill()
        if child_pid is not None and psutil.pid_exists(child_pid):
            os.kill(child_pid, signal.SIGKILL)


def test_a_missing_command_is_a_one_line_error():
    proc = spawn(["/no/such/program", "x"], stderr=subprocess.PIPE, text=True)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode != 0
    assert err.strip().count("\n") == 0 and "/no/such/program" in err
    assert "Traceback" not in err


def test_bad_usage_of_the_exec_step_says_how_to_call_it():
    out = subprocess.run([sys.executable, "-m", "delay_rl_ros.processes", "x"],
                         capture_output=True, text=True, timeout=30)
    assert out.returncode != 0 and "usage:" in out.stderr and "Traceback" not in out.stderr


def test_a_termination_signal_raises_interrupted_naming_it():
    previous = signal.getsignal(signal.SIGHUP)
    try:
        raise_interrupted_on(signal.SIGHUP)
        with pytest.raises(Interrupted) as caught:
            os.kill(os.getpid(), signal.SIGHUP)
            time.sleep(1)  # the handler runs at the next bytecode; never reached
        assert caught.value.signum == signal.SIGHUP and str(caught.value) == "SIGHUP"
    finally:
        signal.signal(signal.SIGHUP, previous)


def test_the_last_stop_signal_is_known_even_when_a_c_call_wrapped_it():
    """rclpy's take_message turns an exception raised in the signal handler into a
    RuntimeError (pybind11): bringup asks ``interrupted_by`` which signal it was."""
    from delay_rl_ros.processes import interrupted_by

    previous = signal.getsignal(signal.SIGHUP)
    try:
        raise_interrupted_on(signal.SIGHUP)
        assert interrupted_by() is None
        with pytest.raises(Interrupted):
            os.kill(os.getpid(), signal.SIGHUP)
            time.sleep(1)
        assert interrupted_by() == signal.SIGHUP
        raise_interrupted_on(signal.SIGHUP)  # a new run starts with none
        assert interrupted_by() is None
    finally:
        signal.signal(signal.SIGHUP, previous)


def test_a_deferred_block_finishes_before_the_signal_interrupts():
    """Sent from another thread, as the kernel may deliver Ctrl-C to any thread: the block runs
    to its end, then Interrupted names the signal; outside the block signals act at once."""
    previous = signal.getsignal(signal.SIGHUP)
    steps = []
    try:
        raise_interrupted_on(signal.SIGHUP)
        with pytest.raises(Interrupted) as caught:
            with deferred_interrupts():
                sender = threading.Thread(target=os.kill, args=(os.getpid(), signal.SIGHUP))
                sender.start()
                sender.join()
                time.sleep(0.05)  # many bytecode boundaries: the handler has run by now
                steps.append("after the signal")
            steps.append("never reached")
        assert steps == ["after the signal"] and caught.value.signum == signal.SIGHUP
        with deferred_interrupts():  # nothing held back: nothing raised
            steps.append("quiet")
        with pytest.raises(Interrupted):
            os.kill(os.getpid(), signal.SIGHUP)
            time.sleep(1)
    finally:
        signal.signal(signal.SIGHUP, previous)
