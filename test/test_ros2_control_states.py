"""Joint states as ros2_control sends them (issue 19): no velocities (or NaN) where the
hardware has no velocity interface, and continuous joints unwrapped (2π + 0.1). The learner
estimates the velocities from the stamped positions and wraps the angles before tile coding
and the goal test; without ``estimate_velocity`` such states are dropped (as before the fix).
"""

from __future__ import annotations

import math

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64MultiArray

from delay_rl_ros.core.live.learner_loop import LoopIO
from delay_rl_ros.core.live.learner_parameters import build_loop, load_learner_parameters

NS = 1_000_000_000
JOINTS = ("joint1", "joint2")


def _loop(**params):
    p, _ = load_learner_parameters(overrides={"seed": 1, "table_size": 4096,
                                              "reset_service": "", **params})
    t = [0]
    sent = []
    loop = build_loop(p, LoopIO(node_clock_ns=lambda: t[0],
                                send=lambda s, a: sent.append(s),
                                wall=lambda: t[0] / NS, perf=lambda: t[0] / NS))
    return loop, t, sent


def _feed_unwrapped(loop, t, n: int, velocity) -> None:
    for k in range(n):  # 500 Hz, joint1 at 2π + 0.1 + 0.2 t (unwrapped), joint2 at −4π − 0.3
        t[0] = 1_000 * NS + k * 2_000_000
        s = t[0] / NS - 1_000
        loop.state(t[0], JOINTS, [2 * math.pi + 0.1 + 0.2 * s, -4 * math.pi - 0.3],
                   velocity(s))


@pytest.mark.parametrize("velocity", [lambda s: [], lambda s: [math.nan, math.nan]],
                         ids=["no velocities", "NaN velocities"])
def test_position_only_states_are_learned_wrapped_with_estimated_velocities(velocity):
    loop, t, sent = _loop(estimate_velocity=True, continuous_joints=["joint1", "joint2"])
    _feed_unwrapped(loop, t, 200, velocity)
    assert len(sent) == 8 and len(loop.out.drops) == 1  # only the very first position
    x = loop.learner.steps[-1].state
    assert x[0] == pytest.approx(0.1 + 0.2 * 0.35, abs=1e-9)  # wrapped, not 6.38 + …
    assert x[1] == pytest.approx(-0.3, abs=1e-9)
    assert x[2] == pytest.approx(0.2, abs=1e-6) and x[3] == pytest.approx(0.0, abs=1e-6)


def test_without_the_filter_such_states_are_dropped():
    loop, t, sent = _loop()
    _feed_unwrapped(loop, t, 50, lambda s: [math.nan, math.nan])
    assert sent == [] and len(loop.out.drops) == 50


def test_a_continuous_joint_that_is_not_a_joint_is_refused():
    with pytest.raises(ValueError, match="continuous_joints names \\['elbow'\\]"):
        _loop(continuous_joints=["elbow"])


@pytest.mark.dds
def test_position_only_hardware_works_end_to_end(ros):
    """The sim's ros2_control profile publishes no velocities and unwrapped positions; the
    learner commands it through effort_controller/commands and drops (almost) nothing."""
    ros.start("delay_rl_ros.nodes.sim_node", [
        "-p", "hardware_profile:=ros2_control", "-p", "velocity_output:=none",
        "-p", "unwrapped_positions:=true", "-p", "position_noise:=0.001",
        "-p", "encoder_bits:=12"])
    ros.start("delay_rl_ros.nodes.learner_node", [
        "-p", "publish_ros2_control:=true", "-p", "reset_service:=''", "-p", "seed:=1",
        "-p", "delay_source:=estimate", "-p", "table_size:=65536",
        "-p", "estimate_velocity:=true", "-p", "continuous_joints:=[joint1, joint2]",
        "-p", "diagnostics_period:=0.5", "-r", "command:=command_unused"])
    arrays, diags = [], []
    ros.node.create_subscription(Float64MultiArray, "effort_controller/commands",
                                 arrays.append, 100)
    ros.node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 50)

    def learner_values() -> dict:
        for d in reversed(diags):
            for st in d.status:
                if st.name.endswith(": learner"):
                    return {kv.key: kv.value for kv in st.values}
        return {}

    ros.wait_for(lambda: len(arrays) > 40 and int(learner_values().get("observations", 0)) > 40,
                 60, "the learner commanding from position-only states")
    values = learner_values()
    assert int(values["dropped_inputs"]) <= 2, values  # the first position of each start
