"""delay_node over real DDS: delay accuracy, any type, run-time delay change, sim time, bad input.

The probe (test process) stamps each JointState with its publish time and measures receipt −
stamp with the DDS reception timestamp of the output sample (``received_timestamp``), so the
test's own executor latency is not part of the measured delay.
"""

from __future__ import annotations

import statistics
import time

import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from ros_harness import NodeProcess
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from delay_rl_ros.nodes.common import check_params_files
from delay_rl_ros.nodes.delay_node import DelayNode
from delay_rl_ros.ros_env import isolated_ros_env

NODE = "delay_rl_ros.nodes.delay_node"
IN, OUT = "/dl_in", "/dl_out"
TARGET = 0.037


def ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def start_delay(ros, *params: str, name: str = "delay_node", remap=True) -> NodeProcess:
    args = [a for p in params for a in ("-p", p)]
    if remap:
        args += ["-r", f"input:={IN}", "-r", f"output:={OUT}"]
    if name != "delay_node":
        args += ["-r", f"__node:={name}"]
    return ros.start(NODE, ros_args=args)


class JointStateProbe:
    """Publishes stamped JointStates into the delay node and records receipt − stamp [s]."""

    def __init__(self, ros, rate_hz: float = 20.0) -> None:
        self.ros = ros
        self.pub = ros.node.create_publisher(JointState, IN, 10)
        self.samples: list[tuple[int, float]] = []  # (stamp ns, latency s)
        self.callback_latency: list[float] = []
        ros.node.create_subscription(JointState, OUT, self._on_out, 10)
        self.timer = ros.node.create_timer(1.0 / rate_hz, self.publish, autostart=False)

    def publish(self) -> None:
        msg = JointState(name=["j1", "j2"], position=[0.1, -0.2], velocity=[0.0, 0.0])
        msg.header.stamp = self.ros.node.get_clock().now().to_msg()
        self.pub.publish(msg)

    def _on_out(self, msg: JointState, info) -> None:
        stamp = ns(msg.header.stamp)
        self.samples.append((stamp, (info["received_timestamp"] - stamp) * 1e-9))
        self.callback_latency.append(
            (self.ros.node.get_clock().now().nanoseconds - stamp) * 1e-9)

    def wait_matched(self) -> None:
        self.ros.wait_for(lambda: self.pub.get_subscription_count() > 0
                          and self.ros.node.count_publishers(OUT) > 0, 20,
                          "delay node matched on input and output")

    def latencies_after(self, t_ns: int) -> list[float]:
        return [lat for stamp, lat in self.samples if stamp > t_ns]


class DiagnosticsProbe:
    def __init__(self, ros, node_name: str = "delay_node") -> None:
        self.latest: dict[str, str] | None = None
        self.stamp_ns: int | None = None
        self._name = f"/{node_name}:"
        ros.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.startswith(self._name):
                self.latest = {kv.key: kv.value for kv in status.values}
                self.stamp_ns = ns(msg.header.stamp)


