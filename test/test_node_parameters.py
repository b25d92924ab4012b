"""nodes/common.declare_parameters on every node: ``-p NAME:=1`` is accepted for a float
parameter (the value is that float); parameters set at run time are checked as at start-up and
refused with a reason; the live ones take effect; the others are read-only (issues 9 and 12).

Each node is built in-process in its own rclpy context on an isolated domain, its ``-p``
arguments parsed by rcl as on the command line (``cli_args``); nothing is exchanged over DDS.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState, TimeReference

from delay_rl_ros.nodes.common import coerce_float
from delay_rl_ros.ros_env import isolated_ros_env

REPO = Path(__file__).resolve().parents[1]
SAMPLE_BAG = REPO / "bags" / "sample" / "run"


@pytest.fixture
def make():
    """make(NodeClass, "-p", "a:=1", ...) → node; every node and context closed afterwards."""
    made: list[tuple[object, Context]] = []

    def build(cls, *params: str, **kwargs):
        context = Context()
        rclpy.init(context=context, domain_id=int(isolated_ros_env()["ROS_DOMAIN_ID"]))
        args = ["--ros-args", *(a for p in params for a in ("-p", p))]
        try:
            node = cls(context=context, cli_args=args, **kwargs)
        except BaseException:
            rclpy.try_shutdown(context=context)
            raise
        made.append((node, context))
        return node

    yield build
    for node, context in made:
        close = getattr(node, "close", None)
        if close is not None:
            close()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def set_one(node, name: str, value):
    return node.set_parameters([Parameter(name, value=value)])[0]


def test_coerce_float_is_int_to_float_only():
    assert coerce_float(0.5, 1) == 1.0 and isinstance(coerce_float(0.5, 1), float)
    assert coerce_float([1.5, 1.0], [2, 1]) == [2.0, 1.0]
    assert coerce_float(Parameter.Type.DOUBLE_ARRAY, [0, 1, 0, 0]) == [0.0, 1.0, 0.0, 0.0]
    assert coerce_float(0.5, True) is True  # a bool is not a number here
    assert coerce_float(3, 1) == 1 and isinstance(coerce_float(3, 1), int)  # int param
    assert coerce_float(0.5, "x") == "x"


# ------------------------------------------------------------------------------ learner


def _learner(make, *params):
    from delay_rl_ros.nodes.learner_node import LearnerNode
    node = make(LearnerNode, "reset_service:=''", "seed:=3", "table_size:=4096", *params)
    node.command_pub.publish = lambda m: None
    return node


def test_learner_accepts_an_integer_for_a_float_parameter(make):
    node = _learner(make, "alpha:=1", "epsilon:=0", "torque_limits:=[2, 1]")
    assert node.learner.agent.alpha == 1.0 and isinstance(node.get_parameter("alpha").value,
                                                          float)
    assert node.learner.agent.epsilon == 0.0
    assert node.learner.grid.max(axis=0).tolist() == [2.0, 1.0]


@pytest.mark.parametrize("name, value, reason", [
    ("alpha", -1.0, "alpha out of range Min: 0.0"),
    ("alpha", math.nan, "alpha out of range"),  # the descriptor's FloatingPointRange
    ("alpha", 0.0, "alpha must be in (0, inf]"),  # inside the range: the live check's reason
    ("epsilon", 5.0, "epsilon out of range Min: 0.0, Max: 1.0"),
    ("epsilon", "high", "Wrong parameter type"),
    ("gamma", 2.0, "read-only"),
    ("control_period", -0.05, "read-only"),
    ("checkpoint", "/nonexistent/ckpt.npz", "read-only"),
])
def test_learner_refuses_bad_or_read_only_run_time_values_with_a_reason(make, name, value,
                                                                        reason):
    node = _learner(make)
    before = (node.learner.agent.alpha, node.learner.agent.epsilon, node.learner.agent.gamma)
    result = set_one(node, name, value)
    assert not result.successful and reason in result.reason
    assert (node.learner.agent.alpha, node.learner.agent.epsilon,
            node.learner.agent.gamma) == before


def test_a_refused_set_changes_nothing_even_with_a_good_value_beside_it(make):
    node = _learner(make)
    result = node.set_parameters_atomically([Parameter("alpha", value=0.2),
                                             Parameter("epsilon", value=2.0)])
    assert not result.successful
    assert node.learner.agent.alpha == 0.4 and node.get_parameter("alpha").value == 0.4


def test_the_same_checks_refuse_the_value_at_start_up(make):
    from delay_rl_ros.nodes.learner_node import LearnerNode
    with pytest.raises(ValueError, match="epsilon.*out of range"):
        make(LearnerNode, "reset_service:=''", "epsilon:=5")


def _run_steps(node, t0: float, n: int) -> float:
    """n observations h apart from t0, each echoed half a step later; the next stamp."""
    h = node.learner.config.h
    t = t0
    for _ in range(n):
        msg = JointState(name=["joint1", "joint2"], position=[0.5, -0.2], velocity=[0.1, 0.0])
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(t), round((t % 1) * 1e9)
        node._on_joint_state(msg)
        echo = TimeReference()
        echo.time_ref = msg.header.stamp
        te = t + 0.5 * h
        echo.header.stamp.sec, echo.header.stamp.nanosec = int(te), round((te % 1) * 1e9)
        node._on_echo(echo)
        t = round(t + h, 9)
    return t


def test_alpha_epsilon_and_train_set_at_run_time_take_effect(make):
    node = _learner(make, "episode_duration:=100")
    t = _run_steps(node, 100.0, 6)
    learning = node.learner.update_count
    assert learning > 0
    assert set_one(node, "alpha", 1).successful  # an integer, as `ros2 param set` sends it
    assert set_one(node, "epsilon", 1).successful
    agent = node.learner.agent
    assert agent.alpha == 1.0 and agent.step_size == pytest.approx(1.0 / agent.q.n_active)
    assert agent.epsilon == 1.0
    assert set_one(node, "train", False).successful
    t = _run_steps(node, t, 6)
    assert node.learner.update_count == learning  # no update while train is false
    assert set_one(node, "train", True).successful
    _run_steps(node, t, 6)
    assert node.learner.update_count > learning
    assert node.get_parameter("alpha").value == 1.0


# ------------------------------------------------------------------------------ sim


def test_sim_accepts_integers_for_floats_and_refuses_every_run_time_change(make):
    from delay_rl_ros.nodes.sim_node import SimNode
    node = make(SimNode, "command_timeout:=1", "start_state:=[0, 1, 0, 0]", "arm.m1:=1")
    assert node.config.command_timeout == 1.0
    assert node.config.start_state == (0.0, 1.0, 0.0, 0.0)
    assert node.config.arm.m1 == 1.0
    result = set_one(node, "publish_period", 0.01)
    assert not result.successful and "read-only" in result.reason


# ------------------------------------------------------------------------------ delay node


def test_delay_node_accepts_integers_and_checks_live_values_as_at_start_up(make):
    from delay_rl_ros.nodes.delay_node import DelayNode
    node = make(DelayNode, "delay:=1", "jitter:=0", "discovery_period:=1",
                "type:=std_msgs/msg/Float64")
    assert node._queue.delay == 1.0 and isinstance(node.get_parameter("delay").value, float)
    bad = set_one(node, "delay", -0.5)
    assert not bad.successful and "delay" in bad.reason and node._queue.delay == 1.0
    bad = set_one(node, "drop_probability", 2.0)
    assert not bad.successful and "drop_probability" in bad.reason
    assert set_one(node, "delay", 0).successful and node._queue.delay == 0.0
    assert set_one(node, "drop_probability", 1).successful
    assert node._queue.drop_probability == 1.0
    ro = set_one(node, "max_queue", 5)
    assert not ro.successful and "read-only" in ro.reason


# ------------------------------------------------------------------------------ recorder


def test_recorder_accepts_an_integer_flush_period_and_is_read_only(make, tmp_path):
    from delay_rl_ros.nodes.recorder_node import RecorderNode
    node = make(RecorderNode, f"output:={tmp_path / 'bag'}", "flush_period:=1",
                "discovery_period:=1")
    assert node.get_parameter("flush_period").value == 1.0
    result = set_one(node, "flush_period", 0.5)
    assert not result.successful and "read-only" in result.reason


# ------------------------------------------------------------------------------ replay


def test_replay_accepts_an_integer_rate_and_is_read_only(make):
    from delay_rl_ros.nodes.replay_node import ReplayNode
    node = make(ReplayNode, f"bag:={SAMPLE_BAG}", "rate:=2", "start_delay:=30",
                "exit_when_done:=false", "diagnostics_period:=0")
    assert node.options.rate == 2.0 and isinstance(node.get_parameter("rate").value, float)
    result = set_one(node, "rate", 1.0)
    assert not result.successful and "read-only" in result.reason


def test_replay_waits_for_the_acks_by_default_when_it_feeds_a_learner(make):
    """Issue 29 §1: ``wait_for_acked`` auto waits when a learner's input (joint_states,
    actuation_echo, also remapped) is replayed, not for other topics; always/never override;
    a bad mode or timeout is refused with the parameter's name."""
    from delay_rl_ros.nodes.replay_node import ReplayNode

    base = (f"bag:={SAMPLE_BAG}", "start_delay:=30", "exit_when_done:=false",
            "diagnostics_period:=0")
    node = make(ReplayNode, *base, "remap:=['/joint_states:=/replayed/joint_states']")
    assert node.waits_for_acks
    assert node.learner_inputs == ["/actuation_echo", "/replayed/joint_states"]
    only_returns = "topics:=['/learner/episode_return']"
    assert not make(ReplayNode, *base, only_returns).waits_for_acks
    assert make(ReplayNode, *base, only_returns, "wait_for_acked:=always").waits_for_acks
    assert not make(ReplayNode, *base, "wait_for_acked:=never").waits_for_acks
    with pytest.raises(ValueError, match="'wait_for_acked' must be one of auto, always, never"):
        make(ReplayNode, *base, "wait_for_acked:=sometimes")
    with pytest.raises(ValueError, match="'ack_timeout' must be > 0"):
        make(ReplayNode, *base, "ack_timeout:=0.0")


