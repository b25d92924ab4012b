"""The live learner's timing logic without ROS: effective actions from echoes, queue, replay."""

import math

import numpy as np
import pytest

from delay_rl_ros.core.envs.delayed_arm import DelayedTwoLinkArmEnv
from delay_rl_ros.core.learning.agents import TDAgent
from delay_rl_ros.core.live.live_learner import LearnerConfig, LiveLearner
from delay_rl_ros.core.runs.arm import paper_arm_q
from delay_rl_ros.core.timing.delay_estimation import DelayEstimator
from delay_rl_ros.core.timing.effective_action import effective_action

H = 0.05


def _learner(method="dSARSA(0.92)", seed=0, **cfg) -> LiveLearner:
    agent = TDAgent(paper_arm_q(table_size=2**16), method, alpha=0.4, gamma=0.98,
                    epsilon=0.05, seed=seed)
    return LiveLearner(agent, LearnerConfig(h=H, **cfg))


def drive_closed_loop(learner, env, episodes=2, actions=None):
    """Closed loop learner ↔ env; echoes come back at each command's effect time.

    Returns the env's effective torque per (episode, k) and the log of what happened."""
    truth, log = {}, []
    for ep in range(episodes):
        x, _ = env.reset(seed=ep)
        t = 0.0
        while True:
            forced = None if actions is None else actions[len(log)]
            d = learner.observe(t, x, action_index=forced)
            log.append(d.action_index)
            if d.episode_over:
                learner.finish_episode(now=t)
                break
            learner.command_sent(d.stamp, receipt=t + 1e-4, sent=t + 2e-4)
            x, _, _, _, info = env.step(d.torque)
            truth[(ep, round(t / H))] = info["effective_torque"]
            learner.echo(d.stamp, d.stamp + info["command_delay"])
            learner.process(now=t + H)
            t = info["t"]
    return truth, log


def test_effective_actions_match_the_plant_under_jitter():
    env = DelayedTwoLinkArmEnv(delay_steps=0.74, jitter=0.005, episode_seconds=1.0, seed=3)
    learner = _learner(episode_steps=env.episode_steps)
    seen = {}
    real_process = learner.process

    def spy(now):
        for s in real_process(now):
            seen[(learner.episode, s.k)] = s.effective
        return []
    learner.process = spy
    truth, _ = drive_closed_loop(learner, env, episodes=1)
    assert len(seen) >= env.episode_steps - 3
    for key, eff in seen.items():
        np.testing.assert_allclose(eff, truth[key], atol=1e-9)
    assert learner.delay.estimate == pytest.approx(0.037, abs=0.004)
    assert learner.lost_commands == 0


def _effective_with_echo_delays(delays, **cfg) -> tuple[dict[int, np.ndarray], list]:
    """One episode, each command echoed ``delays[k]`` after its stamp; â_k and a_k per step."""
    learner = _learner(episode_steps=len(delays), **cfg)
    env = DelayedTwoLinkArmEnv(delay_steps=0.74, episode_seconds=len(delays) * H, seed=2)
    x, _ = env.reset(seed=0)
    seen, actions = {}, []
    for k, delay in enumerate(delays):
        d = learner.observe(k * H, x)
        actions.append(d.torque)
        learner.command_sent(d.stamp, k * H, k * H)
        x, _, _, _, _ = env.step(d.torque)
        learner.echo(d.stamp, d.stamp + delay)
        seen.update({s.k: s.effective for s in learner.process(now=(k + 1) * H)})
    return seen, actions


def test_median_effective_action_is_eq9_with_the_median_delay():
    # Jitter around 37 ms whose running median is exactly 37 ms from the third echo on.
    delays = [0.037, 0.029, 0.045] * 10
    seen, actions = _effective_with_echo_delays(delays, effective_action="median")
    tau = 0.037 / H
    for k in range(3, len(delays) - 2):
        np.testing.assert_allclose(seen[k], effective_action(actions, k, tau), atol=1e-12)
    measured, _ = _effective_with_echo_delays(delays, effective_action="measured")
    differs = [k for k in range(3, len(delays) - 2)
               if not np.allclose(measured[k], seen[k])
               and not np.allclose(actions[k], actions[k - 1])]
    assert differs  # the exact weights follow each command's own delay instead


