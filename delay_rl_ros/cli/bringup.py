"""``delay-rl bringup``: the closed loop (sim → learner → delay → sim) as separate processes.

Starts the installed executables with the parameters in config/, on an isolated DDS domain by
default, waits for discovery, prints a live one-line status, stops every process cleanly on
Ctrl-C or at the end, and writes the episode returns and the measured delay (CSV + PNG).
"""

from __future__ import annotations

import csv
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from delay_rl_ros.cli.main import UsageError
from delay_rl_ros.graph import PACKAGE, NodeSpec, closed_loop_graph
from delay_rl_ros.processes import Interrupted, ignore_signals, raise_interrupted_on, spawn
from delay_rl_ros.ros_env import isolated_ros_env


def register(subparsers) -> None:
    p = subparsers.add_parser("bringup", help="run the live closed loop over DDS",
                              description=__doc__)
    p.add_argument("--delay", type=float, default=0.037, help="command-path delay, s")
    p.add_argument("--jitter", type=float, default=0.0, help="± uniform jitter, s")
    p.add_argument("--duration", type=float, default=60.0, help="wall-clock seconds to run")
    p.add_argument("--real-time-factor", type=float, default=1.0,
                   help="> 1 runs the simulator faster than real time (sim time, /clock)")
    p.add_argument("--algorithm", default="dSARSA(0.92)", help="learner algorithm")
    p.add_argument("--record", metavar="BAG", help="record every topic to this bag folder, "
                   "complete from the first state (learn-from-bag can reproduce the run)")
    p.add_argument("--checkpoint", metavar="CKPT", type=Path,
                   help="the learner resumes from this file if it exists and saves to it")
    p.add_argument("--seed", type=int, default=-1, help="seed of every node (-1: random)")
    p.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID (default: a random one)")
    p.add_argument("--out", type=Path, default=Path("out/bringup"), help="output folder")
    p.add_argument("--discovery-timeout", type=float, default=30.0,
                   help="seconds to wait for the loop to close")
    p.set_defaults(func=run)


def executable_command(exe: str) -> list[str]:
    """Where ``ros2 run`` would find ``exe``; else the venv's script; else ``python -m``."""
    try:
        from ament_index_python.packages import get_package_prefix

        path = Path(get_package_prefix(PACKAGE)) / "lib" / PACKAGE / exe
        if path.is_file() and os.access(path, os.X_OK):
            return [str(path)]
    except Exception:  # noqa: BLE001 - not in an ament index
        pass
    script = Path(sys.executable).with_name(exe)
    if script.is_file():
        return [str(script)]
    found = shutil.which(exe)
    return [found] if found else [sys.executable, "-m", f"delay_rl_ros.nodes.{exe}"]


class Processes:
    """The started nodes; ``stop`` sends SIGINT, waits, then SIGKILLs what is left."""

    def __init__(self, env: dict, log_dir: Path) -> None:
        self.env = env
        self.log_dir = log_dir
        self.procs: list[tuple[NodeSpec, subprocess.Popen, object]] = []

    def start(self, spec: NodeSpec) -> None:
        log = open(self.log_dir / f"{spec.name}.log", "w")  # noqa: SIM115 - closed in stop()
        cmd = [*executable_command(spec.executable), "--ros-args", *spec.ros_args()]
        proc = spawn(cmd, env=self.env, stdout=log, stderr=subprocess.STDOUT,
                     stdin=subprocess.DEVNULL)
        self.procs.append((spec, proc, log))

    def dead(self) -> list[str]:
        return [spec.name for spec, proc, _ in self.procs if proc.poll() is not None]

    def tail(self, name: str, lines: int = 15) -> str:
        path = self.log_dir / f"{name}.log"
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])

    def stop(self, timeout: float = 5.0) -> None:
        """Last started first (bringup starts the sim last and the recorder first): the sim
        stops sending, the learner stops while idle and saves, the recorder gets everything."""
        for _, proc, log in reversed(self.procs):
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
                try:
                    proc.wait(timeout)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait(5)
            log.close()


