"""The offline environment on any plant engine (issue 22 §1): the analytic engine is eq. (13)
to round-off, the MuJoCo paper arm agrees with it, and the real-arm knobs change the motion."""

import numpy as np
import pytest

from delay_rl_ros.core.envs.delayed_arm import DelayedTwoLinkArmEnv
from delay_rl_ros.core.plants import PAPER_ARM_MODEL, REAL_ARM, make_engine


def _run(engine, steps=40):
    env = DelayedTwoLinkArmEnv(delay_steps=0.74, seed=5, engine=engine)
    x, _ = env.reset(options={"state": [0.4, -1.0, 0.0, 0.0]})
    rng = np.random.default_rng(1)
    states = []
    for _ in range(steps):
        x, *_ = env.step(env.action_grid[rng.integers(25)])
        states.append(x)
    return np.array(states)


def test_the_analytic_engine_is_the_env_s_own_integration():
    assert np.allclose(_run(make_engine("analytic")), _run(None), rtol=0, atol=1e-9)


def test_the_mujoco_paper_arm_agrees_and_the_real_arm_differs():
    """20 steps stay below the speed where eq. (13)'s integration clips the velocity (MuJoCo
    does not clip: the engines part there, by design)."""
    reference = _run(None, 20)
    assert np.max(np.abs(reference[:, 2:])) < 6.0
    mujoco = _run(make_engine("mujoco", PAPER_ARM_MODEL), 20)
    assert np.max(np.abs(mujoco - reference)) < 1e-9
    real = _run(make_engine("mujoco", PAPER_ARM_MODEL, knobs=REAL_ARM), 20)
    assert np.max(np.abs(real - reference)) > 0.05


def test_an_engine_with_other_than_two_joints_is_refused():
    class OneJoint:
        n_joints = 1

    with pytest.raises(ValueError, match="two-joint plant engine"):
        DelayedTwoLinkArmEnv(engine=OneJoint())