def test_constant_delay_gives_the_same_effective_action_either_way():
    delays = [0.037] * 30
    median, _ = _effective_with_echo_delays(delays, effective_action="median")
    measured, _ = _effective_with_echo_delays(delays, effective_action="measured")
    assert median.keys() == measured.keys() and len(median) == 28
    for k in median:
        np.testing.assert_allclose(median[k], measured[k], atol=1e-12)


def test_queue_stays_shallow_and_updates_follow_two_observations_later():
    env = DelayedTwoLinkArmEnv(delay_steps=0.74, episode_seconds=1.0, seed=1)
    learner = _learner(episode_steps=env.episode_steps)
    x, _ = env.reset(seed=0)
    updated = []
    for k in range(10):
        d = learner.observe(k * H, x)
        learner.command_sent(d.stamp, k * H, k * H)
        x, _, _, _, info = env.step(d.torque)
        learner.echo(d.stamp, d.stamp + info["command_delay"])
        updated += [s.k for s in learner.process(now=(k + 1) * H)]
        assert learner.queue_depth <= 2
    assert updated == list(range(8))  # step k is updated once observation k+2 is in


def test_missing_echo_is_given_up_after_the_timeout():
    learner = _learner(episode_steps=100, echo_timeout=0.2)
    x = np.zeros(4)
    for k in range(3):
        d = learner.observe(k * H, x)
        learner.command_sent(d.stamp, k * H, k * H)
    assert learner.process(now=0.11) == []  # waiting for echoes
    assert [s.k for s in learner.process(now=1.0)] == [0]
    assert learner.lost_commands == 2


def test_estimate_and_fixed_delay_sources():
    est = _learner(delay_source="estimate", actuation_latency=0.03)
    d = est.observe(0.0, np.zeros(4))
    est.command_sent(d.stamp, receipt=0.004, sent=0.005)
    assert est.delay_estimate == pytest.approx(0.004 + 0.001 + 0.03)
    fixed = _learner(delay_source="fixed", fixed_delay_steps=0.5)
    assert fixed.delay_estimate == pytest.approx(0.025)


def test_replaying_the_recorded_commands_reproduces_the_weights():
    """Learning from a recording (issue 5) uses the same updates: identical final weights."""
    env = DelayedTwoLinkArmEnv(delay_steps=0.74, jitter=0.004, episode_seconds=0.6, seed=5)
    live = _learner(episode_steps=env.episode_steps, seed=11)
    _, actions = drive_closed_loop(live, env, episodes=3)
    env2 = DelayedTwoLinkArmEnv(delay_steps=0.74, jitter=0.004, episode_seconds=0.6, seed=5)
    replay = _learner(episode_steps=env2.episode_steps, seed=999)
    drive_closed_loop(replay, env2, episodes=3, actions=actions)
    assert live.update_count == replay.update_count > 0
    np.testing.assert_array_equal(live.agent.q.weights, replay.agent.q.weights)


def test_bad_observations_are_rejected_with_a_clear_error():
    learner = _learner()
    with pytest.raises(ValueError, match="4 finite"):
        learner.observe(0.0, [0.0, math.nan, 0.0, 0.0])
    learner.observe(1.0, np.zeros(4))
    with pytest.raises(ValueError, match="not after"):
        learner.observe(0.5, np.zeros(4))


def test_delay_estimator_is_a_robust_median():
    est = DelayEstimator(window=5)
    for d in [0.037, 0.036, 0.5, 0.038, 0.037]:
        est.add(d)
    assert est.estimate == pytest.approx(0.037)
    with pytest.raises(ValueError, match="delay_window"):
        DelayEstimator(0)


@pytest.mark.parametrize(("kwargs", "name"), [
    ({"delay_source": "magic"}, "delay_source"), ({"fixed_delay_steps": -1.0}, "delay"),
    ({"h": 0.0}, "control_period"), ({"episode_steps": 0}, "episode_steps"),
    ({"effective_action": "exact"}, "effective_action")])
def test_invalid_learner_settings_name_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        LearnerConfig(**kwargs)