class Monitor:
    """An in-process probe node: episode returns, the learner's delay estimate, the echo truth."""

    def __init__(self, domain_id: int) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from sensor_msgs.msg import JointState, TimeReference
        from std_msgs.msg import Float64

        from delay_rl_ros.nodes.common import sensor_qos, stamp_to_seconds

        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node("bringup_monitor", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.t0 = time.monotonic()
        self.returns: list[tuple[float, float]] = []
        self.estimates: list[tuple[float, float]] = []
        self.truth: list[tuple[float, float]] = []
        self.joint_states = 0
        n = self.node
        n.create_subscription(Float64, "learner/episode_return",
                              lambda m: self.returns.append((self._t(), m.data)), 100)
        n.create_subscription(Float64, "learner/control_delay",
                              lambda m: self.estimates.append((self._t(), m.data)), 100)
        n.create_subscription(
            TimeReference, "actuation_echo",
            lambda m: self.truth.append((self._t(), stamp_to_seconds(m.header.stamp)
                                         - stamp_to_seconds(m.time_ref))), 100)
        n.create_subscription(JointState, "joint_states", self._on_joint_state, sensor_qos())

    def _t(self) -> float:
        return time.monotonic() - self.t0

    def recorder_reads(self, topics) -> bool:
        """Whether the recorder has subscribed to each of ``topics``."""
        return all(any(i.node_name == "recorder_node"
                       for i in self.node.get_subscriptions_info_by_topic(t)) for t in topics)

    def wait_for(self, condition, deadline: float, failure: str, procs: Processes) -> None:
        """Spin until ``condition()``; a node dying or the deadline passing is a UsageError
        saying ``failure``, with the last lines of the dead nodes' logs (else all of them)."""
        while not condition():
            if procs.dead() or time.monotonic() > deadline:
                names = procs.dead() or [spec.name for spec, _, _ in procs.procs]
                logs = "\n".join(f"--- {n} ---\n{procs.tail(n)}" for n in names)
                raise UsageError(f"{failure} (dead: {procs.dead() or 'none'}):\n{logs}")
            self.spin(0.05)

    def _on_joint_state(self, _msg) -> None:
        self.joint_states += 1

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=max(0.0, min(0.05, end - time.monotonic())))

    def status(self) -> str:
        last = f"{self.returns[-1][1]:.0f}" if self.returns else "-"
        est = self.estimates[-1][1] if self.estimates else math.nan
        return (f"t={self._t():5.1f}s  episodes {len(self.returns):4d}  last return {last:>6}  "
                f"control delay {est * 1e3:5.1f} ms")

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


# Readers before writers; stopped in reverse (``Processes.stop``).
START_ORDER = ("recorder_node", "cmd_delay", "learner_node", "sim_node")
# What the learner and the delay node publish, all in a complete bag from the first command.
RECORDED_FROM_THE_START = ("/command_undelayed", "/command", "/learner/control_delay",
                           "/learner/episode_return", "/learner/effective_action")

# Ctrl-C, ``kill`` and a closed terminal all stop the nodes in order and keep the results.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def run(args) -> int:
    if args.duration <= 0:
        raise UsageError(f"--duration must be > 0, got {args.duration}")
    learner = {"checkpoint": str(args.checkpoint.resolve())} if args.checkpoint else {}
    graph = closed_loop_graph(args.delay, args.jitter, args.real_time_factor, args.algorithm,
                              args.record, args.seed, learner_parameters=learner,
                              monitors=1)  # the Monitor below reads states and echoes
    from delay_rl_ros.core.agents import Method

    Method.parse(args.algorithm)  # one-line error for a bad name before anything starts
    try:
        (args.out / "logs").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {args.out}: {exc.strerror}") from exc
    env = isolated_ros_env(args.domain_id)
    procs = Processes(env, args.out / "logs")
    monitor = Monitor(int(env["ROS_DOMAIN_ID"]))
    stopped_by: int | None = None
    tty = sys.stdout.isatty()
    try:
        # after rclpy.init, which installs handlers of its own
        raise_interrupted_on(*STOP_SIGNALS)
        write_learner_parameters(args.out / "learner_parameters.yaml",
                                 next(s for s in graph if s.name == "learner_node"))
        deadline = time.monotonic() + args.discovery_timeout
        start_order = sorted(graph, key=lambda s: START_ORDER.index(s.name))
        for spec in start_order:
            if spec.name == "sim_node" and args.record:
                # the recorder must read the learner's and the delay's outputs before the
                # first command: DDS gives a late reader none of what was sent before
                monitor.wait_for(lambda: monitor.recorder_reads(RECORDED_FROM_THE_START),
                                 deadline, "the recorder did not subscribe to the learner's "
                                 "topics", procs)
            procs.start(spec)
        print(f"started {', '.join(s.name for s in start_order)} on ROS_DOMAIN_ID="
              f"{env['ROS_DOMAIN_ID']} (logs: {args.out / 'logs'})")
        monitor.wait_for(lambda: monitor.joint_states and monitor.estimates, deadline,
                         "the loop did not close", procs)
        print(f"loop closed after {monitor._t():.1f} s")
        end = time.monotonic() + args.duration
        next_print = 0.0
        while time.monotonic() < end:
            monitor.spin(0.25)
            if procs.dead():
                name = procs.dead()[0]
                raise UsageError(f"{name} stopped unexpectedly:\n{procs.tail(name)}")
            if tty:
                print("\r" + monitor.status(), end="", flush=True)
            elif time.monotonic() >= next_print:
                print(monitor.status(), flush=True)
                next_print = time.monotonic() + 10.0
        if tty:
            print()
    except (Interrupted, KeyboardInterrupt) as stop:
        stopped_by = getattr(stop, "signum", signal.SIGINT)
        print(f"\n{signal.Signals(stopped_by).name}: stopping the nodes")
    finally:
        ignore_signals(*STOP_SIGNALS)
        procs.stop()
        monitor.close()
    summary = write_results(args.out, monitor)
    print(summary)
    return 0 if stopped_by is None else 128 + stopped_by


