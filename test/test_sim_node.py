"""sim_node over real DDS: joint states, stamped commands and echoes, drops, watchdog, reset,
parameters from YAML, /clock faster than real time."""

import contextlib
import math
import time
from pathlib import Path

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, TimeReference
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

pytestmark = pytest.mark.dds

SIM = "delay_rl_ros.nodes.sim_node"
REPO = Path(__file__).resolve().parents[1]
MS = 1_000_000
START = [0.5, -0.3, 0.0, 0.0]
H_A = 0.02
TIMEOUT_A = 0.2
NAMES_A = ["shoulder", "elbow"]


def ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def ns_to_time(t: int) -> Time:
    return Time(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000)


# The ROS clock QoS (best effort) as rclpy's TimeSource reads /clock; depth to keep them all.
CLOCK_READER = QoSProfile(depth=200, reliability=ReliabilityPolicy.BEST_EFFORT)


class Collector:
    """Records (publish instant, message) per topic on the probe node.

    The publish instant is the DDS source timestamp (system clock, ns): when the sim sent it,
    which a stall of this test process does not shift (its own reception time would)."""

    def __init__(self, ros, topics):
        self.ros = ros
        self.msgs = {name: [] for name in topics}
        self._subs = [
            ros.node.create_subscription(msg_type, name, self._cb(name),
                                         CLOCK_READER if name == "/clock" else 200)
            for name, msg_type in topics.items()
        ]

    def _cb(self, name):
        def cb(msg, info):
            self.msgs[name].append((info["source_timestamp"], msg))
        return cb

    def __getitem__(self, name):
        return self.msgs[name]

    def close(self):
        for sub in self._subs:
            self.ros.node.destroy_subscription(sub)


SETTLE_S = 0.5
"""Discovery can deliver the very first samples late or out of step; judge the stream after."""


def steady(entries, settle_s=SETTLE_S):
    """The (publish instant, msg) entries sent ``settle_s`` or more after the first one."""
    return [e for e in entries if e[0] >= entries[0][0] + settle_s * 1e9] if entries else []


def diag_values(msg: DiagnosticArray) -> dict[str, str]:
    return {kv.key: kv.value for kv in msg.status[0].values}


def publisher(ros, msg_type, topic):
    pub = ros.node.create_publisher(msg_type, topic, 10)
    ros.wait_for(lambda: pub.get_subscription_count() > 0, 15, f"sim subscribed to {topic}")
    return pub


@contextlib.contextmanager
def probing(ros, topics, msg_type, topic):
    """A ``Collector`` of ``topics`` and a ``publisher`` of ``msg_type`` on ``topic``, both
    destroyed afterwards."""
    col = Collector(ros, topics)
    pub = publisher(ros, msg_type, topic)
    try:
        yield col, pub
    finally:
        ros.node.destroy_publisher(pub)
        col.close()


def publish_until(ros, pub, msg, condition, timeout, what, interval=0.1):
    """Publish ``msg`` every ``interval`` until ``condition()``: a best-effort reader may drop
    the first samples of a writer it has not matched yet (the writer matches first)."""
    end = time.monotonic() + timeout
    while True:
        pub.publish(msg)
        try:
            ros.wait_for(condition, min(interval, max(0.0, end - time.monotonic())), what)
            return
        except AssertionError:
            if time.monotonic() >= end:
                raise


def command(names, effort, stamp_ns):
    msg = JointState()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.name = list(names)
    msg.effort = [float(v) for v in effort]
    return msg


@pytest.fixture(scope="module")
def sim_a(tmp_path_factory):
    """One sim for most tests: parameters from a YAML file, h = 20 ms, custom joint names."""
    from ros_harness import RosHarness

    params = tmp_path_factory.mktemp("sim") / "sim.yaml"
    params.write_text(
        "sim_node:\n  ros__parameters:\n"
        f"    publish_period: {H_A}\n"
        f"    command_timeout: {TIMEOUT_A}\n"
        f"    joint_names: {NAMES_A}\n"
        f"    start_state: {START}\n"
        "    diagnostics_period: 0.25\n"
        "    drop_warn_period: 0.0\n")
    ros = RosHarness()
    proc = ros.start(SIM, ["--params-file", str(params)])
    try:
        yield ros, proc
    finally:
        ros.close()


