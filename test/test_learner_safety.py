"""The learner's way out on a real arm (issue 19): zero torque on SIGINT, SIGTERM, a silent or
dead plant, an e-stop and a position limit, and no command again until re-armed.

Over real DDS, in real processes: the sim in its ros2_control profile (it holds the last
command, as JointGroupEffortController does) and a learner commanding it through
``effort_controller/commands``. The probe records when each array reaches the plant's topic;
each case must show a zero array within 100 ms of its event (for a silence: of
``state_timeout`` after the last state), and no other command until re-armed (a silence
disarms: ``rearm_after_silence`` is false by default). The ROS-free parts (the outbox's zero
torque at an episode's end, limits, the journal of a disarm) are tested on the loop directly.
"""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray
from std_srvs.srv import SetBool

from delay_rl_ros.core.live import journal
from delay_rl_ros.core.live.learner_loop import LearnerLoop, LoopIO
from delay_rl_ros.core.live.learner_parameters import build_loop, load_learner_parameters
from delay_rl_ros.core.live.replay import replay

SIM = "delay_rl_ros.nodes.sim_node"
LEARNER = "delay_rl_ros.nodes.learner_node"
STATE_TIMEOUT = 0.5
NS = 1_000_000_000


class PlantProbe:
    """Every effort array on the plant's command topic, with its (monotonic) arrival."""

    def __init__(self, ros) -> None:
        self.arrays: list[tuple[float, list[float]]] = []
        self.states: list[float] = []
        ros.node.create_subscription(Float64MultiArray, "effort_controller/commands",
                                     lambda m: self.arrays.append((time.monotonic(),
                                                                   list(m.data))), 1000)
        ros.node.create_subscription(JointState, "joint_states",
                                     lambda m: self.states.append(time.monotonic()), 2000)

    def zero_after(self, t: float) -> float | None:
        """Arrival of the first zero array after ``t`` (None: none yet)."""
        return next((a for a, d in self.arrays if a >= t and d == [0.0, 0.0]), None)

    def nonzero_after(self, t: float) -> list[list[float]]:
        return [d for a, d in self.arrays if a > t and d != [0.0, 0.0]]


def _start(ros, *learner_params: str):
    sim = ros.start(SIM, ["-p", "hardware_profile:=ros2_control", "-p", "publish_period:=0.01",
                          "-p", "actuation_latency:=0.0"])
    learner = ros.start(LEARNER, [
        "-p", "publish_ros2_control:=true", "-p", "reset_service:=''", "-p", "seed:=1",
        "-p", "delay_source:=estimate", "-p", "table_size:=65536", "-p", "epsilon:=1.0",
        "-p", f"state_timeout:={STATE_TIMEOUT}", "-r", "command:=command_unused",
        *learner_params])
    probe = PlantProbe(ros)
    # a start-up stall longer than state_timeout (a loaded machine) is a silence, and a silence
    # disarms: re-arm until the learner commands (arming an armed learner changes nothing)
    arm = ros.node.create_client(SetBool, "learner_node/arm")
    deadline = time.monotonic() + 60
    while len(probe.nonzero_after(0.0)) <= 10:
        assert time.monotonic() < deadline, "the learner never commanded"
        if arm.service_is_ready():
            arm.call_async(SetBool.Request(data=True))
        ros.spin_for(1.0)
    return sim, learner, probe