# ------------------------------------------------------------------------------ diagnostics


def _captured(diagnostics) -> list:
    sent: list = []
    diagnostics._pub.publish = sent.append
    return sent


def test_diagnostics_one_name_pattern_and_hardware_id_warn_on_losses(make):
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.node import Node

    from delay_rl_ros.nodes.common import HARDWARE_ID, Diagnostics, level_name
    context = Context()
    rclpy.init(context=context, domain_id=int(isolated_ros_env()["ROS_DOMAIN_ID"]))
    try:
        node = Node("diag_probe", namespace="/ns", context=context)
        diag = Diagnostics(node, "thing")
        ok = diag.status({"n": 1})
        assert (ok.name, ok.hardware_id, level_name(ok.level), ok.message) == (
            "/ns/diag_probe: thing", HARDWARE_ID, "OK", "ok")
        lossy = diag.status({}, {"messages dropped": 3, "commands lost": 0}, message="relaying")
        assert level_name(lossy.level) == "WARN"
        assert lossy.message == "relaying; 3 messages dropped"
        err = diag.status({}, {"messages dropped": 3}, DiagnosticStatus.ERROR, "no state")
        assert level_name(err.level) == "ERROR" and err.message == "no state; 3 messages dropped"
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_learner_diagnostics_warn_once_an_input_was_dropped(make):
    from delay_rl_ros.nodes.common import HARDWARE_ID, level_name
    node = _learner(make)
    sent = _captured(node.diagnostics)
    node.publish_diagnostics()
    node._on_joint_state(JointState(position=[0.0], velocity=[0.0]))  # dropped
    node.publish_diagnostics()
    first, second = (m.status[0] for m in sent)
    assert first.name == "/learner_node: learner" and first.hardware_id == HARDWARE_ID
    # no state yet is itself a warning (the learner's watchdog), then the drop is named
    assert level_name(first.level) == "WARN" and "waiting for joint_states" in first.message
    assert level_name(second.level) == "WARN" and "1 inputs dropped" in second.message
    assert {kv.key: kv.value for kv in second.values}["alpha"] == "0.4"


