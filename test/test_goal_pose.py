"""Issue 22, the live side of "your arm as the plant": the live learner rewards around the
description's goal pose (learner parameter ``goal_pose``), the sim draws its starts from the
model's start distribution, and a checkpoint records the arm it was trained on."""

import json
import math

import numpy as np
import pytest

from delay_rl_ros.core.arm.arm_description import PAPER_ARM, ArmDescription
from delay_rl_ros.core.arm.plant import SimConfig, random_start_state
from delay_rl_ros.core.envs.two_link_arm import arm_goal_step
from delay_rl_ros.core.live.checkpoint import (
    ARM_KEYS,
    arm_metadata,
    check_compatible,
    deployment_parameters,
    describe_arm,
    load_checkpoint,
    policy_metadata,
    resume_learner,
    save_checkpoint,
)
from delay_rl_ros.core.live.learner_parameters import (
    LEARNER_DEFAULTS,
    build_learner,
    load_learner_parameters,
    parse_override,
)
from delay_rl_ros.core.plants import VERTICAL_ARM_MODEL, make_engine, resolve_model
from delay_rl_ros.experiments.delays import constant_delay
from delay_rl_ros.experiments.fine_tune import fine_tune
from delay_rl_ros.experiments.train import TrainSpec, checkpoint_of, train_run

pytest.importorskip("mujoco")
SMALL = {"table_size": 2**10}
UP = [math.pi / 2, 0.0]  # the vertical arm's goal keyframe


@pytest.fixture(scope="module")
def vertical():
    engine = make_engine("mujoco", VERTICAL_ARM_MODEL)
    return engine, ArmDescription.from_engine(engine)


@pytest.fixture(scope="module")
def vertical_checkpoint(tmp_path_factory, vertical):
    """A checkpoint as ``train arm --plant mujoco --model vertical_two_link_arm.xml`` writes."""
    _, desc = vertical
    spec = TrainSpec(dict(LEARNER_DEFAULTS) | SMALL, constant_delay(0.037), episodes=2,
                     eval_episodes=1, plant="mujoco", model=VERTICAL_ARM_MODEL,
                     description=desc)
    result, learner = train_run(spec)
    path = tmp_path_factory.mktemp("goal") / "vertical.ckpt"
    save_checkpoint(path, checkpoint_of(learner, spec, result))
    return path


def test_no_goal_pose_is_todays_goal_test_and_the_pose_0_agrees():
    default = build_learner(dict(LEARNER_DEFAULTS) | SMALL)
    assert default.goal_arm is None  # the parameter's default: eq. (14)'s arm_goal_step
    zero = build_learner(dict(LEARNER_DEFAULTS) | SMALL | {"goal_pose": [0.0, 0.0]})
    rng = np.random.default_rng(3)
    for _ in range(300):  # around the region's edges, angles in [−π, π) as the sim sends
        x = np.r_[rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.3, 0.3, 2)]
        for absorbing in (False, True):
            want = arm_goal_step(x, absorbing, 0.17, 0.2)
            assert default.goal_step(x, absorbing) == want == zero.goal_step(x, absorbing)


def test_the_goal_pose_moves_the_region_and_wraps():
    learner = build_learner(dict(LEARNER_DEFAULTS) | SMALL | {"goal_pose": UP})
    assert learner.goal_step(np.r_[UP, 0.0, 0.0], True) == (100.0, True)
    assert learner.goal_step(np.zeros(4), True) == (-1.0, False)
    assert learner.goal_step(np.r_[UP[0] + 0.1, 0.0, 0.0, 0.3], False) == (-1.0, False)
    near_pi = build_learner(dict(LEARNER_DEFAULTS) | SMALL | {"goal_pose": [math.pi, 0.0]})
    assert near_pi.goal_step(np.array([-math.pi + 0.05, 0.0, 0.0, 0.0]), False)[0] == 100.0


