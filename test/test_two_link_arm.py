"""Two-link manipulator: dynamics kernels (eq. 13), reward (eq. 14) and the delayed environment."""

import math
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from delay_rl_ros.core.envs.delayed_arm import DelayedTwoLinkArmEnv
from delay_rl_ros.core.envs.two_link_arm import (
    ArmParameters,
    TwoLinkArm,
    arm_delayed_step,
    arm_derivatives,
    arm_in_goal,
    arm_integrate,
    arm_integrate_piecewise,
    arm_kinetic_energy,
    arm_reward,
    clamp_torque,
    torque_grid,
    wrap_angle,
)

H = 0.05
P = ArmParameters().as_array()
P_UNDAMPED = ArmParameters(b1=0.0, b2=0.0).as_array()
X0 = np.array([0.3, -1.2, 1.5, -2.0])
URDF = Path(__file__).resolve().parents[1] / "urdf" / "two_link_arm.urdf"


def _commands(n, seed=0):
    return np.random.default_rng(seed).uniform([-1.5, -1.0], [1.5, 1.0], size=(n, 2))


def _numpy_derivatives(x, torque, prm):
    """Independent eq. (13): build M and C from the raw parameters, solve with np.linalg."""
    P1 = prm.m1 * prm.c1**2 + prm.m2 * prm.l1**2 + prm.I1
    P2 = prm.m2 * prm.c2**2 + prm.I2
    P3 = prm.m2 * prm.l1 * prm.c2
    c, s = np.cos(x[1]), np.sin(x[1])
    M = np.array([[P1 + P2 + 2 * P3 * c, P2 + P3 * c], [P2 + P3 * c, P2]])
    C = np.array([[prm.b1 - P3 * x[3] * s, -P3 * (x[2] + x[3]) * s], [P3 * x[2] * s, prm.b2]])
    return np.concatenate([x[2:], np.linalg.solve(M, np.asarray(torque) - C @ x[2:])])


def test_parameter_vector_matches_design():
    assert np.allclose(P, [1.25 * 0.04 + 0.8 * 0.16 + 0.066, 0.8 * 0.04 + 0.043, 0.8 * 0.4 * 0.2,
                           0.08, 0.02])
    assert P.dtype == np.float64


@pytest.mark.parametrize("seed", range(5))
def test_derivatives_match_numpy_solve(seed):
    rng = np.random.default_rng(seed)
    prm = ArmParameters()
    x = rng.uniform([-np.pi, -np.pi, -6.0, -6.0], [np.pi, np.pi, 6.0, 6.0])
    torque = rng.uniform([-1.5, -1.0], [1.5, 1.0])
    np.testing.assert_allclose(arm_derivatives(x, torque, P), _numpy_derivatives(x, torque, prm),
                               rtol=1e-12, atol=1e-12)


def test_energy_and_momentum_conserved_without_torque_and_damping():
    x = X0.copy()
    zero = np.zeros(2)
    e = arm_kinetic_energy(x, P_UNDAMPED)
    p1 = _generalized_momentum1(x)
    for _ in range(40):
        x = arm_integrate(x, zero, H, 1e-3, P_UNDAMPED)
        assert np.all(np.abs(x[2:]) < 2 * np.pi)  # the velocity clip never acted
        e_new = arm_kinetic_energy(x, P_UNDAMPED)
        assert abs(e_new - e) / e < 1e-6
        e = e_new
    assert abs(_generalized_momentum1(x) - p1) < 1e-9


def _generalized_momentum1(x):
    """(M φ̇)₁: φ1 is cyclic, so with τ1 = 0 and no damping it is conserved."""
    P1, P2, P3 = P_UNDAMPED[:3]
    c = np.cos(x[1])
    return (P1 + P2 + 2 * P3 * c) * x[2] + (P2 + P3 * c) * x[3]


def test_damping_dissipates_energy():
    x = arm_integrate(X0, np.zeros(2), 1.0, 1e-3, P)
    assert arm_kinetic_energy(x, P) < arm_kinetic_energy(X0, P)


