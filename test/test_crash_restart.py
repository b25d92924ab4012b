"""Crash and restart (issue 9): each node of the running loop SIGKILLed in turn and restarted.

Short versions of ``delay-rl bench faults`` (``delay_rl_ros/bench/robustness/faults.py``): every
restart resumes the loop, the learner from its checkpoint (at most one checkpoint period lost),
a restarted sim ends the learner's episode as interrupted (at real-time factor 5 its /clock
starts behind the old one: the learner resets its timing instead of going deaf), the recorder's
second bag goes on, and every node stops cleanly at the end.
"""

from __future__ import annotations

import json

import pytest
import rclpy

from delay_rl_ros.bench.robustness.faults import crash_restart

pytestmark = pytest.mark.dds

CHECKPOINT_PERIOD = 1.0
RUN_BEFORE = 1.5  # s of loop before each kill: > one checkpoint period before the learner's
# (the loop has already closed and the learner published diagnostics); before the later kills
# the loop has run since the last resume, so waiting longer only adds to the suite's time


def _check(report: dict, kills: tuple[str, ...]) -> dict:
    assert report["error"] is None, report
    assert [k["node"] for k in report["kills"]] == list(kills)
    for k in report["kills"]:
        assert k["resumed"] and k["dead_after_restart"] == [], json.dumps(k, indent=1)
    assert sorted(report["alive_at_end"]) == sorted(report["exit_codes"])
    assert set(report["exit_codes"].values()) == {0}, report["exit_codes"]
    assert report["logs_with_traceback"] == []
    by_node = {k["node"]: k for k in report["kills"]}
    learner = by_node.get("learner_node")
    if learner is not None:
        # resumed from its checkpoint, at most one period (+ the write) old at the kill
        assert learner["resumed_updates"] == learner["checkpoint_updates"] > 0
        assert learner["checkpoint_age_s"] <= CHECKPOINT_PERIOD + 1.0
        assert learner["learner_after"]["updates"] > learner["checkpoint_updates"]
    sim = by_node["sim_node"]
    assert (sim["learner_after"]["interrupted_episodes"]
            > sim["learner_before"]["interrupted_episodes"]), sim
    assert 2 in sim["learner_levels"], sim  # /diagnostics ERROR while no state came
    return by_node


def test_every_node_killed_in_turn_at_real_time_factor_5_resumes(tmp_path):
    kills = ("learner_node", "sim_node", "cmd_delay", "recorder_node")
    report = crash_restart(5.0, kills, run_before=RUN_BEFORE, down=1.0,
                           checkpoint_period=CHECKPOINT_PERIOD, out=tmp_path)
    by_node = _check(report, kills)
    sim = by_node["sim_node"]  # the new /clock started behind: a reset, not a deaf learner
    assert sim["learner_after"]["clock_resets"] > sim["learner_before"]["clock_resets"]
    assert report["states_recorded"] > 0 and len(report["bags"]) == 2
    # a SIGKILL loses at most the recorder's uncommitted chunk (flush_period 0.5 s of states)
    assert by_node["recorder_node"]["lost"]["states_lost_by_the_kill"] <= 0.6 * 100


def test_the_sim_killed_at_real_time_factor_1_resumes(tmp_path):
    """(The bench runs all four kills at both factors; CI keeps this one short.)"""
    kills = ("sim_node",)
    # down 2 s: the silence (down + the new sim's start) outlasts state_timeout (1 s) by more
    # than the 1 s diagnostics period, so the learner publishes an ERROR in it
    report = crash_restart(1.0, kills, run_before=RUN_BEFORE, down=2.0,
                           checkpoint_period=CHECKPOINT_PERIOD, out=tmp_path)
    _check(report, kills)


def test_a_reset_server_that_never_answers_does_not_stop_the_learner(ros):
    """Found 4 over DDS: the reset service exists (its node is discovered) but never takes the
    request; the learner gives the call up after reset_timeout and goes on, counted."""
    import time

    from rclpy.context import Context
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger

    stuck_context = Context()  # a server whose node is never spun: requests wait forever
    rclpy.init(context=stuck_context, domain_id=ros.domain_id)
    stuck = Node("stuck", context=stuck_context)
    stuck.create_service(Trigger, "/stuck/reset", lambda req, res: res)
    try:
        learner = ros.start("delay_rl_ros.nodes.learner_node", [
            "-p", "reset_service:=/stuck/reset", "-p", "reset_timeout:=0.5",
            "-p", "episode_duration:=0.5", "-p", "table_size:=4096", "-p", "seed:=1"])
        commands: list[float] = []
        ros.node.create_subscription(JointState, "command", lambda m: commands.append(
            m.header.stamp.sec + m.header.stamp.nanosec * 1e-9), 100)
        states = ros.node.create_publisher(JointState, "joint_states", 100)
        ros.wait_for(lambda: states.get_subscription_count() > 0, 30, "the learner")

        def state() -> None:
            m = JointState(name=["joint1", "joint2"], position=[0.1, 0.2],
                           velocity=[0.0, 0.0])
            t = time.time()
            m.header.stamp.sec, m.header.stamp.nanosec = int(t), int((t % 1) * 1e9)
            states.publish(m)

        end = time.monotonic() + 20
        while time.monotonic() < end and "reset call got no answer" not in learner.log():
            state()
            ros.spin_for(0.05)
        assert "reset call got no answer within reset_timeout" in learner.log()
        n, t_given_up = len(commands), time.time()
        for _ in range(20):
            state()
            ros.spin_for(0.05)
        assert len(commands) > n and max(commands) > t_given_up  # learning went on
        assert learner.alive()
    finally:
        stuck.destroy_node()
        rclpy.try_shutdown(context=stuck_context)


def test_a_reset_service_that_no_server_offers_does_not_stop_the_learner(ros):
    """Issue 29, item 0: with no server for ``reset_service`` at all (a sim without the
    service, a homing node that is down) every episode end found it not ready and re-entered
    the outbox until RecursionError. Each episode now ends once, without reset, counted."""
    import re
    import time

    from sensor_msgs.msg import JointState

    learner = ros.start("delay_rl_ros.nodes.learner_node", [
        "-p", "reset_service:=/nobody/reset", "-p", "episode_duration:=0.3",
        "-p", "table_size:=4096", "-p", "seed:=1"])
    states = ros.node.create_publisher(JointState, "joint_states", 100)
    ros.wait_for(lambda: states.get_subscription_count() > 0, 30, "the learner")

    def episodes() -> list[str]:
        return re.findall(r"episode (\d+) return", learner.log())

    end = time.monotonic() + 20
    while time.monotonic() < end and len(episodes()) < 4 and learner.alive():
        m = JointState(name=["joint1", "joint2"], position=[0.1, 0.2], velocity=[0.0, 0.0])
        t = time.time()
        m.header.stamp.sec, m.header.stamp.nanosec = int(t), int((t % 1) * 1e9)
        states.publish(m)
        ros.spin_for(0.03)
    assert learner.alive(), learner.log()[-2000:]
    seen = episodes()
    assert len(seen) >= 4, learner.log()[-2000:]
    assert seen[:4] == ["1", "2", "3", "4"], seen  # each episode ends once, in order
    assert "RecursionError" not in learner.log()
    assert "reset service not available" in learner.log()