@pytest.mark.parametrize("value", [[1.0], [0.0, 1.0, 2.0]])
def test_a_goal_pose_of_the_wrong_length_is_one_line_naming_it(value):
    with pytest.raises(ValueError, match="goal_pose") as err:
        build_learner(dict(LEARNER_DEFAULTS) | SMALL | {"goal_pose": value})
    assert "\n" not in str(err.value)
    assert parse_override("goal_pose=[1.5708, 0]") == ("goal_pose", [1.5708, 0])
    params, _ = load_learner_parameters(overrides={"goal_pose": [1, 0]})
    assert params["goal_pose"] == [1, 0]


def test_fine_tuning_on_the_vertical_arm_counts_rewards_around_the_goal_pose(vertical):
    """The node's own loop on the MuJoCo vertical arm, started at rest upright: with the goal
    pose the first step is +100 and ends the episode (absorbing); around the pose 0 it is not."""
    engine, desc = vertical
    upright = desc.with_changes(start_low=tuple(UP), start_high=tuple(UP))
    params = SMALL | desc.learner_overrides() | {"train": False, "end_on_goal": True,
                                                 "episode_duration": 0.5}
    assert params["goal_pose"] == pytest.approx(UP)
    # a delay of 2 h: no command acts before the first reward, the arm stays balanced (in the
    # next episodes the previous one's last command, still in flight at the reset, acts)
    r = fine_tune(params, None, 0.6, engine, delay=0.1, description=upright)
    assert len(r.returns) >= 2 and r.returns[0] == 100.0 and r.goal_steps[0] == 1
    r0 = fine_tune(params | {"goal_pose": []}, None, 1.2, engine, delay=0.1,
                   description=upright)
    assert len(r0.returns) >= 1 and (r0.goal_steps == 0).all() and (r0.returns < 0).all()


def test_a_vertical_arm_checkpoint_records_its_arm_and_resumes_with_its_goal_pose(
        vertical_checkpoint, vertical, tmp_path):
    engine, desc = vertical
    state = load_checkpoint(vertical_checkpoint)
    meta = state["trained_for"]
    assert meta["goal_pose"] == pytest.approx(UP)
    assert meta["plant"] == "mujoco" and meta["randomize"] == {"on": False, "ranges": {}}
    model = resolve_model(VERTICAL_ARM_MODEL)
    import hashlib

    assert meta["model"] == {"name": "vertical_two_link_arm.xml",
                             "sha256": hashlib.sha256(model.read_bytes()).hexdigest()}
    assert meta["arm_description"]["model"] == "vertical_two_link_arm.xml"
    assert str(model.parent) not in json.dumps(meta)  # names, not paths
    assert describe_arm(meta) == ("trained on plant mujoco vertical_two_link_arm.xml (sha256 "
                                  f"{meta['model']['sha256'][:12]}), goal pose [1.5708, 0], "
                                  "randomize off")  # learner_node's resume log
    assert describe_arm({"plant": 1, "model": "x", "arm_description": 2}) != ""  # never raises
    params = state["trained_offline"]["params"]
    assert params["goal_pose"] == pytest.approx(UP)
    # deployed with its recorded parameters: fine-tunes toward the goal pose, keeps its arm
    out = tmp_path / "tuned.ckpt"
    r = fine_tune(params | {"train": True}, vertical_checkpoint, 0.6, engine,
                  description=desc, save_to=out)
    assert r.updates_after > r.updates_before and r.arm_notes == ()
    again = load_checkpoint(out)["trained_for"]
    assert again["goal_pose"] == pytest.approx(UP)
    assert {k: again[k] for k in ARM_KEYS} == {k: meta[k] for k in ARM_KEYS}
    # and how it was trained: bringup deploys the fine-tuned file as it deployed the first
    assert deployment_parameters(load_checkpoint(out)) == deployment_parameters(state)


def test_a_vertical_arm_checkpoint_is_refused_by_a_paper_arm_learner(vertical_checkpoint):
    learner = build_learner(dict(LEARNER_DEFAULTS) | SMALL)
    with pytest.raises(ValueError) as err:
        resume_learner(learner, vertical_checkpoint)
    text = str(err.value)
    assert "\n" not in text and "parameter goal_pose" in text and "torque_grid" in text


