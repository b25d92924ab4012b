"""Issue 19's goal, live: the learner with ``delay_source: identify`` tracks the control delay
within 3 ms on the sim's ros2_control profile with 1 mrad position noise and a 12-bit encoder,
from the positions alone (no velocity fitted, effort ignored), over real DDS.

The truth: ``sim/actuation_truth`` gives each command's effect instant at the plant; the
learner's ``command`` (stamped with the observation it answers) says which observation that
was, so the true delay of a command is its effect minus that observation's stamp (the delay the
effective action needs).
"""

from __future__ import annotations

import numpy as np
import pytest
from sensor_msgs.msg import JointState, TimeReference
from std_msgs.msg import Float64

from delay_rl_ros.nodes.common import stamp_to_seconds

pytestmark = pytest.mark.dds

LATENCY = 0.030


REAL_ARM_ON_MUJOCO = ["-p", "plant:=mujoco", "-p", "mass_scale:=1.2", "-p", "damping_scale:=1.5",
                      "-p", "coulomb_friction:=0.05", "-p", "armature:=0.01"]
"""``core.plants.REAL_ARM``'s physics on the MuJoCo paper arm: not the learner's model."""
MOTOR_LAG = 0.008  # [s] REAL_ARM's motor: a first-order lag acts as ~its time constant of delay


@pytest.mark.parametrize("plant, lag", [  # CI runs the real arm; the model and no-lag: slow
    pytest.param([], 0.0, marks=pytest.mark.slow),
    pytest.param(REAL_ARM_ON_MUJOCO, 0.0, marks=pytest.mark.slow),
    (REAL_ARM_ON_MUJOCO, MOTOR_LAG)],
                         ids=["analytic", "mujoco_real_arm_no_lag", "mujoco_real_arm"])
def test_identify_tracks_the_delay_within_3_ms_on_a_noisy_12_bit_arm(ros, plant, lag):
    """With a motor lag the torque reaches the joints ~the lag's time constant after the
    command is applied: identification sees that as delay, and the effective action needs it."""
    truth, commands, estimates = [], [], []
    ros.node.create_subscription(TimeReference, "sim/actuation_truth", lambda m: truth.append(
        (stamp_to_seconds(m.time_ref), stamp_to_seconds(m.header.stamp))), 5000)
    ros.node.create_subscription(JointState, "command_unused", lambda m: commands.append(
        stamp_to_seconds(m.header.stamp)) if m.header.frame_id != "zero_torque" else None, 5000)
    ros.node.create_subscription(Float64, "learner/control_delay",
                                 lambda m: estimates.append(m.data), 5000)
    ros.start("delay_rl_ros.nodes.sim_node", [
        "-p", "hardware_profile:=ros2_control", "-p", f"actuation_latency:={LATENCY}",
        "-p", "position_noise:=0.001", "-p", "encoder_bits:=12", "-p", "seed:=4",
        "-p", "start_state:=[0.3, -0.2, 0.0, 0.0]", *plant, "-p", f"motor_lag:={lag}"])
    ros.start("delay_rl_ros.nodes.learner_node", [
        "-p", "delay_source:=identify", "-p", "publish_ros2_control:=true",
        "-p", "identify_use_velocity:=false", "-p", "identify_use_effort:=false",
        "-p", "reset_service:=''", "-p", "episode_duration:=60.0", "-p", "seed:=2",
        "-p", "epsilon:=1.0", "-p", "table_size:=65536", "-r", "command:=command_unused"])
    ros.wait_for(lambda: len(commands) > 200 and len(estimates) > 100, 90,
                 "200 commands and the learner's delay estimates")
    stamps = np.array(sorted(commands))
    true = []
    for arrival, effect in truth:
        i = np.searchsorted(stamps, arrival, side="right") - 1
        if i >= 0 and arrival - stamps[i] < 0.025:
            true.append(effect - stamps[i])
    assert len(true) > 100
    true_delay = float(np.median(true[-100:]))
    estimate = estimates[-1]
    print(f"identified {estimate * 1e3:.2f} ms, true {true_delay * 1e3:.2f} ms "
          f"(median of the last 100 commands) + motor lag {lag * 1e3:.0f} ms")
    assert estimate == pytest.approx(true_delay + lag, abs=0.003), (estimate, true_delay, lag)
    assert true_delay > LATENCY
