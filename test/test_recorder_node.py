"""recorder_node over real DDS: what it records, how it ends, what a crash leaves.

* All six interface types (with empty arrays) published by the in-test probe are recorded and
  read back identically by rosbags (folder and bare .mcap), mcap-ros2-support and our reader;
  QoS follows the publishers; a topic that appears later is picked up; an excluded one is not;
  SIGINT finishes the bag (summary + metadata.yaml) within 2 s.
* SIGKILL during a ~200 Hz JointState stream: every message published more than 1 s before the
  kill is in the file, which streaming readers read as is; ``delay-rl bag repair`` indexes it.
* SIGTERM finishes the bag too; an unwritable ``output`` / bad parameter exits 2 with one line.
* Bad input is dropped and counted; ``/diagnostics`` turns WARN naming the dropped count.
* On ``use_sim_time`` before the first /clock, a message is logged at its receive time, not 0.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
import yaml
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap_ros2.reader import read_ros2_messages
from msg_compare import plain
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState, TimeReference
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension, String

from delay_rl_ros.bag import open_bag

pytestmark = pytest.mark.dds
RECORDER = "delay_rl_ros.nodes.recorder_node"
REPO = Path(__file__).resolve().parents[1]
# Test topics live under a unique namespace: the harness picks a random domain among ~100, and
# another test run on this machine may share it (e.g. a sim_node publishing /joint_states).
NS = f"/rt{uuid.uuid4().hex[:8]}"




def stamp(i: int) -> Time:
    return Time(sec=1000 + i, nanosec=17 * i)


def samples(i: int) -> dict[str, object]:
    """One message per topic; even i carry the empty arrays / empty strings."""
    empty = i % 2 == 0
    js = JointState()
    js.header.stamp = stamp(i)
    if not empty:
        js.header.frame_id = "base"
        js.name, js.position, js.velocity, js.effort = ["a", "b"], [0.5 * i, -1.0], [i, 2.0], \
            [0.1, 0.2]
    tref = TimeReference(time_ref=stamp(i + 1), source="" if empty else "sim_node")
    tref.header.stamp = stamp(i)
    arr = Float64MultiArray()
    if not empty:
        arr.layout.dim = [MultiArrayDimension(label="joints", size=2, stride=2)]
        arr.data = [float(i), -0.5]
    diag = DiagnosticArray()
    diag.header.stamp = stamp(i)
    if not empty:
        diag.status = [DiagnosticStatus(level=b"\x01", name="learner", message="ok",
                                        values=[KeyValue(key="k", value=str(i))])]
    return {f"{NS}/joint_states": js, f"{NS}/actuation_echo": tref,
            f"{NS}/learner/control_delay": Float64(data=0.0 if empty else i / 7.0),
            f"{NS}/effort_controller/commands": arr, f"{NS}/diagnostics": diag,
            f"{NS}/chatter": String(data="" if empty else f"msg {i}")}


def bag_counts(folder: Path) -> dict[str, int]:
    """Per-topic counts of the (possibly still growing) bag; {} while it is not readable yet."""
    try:
        with open_bag(folder) as r:
            return {n: t.message_count for n, t in r.topics.items()}
    except ValueError:
        return {}


def finished(folder: Path) -> bool:
    """metadata.yaml is there and the MCAP file has its summary (the bag is closed)."""
    if not (folder / "metadata.yaml").exists():
        return False
    try:
        with open_bag(folder) as r:
            return r.indexed
    except ValueError:
        return False


def stop_with(proc, sig: int) -> float:
    """Send ``sig`` to the recorder's process group; the monotonic time it was sent."""
    os.killpg(proc.proc.pid, sig)
    return time.monotonic()


