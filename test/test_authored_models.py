"""Models as people write them (issue 28, item 1), tried on one that nobody here wrote:
Gymnasium's MuJoCo reacher (``reacher.xml``, MIT licence, shipped in the pinned gymnasium
package): two motored hinges, a target on two unactuated slide joints, torque given by
``gear`` × ``ctrlrange``, the elbow limited to ±3 rad."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
gymnasium = pytest.importorskip("gymnasium")

from delay_rl_ros.core.arm.arm_description import ArmDescription  # noqa: E402
from delay_rl_ros.core.plants import make_engine  # noqa: E402
from delay_rl_ros.core.runs.plant_arm import run_plant_arm  # noqa: E402

REACHER = Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets" / "reacher.xml"
JOINTS = ("joint0", "joint1")


def test_the_motors_gear_and_ctrlrange_give_the_torque_range():
    engine = make_engine("mujoco", str(REACHER), JOINTS)
    np.testing.assert_array_equal(engine.torque_limits, [200.0, 200.0])  # gear 200 × |±1|
    assert engine.state_joints == ("joint0", "joint1", "target_x", "target_y")


def test_a_joint_limit_from_the_model_caps_the_motor():
    engine = make_engine("mujoco", "two_link_arm.xml")  # actuatorfrcrange ±1.5 / ±1 N·m
    np.testing.assert_array_equal(engine.torque_limits, [1.5, 1.0])


def test_the_description_takes_the_actuated_joints_and_leaves_the_target_alone():
    desc = ArmDescription.from_engine(make_engine("mujoco", str(REACHER), JOINTS))
    assert desc.joints == JOINTS and desc.torque_limits == (200.0, 200.0)
    assert desc.continuous == (True, False)  # joint0 unlimited, joint1 limited
    assert desc.position_ranges == ((-math.pi, math.pi), (-3.0, 3.0))


def test_learning_on_the_reacher_steps_only_its_actuated_joints():
    engine = make_engine("mujoco", str(REACHER), JOINTS)
    desc = ArmDescription.from_engine(engine)
    info: dict = {}
    returns, _, q = run_plant_arm("dSARSA(0.92)", engine, description=desc, n_episodes=3,
                                  delay_steps=0.74, seed=2, info=info)
    assert info["steps"] == 3 * 60 and np.all(np.isfinite(returns))
    assert np.count_nonzero(q.weights) > 0  # it learned
    m, d = engine.model, engine.data
    target = [m.jnt_qposadr[m.joint(j).id] for j in ("target_x", "target_y")]
    np.testing.assert_allclose(d.qpos[target], m.qpos0[target], atol=1e-12)  # not driven
    arm = engine.qpos_index
    assert not np.allclose(d.qpos[arm], m.qpos0[arm])  # the arm moved
