"""Release schedule of the delay node (ROS-free): delay, jitter, order, drop, overflow, changes."""

import math
import statistics

import pytest

from delay_rl_ros.core.timing.delay_queue import (
    NS_PER_S,
    DelayQueue,
    LatenessStats,
    WakeMargin,
    seconds_to_ns,
)

MS = 1_000_000


def drain(q: DelayQueue, until_ns: int) -> list[tuple[int, object]]:
    """Pop everything due up to ``until_ns`` (as a 1 ms polling loop would)."""
    out = []
    for now in range(0, until_ns + 1, MS):
        out += q.pop_due(now)
    return out


def accounted(q: DelayQueue) -> bool:
    c = q.counters
    return c.received == c.relayed + c.dropped_random + c.dropped_overflow + len(q)


def test_zero_delay_is_due_at_receipt():
    q = DelayQueue()
    assert q.push("a", 5 * MS) == 5 * MS
    assert q.pop_due(5 * MS) == [(5 * MS, "a")]
    assert len(q) == 0 and q.next_release_ns() is None


def test_constant_delay_releases_exactly_delay_later_and_not_before():
    q = DelayQueue(delay=0.037)
    for k in range(5):
        assert q.push(k, k * 50 * MS) == k * 50 * MS + 37 * MS
    assert q.pop_due(37 * MS - 1) == []
    assert q.next_release_ns() == 37 * MS
    assert q.pop_due(37 * MS) == [(37 * MS, 0)]
    assert [item for _, item in q.pop_due(10 * NS_PER_S)] == [1, 2, 3, 4]
    assert q.counters.relayed == 5 and accounted(q)


def test_keep_order_never_releases_before_predecessor_and_respects_jitter_bounds():
    delay, jitter = 0.020, 0.015
    q = DelayQueue(delay=delay, jitter=jitter, keep_order=True, seed=3, max_queue=10**6)
    receipts = {k: k * MS for k in range(2000)}  # 1 kHz: jitter >> period, reordering would
    releases = {k: q.push(k, t) for k, t in receipts.items()}  # happen without keep_order
    out = drain(q, 3 * NS_PER_S)
    assert [item for _, item in out] == list(range(2000))
    times = [t for t, _ in out]
    assert times == sorted(times)
    prev = 0
    for k, t in receipts.items():
        lo = t + seconds_to_ns(delay - jitter)
        hi = max(prev, t + seconds_to_ns(delay + jitter))
        assert lo <= releases[k] <= hi
        prev = releases[k]


def test_without_keep_order_jitter_reorders_within_bounds():
    delay, jitter = 0.020, 0.015
    q = DelayQueue(delay=delay, jitter=jitter, keep_order=False, seed=3, max_queue=10**6)
    releases = {k: q.push(k, k * MS) for k in range(2000)}
    for k, r in releases.items():
        wait = r - k * MS
        assert seconds_to_ns(delay - jitter) <= wait <= seconds_to_ns(delay + jitter)
    out = drain(q, 3 * NS_PER_S)
    order = [item for _, item in out]
    assert sorted(order) == list(range(2000))
    assert order != list(range(2000))  # reordered
    assert [t for t, _ in out] == sorted(t for t, _ in out)  # released by due time


def test_jitter_is_uniform_around_delay():
    delay, jitter = 0.037, 0.010
    q = DelayQueue(delay=delay, jitter=jitter, keep_order=False, seed=11, max_queue=10**6)
    waits = [(q.push(k, 0) - 0) / NS_PER_S for k in range(20000)]
    assert min(waits) >= delay - jitter and max(waits) <= delay + jitter
    assert min(waits) < delay - 0.99 * jitter and max(waits) > delay + 0.99 * jitter
    # uniform on [d-j, d+j]: mean d, std j/sqrt(3)
    assert statistics.fmean(waits) == pytest.approx(delay, abs=4 * jitter / math.sqrt(3 * 20000))
    assert statistics.pstdev(waits) == pytest.approx(jitter / math.sqrt(3), rel=0.03)
    # each of 4 equal bins holds about a quarter
    bins = [0] * 4
    for w in waits:
        bins[min(3, int((w - (delay - jitter)) / (2 * jitter) * 4))] += 1
    assert all(abs(b - 5000) < 300 for b in bins)


def test_total_wait_is_clipped_at_zero_when_jitter_exceeds_delay():
    q = DelayQueue(delay=0.005, jitter=0.015, keep_order=False, seed=2, max_queue=10**6)
    waits = [q.push(k, 1000 * MS) - 1000 * MS for k in range(20000)]
    assert min(waits) == 0
    # P(delay + U(-j, j) <= 0) = (j - d) / 2j = 1/3
    assert sum(w == 0 for w in waits) / len(waits) == pytest.approx(1 / 3, abs=0.02)


def test_drop_rate_matches_probability_and_counters_add_up():
    n, p = 20000, 0.3
    q = DelayQueue(delay=0.01, drop_probability=p, seed=7, max_queue=10**6)
    kept = sum(q.push(k, k * MS) is not None for k in range(n))
    sigma = math.sqrt(n * p * (1 - p))
    assert abs(q.counters.dropped_random - n * p) < 4 * sigma
    assert kept == n - q.counters.dropped_random
    drain(q, 25 * NS_PER_S)
    assert q.counters.relayed == kept and accounted(q)