def test_records_every_type_identically_and_sigint_finishes(ros, tmp_path):
    out = tmp_path / "live"
    rec = ros.start(RECORDER, ros_args=["-p", f"output:={out}", "-p",
                                        f"exclude_regex:=^{NS}/excluded"])
    node = ros.node
    types = {f"{NS}/joint_states": JointState, f"{NS}/actuation_echo": TimeReference,
             f"{NS}/learner/control_delay": Float64,
             f"{NS}/effort_controller/commands": Float64MultiArray,
             f"{NS}/diagnostics": DiagnosticArray, f"{NS}/chatter": String}
    js_topic, chatter = f"{NS}/joint_states", f"{NS}/chatter"
    pubs = {name: node.create_publisher(cls, name, qos_profile_sensor_data
                                        if name == js_topic else QoSProfile(depth=50))
            for name, cls in types.items()}
    excluded = node.create_publisher(String, f"{NS}/excluded_topic", 10)
    ros.wait_for(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 30,
                 "the recorder to subscribe to every probe topic")
    sent: dict[str, list] = {name: [] for name in types}
    windows: dict[str, list[tuple[int, int]]] = {name: [] for name in types}
    for i in range(12):
        for name, msg in samples(i).items():
            before = time.time_ns()
            pubs[name].publish(msg)
            windows[name].append((before, time.time_ns()))
            sent[name].append(plain(msg))
        excluded.publish(String(data="must not be recorded"))
        ros.spin_for(0.005)
    # A topic that appears while the recorder runs.
    late = node.create_publisher(String, f"{NS}/late/topic", 10)
    ros.wait_for(lambda: late.get_subscription_count() > 0, 20,
                 "the recorder to discover the late topic")
    for i in range(5):
        late.publish(String(data=f"late {i}"))
    sent[f"{NS}/late/topic"] = [{"data": f"late {i}"} for i in range(5)]
    ros.wait_for(lambda: all(bag_counts(out).get(n, 0) >= len(v) for n, v in sent.items()), 15,
                 "every published message to be committed to the bag")

    # QoS follows the publishers.
    subs = {name: node.get_subscriptions_info_by_topic(name) for name in (js_topic, chatter)}
    assert subs[js_topic][0].qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
    assert subs[chatter][0].qos_profile.reliability == ReliabilityPolicy.RELIABLE
    assert node.get_subscriptions_info_by_topic(f"{NS}/excluded_topic") == []

    t0 = stop_with(rec, signal.SIGINT)
    ros.wait_for(lambda: finished(out), 2.0, "the bag to be finished after SIGINT")
    finish_s = time.monotonic() - t0
    assert rec.proc.wait(timeout=10) == 0, rec.log()
    assert finish_s < 2.0
    assert "Traceback" not in rec.log()

    mcap = out / f"{out.name}_0.mcap"
    want = {n: v for n, v in sent.items()}

    def by_topic(items):
        got: dict[str, list] = {}
        for topic, value in items:
            if topic in want:
                got.setdefault(topic, []).append(value)
        return got

    for paths in ([out], [mcap]):
        with AnyReader(paths) as r:
            got = by_topic((c.topic, plain(r.deserialize(raw, c.msgtype)))
                           for c, _t, raw in r.messages())
        assert got == want, paths
        assert f"{NS}/excluded_topic" not in {c.topic for c in r.connections}
    assert by_topic((m.channel.topic, plain(m.ros_msg))
                    for m in read_ros2_messages(str(mcap))) == want
    with open_bag(out) as r:
        msgs = list(r.messages())
        assert by_topic((m.topic, plain(r.decode(m))) for m in msgs) == want
        for name in types:
            mine = [m for m in msgs if m.topic == name]
            for m, (before, after) in zip(mine, windows[name], strict=True):
                assert before <= m.publish_time_ns <= after  # publish time = source timestamp
                assert m.publish_time_ns <= m.log_time_ns < m.publish_time_ns + 10**9
        qos = {n: t.offered_qos_profiles[0]["reliability"] for n, t in r.topics.items()
               if n in types}
        assert qos[js_topic] == "best_effort" and qos[chatter] == "reliable"
        assert r.topics[js_topic].type_description_hash.startswith("RIHS01_")
    info = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"


