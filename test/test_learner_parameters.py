"""The learner's parameters → LiveLearner (one construction for the node, bags and benchmarks)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from delay_rl_ros.core.envs.two_link_arm import torque_grid
from delay_rl_ros.core.live.learner_parameters import (
    LEARNER_DEFAULTS,
    LEARNER_PARAMETERS,
    LearnerParameters,
    build_learner,
    load_learner_parameters,
)


def params(**overrides):
    return dict(LEARNER_DEFAULTS, table_size=2**16, seed=0) | overrides


def test_defaults_build_the_papers_learner():
    learner = build_learner(params())
    assert learner.agent.method.name == "dSARSA(0.92)"
    assert learner.config.episode_steps == 60 and learner.config.h == 0.05
    np.testing.assert_array_equal(learner.grid, torque_grid())
    assert all(entry[1] for entry in LEARNER_PARAMETERS.values())


def test_torque_grid_follows_limits_and_steps():
    learner = build_learner(params(torque_limits=[3.0, 2.0], torque_steps=3))
    assert learner.grid.shape == (9, 2)
    np.testing.assert_array_equal(learner.grid[0], [-3.0, -2.0])
    np.testing.assert_array_equal(learner.grid[-1], [3.0, 2.0])
    np.testing.assert_array_equal(learner.grid[4], [0.0, 0.0])


@pytest.mark.parametrize("name, value, message", [
    ("torque_limits", [1.0], "torque_limits must be 2 positive numbers"),
    ("torque_limits", [1.0, -1.0], "torque_limits must be 2 positive numbers"),
    ("torque_steps", 1, "'torque_steps' must be in [2, 101]"),
    ("state_widths", "wide", "state_widths must be 'pi' or 'paper'"),
    ("joint_names", ["a"], "torque_limits must be 1 positive numbers"),
    ("joint_names", ["a", "a"], "joint_names must be 1 or more distinct names"),
    ("joint_names", [], "joint_names must be 1 or more distinct names"),
    ("algorithm", "TD(7)", "TD(7)"),
    ("control_period", 0.0, "'control_period' must be in [0.0001, 10]"),
    ("control_period", float("nan"), "'control_period' must be in [0.0001, 10]"),
    ("goal_pose", [0.1], "goal_pose must be empty (the pose 0) or 2 angles"),
    ("alpha", "fast", "'alpha' must be like 0.4"),
    ("delay_source", "identify", None),
    ("delay_source", "guess", "delay_source must be one of"),
])
def test_bad_parameter_is_one_clear_error(name, value, message):
    """One check for every giver: building a learner, the typed set and the file reader."""
    if message is None:  # valid for the paper's arm
        build_learner(params(**{name: value}))
        return
    for make in (build_learner, LearnerParameters.from_dict,
                 lambda p: load_learner_parameters(overrides=p)):
        with pytest.raises(ValueError, match=re.escape(message)) as err:
            make(params(**{name: value}))
        assert "\n" not in str(err.value)


@pytest.mark.parametrize("overrides", [
    {}, {"algorithm": "SARSA(0.92)+aug", "augment_steps": 2}, {"algorithm": "dQ(0)"},
    {"delay_source": "estimate"}, {"delay_source": "fixed"}, {"train": False},
    {"effective_action": "median"}, {"torque_steps": 3, "state_widths": "paper"},
])
def test_warm_up_runs_for_every_kind_of_learner_and_leaves_it_alone(overrides):
    """learner_node calls warm_up at start: it must work for any valid parameter set."""
    from delay_rl_ros.core.live.learner_parameters import warm_up

    params = dict(LEARNER_DEFAULTS) | {"table_size": 2**12, "seed": 1} | overrides
    learner = build_learner(params)
    before = learner.agent.q.weights.copy()
    warm_up(params)
    np.testing.assert_array_equal(learner.agent.q.weights, before)
    assert learner.agent.updates == 0


def test_every_default_has_one_source():
    """The learner's, the arm's and analyze's defaults are the same numbers (defined in
    two_link_arm.py and delay_estimation.py, named by LearnerConfig and the parameter table)."""
    import argparse

    from delay_rl_ros.cli import analyze as analyze_cli
    from delay_rl_ros.core.envs import two_link_arm as arm
    from delay_rl_ros.core.live.live_learner import LearnerConfig

    config = LearnerConfig()
    assert LEARNER_DEFAULTS["goal_angle"] == arm.GOAL_ANGLE == config.goal_angle
    assert LEARNER_DEFAULTS["goal_velocity"] == arm.GOAL_VELOCITY == config.goal_velocity
    assert tuple(LEARNER_DEFAULTS["torque_limits"]) == arm.TORQUE_LIMITS
    assert LEARNER_DEFAULTS["torque_steps"] == arm.TORQUE_STEPS
    assert LEARNER_DEFAULTS["control_period"] == arm.DEFAULT_H == config.h
    assert config.episode_steps * config.h == pytest.approx(LEARNER_DEFAULTS["episode_duration"])
    parser = argparse.ArgumentParser()
    analyze_cli.register(parser.add_subparsers())
    args = parser.parse_args(["analyze", "bag", "--out", "x"])
    assert args.echo_timeout == LEARNER_DEFAULTS["echo_timeout"] == config.echo_timeout
    assert args.delay_window == LEARNER_DEFAULTS["delay_window"] == config.delay_window


def test_the_shipped_yaml_holds_every_parameter_with_its_default():
    """config/learner_node.yaml lists every parameter at its default (the empty typed lists,
    which YAML cannot type, are commented there)."""
    import yaml

    shipped = yaml.safe_load(open("config/learner_node.yaml"))["/**"]["ros__parameters"]
    unset = {k for k, v in LEARNER_PARAMETERS.items() if getattr(v[0], "ros_type", None)}
    assert set(shipped) == set(LEARNER_DEFAULTS) - unset
    assert all(shipped[k] == LEARNER_DEFAULTS[k] for k in shipped)


def test_the_typed_set_round_trips_and_is_typed():
    p = LearnerParameters.from_dict({"alpha": 1, "torque_limits": [2, 1],
                                     "joint_names": ["a", "b"]})
    assert p.alpha == 1.0 and isinstance(p.alpha, float)
    assert p.torque_limits == (2.0, 1.0) and p.joint_names == ("a", "b")
    assert LearnerParameters.from_dict(p.as_dict()) == p
    assert p.as_dict()["torque_limits"] == [2.0, 1.0] and dict(p) == p.as_dict()
    assert p.with_changes(alpha=0.2).alpha == 0.2 and p.alpha == 1.0
    assert set(p.as_dict()) == set(LEARNER_DEFAULTS)
    with pytest.raises(ValueError, match="learner parameter 'alhpa' does not exist"):
        LearnerParameters.from_dict({"alhpa": 0.3})
    arm = p.arm()
    assert arm.joints == ("a", "b") and arm.torque_limits == (2.0, 1.0)
    import array  # rclpy hands double arrays over as array.array

    assert LearnerParameters(torque_limits=array.array("d", [2.0, 1.0])).torque_limits == (2.0,
                                                                                          1.0)
    with pytest.raises(ValueError, match="'torque_limits' must be like"):
        LearnerParameters(torque_limits="2, 1")


def test_an_arm_description_yaml_supplies_the_arm(tmp_path):
    f = tmp_path / "arm.yaml"
    f.write_text("arm_description:\n  joints: [hip, knee, ankle]\n  torque_limits: [3, 2, 1]\n"
                 "  torque_steps: 3\n  continuous: [false, false, true]\n"
                 "  position_ranges: [[-1, 1], [-2, 0], [-pi, pi]]\n"
                 "  goal: {pose: [0.5, -1, 0]}\n")
    p = LearnerParameters.from_dict({"arm_description": str(f), "table_size": 2**10})
    assert p.joint_names == ("hip", "knee", "ankle") and p.torque_steps == 3
    assert p.goal_pose == (0.5, -1.0, 0.0)
    learner = build_learner(p)
    assert learner.grid.shape == (27, 3)
    widths = 1 / learner.agent.q.coder.inv_widths[:3]
    np.testing.assert_allclose(widths, [0.1, 0.1, np.pi / 10])
    assert list(learner.agent.q.coder.periods[:3]) == [0.0, 0.0, 2 * np.pi]
    with pytest.raises(ValueError, match="state_widths: the arm_description gives the tiles"):
        LearnerParameters.from_dict({"arm_description": str(f), "state_widths": "paper"})
    with pytest.raises(ValueError, match=r"^arm_description .*nowhere.yaml"):
        LearnerParameters.from_dict({"arm_description": str(tmp_path / "nowhere.yaml")})
