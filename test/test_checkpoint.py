"""Checkpoints (core/live/checkpoint.py): a format that cannot run code, one-line errors on junk,
old pickles only on explicit trust, and a refusal naming what a policy was not trained for."""

from __future__ import annotations

import math
import os
import pickle

import numpy as np
import pytest

from delay_rl_ros.core.live.checkpoint import (
    check_compatible,
    checkpoint_state,
    load_checkpoint,
    policy_metadata,
    resume_learner,
    save_checkpoint,
)
from delay_rl_ros.core.live.learner_parameters import LEARNER_DEFAULTS, build_learner

SMALL = dict(LEARNER_DEFAULTS) | {"table_size": 2**10, "seed": 3}


def _learner(**change):
    return build_learner(SMALL | change)


def _saved(tmp_path, name="policy.ckpt", **change):
    learner = _learner(**change)
    learner.agent.q.weights[:] = np.linspace(-1, 1, learner.agent.q.weights.size)
    learner.agent.updates, learner.episode = 40, 2
    path = tmp_path / name
    save_checkpoint(path, checkpoint_state(learner) | {"learned_from": "a bag"})
    return path, learner


def test_a_checkpoint_round_trips_without_pickle(tmp_path, monkeypatch):
    path, trained = _saved(tmp_path)
    assert path.exists() and path.name == "policy.ckpt"  # the user's name, no .npz added
    assert path.read_bytes()[:4] == b"PK\x03\x04"  # an npz archive

    def no_pickle(*a, **k):
        raise AssertionError("pickle used to read a checkpoint")
    monkeypatch.setattr(pickle, "load", no_pickle)
    monkeypatch.setattr(pickle, "loads", no_pickle)
    live = _learner(seed=9)
    state = resume_learner(live, path)
    np.testing.assert_array_equal(live.agent.q.weights, trained.agent.q.weights)
    assert live.agent.updates == 40 and live.episode == 2
    assert live.agent.rng.bit_generator.state == trained.agent.rng.bit_generator.state
    assert state["learned_from"] == "a bag"
    assert state["trained_for"] == policy_metadata(SMALL)


@pytest.mark.parametrize("data", [
    os.urandom(4096), b"", b"PK\x03\x04" + os.urandom(200), b"\x80\x05" + os.urandom(100),
    b"garbage that is text"], ids=["random", "empty", "zip-junk", "pickle-junk", "text"])
def test_junk_is_one_line_never_a_traceback(tmp_path, data):
    path = tmp_path / "junk.ckpt"
    path.write_bytes(data)
    with pytest.raises(ValueError) as err:
        load_checkpoint(path)
    assert str(err.value).startswith(f"checkpoint {path}") and "\n" not in str(err.value)


def test_random_bytes_are_one_line_even_when_pickles_are_trusted(tmp_path):
    rng = np.random.default_rng(0)
    for i in range(30):
        path = tmp_path / f"r{i}.ckpt"
        path.write_bytes(b"\x80" + rng.bytes(int(rng.integers(1, 300))))
        with pytest.raises(ValueError) as err:
            load_checkpoint(path, trust_pickle=True)
        assert "\n" not in str(err.value)


def test_a_truncated_checkpoint_is_one_line(tmp_path):
    path, _ = _saved(tmp_path)
    data = path.read_bytes()
    for cut in (10, len(data) // 2, len(data) - 30):
        path.write_bytes(data[:cut])
        with pytest.raises(ValueError, match=f"checkpoint {path}") as err:
            resume_learner(_learner(), path)
        assert "\n" not in str(err.value)


def test_an_old_pickle_loads_only_when_trusted(tmp_path):
    learner = _learner()
    path = tmp_path / "old.pkl"
    path.write_bytes(pickle.dumps(learner.agent.state_dict() | {"episode": 5}))
    with pytest.raises(ValueError, match="old pickle checkpoint.*--trust-pickle") as err:
        resume_learner(_learner(), path)
    assert "\n" not in str(err.value)
    live = _learner()
    resume_learner(live, path, trust_pickle=True)
    assert live.episode == 5
    trusting = _learner(trust_pickle=True)  # the learner parameter (learner_node -p ...)
    resume_learner(trusting, path)
    assert trusting.episode == 5


def test_a_pickle_that_runs_code_is_not_run(tmp_path):
    marker = tmp_path / "ran"

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))
    path = tmp_path / "evil.ckpt"
    path.write_bytes(pickle.dumps(Evil()))
    with pytest.raises(ValueError, match="old pickle"):
        load_checkpoint(path)
    assert not marker.exists()