def test_sigkill_keeps_everything_older_than_one_second_and_repair_indexes(ros, tmp_path):
    out = tmp_path / "killed"
    rec = ros.start(RECORDER, ros_args=["-p", f"output:={out}", "-p",
                                        f"topic_regex:=^{NS}/joint"])
    node = ros.node
    pub = node.create_publisher(JointState, f"{NS}/joint_states", QoSProfile(depth=100))
    ros.wait_for(lambda: pub.get_subscription_count() > 0, 30, "the recorder to subscribe")
    published: list[tuple[int, int]] = []  # (counter, wall ns at publish)
    msg = JointState(name=["a", "b"], position=[0.0, 0.0], velocity=[0.0, 0.0], effort=[0.0, 0.0])

    def tick() -> None:
        i = len(published)
        msg.header.stamp = stamp(i)
        msg.position[0] = float(i)
        published.append((i, time.time_ns()))
        pub.publish(msg)

    timer = node.create_timer(0.005, tick)
    ros.spin_for(3.0)  # the stream, not a discovery wait
    kill_ns = time.time_ns()
    rec.kill()
    node.destroy_timer(timer)
    rate = len(published) / 3.0
    assert rate > 120, f"probe published only {rate:.0f} Hz"

    mcap = out / f"{out.name}_0.mcap"
    assert not (out / "metadata.yaml").exists()
    with open_bag(out) as r:
        assert not r.indexed
        got = {int(r.decode(m).position[0]) for m in r.messages()}
    old = {i for i, t in published if t < kill_ns - 1_000_000_000}
    assert len(old) > 250
    assert old <= got, f"lost {len(old - got)} messages older than 1 s: {sorted(old - got)[:10]}"
    assert got <= {i for i, _ in published}
    with open(mcap, "rb") as fh:  # a streaming reader takes the crashed file as it is
        streamed = 0
        try:
            for record in StreamReader(fh).records:
                streamed += type(record).__name__ == "Message"
        except Exception:  # noqa: BLE001 - a torn tail (kill during a write) is allowed
            pass
    assert streamed >= len(old)

    proc = subprocess.run([sys.executable, "-m", "delay_rl_ros.cli.main", "bag", "repair",
                           str(out)], capture_output=True, text=True, cwd=REPO, timeout=60,
                          env=ros.env)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    with open(mcap, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None and summary.chunk_indexes
    assert summary.statistics.message_count == len(got)
    with AnyReader([out]) as r:
        assert sum(1 for _ in r.messages()) == len(got)
    with open_bag(out) as r:
        assert r.indexed and r.message_count == len(got)


def test_sigterm_finishes_the_bag(ros, tmp_path):
    out = tmp_path / "termed"
    rec = ros.start(RECORDER, ros_args=[  # the shipped config, with overrides
        "--params-file", str(REPO / "config" / "recorder_node.yaml"), "-p", f"output:={out}",
        "-p", "compression:=none", "-p", f"topics:=[{NS[1:]}/chatter]"])  # a relative name
    pub = ros.node.create_publisher(String, f"{NS}/chatter", 10)
    other = ros.node.create_publisher(String, f"{NS}/not_listed", 10)
    ros.wait_for(lambda: pub.get_subscription_count() > 0, 30, "the recorder to subscribe")
    for i in range(20):
        pub.publish(String(data=str(i)))
        other.publish(String(data=str(i)))
    ros.wait_for(lambda: bag_counts(out).get(f"{NS}/chatter", 0) == 20, 10,
                 "20 committed messages")
    t0 = stop_with(rec, signal.SIGTERM)
    ros.wait_for(lambda: finished(out), 2.0, "the bag to be finished after SIGTERM")
    assert time.monotonic() - t0 < 2.0
    assert rec.proc.wait(timeout=10) == 0, rec.log()
    with open_bag(out) as r:
        assert [r.decode(m).data for m in r.messages(topics=[f"{NS}/chatter"])] == \
            [str(i) for i in range(20)]
        assert f"{NS}/not_listed" not in r.topics


@pytest.mark.parametrize("args, needle", [
    (["-p", "output:=/proc/delay_rl_forbidden/bag"], "parameter 'output'"),
    (["-p", "compression:=brotli"], "parameter 'compression'"),
    (["-p", "flush_period:=5.0"], "parameter 'flush_period'"),
])
def test_bad_parameters_exit_2_with_one_line(ros, tmp_path, args, needle):
    rec = ros.start(RECORDER, ros_args=["-p", f"output:={tmp_path / 'x'}", *args]
                    if "output" not in args[1] else args)
    assert rec.proc.wait(timeout=30) == 2
    log = rec.log()
    errors = [line for line in log.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and needle in errors[0], log
    assert "Traceback" not in log


def test_disk_full_stops_with_one_line_and_keeps_the_bag_readable(ros, tmp_path):
    mount = tmp_path / "tiny_fs"
    mount.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=512k", "tmpfs", str(mount)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a small tmpfs here (needs root)")
    try:
        out = mount / "bag"
        rec = ros.start(RECORDER, ros_args=["-p", f"output:={out}", "-p", "compression:=none",
                                            "-p", "chunk_size:=100000",
                                            "-p", f"topic_regex:=^{NS}/big"])
        pub = ros.node.create_publisher(String, f"{NS}/big", QoSProfile(depth=100))
        ros.wait_for(lambda: pub.get_subscription_count() > 0, 30, "the recorder to subscribe")
        payload = "x" * 20_000
        timer = ros.node.create_timer(0.01, lambda: pub.publish(String(data=payload)))
        end = time.monotonic() + 30  # publish (spinning the probe) until the recorder gives up
        while rec.alive() and time.monotonic() < end:
            ros.spin_for(0.05)
        ros.node.destroy_timer(timer)
        assert rec.proc.wait(timeout=10) == 1, rec.log()
        log = rec.log()
        assert "Traceback" not in log
        errors = [line for line in log.splitlines() if "No space left on device" in line]
        assert errors and all(str(out) in line for line in errors), log
        with open_bag(out) as r:
            kept = r.message_count
            assert kept > 5
            assert all(r.decode(m).data == payload for m in r.messages())
        with AnyReader([out / f"{out.name}_0.mcap"]) as r:
            assert sum(1 for _ in r.messages()) == kept
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)