def test_torque_is_clamped():
    np.testing.assert_array_equal(clamp_torque(np.array([10.0, -10.0])), [1.5, -1.0])
    np.testing.assert_array_equal(clamp_torque(np.array([0.3, -0.2])), [0.3, -0.2])
    big = arm_integrate(X0, np.array([10.0, -10.0]), H, 0.01, P)
    limit = arm_integrate(X0, np.array([1.5, -1.0]), H, 0.01, P)
    np.testing.assert_array_equal(big, limit)
    segs = np.array([[10.0, 10.0], [-7.0, 0.5]])
    np.testing.assert_array_equal(
        arm_integrate_piecewise(X0, segs, np.array([0.02, 0.03]), 0.01, P),
        arm_integrate_piecewise(X0, np.array([[1.5, 1.0], [-1.5, 0.5]]), np.array([0.02, 0.03]),
                                0.01, P))


def test_velocity_limit_and_angle_range_under_sustained_torque():
    x = np.zeros(4)
    peak = 0.0
    for _ in range(200):
        x = arm_integrate(x, np.array([1.5, 1.0]), H, 0.01, P)
        assert np.all(np.abs(x[2:]) <= 2 * np.pi)
        assert np.all((x[:2] >= -np.pi) & (x[:2] < np.pi))
        peak = max(peak, np.max(np.abs(x[2:])))
    assert peak == 2 * np.pi  # the limit was reached, so the check above was not vacuous


def test_wrap_angle():
    assert wrap_angle(np.pi) == -np.pi
    assert wrap_angle(-np.pi) == -np.pi
    assert wrap_angle(0.1) == 0.1
    assert wrap_angle(3 * np.pi / 2) == pytest.approx(-np.pi / 2)
    assert wrap_angle(-7.0) == pytest.approx(-7.0 + 2 * np.pi)
    assert -np.pi <= wrap_angle(-np.pi - 1e-17) < np.pi


def test_substep_count_and_zero_duration():
    x = X0.copy()
    np.testing.assert_array_equal(arm_integrate(x, np.ones(2), 0.0, 0.01, P), x)
    # 0.05 s with 0.01 s sub-steps is exactly 5 RK4 steps of 0.01 s, despite 0.05/0.01 > 5.
    five = x
    for _ in range(5):
        five = arm_integrate(five, np.ones(2), 0.01, 0.01, P)
    np.testing.assert_allclose(arm_integrate(x, np.ones(2), 0.05, 0.01, P), five, rtol=1e-13)
    with pytest.raises(ValueError, match="duration"):
        arm_integrate(x, np.ones(2), -0.1, 0.01, P)


def test_rk4_converges_to_fine_reference():
    fine = arm_integrate(X0, np.array([1.0, -0.5]), 0.5, 1e-4, P)
    default = arm_integrate(X0, np.array([1.0, -0.5]), 0.5, 0.01, P)
    np.testing.assert_allclose(default, fine, atol=1e-6)


def test_piecewise_switch_equals_sequential_integration():
    a_prev, a_cur = np.array([1.2, -0.4]), np.array([-0.9, 0.8])
    d = 0.74 * H
    piecewise = arm_integrate_piecewise(X0, np.stack([a_prev, a_cur]), np.array([d, H - d]),
                                        0.01, P)
    sequential = arm_integrate(arm_integrate(X0, a_prev, d, 0.01, P), a_cur, H - d, 0.01, P)
    np.testing.assert_array_equal(piecewise, sequential)
    np.testing.assert_array_equal(arm_delayed_step(X0, a_prev, a_cur, 0.74, H, 0.01, P),
                                  piecewise)
    # The exact split differs from applying either command for the whole step.
    assert not np.allclose(piecewise, arm_integrate(X0, a_cur, H, 0.01, P), atol=1e-6)