def test_drop_probability_edges():
    q = DelayQueue(drop_probability=1.0, seed=1)
    assert all(q.push(k, k) is None for k in range(100))
    q = DelayQueue(drop_probability=0.0, seed=1)
    assert all(q.push(k, k) is not None for k in range(100))


def test_seed_makes_jitter_and_drops_reproducible():
    def schedule(seed):
        q = DelayQueue(delay=0.02, jitter=0.01, drop_probability=0.2, seed=seed)
        return [q.push(k, k * MS) for k in range(500)]

    assert schedule(5) == schedule(5)
    assert schedule(5) != schedule(6)
    assert schedule(-1) != schedule(-1)  # -1 = random: two runs differ


def test_overflow_evicts_the_oldest_and_counts_it():
    q = DelayQueue(delay=1.0, max_queue=3)
    for k in range(5):
        q.push(k, k * MS)
    assert len(q) == 3 and q.counters.dropped_overflow == 2
    assert [item for _, item in q.pop_due(10 * NS_PER_S)] == [2, 3, 4]
    assert accounted(q)


def test_overflow_evicts_earliest_received_even_if_it_is_due_last():
    q = DelayQueue(delay=0.0, max_queue=2, keep_order=False)
    q.push("first, due late", 0)
    q.delay = 0.001
    q.push("second, due early", 0)
    q.push("third", 0)  # full: evicts "first, due late"
    assert q.counters.dropped_overflow == 1
    assert [item for _, item in q.pop_due(NS_PER_S)] == ["second, due early", "third"]
    assert q.next_release_ns() is None and accounted(q)


def test_random_drops_do_not_take_queue_slots():
    q = DelayQueue(delay=1.0, max_queue=10, drop_probability=1.0)
    for k in range(100):
        q.push(k, k)
    assert q.counters.dropped_overflow == 0 and q.counters.dropped_random == 100


def test_delay_change_applies_to_later_messages_only():
    q = DelayQueue(delay=0.100)
    assert q.push("old", 0) == 100 * MS
    q.delay = 0.300
    assert q.push("new", 10 * MS) == 310 * MS
    q.delay = 0.010
    assert q.push("newer", 400 * MS) == 410 * MS
    assert [item for _, item in drain(q, NS_PER_S)] == ["old", "new", "newer"]


def test_reducing_delay_with_keep_order_does_not_overtake():
    q = DelayQueue(delay=0.100, keep_order=True)
    q.push("slow", 0)
    q.delay = 0.010
    assert q.push("fast", 1 * MS) == 100 * MS  # waits for its predecessor
    q2 = DelayQueue(delay=0.100, keep_order=False)
    q2.push("slow", 0)
    q2.delay = 0.010
    assert q2.push("fast", 1 * MS) == 11 * MS
    assert [item for _, item in q2.pop_due(NS_PER_S)] == ["fast", "slow"]


def test_shift_keeps_remaining_wait_after_clock_jump():
    q = DelayQueue(delay=0.050)
    q.push("a", 100 * NS_PER_S)
    q.shift(-100 * NS_PER_S)  # simulator reset its clock to 0
    assert q.next_release_ns() == 50 * MS
    assert q.push("b", 0) == 50 * MS  # keep_order reference point moved too
    assert [item for _, item in q.pop_due(50 * MS)] == ["a", "b"]


@pytest.mark.parametrize("kwargs, name", [
    ({"delay": -0.001}, "delay"),
    ({"delay": float("nan")}, "delay"),
    ({"delay": "0.1"}, "delay"),
    ({"jitter": -1.0}, "jitter"),
    ({"drop_probability": 1.01}, "drop_probability"),
    ({"drop_probability": -0.1}, "drop_probability"),
    ({"max_queue": 0}, "max_queue"),
    ({"max_queue": 2.5}, "max_queue"),
    ({"seed": -2}, "seed"),
])
def test_invalid_values_raise_naming_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=f"'{name}'"):
        DelayQueue(**kwargs)


def test_invalid_runtime_change_is_rejected_and_keeps_old_value():
    q = DelayQueue(delay=0.037)
    with pytest.raises(ValueError, match="'delay'"):
        q.delay = -1.0
    assert q.delay == pytest.approx(0.037)


def test_lateness_stats_quantiles():
    s = LatenessStats(window=100)
    assert math.isnan(s.summary()["p50"])
    for k in range(1, 101):
        s.add(k * 1000)
    summary = s.summary()
    assert summary["p50"] == pytest.approx(50e-6) and summary["p99"] == pytest.approx(99e-6)
    assert summary["max"] == pytest.approx(100e-6) and summary["n"] == 100


def test_wake_margin_tracks_p90_oversleep_and_is_capped():
    m = WakeMargin(cap_ns=1 * MS)
    for k in range(50):
        m.add(200_000 if k % 10 else 900_000)  # 10 % late wake-ups of 0.9 ms
    assert 200_000 <= m.margin_ns() <= 900_000
    for _ in range(50):
        m.add(5 * MS)
    assert m.margin_ns() == 1 * MS
    assert WakeMargin(cap_ns=0).margin_ns() == 0
