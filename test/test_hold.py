"""Held joints (issue 28, item 2): joints the learner does not act on, held at a pose by the
plant's own PD servo with gravity compensation, as LEO's walking held four of its seven joints.
On the shipped three-link vertical arm: the shoulder and elbow learned, the wrist held."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
gymnasium = pytest.importorskip("gymnasium")

from delay_rl_ros.core.arm.arm_description import ArmDescription  # noqa: E402
from delay_rl_ros.core.plants import make_engine  # noqa: E402
from delay_rl_ros.core.plants.hold import HoldSpec  # noqa: E402
from delay_rl_ros.core.runs.plant_arm import run_plant_arm  # noqa: E402

MODEL = "three_link_vertical_arm.xml"
WRIST = HoldSpec(("joint3",), (0.4,), (8.0,), (0.3,))
REACHER = Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets" / "reacher.xml"


def _wrist_during(engine, torque, seconds: float = 2.0) -> np.ndarray:
    """The wrist's angle over ``seconds`` of ``torque`` on the learned joints, from hanging."""
    x = np.concatenate((engine.home, np.zeros(3)))
    x[engine.hold_index] = engine.hold.pose
    motor = np.zeros(engine.n_joints)
    out = []
    for _ in range(int(seconds / 0.05)):
        x, motor, _ = engine.advance(x, motor, np.asarray(torque, float), 0.05)
        out.append(x[engine.hold_index[0]])
    return np.array(out)


def test_the_held_joint_stays_at_its_pose_while_the_learned_ones_swing():
    engine = make_engine("mujoco", MODEL, hold=WRIST)
    assert engine.joint_names == ("joint1", "joint2")  # the others are learned
    wrist = _wrist_during(engine, [1.0, -1.0])
    assert np.max(np.abs(wrist - 0.4)) < 0.1, wrist  # held while the arm swings (at full
    # torque the shoulder spins at 20 rad/s and the load outgrows the wrist's 1.5 N·m motor)
    loose = make_engine("mujoco", MODEL, joints=("joint1", "joint2"))  # not held: it flops
    x = np.concatenate((loose.home, np.zeros(3)))
    x[2] = 0.4
    motor = np.zeros(2)
    free = []
    for _ in range(40):
        x, motor, _ = loose.advance(x, motor, np.array([1.0, -1.0]), 0.05)
        free.append(x[2])
    assert np.max(np.abs(np.array(free) - 0.4)) > 0.3


def test_gravity_compensation_removes_the_servos_sag():
    """The shoulder up, the forearm held horizontal and the hand up: the shoulder given
    exactly its gravity load, a soft PD alone sags under the forearm's weight."""
    x0 = np.array([1.5707963267948966, -1.5707963267948966, 1.5707963267948966, 0, 0, 0.0])
    sag = []
    for gravity in (False, True):
        spec = HoldSpec(("joint2", "joint3"), tuple(x0[1:3]), (5.0, 5.0), (0.5, 0.5), gravity)
        engine = make_engine("mujoco", MODEL, hold=spec)
        d = mujoco.MjData(engine.model)
        d.qpos[:] = x0[:3]
        mujoco.mj_forward(engine.model, d)
        lift = np.array([d.qfrc_bias[0]])  # the shoulder's own gravity load (2.2 N·m)
        x, motor = x0.copy(), np.zeros(1)
        for _ in range(60):  # 3 s
            x, motor, _ = engine.advance(x, motor, lift, 0.05)
        sag.append(float(np.max(np.abs(x[:3] - x0[:3]))))
    assert sag[1] < 0.01 and sag[0] > 0.2, sag


def test_learning_the_learned_joints_with_the_wrist_held():
    engine = make_engine("mujoco", MODEL, hold=WRIST)
    desc = ArmDescription.from_engine(engine)
    assert desc.joints == ("joint1", "joint2") and desc.torque_grid().shape == (25, 2)
    info: dict = {}
    returns, _, q = run_plant_arm("dSARSA(0.92)", engine, description=desc, n_episodes=3,
                                  delay_steps=0.8, seed=1, info=info)
    assert info["steps"] == 3 * 60 and np.all(np.isfinite(returns))
    assert np.count_nonzero(q.weights) > 0
    assert abs(engine.data.qpos[engine.hold_index[0]] - 0.4) < 0.3  # still held at the end


