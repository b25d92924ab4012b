"""The live stack over real DDS, each node in its own process (issue 4 §5)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from sensor_msgs.msg import JointState, TimeReference
from std_msgs.msg import Float64

from delay_rl_ros.core.timing.effective_action import ActionTimeline
from delay_rl_ros.graph import closed_loop_graph
from delay_rl_ros.nodes.common import sensor_qos, stamp_to_seconds

pytestmark = pytest.mark.dds


class Recorder:
    """Collects what the probe hears, keyed for the comparisons below."""

    def __init__(self, ros) -> None:
        self.delay_estimates: list[tuple[float, float]] = []
        self.echoes: list[tuple[float, float]] = []  # (command stamp, effect instant)
        self.commands: dict[float, np.ndarray] = {}
        self.zero_torque: list[float] = []
        self.effective: dict[float, np.ndarray] = {}
        self.states: list[JointState] = []
        self.returns: list[float] = []
        n = ros.node
        n.create_subscription(Float64, "learner/control_delay",
                              lambda m: self.delay_estimates.append((time.monotonic(), m.data)),
                              100)
        n.create_subscription(Float64, "learner/episode_return",
                              lambda m: self.returns.append(m.data), 100)
        n.create_subscription(
            TimeReference, "actuation_echo",
            lambda m: self.echoes.append((stamp_to_seconds(m.time_ref),
                                          stamp_to_seconds(m.header.stamp))), 1000)
        n.create_subscription(JointState, "command_undelayed", self._on_command, 1000)
        n.create_subscription(JointState, "learner/effective_action", self._on_effective, 1000)
        n.create_subscription(JointState, "joint_states", self.states.append, sensor_qos(1000))

    def _on_command(self, m) -> None:
        if m.header.frame_id == "zero_torque":  # a safety stop, no answer to a state
            self.zero_torque.append(stamp_to_seconds(m.header.stamp))
            return
        self.commands[stamp_to_seconds(m.header.stamp)] = np.array(m.effort)

    def _on_effective(self, m) -> None:
        self.effective[stamp_to_seconds(m.header.stamp)] = np.array(m.effort)


def _start_loop(ros, **kwargs):
    procs = {}
    for spec in closed_loop_graph(seed=7, **kwargs):
        module = f"delay_rl_ros.nodes.{spec.executable}"
        procs[spec.name] = ros.start(module, ros_args=spec.ros_args())
    return procs


@pytest.mark.serial  # a bound of a few ms: alone, after the parallel run
def test_learner_measures_the_injected_delay_within_2ms(ros):
    rec = Recorder(ros)
    _start_loop(ros, delay=0.037)
    # the probe matches each publisher at its own time (discovery): count from when both the
    # echoes and the learner's estimates reach it (on an idle machine, the first echo)
    ros.wait_for(lambda: rec.echoes and rec.delay_estimates, 30,
                 "the first echoed command and delay estimate")
    t_first = time.monotonic()
    ros.wait_for(lambda: rec.delay_estimates and rec.delay_estimates[-1][0] > t_first + 3.0,
                 10, "3 s of delay estimates")
    truth = np.median([e - s for s, e in rec.echoes])
    estimate = rec.delay_estimates[-1][1]
    # The truth is the injected delay plus the two transport hops (learner → cmd_delay → sim).
    assert 0.037 <= truth < 0.047
    assert estimate == pytest.approx(truth, abs=0.002)
    # already within ±2 ms 3 s after the first command
    at_3s = [d for t, d in rec.delay_estimates if t <= t_first + 3.0][-1]
    assert at_3s == pytest.approx(truth, abs=0.002)


def test_effective_action_weights_match_the_sim_echoes_under_jitter(ros):
    rec = Recorder(ros)
    _start_loop(ros, delay=0.037, jitter=0.005)
    # The probe matches each publisher at its own time (discovery); on a loaded machine the
    # echoes came seconds after the commands. Count steps only once all three topics flow.
    ros.wait_for(lambda: rec.commands and rec.echoes and rec.effective, 40,
                 "commands, echoes and effective actions at the probe")
    heard = len(rec.effective)
    ros.wait_for(lambda: len(rec.effective) >= heard + 50, 40, "50 more effective actions")
    ros.spin_for(0.3)
    stamps = sorted(rec.commands)
    echoed = {s: e for s, e in rec.echoes}
    timeline = ActionTimeline([0.0, 0.0])
    for s in stamps:
        if s in echoed:
            timeline.record(echoed[s], rec.commands[s], command_id=int(s * 1e9))
    h = 0.05
    checked = 0
    for k in range(3, len(stamps) - 1):
        window = stamps[k - 3:k + 2]
        # Compare only where the probe saw every command around the step, each echoed, with
        # no episode reset in between (the sim zeroes the torque at a reset).
        if (stamps[k] not in rec.effective or any(s not in echoed for s in window[:-1])
                or np.any(np.abs(np.diff(window) - h) > 0.5 * h)):
            continue
        expected = timeline.step_weights(stamps[k], stamps[k + 1]).mean_action
        np.testing.assert_allclose(rec.effective[stamps[k]], expected, atol=1e-9)
        checked += 1
    assert checked >= 25
    delays = [e - s for s, e in rec.echoes]
    assert np.ptp(delays) > 0.004  # the jitter really varied the effect instants


def test_killing_the_learner_zeroes_the_torque_within_timeout_plus_a_step(ros):
    rec = Recorder(ros)
    procs = _start_loop(ros, delay=0.0)
    ros.wait_for(lambda: len(rec.echoes) > 20, 30, "commands reaching the sim")
    procs["learner_node"].kill()
    t_kill = time.monotonic()
    last_effect = max(e for _, e in rec.echoes)
    ros.wait_for(lambda: rec.states and stamp_to_seconds(rec.states[-1].header.stamp)
                 > last_effect + 0.25 + 0.05 + 0.05, 5, "joint states after the timeout")
    after = [m for m in rec.states
             if stamp_to_seconds(m.header.stamp) >= last_effect + 0.25 + 0.05]
    assert after and all(list(m.effort) == [0.0, 0.0] for m in after)
    assert time.monotonic() - t_kill < 5


def test_bad_learner_parameter_is_a_one_line_error(ros):
    proc = ros.start("delay_rl_ros.nodes.learner_node",
                     ros_args=["-p", "algorithm:=TD(7)"])
    proc.proc.wait(30)
    assert proc.proc.returncode == 2
    log = proc.log()
    assert "method" in log and "Traceback" not in log


def test_learner_parameters_from_a_yaml_file_take_effect(ros, tmp_path):
    params = tmp_path / "learner.yaml"
    params.write_text("learner_node:\n  ros__parameters:\n    alpha: 0.123\n"
                      "    algorithm: 'SARSA(0.5)'\n    reset_service: ''\n")
    proc = ros.start("delay_rl_ros.nodes.learner_node", ros_args=["--params-file", str(params)])
    ros.wait_for(lambda: "alpha=0.123" in proc.log(), 30, "the learner's start-up line")
    assert "SARSA(0.5)" in proc.log()


@pytest.mark.slow
def test_accelerated_run_shows_learning(ros):
    """120 s at real-time factor 5 with 0.037 s delay: 200 episodes of 3 s.

    A long run (two minutes of the suite's twelve), so a benchmark-class test: ``pytest -m
    slow``. In CI the live learner's learning is covered without it: the recorded-run test
    (test_bringup) shows it is bit for bit the learning the journal replays offline, and the
    offline runs' learning is tested by test_runs / test_experiments. Offline, shorter live runs
    (60-100 episodes) show "last 20 % above the first 20 %" in only 18-23 of 24 seeds.

    The paper's goal region needs ~2000 episodes before the first goal visits (docs/RESULTS.md),
    so this run uses a wider region (0.6 rad, 1.5 rad/s) and a fixed start at rest at
    φ = (2, 1) rad (random starts: a lucky early start can inflate the first 20 %). The live
    delay includes the transport, counted 5× in sim time: ~47 ms (τ ≈ 0.9) on an idle VM,
    65–80 ms (τ ≈ 1.3–1.6) beside other load. Offline, 190 episodes, dSARSA(λ) shows "mean
    return of the last 20 % above the first 20 %" in 24/24 seeds at τ = 0.8 and 1.6, 23/24 at
    τ = 2, 24/24 at τ = 1.4 with ±20 ms jitter (median 64–135 goal episodes). The region
    (0.5, 1.0) used before had 17/24 at τ = 2 and failed once live beside other load.
    """
    rec = Recorder(ros)
    _start_loop(ros, delay=0.037, real_time_factor=5.0,
                learner_parameters={"goal_angle": 0.6, "goal_velocity": 1.5},
                sim_parameters={"start_state": [2.0, 1.0, 0.0, 0.0]})
    ros.wait_for(lambda: rec.returns, 60, "the first finished episode")
    ros.spin_for(118.0)
    r = np.array(rec.returns)
    assert len(r) >= 150, len(r)
    n = len(r) // 5
    assert r[-n:].mean() > r[:n].mean(), (r[:n].mean(), r[-n:].mean())
