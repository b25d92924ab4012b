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


def _deployed_loop(params: dict):
    """The live learner loop as learner_node builds it, with a clock of its own."""
    from delay_rl_ros.core.live.learner_loop import LoopIO
    from delay_rl_ros.core.live.learner_parameters import build_loop

    clock, sent = [10**9], []
    loop = build_loop(params, LoopIO(node_clock_ns=lambda: clock[0],
                                     send=lambda s, a, *t: sent.append(a),
                                     wall=lambda: clock[0] / 1e9, perf=lambda: clock[0] / 1e9))
    return loop, clock, sent


def test_train_arm_on_the_reacher_deploys_on_the_live_learner_from_its_checkpoint(tmp_path,
                                                                                  capsys):
    """The third refusal of issue 28: the elbow limited to ±3 rad gave tiles (0.3 rad, not
    π/10) that the live learner could not rebuild. Now ``train arm`` writes them into the
    checkpoint and the live learner, given ``arm_description: <the checkpoint>`` (what the
    report and ``deployment_parameters`` say), rebuilds them, resumes and acts greedily."""
    import json

    from delay_rl_ros.cli.main import main
    from delay_rl_ros.core.live.checkpoint import (
        deployment_parameters,
        load_checkpoint,
        resume_learner,
    )
    from delay_rl_ros.core.live.learner_parameters import LEARNER_DEFAULTS

    out = tmp_path / "reacher.ckpt"
    code = main(["train", "arm", "--plant", "mujoco", "--model", str(REACHER), "--joints",
                 *JOINTS, "--episodes", "3", "--eval-episodes", "2", "--table-size", "4096",
                 "--workers", "1", "--no-progress", "--json", "--out", str(out)])
    report = json.loads(capsys.readouterr().out)
    assert code == 0
    assert report["deploy_learner_parameters"]["arm_description"] == str(out)
    state = load_checkpoint(out)
    assert state["trained_for"]["joint_names"] == list(JOINTS)
    assert state["trained_for"]["tiles"]["wrapped"] == [True, False]
    learner, sim = deployment_parameters(state, out)
    assert sim["joints"] == list(JOINTS)
    params = dict(LEARNER_DEFAULTS) | learner | {"train": False, "reset_service": "",
                                                  "checkpoint": str(out)}
    loop, clock, sent = _deployed_loop(params)
    widths = 1 / loop.learner.agent.q.coder.inv_widths[:4]
    np.testing.assert_allclose(widths, [math.pi / 10, 0.3, math.pi, math.pi])
    resume_learner(loop.learner, out)
    np.testing.assert_array_equal(loop.learner.agent.q.weights, state["weights"])
    for k in range(5):  # reacher's own joint_states: its joints and the target's
        clock[0] = 10**9 + k * 50_000_000
        loop.state(clock[0], ("target_x", "joint0", "joint1", "target_y"),
                   [0.1, 0.2, -2.5, 0.0], [0.0, 0.1, 0.0, 0.0])
    assert len(sent) == 5 and not loop.out.drops
    grid = loop.learner.grid
    assert grid.shape == (25, 2) and np.abs(grid).max() == 200.0
    want = loop.learner.agent.greedy_action(np.array([0.2, -2.5, 0.1, 0.0]))
    assert sent[-1] == want  # greedy on the trained weights
    # without the checkpoint's arm the parameters give other tiles: refused in one line
    plain = dict(LEARNER_DEFAULTS) | deployment_parameters(state)[0] | {"reset_service": ""}
    loop, _, _ = _deployed_loop(plain)
    with pytest.raises(ValueError, match="trained for another setup: tiles") as err:
        resume_learner(loop.learner, out)
    assert "\n" not in str(err.value)


def test_a_learned_joint_not_in_the_model_is_one_line():
    from delay_rl_ros.core.live.learner_parameters import LEARNER_DEFAULTS, LearnerParameters

    with pytest.raises(ValueError, match=r"arm_description .*elbow") as err:
        LearnerParameters.from_dict(dict(LEARNER_DEFAULTS) | {
            "arm_description": str(REACHER), "joint_names": ["joint0", "elbow"]})
    assert "\n" not in str(err.value)
    params = LearnerParameters.from_dict(dict(LEARNER_DEFAULTS) | {
        "arm_description": str(REACHER), "joint_names": list(JOINTS)})
    assert params.torque_limits == (200.0, 200.0)  # the model's: the description supplies it
    assert params.arm().position_ranges[1] == (-3.0, 3.0)
    with pytest.raises(ValueError, match=r"torque_limits \[1.0, 1.0\] is not the "
                                         r"arm_description's \[200.0, 200.0\]"):
        LearnerParameters.from_dict(dict(LEARNER_DEFAULTS) | {
            "arm_description": str(REACHER), "joint_names": list(JOINTS),
            "torque_limits": [1.0, 1.0]})
