"""Plant engines (core.plants): the MJCF paper arm against the analytic plant, the models the
product ships, URDF loading, and the lazy mujoco import."""

import math
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from delay_rl_ros.core.envs.two_link_arm import (
    DEFAULT_H,
    DEFAULT_MAX_SUBSTEP,
    TORQUE_LIMITS,
    ArmParameters,
    TwoLinkArm,
)
from delay_rl_ros.core.plants import (
    PAPER_ARM_MODEL,
    VERTICAL_ARM_MODEL,
    AnalyticEngine,
    make_engine,
    models_dir,
    resolve_model,
)

mujoco = pytest.importorskip("mujoco")
REPO = models_dir().parent


def _angle_error(a, b):
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    d[:2] = (d[:2] + math.pi) % (2 * math.pi) - math.pi
    return np.abs(d).max()


def _random_states(rng, n):
    # velocities away from the analytic arm's 2π clip (MuJoCo has none)
    return [(np.r_[rng.uniform(-math.pi, math.pi, 2), rng.uniform(-4.0, 4.0, 2)],
             rng.uniform(-1.0, 1.0, 2) * TORQUE_LIMITS) for _ in range(n)]


def test_the_paper_mjcf_repeats_the_numbers_of_arm_parameters():
    p, root = ArmParameters(), ET.parse(models_dir() / PAPER_ARM_MODEL).getroot()
    option = root.find("option")
    assert float(option.get("timestep")) == DEFAULT_MAX_SUBSTEP
    assert option.get("integrator") == "RK4" and option.get("gravity") == "0 0 0"
    link1 = root.find("worldbody/body")
    link2 = link1.find("body")
    for body, m, c, inertia, b, limit in ((link1, p.m1, p.c1, p.I1, p.b1, TORQUE_LIMITS[0]),
                                         (link2, p.m2, p.c2, p.I2, p.b2, TORQUE_LIMITS[1])):
        inertial, joint = body.find("inertial"), body.find("joint")
        assert float(inertial.get("mass")) == m
        assert [float(v) for v in inertial.get("pos").split()] == [c, 0.0, 0.0]
        assert float(inertial.get("diaginertia").split()[2]) == inertia  # about the z axis
        assert float(joint.get("damping")) == b
        assert joint.get("axis") == "0 0 1"
        assert [float(v) for v in joint.get("actuatorfrcrange").split()] == [-limit, limit]
    assert [float(v) for v in link2.get("pos").split()] == [p.l1, 0.0, 0.0]


def test_mujoco_paper_arm_matches_the_analytic_plant_over_control_steps():
    engine = make_engine("mujoco", PAPER_ARM_MODEL)
    analytic = make_engine("analytic")
    assert engine.max_substep == DEFAULT_MAX_SUBSTEP  # RK4 at 10 ms: 5 sub-steps per 0.05 s
    assert engine.model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    worst = 0.0
    for x, tau in _random_states(np.random.default_rng(0), 200):
        y_m, _ = engine.step(x, tau, DEFAULT_H)
        y_a, _ = analytic.step(x, tau, DEFAULT_H)
        worst = max(worst, _angle_error(y_m, y_a))
    assert worst < 1e-9
    # and so does a trajectory of 100 control steps (5 s)
    x_m = x_a = np.array([2.0, -1.0, 0.0, 0.0])
    rng = np.random.default_rng(1)
    for _ in range(100):
        tau = rng.uniform(-1.0, 1.0, 2) * TORQUE_LIMITS
        x_m, _ = engine.step(x_m, tau, DEFAULT_H)
        x_a = TwoLinkArm().integrate(x_a, tau, DEFAULT_H)
    assert _angle_error(x_m, x_a) < 1e-6


def test_analytic_engine_is_the_reference_integrator_bit_for_bit():
    engine = AnalyticEngine()
    for x, tau in _random_states(np.random.default_rng(2), 20):
        y, motor = engine.step(x, tau, DEFAULT_H)
        np.testing.assert_array_equal(y, TwoLinkArm().integrate(x, tau, DEFAULT_H))
        np.testing.assert_array_equal(motor, np.clip(tau, [-1.5, -1.0], [1.5, 1.0]))


def test_angle_change_is_accumulated_beyond_a_turn():
    for engine in (make_engine("analytic"), make_engine("mujoco")):
        x = np.array([3.0, 0.0, 5.0, 0.0])  # crosses +π within the step
        y, _, dq = engine.advance(x, np.zeros(2), np.zeros(2), 0.1)
        assert y[0] < -2.5  # wrapped
        assert dq[0] == pytest.approx(0.5, abs=0.02)  # true change, not ≈ 0.5 − 2π
        # a long span (several turns) too: chunked so that no turn is lost
        y, _, dq = engine.advance(np.array([0.0, 0.0, 6.0, 0.0]), np.zeros(2), [1.5, 0.0], 2.0)
        assert dq[0] > 3 * math.pi  # 1.5 turns at most 2π rad/s
        assert _angle_error(np.r_[dq[0], 0, 0, 0], np.r_[y[0], 0, 0, 0]) < 1e-9