def test_env_reproduces_piecewise_numbers_at_074():
    commands = _commands(12)
    env = DelayedTwoLinkArmEnv(delay_steps=0.74, start_state=X0)
    obs, _ = env.reset()
    x, prev = X0.copy(), np.zeros(2)
    d = 0.74 * H
    for a in commands:
        obs, reward, terminated, truncated, info = env.step(a)
        x = arm_integrate_piecewise(x, np.stack([prev, a]), np.array([d, H - d]), 0.01, P)
        np.testing.assert_array_equal(obs, x)
        np.testing.assert_array_equal(info["segments"][0][2], prev)
        assert reward == arm_reward(x)
        assert not terminated and not truncated
        prev = a


def _run(env, commands):
    env.reset()
    return [env.step(a)[4] for a in commands]


@pytest.mark.parametrize("tau", [0.0, 0.24, 0.5, 0.74])
def test_effective_torque_is_eq9(tau):
    commands = _commands(10)
    infos = _run(DelayedTwoLinkArmEnv(delay_steps=tau, start_state=X0), commands)
    for k, info in enumerate(infos):
        prev = commands[k - 1] if k > 0 else np.zeros(2)
        np.testing.assert_allclose(info["effective_torque"], tau * prev + (1 - tau) * commands[k],
                                   atol=1e-12)


def test_effective_torque_integer_delay_is_eq7():
    commands = _commands(10)
    infos = _run(DelayedTwoLinkArmEnv(delay_steps=1.0, start_state=X0), commands)
    np.testing.assert_array_equal(infos[0]["effective_torque"], [0.0, 0.0])
    for k in range(1, 10):
        np.testing.assert_allclose(infos[k]["effective_torque"], commands[k - 1], atol=1e-12)
        assert len(infos[k]["segments"]) == 1


def test_effective_torque_tau_1_5_and_matches_delayed_step_kernel():
    commands = _commands(10)
    env = DelayedTwoLinkArmEnv(delay_steps=1.5, start_state=X0)
    env.reset()
    x = X0.copy()
    zero = np.zeros(2)
    for k, a in enumerate(commands):
        obs, _, _, _, info = env.step(a)
        a2 = commands[k - 2] if k >= 2 else zero
        a1 = commands[k - 1] if k >= 1 else zero
        np.testing.assert_allclose(info["effective_torque"], 0.5 * a2 + 0.5 * a1, atol=1e-12)
        x = arm_delayed_step(x, a2, a1, 0.5, H, 0.01, P)  # τ = n + f = 1 + 0.5
        np.testing.assert_allclose(obs, x, atol=1e-13)


def test_jitter_effective_torque_is_time_weighted_segment_mean():
    env = DelayedTwoLinkArmEnv(delay_steps=0.6, jitter=0.04, seed=7)
    env.reset()
    delays = []
    for a in _commands(200, seed=1):
        _, _, _, _, info = env.step(a)
        segs = info["segments"]
        durations = np.array([s[1] for s in segs])
        torques = np.array([s[2] for s in segs])
        assert durations.sum() == pytest.approx(H, abs=1e-15)
        assert np.all(durations > 0)
        starts = [s[0] for s in segs]
        assert starts[0] == 0.0 and starts == sorted(starts)
        np.testing.assert_allclose(info["effective_torque"], durations @ torques / H, atol=1e-12)
        delays.append(info["command_delay"])
    delays = np.array(delays)
    assert np.all(delays >= 0.0)
    assert np.all(delays <= 0.6 * H + 0.04)
    assert np.any(delays == 0.0)  # J > T_d: the clip at zero is reached
    assert np.any(delays > H)  # and commands can straddle two steps


def test_jitter_active_torque_is_latest_effect_time_even_when_reordered():
    """Against a brute-force reference: at any instant the command with the latest effect time
    <= now is active (apply-at-arrival), so a late command overrides a newer one on arrival."""
    env = DelayedTwoLinkArmEnv(delay_steps=0.5, jitter=0.05, seed=11)
    env.reset()
    commands = _commands(400, seed=2)
    effects = []  # (effect time, issue index)
    reordered = 0
    for k, a in enumerate(commands):
        _, _, _, _, info = env.step(a)
        effects.append((k * H + info["command_delay"], k))
        reordered += k > 0 and effects[k][0] < effects[k - 1][0]
        for start, duration, torque in info["segments"]:
            t = k * H + start + 0.5 * duration
            live = [e for e in effects if e[0] <= t]
            expected = commands[max(live)[1]] if live else np.zeros(2)
            np.testing.assert_array_equal(torque, expected)
    assert reordered > 0


