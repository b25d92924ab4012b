"""sim_node's ros2_control profile over real DDS: 500 Hz states, arrays in, no echo, the truth
on its own topic, bad arrays dropped and counted, torques clamped."""

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState, TimeReference
from std_msgs.msg import Float64MultiArray

pytestmark = pytest.mark.dds

SIM = "delay_rl_ros.nodes.sim_node"
LATENCY = 0.030


def ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def test_ros2_control_profile(ros):
    ros.start(SIM, ["-p", "hardware_profile:=ros2_control", "-p", f"actuation_latency:={LATENCY}",
                    "-p", "start_state:=[0.5, -0.3, 0.0, 0.0]", "-p", "drop_warn_period:=0.0",
                    "-p", "diagnostics_period:=0.25", "-p", "command_timeout:=5.0"])
    states, truth, diags = [], [], []
    ros.node.create_subscription(JointState, "joint_states", states.append, 2000)
    ros.node.create_subscription(TimeReference, "sim/actuation_truth", truth.append, 50)
    ros.node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    pub = ros.node.create_publisher(Float64MultiArray, "effort_controller/commands", 10)
    ros.wait_for(lambda: pub.get_subscription_count() > 0 and len(states) > 50, 20,
                 "sim subscribed and states flowing")
    # the wire of a ros2_control arm: no echo, no stamped command input
    assert ros.node.get_publishers_info_by_topic("/actuation_echo") == []
    assert ros.node.get_subscriptions_info_by_topic("/command") == []
    # 500 Hz, stamped on the 2 ms grid of the simulated reads
    steps = np.diff([ns(m.header.stamp) for m in states[10:]])
    assert np.median(steps) == 2_000_000 and np.all(steps % 2_000_000 == 0)

    def send(data):
        pub.publish(Float64MultiArray(data=[float(v) for v in data]))

    # bad arrays: dropped and counted, no truth for them
    send([1.0]), send([0.5, math.nan]), send([0.1, 0.2, 0.3])
    ros.wait_for(lambda: diags and dict((kv.key, kv.value) for kv in diags[-1].status[0].values)
                 .get("dropped_total") == "3", 10, "3 dropped arrays in /diagnostics")
    assert truth == []
    values = {kv.key: kv.value for kv in diags[-1].status[0].values}
    assert values["dropped: effort_controller/commands: wrong length"] == "2"
    assert values["dropped: effort_controller/commands: non-finite effort"] == "1"
    # a valid (out-of-limit) array: clamped, applied LATENCY after its arrival
    send([9.0, -9.0])
    ros.wait_for(lambda: truth, 10, "the truth of the applied command")
    t = truth[0]
    assert t.source == "ros2_control"
    assert (ns(t.header.stamp) - ns(t.time_ref)) / 1e9 == pytest.approx(LATENCY, abs=1e-6)
    effect = ns(t.header.stamp)
    ros.wait_for(lambda: ns(states[-1].header.stamp) > effect + 20_000_000, 10, "states after")
    before = [m for m in states if ns(m.header.stamp) < effect]
    after = [m for m in states if ns(m.header.stamp) >= effect]
    assert list(before[-1].effort) == [0.0, 0.0]
    assert list(after[0].effort) == [1.5, -1.0]  # clamped to the arm's limits