def test_sim_diagnostics_follow_the_same_convention(make):
    from delay_rl_ros.nodes.common import HARDWARE_ID, level_name
    from delay_rl_ros.nodes.sim_node import SimNode
    node = make(SimNode, "diagnostics_period:=100")
    sent = _captured(node.diagnostics)
    node._on_command(JointState(effort=[math.nan, 0.0]))  # dropped
    node.publish_diagnostics()
    status = sent[-1].status[0]
    assert status.name == "/sim_node: two-link arm simulation"
    assert status.hardware_id == HARDWARE_ID and level_name(status.level) == "WARN"
    assert "1 commands dropped" in status.message


def test_learner_descriptors_carry_their_ranges(make):
    """``ros2 param describe`` shows the bounds (FloatingPointRange / IntegerRange), and the
    same bounds refuse a value offline (learn-from-bag's parameters)."""
    from delay_rl_ros.core.live.learner_parameters import load_learner_parameters

    node = _learner(make)
    gamma = node.describe_parameter("gamma")
    assert gamma.floating_point_range[0].from_value == 0.0
    assert gamma.floating_point_range[0].to_value == 1.0
    steps = node.describe_parameter("torque_steps")
    assert (steps.integer_range[0].from_value, steps.integer_range[0].to_value) == (2, 101)
    with pytest.raises(ValueError, match=r"'torque_steps' must be in \[2, 101\]"):
        load_learner_parameters(overrides={"torque_steps": 1})


def test_the_learners_goal_pose_is_declared_typed_and_its_length_checked(make):
    from delay_rl_ros.nodes.learner_node import LearnerNode
    node = make(LearnerNode, "reset_service:=''", "table_size:=1024")
    assert node.learner.goal_arm is None  # unset: the pose 0, eq. (14) as before
    node = make(LearnerNode, "reset_service:=''", "table_size:=1024", "goal_pose:=[1.5708, 0.0]")
    assert node.learner.goal_arm.goal_pose == (1.5708, 0.0)
    with pytest.raises(ValueError, match="goal_pose must be empty .* or 2 angles"):
        make(LearnerNode, "reset_service:=''", "table_size:=1024", "goal_pose:=[1.0]")
