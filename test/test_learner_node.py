"""learner_node's message adapter in-process: bad joint states are dropped and counted, never
fatal; joint order follows the names; the command carries the observation stamp and the torque.

The node is built in its own rclpy context on an isolated domain and its callback is called
directly (no traffic: what is tested is the adapter, not DDS, which test_closed_loop covers).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from delay_rl_ros.nodes.learner_node import LearnerNode
from delay_rl_ros.ros_env import isolated_ros_env


@pytest.fixture
def learner():
    context = Context()
    rclpy.init(context=context, domain_id=int(isolated_ros_env()["ROS_DOMAIN_ID"]))
    node = LearnerNode(context=context, parameter_overrides=[
        Parameter("reset_service", value=""), Parameter("seed", value=3),
        Parameter("publish_ros2_control", value=True)])
    sent: list[tuple[float, list[float], str]] = []
    node.command_pub.publish = lambda m: sent.append(
        (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, list(m.effort), "command"))
    node.ros2_control_pub.publish = lambda m: sent.append((math.nan, list(m.data), "ros2_control"))
    node.sent = sent
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def joint_state(t: float, position=(0.5, -0.25), velocity=(0.1, 0.2),
                names=("joint1", "joint2")) -> JointState:
    m = JointState(name=list(names), position=list(position), velocity=list(velocity))
    m.header.stamp.sec, m.header.stamp.nanosec = int(t), int(round((t % 1) * 1e9))
    return m


@pytest.mark.parametrize("bad, reason", [
    (joint_state(0.05, position=(0.1,)), "needs 2 positions and 2 velocities"),
    (joint_state(0.05, velocity=(0.1, 0.2, 0.3)), "needs 2 positions and 2 velocities"),
    (joint_state(0.05, position=(math.nan, 0.0)), "NaN or inf"),
    (joint_state(0.05, velocity=(0.0, math.inf)), "NaN or inf"),
    (joint_state(0.05, names=("shoulder", "elbow")), "do not contain"),
])
def test_bad_joint_state_is_dropped_counted_and_the_next_good_one_is_served(learner, bad,
                                                                             reason):
    learner._on_joint_state(bad)
    assert learner.drops.total == 1 and learner.sent == []
    assert reason in next(iter(learner.drops.by_reason))
    learner._on_joint_state(joint_state(0.10))
    assert learner.drops.total == 1 and len(learner.sent) == 2  # command + ros2_control
    assert learner.learner.steps[-1].stamp == pytest.approx(0.10)


def test_joint_order_follows_the_names_and_is_relearned_when_they_change(learner):
    learner._on_joint_state(joint_state(0.05, (0.5, -0.25), (0.1, 0.2), ("joint2", "joint1")))
    np.testing.assert_array_equal(learner.learner.steps[-1].state, [-0.25, 0.5, 0.2, 0.1])
    learner._on_joint_state(joint_state(0.10, (0.5, -0.25), (0.1, 0.2), ("joint1", "joint2")))
    np.testing.assert_array_equal(learner.learner.steps[-1].state, [0.5, -0.25, 0.1, 0.2])
    learner._on_joint_state(joint_state(0.15, (0.5, -0.25), (0.1, 0.2), ()))  # no names: order
    np.testing.assert_array_equal(learner.learner.steps[-1].state, [0.5, -0.25, 0.1, 0.2])
    assert learner.drops.total == 0


def test_command_carries_the_observation_stamp_and_the_selected_torque(learner):
    for k in range(1, 6):
        learner._on_joint_state(joint_state(0.05 * k, position=(0.1 * k, 0.0)))
    commands = [s for s in learner.sent if s[2] == "command"]
    arrays = [s for s in learner.sent if s[2] == "ros2_control"]
    steps = list(learner.learner.steps)[-5:]
    assert [c[0] for c in commands] == pytest.approx([s.stamp for s in steps])
    for c, a, s in zip(commands, arrays, steps, strict=True):
        assert c[1] == a[1] == s.action.tolist()  # the reused message never leaks a stale value
    assert learner.observations == 5 and len(learner.compute_times) == 5


def test_out_of_order_stamp_is_dropped_not_fatal(learner):
    learner._on_joint_state(joint_state(0.10))
    learner._on_joint_state(joint_state(0.05))
    assert learner.drops.total == 1 and "not after the previous one" in next(
        iter(learner.drops.by_reason))
    assert len([s for s in learner.sent if s[2] == "command"]) == 1


def test_effective_action_carries_the_exact_observation_stamp(learner):
    """Stamps of ~1.8e9 s are not exact as float seconds (~0.24 µs apart): the effective action
    of a step must still carry its observation's stamp to the nanosecond."""
    from sensor_msgs.msg import TimeReference

    published: list[tuple[int, int]] = []
    learner.effective_pub.publish = lambda m: published.append(
        (m.header.stamp.sec, m.header.stamp.nanosec))
    t0_ns = 1_797_303_732_400_000_000 + 7  # a system-clock stamp float64 cannot hold exactly
    assert int(round((t0_ns / 1e9 % 1) * 1e9)) != t0_ns % 1_000_000_000
    stamps = [t0_ns + k * 50_000_000 for k in range(8)]
    for t_ns in stamps:
        m = joint_state(0.0)
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
        learner._on_joint_state(m)
        echo = TimeReference()
        echo.time_ref = m.header.stamp
        echo.header.stamp.sec, echo.header.stamp.nanosec = divmod(t_ns + 37_000_000,
                                                                 1_000_000_000)
        learner._on_echo(echo)
    assert len(published) >= 4
    assert published == [divmod(t, 1_000_000_000) for t in stamps[:len(published)]]
