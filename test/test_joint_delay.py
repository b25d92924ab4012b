"""The joint delay estimate (joint_delay.py) against a plant that is not our model: the
MuJoCo arm of bench/mujoco_arm.py behind a 36 ms command path, with real-sensor defects."""

from __future__ import annotations

import numpy as np
import pytest

from delay_rl_ros.bench.mujoco_arm import MujocoArm, SensorModel
from delay_rl_ros.bench.speed.identify import simulate_mujoco
from delay_rl_ros.core.envs.two_link_arm import TwoLinkArm
from delay_rl_ros.core.identification.joint_delay import JointDelayEstimator, StepTerms

LATENCY = 0.036
ENCODER_12_BIT_1_MRAD = SensorModel(rate=500.0, position_noise=1e-3, bits=12, velocity=False)


def test_the_mujoco_arm_is_the_papers_arm():
    plant = MujocoArm(0.0)
    plant.send(0.0, (0.5, -0.3))
    states = plant.run_to(0.5)
    x = np.array([0.3, -0.2, 0.0, 0.0])
    for _ in range(10):
        x = TwoLinkArm().integrate(x, np.array([0.5, -0.3]), 0.05)
    assert len(states) == 250 and states[-1][0] == pytest.approx(0.5)
    assert np.allclose(states[-1][1], x[:2], atol=1e-6)
    assert np.allclose(states[-1][2], x[2:], atol=1e-6)


def test_12_bit_encoder_and_1_mrad_noise_positions_only():
    """The case per-command identification gets 0 of 121 in: the joint estimate is within
    2 ms with an honest interval, from >= 80 % of the steps, and places the commands."""
    run = simulate_mujoco(LATENCY, ENCODER_12_BIT_1_MRAD, 80, seed=1)
    final = run["joint"][-1]
    assert final.confident, final.refusal
    assert abs(final.delay - LATENCY) < 0.002
    assert final.ci95[0] <= LATENCY <= final.ci95[1]
    assert 0 < final.stderr < 0.002
    assert final.steps_used >= 0.8 * final.steps_offered
    assert final.channels == ("position",)
    joint = [r for r in run["results"] if r.reason == "joint"]
    assert len(joint) >= 0.3 * len(run["results"])  # from when enough steps are in
    assert all(abs(r.delay - LATENCY) < 0.003 and r.uncertainty > 0 for r in joint)
    # none of the commands placed before the estimate was confident: refused, not guessed
    first = next(i for i, j in enumerate(run["joint"]) if j.confident)
    assert all(r.effect_time is None for r in run["results"][:first])


@pytest.mark.parametrize("channel, limit", [("velocity", 0.5e-3), ("effort", 0.2e-3)])
def test_reported_velocity_or_effort_sharpens_it(channel, limit):
    sensors = SensorModel(rate=500.0, position_noise=1e-3, bits=12,
                          velocity=channel == "velocity", velocity_noise=0.005,
                          effort=channel == "effort", effort_noise=0.01)
    final = simulate_mujoco(LATENCY, sensors, 30, seed=2)["joint"][-1]
    assert final.confident, final.refusal
    assert channel in final.channels
    assert abs(final.delay - LATENCY) < limit


def test_motor_lag_gives_the_equivalent_dead_time():
    run = simulate_mujoco(LATENCY, ENCODER_12_BIT_1_MRAD, 60, motor_lag=0.008, seed=3)
    final = run["joint"][-1]
    assert final.confident, final.refusal
    assert abs(final.delay - (LATENCY + 0.008)) < 0.002


@pytest.mark.parametrize("latency, steps, words", [
    (10.0, 40, "do not show"),          # the commands never act within the run
    (LATENCY, 8, "only"),              # too few steps
    (0.2, 40, "disagree"),             # beyond max_delay: aliases onto other steps
])
def test_it_refuses_rather_than_guesses(latency, steps, words):
    run = simulate_mujoco(latency, ENCODER_12_BIT_1_MRAD, steps, seed=1)
    final = run["joint"][-1]
    assert not final.confident and words in final.refusal
    assert all(r.effect_time is None for r in run["results"])


def _parabola(center: int, depth: float, m: int = 101) -> StepTerms:
    d = np.arange(m, dtype=float)
    q0 = depth * ((d - center) / 10.0) ** 2 + 100.0
    zero = q0 + 50.0
    return StepTerms(q0, np.zeros(m), np.zeros(m), np.zeros(m), zero, ("position",))


def test_inconsistent_steps_are_left_out_and_the_interval_is_honest():
    est = JointDelayEstimator(0.0, 0.001, min_steps=5, fit_gain=False)
    rng = np.random.default_rng(0)
    centers = 40 + rng.integers(-2, 3, 20)
    for c in centers:
        est.add(_parabola(int(c), 4.0))
    for _ in range(3):  # a disturbed window each: sharp and far off
        est.add(_parabola(90, 400.0))
    j = est.latest
    assert j.confident, j.refusal
    assert j.steps_used == 20 and j.steps_offered == 23
    assert j.delay == pytest.approx(np.mean(centers) * 0.001, abs=0.5e-3)
    assert j.ci95[0] < j.delay < j.ci95[1] and j.ci95[1] - j.ci95[0] < 0.004
    assert j.as_dict()["steps_used"] == 20