# --- tests on the shared sim (file order matters: the first sees the untouched start state) --

def test_params_file_joint_states_rate_and_fields(sim_a):
    ros, _ = sim_a
    col = Collector(ros, {"joint_states": JointState})
    try:
        ros.wait_for(lambda: col["joint_states"], 15, "first joint state")
        ros.spin_for(SETTLE_S + 1.2)
        received = steady(col["joint_states"])
        msgs = [m for _, m in received]
        stamps = np.array([ns(m.header.stamp) for m in msgs])
        assert set(np.diff(stamps)) == {int(H_A * 1e9)}  # exact grid, nothing lost
        assert np.all(stamps % int(H_A * 1e9) == 0)
        # At the configured rate: the stamps advance as fast as the wall clock, 50 per second.
        rx = np.array([t for t, _ in received])
        assert len(msgs) >= 1.0 / H_A
        assert abs((stamps[-1] - stamps[0]) - (rx[-1] - rx[0])) < 0.1e9
        msgs = [m for _, m in col["joint_states"]]
        for m in msgs:
            assert list(m.name) == NAMES_A
            assert len(m.velocity) == 2 and len(m.effort) == 2
            # At rest with zero torque the arm stays exactly at the configured start state.
            np.testing.assert_array_equal(list(m.position) + list(m.velocity), START)
            assert list(m.effort) == [0.0, 0.0]
        # Stamped at the measurement instant: sent shortly after it (same host clock).
        lag = [(rx - ns(m.header.stamp)) / 1e9 for rx, m in col["joint_states"]]
        assert 0 <= min(lag) and np.median(lag) < 0.02
    finally:
        col.close()


def test_stamped_command_echo_and_clamped_effort(sim_a):
    ros, _ = sim_a
    with probing(ros, {"joint_states": JointState, "actuation_echo": TimeReference},
                 JointState, "command") as (col, pub):
        ros.wait_for(lambda: col["joint_states"], 10, "joint states")
        obs_stamp = ns(col["joint_states"][-1][1].header.stamp)
        sent = time.time_ns()
        # Names permuted; shoulder torque beyond its 1.5 Nm limit.
        publish_until(ros, pub, command(["elbow", "shoulder"], [-0.5, 3.0], obs_stamp),
                      lambda: any(ns(m.time_ref) == obs_stamp for _, m in col["actuation_echo"]),
                      5, "echo of the command")
        received, echo = next((rx, m) for rx, m in col["actuation_echo"]
                              if ns(m.time_ref) == obs_stamp)
        effect = ns(echo.header.stamp)
        assert sent <= effect <= received
        assert echo.source == "sim_node"
        ros.wait_for(lambda: ns(col["joint_states"][-1][1].header.stamp) >= effect, 5,
                     "a joint state after the effect instant")
        after = next(m for _, m in col["joint_states"] if ns(m.header.stamp) >= effect)
        assert ns(after.header.stamp) - effect < H_A * 1e9
        assert list(after.effort) == [1.5, -0.5]  # clamped, in joint_names order
        before = [m for _, m in col["joint_states"] if ns(m.header.stamp) < effect]
        assert before and list(before[-1].effort) == [0.0, 0.0]


def test_float64multiarray_command_unstamped_echo(sim_a):
    ros, _ = sim_a
    with probing(ros, {"joint_states": JointState, "actuation_echo": TimeReference},
                 Float64MultiArray, "effort_controller/commands") as (col, pub):
        sent = time.time_ns()
        publish_until(ros, pub, Float64MultiArray(data=[0.25, -0.75]),
                      lambda: any(m.source == "unstamped" for _, m in col["actuation_echo"]), 5,
                      "echo of the Float64MultiArray command")
        rx, echo = next((rx, m) for rx, m in col["actuation_echo"] if m.source == "unstamped")
        assert ns(echo.time_ref) == 0
        effect = ns(echo.header.stamp)
        assert sent <= effect <= rx
        ros.wait_for(lambda: any(ns(m.header.stamp) >= effect for _, m in col["joint_states"]),
                     5, "joint state after the effect")
        after = next(m for _, m in col["joint_states"] if ns(m.header.stamp) >= effect)
        assert list(after.effort) == [0.25, -0.75]