@pytest.mark.dds
@pytest.mark.parametrize("event", ["SIGINT", "SIGTERM", "sim stopped", "sim killed"])
def test_zero_torque_within_100_ms_of_every_way_out(ros, event):
    sim, learner, probe = _start(ros)
    if event.startswith("SIG"):
        t_event = time.monotonic()
        os.kill(learner.proc.pid, getattr(signal, event))
    else:
        os.kill(sim.proc.pid, signal.SIGSTOP if event == "sim stopped" else signal.SIGKILL)
        t_stop = time.monotonic()
        ros.spin_for(0.05)  # states already on the way
        t_event = max([t_stop] + [s for s in probe.states if s <= t_stop + 0.05]) + STATE_TIMEOUT
    # a signal: the zero comes after it; a silence: the zero may come a little before our
    # estimate of its instant (the processes' clocks and schedules differ)
    since = t_event if event.startswith("SIG") else t_event - 0.05
    try:
        deadline = time.monotonic() + 5  # (wait_for would fail on the process stopped on purpose)
        while probe.zero_after(since) is None and time.monotonic() < deadline:
            ros.spin_for(0.01)
        latency = probe.zero_after(since) - t_event
        assert latency < 0.1, f"zero torque {latency * 1e3:.0f} ms after {event}"
        ros.spin_for(0.5)
        zero_at = probe.zero_after(since)
        assert probe.nonzero_after(zero_at) == [], "commanded again after the stop"
        if event.startswith("SIG"):
            assert learner.proc.wait(10) == 0, learner.log()[-2000:]
        if event == "sim stopped":  # states again: the learner stays disarmed until re-armed
            os.kill(sim.proc.pid, signal.SIGCONT)
            t_back = time.monotonic()
            ros.wait_for(lambda: len([s for s in probe.states if s > t_back]) > 20, 10,
                         "states again")
            ros.spin_for(0.5)
            assert probe.nonzero_after(zero_at) == [], "commanded again before re-armed"
            arm = ros.node.create_client(SetBool, "learner_node/arm")
            ros.wait_for(arm.service_is_ready, 10, "the arm service")
            future = arm.call_async(SetBool.Request(data=True))
            ros.wait_for(future.done, 10, "the arm service's answer")
            t_armed = time.monotonic()
            ros.wait_for(lambda: len(probe.nonzero_after(t_armed)) > 5, 10, "commands again")
    finally:
        if event == "sim stopped":
            os.kill(sim.proc.pid, signal.SIGCONT)


@pytest.mark.dds
def test_estop_latches_zero_torque_until_rearmed(ros):
    _sim, learner, probe = _start(ros)
    estop = ros.node.create_publisher(Bool, "estop", 10)
    arm = ros.node.create_client(SetBool, "learner_node/arm")
    ros.wait_for(lambda: estop.get_subscription_count() > 0 and arm.service_is_ready(), 20,
                 "the e-stop topic and the arm service")
    t_event = time.monotonic()
    estop.publish(Bool(data=True))
    ros.wait_for(lambda: probe.zero_after(t_event) is not None, 5, "zero torque")
    assert probe.zero_after(t_event) - t_event < 0.1
    ros.spin_for(1.0)  # states flow, the learner stays disarmed
    assert probe.nonzero_after(probe.zero_after(t_event)) == []
    future = arm.call_async(SetBool.Request(data=True))
    ros.wait_for(lambda: future.done(), 10, "the arm service's answer")
    assert future.result().success and future.result().message == "armed"
    t_armed = time.monotonic()
    ros.wait_for(lambda: len(probe.nonzero_after(t_armed)) > 5, 10, "commands again")
    assert learner.stop() == 0


# ------------------------------------------------------------------------------------------------
# the loop, ROS-free
# ------------------------------------------------------------------------------------------------
class _Io:
    def __init__(self) -> None:
        self.t = 1_000 * NS
        self.sent: list[tuple[int, int]] = []

    def io(self) -> LoopIO:
        return LoopIO(node_clock_ns=lambda: self.t, send=lambda s, a: self.sent.append((s, a)),
                      wall=lambda: self.t / NS, perf=lambda: self.t / NS)


def _loop(**params) -> tuple[LearnerLoop, _Io]:
    p, _ = load_learner_parameters(overrides={"seed": 1, "table_size": 4096,
                                              "reset_service": "", **params})
    clock = _Io()
    return build_loop(p, clock.io()), clock


def _feed(loop: LearnerLoop, clock: _Io, k: int, x) -> None:
    clock.t = 1_000 * NS + k * 50_000_000
    loop.state(clock.t, ("joint1", "joint2"), list(x[:2]), list(x[2:]))


