"""delay_node timing: end-to-end delay, release error and CPU, release thread vs ROS timer.

Each case starts a real ``delay_node`` process on an isolated DDS domain; an in-process probe
publishes stamped ``sensor_msgs/JointState`` into it and measures, per message, DDS reception
time at the probe − stamp (so the probe's executor is not counted). The node itself reports its
release error (actual − scheduled send time) in /diagnostics. Cases:

* ``relay_delay0`` — baseline measured in the same run: delay 0, i.e. transport in + relay +
  transport out; ``delay_37ms_*`` should sit 37 ms above it.
* ``delay_37ms_thread_20hz`` — the default release thread (timed wait + short yield-spin).
* ``delay_37ms_timer_20hz`` — ``release_thread:=false``: a ROS timer re-armed per message.
* ``delay_37ms_thread_1khz`` — the default at 1 kHz input (37 messages held at a time).
* ``delay_37ms_thread_1khz_nospin`` — the same without the final yield-spin: what the spin
  costs in CPU and buys in precision.
"""

from __future__ import annotations

import statistics
import tempfile
from pathlib import Path

import psutil
from sensor_msgs.msg import JointState

from delay_rl_ros.bench.stats import summarize
from delay_rl_ros.bringup.node_processes import Processes
from delay_rl_ros.bringup.probe import ProbeNode
from delay_rl_ros.core.envs.two_link_arm import PAPER_DELAY
from delay_rl_ros.graph import NodeSpec
from delay_rl_ros.ros_env import isolated_ros_env

IN, OUT = "/bench_delay_in", "/bench_delay_out"


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _spin_until(probe: ProbeNode, condition, timeout: float, what: str) -> None:
    if not probe.spin_until(condition, timeout):
        raise RuntimeError(f"delay_node bench: timed out waiting for {what}")


def run_case(delay: float, rate_hz: float, seconds: float, params: dict) -> dict:
    """One delay_node process, one probe; latency summary, node diagnostics and node CPU."""
    env = isolated_ros_env()
    spec = NodeSpec("delay_node", "delay_node", None,
                    {"delay": float(delay), "diagnostics_period": 0.5} | params,
                    {"input": IN, "output": OUT})
    logs = tempfile.TemporaryDirectory(prefix="bench_delay_node_")
    procs = Processes(env, Path(logs.name))
    procs.start(spec)
    probe = ProbeNode("delay_bench_probe", int(env["ROS_DOMAIN_ID"]))
    probe.spin_step = 0.01
    node = probe.node
    latencies: list[float] = []

    def on_out(msg: JointState, info) -> None:
        latencies.append((info["received_timestamp"] - _ns(msg.header.stamp)) * 1e-9)

    try:
        pub = node.create_publisher(JointState, IN, 10)
        node.create_subscription(JointState, OUT, on_out, 10)
        probe.watch_diagnostics()
        _spin_until(probe, lambda: pub.get_subscription_count() > 0
                    and node.count_publishers(OUT) > 0, 30, "the delay node to match")
        msg = JointState(name=["j1", "j2"], position=[0.0, 0.0], velocity=[0.0, 0.0])

        def tick() -> None:
            msg.header.stamp = node.get_clock().now().to_msg()
            pub.publish(msg)

        cpu = psutil.Process(procs.procs[0][1].pid)
        cpu.cpu_percent()
        timer = node.create_timer(1.0 / rate_hz, tick)
        probe.spin(seconds)
        timer.cancel()
        node_cpu = cpu.cpu_percent()
        _spin_until(probe, lambda: "delay_node" in probe.diag, 5, "diagnostics")
        diag = probe.diag["delay_node"]
        return {
            "delay_s": delay, "rate_hz": rate_hz,
            "params": params,
            "receipt_minus_stamp": summarize(latencies, "ms"),
            "added_over_delay_ms_median": (statistics.median(latencies) - delay) * 1e3,
            "node_release_error": {k: float(diag[f"release_error_{k}"]) * 1e3
                                   for k in ("p50", "p99", "max")} | {"unit": "ms"},
            "node_counters": {k: int(diag[k]) for k in (
                "received", "relayed", "dropped_random", "dropped_overflow", "queue_depth")},
            "node_cpu_percent": node_cpu,
        }
    finally:
        procs.stop()
        probe.close()
        logs.cleanup()


def run(quick: bool) -> dict:
    """All cases; ``quick`` runs each for 3 s instead of 15 s."""
    seconds = 3.0 if quick else 15.0
    return {
        "relay_delay0": run_case(0.0, 20.0, seconds, {}),
        "delay_37ms_thread_20hz": run_case(PAPER_DELAY, 20.0, seconds, {}),
        "delay_37ms_timer_20hz": run_case(PAPER_DELAY, 20.0, seconds, {"release_thread": False}),
        "delay_37ms_thread_1khz": run_case(PAPER_DELAY, 1000.0, seconds, {}),
        "delay_37ms_thread_1khz_nospin": run_case(PAPER_DELAY, 1000.0, seconds,
                                                  {"release_spin_max": 0.0}),
    }