def test_bad_commands_are_dropped_counted_and_the_node_lives_on(sim_a):
    ros, proc = sim_a
    col = Collector(ros, {"actuation_echo": TimeReference, "/diagnostics": DiagnosticArray})
    pub = publisher(ros, JointState, "command")
    arr = publisher(ros, Float64MultiArray, "effort_controller/commands")
    nan, inf = float("nan"), float("inf")
    bad = [
        command([], [nan, 0.1], 1 * MS),
        command(["shoulder", "elbow"], [0.1, inf], 2 * MS),
        command([], [0.1, 0.2, 0.3], 3 * MS),
        command(["shoulder", "elbow"], [0.1], 4 * MS),
        command(["shoulder", "wrist"], [0.1, 0.2], 5 * MS),
        command(["shoulder", "shoulder"], [0.1, 0.2], 6 * MS),
    ]
    try:
        # First make sure the sim's readers have matched both writers (echoes come back).
        primer = time.time_ns()
        publish_until(ros, pub, command([], [0.0, 0.0], primer),
                      lambda: any(ns(m.time_ref) == primer for _, m in col["actuation_echo"]),
                      5, "echo of the primer command")
        n_unstamped = sum(m.source == "unstamped" for _, m in col["actuation_echo"])
        publish_until(ros, arr, Float64MultiArray(data=[0.0, 0.0]),
                      lambda: sum(m.source == "unstamped" for _, m in col["actuation_echo"])
                      > n_unstamped, 5, "echo of the primer array")
        for msg in bad:
            pub.publish(msg)
        arr.publish(Float64MultiArray(data=[0.1]))
        arr.publish(Float64MultiArray(data=[nan, 0.1]))
        good = time.time_ns()
        pub.publish(command([], [0.1, 0.1], good))  # still served after the bad ones
        ros.wait_for(lambda: any(ns(m.time_ref) == good for _, m in col["actuation_echo"]), 5,
                     "echo of the good command after the bad ones")
        expected = {
            "dropped: command: non-finite effort": 2,
            "dropped: command: wrong length": 2,
            "dropped: command: unknown joint name": 1,
            "dropped: command: duplicate joint name": 1,
            "dropped: effort_controller/commands: wrong length": 1,
            "dropped: effort_controller/commands: non-finite effort": 1,
        }

        def counted():
            if not col["/diagnostics"]:
                return False
            values = diag_values(col["/diagnostics"][-1][1])
            return all(int(values.get(k, 0)) >= n for k, n in expected.items())

        ros.wait_for(counted, 5, "drop counters in /diagnostics")
        values = diag_values(col["/diagnostics"][-1][1])
        assert int(values["dropped_total"]) >= 8
        assert col["/diagnostics"][-1][1].status[0].level == b"\x01"  # WARN
        assert not any(ns(m.time_ref) < 10 * MS for _, m in col["actuation_echo"]
                       if m.source == "sim_node")  # the bad commands' stamps: no echo
        assert proc.alive()
        assert "dropped input: command: non-finite effort" in proc.log()
    finally:
        ros.node.destroy_publisher(pub)
        ros.node.destroy_publisher(arr)
        col.close()