def test_every_episode_end_commands_zero_torque():
    loop, clock = _loop(episode_duration=0.5)
    zeros = []
    for k in range(25):
        _feed(loop, clock, k, [0.5, 0.5, 0.0, 0.0])
        zeros.append(loop.out.zero_torque)
        loop.out.clear()
    assert loop.learner.episode == 2 and sum(zeros) == 2


def test_a_position_limit_disarms_until_rearmed_and_the_replay_agrees():
    loop, clock = _loop(position_limits=[-1.0, 1.0, -2.0, 2.0], max_speed=5.0)
    for k in range(5):
        _feed(loop, clock, k, [0.5, 0.0, 0.0, 0.0])
    assert len(clock.sent) == 5 and loop.armed
    loop.out.clear()
    _feed(loop, clock, 5, [1.2, 0.0, 0.0, 0.0])  # joint1 past its limit
    assert not loop.armed and loop.out.zero_torque and "position_limit" in loop.disarm_reason
    assert loop.learner.interrupted_episodes == 1
    for k in range(6, 10):
        _feed(loop, clock, k, [0.5, 0.0, 0.0, 0.0])
    assert len(clock.sent) == 5  # disarmed: nothing sent although the state is fine again
    loop.arm(True)
    for k in range(10, 13):
        _feed(loop, clock, k, [0.5, 0.0, 0.0, 6.0 if k == 12 else 0.0])
    assert len(clock.sent) == 7 and not loop.armed and "speed_limit" in loop.disarm_reason
    # the journal holds the arm decisions; replayed, the same learner
    data = loop.journal.take()
    entries, _gaps = journal.join_messages([np.frombuffer(data, np.int64)])
    assert sorted(entries[entries[:, 0] == journal.ARM, 1].tolist()) == [0, 0, 1]
    states = {}
    for row in entries[entries[:, 0] == journal.STATE].tolist():
        k = (row[1] - 1_000 * NS) // 50_000_000
        x = [1.2 if k == 5 else 0.5, 0.0, 0.0, 6.0 if k == 12 else 0.0]
        states[row[1]] = (("joint1", "joint2"), x[:2], x[2:])
    p, _ = load_learner_parameters(overrides={"seed": 1, "table_size": 4096, "reset_service": "",
                                              "position_limits": [-1.0, 1.0, -2.0, 2.0],
                                              "max_speed": 5.0})
    again = build_loop(p, None)
    res = replay(again, entries, states.get)
    assert res.commands == 7 and not again.armed
    np.testing.assert_array_equal(again.learner.agent.q.weights, loop.learner.agent.q.weights)
    assert again.learner.interrupted_episodes == loop.learner.interrupted_episodes == 2


def test_a_torque_slew_limit_bounds_each_step_and_the_limited_torque_is_learned():
    sent: list[np.ndarray] = []
    p, _ = load_learner_parameters(overrides={"seed": 3, "table_size": 4096, "reset_service": "",
                                              "epsilon": 1.0, "max_torque_step": 0.4})
    clock = _Io()
    io = clock.io()
    grid = build_loop(p, None).learner.grid
    io.send = lambda s, a, limited=None: sent.append(grid[a] if limited is None else limited)
    loop = build_loop(p, io)
    for k in range(40):
        _feed(loop, clock, k, [0.3, -0.2, 0.0, 0.0])
    steps = np.diff(np.vstack([np.zeros(2), *sent]), axis=0)
    assert len(sent) == 40 and np.abs(steps).max() <= 0.4 + 1e-12
    assert any(not np.any(np.all(grid == s, axis=1)) for s in sent)  # some were limited
    np.testing.assert_array_equal(loop.learner.steps[-1].action, sent[-1])  # what acted
    # the journal replays it: the same limits, the same learning
    entries, _ = journal.join_messages([np.frombuffer(loop.journal.take(), np.int64)])
    again = build_loop(p, None)
    x = (("joint1", "joint2"), [0.3, -0.2], [0.0, 0.0])
    replay(again, entries, lambda _stamp: x)
    np.testing.assert_array_equal(again.learner.agent.q.weights, loop.learner.agent.q.weights)
    np.testing.assert_array_equal(again.learner.steps[-1].action, sent[-1])
