"""delay_source identify over real DDS: the sim's ros2_control profile with a command-path delay
nobody tells the learner; the identified delay converges to the truth, the estimate mode misses
the command path, and the learner updates with the effective actions the truth gives."""

from __future__ import annotations

import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState, TimeReference
from std_msgs.msg import Float64

from delay_rl_ros.core.timing.effective_action import ActionTimeline
from delay_rl_ros.nodes.common import stamp_to_seconds

pytestmark = pytest.mark.dds

SIM = "delay_rl_ros.nodes.sim_node"
LEARNER = "delay_rl_ros.nodes.learner_node"
DRIVE_LATENCY = 0.030
H = 0.05


@pytest.mark.slow  # suite time; identification is tracked live in CI by test_identify_tracking
def test_identified_delay_converges_and_estimate_misses_the_command_path(ros):
    truth, commands, effective = [], {}, {}
    identified, estimated, diags, per_command = [], [], {}, {}
    n = ros.node
    n.create_subscription(TimeReference, "learner/identified_effect",
                          lambda m: per_command.__setitem__(stamp_to_seconds(m.time_ref),
                                                            stamp_to_seconds(m.header.stamp)),
                          1000)
    n.create_subscription(TimeReference, "sim/actuation_truth",
                          lambda m: truth.append((stamp_to_seconds(m.time_ref),
                                                  stamp_to_seconds(m.header.stamp))), 1000)
    n.create_subscription(JointState, "command", lambda m: commands.__setitem__(
        stamp_to_seconds(m.header.stamp), np.array(m.effort)), 1000)
    n.create_subscription(JointState, "learner/effective_action", lambda m: effective.__setitem__(
        stamp_to_seconds(m.header.stamp), np.array(m.effort)), 1000)
    n.create_subscription(Float64, "learner/control_delay",
                          lambda m: identified.append((time.monotonic(), m.data)), 1000)
    n.create_subscription(Float64, "est/learner/control_delay",
                          lambda m: estimated.append(m.data), 1000)
    n.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diags.__setitem__(
        m.status[0].name, {kv.key: kv.value for kv in m.status[0].values}), 50)
    ros.start(SIM, ["-p", "hardware_profile:=ros2_control", "-p",
                    f"actuation_latency:={DRIVE_LATENCY}", "-p", "seed:=3",
                    "-p", "start_state:=[0.3, -0.2, 0.0, 0.0]"])
    common = ["-p", "seed:=5", "-p", "epsilon:=0.3", "-p", "table_size:=65536"]
    ros.start(LEARNER, ["-p", "delay_source:=identify", "-p", "publish_ros2_control:=true",
                        *common])
    # a second learner that only listens, in estimate mode: its commands reach nothing
    ros.start(LEARNER, ["-r", "__node:=learner_estimate", "-r", "__ns:=/est",
                        "-r", "joint_states:=/joint_states", "-p", "delay_source:=estimate",
                        "-p", "reset_service:=''", *common])
    ros.wait_for(lambda: len(truth) > 20 and identified and estimated, 60,
                 "commands applied, both learners estimating")
    t0 = time.monotonic()
    # 10 s: enough steps with every command of their window identified and heard (>= 20)
    ros.wait_for(lambda: identified[-1][0] > t0 + 10.0, 40, "10 s more of identified delays")
    # stop the learners and take what is still in flight: the last control_delay and the
    # identified effects it was the median of then both are here (topics arrive in any order)
    learner, estimator = ros.processes[1:]
    learner.stop()
    estimator.stop()
    ros.spin_for(0.5)
    stamps = np.array(sorted(commands))
    # each applied command ↔ the latest command sent before its arrival (h ≫ transport)
    true_effect = {}
    timeline = ActionTimeline([0.0, 0.0])
    for arrival, effect in truth:
        i = np.searchsorted(stamps, arrival, side="right") - 1
        if i >= 0 and arrival - stamps[i] < H / 2:
            true_effect[stamps[i]] = effect
            timeline.record(effect, commands[stamps[i]], int(round(stamps[i] * 1e9)))
    # per command: the identified effect instant against the true one
    both = sorted(s for s in per_command if s in true_effect)
    errors = np.array([per_command[s] - true_effect[s] for s in both])
    assert len(both) >= 30
    assert np.median(np.abs(errors)) < 0.001
    assert np.percentile(np.abs(errors), 90) < 0.003
    # the running estimate (median of the last 21 identified) against those commands' truth
    # (the transport part of the truth varies by ±10 ms and more on this shared VM, so a
    # different window of commands would have another median)
    last = sorted(per_command)[-21:]
    assert identified[-1][1] == pytest.approx(
        np.median([per_command[s] - s for s in last]), abs=0.002)
    recent_truth = float(np.median([true_effect[s] - s for s in last if s in true_effect]))
    assert DRIVE_LATENCY < recent_truth
    assert identified[-1][1] == pytest.approx(recent_truth, abs=0.003)
    # estimate mode sees only the observation path (receipt − stamp + compute): it misses the
    # drive's 30 ms completely
    assert estimated[-1] < recent_truth - 0.025
    # the learner updates with the effective actions the true effect instants give
    checked = close = 0
    for s, eff in effective.items():
        k = np.searchsorted(stamps, s)
        if k < 2 or k + 1 >= len(stamps) or abs(stamps[k] - s) > 1e-6:
            continue
        window = stamps[k - 3:k + 2]
        if np.any(np.abs(np.diff(window) - H) > 1e-3):
            continue  # an episode boundary (reset) nearby
        if not all(c in true_effect and c in per_command for c in window[:-1]):
            continue  # a command not identified (placed at the estimate) or its truth unheard
        want = timeline.step_weights(s, s + H).mean_action
        checked += 1
        close += bool(np.allclose(eff, want, atol=0.05))
    assert checked >= 20 and close >= 0.9 * checked
    report = diags.get("/learner_node: learner", {})
    assert int(report.get("updates", 0)) > 30
    assert int(report.get("identified", 0)) > 20
    # keeping up with 500 Hz states: no steady loss. One short stall (a gap of a few steps,
    # seen about once in 40 runs here, at a test's start) is tolerated; the 10-minute
    # `delay-rl bench hardware` is where 0 missed steps is measured (docs/REAL_ARM.md)
    assert int(report.get("state_gaps", 99)) <= 1 and \
        int(report.get("missed_control_steps", 99)) <= 5, (report, learner.log()[-3000:])
