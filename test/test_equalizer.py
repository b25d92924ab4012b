"""The equalizer's schedule (ROS-free, microseconds): deadlines, late commands, order, the
quantile mode's slow bounded adaptation, and the one-line errors of bad input."""

import numpy as np
import pytest

from delay_rl_ros.core.timing.delay_queue import DelayQueue
from delay_rl_ros.core.timing.equalizer import (
    Equalizer,
    EqualizerConfig,
    check_learner_tau,
    check_target_reachable,
    equalized_delays,
    parse_equalize,
    validate_quantile,
)

MS = 1_000_000
H = 50 * MS


def fixed(target_s: float, **kw) -> Equalizer:
    return Equalizer(EqualizerConfig(mode="fixed", target=target_s, **kw))


def test_on_time_commands_leave_exactly_at_stamp_plus_d():
    eq = fixed(0.040)
    for k in range(100):
        stamp = k * H
        ready = stamp + (5 + (k * 7) % 30) * MS  # 5 … 34 ms: always before the deadline
        assert eq.schedule(stamp, ready) == stamp + 40 * MS
    c = eq.counters
    assert (c.commands, c.on_time, c.late) == (100, 100, 0)
    assert eq.lateness_summary()["late_fraction"] == 0.0


def test_a_late_command_leaves_at_once_and_is_counted_with_its_lateness():
    eq = fixed(0.030)
    assert eq.schedule(0, 10 * MS) == 30 * MS
    assert eq.schedule(H, H + 37 * MS) == H + 37 * MS  # 7 ms late: at once
    assert eq.schedule(2 * H, 2 * H + 31 * MS) == 2 * H + 31 * MS  # 1 ms late
    late = eq.lateness_summary()
    assert eq.counters.late == 2 and eq.counters.on_time == 1
    assert late["late_fraction"] == pytest.approx(2 / 3)
    assert late["late_max"] == pytest.approx(0.007) and late["late_mean"] == pytest.approx(0.004)


def test_order_is_kept_when_a_late_command_would_be_overtaken():
    eq = fixed(0.030)
    first = eq.schedule(0, 75 * MS)  # 45 ms late
    second = eq.schedule(H, H + 1 * MS)  # deadline 80 ms, after the first: fine
    third_stamp = 60 * MS  # stamps closer than the lateness (a 100 Hz learner)
    third = eq.schedule(third_stamp, third_stamp + 1 * MS)  # deadline 90 ms
    assert first == 75 * MS and second == 80 * MS and third == 90 * MS
    eq2 = fixed(0.030)
    a = eq2.schedule(0, 95 * MS)  # 65 ms late
    b = eq2.schedule(H, H + 1 * MS)  # deadline 80 ms < 95 ms: held to its predecessor
    assert a == 95 * MS and b == 95 * MS


def test_jitter_becomes_a_constant_delay_through_the_delay_queue():
    """delay 20 ms ± 10 ms injected, D = 35 ms: every release exactly at stamp + 35 ms."""
    eq = fixed(0.035)
    q = DelayQueue(delay=0.020, jitter=0.010, seed=7)
    receipts = [k * H + 300_000 for k in range(1000)]  # 0.3 ms of transport
    rel = [q.push(k, r, adjust=lambda ready, s=k * H: eq.schedule(s, ready))
           for k, r in enumerate(receipts)]
    assert [r - k * H for k, r in enumerate(rel)] == [35 * MS] * 1000
    out = q.pop_due(10**12)
    assert [item for _, item in out] == list(range(1000))  # nothing lost or reordered
    assert eq.counters.late == 0


def test_a_target_inside_the_jitter_makes_the_late_ones_late_by_their_excess():
    eq = fixed(0.025)
    q = DelayQueue(delay=0.020, jitter=0.010, seed=1)
    delays = []
    for k in range(2000):
        release = q.push(k, k * H, adjust=lambda ready, s=k * H: eq.schedule(s, ready))
        delays.append((release - k * H) / 1e9)
    d = np.array(delays)
    late = d > 0.025 + 1e-12
    assert eq.counters.late == int(late.sum())
    assert 0.2 < late.mean() < 0.3  # P(U(10, 30) > 25) = 1/4
    assert np.all(d[~late] == 0.025)
    assert eq.lateness_summary()["late_max"] == pytest.approx(d.max() - 0.025, abs=1e-9)


def test_quantile_mode_adapts_slowly_and_within_its_bounds():
    cfg = EqualizerConfig(mode="quantile", quantile=0.9, window=200, rate=0.05, warmup=20,
                          min_target=0.0, max_target=0.060)
    eq = Equalizer(cfg)
    rng = np.random.default_rng(3)
    naturals = (20 + 20 * rng.random(3000)) * MS  # U(20, 40) ms: p90 = 38 ms
    for k, n in enumerate(naturals[:19]):
        assert eq.schedule(k * H, k * H + int(n)) == k * H + int(n)  # warm-up: unheld
    assert eq.target_ns is None and eq.counters.warmup == 19 and eq.counters.late == 0
    eq.schedule(19 * H, 19 * H + int(naturals[19]))
    first = eq.target_ns
    assert first is not None  # set at once from the first estimate
    for k, n in enumerate(naturals[20:], start=20):
        before = eq.target_ns
        eq.schedule(k * H, k * H + int(n))
        assert abs(eq.target_ns - before) <= 0.05 * 20 * MS + 1  # at most rate × the range
    assert eq.target == pytest.approx(0.038, abs=0.0015)
    assert 0.05 < eq.lateness_summary()["late_fraction"] < 0.15
    # a jump of the delay to 80 ms: D follows it slowly and stops at max_target
    for k in range(3000, 3010):
        eq.schedule(k * H, k * H + 80 * MS)
    assert eq.target < 0.045
    for k in range(3010, 3600):
        eq.schedule(k * H, k * H + 80 * MS)
    assert eq.target == pytest.approx(0.060)


