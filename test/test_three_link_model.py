"""The shipped three-link vertical arm (``models/three_link_vertical_arm.xml``, issue 28,
item 5): it loads as written (three motors, gear × ctrlrange), its comment's gravity figures
are the model's, and the plant-stepping run learns on all three joints with the 125-action
product grid."""

from __future__ import annotations

import math

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from delay_rl_ros.core.arm.arm_description import ArmDescription  # noqa: E402
from delay_rl_ros.core.plants import make_engine  # noqa: E402
from delay_rl_ros.core.runs.plant_arm import run_plant_arm  # noqa: E402

MODEL = "three_link_vertical_arm.xml"


def test_it_loads_with_its_motors_and_keyframes():
    engine = make_engine("mujoco", MODEL)
    desc = ArmDescription.from_engine(engine)
    assert desc.joints == ("joint1", "joint2", "joint3")
    assert desc.torque_limits == (4.0, 3.0, 1.5)
    np.testing.assert_allclose(desc.goal_pose, (math.pi / 2, -math.pi / 2, math.pi / 2))
    assert desc.torque_grid().shape == (125, 3)


def test_the_gravity_torques_are_those_its_comment_gives():
    engine = make_engine("mujoco", MODEL)
    m, d = engine.model, engine.data
    for key, expected in (("goal", (2.21, 2.21, 0.0)), ("home", (0.0, 0.0, 0.0))):
        mujoco.mj_resetDataKeyframe(m, d, m.key(key).id)
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(d.qfrc_bias, expected, atol=0.01)
    d.qpos[:] = 0.0  # stretched out horizontally: more than the shoulder's 4 N·m
    mujoco.mj_forward(m, d)
    assert d.qfrc_bias[0] == pytest.approx(7.5, abs=0.01)
    assert d.qfrc_bias[0] > engine.torque_limits[0]  # so it must swing up


def test_the_plant_stepping_run_learns_on_three_joints():
    engine = make_engine("mujoco", MODEL)
    desc = ArmDescription.from_engine(engine)
    info: dict = {}
    returns, _, q = run_plant_arm("dSARSA(0.92)", engine, description=desc, n_episodes=3,
                                  delay_steps=0.8, seed=1, info=info)
    assert info["steps"] == 3 * 60 and np.all(np.isfinite(returns))
    assert np.count_nonzero(q.weights) > 0
    assert not np.allclose(engine.data.qpos, engine.model.key("home").qpos)  # it moved


def test_the_sim_takes_the_models_joints_and_says_what_else_it_needs():
    from delay_rl_ros.core.arm.plant import SimConfig

    cfg = SimConfig(plant="mujoco", model=MODEL)
    engine = cfg.engine()
    named = cfg.with_model_joints(engine)  # left at the default: the model's own names
    assert named.joint_names == ("joint1", "joint2", "joint3")
    assert named.start(np.random.default_rng(0), engine).shape == (6,)
    with pytest.raises(ValueError, match="must name 2 joints for plant 'analytic'"):
        SimConfig(joint_names=("a", "b", "c"))
    with pytest.raises(ValueError, match="start_state' must be empty .* or 6 numbers"):
        SimConfig(plant="mujoco", model=MODEL, joint_names=("joint1", "joint2", "joint3"),
                  start_state=(0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="the sim needs 2 joints"):  # named, but not the model's
        SimConfig(plant="mujoco", model=MODEL, joint_names=("a", "b")).engine()
