"""The equalizer over DDS with real node processes (sim_node, delay_node): ±10 ms of injected
jitter becomes a constant delay D at the arm; late commands are counted; none is lost or
reordered; both profiles (``command`` with its echo, ros2_control's Float64MultiArray).

The test's probe plays the learner: it answers every joint state (sim profile) or, at 20 Hz,
the newest one (ros2_control profile, 500 Hz states) with a command stamped with that state's
stamp whose effort carries a sequence number, so order and loss are checked on what arrives.
"""

from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState, TimeReference
from std_msgs.msg import Float64MultiArray

from delay_rl_ros.ros_env import isolated_ros_env

SIM = "delay_rl_ros.nodes.sim_node"
DELAY = "delay_rl_ros.nodes.delay_node"
NAMES = ["joint1", "joint2"]
INJECTED, JITTER = 0.020, 0.010
SEQ = 1e-4  # effort per sequence number (well inside the torque limits)


def ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class Learner:
    """Commands answering the sim's states; what came back."""

    def __init__(self, ros, profile: str) -> None:
        self.ros, self.profile = ros, profile
        node = ros.node
        self.pub = node.create_publisher(JointState, "command_undelayed", 100)
        self.sent: list[int] = []  # stamps, in sending order
        self.lag: list[int] = []  # send time − stamp (ns): how late the probe itself answered
        self.echo: dict[int, int] = {}  # time_ref → effect (sim profile)
        self.arrived: list[tuple[int, int]] = []  # (sequence, DDS receipt ns) at the arm's input
        self.diag: dict[str, str] | None = None
        self.latest_state: int | None = None
        self.running = False
        # the newest state only (a 500 Hz stream backs up in a starved probe otherwise)
        node.create_subscription(JointState, "joint_states", self._on_state,
                                 QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        if profile == "sim":
            node.create_subscription(TimeReference, "actuation_echo", self._on_echo, 200)
            node.create_subscription(JointState, "command", self._on_command, 200)
        else:
            node.create_subscription(Float64MultiArray, "effort_controller/commands",
                                     self._on_array, 200)
            self.timer = node.create_timer(0.05, self._answer_latest, autostart=False)

    def _send(self, stamp_ns: int) -> None:
        msg = JointState(name=NAMES, effort=[len(self.sent) * SEQ, 0.0])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        self.sent.append(stamp_ns)
        self.lag.append(self.ros.node.get_clock().now().nanoseconds - stamp_ns)
        self.pub.publish(msg)

    def _on_state(self, msg: JointState) -> None:
        self.latest_state = ns(msg.header.stamp)
        if self.running and self.profile == "sim":
            self._send(self.latest_state)

    def _answer_latest(self) -> None:
        if self.running and self.latest_state is not None:
            self._send(self.latest_state)

    def _on_echo(self, msg: TimeReference) -> None:
        if msg.source == "sim_node" or msg.source == "":
            self.echo[ns(msg.time_ref)] = ns(msg.header.stamp)

    def _on_command(self, msg: JointState, info) -> None:
        self.arrived.append((round(msg.effort[0] / SEQ), info["received_timestamp"]))

    def _on_array(self, msg: Float64MultiArray, info) -> None:
        self.arrived.append((round(msg.data[0] / SEQ), info["received_timestamp"]))

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.startswith("/cmd_equalizer:"):
                self.diag = {kv.key: kv.value for kv in status.values}


def run_loop(ros, profile: str, target: float, seconds: float) -> Learner:
    sim_args = ["-p", "diagnostics_period:=0.5"]
    out = "command"
    extra = []
    if profile == "ros2_control":
        sim_args += ["-p", "hardware_profile:=ros2_control"]
        out = "effort_controller/commands"
        extra = ["-p", "output_format:=float64_multi_array"]
    ros.start(SIM, sim_args)
    learner = Learner(ros, profile)  # first: the delay node copies its publisher's QoS
    ros.start(DELAY, ["-r", "__node:=cmd_equalizer", "-p", "input_topic:=command_undelayed",
                      "-p", f"output_topic:={out}",
                      "-p", f"delay:={INJECTED}", "-p", f"jitter:={JITTER}", "-p", "seed:=5",
                      "-p", "qos_depth:=100", "-p", "equalize:=fixed",
                      "-p", f"equalize_target:={target}", "-p", "diagnostics_period:=0.5",
                      "-p", "thread_priority:=60"] + extra)
    ros.wait_for(lambda: learner.pub.get_subscription_count() > 0
                 and ros.node.count_publishers(out) > 0, 20, "the delay node matched")
    ros.wait_for(lambda: learner.latest_state is not None, 20, "the sim publishing")
    learner.running = True
    if profile == "ros2_control":
        learner.timer.reset()
    ros.spin_for(seconds)
    learner.running = False
    if profile == "ros2_control":
        learner.timer.cancel()
    n = len(learner.sent)
    if profile == "sim":  # the sim reads best effort: a starved machine may lose a few there
        ros.wait_for(lambda: len(learner.arrived) >= n, 5, f"all {n} commands out")
        ros.spin_for(0.5)
        assert len(learner.echo) >= 0.95 * n, f"{len(learner.echo)} echoes of {n} commands"
    else:
        ros.wait_for(lambda: len(learner.arrived) >= n, 5, f"all {n} commands at the arm")
    ros.wait_for(lambda: learner.diag is not None and int(learner.diag["relayed"]) >= n,
                 5, "diagnostics counting every command")
    return learner


def delays_of(learner: Learner, echoed: bool = True) -> np.ndarray:
    """Effect − state stamp per command (s), in sending order: echoed (the sim's effect
    instant) or as DDS delivered it to the arm's input (``echoed`` False, ros2_control)."""
    if learner.profile == "sim" and echoed:
        return np.array([(learner.echo[s] - s) * 1e-9 for s in learner.sent
                         if s in learner.echo])
    receipt = dict(learner.arrived)
    return np.array([(receipt[k] - s) * 1e-9 for k, s in enumerate(learner.sent)])


def assert_none_lost_or_reordered(learner: Learner) -> None:
    seq = [k for k, _ in learner.arrived]
    assert seq == list(range(len(learner.sent))), f"order/loss: {seq[:20]}…"
    d = learner.diag
    assert int(d["dropped_overflow"]) == int(d["dropped_random"]) == 0
    assert int(d["dropped_malformed"]) == 0 and int(d["unstamped"]) == 0


def spread_line(name: str, d: np.ndarray, target: float) -> str:
    p5, p50, p95, p99 = np.quantile(d, [0.05, 0.5, 0.95, 0.99]) * 1e3
    return (f"{name}: {len(d)} commands, effect − stamp median {p50:.3f} ms (D {target * 1e3:g}),"
            f" p5–p95 {p5:.3f}–{p95:.3f} ms (spread {p95 - p5:.3f}), p99 {p99:.3f}, "
            f"max {d.max() * 1e3:.3f}")


#: D of the done-when test: the injected 30 ms maximum + 15 ms for the probe's answer and DDS
TARGET = 0.045
#: a command the probe itself sent later than this after its state's stamp may reach the delay
#: node after its deadline through no fault of the equalizer (a starved test process)
PROBE_LAG_MAX = TARGET - INJECTED - JITTER - 0.005


@pytest.fixture(scope="module", params=["sim", "ros2_control"])
def equalized_run(request):
    """One 4 s run per profile under ±10 ms of injected jitter, D = TARGET, on a harness of
    its own: two tests read it (what must hold, and the 2 ms spread, an open bug)."""
    from ros_harness import RosHarness

    harness = RosHarness()
    try:
        learner = run_loop(harness, request.param, TARGET, 4.0)
    finally:
        harness.close()
    d = delays_of(learner)
    prompt = np.array(learner.lag) <= PROBE_LAG_MAX * 1e9
    print(spread_line(request.param, d, TARGET), {k: learner.diag[k] for k in (
        "on_time", "late", "late_max", "received", "release_error_p50", "release_error_p99")},
        f"probe answered late: {int(np.sum(~prompt))}")
    print(spread_line(request.param + ", promptly answered", d[prompt], TARGET))
    return learner, d, prompt


@pytest.mark.dds
@pytest.mark.serial  # a bound of a few ms: alone, after the parallel run
def test_jitter_of_10ms_becomes_a_delay_of_at_least_d_none_lost(equalized_run):
    learner, d, prompt = equalized_run
    diag = learner.diag
    assert len(d) >= 60
    assert_none_lost_or_reordered(learner)
    assert d.min() >= TARGET  # never early
    assert int(diag["on_time"]) + int(diag["late"]) == len(learner.sent)
    assert int(diag["late"]) <= int(np.sum(d > TARGET))  # a late one arrives late
    assert float(diag["equalize_target"]) == pytest.approx(TARGET)
    assert prompt.mean() >= 0.8, (f"the machine starved the test's probe: "
                                  f"{int(np.sum(~prompt))} of {len(d)} commands were sent "
                                  f"more than {PROBE_LAG_MAX * 1e3:g} ms after their state")
    p5, p95 = np.quantile(d[prompt], [0.05, 0.95])
    assert p95 - p5 <= 0.010  # the injected ±10 ms (a 20 ms spread) is gone, mostly


@pytest.mark.dds
@pytest.mark.serial
@pytest.mark.xfail(strict=False, reason="open (issue 30): the echoed delay's p5-p95 spread is "
                   "2.0-3.7 ms on the 2-core VM even alone, the median up to 1.4 ms above D; "
                   "the delay node's release error p99 reaches 5 ms")
def test_jitter_of_10ms_becomes_a_constant_delay_within_2ms(equalized_run):
    learner, d, prompt = equalized_run
    diag = learner.diag
    p5, p50, p95 = np.quantile(d[prompt], [0.05, 0.5, 0.95])
    released = (f"(the delay node's own release error: p50 "
                f"{float(diag['release_error_p50']) * 1e3:.3f}, p99 "
                f"{float(diag['release_error_p99']) * 1e3:.3f} ms)")
    assert p95 - p5 <= 0.002, f"p5–p95 spread {(p95 - p5) * 1e3:.3f} ms {released}"
    assert abs(p50 - TARGET) <= 0.001, f"median {p50 * 1e3:.3f} ms {released}"


@pytest.mark.dds
def test_commands_past_their_deadline_leave_at_once_and_are_counted(ros):
    target = 0.025  # inside the injected 10–30 ms: roughly a third comes late
    learner = run_loop(ros, "sim", target, 3.0)
    d = delays_of(learner)
    diag = learner.diag
    late = int(diag["late"])
    print(spread_line("late", d, target), {k: diag[k] for k in
                                           ("on_time", "late", "late_fraction", "late_max")})
    assert_none_lost_or_reordered(learner)
    n = len(learner.sent)
    assert int(diag["on_time"]) + late == n
    assert 0.15 * n <= late  # P(U(10, 30) ms + transport > 25 ms) >= 1/4
    assert late <= int(np.sum(d > target))  # a late command is echoed late
    assert int(np.sum(d > target + float(diag["late_max"]) + 0.02)) == 0
    # what /diagnostics says of the lateness is what the echoes show, less the last hop
    assert float(diag["late_max"]) <= d.max() - target
    assert float(diag["late_fraction"]) == pytest.approx(late / n)


@pytest.mark.dds
@pytest.mark.parametrize("ros_args, named", [
    (["-p", "equalize:=quantile", "-p", "equalize_quantile:=1.0"], "'equalize_quantile'"),
    (["-p", "equalize:=quantile", "-p", "equalize_quantile:=0.0"], "'equalize_quantile'"),
    (["-p", "equalize:=fixed", "-p", "equalize_target:=0.005", "-p", "delay:=0.02",
      "-p", "jitter:=0.01"], "below the injected minimum delay"),
    (["-p", "equalize:=fixed", "-p", "equalize_target:=0.05", "-p", "use_wall_clock:=true"],
     "use_wall_clock"),
    (["-p", "output_format:=float64_multi_array"], "'output_format'"),
    (["-p", "equalize:=sometimes"], "'equalize'"),
])
def test_bad_equalizer_parameters_exit_2_with_one_line(ros_args, named, tmp_path):
    from ros_harness import NodeProcess

    proc = NodeProcess(DELAY, isolated_ros_env(), ros_args=ros_args, log_dir=tmp_path)
    try:
        lines = proc.error_lines(20)
        code = proc.proc.wait(timeout=20)
    finally:
        proc.stop()
    assert code == 2 and len(lines) == 1, lines
    assert lines[0].startswith("error:") and named in lines[0], lines


# -- in-process, no other processes ----------------------------------------------------------------
def _equalizer_node(ros, **params):
    from rclpy.parameter import Parameter

    from delay_rl_ros.nodes.delay_node import DelayNode

    values = {"type": "sensor_msgs/msg/JointState", "input_topic": "/eq_in",
              "output_topic": "/eq_out", "equalize": "fixed"} | params
    node = DelayNode(context=ros.context,
                     parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])
    node.discover()
    return node


