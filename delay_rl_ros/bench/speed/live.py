"""Live-stack speed over real DDS (issue 4): learner latency, loop latency, 500 Hz, memory.

* learner observation→command latency inside its process (callback entry → command published),
  as the node measures and reports it on /diagnostics, at 20 Hz and at 500 Hz;
* loop latency: sim measurement instant → command effective at the sim, no injected delay (the
  sim's echoes: effect instant − observation stamp), sim + learner only;
* at 500 Hz: observations the learner missed (gaps in the stamps) and received vs published;
* resident memory (RSS) of every node sampled over the run: start (after warm-up), end, max.

Baseline in the same run: the round trip of a bare JointState from the probe through a
delay_node with zero delay and back (two cross-process hops through a Python node, like the loop
sim → learner → sim).
"""

from __future__ import annotations

import struct
import time

import numpy as np
import psutil
from sensor_msgs.msg import JointState, TimeReference

from delay_rl_ros.bench.stats import summarize
from delay_rl_ros.bringup import Processes
from delay_rl_ros.bringup.probe import ProbeNode
from delay_rl_ros.graph import NodeSpec, config_dir
from delay_rl_ros.nodes.common import sensor_qos, stamp_to_seconds
from delay_rl_ros.ros_env import isolated_ros_env


def echo_stamps(cdr: bytes) -> tuple[float, float]:
    """(header.stamp, time_ref) in seconds from a serialized sensor_msgs/TimeReference.

    CDR: a 4-byte encapsulation header (byte 1: 1 = little endian), then header.stamp
    (int32 sec, uint32 nanosec), header.frame_id (uint32 length incl. NUL, bytes), padding to
    4 bytes, time_ref (int32 sec, uint32 nanosec).
    """
    order = "<" if cdr[1] & 1 else ">"
    sec, nanosec, length = struct.unpack_from(order + "iII", cdr, 4)
    offset = 12 + length  # relative to the end of the encapsulation header
    offset += -offset % 4
    ref_sec, ref_nanosec = struct.unpack_from(order + "iI", cdr, 4 + offset)
    return sec + nanosec * 1e-9, ref_sec + ref_nanosec * 1e-9


class _Probe(ProbeNode):
    """Loop latencies from the echoes, every node's last diagnostics, states received."""

    spin_step = 0.01

    def __init__(self, domain_id: int) -> None:
        super().__init__("bench_probe", domain_id)
        self.loop: list[float] = []
        self.states = 0
        # Raw subscriptions: at 500 Hz a deserialising Python probe takes a good part of a core
        # from the two the measured nodes share; the echo's two stamps are read from the CDR.
        self.node.create_subscription(TimeReference, "actuation_echo", self._on_echo, 1000,
                                      raw=True)
        self.watch_diagnostics()
        self.node.create_subscription(JointState, "joint_states", self._on_state,
                                      sensor_qos(1000), raw=True)

    def _on_echo(self, data: bytes) -> None:
        effect, command = echo_stamps(data)
        self.loop.append(effect - command)

    def _on_state(self, _m) -> None:
        self.states += 1


def _diag_of(probe: _Probe, node_name: str) -> dict[str, str]:
    """The last diagnostics of the node whose name ends in ``node_name``."""
    return next((v for k, v in probe.diag.items() if k.endswith(node_name)), {})


