"""Recorder benchmark: writer throughput, end-to-end rate without loss over DDS, flat memory.

Three measurements, each in the same run as its baseline:

* ``writer``: :class:`~delay_rl_ros.bag.BagWriter` in-process, JointState-sized raw messages
  (none and zstd), against the bare ``mcap`` library ``Writer`` into memory (what our crash-safe
  file, commit and bookkeeping cost on top).
* ``end_to_end``: a publisher process sends ``sensor_msgs/JointState`` at ``rate`` Hz (reliable,
  depth 10000) over Fast DDS on localhost to a real ``recorder_node`` process; after the stream
  the bag is closed with SIGINT and its message count compared with what was published (zero loss
  is ``lost == 0``). Also reports the achieved publish rate, since Python DDS publishing itself
  can be the limit.
* ``soak``: 1 kHz joint states plus 1 kHz ``Float64MultiArray`` commands for ``duration`` s
  (quick ≈ 20 s, full 10 min); the recorder's RSS is sampled every second (start/end/max and
  the growth over the second half), and losses counted as above.

``python -m delay_rl_ros.bench.speed.recorder publish ...`` is the publisher process (internal).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

JS_TOPIC = "/bench/joint_states"
CMD_TOPIC = "/bench/effort_controller/commands"


def _joint_state_bytes() -> bytes:
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    msg = T["sensor_msgs/msg/JointState"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=2),
                                        frame_id=""),
        name=["shoulder", "elbow"], position=np.array([0.1, 0.2]),
        velocity=np.array([0.3, 0.4]), effort=np.array([0.5, 0.6]))
    return bytes(ts.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


def writer_throughput(n: int) -> dict:
    """Messages/s of BagWriter vs the bare mcap Writer, same payload, same run."""
    import io

    from mcap.writer import CompressionType, Writer

    from delay_rl_ros.bag import BagWriter

    data = _joint_state_bytes()
    out: dict = {"messages": n, "payload_bytes": len(data)}
    with tempfile.TemporaryDirectory(prefix="bench_rec_") as tmp:
        for compression in ("none", "zstd"):
            samples = []
            for rep in range(3):
                w = BagWriter(Path(tmp) / f"{compression}_{rep}", compression=compression)
                ch = w.add_topic(JS_TOPIC, "sensor_msgs/msg/JointState")
                t0 = time.perf_counter()
                for i in range(n):
                    w.write(ch, data, 1_000_000_000 + i * 1000, 1_000_000_000 + i * 1000, i)
                w.close()
                samples.append(time.perf_counter() - t0)
                size = w.mcap_path.stat().st_size
            best = min(samples)
            out[f"bagwriter_{compression}"] = {
                "msgs_per_s_median": n / float(np.median(samples)), "msgs_per_s_best": n / best,
                "us_per_msg_median": float(np.median(samples)) / n * 1e6, "file_bytes": size}
        samples = []
        for _ in range(3):
            buf = io.BytesIO()
            w = Writer(buf, compression=CompressionType.ZSTD)
            w.start("ros2", "bench")
            sid = w.register_schema("sensor_msgs/msg/JointState", "ros2msg", b"")
            cid = w.register_channel(JS_TOPIC, "cdr", sid)
            t0 = time.perf_counter()
            for i in range(n):
                w.add_message(cid, 1_000_000_000 + i * 1000, data, 1_000_000_000 + i * 1000, i)
            w.finish()
            samples.append(time.perf_counter() - t0)
        out["baseline_mcap_writer_zstd_in_memory"] = {
            "msgs_per_s_median": n / float(np.median(samples)),
            "us_per_msg_median": float(np.median(samples)) / n * 1e6}
    return out


# ------------------------------------------------------------------------------------------------
# publisher process
# ------------------------------------------------------------------------------------------------
def _publish_at_rate(js_pub, cmd_pub, rate: float, total: int) -> tuple[int, float, float]:
    """Publish ``total`` stamped states (and commands) at ``rate``: (sent, seconds, max lag).

    Publishes what is due, then sleeps ~1 ms: the rate is kept without a busy-wait that would
    take a whole core from the recorder on a 2-core machine.
    """
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    js = JointState(name=["shoulder", "elbow"], position=[0.0, 0.0], velocity=[0.0, 0.0],
                    effort=[0.0, 0.0])
    cmd = Float64MultiArray(data=[0.0, 0.0])
    n = 0
    lag_max = 0.0
    t0 = time.perf_counter()
    while n < total:
        due = min(total, int((time.perf_counter() - t0) * rate) + 1)
        if due - n > rate * 0.005:
            lag_max = max(lag_max, (due - n) / rate)
        while n < due:
            ns = time.time_ns()
            js.header.stamp.sec, js.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            js.position[0] = float(n)
            js_pub.publish(js)
            if cmd_pub is not None:
                cmd.data[0] = float(n)
                cmd_pub.publish(cmd)
            n += 1
        time.sleep(0.001)
    return n, time.perf_counter() - t0, lag_max


def _publish_main(argv: list[str]) -> int:
    """The publisher process of :func:`live_run`: prints its report as one JSON line."""
    p = argparse.ArgumentParser(prog="recorder-bench-publisher")
    p.add_argument("--rate", type=float, required=True, help="Hz per topic")
    p.add_argument("--duration", type=float, required=True,
                   help="seconds to publish for (required; rate x duration messages per topic)")
    p.add_argument("--commands", action="store_true", help="also publish commands at --rate")
    p.add_argument("--subscribers", type=int, default=1,
                   help="matched subscriptions every topic must have before publishing starts "
                        "(at most 30 s; default %(default)s)")
    a = p.parse_args(argv)

    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from delay_rl_ros.bringup.probe import ProbeNode

    probe = ProbeNode("recorder_bench_publisher", int(os.environ.get("ROS_DOMAIN_ID", "0")))
    node = probe.node
    qos = 10000  # reliable, volatile, keep the last 10000
    js_pub = node.create_publisher(JointState, JS_TOPIC, qos)
    pubs = [js_pub]
    cmd_pub = None
    if a.commands:
        cmd_pub = node.create_publisher(Float64MultiArray, CMD_TOPIC, qos)
        pubs.append(cmd_pub)
    deadline = time.monotonic() + 30.0
    while any(pub.get_subscription_count() < a.subscribers for pub in pubs):
        if time.monotonic() > deadline:
            print(json.dumps({"error": "no subscriber matched within 30 s"}), flush=True)
            return 1
        probe.spin(0.02)
    n, elapsed, lag_max = _publish_at_rate(js_pub, cmd_pub, a.rate,
                                           int(round(a.rate * a.duration)))
    print(json.dumps({"published_per_topic": n, "topics": len(pubs), "elapsed_s": elapsed,
                      "achieved_rate_hz": n / elapsed, "max_lag_s": lag_max}), flush=True)
    # Keep the writers alive until the recorder confirms receipt (reliable resends need them).
    sys.stdin.readline()
    probe.close()
    return 0


# ------------------------------------------------------------------------------------------------
# end-to-end runs
# ------------------------------------------------------------------------------------------------
def _bag_total(folder: Path, topics: tuple[str, ...]) -> int:
    from delay_rl_ros.bag import open_bag

    try:
        with open_bag(folder) as r:
            return sum(t.message_count for n, t in r.topics.items() if n in topics)
    except ValueError:
        return 0


def _watch(rec, pub, topics: tuple[str, ...]):
    """Threads reading the two processes' output: (subscribed, done, report line).

    ``subscribed`` is set once the recorder logs every topic, ``done`` once the publisher has
    printed its report (then in ``report_line[0]``).
    """
    import threading

    subscribed, done = threading.Event(), threading.Event()
    report_line: list[str] = []

    def watch_recorder() -> None:
        seen = set()
        for line in rec.stderr:
            for t in topics:
                if f"recording {t} " in line:
                    seen.add(t)
            if len(seen) == len(topics):
                subscribed.set()

    def watch_publisher() -> None:
        report_line.append(pub.stdout.readline())
        done.set()

    threading.Thread(target=watch_recorder, daemon=True).start()
    threading.Thread(target=watch_publisher, daemon=True).start()
    return subscribed, done, report_line


def _kill_left(*procs) -> None:
    """SIGKILL the process group of each of ``procs`` still running."""
    for p in procs:
        if p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait(5)


def _stop_recorder(rec, out: Path) -> float:
    """SIGINT the recorder; seconds until its bag is finished (metadata.yaml written)."""
    t_sig = time.monotonic()
    os.killpg(rec.pid, signal.SIGINT)
    while not (out / "metadata.yaml").exists() and time.monotonic() - t_sig < 10:
        time.sleep(0.01)
    finish_s = time.monotonic() - t_sig
    rec.wait(timeout=20)
    return finish_s


def _rss_report(rss: list[tuple[float, float]]) -> dict:
    """The recorder's resident memory (MB): start, end, max, growth over the second half."""
    values = [v for _t, v in rss]
    half = [v for t, v in rss if t >= rss[-1][0] / 2]
    return {"start": values[0], "end": values[-1], "max": max(values), "samples": len(values),
            "growth_second_half": (half[-1] - half[0]) if half else 0.0}


