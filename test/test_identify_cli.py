"""``delay-rl identify`` against sim_node's ros2_control profile over real DDS: the delay it
reports is the truth's (drive latency + transport), and it ends with zero torque."""

import json
import subprocess
import sys

import numpy as np
import pytest
from sensor_msgs.msg import JointState, TimeReference

from delay_rl_ros.nodes.common import stamp_to_seconds

pytestmark = pytest.mark.dds

LATENCY = 0.025


def test_identify_reports_the_true_control_delay(ros):
    truth, efforts = [], []
    ros.node.create_subscription(TimeReference, "sim/actuation_truth", lambda m: truth.append(
        (stamp_to_seconds(m.time_ref), stamp_to_seconds(m.header.stamp))), 1000)
    ros.node.create_subscription(JointState, "joint_states",
                                 lambda m: efforts.append(list(m.effort)), 5000)
    ros.start("delay_rl_ros.nodes.sim_node",
              ["-p", "hardware_profile:=ros2_control", "-p", f"actuation_latency:={LATENCY}",
               "-p", "start_state:=[0.3, -0.2, 0.0, 0.0]", "-p", "command_timeout:=10.0"])
    ros.wait_for(lambda: len(efforts) > 10, 20, "joint states")
    proc = subprocess.Popen([sys.executable, "-m", "delay_rl_ros.cli.main", "identify",
                             "--duration", "3", "--json"], env=ros.env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        ros.wait_for(lambda: proc.poll() is not None, 120, "delay-rl identify to finish")
    finally:
        if proc.poll() is None:
            proc.kill()
    out, err = proc.communicate()
    assert proc.returncode == 0, err
    report = json.loads(out)
    assert report["identified"] >= 0.8 * report["commands_sent"] >= 40
    # the truth per command: the command answering a state stamped s arrives before s + h/2
    stamps = np.array(sorted(s for s, e in report["commands"] if e is not None))
    errors, true_delays = [], []
    for arrival, effect in truth:
        i = np.searchsorted(stamps, arrival, side="right") - 1
        if i >= 0 and arrival - stamps[i] < 0.025:
            ident = dict((s, e) for s, e in report["commands"])[stamps[i]]
            errors.append(ident - effect)
            true_delays.append(effect - stamps[i])
    assert len(errors) >= 30
    assert np.median(np.abs(errors)) < 0.001
    assert report["delay_ms_median"] / 1e3 == pytest.approx(np.median(true_delays), abs=0.003)
    assert report["delay_ms_median"] / 1e3 > LATENCY
    # it ends with zero torque
    ros.wait_for(lambda: efforts[-1] == [0.0, 0.0], 5, "zero torque at the end")


def test_bad_amplitude_is_a_one_line_error():
    proc = subprocess.run([sys.executable, "-m", "delay_rl_ros.cli.main", "identify",
                           "--amplitude", "5", "0.1"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "--amplitude" in proc.stderr


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_a_stop_signal_ends_identify_with_zero_torque(ros, signame):
    """Issue 19: rclpy's own SIGINT handler shut the context down before identify's last
    command could go out, so Ctrl-C left the excitation's last step on the arm."""
    import os
    import signal
    import time

    from std_msgs.msg import Float64MultiArray

    arrays = []
    ros.node.create_subscription(Float64MultiArray, "effort_controller/commands",
                                 lambda m: arrays.append((time.monotonic(), list(m.data))), 1000)
    ros.start("delay_rl_ros.nodes.sim_node", ["-p", "hardware_profile:=ros2_control"])
    proc = subprocess.Popen([sys.executable, "-m", "delay_rl_ros.cli.main", "identify",
                             "--duration", "30"], env=ros.env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        ros.wait_for(lambda: sum(d != [0.0, 0.0] for _, d in arrays) > 5, 60,
                     "identify's torque steps")
        t_signal = time.monotonic()
        os.kill(proc.pid, getattr(signal, signame))
        ros.wait_for(lambda: proc.poll() is not None, 20, "identify to stop")
        ros.spin_for(0.2)
    finally:
        if proc.poll() is None:
            proc.kill()
    _out, err = proc.communicate()
    assert proc.returncode == 128 + getattr(signal, signame), err
    after = [(t, d) for t, d in arrays if t >= t_signal]
    assert after and after[-1][1] == [0.0, 0.0]
    zero_at = next(t for t, d in after if d == [0.0, 0.0])
    assert zero_at - t_signal < 0.1
    assert "torque zeroed" in err