def sample_nodes(procs: Processes, probe: _Probe, rss: dict[str, list[int]],
                 cpu: dict[str, list[tuple[float, float]]], seconds: float) -> None:
    """Spin ``seconds``, sampling each node's memory and (time, user+sys CPU) every 5 s."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        probe.spin(min(5.0, max(0.0, end - time.monotonic())))
        for spec, proc, _ in procs.procs:
            p = psutil.Process(proc.pid)
            rss[spec.name].append(p.memory_info().rss)
            cpu[spec.name].append((time.monotonic(), sum(p.cpu_times()[:2])))


def _closed_loop_report(period: float, seconds: float, probe: _Probe, diag: dict,
                        start_diag: dict, sim: dict, start_sim: dict, states: int,
                        rss: dict, cpu: dict, probe_cpu: float, probe_wall: float) -> dict:
    """The closed loop's record: latency, the learner's compute and misses, memory, CPU."""
    def num(d: dict, key: str) -> float:
        return float(d.get(key, "nan"))

    memory = {name: {"start_mb": v[0] / 2**20, "end_mb": v[-1] / 2**20,
                     "max_mb": max(v) / 2**20, "change_pct": 100 * (v[-1] - v[0]) / v[0]}
              for name, v in rss.items() if v}
    return {
        "period_s": period, "seconds": seconds,
        "loop_latency_sim_measurement_to_effect": summarize(probe.loop, "ms"),
        "learner_compute_us": {"p50": num(diag, "compute_time_us_p50"),
                               "p99": num(diag, "compute_time_us_p99"),
                               "window": "last 500-1000 observations"},
        "learner_received": num(diag, "received") - num(start_diag, "received"),
        "probe_received_joint_states": states,
        "learner_missed_observations": num(diag, "missed_observations")
        - num(start_diag, "missed_observations"),
        "dropped_inputs": num(diag, "dropped_inputs"),
        # Ticks the sim could not publish even late (beyond late_tick_window): not the
        # learner's misses, but they would show up as gaps in its stamps.
        "sim_ticks_skipped": num(sim, "ticks_skipped") - num(start_sim, "ticks_skipped"),
        "memory": memory,
        # Share of one core each node used between the first and the last sample.
        "cpu_percent_of_one_core": {name: 100 * (v[-1][1] - v[0][1]) / (v[-1][0] - v[0][0])
                                    for name, v in cpu.items() if len(v) > 1},
        "probe_cpu_percent_of_one_core": 100 * probe_cpu / probe_wall,
    }


def closed_loop_run(period: float, seconds: float, warmup: float = 5.0,
                    sim_parameters: dict | None = None,
                    extra_nodes: tuple[NodeSpec, ...] = ()) -> dict:
    """sim + learner (no delay node) at ``period``; latency, misses, memory, CPU.
    ``extra_nodes`` run beside them (an observer whose cost on the loop is measured)."""
    env = isolated_ros_env()
    cfg = config_dir()
    episode = 3.0
    specs = [
        NodeSpec("sim_node", "sim_node", cfg / "sim_node.yaml",
                 {"publish_period": period, "seed": 1} | (sim_parameters or {})),
        NodeSpec("learner_node", "learner_node", cfg / "learner_node.yaml",
                 {"control_period": period, "episode_duration": episode, "seed": 1}),
        *extra_nodes,
    ]
    import tempfile
    from pathlib import Path

    procs = Processes(env, Path(tempfile.mkdtemp(prefix="bench_live_")))
    probe = _Probe(int(env["ROS_DOMAIN_ID"]))
    rss: dict[str, list[int]] = {s.name: [] for s in specs}
    cpu: dict[str, list[tuple[float, float]]] = {s.name: [] for s in specs}  # (t, user+sys)
    try:
        for spec in specs:
            procs.start(spec)
        deadline = time.monotonic() + 30
        while not probe.loop and time.monotonic() < deadline:
            probe.spin(0.1)
        probe.spin(warmup)
        probe.loop.clear()
        start_diag = dict(_diag_of(probe, "learner_node"))
        start_sim = dict(_diag_of(probe, "sim_node"))
        states0 = probe.states
        me = psutil.Process()
        cpu0, wall0 = sum(me.cpu_times()[:2]), time.monotonic()
        sample_nodes(procs, probe, rss, cpu, seconds)
        probe_cpu, probe_wall = sum(me.cpu_times()[:2]) - cpu0, time.monotonic() - wall0
        probe.spin(1.5)  # one more diagnostics period
        diag, sim = _diag_of(probe, "learner_node"), _diag_of(probe, "sim_node")
        states = probe.states - states0
    finally:
        procs.stop()
        probe.close()

    return _closed_loop_report(period, seconds, probe, diag, start_diag, sim, start_sim, states,
                               rss, cpu, probe_cpu, probe_wall)


def relay_baseline(seconds: float, rate_hz: float = 50.0) -> dict:
    """Round trip probe → delay_node (delay 0) → probe for stamped JointStates."""
    import tempfile
    from pathlib import Path

    env = isolated_ros_env()
    procs = Processes(env, Path(tempfile.mkdtemp(prefix="bench_relay_")))
    probe = _Probe(int(env["ROS_DOMAIN_ID"]))
    rtt: list[float] = []
    transport: list[float] = []  # relay publish → DDS reception at the probe (one hop)
    dispatch: list[float] = []  # DDS reception → the probe's callback (rclpy executor)
    clock = probe.node.get_clock()

    def on_pong(m, info) -> None:
        now_ns = clock.now().nanoseconds  # system time, like the DDS stamps
        rtt.append(now_ns * 1e-9 - stamp_to_seconds(m.header.stamp))
        source, received = info.get("source_timestamp", 0), info.get("received_timestamp", 0)
        if 0 < source <= received <= now_ns:
            transport.append((received - source) * 1e-9)
            dispatch.append((now_ns - received) * 1e-9)

    probe.node.create_subscription(JointState, "pong", on_pong, 100)
    pub = probe.node.create_publisher(JointState, "ping", 10)
    try:
        procs.start(NodeSpec("delay_node", "relay", None,
                             {"input_topic": "ping", "output_topic": "pong",
                              "type": "sensor_msgs/msg/JointState"}))
        deadline = time.monotonic() + 30
        while (pub.get_subscription_count() == 0 or not probe.node.count_publishers("pong")) \
                and time.monotonic() < deadline:
            probe.spin(0.05)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            m = JointState(name=["joint1", "joint2"], position=[0.0, 0.0],
                           velocity=[0.0, 0.0], effort=[0.0, 0.0])
            m.header.stamp = clock.now().to_msg()
            pub.publish(m)
            probe.spin(1.0 / rate_hz)
        probe.spin(0.2)
    finally:
        procs.stop()
        probe.close()
    return summarize(rtt[10:], "ms") | {
        "one_hop_dds_transport": summarize(transport[10:], "ms"),
        "executor_dispatch": summarize(dispatch[10:], "ms")}


def cold_call_baseline(n: int = 200) -> dict:
    """What an idle gap costs on this machine, with no ROS: a 4-element numpy check, called
    back to back and 50 ms apart (the learner's 20 Hz spacing). On a VM whose caches and TLB
    are evicted by other tenants between calls, the second is many times the first; the
    learner's observation→command path pays the same factor on every library it touches."""
    def tiny(values: tuple[float, ...]) -> bool:
        return bool(np.all(np.isfinite(np.array(values))))

    out = {}
    for name, gap in (("back_to_back", 0.0), ("50ms_apart", 0.05)):
        times = []
        for k in range(n if gap == 0 else n // 2):
            t0 = time.perf_counter()
            tiny((0.1 * k, 0.2, 0.3, 0.4))
            times.append(time.perf_counter() - t0)
            if gap:
                time.sleep(gap)
        out[name] = summarize(times[5:], "us")
    out["ratio_p50"] = out["50ms_apart"]["median"] / out["back_to_back"]["median"]
    return out


def learner_in_process(period: float, n: int) -> dict:
    """The learner node's observation→command time inside its process (callback entry → command
    published), with observations ``period`` s apart (0: back to back)."""
    from delay_rl_ros.bench.in_process import InProcessNodes
    from delay_rl_ros.nodes.learner_node import LearnerNode

    nodes = InProcessNodes()
    node = nodes.make(LearnerNode, "reset_service:=''", "seed:=1")
    rng = np.random.default_rng(0)
    try:
        for k in range(n):
            m = JointState(name=["joint1", "joint2"], position=list(rng.uniform(-3, 3, 2)),
                           velocity=[0.1, 0.2], effort=[0.0, 0.0])
            t = k * 0.05
            m.header.stamp.sec, m.header.stamp.nanosec = int(t), int(round((t % 1) * 1e9))
            node._on_joint_state(m)  # noqa: SLF001 - the callback is what is measured
            if period:
                time.sleep(period)
        times = node.compute_times[-min(len(node.compute_times), n - n // 10):]
    finally:
        nodes.close()
    return summarize(times, "us") | {"period_s": period}


def run(quick: bool = False) -> dict:
    seconds_20 = 20.0 if quick else 60.0
    seconds_500 = 20.0 if quick else 60.0
    out = {"targets": {"learner_p50_us": 200, "learner_p99_us": 1000,
                       "loop_p50_ms": 1.5, "loop_p99_ms": 4.0,
                       "missed_at_500hz": 0, "rss_change_pct": 5}}
    out["machine_cold_call"] = cold_call_baseline(100 if quick else 400)
    n = 300 if quick else 1200
    out["learner_in_process"] = {
        "back_to_back": learner_in_process(0.0, n),
        "at_500hz": learner_in_process(0.002, n),
        "at_20hz": learner_in_process(0.05, n // 4 if quick else n // 2),
    }
    out["baseline_relay_round_trip"] = relay_baseline(10.0 if quick else 30.0)
    out["at_20hz"] = closed_loop_run(0.05, seconds_20)
    out["at_500hz"] = closed_loop_run(0.002, seconds_500)
    if not quick:
        out["memory_10min_20hz"] = closed_loop_run(0.05, 600.0, warmup=30.0)["memory"]
    return out
