"""Real processes over real DDS for the tests: start nodes, probe topics, always clean up.

Every harness gets its own random ``ROS_DOMAIN_ID`` with localhost-only discovery; waits are
polls with timeouts (never fixed sleeps); every started process is stopped (SIGINT, then
SIGKILL) also when the test fails.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from delay_rl_ros.processes import spawn
from delay_rl_ros.ros_env import isolated_ros_env

REPO = Path(__file__).resolve().parents[1]


class NodeProcess:
    """One product executable (``python -m delay_rl_ros.nodes.<name>``) in its own process."""

    def __init__(self, module: str, env: dict[str, str], ros_args: list[str] | None = None,
                 args: list[str] | None = None, log_dir: Path | None = None) -> None:
        self.name = module.rsplit(".", 1)[-1]
        self.killed = False
        log_dir = Path(log_dir or tempfile.mkdtemp(prefix="delay_rl_logs_"))
        self.log_path = log_dir / f"{self.name}-{os.getpid()}-{time.monotonic_ns()}.log"
        self._log = open(self.log_path, "w")  # noqa: SIM115 - closed in stop()
        cmd = [sys.executable, "-m", module, *(args or [])]
        if ros_args:
            cmd += ["--ros-args", *ros_args]
        self.proc = spawn(cmd, env=env, stdout=self._log, stderr=subprocess.STDOUT, cwd=REPO)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def log(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def error_lines(self, timeout: float) -> list[str]:
        """The non-blank lines it logged, once it has exited 2 within ``timeout`` s (bad input:
        the one-line error); AssertionError with its log otherwise."""
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:  # reported by the assertion below
            pass
        assert self.proc.returncode == 2, self.log()
        return [ln for ln in self.log().splitlines() if ln.strip()]

    def kill(self) -> None:
        """SIGKILL, as a crash would (the harness then no longer counts it as a failure)."""
        self.killed = True
        if self.alive():
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5)

    def stop(self, timeout: float = 5.0) -> int:
        """SIGINT, wait, then SIGKILL; returns the exit code."""
        if self.alive():
            try:
                os.killpg(self.proc.pid, signal.SIGINT)
                self.proc.wait(timeout)
            except (subprocess.TimeoutExpired, ProcessLookupError):
                self.kill()
        self._log.close()
        return self.proc.returncode


class RosHarness:
    """An isolated domain, the processes started in it, and an in-test probe node."""

    def __init__(self, domain_id: int | None = None) -> None:
        self.env = isolated_ros_env(domain_id)
        self.domain_id = int(self.env["ROS_DOMAIN_ID"])
        self.processes: list[NodeProcess] = []
        self.context = Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        self.node = Node("test_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def start(self, module: str, ros_args: list[str] | None = None,
              args: list[str] | None = None) -> NodeProcess:
        proc = NodeProcess(module, self.env, ros_args, args)
        self.processes.append(proc)
        return proc

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.01, max(0.0, end - time.monotonic())))

    def wait_for(self, condition: Callable[[], bool], timeout: float, what: str) -> None:
        """Spin the probe until ``condition()`` holds; fail with ``what`` and the logs if not."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if condition():
                return
            self.executor.spin_once(timeout_sec=0.01)
            for p in self.processes:
                if not p.alive() and not p.killed and p.proc.returncode not in (0, None):
                    raise AssertionError(f"{p.name} died (exit {p.proc.returncode}) while "
                                         f"waiting for {what}:\n{p.log()[-3000:]}")
        logs = "\n".join(f"--- {p.name} ---\n{p.log()[-2000:]}" for p in self.processes)
        raise AssertionError(f"timed out after {timeout} s waiting for {what}\n{logs}")

    def close(self) -> None:
        for p in self.processes:
            p.stop()
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
