"""The delay identified from joint positions alone (core/identification/delay_identification.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from delay_rl_ros.bench.speed.identify import simulate, summarize_run
from delay_rl_ros.core.envs.two_link_arm import ArmParameters, TwoLinkArm
from delay_rl_ros.core.identification.delay_identification import DelayIdentifier, IdentifierConfig


@pytest.mark.parametrize("delay", [0.010, 0.037, 0.090])
def test_noise_free_500hz_recovers_each_commands_effect_instant(delay):
    run = simulate(delay, 0.0, 500.0, 0.0, 80, seed=3)
    ok = np.isfinite(run["identified"])
    assert ok.sum() >= 0.8 * run["changed"].sum()
    err = np.abs(run["identified"][ok] - run["true"][ok])
    assert np.median(err) < 0.2e-3
    assert np.percentile(err, 90) < 1e-3
    assert abs(run["estimate"][-1] - delay) < 0.5e-3


def test_jittered_delays_are_identified_per_command():
    run = simulate(0.050, 0.010, 500.0, 0.0, 80, seed=4)
    ok = np.isfinite(run["identified"])
    err = np.abs(run["identified"][ok] - run["true"][ok])
    assert np.median(err) < 0.3e-3
    assert np.std(run["true"]) > 4e-3  # the jitter is really there, and followed


def test_noise_1e4_rad_at_500hz_estimate_within_2ms():
    summary = summarize_run(simulate(0.075, 0.0, 500.0, 1e-4, 150, seed=5))
    assert summary["estimate_error_ms_median"] < 2.0
    assert summary["commands_to_settle"] is not None


def test_100hz_states_noise_free():
    summary = summarize_run(simulate(0.025, 0.0, 100.0, 0.0, 100, seed=6))
    assert summary["estimate_error_ms_median"] < 1.0


def test_wrong_inertia_by_30_percent_moves_the_estimate_little():
    heavy = ArmParameters(I1=0.066 * 1.3, I2=0.043 * 1.3, m1=1.25 * 1.3, m2=0.8 * 1.3)
    run = simulate(0.037, 0.0, 500.0, 0.0, 80, seed=7, config=IdentifierConfig(arm=heavy))
    assert abs(run["estimate"][-1] - 0.037) < 1e-3


def _feed_without_effect(noise: float, seed: int = 0) -> list:
    """Commands sent but never applied: the arm coasts (zero torque) under noise."""
    rng = np.random.default_rng(seed)
    arm = TwoLinkArm()
    x = np.array([0.3, -0.2, 1.0, -0.5])
    ident = DelayIdentifier()
    grid = [(1.5, -1.0), (-1.5, 1.0)]
    results = []
    for i in range(1, 1500):
        t = i * 0.002
        x = arm.integrate(x, np.zeros(2), 0.002)
        q = x[:2] + rng.normal(0, noise, 2)
        ident.add_state(t, float(q[0]), float(q[1]))
        if i % 25 == 0:
            ident.add_command(t, grid[(i // 25) % 2])
        results += ident.poll()
    return results


@pytest.mark.parametrize("noise", [0.0, 1e-4])
def test_commands_that_never_acted_are_rejected_not_guessed(noise):
    results = _feed_without_effect(noise)
    assert len(results) > 40
    assert all(r.effect_time is None for r in results)
    assert {r.reason for r in results} == {"rejected"}


def test_an_unchanged_torque_is_not_identified():
    ident = DelayIdentifier()
    for i in range(200):
        ident.add_state(i * 0.002, 0.0, 0.0)
    ident.add_command(0.0, (0.0, 0.0))  # same as the initial zero torque
    (res,) = ident.poll()
    assert res.effect_time is None and res.reason == "no torque change"
    assert res.delay is None


def test_poll_waits_until_the_states_cover_every_candidate():
    ident = DelayIdentifier(IdentifierConfig(max_delay=0.1, half_window=0.02))
    ident.add_command(0.0, (1.0, 0.0))
    for i in range(60):
        ident.add_state(i * 0.002, 0.0, 0.0)
    assert ident.poll() == [] and ident.pending == 1
    for i in range(60, 70):
        ident.add_state(i * 0.002, 0.0, 0.0)
    assert len(ident.poll()) == 1 and ident.pending == 0


def test_wrapped_angles_are_unwrapped():
    """A joint spinning through ±π: the kink is found through the wrap."""
    arm = TwoLinkArm()
    x = np.array([3.0, 0.0, 5.0, 0.0])  # crosses π within 30 ms
    ident = DelayIdentifier(IdentifierConfig(max_delay=0.06))
    effect = 0.030
    ident.add_command(0.0, (-1.5, 0.0))
    t = 0.0
    for i in range(1, 80):
        t = i * 0.002
        torque = np.zeros(2) if t <= effect else np.array([-1.5, 0.0])
        x = arm.integrate_piecewise(x, [np.zeros(2), torque], [0.0, 0.002]) \
            if not (t - 0.002 < effect < t) else arm.integrate_piecewise(
                x, [np.zeros(2), [-1.5, 0.0]], [effect - (t - 0.002), t - effect])
        ident.add_state(t, float(x[0]), float(x[1]))
    (res,) = ident.poll()
    assert res.effect_time == pytest.approx(effect, abs=0.5e-3)


def test_out_of_order_and_repeated_states_are_ignored():
    ident = DelayIdentifier()
    ident.add_state(1.0, 0.0, 0.0)
    ident.add_state(1.0, 5.0, 5.0)
    ident.add_state(0.5, 5.0, 5.0)
    assert ident.latest_time == 1.0


@pytest.mark.parametrize("kwargs, word", [
    ({"max_delay": 0.0}, "max_delay"), ({"min_delay": 0.2, "max_delay": 0.1}, "min_delay"),
    ({"half_window": math.nan}, "half_window"), ({"poly_degree": 4}, "poly_degree"),
    ({"torque_limits": (1.0,)}, "torque_limits"), ({"buffer_seconds": 0.1}, "buffer_seconds"),
])
def test_bad_settings_name_themselves(kwargs, word):
    with pytest.raises(ValueError, match=word):
        IdentifierConfig(**kwargs)


def test_live_learner_in_identify_mode_uses_identified_effect_instants():
    """LiveLearner + ControlSampler on 500 Hz states of the plant core, 37 ms command delay
    nobody reports: the delay is identified and the updated effective actions are those the
    true effect instants give."""
    from delay_rl_ros.core.arm.plant import EventDrivenPlant
    from delay_rl_ros.core.live.control_sampler import ControlSampler
    from delay_rl_ros.core.live.learner_parameters import LEARNER_DEFAULTS, build_learner
    from delay_rl_ros.core.timing.effective_action import ActionTimeline

    params = dict(LEARNER_DEFAULTS, delay_source="identify", seed=1, table_size=2**14,
                  epsilon=0.5)
    learner = build_learner(params)
    sampler = ControlSampler(50_000_000)
    delay_ns = 37_000_000
    plant = EventDrivenPlant(TwoLinkArm(), [0.4, -0.2, 0.0, 0.0], 0, 10**10)
    truth = ActionTimeline(np.zeros(2))
    updated = []
    for i in range(1, 2000):  # 4 s at 500 Hz
        t_ns = i * 2_000_000
        x = plant.advance_to(t_ns).x
        t = t_ns / 1e9
        learner.measurement(t, x)
        if not sampler.offer(t_ns).control:
            continue
        decision = learner.observe(t, x)
        if decision.episode_over:
            updated += learner.finish_episode(t)
            continue
        plant.command(t_ns + delay_ns, decision.torque)
        truth.record(t + delay_ns / 1e9, decision.torque, t_ns)
        learner.command_sent(t, t, t)
        updated += learner.process(t)
    assert learner.delay_estimate == pytest.approx(0.037, abs=0.5e-3)
    assert learner.identifier.identified > 40
    checked = 0
    for step in updated[:-3]:
        if step.effective is None or step.stamp + 0.05 > 2.9:  # episode tails use the estimate
            continue
        want = truth.step_weights(step.stamp, step.stamp + 0.05).mean_action
        assert np.allclose(step.effective, want, atol=0.03), step.stamp
        checked += 1
    assert checked > 30


def test_excitation_changes_the_torque_every_step_within_limits_and_zero_impulse():
    from delay_rl_ros.core.identification.delay_identification import excitation_torques

    tau = excitation_torques(41, (0.45, 0.3), seed=2)
    assert tau.shape == (41, 2)
    assert np.all(np.abs(tau) == [0.45, 0.3])
    assert np.all(np.any(np.diff(tau, axis=0) != 0, axis=1))
    assert np.all(tau[0:40:2] == -tau[1:40:2])
    with pytest.raises(ValueError, match="excitation"):
        excitation_torques(0, (0.1, 0.1))