def test_quantile_mode_starts_at_its_given_target():
    eq = Equalizer(EqualizerConfig(mode="quantile", target=0.05, quantile=0.99))
    assert eq.schedule(0, 10 * MS) == 50 * MS and eq.counters.warmup == 0


def test_a_stamp_ahead_of_the_clock_is_held_at_most_max_target():
    eq = fixed(0.040, max_target=0.1)
    assert eq.schedule(10 * H, 0) == 100 * MS  # stamp 500 ms ahead: held 100 ms, not 540
    assert eq.counters.future_stamps == 1


def test_below_minimum_is_flagged_after_the_warmup():
    eq = fixed(0.010, warmup=5)
    for k in range(4):
        eq.schedule(k * H, k * H + 20 * MS)
    assert not eq.below_minimum()
    eq.schedule(4 * H, 4 * H + 20 * MS)
    assert eq.below_minimum() and eq.measured_minimum_ns() == 20 * MS
    assert eq.counters.late == 5


def test_the_schedule_replays_bit_for_bit():
    rng = np.random.default_rng(11)
    inputs = [(k * H, k * H + int(rng.integers(5 * MS, 60 * MS))) for k in range(2000)]

    def run():
        eq = Equalizer(EqualizerConfig(mode="quantile", quantile=0.99))
        return [eq.schedule(s, r) for s, r in inputs], eq.target_ns, eq.counters.late

    assert run() == run()


def test_cap_pending_flushes_what_is_held_in_order():
    eq = fixed(0.040)
    q = DelayQueue()
    for k in range(3):
        q.push(k, k * 10 * MS, adjust=lambda ready, s=k * 10 * MS: eq.schedule(s, ready))
    moved = []
    zero = q.push("zero", 25 * MS, adjust=lambda ready: moved.append(q.cap_pending(ready))
                  or ready)  # as the node does: flush at the zero torque's own time
    assert zero == 25 * MS and moved == [3]
    assert q.pop_due(25 * MS - 1) == []
    assert [item for _, item in q.pop_due(25 * MS)] == [0, 1, 2, "zero"]


def test_offline_equalized_delays_raise_the_early_ones_only():
    d = np.array([0.02, 0.05, 0.03])
    np.testing.assert_array_equal(equalized_delays(d, 0.04), [0.04, 0.05, 0.04])


@pytest.mark.parametrize("value", [0.0, 1.0, -0.1, 1.5, float("nan")])
def test_a_quantile_outside_zero_one_is_one_line(value):
    with pytest.raises(ValueError, match="equalize_quantile") as exc:
        validate_quantile(value)
    assert "\n" not in str(exc.value)
    with pytest.raises(ValueError, match="equalize_quantile"):
        Equalizer(EqualizerConfig(mode="quantile", quantile=value))


@pytest.mark.parametrize("text, expected", [
    ("off", ("off", 0.0, 0.99)), ("0.05", ("fixed", 0.05, 0.99)),
    ("p90", ("quantile", 0.0, 0.9)), ("p99.9", ("quantile", 0.0, 0.999)),
    ("q0.95", ("quantile", 0.0, 0.95)),
])
def test_parse_equalize(text, expected):
    mode, target, q = parse_equalize(text)
    assert (mode, target) == expected[:2] and q == pytest.approx(expected[2])


@pytest.mark.parametrize("text, named", [
    ("p100", "strictly between 0 and 1"), ("p0", "strictly between 0 and 1"),
    ("q1.5", "strictly between 0 and 1"), ("-0.01", "> 0 s"), ("soon", "expected off"),
])
def test_parse_equalize_bad_input_is_one_line(text, named):
    with pytest.raises(ValueError, match=named) as exc:
        parse_equalize(text)
    assert "\n" not in str(exc.value) and "--equalize" in str(exc.value)


def test_a_target_below_the_minimum_delay_is_one_line():
    check_target_reachable(0.030, 0.027)
    with pytest.raises(ValueError, match="below the minimum delay 27.000 ms") as exc:
        check_target_reachable(0.020, 0.027)
    assert "\n" not in str(exc.value)


def test_an_equalizer_beside_a_learner_told_another_tau_is_one_line():
    check_learner_tau("fixed", 0.05, 0.05, {"delay_source": "fixed", "fixed_delay_steps": 1.0})
    check_learner_tau("fixed", 0.05, 0.05, {"delay_source": "echo"})
    with pytest.raises(ValueError, match="told τ = 0.74") as exc:
        check_learner_tau("fixed", 0.05, 0.05, {"delay_source": "fixed",
                                                "fixed_delay_steps": 0.74})
    assert "\n" not in str(exc.value)
    with pytest.raises(ValueError, match="adapts"):
        check_learner_tau("quantile", 0.0, 0.05, {"delay_source": "fixed",
                                                  "fixed_delay_steps": 1.0})


@pytest.mark.parametrize("cfg, named", [
    (dict(mode="fixed", target=0.0), "'equalize_target'"),
    (dict(mode="sometimes"), "'equalize'"),
    (dict(mode="quantile", min_target=0.1, max_target=0.05), "'equalize_min_target'"),
    (dict(mode="quantile", rate=0.0), "'equalize_rate'"),
    (dict(mode="quantile", window=0), "'equalize_window'"),
])
def test_bad_config_is_one_line_naming_the_parameter(cfg, named):
    with pytest.raises(ValueError, match=named) as exc:
        Equalizer(EqualizerConfig(**cfg))
    assert "\n" not in str(exc.value)