def test_reward_eq14_boundaries():
    assert arm_reward(np.zeros(4)) == 100.0
    inside = np.array([0.1699, -0.1699, 0.1999, -0.1999])
    assert arm_reward(inside) == 100.0 and arm_in_goal(inside)
    for i, edge in enumerate([0.17, 0.17, 0.2, 0.2]):
        for sign in (1.0, -1.0):
            x = np.zeros(4)
            x[i] = sign * edge
            assert arm_reward(x) == -1.0 and not arm_in_goal(x)
    assert arm_reward(np.array([np.pi, 0.0, 0.0, 0.0])) == -1.0


def test_action_grid():
    env = DelayedTwoLinkArmEnv()
    grid = env.action_grid
    assert grid.shape == (25, 2)
    np.testing.assert_allclose(grid[:5], [[-1.5, -1.0], [-1.5, -0.5], [-1.5, 0.0], [-1.5, 0.5],
                                          [-1.5, 1.0]])
    np.testing.assert_allclose(grid[::5, 0], [-1.5, -0.75, 0.0, 0.75, 1.5])
    np.testing.assert_array_equal(torque_grid(), grid)
    np.testing.assert_array_equal(env.action_space.low, [-1.5, -1.0])
    np.testing.assert_array_equal(env.action_space.high, [1.5, 1.0])


@pytest.mark.parametrize("kwargs,name", [
    ({"h": 0.0}, "h"),
    ({"h": -0.05}, "h"),
    ({"delay_steps": -1}, "delay_steps"),
    ({"delay_steps": float("nan")}, "delay_steps"),
    ({"jitter": -0.01}, "jitter"),
    ({"jitter": "a lot"}, "jitter"),
    ({"episode_seconds": 0.0}, "episode_seconds"),
    ({"max_substep": 0.0}, "max_substep"),
    ({"start_state": "upright"}, "start_state"),
    ({"start_state": [0.0, 0.0, 0.0]}, "start_state"),
    ({"start_state": [0.0, 0.0, 10.0, 0.0]}, "start_state"),
    ({"params": {"m1": 1.0}}, "params"),
    ({"seed": -3}, "seed"),
])
def test_invalid_parameters_raise_naming_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        DelayedTwoLinkArmEnv(**kwargs)


def test_invalid_arm_parameters_and_torque():
    with pytest.raises(ValueError, match="^m2 must"):
        ArmParameters(m2=0.0)
    with pytest.raises(ValueError, match="^b1 must"):
        ArmParameters(b1=-0.1)
    env = DelayedTwoLinkArmEnv()
    with pytest.raises(RuntimeError):
        env.step([0.0, 0.0])
    env.reset(seed=0)
    with pytest.raises(ValueError, match="^torque"):
        env.step([0.0, 0.0, 0.0])


def test_delay_message_example():
    with pytest.raises(ValueError, match=r"delay_steps must be >= 0, got -1"):
        DelayedTwoLinkArmEnv(delay_steps=-1)


def test_reset_with_seed_is_reproducible():
    env = DelayedTwoLinkArmEnv(delay_steps=0.3, jitter=0.01)
    a, _ = env.reset(seed=42)
    run_a = [env.step(u)[0] for u in _commands(20)]
    b, _ = env.reset(seed=42)
    run_b = [env.step(u)[0] for u in _commands(20)]
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(run_a, run_b)
    c, _ = env.reset(seed=43)
    assert not np.array_equal(a, c)
    assert a[2] == a[3] == 0.0 and np.all((a[:2] >= -np.pi) & (a[:2] < np.pi))
    # The constructor's seed seeds the first reset.
    np.testing.assert_array_equal(DelayedTwoLinkArmEnv(seed=42).reset()[0], a)


