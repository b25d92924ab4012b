"""learner_node's message adapter in-process: bad joint states are dropped and counted, never
fatal; joint order follows the names; the command carries the observation stamp and the torque.

The node is built in its own rclpy context on an isolated domain and its callback is called
directly (no traffic: what is tested is the adapter, not DDS, which test_closed_loop covers).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from delay_rl_ros.nodes.learner_node import LearnerNode
from delay_rl_ros.ros_env import isolated_ros_env


@contextlib.contextmanager
def learner_node(*parameters: Parameter) -> Iterator[LearnerNode]:
    """A LearnerNode (no reset service, seed 3, then ``parameters``) on a context of its own on
    an isolated domain; destroyed and its context shut down afterwards."""
    context = Context()
    rclpy.init(context=context, domain_id=int(isolated_ros_env()["ROS_DOMAIN_ID"]))
    node = LearnerNode(context=context, parameter_overrides=[
        Parameter("reset_service", value=""), Parameter("seed", value=3), *parameters])
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


@pytest.fixture
def learner():
    with learner_node(Parameter("publish_ros2_control", value=True)) as node:
        sent: list[tuple[float, list[float], str]] = []
        node.command_pub.publish = lambda m: sent.append(
            (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, list(m.effort), "command"))
        node.ros2_control_pub.publish = lambda m: sent.append(
            (math.nan, list(m.data), "ros2_control"))
        node.sent = sent
        yield node


def _now(node) -> float:
    return node.get_clock().now().nanoseconds * 1e-9


def joint_state(t: float, position=(0.5, -0.25), velocity=(0.1, 0.2),
                names=("joint1", "joint2")) -> JointState:
    m = JointState(name=list(names), position=list(position), velocity=list(velocity))
    m.header.stamp.sec, m.header.stamp.nanosec = int(t), int(round((t % 1) * 1e9))
    return m


@pytest.mark.parametrize("bad, reason", [
    (joint_state(0.05, position=(0.1,)), "one position and one velocity per name"),
    (joint_state(0.05, velocity=(0.1, 0.2, 0.3)), "one position and one velocity per name"),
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


def test_500hz_states_one_command_per_control_period(learner):
    for i in range(250):  # 0.5 s at 500 Hz
        learner._on_joint_state(joint_state(1.0 + 0.002 * i, position=(0.001 * i, 0.0)))
    commands = [s for s in learner.sent if s[2] == "command"]
    assert [c[0] for c in commands] == pytest.approx([1.0 + 0.05 * k for k in range(10)])
    assert learner.loop.received == 250 and learner.observations == 10
    assert learner.loop.sampler.missed_steps == 0


def test_a_gap_longer_than_h_is_a_missed_step_without_an_update_across_it(learner):
    for i in range(60):  # 0.12 s at 500 Hz
        learner._on_joint_state(joint_state(1.0 + 0.002 * i))
    learner._on_joint_state(joint_state(1.3))  # nothing for 0.18 s
    assert learner.loop.sampler.missed_steps == 3 and learner.loop.sampler.gaps == 1
    # the episode ends as interrupted: the steps before the gap are updated, none across it
    assert learner.learner.interrupted_episodes == 1
    assert [s.stamp for s in learner.learner.steps] == pytest.approx([1.3])  # a fresh sequence


def test_a_malformed_state_at_a_control_instant_passes_it_to_the_next(learner):
    learner._on_joint_state(joint_state(1.0))
    learner._on_joint_state(joint_state(1.05, position=(math.nan, 0.0)))
    learner._on_joint_state(joint_state(1.052))
    commands = [s for s in learner.sent if s[2] == "command"]
    assert [c[0] for c in commands] == pytest.approx([1.0, 1.052])


# ------------------------------------------------------------------ faults (issue 9)
T0 = 1_797_000_000.0  # stamps of a sim at real time (the node clock is the system clock)


def _at(t: float, **kw) -> JointState:
    return joint_state(t, **kw)


def _state_and_echo(node, t: float) -> None:
    from sensor_msgs.msg import TimeReference

    m = _at(t)
    node._on_joint_state(m)
    echo = TimeReference()
    echo.time_ref = m.header.stamp
    echo.header.stamp = _at(t + 0.037).header.stamp
    node._on_echo(echo)


def _commands(node) -> int:
    return len([s for s in node.sent if s[2] == "command"])


def test_names_and_arrays_of_different_lengths_are_dropped_not_an_index_error(learner):
    """Found 1: this message ended learner_node with an IndexError."""
    learner._on_joint_state(_at(T0, names=("a", "b", "joint1", "joint2")))
    assert learner.drops.total == 1 and _commands(learner) == 0
    learner._on_joint_state(_at(T0 + 0.05))
    assert _commands(learner) == 1


def test_future_stamps_do_not_make_the_learner_deaf(learner):
    """Found 2: after a few states stamped 2**31 − 1 every real state was dropped."""
    now = _now(learner)
    learner._on_joint_state(_at(now))
    for _ in range(3):
        m = _at(now)
        m.header.stamp.sec = 2**31 - 1
        learner._on_joint_state(m)
    assert learner.drops.total == 3
    assert "ahead of the node clock" in "".join(learner.drops.by_reason)
    assert len(learner.drops.by_reason) == 1  # one counter key whatever the stamps
    for k in range(1, 4):
        learner._on_joint_state(_at(now + 0.05 * k))
    assert _commands(learner) == 4 and learner.drops.total == 3


def test_a_zero_stamp_adds_no_missed_observations_and_bad_echoes_are_counted(learner):
    """Found 6: a zero stamp then a normal one counted ~7·10¹⁰ missed observations; echoes
    with bad stamps were counted nowhere."""
    from sensor_msgs.msg import TimeReference

    learner._on_joint_state(_at(T0))
    learner._on_joint_state(_at(0.0))
    learner._on_joint_state(_at(T0 + 0.05))
    assert learner.loop.stamps.missed == 0 and learner.drops.total == 1
    bad = TimeReference()  # time_ref 0: an unstamped command's echo
    bad.header.stamp.sec = int(T0)
    learner._on_echo(bad)
    assert learner.drops.total == 2 and "actuation_echo" in "".join(learner.drops.by_reason)


@pytest.fixture
def sim_time_learner():
    with learner_node(Parameter("use_sim_time", value=True)) as node:
        node.command_pub.publish = lambda m: None
        try:
            yield node
        finally:
            node.close()


def _set_clock(node, t: float) -> None:
    from rclpy.time import Time

    node.get_clock().set_ros_time_override(Time(nanoseconds=int(round(t * 1e9))))


def test_a_clock_jumping_back_resets_the_timing_and_the_new_states_are_served(sim_time_learner):
    """Found 3: a sim restarted at real-time factor 5 starts its /clock behind the old one;
    the learner dropped every state until the new clock passed the old one (9–12 s)."""
    node = sim_time_learner
    old = T0 + 60.0  # the old sim ran ahead of the wall clock
    for k in range(6):
        _set_clock(node, old + 0.05 * k)
        node._on_joint_state(_at(old + 0.05 * k))
    assert node.observations == 6
    _set_clock(node, T0)  # the new sim's first /clock
    assert node.loop.clock_resets == 1 and node.learner.interrupted_episodes == 1
    for k in range(1, 4):
        _set_clock(node, T0 + 0.05 * k)
        node._on_joint_state(_at(T0 + 0.05 * k))
    assert node.observations == 9 and node.drops.total == 0
    assert node.loop.stamps.missed == 0


class _SilentResetClient:
    """A reset server that accepted the call and died: the future never completes."""

    def __init__(self) -> None:
        from rclpy.task import Future

        self.futures: list = []
        self.removed: list = []
        self._future = Future

    def service_is_ready(self) -> bool:
        return True

    def call_async(self, _request):
        self.futures.append(self._future())
        return self.futures[-1]

    def remove_pending_request(self, future) -> None:
        self.removed.append(future)


def test_a_reset_call_that_never_returns_is_given_up_and_learning_goes_on(learner):
    """Found 4: the learner ignored every state after a reset call that got no answer."""
    learner.reset_client = _SilentResetClient()
    learner.loop.config.reset, learner.loop.config.reset_timeout = True, 0.2
    steps = learner.learner.config.episode_steps
    t = _now(learner) - 10.0
    for k in range(steps + 1):  # the last state ends the episode
        learner._on_joint_state(_at(t + 0.05 * k))
    assert learner.loop.waiting_reset and learner.learner.episode == 1
    sent = _commands(learner)
    learner._on_joint_state(_at(t + 0.05 * (steps + 1)))
    assert _commands(learner) == sent  # still waiting: the state is ignored
    import time as _time

    _time.sleep(0.25)
    learner._on_joint_state(_at(t + 0.05 * (steps + 2)))
    assert _commands(learner) == sent + 1 and not learner.loop.waiting_reset
    assert learner.loop.reset_timeouts == 1
    assert learner.reset_client.removed == learner.reset_client.futures
    learner._reset_done(learner.reset_client.futures[0])  # a late answer changes nothing
    assert not learner.loop.waiting_reset


def _diagnostics(node) -> tuple[int, str, dict]:
    published = []
    node.diagnostics._pub.publish = published.append
    node.publish_diagnostics()
    status = published[-1].status[0]
    return int.from_bytes(status.level, "little"), status.message, {
        kv.key: kv.value for kv in status.values}


def test_a_gap_interrupts_the_episode_and_diagnostics_go_warn_then_error(learner):
    """Found 5: after a 3 s gap the learner logged nothing, /diagnostics stayed OK and the last
    step before the gap was updated with the first reward after it."""
    from diagnostic_msgs.msg import DiagnosticStatus

    level, message, _ = _diagnostics(learner)
    assert level == int.from_bytes(DiagnosticStatus.WARN, "little") and "waiting" in message
    t = _now(learner) - 10.0
    for k in range(8):
        learner._on_joint_state(_at(t + 0.05 * k))
    assert _diagnostics(learner)[0] == 0
    before = learner.learner.steps[-1]
    learner._on_joint_state(_at(t + 0.05 * 7 + 3.0))
    assert learner.learner.interrupted_episodes == 1 and math.isnan(before.reward)
    level, message, values = _diagnostics(learner)
    assert level == 1 and "1 episodes interrupted" in message
    assert values["interrupted_episodes"] == "1"
    assert _diagnostics(learner)[0] == 0  # news only once
    learner.loop.config.state_timeout = 0.05
    import time as _time

    _time.sleep(0.1)
    level, message, _ = _diagnostics(learner)
    assert level == int.from_bytes(DiagnosticStatus.ERROR, "little")
    assert message.startswith("no joint_states for")


def test_updates_in_diagnostics_continue_after_a_resume(tmp_path):
    """Found 6: /diagnostics' ``updates`` restarted at 0 after a resume."""
    ckpt = tmp_path / "l.ckpt"
    context = Context()
    rclpy.init(context=context, domain_id=int(isolated_ros_env()["ROS_DOMAIN_ID"]))
    try:
        def node():
            n = LearnerNode(context=context, parameter_overrides=[
                Parameter("reset_service", value=""), Parameter("seed", value=3),
                Parameter("checkpoint", value=str(ckpt)), Parameter("table_size", value=2**12)])
            n.command_pub.publish = lambda m: None
            return n

        first = node()
        for k in range(20):
            _state_and_echo(first, T0 + 0.05 * k)
        done = first.learner.agent.updates
        assert done > 10
        first.close()
        first.destroy_node()
        second = node()
        assert _diagnostics(second)[2]["updates"] == str(done)
        second.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_a_checkpoint_with_nan_weights_is_refused_naming_the_file(tmp_path):
    """Found 8: NaN weights were loaded silently (and saved back)."""
    from delay_rl_ros.core.live.checkpoint import load_checkpoint, save_checkpoint

    ckpt = tmp_path / "l.ckpt"
    context = Context()
    rclpy.init(context=context, domain_id=int(isolated_ros_env()["ROS_DOMAIN_ID"]))
    overrides = [Parameter("reset_service", value=""), Parameter("checkpoint", value=str(ckpt)),
                 Parameter("table_size", value=2**12)]
    try:
        n = LearnerNode(context=context, parameter_overrides=overrides)
        n.close()
        n.destroy_node()
        state = load_checkpoint(ckpt)
        state["weights"][5] = math.nan
        save_checkpoint(ckpt, state)
        with pytest.raises(ValueError, match=f"checkpoint {ckpt}: 1 weights are NaN or inf"):
            LearnerNode(context=context, parameter_overrides=overrides)
        assert np.isnan(load_checkpoint(ckpt)["weights"][5])  # not overwritten
    finally:
        rclpy.try_shutdown(context=context)