@pytest.mark.parametrize("model, spec, joints, needle", [
    (MODEL, HoldSpec(("elbow",), (0.0,), (5.0,), (0.1,)), (), "'elbow' is not a joint"),
    (MODEL, WRIST, ("joint1", "joint3"), "'joint3' is learned"),
    (MODEL, HoldSpec(("joint3",), (4.0,), (5.0,), (0.1,)), (), "within ±π"),
    (str(REACHER), HoldSpec(("joint1",), (3.5,), (5.0,), (0.1,)), ("joint0",),
     "outside its range"),
])
def test_bad_holds_are_one_line(model, spec, joints, needle):
    with pytest.raises(ValueError, match=needle) as exc:
        make_engine("mujoco", model, joints, hold=spec)
    assert "\n" not in str(exc.value)


def test_a_hold_section_reads_and_says_what_is_wrong():
    spec = HoldSpec.from_dict({"joints": ["joint3"], "pose": 0.4, "kp": 8, "kd": 0.3})
    assert spec == WRIST and HoldSpec.from_dict(spec.as_dict()) == spec
    with pytest.raises(ValueError, match="unknown key"):
        HoldSpec.from_dict({"joints": ["a"], "kp": 1, "gains": 2})
    with pytest.raises(ValueError, match="one value per held joint"):
        HoldSpec(("a", "b"), (0.0,), (1.0, 1.0), (0.0, 0.0))
    with pytest.raises(ValueError, match="kp must be > 0"):
        HoldSpec(("a",), (0.0,), (0.0,), (0.0,))


SEVEN_HELD = HoldSpec(("base_yaw", "upper_arm_roll", "forearm_roll", "wrist_roll"),
                      (0.0, 0.0, 0.0, 0.0), (10.0, 10.0, 5.0, 2.0), (1.0, 1.0, 0.5, 0.1))


def test_the_seven_joint_arm_learns_three_joints_while_four_are_held():
    """Issue 28, item 5: the shipped seven-joint arm, its three pitch joints learned (125
    actions), its yaw and three rolls held at 0 by the plant."""
    engine = make_engine("mujoco", "seven_joint_arm.xml", hold=SEVEN_HELD)
    desc = ArmDescription.from_engine(engine)
    assert desc.joints == ("shoulder_pitch", "elbow_pitch", "wrist_pitch")
    assert desc.torque_limits == (6.0, 4.0, 1.5) and desc.torque_grid().shape == (125, 3)
    info: dict = {}
    returns, _, q = run_plant_arm("dSARSA(0.92)", engine, description=desc, n_episodes=3,
                                  delay_steps=0.8, seed=2, info=info)
    assert info["steps"] == 3 * 60 and np.all(np.isfinite(returns))
    assert np.count_nonzero(q.weights) > 0
    held = engine.data.qpos[engine.hold_index]
    assert np.max(np.abs(held)) < 0.2, held  # the rolls and the yaw stay put
    assert not np.allclose(engine.data.qpos[engine.qpos_index], engine.home[engine.qpos_index])


def test_the_description_carries_the_hold_and_refuses_a_joint_both_learned_and_held():
    engine = make_engine("mujoco", "seven_joint_arm.xml", hold=SEVEN_HELD)
    desc = ArmDescription.from_engine(engine)
    assert desc.hold == SEVEN_HELD
    assert ArmDescription.from_dict(desc.as_dict()) == desc  # plain data and back
    assert ArmDescription.from_dict({"hold": None}, base=desc).hold is None
    with pytest.raises(ValueError, match="elbow_pitch both learned .* and held"):
        ArmDescription.from_dict({"hold": {"joints": ["elbow_pitch"], "kp": 5}}, base=desc)