def set_parameters(ros, node_name: str, **values) -> list:
    client = ros.node.create_client(SetParameters, f"/{node_name}/set_parameters")
    ros.wait_for(client.service_is_ready, 20, "set_parameters service")
    request = SetParameters.Request(
        parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
    future = client.call_async(request)
    ros.wait_for(future.done, 10, "set_parameters response")
    ros.node.destroy_client(client)
    return future.result().results


# -- over DDS --------------------------------------------------------------------------------------
@pytest.mark.dds
@pytest.mark.serial  # a bound of a few ms: alone, after the parallel run
def test_joint_state_delay_median_within_2ms(ros):
    start_delay(ros, f"delay:={TARGET}")
    diag = DiagnosticsProbe(ros)
    probe = JointStateProbe(ros, rate_hz=20.0)
    probe.wait_matched()
    probe.timer.reset()
    ros.wait_for(lambda: len(probe.samples) >= 60, 20, "60 delayed JointStates")
    lat = sorted(lat for _, lat in probe.samples)
    median = statistics.median(lat)
    print(f"receipt - stamp: median {median * 1e3:.3f} ms, p99 {lat[-1] * 1e3:.3f} ms, "
          f"min {lat[0] * 1e3:.3f} ms (probe callback median "
          f"{statistics.median(probe.callback_latency) * 1e3:.3f} ms)")
    assert abs(median - TARGET) < 0.002, f"median {median * 1e3:.3f} ms"
    assert lat[0] >= TARGET  # never early: the delay is added on top of transport
    ros.wait_for(lambda: diag.latest is not None and int(diag.latest["relayed"]) >= 60, 5,
                 "diagnostics counting the relayed messages")
    d = diag.latest
    print({k: d[k] for k in ("received", "relayed", "release_error_p50", "release_error_p99")})
    assert d["type"] == "sensor_msgs/msg/JointState"
    assert int(d["dropped_random"]) == int(d["dropped_overflow"]) == 0
    assert int(d["received"]) >= int(d["relayed"])
    assert 0.0 <= float(d["release_error_p50"]) < 0.002


@pytest.mark.dds
def test_string_relays_with_explicit_type_before_any_publisher(ros):
    start_delay(ros, "delay:=0.01", "type:=std_msgs/msg/String")
    got: list[str] = []
    ros.node.create_subscription(String, OUT, lambda m: got.append(m.data), 10)
    ros.wait_for(lambda: ros.node.count_subscribers(IN) > 0 and ros.node.count_publishers(OUT),
                 20, "relay created from the 'type' parameter without a publisher")
    pub = ros.node.create_publisher(String, IN, 10)
    ros.wait_for(lambda: pub.get_subscription_count() > 0, 20, "String publisher matched")
    timer = ros.node.create_timer(0.05, lambda: pub.publish(String(data="any type, äöü")))
    ros.wait_for(lambda: len(got) >= 3, 10, "Strings relayed")
    timer.cancel()
    assert set(got) == {"any type, äöü"}


@pytest.mark.dds
def test_delay_changes_at_run_time_through_the_parameter_service(ros):
    # Also exercises the ROS-timer release path on the steady clock.
    start_delay(ros, "delay:=0.15", "use_wall_clock:=true", "release_thread:=false",
                "diagnostics_period:=0.2", name="cmd_delay")
    diag = DiagnosticsProbe(ros, "cmd_delay")
    probe = JointStateProbe(ros, rate_hz=20.0)
    probe.wait_matched()
    probe.timer.reset()
    ros.wait_for(lambda: len(probe.samples) >= 8, 20, "messages at delay 0.15")
    before = statistics.median(lat for _, lat in probe.samples)
    assert abs(before - 0.15) < 0.004, before

    results = set_parameters(ros, "cmd_delay", delay=0.05)
    assert results[0].successful, results[0].reason
    changed_ns = ros.node.get_clock().now().nanoseconds
    ros.wait_for(lambda: len(probe.latencies_after(changed_ns)) >= 8, 10, "messages at 0.05")
    after = statistics.median(probe.latencies_after(changed_ns))
    assert abs(after - 0.05) < 0.004, after

    bad = set_parameters(ros, "cmd_delay", delay=-1.0)
    assert not bad[0].successful and "delay" in bad[0].reason
    read_only = set_parameters(ros, "cmd_delay", max_queue=5)
    assert not read_only[0].successful
    ros.wait_for(lambda: diag.latest is not None and diag.latest["delay"] == "0.05"
                 and diag.stamp_ns > changed_ns, 5, "diagnostics reporting delay 0.05")


@pytest.mark.dds
def test_sim_time_release_follows_clock_topic(ros):
    start_delay(ros, "use_sim_time:=true", "delay:=0.2", "diagnostics_period:=0.1")
    sim = {"t": 100.0}
    clock_pub = ros.node.create_publisher(Clock, "/clock", 10)

    def tick() -> None:
        sec = int(sim["t"])
        clock_pub.publish(Clock(clock=Time(sec=sec, nanosec=round((sim["t"] - sec) * 1e9))))

    ros.node.create_timer(0.02, tick)
    diag = DiagnosticsProbe(ros)
    ros.wait_for(lambda: diag.stamp_ns == 100_000_000_000, 20, "node on /clock time 100 s")
    got: list[float] = []
    pub = ros.node.create_publisher(JointState, IN, 10)
    ros.node.create_subscription(JointState, OUT, lambda m: got.append(time.monotonic()), 10)
    ros.wait_for(lambda: pub.get_subscription_count() > 0 and ros.node.count_publishers(OUT),
                 20, "relay matched")
    pub.publish(JointState(name=["j"]))
    ros.spin_for(0.6)  # 0.6 s of wall time, but /clock stands still: nothing may leave
    assert got == []
    sim["t"] = 100.1
    ros.spin_for(0.3)
    assert got == []  # 0.1 s of sim time < delay
    sim["t"] = 100.25
    advanced = time.monotonic()
    ros.wait_for(lambda: len(got) == 1, 5, "release once /clock passed receipt + delay")
    assert got[0] - advanced < 0.5

    # Simulator reset: /clock jumps back; a new message must not wait for the old schedule.
    sim["t"] = 5.0
    ros.wait_for(lambda: diag.stamp_ns is not None and diag.stamp_ns < 6_000_000_000, 5,
                 "node back on /clock time 5 s")
    pub.publish(JointState(name=["j"]))
    ros.spin_for(0.3)
    assert len(got) == 1
    sim["t"] = 5.25
    ros.wait_for(lambda: len(got) == 2, 5, "release after the clock reset")


@pytest.mark.dds
def test_malformed_bytes_are_relayed_verbatim_and_do_not_crash_it(ros):
    proc = start_delay(ros, "delay:=0.01", "diagnostics_period:=0.2")
    diag = DiagnosticsProbe(ros)
    got: list[bytes] = []
    ros.node.create_subscription(JointState, OUT, got.append, 10, raw=True)
    pub = ros.node.create_publisher(JointState, IN, 10)
    ros.wait_for(lambda: pub.get_subscription_count() > 0 and ros.node.count_publishers(OUT),
                 20, "relay matched")
    ros.wait_for(lambda: ros.node.count_subscribers(OUT) and diag.latest is not None
                 and diag.latest["type"], 10, "relay created")
    garbage = b"\x00\x01\x00\x00" + b"\xde\xad\xbe\xef" * 3  # CDR header + nonsense lengths
    valid = serialize_message(JointState(name=["after"]))
    for payload in (garbage, b"\x00\x01\x00\x00\xff\xff\xff\x7f", valid):
        pub.publish(payload)
    ros.wait_for(lambda: len(got) == 3, 10, "all payloads relayed")
    assert got[0] == garbage and got[2][:len(valid)] == valid
    ros.wait_for(lambda: diag.latest is not None and diag.latest["relayed"] == "3", 5,
                 "diagnostics counting 3 relayed")
    assert proc.alive()


def _exit(proc: NodeProcess, timeout: float = 20.0) -> tuple[int, list[str]]:
    proc.proc.wait(timeout)
    lines = [line for line in proc.log().splitlines() if line.strip()]
    return proc.stop(), lines


@pytest.mark.dds
@pytest.mark.parametrize("ros_args, named", [
    (["-p", "delay:=-1.0"], "'delay'"),
    (["-p", "drop_probability:=1.5"], "'drop_probability'"),
    (["-p", "jitter:=abc"], "'jitter'"),
    (["-p", "type:=no_such_pkg/msg/Nope"], "'type'"),
])
def test_bad_parameter_exits_2_with_one_line(ros_args, named, tmp_path):
    proc = NodeProcess(NODE, isolated_ros_env(), ros_args=ros_args, log_dir=tmp_path)
    code, lines = _exit(proc)
    assert code == 2 and len(lines) == 1, lines
    assert lines[0].startswith("error:") and named in lines[0]


@pytest.mark.dds
@pytest.mark.parametrize("text, named", [
    ("delay_node:\n  ros__parameters:\n    delay: -1.0\n", "'delay'"),
    ("delay_node:\n  ros__parameters:\n    delay: [0.1,\n", "bad.yaml"),
])
def test_bad_params_file_exits_2_with_one_line(text, named, tmp_path):
    params = tmp_path / "bad.yaml"
    params.write_text(text)
    proc = NodeProcess(NODE, isolated_ros_env(), ros_args=["--params-file", str(params)],
                       log_dir=tmp_path)
    code, lines = _exit(proc)
    assert code == 2 and len(lines) == 1, lines
    assert lines[0].startswith("error:") and named in lines[0]


# -- in-process, no other processes ----------------------------------------------------------------
def test_payload_shorter_than_cdr_header_is_dropped_and_counted(ros):
    node = DelayNode(context=ros.context, parameter_overrides=[
        Parameter("type", value="std_msgs/msg/String"), Parameter("input_topic", value=IN),
        Parameter("output_topic", value=OUT)])
    try:
        node._on_message(b"\x00\x01", {})
        node._on_message(serialize_message(String(data="ok")), {})
        counts = node.counters()
        assert counts["dropped_malformed"] == 1 and counts["received"] == 2
        deadline = time.monotonic() + 5
        while node.counters()["relayed"] < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert node.counters()["relayed"] == 1
    finally:
        node.close()
        node.destroy_node()


def test_config_yaml_holds_the_node_defaults():
    import yaml
    from ros_harness import REPO

    from delay_rl_ros.core.timing.delay_queue import PARAMETERS

    path = REPO / "config" / "delay_node.yaml"
    check_params_files(["--params-file", str(path)])
    params = yaml.safe_load(path.read_text())["/**"]["ros__parameters"]
    assert params == {name: default for name, (default, _) in PARAMETERS.items()}
