"""The arm description (core.arm.arm_description): the paper's arm reproduces today's numbers,
YAML and MuJoCo models load into it, the goal region follows the goal pose, bad input is one
line, and domain-randomization draws stay in their ranges."""

import math

import numpy as np
import pytest

from delay_rl_ros.core.arm.arm_description import (
    EXAMPLE_YAML,
    PAPER_ARM,
    RANDOMIZE_DEFAULTS,
    ArmDescription,
    parse_number,
)
from delay_rl_ros.core.envs.two_link_arm import arm_in_region, in_goal_region, torque_grid
from delay_rl_ros.core.live.learner_parameters import LEARNER_DEFAULTS, build_learner
from delay_rl_ros.core.runs.arm import STATE_WIDTHS, paper_arm_q, random_start_states


def chain_mjcf(n: int, limited: bool = False) -> str:
    """An n-link planar chain (hinges about z), each joint actuated up to ±1 N·m."""
    rng = 'limited="true" range="-2 2"' if limited else ""
    body = ""
    for i in reversed(range(n)):
        body = (f'<body name="l{i}" pos="{0.3 if i else 0} 0 0"><joint name="j{i}" type="hinge" '
                f'axis="0 0 1" damping="0.05" {rng} actuatorfrclimited="true" '
                f'actuatorfrcrange="-1 1"/><inertial pos="0.15 0 0" mass="0.5" '
                f'diaginertia="0.01 0.01 0.01"/>{body}</body>')
    return (f'<mujoco><compiler angle="radian"/><option timestep="0.01" gravity="0 0 0"/>'
            f'<worldbody>{body}</worldbody><keyframe><key name="goal" '
            f'qpos="{" ".join(["0.5"] * n)}"/></keyframe></mujoco>')


def test_the_paper_arm_is_the_default_and_reproduces_todays_layout():
    assert ArmDescription() == PAPER_ARM
    assert ArmDescription.from_learner_parameters(LEARNER_DEFAULTS) == PAPER_ARM
    assert np.array_equal(PAPER_ARM.torque_grid(), torque_grid())
    assert PAPER_ARM.state_widths() == STATE_WIDTHS["pi"]  # 2π/20 and 4π/4, exactly
    mine, todays = PAPER_ARM.q_function(aug_m=1, table_size=2**10), paper_arm_q(
        1, table_size=2**10)
    assert np.array_equal(mine.coder.inv_widths, todays.coder.inv_widths)
    assert np.array_equal(mine.coder.periods, todays.coder.periods)
    assert np.array_equal(mine.action_grid, todays.action_grid)
    learner_q = build_learner(dict(LEARNER_DEFAULTS) | {"table_size": 2**10}).agent.q
    assert np.array_equal(mine.coder.inv_widths[:4], learner_q.coder.inv_widths[:4])
    # the start distribution, draw for draw
    a = PAPER_ARM.start_states(50, np.random.default_rng(7))
    b = random_start_states(50, np.random.default_rng(7))
    assert np.array_equal(a, b)
    paper_widths = ArmDescription.from_learner_parameters(
        dict(LEARNER_DEFAULTS) | {"state_widths": "paper"})
    assert paper_widths.state_widths() == STATE_WIDTHS["paper"]


def test_the_goal_region_is_eq14_at_pose_zero_and_follows_the_pose():
    rng = np.random.default_rng(0)
    cont = np.ones(2, dtype=bool)
    for _ in range(2000):
        x = np.r_[rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.3, 0.3, 2)]
        assert in_goal_region(x, np.zeros(2), cont, 0.17, 0.2) == arm_in_region(x, 0.17, 0.2)
    up = np.array([math.pi / 2, 0.0])
    assert in_goal_region(np.array([math.pi / 2 + 0.1, -0.1, 0.0, 0.1]), up, cont, 0.17, 0.2)
    assert not in_goal_region(np.array([0.1, 0.0, 0.0, 0.0]), up, cont, 0.17, 0.2)
    # around ±π the difference wraps on continuous joints, not on limited ones
    edge = np.array([math.pi - 0.05, 0.0])
    x = np.array([-math.pi + 0.05, 0.0, 0.0, 0.0])
    assert in_goal_region(x, edge, cont, 0.17, 0.2)
    assert not in_goal_region(x, edge, np.zeros(2, dtype=bool), 0.17, 0.2)