def test_bad_input_is_dropped_and_counted_never_fatal(ros, tmp_path):
    from rclpy.parameter import Parameter

    from delay_rl_ros.nodes.recorder_node import RecorderNode, _Recording

    out = tmp_path / "inproc"
    node = RecorderNode(context=ros.context, parameter_overrides=[
        Parameter("output", value=str(out)), Parameter("topic_regex", value="^/nothing$")])
    try:
        channel = node._writer.add_topic(f"{NS}/chatter", "std_msgs/msg/String")
        rec = _Recording(f"{NS}/chatter", "std_msgs/msg/String", String, channel)
        good = b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00"
        node._record(rec, b"\x00\x01", {"received_timestamp": 5})       # shorter than CDR header
        node._record(rec, "not bytes", None)                              # wrong type
        node._record(rec, good, None)                                     # no message info
        node._record(rec, good, {"received_timestamp": 2 * 10**18, "source_timestamp": 10**18,
                                 "publication_sequence_number": 7})
        assert node.drops.total == 2 and rec.count == 2
    finally:
        node.close()
        node.destroy_node()
    with open_bag(out) as r:
        msgs = list(r.messages())
    assert [r.decode(m).data for m in msgs] == ["hi", "hi"]
    assert (msgs[1].log_time_ns, msgs[1].publish_time_ns, msgs[1].sequence) == \
        (2 * 10**18, 10**18, 7)
    assert abs(msgs[0].log_time_ns - time.time_ns()) < 60 * 10**9  # fell back to the wall clock