def write_learner_parameters(path: Path, spec: NodeSpec) -> None:
    """The learner's parameters as a learner_node YAML: ``learn-from-bag --params-file`` then
    rebuilds exactly this run's learner from its bag."""
    import yaml

    params: dict = {}
    if spec.params_file is not None:
        params = yaml.safe_load(spec.params_file.read_text())["learner_node"]["ros__parameters"]
    params |= {k: v for k, v in spec.parameters.items() if k != "use_sim_time"}
    with open(path, "w") as f:
        f.write("# the learner of this bringup run (learn-from-bag --params-file this)\n")
        yaml.safe_dump({"learner_node": {"ros__parameters": params}}, f, sort_keys=False)


def write_results(out: Path, monitor: Monitor) -> str:
    """CSV of returns and delays, a two-panel PNG, and a one-paragraph summary."""
    with open(out / "episode_returns.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["episode", "wall_time_s", "return"])
        w.writerows((i, f"{t:.3f}", r) for i, (t, r) in enumerate(monitor.returns))
    with open(out / "control_delay.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["source", "wall_time_s", "delay_s"])
        w.writerows(("learner_estimate", f"{t:.3f}", d) for t, d in monitor.estimates)
        w.writerows(("sim_echo", f"{t:.3f}", d) for t, d in monitor.truth)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    if monitor.returns:
        r = np.array([v for _, v in monitor.returns])
        ax1.plot(r, ".", alpha=0.4, label="episode")
        win = max(1, len(r) // 10)
        ax1.plot(np.convolve(r, np.ones(win) / win, mode="valid"), label=f"mean of {win}")
        ax1.legend()
    ax1.set_xlabel("episode")
    ax1.set_ylabel("return")
    ax1.set_title("Episode returns")
    if monitor.truth:
        t, d = zip(*monitor.truth, strict=True)
        ax2.plot(t, np.array(d) * 1e3, ".", ms=2, alpha=0.3, label="per command (sim echo)")
    if monitor.estimates:
        t, d = zip(*monitor.estimates, strict=True)
        ax2.plot(t, np.array(d) * 1e3, label="learner estimate (median)")
    ax2.set_xlabel("wall time (s)")
    ax2.set_ylabel("control delay (ms)")
    ax2.set_title("Measured control delay")
    ax2.legend()
    fig.tight_layout()
    fig.savefig(out / "bringup.png", dpi=100)
    plt.close(fig)
    lines = [f"episodes: {len(monitor.returns)}"]
    if len(monitor.returns) >= 5:
        r = np.array([v for _, v in monitor.returns])
        n = max(1, len(r) // 5)
        lines.append(f"mean return, first 20 %: {r[:n].mean():.1f}   "
                     f"last 20 %: {r[-n:].mean():.1f}")
    if monitor.truth:
        d = np.array([v for _, v in monitor.truth])
        lines.append(f"control delay from echoes: median {np.median(d) * 1e3:.2f} ms, "
                     f"p99 {np.percentile(d, 99) * 1e3:.2f} ms")
    if monitor.estimates:
        lines.append(f"learner's last estimate: {monitor.estimates[-1][1] * 1e3:.2f} ms")
    lines.append(f"plot: {out / 'bringup.png'}")
    return "\n".join(lines)