def _wait(predicate, seconds: float) -> bool:
    import time

    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.005)
    return predicate()


def test_a_target_below_the_measured_minimum_is_an_error_in_diagnostics(ros):
    from diagnostic_msgs.msg import DiagnosticStatus

    from delay_rl_ros.analysis.cdr import encode_joint_state

    node = _equalizer_node(ros, equalize_target=0.002)
    try:
        for _ in range(25):  # each stamped 20 ms before it arrives: all late for D = 2 ms
            stamp = node.get_clock().now().nanoseconds - 20_000_000
            node._on_message(encode_joint_state(stamp, NAMES, effort=[0.0, 0.0]), {})
        values, _, level, message = node.diagnostic_status()
        assert level == DiagnosticStatus.ERROR and "below the measured minimum" in message
        assert values["late"] == 25 and values["on_time"] == 0
        assert values["measured_min_delay"] >= 0.019
    finally:
        node.close()
        node.destroy_node()


def test_a_zero_torque_command_is_not_held_and_takes_the_held_ones_with_it(ros):
    from delay_rl_ros.analysis.cdr import encode_joint_state

    node = _equalizer_node(ros, equalize_target=0.5)
    try:
        now = node.get_clock().now().nanoseconds
        for k in range(3):
            node._on_message(encode_joint_state(now, NAMES, effort=[k * SEQ, 0.0]), {})
        assert node.counters()["queue_depth"] == 3
        assert not _wait(lambda: node.counters()["relayed"] > 0, 0.1)  # held for 0.5 s
        node._on_message(encode_joint_state(node.get_clock().now().nanoseconds, NAMES,
                                            effort=[0.0, 0.0], frame_id="zero_torque"), {})
        assert _wait(lambda: node.counters()["relayed"] == 4, 0.2)  # all four at once
        assert node.diagnostic_status()[0]["zero_torque_flushes"] == 1
    finally:
        node.close()
        node.destroy_node()