def test_diagnostics_warn_with_the_dropped_count(ros, tmp_path):
    """The recorder's /diagnostics over DDS: OK while nothing was dropped, then WARN naming the
    two dropped inputs (``nodes.common.Diagnostics``: one name pattern, one hardware_id)."""
    from rclpy.parameter import Parameter

    from delay_rl_ros.nodes.common import HARDWARE_ID, level_name
    from delay_rl_ros.nodes.recorder_node import RecorderNode, _Recording

    name = f"recorder_{uuid.uuid4().hex[:8]}"  # the domain may be shared with another run
    seen: list = []
    ros.node.create_subscription(
        DiagnosticArray, "/diagnostics",
        lambda m: seen.extend(s for s in m.status if s.name == f"/{name}: recorder"), 100)
    node = RecorderNode(name, context=ros.context, parameter_overrides=[
        Parameter("output", value=str(tmp_path / "diag")),
        Parameter("topic_regex", value="^/nothing$"), Parameter("diagnostics_period", value=0.2)])
    ros.executor.add_node(node)
    try:
        ros.wait_for(lambda: seen, 15, "the recorder's first /diagnostics")
        first = seen[-1]
        assert (level_name(first.level), first.message, first.hardware_id) == (
            "OK", "recording", HARDWARE_ID)
        channel = node._writer.add_topic(f"{NS}/chatter", "std_msgs/msg/String")
        rec = _Recording(f"{NS}/chatter", "std_msgs/msg/String", String, channel)
        node._recordings[rec.name] = rec  # as discovery would have registered it
        node._record(rec, b"\x00\x01", {"received_timestamp": 5})  # shorter than a CDR header
        node._record(rec, "not bytes", None)
        node._record(rec, b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00", None)  # kept
        ros.wait_for(lambda: level_name(seen[-1].level) == "WARN", 15,
                     "a WARN after two dropped inputs")
        last = seen[-1]
        values = {kv.key: kv.value for kv in last.values}
        assert "2 inputs dropped" in last.message, last.message
        assert values["dropped_inputs"] == "2" and values["written"] == "1", values
    finally:
        ros.executor.remove_node(node)
        node.close()
        node.destroy_node()


def test_on_sim_time_before_the_first_clock_the_log_time_is_the_receive_time(ros, tmp_path):
    """With use_sim_time, ROS time is 0 until /clock runs: what the recorder got before then
    was logged at 0, and the bag's start with it (analyze's axes showed +1.8e9 s). Now it is
    logged at its receive time (the system clock, where sim time starts)."""
    from rclpy.parameter import Parameter

    from delay_rl_ros.nodes.recorder_node import RecorderNode, _Recording

    out = tmp_path / "simtime"
    node = RecorderNode(context=ros.context, parameter_overrides=[  # never spun: no /clock
        Parameter("output", value=str(out)), Parameter("topic_regex", value="^/nothing$"),
        Parameter("use_sim_time", value=True)])
    try:
        assert node.get_clock().now().nanoseconds == 0
        channel = node._writer.add_topic(f"{NS}/chatter", "std_msgs/msg/String")
        rec = _Recording(f"{NS}/chatter", "std_msgs/msg/String", String, channel)
        good = b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00"
        node._record(rec, good, {"received_timestamp": 1_798_000_000 * 10**9})
        node._record(rec, good, None)  # no receive time either: the wall clock
    finally:
        node.close()
        node.destroy_node()
    with open_bag(out) as r:
        logs = [m.log_time_ns for m in r.messages()]
    assert logs[0] == 1_798_000_000 * 10**9
    assert abs(logs[1] - time.time_ns()) < 60 * 10**9