def test_vertical_arm_has_gravity_and_a_non_zero_goal_pose():
    engine = make_engine("mujoco", VERTICAL_ARM_MODEL)
    assert engine.goal is not None and engine.goal[0] == pytest.approx(math.pi / 2)
    assert engine.home[0] == pytest.approx(-math.pi / 2)
    limits = engine.torque_limits
    hanging = np.r_[engine.home, 0.0, 0.0]
    y, _ = engine.step(hanging, np.zeros(2), 1.0)  # hanging at rest stays at rest
    assert _angle_error(y, hanging) < 1e-9
    horizontal = np.array([0.0, 0.0, 0.0, 0.0])
    y, _ = engine.step(horizontal, np.zeros(2), 0.1)  # falls
    assert y[0] < -0.02 and y[2] < -0.5
    y, _ = engine.step(horizontal, limits, 0.1)  # the shoulder's limit cannot hold it up
    assert y[0] < 0.0
    g = 9.81
    p = ArmParameters()
    assert limits[0] < g * (p.m1 * p.c1 + p.m2 * (p.l1 + p.c2))  # hence: swing up
    assert limits[1] > g * p.m2 * p.c2  # the elbow lifts link 2


def test_urdf_loads_with_its_joints_limits_and_damping():
    engine = make_engine("mujoco", str(REPO / "urdf" / "two_link_arm.urdf"))
    assert engine.joint_names == ("joint1", "joint2")
    np.testing.assert_allclose(engine.torque_limits, TORQUE_LIMITS)
    np.testing.assert_allclose(engine.model.dof_damping, [0.08, 0.02])
    # the URDF's revolute joints have position limits: they are not wrapped
    assert not engine.continuous.any()
    x = np.array([0.3, -0.2, 0.5, -0.4])
    y, _ = engine.step(x, [0.4, -0.2], DEFAULT_H)
    y_a, _ = make_engine("analytic").step(x, [0.4, -0.2], DEFAULT_H)
    assert _angle_error(y, y_a) < 1e-6


def test_joints_select_and_order_the_actuated_joints():
    engine = make_engine("mujoco", PAPER_ARM_MODEL, joints=("joint2",))
    assert engine.n_joints == 1 and engine.joint_names == ("joint2",)
    y, _ = engine.step(np.zeros(4), [0.5], 0.05)
    assert y[3] > 0 and y[2] < 0  # only the elbow is driven; the shoulder reacts


@pytest.mark.parametrize("plant, model, joints, match", [
    ("mujoco", "no_such_model.xml", (), "no file"),
    ("mujoco", PAPER_ARM_MODEL, ("joint3",), "parameter 'joints'"),
    ("mujoco", PAPER_ARM_MODEL, ("joint1", "joint1"), "parameter 'joints'"),
    ("analytic", PAPER_ARM_MODEL, (), "need plant 'mujoco'|are for plant 'mujoco'"),
    ("bullet", "", (), "parameter 'plant'"),
])
def test_bad_plant_choices_are_one_line_errors(plant, model, joints, match):
    with pytest.raises(ValueError, match=match):
        make_engine(plant, model, joints)


def test_a_model_mujoco_cannot_parse_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body><joint type='hinge'/></body></worldbody>")
    with pytest.raises(ValueError, match="bad.xml: MuJoCo cannot"):
        make_engine("mujoco", str(bad))
    free = tmp_path / "free.xml"
    free.write_text("<mujoco><worldbody><body><freejoint name='f'/>"
                    "<geom size='0.1' mass='1'/></body></worldbody></mujoco>")
    with pytest.raises(ValueError, match="hinge or slide joints only"):
        make_engine("mujoco", str(free))


def test_shipped_model_names_resolve_and_are_installed_by_setup():
    assert resolve_model(PAPER_ARM_MODEL) == models_dir() / PAPER_ARM_MODEL
    assert resolve_model(VERTICAL_ARM_MODEL).is_file()
    assert 'glob("models/*.xml")' in (REPO / "setup.py").read_text()


def test_the_core_imports_without_mujoco():
    code = ("import sys; sys.modules['mujoco'] = None\n"
            "import delay_rl_ros.core.arm.plant, delay_rl_ros.core.plants as p\n"
            "p.make_engine('analytic').step([0, 0, 0, 0], [1, 0], 0.05)\n"
            "try:\n    p.make_engine('mujoco')\nexcept ValueError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert "needs the mujoco package" in out.stdout


def test_bench_suite_times_both_engines_per_control_step():
    from delay_rl_ros.bench.speed import plants
    from delay_rl_ros.cli.bench import available_suites

    assert "plants" in available_suites()
    row = plants._engine_rates(make_engine("mujoco", PAPER_ARM_MODEL), steps=120, repeats=1)
    assert row["per_control_step"]["n"] == 120
    assert row["control_steps_per_second"]["median"] > 0


def test_delayed_step_in_segments_matches_the_piecewise_reference():
    from delay_rl_ros.core.envs.two_link_arm import arm_delayed_step
    from delay_rl_ros.core.plants import advance_segments

    x, old, new, frac = np.array([0.4, -1.0, 0.5, 0.2]), np.array([1.5, -1.0]), \
        np.array([-0.75, 0.5]), 0.74
    want = arm_delayed_step(x, old, new, frac, DEFAULT_H, DEFAULT_MAX_SUBSTEP,
                            ArmParameters().as_array())
    segments = ([old, new], [frac * DEFAULT_H, DEFAULT_H - frac * DEFAULT_H])
    got, _ = advance_segments(make_engine("analytic"), x, np.zeros(2), *segments)
    np.testing.assert_array_equal(got, want)
    got, _ = advance_segments(make_engine("mujoco"), x, np.zeros(2), *segments)
    assert _angle_error(got, want) < 1e-9
