"""sim_node over real DDS with the plant choice and the sensor knobs: the ros2_control profile
holds a command sent once, publishes no (or NaN) velocities and unwrapped angles as
joint_state_broadcaster does, and the MuJoCo plant runs in the live loop."""

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

pytestmark = pytest.mark.dds

SIM = "delay_rl_ros.nodes.sim_node"
ROS2_CONTROL = ["-p", "hardware_profile:=ros2_control", "-p", "publish_period:=0.005"]


def ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _states(ros):
    states = []
    ros.node.create_subscription(JointState, "joint_states", states.append, 5000)
    return states


def test_ros2_control_profile_holds_a_command_sent_once(ros):
    # command_timeout would zero it after 0.1 s in the sim profile; ros2_control holds it
    ros.start(SIM, [*ROS2_CONTROL, "-p", "command_timeout:=0.1", "-p", "diagnostics_period:=0.2",
                    "-p", "start_state:=[0.0, 0.0, 0.0, 0.0]"])
    states, diags = _states(ros), []
    ros.node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    pub = ros.node.create_publisher(Float64MultiArray, "effort_controller/commands", 10)
    ros.wait_for(lambda: pub.get_subscription_count() > 0 and states, 20, "sim up")
    pub.publish(Float64MultiArray(data=[0.3, -0.2]))
    ros.wait_for(lambda: states and list(states[-1].effort) == [0.3, -0.2], 10, "command on")
    t_on = ns(states[-1].header.stamp)
    ros.wait_for(lambda: ns(states[-1].header.stamp) > t_on + 1_500_000_000, 20,
                 "1.5 s (15 command timeouts) of states")
    held = [m for m in states if ns(m.header.stamp) >= t_on]
    assert all(list(m.effort) == [0.3, -0.2] for m in held)
    assert held[-1].velocity[0] > 1.0  # still accelerating under the held torque
    ros.wait_for(lambda: diags, 10, "diagnostics")
    values = {kv.key: kv.value for kv in diags[-1].status[0].values}
    assert values["watchdog_trips"] == "0" and values["watchdog_state"] == "active"


@pytest.mark.parametrize("velocity_output, unwrapped", [("none", True), ("nan_filled", False)])
def test_position_only_states_wrapped_or_unwrapped(ros, velocity_output, unwrapped):
    ros.start(SIM, [*ROS2_CONTROL, "-p", f"velocity_output:={velocity_output}",
                    "-p", f"unwrapped_positions:={'true' if unwrapped else 'false'}",
                    "-p", "start_state:=[3.0, 0.0, 6.0, 0.0]"])  # spinning across +π
    states = _states(ros)
    ros.wait_for(lambda: len(states) > 60, 20, "0.3 s of states")
    q1 = np.array([m.position[0] for m in states])
    if velocity_output == "none":
        assert all(len(m.velocity) == 0 for m in states)
    else:
        assert all(len(m.velocity) == 2 and all(map(math.isnan, m.velocity)) for m in states)
    if unwrapped:  # accumulated: past π and monotonic, as joint_state_broadcaster reports it
        assert q1.max() > math.pi + 0.5 and np.all(np.diff(q1) > 0)
    else:
        assert q1.max() < math.pi and q1.min() < -2.0  # wrapped to [−π, π)


def test_mujoco_plant_with_gravity_and_an_encoder_in_the_live_loop(ros):
    pytest.importorskip("mujoco")
    ros.start(SIM, ["-p", "plant:=mujoco", "-p", "model:=vertical_two_link_arm.xml",
                    "-p", "encoder_bits:=12", "-p", "publish_period:=0.01",
                    "-p", "start_state:=[0.0, 0.0, 0.0, 0.0]"])  # stretched out horizontally
    states = _states(ros)
    ros.wait_for(lambda: len(states) > 30, 20, "0.3 s of states")
    q = np.array([m.position for m in states])
    assert q[-1, 0] < -0.2  # gravity pulls the arm down (the analytic arm has none)
    counts = q / (2 * math.pi / 4096)
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)  # 12-bit encoder


def test_a_missing_model_exits_2_with_one_line(ros):
    proc = ros.start(SIM, ["-p", "plant:=mujoco", "-p", "model:=no_such_arm.xml"])
    lines = proc.error_lines(30)
    assert len(lines) == 1 and "no_such_arm.xml" in lines[0], lines