def test_watchdog_zeroes_torque_after_the_command_source_stops(sim_a):
    ros, proc = sim_a
    with probing(ros, {"joint_states": JointState, "actuation_echo": TimeReference,
                       "/diagnostics": DiagnosticArray}, JointState, "command") as (col, pub):
        sent = []

        def send():
            t = time.time_ns()
            sent.append(t)
            pub.publish(command(["shoulder", "elbow"], [0.8, 0.4], t))

        source = ros.node.create_timer(0.02, send)
        ros.wait_for(lambda: len(sent) >= 15, 5, "commands sent")
        ros.node.destroy_timer(source)  # the command source stops (a learner killed)
        last_sent = sent[-1]
        ros.wait_for(lambda: any(ns(m.time_ref) == last_sent for _, m in col["actuation_echo"]),
                     5, "echo of the last command")
        last_effect = max(ns(m.header.stamp) for _, m in col["actuation_echo"])
        deadline = last_effect + int(TIMEOUT_A * 1e9)
        ros.wait_for(lambda: ns(col["joint_states"][-1][1].header.stamp) > deadline + H_A * 1e9,
                     5, "joint states past the watchdog deadline")
        states = [m for _, m in col["joint_states"] if ns(m.header.stamp) >= last_effect]
        held = [m for m in states if ns(m.header.stamp) < deadline]
        assert held and all(list(m.effort) == [0.8, 0.4] for m in held)
        zero = next(m for m in states if list(m.effort) == [0.0, 0.0])
        assert deadline <= ns(zero.header.stamp) <= deadline + H_A * 1e9
        ros.wait_for(lambda: col["/diagnostics"] and diag_values(
            col["/diagnostics"][-1][1])["watchdog_state"] == "tripped", 5,
            "watchdog_state tripped in /diagnostics")
        assert "watchdog: no valid command" in proc.log()


def test_reset_returns_to_the_configured_start_state(sim_a):
    ros, proc = sim_a
    with probing(ros, {"joint_states": JointState}, JointState, "command") as (col, pub):
        client = ros.node.create_client(Trigger, "/sim_node/reset")
        try:
            def moved():
                return col["joint_states"] and abs(
                    col["joint_states"][-1][1].position[0] - START[0]) > 0.01

            publish_until(ros, pub, command([], [1.5, -1.0], time.time_ns()), moved, 5,
                          "the arm moving away from the start state")
            # No command in flight any more: the watchdog has zeroed the torque.
            ros.wait_for(lambda: list(col["joint_states"][-1][1].effort) == [0.0, 0.0], 5,
                         "the watchdog to stop the torque")
            ros.wait_for(client.service_is_ready, 10, "reset service")
            future = client.call_async(Trigger.Request())
            ros.wait_for(future.done, 5, "reset response")
            answered = time.time_ns()
            assert future.result().success
            assert "reset to" in future.result().message
            ros.wait_for(lambda: ns(col["joint_states"][-1][1].header.stamp) > answered, 5,
                         "joint state after the reset")
            after = [m for _, m in col["joint_states"] if ns(m.header.stamp) > answered]
            for m in after:
                np.testing.assert_array_equal(list(m.position) + list(m.velocity), START)
                assert list(m.effort) == [0.0, 0.0]
            assert proc.alive()
        finally:
            ros.node.destroy_client(client)


# --- tests with their own sim --------------------------------------------------------------

def test_defaults_from_the_shipped_yaml(ros):
    ros.start(SIM, ["--params-file", str(REPO / "config" / "sim_node.yaml")])
    col = Collector(ros, {"joint_states": JointState})
    ros.wait_for(lambda: len(steady(col["joint_states"])) >= 8, 15,
                 "8 joint states at the default rate")
    msgs = [m for _, m in steady(col["joint_states"])]
    assert all(list(m.name) == ["joint1", "joint2"] for m in msgs)
    assert set(np.diff([ns(m.header.stamp) for m in msgs])) == {50 * MS}
    x = np.array(list(msgs[0].position) + list(msgs[0].velocity))
    assert np.all(np.abs(x[:2]) <= math.pi) and np.all(x[2:] == 0.0)  # random start, at rest


def test_one_millisecond_period(ros):
    proc = ros.start(SIM, ["-p", "publish_period:=0.001"])
    col = Collector(ros, {"joint_states": JointState, "/diagnostics": DiagnosticArray})
    ros.wait_for(lambda: col["joint_states"], 15, "first joint state")
    ros.spin_for(SETTLE_S + 1.0)
    received = steady(col["joint_states"])
    elapsed = (received[-1][0] - received[0][0]) / 1e9
    assert elapsed > 0.8
    assert len(received) >= 0.6 * elapsed / 0.001, len(received)  # python probe, 2 shared cores
    stamps = np.array([ns(m.header.stamp) for _, m in received])
    steps = np.diff(stamps)
    assert np.all(steps % MS == 0) and np.all(steps > 0)
    assert np.mean(steps == MS) > 0.9
    ros.wait_for(lambda: col["/diagnostics"], 3, "diagnostics")
    values = diag_values(col["/diagnostics"][-1][1])
    assert int(values["states_published"]) > 900
    assert proc.alive()


