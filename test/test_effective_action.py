"""Effective action: eq. (7), eq. (9), τ = n + f, and exact weights from measured effect times."""

import numpy as np
import pytest

from delay_rl_ros.core.timing.effective_action import ActionTimeline, effective_action, split_delay

ACTIONS = np.array([[1.0, -1.0], [0.5, 0.0], [-1.5, 1.0], [0.0, 0.5], [1.5, -0.5]])


@pytest.mark.parametrize("tau", [0.0, 0.24, 0.5, 0.74])
def test_eq9_fractional_delay_below_one_step(tau):
    for k in range(1, len(ACTIONS)):
        expected = tau * ACTIONS[k - 1] + (1 - tau) * ACTIONS[k]
        np.testing.assert_allclose(effective_action(ACTIONS, k, tau), expected, atol=1e-15)


@pytest.mark.parametrize("tau", [1, 2, 3])
def test_eq7_integer_delay(tau):
    for k in range(tau, len(ACTIONS)):
        np.testing.assert_array_equal(effective_action(ACTIONS, k, tau), ACTIONS[k - tau])
    # Before the first command took effect the plant ran its initial command.
    np.testing.assert_array_equal(effective_action(ACTIONS, tau - 1, tau), [0.0, 0.0])


def test_delay_above_one_step():
    # τ = 1.5: half a step of a_{k−2}, then a_{k−1}.
    expected = 0.5 * ACTIONS[2] + 0.5 * ACTIONS[3]
    np.testing.assert_allclose(effective_action(ACTIONS, 4, 1.5), expected)
    assert split_delay(2.25) == (2, 0.25)
    with pytest.raises(ValueError, match="delay"):
        split_delay(-0.1)


def test_time_weighted_mean_for_a_jittered_schedule():
    """h = 0.05; command k is stamped at k·h and takes effect after 0.037 s ± jitter."""
    h = 0.05
    delays = [0.041, 0.033, 0.039, 0.032]
    timeline = ActionTimeline([0.0, 0.0])
    for k, d in enumerate(delays):
        timeline.record(k * h + d, ACTIONS[k], command_id=k)
    # Step 2 = [0.10, 0.15): a_1 until 0.05+0.033 = 0.083 < 0.10, so a_1 active at 0.10;
    # a_2 takes effect at 0.139.
    w = timeline.step_weights(0.10, 0.15)
    assert w.command_ids == (1, 2)
    np.testing.assert_allclose(w.weights, [0.039 / h, 0.011 / h])
    np.testing.assert_allclose(w.mean_action, 0.78 * ACTIONS[1] + 0.22 * ACTIONS[2])
    # Step 0 = [0, 0.05): initial zero torque until 0.041, then a_0.
    w0 = timeline.step_weights(0.0, h)
    assert w0.command_ids == (-1, 0)
    np.testing.assert_allclose(w0.mean_action, (0.009 / h) * ACTIONS[0])


def test_out_of_order_arrival_overrides_like_the_plant():
    """A late command that arrives after its successor becomes active when it arrives."""
    timeline = ActionTimeline([0.0])
    timeline.record(0.070, [2.0], command_id=1)  # command 1 overtook command 0
    timeline.record(0.080, [1.0], command_id=0)
    w = timeline.step_weights(0.05, 0.10)
    assert w.command_ids == (-1, 1, 0)
    np.testing.assert_allclose(w.weights, [0.4, 0.2, 0.4])


def test_prune_keeps_answers_for_later_steps():
    timeline = ActionTimeline([0.0])
    for k in range(100):
        timeline.record(k * 0.05 + 0.037, [float(k)], command_id=k)
    before = timeline.step_weights(4.0, 4.05)
    timeline.prune(3.9)
    assert len(timeline) < 25
    after = timeline.step_weights(4.0, 4.05)
    assert before.command_ids == after.command_ids == (79, 80)
    assert before.weights == after.weights
    np.testing.assert_array_equal(before.mean_action, after.mean_action)