def test_yaml_reads_pi_and_overrides_the_base(tmp_path):
    path = tmp_path / "arm.yaml"
    path.write_text(EXAMPLE_YAML)
    d = ArmDescription.from_yaml(path)
    assert d.with_changes(randomize=dict(RANDOMIZE_DEFAULTS)) == PAPER_ARM
    assert d.randomize == {"mass_scale": (0.8, 1.25), "motor_lag": (0.005, 0.02)}
    path.write_text("arm_description:\n  goal: {pose: [pi/2, 0], angle: 0.3}\n")
    d = ArmDescription.from_yaml(path)
    assert d.goal_pose == (math.pi / 2, 0.0) and d.goal_angle == 0.3
    assert d.torque_limits == PAPER_ARM.torque_limits  # the rest from the base
    assert parse_number("x", "-3pi/4") == -3 * math.pi / 4
    assert parse_number("x", "2*pi") == 2 * math.pi


@pytest.mark.parametrize("text, match", [
    ("arm_description:\n  joints: [a, b, c]\n  torque_limits: [1, 1]\n", "torque_limits"),
    ("arm_description:\n  speed: 3\n", "unknown key"),
    ("arm_description:\n  randomize: {payload: [0, 1]}\n", "not a knob"),
    ("arm_description:\n  randomize: {mass_scale: [1.2, 0.8]}\n", "randomize.mass_scale"),
    ("arm_description:\n  randomize: {mass_scale: [0, 1]}\n", "mass_scale"),
    ("arm_description:\n  goal: {pose: [one, 0]}\n", "goal.pose"),
    ("arm_description:\n  torque_steps: 1\n", "torque_steps"),
    ("arm_description:\n  position_ranges: [[1, -1], [0, 1]]\n", "position_ranges"),
    ("something_else: {}\n", "arm_description:"),
    ("arm_description: [\n", "not valid YAML"),
])
def test_bad_descriptions_are_one_line_errors(tmp_path, text, match):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match) as err:
        ArmDescription.from_yaml(path)
    assert "\n" not in str(err.value)


def test_a_mujoco_model_gives_its_limits_keyframes_and_joint_count(tmp_path):
    from delay_rl_ros.core.plants import VERTICAL_ARM_MODEL, make_engine

    pytest.importorskip("mujoco")
    v = ArmDescription.from_engine(make_engine("mujoco", VERTICAL_ARM_MODEL))
    assert v.torque_limits == (4.0, 2.0) and v.continuous == (True, True)
    assert v.goal_pose == pytest.approx((math.pi / 2, 0.0))
    assert v.start_low == pytest.approx((-math.pi / 2 - 0.1, -0.1))  # hanging at rest
    assert v.state_widths() == STATE_WIDTHS["pi"]
    for n in (1, 3):
        path = tmp_path / f"chain{n}.xml"
        path.write_text(chain_mjcf(n, limited=n == 3))
        d = ArmDescription.from_engine(make_engine("mujoco", str(path)))
        assert d.n_joints == n and d.goal_pose == (0.5,) * n
        assert d.torque_grid().shape == (5**n, n)
        q = d.q_function(table_size=2**10)
        assert q.state_dims == 2 * n
        if n == 3:  # limited joints: the range [-2, 2] in 20 tiles, no wrap
            assert d.continuous == (False,) * 3 and d.state_widths()[0] == pytest.approx(0.2)
            assert d.state_periods()[:3] == (0.0,) * 3
    # a joint the engine does not actuate is left to the model (issue 28: it was refused)
    elbow = ArmDescription.from_engine(make_engine("mujoco", VERTICAL_ARM_MODEL,
                                                   joints=("joint2",)))
    assert elbow.joints == ("joint2",) and elbow.n_joints == 1


def test_randomization_draws_stay_in_range_differ_and_are_seeded():
    draws = [PAPER_ARM.draw_knobs(np.random.default_rng(s)) for s in range(200)]
    for knob, (lo, hi) in RANDOMIZE_DEFAULTS.items():
        values = np.array([getattr(k, knob) for k in draws])
        assert values.min() >= lo and values.max() <= hi
        assert len(set(values)) == len(values)  # every draw differs
        assert values.max() - values.min() > 0.8 * (hi - lo)  # and spans the range
    assert PAPER_ARM.draw_knobs(np.random.default_rng(3)) == \
        PAPER_ARM.draw_knobs(np.random.default_rng(3))
    only_mass = PAPER_ARM.with_changes(randomize={"mass_scale": (0.9, 1.1)})
    k = only_mass.draw_knobs(np.random.default_rng(0))
    assert k.damping_scale == 1.0 and k.motor_lag == 0.0 and 0.9 <= k.mass_scale <= 1.1