def test_bad_yaml_value_exits_2_with_one_line(ros, tmp_path):
    params = tmp_path / "bad.yaml"
    params.write_text("sim_node:\n  ros__parameters:\n    publish_period: -0.05\n")
    proc = ros.start(SIM, ["--params-file", str(params)])
    lines = proc.error_lines(20)
    assert len(lines) == 1, lines
    assert "publish_period" in lines[0] and "-0.05" in lines[0]


def test_real_time_factor_5_publishes_clock(ros):
    ros.start(SIM, ["-p", "real_time_factor:=5.0", "-p", "command_timeout:=1.0"])
    col = Collector(ros, {"/clock": Clock, "joint_states": JointState,
                          "/diagnostics": DiagnosticArray})
    ros.wait_for(lambda: len(col["/clock"]) > 5 and col["joint_states"], 15, "/clock")
    (offer,) = [i.qos_profile for i in ros.node.get_publishers_info_by_topic("/clock")]
    assert (offer.reliability, offer.durability) == (ReliabilityPolicy.BEST_EFFORT,
                                                     DurabilityPolicy.VOLATILE)  # clock QoS
    n0 = len(col["/clock"])
    ros.spin_for(1.5)
    clocks = col["/clock"][n0:]
    wall = np.array([rx for rx, _ in clocks], dtype=np.float64) / 1e9
    sim = np.array([ns(m.clock) for _, m in clocks], dtype=np.float64) / 1e9
    assert np.all(np.diff(sim) > 0), "non-monotonic /clock (another publisher on the domain?)"
    slope = np.polyfit(wall - wall[0], sim - sim[0], 1)[0]
    assert 4.5 < slope < 5.5, slope
    # /clock often enough for sim-time timers: every 10 ms of sim time (2 ms of wall time).
    assert len(clocks) > 0.5 * 1.5 * 5 / 0.01
    received = list(col["joint_states"])
    states = [m for _, m in received]
    steps = np.diff([ns(m.header.stamp) for m in states])
    last_rx = received[-1][0]
    ros.wait_for(lambda: col["/diagnostics"] and col["/diagnostics"][-1][0] > last_rx, 3,
                 "diagnostics after the last state")
    skipped = int(diag_values(col["/diagnostics"][-1][1])["ticks_skipped"])
    # h in sim time; a tick the sim could not make in time is skipped and counted, never lost.
    assert np.all(steps % (50 * MS) == 0), steps
    assert np.sum(steps // (50 * MS) - 1) <= skipped, (steps, skipped)
    # States at 5 / h per wall second: their stamps advance 5x as fast as their arrivals.
    rx = [t for t, _ in received]
    stamp_span = ns(states[-1].header.stamp) - ns(states[0].header.stamp)
    assert 4.5 < stamp_span / (rx[-1] - rx[0]) < 5.5
    assert len(states) > 0.9 * 1.5 * 5 / 0.05
    # Every state is preceded by a /clock at its stamp, so the clock never lags the state.
    clock_values = {ns(m.clock) for _, m in col["/clock"]}
    assert sum(ns(m.header.stamp) in clock_values for m in states) >= 0.95 * len(states)

    # A node with use_sim_time follows it: its clock and its timers run 5x as fast.
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    other = Node("sim_time_user", context=ros.context,
                 parameter_overrides=[Parameter("use_sim_time", value=True)])
    ros.executor.add_node(other)
    try:
        ros.wait_for(lambda: other.get_clock().now().nanoseconds > 0, 5, "sim time at the user")
        fired = []
        other.create_timer(0.05, lambda: fired.append(time.monotonic()))
        t0_sim, t0 = other.get_clock().now().nanoseconds, time.monotonic()
        ros.spin_for(1.0)
        rate = (other.get_clock().now().nanoseconds - t0_sim) / 1e9 / (time.monotonic() - t0)
        assert 4.0 < rate < 6.0, rate
        assert 60 <= len(fired) <= 120, len(fired)  # 0.05 s sim-time timer: ~100 per wall second
    finally:
        ros.executor.remove_node(other)
        other.destroy_node()


def test_ticks_missed_while_stalled_are_published_late_up_to_the_window(ros):
    """A stalled sim (SIGSTOP, as a starved CPU) still publishes the ticks it missed, stamped at
    their own instants, if at most late_tick_window old; older ones are skipped and counted."""
    import os
    import signal

    h = 0.01
    proc = ros.start(SIM, ["-p", f"publish_period:={h}", "-p", "late_tick_window:=0.1",
                           "-p", "diagnostics_period:=0.2"])
    col = Collector(ros, {"joint_states": JointState, "/diagnostics": DiagnosticArray})
    ros.wait_for(lambda: col["joint_states"], 15, "first joint state")
    ros.spin_for(SETTLE_S)

    def stall(seconds: float) -> list[int]:
        """Stop the sim for ``seconds``; the stamps it sends from just before to 0.3 s after."""
        first = len(col["joint_states"])
        os.kill(proc.proc.pid, signal.SIGSTOP)
        try:
            time.sleep(seconds)
        finally:
            os.kill(proc.proc.pid, signal.SIGCONT)
        ros.spin_for(0.3)
        return [ns(m.header.stamp) for _, m in col["joint_states"][max(0, first - 1):]]

    def skipped() -> int:
        ros.spin_for(0.3)
        return int(diag_values(col["/diagnostics"][-1][1])["ticks_skipped"])

    before = skipped()
    short = np.diff(stall(0.06))  # 6 ticks late: all within the window
    assert np.all(short == h * 1e9), short
    assert skipped() == before
    long = np.diff(stall(0.5))  # ~50 ticks late: only the last 0.1 s of them are sent
    gaps = long // int(h * 1e9) - 1
    assert np.all(long % int(h * 1e9) == 0) and gaps.sum() >= 30, long
    assert np.count_nonzero(gaps) == 1  # one jump over the ticks older than the window ...
    assert np.count_nonzero(long == h * 1e9) >= 10  # ... then the late ones back to back
    assert skipped() - before == gaps.sum()


def test_run_waits_for_its_subscribers_then_begins_at_the_start_state(ros):
    """wait_for_subscribers: nothing before the readers are there, then every reader gets the
    first state (at the start state, sim time beginning then)."""
    proc = ros.start(SIM, ["-p", "wait_for_subscribers:=2", "-p", "real_time_factor:=5.0",
                           "-p", f"start_state:={START}"])
    first = Collector(ros, {"joint_states": JointState, "/clock": Clock,
                            "actuation_echo": TimeReference})
    ros.wait_for(lambda: "waiting for 2 subscribers on joint_states" in proc.log(), 15,
                 "the sim's waiting line")
    ros.wait_for(lambda: ros.node.count_publishers("joint_states") > 0, 15, "the sim")
    ros.spin_for(0.5)  # matched with one reader: the run must not have begun
    assert first["joint_states"] == [] and first["/clock"] == []
    second = Collector(ros, {"joint_states": JointState})
    ros.spin_for(0.5)  # two readers of joint_states, one of actuation_echo: still waiting
    assert first["joint_states"] == []
    opened = time.time_ns()
    third = Collector(ros, {"actuation_echo": TimeReference})
    ros.wait_for(lambda: len(first["joint_states"]) >= 5 and len(second["joint_states"]) >= 5,
                 15, "joint states at both readers")
    assert "run begins" in proc.log() and third is not None
    a, b = ([ns(m.header.stamp) for _, m in c["joint_states"]] for c in (first, second))
    assert a[:5] == b[:5]  # both have the run from its first state
    state = first["joint_states"][0][1]
    np.testing.assert_array_equal(list(state.position) + list(state.velocity), START)
    # sim time starts at the system time of the run's start: one period after it at most
    assert opened - 50 * MS <= a[0] <= time.time_ns()