def test_episode_truncates_after_episode_seconds():
    env = DelayedTwoLinkArmEnv(episode_seconds=3.0)
    env.reset(seed=0)
    flags = [env.step([0.0, 0.0])[3] for _ in range(60)]
    assert env.episode_steps == 60
    assert flags == [False] * 59 + [True]
    obs, info = env.reset(options={"state": [0.1, 0.0, 0.0, 0.0]})
    np.testing.assert_array_equal(obs, [0.1, 0.0, 0.0, 0.0])
    assert info["t"] == 0.0


@pytest.mark.filterwarnings("ignore:.*symmetric and normalized space")  # torques are in Nm
def test_gymnasium_env_checker_passes():
    gymnasium = pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    env = DelayedTwoLinkArmEnv(delay_steps=0.74)
    assert isinstance(env, gymnasium.Env)
    check_env(env, skip_render_check=True)


def test_core_imports_and_runs_without_gymnasium():
    code = (
        "import sys; sys.modules['gymnasium'] = None\n"
        "from delay_rl_ros.core.envs.delayed_arm import DelayedTwoLinkArmEnv\n"
        "env = DelayedTwoLinkArmEnv(delay_steps=0.5, seed=3)\n"
        "obs, _ = env.reset()\n"
        "assert env.observation_space.contains(obs)\n"
        "assert env.action_space.contains(env.action_space.sample())\n"
        "print(env.step([1.0, -1.0])[4]['effective_torque'])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, env=dict(os.environ))
    assert out.returncode == 0, out.stderr
    assert "0.5" in out.stdout


def test_two_link_arm_wrapper_matches_kernels():
    arm = TwoLinkArm(max_substep=0.01)
    np.testing.assert_array_equal(arm.integrate(list(X0), [1.0, 0.5], 0.037),
                                  arm_integrate(X0, np.array([1.0, 0.5]), 0.037, 0.01, P))
    np.testing.assert_array_equal(
        arm.integrate_piecewise(X0, [[1.0, 0.5], [0.0, -1.0]], [0.01, 0.04]),
        arm_integrate_piecewise(X0, np.array([[1.0, 0.5], [0.0, -1.0]]), np.array([0.01, 0.04]),
                                0.01, P))
    with pytest.raises(ValueError, match="max_substep"):
        TwoLinkArm(max_substep=-1.0)
    assert math.isclose(arm.max_substep, 0.01)


def test_urdf_matches_arm_parameters():
    """The installed robot description shows the arm the simulator integrates."""
    root = ET.parse(URDF).getroot()
    prm = ArmParameters()
    links = {link.get("name"): link for link in root.findall("link")}
    joints = {joint.get("name"): joint for joint in root.findall("joint")}
    for name, mass, inertia, com in (("link1", prm.m1, prm.I1, prm.c1),
                                     ("link2", prm.m2, prm.I2, prm.c2)):
        inertial = links[name].find("inertial")
        assert float(inertial.find("mass").get("value")) == mass
        assert float(inertial.find("inertia").get("izz")) == inertia
        assert inertial.find("origin").get("xyz").split()[0] == str(com)
    for name, parent, child, effort, damping in (("joint1", "base_link", "link1", 1.5, prm.b1),
                                                 ("joint2", "link1", "link2", 1.0, prm.b2)):
        joint = joints[name]
        assert joint.get("type") == "revolute"
        assert joint.find("parent").get("link") == parent
        assert joint.find("child").get("link") == child
        assert joint.find("axis").get("xyz") == "0 0 1"
        limit = joint.find("limit")
        assert float(limit.get("effort")) == effort
        assert float(limit.get("velocity")) == pytest.approx(2 * np.pi)
        assert float(joint.find("dynamics").get("damping")) == damping
    assert float(joints["joint2"].find("origin").get("xyz").split()[0]) == prm.l1
