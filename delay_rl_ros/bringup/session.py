"""One run of the closed loop as node processes: start them in order on an isolated DDS
domain, wait until the loop closes, run for a wall duration or a number of episodes with a
status line, stop them in reverse on the end, Ctrl-C, SIGTERM or SIGHUP."""

from __future__ import annotations

import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from delay_rl_ros.bringup.monitor import Monitor
from delay_rl_ros.bringup.node_processes import Processes
from delay_rl_ros.bringup.results import write_learner_parameters
from delay_rl_ros.graph import NodeSpec
from delay_rl_ros.processes import (
    Interrupted,
    ignore_signals,
    interrupted_by,
    raise_interrupted_on,
)
from delay_rl_ros.ros_env import isolated_ros_env

# Readers before writers; stopped in reverse (``Processes.stop``).
START_ORDER = ("recorder_node", "foxglove_node", "cmd_delay", "learner_node", "sim_node")
# What the learner and the delay node publish, all in a complete bag from the first command.
RECORDED_FROM_THE_START = ("/command_undelayed", "/command", "/learner/control_delay",
                           "/learner/episode_return", "/learner/episode_goal_steps",
                           "/learner/effective_action")

# Ctrl-C, ``kill`` and a closed terminal all stop the nodes in order and keep the results.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@dataclass
class LoopRun:
    """What a run left: the monitor's data, the signal that stopped it (None: it ended),
    the wall seconds from start to stop and from the loop closing to the end, and the nodes
    that died during the run (the others were then stopped cleanly)."""

    monitor: Monitor
    stopped_by: int | None
    wall_seconds: float
    closed_after: float
    died: list[str]


def run_loop(graph: list[NodeSpec], out: Path, *, duration: float | None = None,
             episodes: int | None = None, domain_id: int | None = None,
             discovery_timeout: float = 30.0, record: bool = False,
             status_period: float = 10.0) -> LoopRun:
    """Run ``graph`` until ``duration`` wall seconds after the loop closed or ``episodes``
    episode returns, whichever comes first; logs in ``out/logs``. The loop not closing is a
    ``LoopError`` with the nodes' last log lines; a node dying once it ran is named (with its
    exit code and log tail), the others are stopped cleanly and the run's data is kept."""
    if duration is None and episodes is None:
        raise ValueError("run_loop needs a duration or a number of episodes")
    t_start = time.monotonic()
    (out / "logs").mkdir(parents=True, exist_ok=True)
    env = isolated_ros_env(domain_id)
    procs = Processes(env, out / "logs")
    monitor = Monitor(int(env["ROS_DOMAIN_ID"]))
    stopped_by: int | None = None
    died: list[str] = []
    closed_after = 0.0
    tty = sys.stdout.isatty()
    try:
        raise_interrupted_on(*STOP_SIGNALS)  # after rclpy.init, which installs its own
        write_learner_parameters(out / "learner_parameters.yaml",
                                 next(s for s in graph if s.name == "learner_node"))
        closed_after = _close_loop(graph, out, env, procs, monitor, record,
                                   time.monotonic() + discovery_timeout)
        died = _watch(procs, monitor, duration, episodes, status_period, tty)
    except (Interrupted, KeyboardInterrupt, RuntimeError) as stop:
        if isinstance(stop, RuntimeError) and interrupted_by() is None:
            raise  # a real error, not a stop signal that rclpy's C++ call wrapped
        stopped_by = getattr(stop, "signum", None) or interrupted_by() or signal.SIGINT
        print(f"\n{signal.Signals(stopped_by).name}: stopping the nodes")
    finally:
        ignore_signals(*STOP_SIGNALS)
        procs.stop()
        monitor.close()
    return LoopRun(monitor, stopped_by, time.monotonic() - t_start, closed_after, died)


def _close_loop(graph: list[NodeSpec], out: Path, env: dict, procs: Processes,
                monitor: Monitor, record: bool, deadline: float) -> float:
    """Start the nodes in order (the recorder reading before the sim starts), wait for the
    loop to close by ``deadline``; seconds until it closed."""
    start_order = sorted(graph, key=lambda s: START_ORDER.index(s.name))
    for spec in start_order:
        if spec.name == "sim_node" and record:
            # the recorder must read the learner's and the delay's outputs before the
            # first command: DDS gives a late reader none of what was sent before
            monitor.wait_for(lambda: monitor.recorder_reads(RECORDED_FROM_THE_START),
                             deadline, "the recorder did not subscribe to the learner's "
                             "topics", procs)
        procs.start(spec)
    print(f"started {', '.join(s.name for s in start_order)} on ROS_DOMAIN_ID="
          f"{env['ROS_DOMAIN_ID']} (logs: {out / 'logs'})")
    monitor.wait_for(lambda: monitor.joint_states and monitor.estimates, deadline,
                     "the loop did not close", procs)
    closed_after = monitor._t()
    print(f"loop closed after {closed_after:.1f} s")
    return closed_after


def _watch(procs: Processes, monitor: Monitor, duration: float | None, episodes: int | None,
           status_period: float, tty: bool) -> list[str]:
    """Spin until ``duration`` or ``episodes`` with a status line; the nodes that died (the
    run then ends early)."""
    died: list[str] = []
    end = time.monotonic() + (duration if duration is not None else float("inf"))
    next_print = 0.0
    while time.monotonic() < end and (episodes is None or len(monitor.returns) < episodes):
        monitor.spin(0.1)
        if procs.dead():  # a node died: say which and how, stop the others, keep results
            died = procs.dead()
            for name in died:
                print(f"\n{name} stopped unexpectedly (exit {procs.exit_code(name)}); "
                      f"stopping the other nodes:\n{procs.tail(name)}", flush=True)
            break
        if tty:
            print("\r" + monitor.status(), end="", flush=True)
        elif time.monotonic() >= next_print:
            print(monitor.status(), flush=True)
            next_print = time.monotonic() + status_period
    if tty:
        print()
    return died
