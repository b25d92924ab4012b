"""The closed loop as restartable processes plus a probe: what the fault benchmarks and tests
run (``bench.faults``, ``test/test_crash_restart.py``, ``test/test_fuzz.py``).

``Stack`` starts the nodes of ``graph.closed_loop_graph`` (the recorder, the delay node, the
learner with a checkpoint, the sim — bringup's order) on an isolated domain, each killable and
restartable by name; ``Probe`` counts what flows (states, commands, echoes with their wall
times) and keeps every node's last ``/diagnostics``.
"""

from __future__ import annotations

import dataclasses
import os
import re
import signal
import subprocess
import time
from pathlib import Path

from sensor_msgs.msg import JointState, TimeReference
from std_msgs.msg import Float64

from delay_rl_ros.analysis.cdr import CdrError, header_stamp_ns
from delay_rl_ros.bringup.node_processes import node_command
from delay_rl_ros.bringup.probe import ProbeNode
from delay_rl_ros.bringup.session import START_ORDER
from delay_rl_ros.core.envs.two_link_arm import PAPER_DELAY
from delay_rl_ros.graph import NodeSpec, closed_loop_graph
from delay_rl_ros.nodes.common import sensor_qos
from delay_rl_ros.processes import spawn, stop_process_group
from delay_rl_ros.ros_env import isolated_ros_env


def _stamp(cdr: bytes) -> float:
    """The header stamp of a stamped message's CDR, in seconds."""
    return header_stamp_ns(cdr) * 1e-9


class Probe(ProbeNode):
    """An in-process node on the stack's domain: counts and times what the nodes exchange."""

    spin_step = 0.02

    def __init__(self, domain_id: int) -> None:
        super().__init__("fault_probe", domain_id)
        self.states: list[tuple[float, float]] = []   # (wall, stamp)
        self.commands: list[float] = []               # wall
        self.echoes: list[float] = []                 # wall
        self.returns: list[float] = []
        self.watch_diagnostics()
        n = self.node
        n.create_subscription(JointState, "joint_states", self._on_state, sensor_qos(1000),
                              raw=True)
        n.create_subscription(JointState, "command_undelayed",
                              lambda _m: self.commands.append(time.monotonic()), 1000, raw=True)
        n.create_subscription(TimeReference, "actuation_echo",
                              lambda _m: self.echoes.append(time.monotonic()), 1000, raw=True)
        n.create_subscription(Float64, "learner/episode_return",
                              lambda m: self.returns.append(m.data), 100)

    def _on_state(self, data: bytes) -> None:
        try:
            self.states.append((time.monotonic(), _stamp(data)))
        except CdrError:  # a fuzzer's random bytes
            pass

    def value(self, node: str, key: str, default: float = float("nan")) -> float:
        try:
            return float(self.diag.get(node, {}).get(key, default))
        except ValueError:
            return default


class Stack:
    """The closed loop's nodes as processes that can be killed and restarted one by one."""

    def __init__(self, out: Path, real_time_factor: float = 1.0, delay: float = PAPER_DELAY,
                 checkpoint_period: float = 2.0, record: bool = True, seed: int = 3,
                 learner_parameters: dict | None = None, sim_parameters: dict | None = None,
                 domain_id: int | None = None) -> None:
        self.out = Path(out)
        (self.out / "logs").mkdir(parents=True, exist_ok=True)
        self.checkpoint = self.out / "learner.ckpt"
        self.bags: list[Path] = []
        learner = {"checkpoint": str(self.checkpoint), "checkpoint_period": checkpoint_period,
                   "table_size": 2**18} | (learner_parameters or {})
        graph = closed_loop_graph(delay, 0.0, real_time_factor, record=self._next_bag() if
                                  record else None, seed=seed, learner_parameters=learner,
                                  sim_parameters=sim_parameters, monitors=1)
        self.specs: dict[str, NodeSpec] = {s.name: s for s in graph}
        self.env = isolated_ros_env(domain_id)
        self.domain_id = int(self.env["ROS_DOMAIN_ID"])
        self.procs: dict[str, subprocess.Popen] = {}
        self.starts: dict[str, int] = {}
        self.started_at: dict[str, float] = {}  # wall (system) time of the last start
        self._logs: list = []

    def _next_bag(self) -> str:
        self.bags.append(self.out / f"bag_{len(self.bags)}")
        return str(self.bags[-1])

    @property
    def names(self) -> list[str]:
        return sorted(self.specs, key=START_ORDER.index)

    def start(self, name: str) -> None:
        spec = self.specs[name]
        if name == "recorder_node" and self.starts.get(name):  # a bag folder must be new
            spec = self.specs[name] = dataclasses.replace(
                spec, parameters=spec.parameters | {"output": self._next_bag()})
        n = self.starts[name] = self.starts.get(name, 0) + 1
        self.started_at[name] = time.time()
        log = open(self.out / "logs" / f"{name}.{n}.log", "w")  # noqa: SIM115 - closed in stop
        self._logs.append(log)
        self.procs[name] = spawn(node_command(spec), env=self.env, stdout=log,
                                 stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)

    def start_all(self) -> None:
        for name in self.names:
            self.start(name)

    def kill(self, name: str) -> None:
        """SIGKILL, as a crash or the OOM killer would."""
        proc = self.procs[name]
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)

    def dead(self) -> list[str]:
        return [n for n, p in self.procs.items() if p.poll() is not None]

    def log(self, name: str) -> str:
        path = self.out / "logs" / f"{name}.{self.starts.get(name, 1)}.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def first_log_delay(self, name: str) -> float | None:
        """Seconds from the last start of ``name`` to its first ROS log line (imports, rclpy,
        parameters, checkpoint, warm-up): how much of a restart is the process starting."""
        m = re.search(r"^\[\w+\] \[(\d+\.\d+)\]", self.log(name), re.MULTILINE)
        return float(m.group(1)) - self.started_at[name] if m and name in self.started_at else None

    def stop(self, timeout: float = 10.0) -> dict[str, int | None]:
        """SIGINT in reverse start order (the sim first, the recorder last); exit codes."""
        codes: dict[str, int | None] = {}
        for name in reversed(self.names):
            proc = self.procs.get(name)
            if proc is None:
                continue
            codes[name] = stop_process_group(proc, timeout)
        for log in self._logs:
            log.close()
        return codes