def live_run(rate: float, duration: float, commands: bool, rss_every: float | None = None,
             recorder_parameters: dict | None = None) -> dict:
    """Publisher process → recorder_node process; counts, rates, RSS samples, CPU."""
    import psutil

    from delay_rl_ros.bringup.node_processes import node_command
    from delay_rl_ros.graph import NodeSpec
    from delay_rl_ros.processes import spawn
    from delay_rl_ros.ros_env import isolated_ros_env

    env = isolated_ros_env()
    topics = (JS_TOPIC, CMD_TOPIC) if commands else (JS_TOPIC,)
    with tempfile.TemporaryDirectory(prefix="bench_rec_live_") as tmp:
        out = Path(tmp) / "bag"
        rec = spawn(node_command(NodeSpec(
            "recorder_node", "recorder_node", None,
            {"output": str(out), "topic_regex": "^/bench/"} | (recorder_parameters or {}))),
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        pub = spawn(
            [sys.executable, "-m", "delay_rl_ros.bench.speed.recorder", "publish", "--rate",
             str(rate), "--duration", str(duration)] + (["--commands"] if commands else []),
            env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        subscribed, done, report_line = _watch(rec, pub, topics)
        rss: list[tuple[float, float]] = []
        try:
            proc = psutil.Process(rec.pid)
            subscribed.wait(30)
            t_start, cpu0 = time.monotonic(), proc.cpu_times()
            while not done.wait(rss_every or 0.5):
                if rss_every:
                    rss.append((time.monotonic() - t_start, proc.memory_info().rss / 2**20))
            report = json.loads(report_line[0] or "{}")
            if "published_per_topic" not in report:
                raise RuntimeError(f"publisher failed: {report}")
            published = report["published_per_topic"] * report["topics"]
            t_wait = time.monotonic()
            while _bag_total(out, topics) < published and time.monotonic() - t_wait < 20:
                time.sleep(0.25)
            cpu1 = proc.cpu_times()
            if rss_every:
                rss.append((time.monotonic() - t_start, proc.memory_info().rss / 2**20))
            finish_s = _stop_recorder(rec, out)
            recorded = _bag_total(out, topics)
        finally:
            _kill_left(pub, rec)
        size = sum(f.stat().st_size for f in out.glob("*.mcap")) if out.exists() else 0
    busy = (cpu1.user + cpu1.system) - (cpu0.user + cpu0.system)
    result = {
        "target_rate_hz_per_topic": rate, "duration_s": duration, "topics": list(topics),
        "achieved_publish_rate_hz_per_topic": report["achieved_rate_hz"],
        "published": published, "recorded": recorded, "lost": published - recorded,
        "recorded_msgs_per_s": recorded / report["elapsed_s"], "bag_bytes": size,
        "recorder_cpu_percent_of_one_core": 100.0 * busy / max(report["elapsed_s"], 1e-9),
        "recorder_cpu_us_per_msg": busy / max(recorded, 1) * 1e6,
        "sigint_to_finished_bag_s": finish_s,
    }
    if rss:
        result["rss_mb"] = _rss_report(rss)
    return result


def run(quick: bool) -> dict:
    """The suite for ``delay-rl bench recorder``."""
    t0 = time.perf_counter()
    writer = writer_throughput(50_000 if quick else 300_000)
    high = live_run(20_000, 6.0 if quick else 30.0, commands=False)
    soak = live_run(1000, 20.0 if quick else 600.0, commands=True, rss_every=1.0)
    result = {
        "writer": writer,
        "end_to_end_20k": high,
        "soak_1khz_js_and_commands": soak,
        "notes": ("end_to_end: one Python publisher process → recorder_node over Fast DDS "
                  "(localhost, reliable, depth 10000); lost = published − recorded."),
        "wall_s": time.perf_counter() - t0,
    }
    if "rss_mb" in soak:
        result["summary"] = {"rss_mb_start_end_max": [soak["rss_mb"]["start"],
                                                      soak["rss_mb"]["end"],
                                                      soak["rss_mb"]["max"]]}
    return result


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "publish":
        sys.exit(_publish_main(sys.argv[2:]))
    print(json.dumps(run(quick="--quick" in sys.argv), indent=2))