@pytest.mark.parametrize("change, named", [
    ({"torque_limits": [2.0, 1.0]}, "torque_grid .*parameter torque_limits/torque_steps"),
    ({"torque_steps": 3}, "torque_grid"),
    ({"control_period": 0.02}, "h 0.05 .*this learner: 0.02.*control_period"),
    ({"end_on_goal": True}, "goal_protocol hold .*absorbing"),
    ({"goal_angle": 0.2}, "goal_region"),
    ({"joint_names": ["shoulder", "elbow"]}, r"joint_names \[joint1, joint2\]"),
    ({"algorithm": "dQ(0.92)"}, "method dSARSA"),
    ({"identify_arm": [1.0, 1.0, 1.0, 0.1, 0.05, 0.5, 0.5, 0.1, 0.1]}, "arm .*identify_arm"),
    ({"state_widths": "paper"}, "state_widths pi"),
])
def test_a_mismatched_deployment_is_refused_in_one_line(tmp_path, change, named):
    path, _ = _saved(tmp_path)
    live = _learner(**change)
    before = live.agent.q.weights.copy()
    with pytest.raises(ValueError, match=named) as err:
        resume_learner(live, path)
    message = str(err.value)
    assert message.startswith(f"checkpoint {path} was trained for another setup: ")
    assert "\n" not in message
    np.testing.assert_array_equal(live.agent.q.weights, before)  # nothing loaded


def test_table_size_mismatch_names_the_parameter():
    with pytest.raises(ValueError, match="table_size 1024 .*this learner: 2048"):
        check_compatible(policy_metadata(SMALL), SMALL | {"table_size": 2048})


def test_rates_and_timeouts_may_differ():
    """alpha, epsilon, train, timeouts, the seed: not what the weights mean."""
    check_compatible(policy_metadata(SMALL), SMALL | {"alpha": 0.1, "epsilon": 0.0,
                                                      "train": False, "seed": 7,
                                                      "state_timeout": 3.0})
    check_compatible(None, SMALL)  # an old checkpoint that does not say


def test_several_differences_are_named_on_one_line():
    with pytest.raises(ValueError) as err:
        check_compatible(policy_metadata(SMALL), SMALL | {"control_period": 0.1,
                                                          "table_size": 2048})
    assert "control_period" in str(err.value) and "table_size" in str(err.value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("joints, limits", [(["a", "b"], [1.5, 1.0]), (["j"], [1.0]),
                                            (["a", "b", "c"], [1.0, 1.0, 1.0])])
def test_a_checkpoint_for_other_joints_is_refused_in_one_line_naming_them(joints, limits):
    """Whatever else differs with them (the grid, the tiles), the joints are the one reason."""
    with pytest.raises(ValueError) as err:
        check_compatible(policy_metadata(SMALL), SMALL | {"joint_names": joints,
                                                          "torque_limits": limits})
    message = str(err.value)
    assert f"joint_names [joint1, joint2] (this learner: [{', '.join(joints)}]" in message
    assert "deploys only on the joints it was trained for" in message
    assert "\n" not in message
    if len(joints) != 2:  # the grid, the pose and the tiles differ with the joint count
        assert "torque_grid" not in message and "tiles" not in message


def test_the_checkpoint_records_its_joints_and_tiles():
    meta = policy_metadata(SMALL)
    assert meta["joint_names"] == ["joint1", "joint2"]
    assert meta["tiles"] == {"widths": [math.pi / 10, math.pi / 10, math.pi, math.pi],
                             "wrapped": [True, True]}


def test_a_checkpoint_from_before_joints_and_tiles_were_checked_still_loads(tmp_path):
    """An .npz written before ``trained_for`` recorded the tiles loads as before (what it does
    not say is not compared); one before it recorded anything too."""
    _, trained = _saved(tmp_path)
    state = checkpoint_state(trained)
    for drop in (("tiles",), ("tiles", "joint_names")):
        old = dict(state) | {"trained_for": {k: v for k, v in state["trained_for"].items()
                                             if k not in drop}}
        path = tmp_path / f"old{len(drop)}.ckpt"
        save_checkpoint(path, old)
        live = _learner()
        resume_learner(live, path)
        np.testing.assert_array_equal(live.agent.q.weights, trained.agent.q.weights)
    path = tmp_path / "older.ckpt"
    save_checkpoint(path, {k: v for k, v in state.items() if k != "trained_for"})
    resume_learner(_learner(), path)