def test_a_knobs_only_difference_is_a_note_not_a_refusal(vertical_checkpoint, vertical):
    engine, desc = vertical
    meta = load_checkpoint(vertical_checkpoint)["trained_for"]
    params = load_checkpoint(vertical_checkpoint)["trained_offline"]["params"]
    randomized = arm_metadata(desc, "mujoco", engine.model_path, randomize=True)
    notes = check_compatible(meta, LEARNER_DEFAULTS | params, arm=randomized)
    assert len(notes) == 1 and "randomize" in notes[0]
    same = arm_metadata(desc, "mujoco", engine.model_path)
    assert check_compatible(meta, LEARNER_DEFAULTS | params, arm=same) == []
    analytic = arm_metadata(PAPER_ARM)
    assert {n.split()[2] for n in check_compatible(meta, LEARNER_DEFAULTS | params,
                                                   arm=analytic)} \
        == {"arm_description", "plant", "model"}


def test_an_old_checkpoint_without_the_new_entries_still_loads(vertical_checkpoint, tmp_path):
    state = load_checkpoint(vertical_checkpoint)
    params = LEARNER_DEFAULTS | state["trained_offline"]["params"] | SMALL
    for key in ("goal_pose", *ARM_KEYS):
        del state["trained_for"][key]
    old = tmp_path / "old.ckpt"
    save_checkpoint(old, state)
    learner = build_learner(params)
    resume_learner(learner, old)
    assert learner.arm is None and learner.agent.updates == state["updates"]
    assert set(policy_metadata(params)) - set(state["trained_for"]) == {"goal_pose"}


def test_the_sim_draws_its_starts_from_the_models_home_pose(vertical):
    engine, desc = vertical
    cfg = SimConfig(plant="mujoco", model=VERTICAL_ARM_MODEL, start_distribution="model")
    rng = np.random.default_rng(4)
    starts = np.array([cfg.start(rng, engine) for _ in range(50)])
    assert np.all(np.abs(starts[:, 0] + math.pi / 2) <= 0.1 + 1e-12)
    assert np.all(np.abs(starts[:, 1]) <= 0.1) and not starts[:, 2:].any()
    a, b = np.random.default_rng(7), np.random.default_rng(7)  # the default: as before
    assert np.array_equal(SimConfig().start(a), random_start_state(b))
    with pytest.raises(ValueError, match="start_distribution"):
        SimConfig(start_distribution="model")  # the analytic arm has no home keyframe
    with pytest.raises(ValueError, match="start_distribution"):
        SimConfig(start_distribution="home")


def test_bringup_deploys_a_vertical_arm_checkpoint_with_its_parameters_and_plant(
        vertical_checkpoint, tmp_path):
    from types import SimpleNamespace

    from delay_rl_ros.cli.bringup import checkpoint_deployment, learner_overrides

    args = SimpleNamespace(checkpoint=vertical_checkpoint, no_train=False, epsilon=None,
                           effective_action=None)
    learner, sim = checkpoint_deployment(args)
    assert sim == {"plant": "mujoco", "model": VERTICAL_ARM_MODEL,
                   "start_distribution": "model"}
    SimConfig(**sim)  # the sim accepts them
    overrides = learner_overrides(args)
    assert overrides["goal_pose"] == pytest.approx(UP) and overrides["torque_limits"] == [4, 2]
    assert overrides["checkpoint"] == str(vertical_checkpoint.resolve())
    resume_learner(build_learner(LEARNER_DEFAULTS | overrides), vertical_checkpoint)  # fits
    # a paper-arm checkpoint changes nothing of today's bringup; a new file brings nothing
    spec = TrainSpec(dict(LEARNER_DEFAULTS) | SMALL, constant_delay(0.037), episodes=1,
                     eval_episodes=1)
    result, trained = train_run(spec)
    state = checkpoint_of(trained, spec, result)
    learner, sim = deployment_parameters(state)
    assert sim == {} and learner["goal_pose"] == [] and learner["table_size"] == 2**10
    assert all(LEARNER_DEFAULTS[k] == v for k, v in learner.items() if k != "table_size")
    assert checkpoint_deployment(SimpleNamespace(checkpoint=tmp_path / "new.ckpt")) == ({}, {})
