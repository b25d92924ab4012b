"""Benchmark: publish-period jitter of sim_node's joint_states, against a plain rclpy timer.

For each period h (0.05 s, the paper's step, and 0.002 s) three publishers run in turn, each in
its own process on an isolated DDS domain:

* ``sim_node`` as shipped (tick thread with absolute deadlines, state integrated ahead of the
  deadline, busy-wait margin, SCHED_FIFO priority 50 when permitted),
* ``sim_node`` with ``thread_priority:=0`` (normal scheduling),
* the baseline: a minimal node publishing a JointState from ``create_timer(h)`` on the executor,
  the usual rclpy way (``python -m delay_rl_ros.bench.speed.sim_node --timer-baseline H``).

Send side: ``|period − h|`` of the real publish instants (sim_node: its own histogram, reported in
/diagnostics; baseline: the wall-clock stamp it puts in each message). Receive side: the same of
the arrival times in this (Python) process, which adds DDS and subscriber scheduling jitter.
p50/p99/max in µs, sample counts, and the CPU time the publisher used per wall second.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np

from delay_rl_ros.processes import spawn, stop_process_group
from delay_rl_ros.ros_env import isolated_ros_env

H_PAPER = 0.05
H_FAST = 0.002
REQUIRED_P99_US = 1000.0
MODULE = "delay_rl_ros.bench.speed.sim_node"


def _stats_us(dev_ns: np.ndarray) -> dict[str, float]:
    if dev_ns.size == 0:
        return {"count": 0, "p50_us": float("nan"), "p99_us": float("nan"),
                "max_us": float("nan")}
    d = dev_ns / 1e3
    return {"count": int(d.size), "p50_us": round(float(np.percentile(d, 50)), 1),
            "p99_us": round(float(np.percentile(d, 99)), 1), "max_us": round(float(d.max()), 1)}


def _send_from_diagnostics(d: dict, stamps: np.ndarray, h_ns: int) -> dict[str, Any]:
    """The sim's own send jitter (its /diagnostics) and whether its stamps sit on the grid."""
    steps = np.diff(stamps)
    return {
        "send": {
            "count": int(d.get("period_samples", 0)),
            "p50_us": float(d.get("period_jitter_p50_us", "nan")),
            "p99_us": float(d.get("period_jitter_p99_us", "nan")),
            "max_us": float(d.get("period_jitter_max_us", "nan")),
            "source": "sim_node /diagnostics (whole run, 1 µs bins)",
        },
        "stamps_exact_grid": bool(steps.size and np.all(steps % h_ns == 0)),
        "missing_in_window": int(np.sum(steps // h_ns - 1)) if steps.size else 0,
        "ticks_skipped": int(d.get("ticks_skipped", -1)),
    }


def _measure(cmd: list[str], h: float, periods: int, from_diagnostics: bool) -> dict[str, Any]:
    """Run one publisher process, collect ``periods`` joint states, return the jitter stats."""
    import psutil
    from sensor_msgs.msg import JointState

    from delay_rl_ros.bringup.probe import ProbeNode

    env = isolated_ros_env()
    log = tempfile.TemporaryFile()
    proc = spawn(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    probe = ProbeNode("bench_probe", int(env["ROS_DOMAIN_ID"]))
    probe.spin_step = 0.01
    rx: list[tuple[int, int]] = []
    probe.node.create_subscription(
        JointState, "joint_states",
        lambda m: rx.append((time.monotonic_ns(),
                             m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)), 1000)
    probe.watch_diagnostics()
    try:
        probe.spin_until(lambda: bool(rx) or proc.poll() is not None, 30)
        if not rx:
            log.seek(0)
            raise RuntimeError(f"no joint_states from {cmd}: {log.read()[-2000:]!r}")
        probe.spin(1.0)  # let discovery settle
        rx.clear()
        ps = psutil.Process(proc.pid)
        cpu0, wall0 = sum(ps.cpu_times()[:2]), time.monotonic()
        probe.spin_until(lambda: len(rx) >= periods + 1, periods * h * 1.5 + 5)
        cpu = (sum(ps.cpu_times()[:2]) - cpu0) / (time.monotonic() - wall0)
        if from_diagnostics:
            n_diag = probe.diag_count
            probe.spin_until(lambda: probe.diag_count > n_diag, 3)
    finally:
        stop_process_group(proc)
        log.close()
        probe.close()
    h_ns = int(round(h * 1e9))
    arrivals = np.array([r for r, _ in rx[:periods + 1]], dtype=np.int64)
    stamps = np.array([s for _, s in rx[:periods + 1]], dtype=np.int64)
    result: dict[str, Any] = {
        "received": int(arrivals.size),
        "receive": _stats_us(np.abs(np.diff(arrivals) - h_ns)),
        "publisher_cpu_fraction": round(cpu, 3),
    }
    if from_diagnostics:
        result |= _send_from_diagnostics(probe.diag.get("sim_node", {}), stamps, h_ns)
    else:
        result["send"] = {**_stats_us(np.abs(np.diff(stamps) - h_ns)),
                          "source": "publish instants stamped by the baseline node"}
    return result


def _sim_cmd(h: float, priority: int | None) -> list[str]:
    """sim_node with its built-in defaults (no parameters file), publishing every ``h``."""
    from delay_rl_ros.bringup.node_processes import node_command
    from delay_rl_ros.graph import NodeSpec

    return node_command(NodeSpec("sim_node", "sim_node", None, {
        "publish_period": float(h), "command_timeout": 1.0}
        | ({} if priority is None else {"thread_priority": int(priority)})))


def run(quick: bool) -> dict:
    """Jitter at h = 0.05 s (≥ 600 periods unless quick) and h = 0.002 s; JSON-able dict."""
    plan = [(H_PAPER, 120 if quick else 600), (H_FAST, 1000 if quick else 5000)]
    results = []
    for h, periods in plan:
        variants = [
            ("sim_node", _sim_cmd(h, None), True),
            ("sim_node thread_priority=0", _sim_cmd(h, 0), True),
            ("baseline: rclpy create_timer", [sys.executable, "-m", MODULE,
                                              "--timer-baseline", str(h)], False),
        ]
        for name, cmd, diag in variants:
            r = _measure(cmd, h, periods, diag)
            results.append({"h": h, "periods": periods, "publisher": name, **r})
    paper = next(r for r in results if r["h"] == H_PAPER and r["publisher"] == "sim_node")
    return {
        "suite": "sim_node",
        "quick": quick,
        "metric": "|period - h| of joint_states, microseconds",
        "results": results,
        "requirement": {"h": H_PAPER, "send_p99_limit_us": REQUIRED_P99_US,
                        "send_p99_us": paper["send"]["p99_us"],
                        "met": bool(paper["send"]["p99_us"] <= REQUIRED_P99_US)},
    }


def _timer_baseline(h: float) -> int:
    """A minimal rclpy node publishing JointState from create_timer(h), stamped at publish."""
    from rclpy.node import Node  # the baseline measured: a plain rclpy node and its timer
    from sensor_msgs.msg import JointState

    from delay_rl_ros.nodes.common import run_node

    class TimerBaseline(Node):
        def __init__(self) -> None:
            super().__init__("timer_baseline")
            self.pub = self.create_publisher(JointState, "joint_states", 10)
            self.msg = JointState(name=["joint1", "joint2"], position=[0.0, 0.0],
                                  velocity=[0.0, 0.0], effort=[0.0, 0.0])
            self.create_timer(h, self.tick)

        def tick(self) -> None:
            t = time.time_ns()
            self.msg.header.stamp.sec, self.msg.header.stamp.nanosec = divmod(t, 1_000_000_000)
            self.pub.publish(self.msg)

    return run_node(TimerBaseline, [sys.argv[0]])


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timer-baseline", type=float, metavar="H",
                        help="run the rclpy-timer baseline publisher at period H")
    parser.add_argument("--quick", action="store_true",
                        help="fewer periods: 120 at h = 0.05 s and 1000 at h = 0.002 s (default "
                             "600 and 5000)")
    args = parser.parse_args()
    if args.timer_baseline:
        sys.exit(_timer_baseline(args.timer_baseline))
    import json

    print(json.dumps(run(args.quick), indent=2))
