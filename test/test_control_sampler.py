"""The learner's own control period over high-rate joint states (core/live/control_sampler.py)."""

import pytest

from delay_rl_ros.core.live.control_sampler import ControlSampler

MS = 1_000_000


def control_stamps(sampler, stamps):
    return [s for s in stamps if sampler.offer(s).control]


def test_500hz_states_give_one_control_state_per_50ms_on_the_grid():
    sampler = ControlSampler(50 * MS)
    stamps = [1_000 * MS + i * 2 * MS for i in range(501)]  # 1 s at 500 Hz
    taken = control_stamps(sampler, stamps)
    assert taken == [1_000 * MS + k * 50 * MS for k in range(21)]
    assert sampler.missed_steps == 0


def test_a_rate_that_does_not_divide_h_takes_the_first_state_within_half_a_period():
    sampler = ControlSampler(50 * MS)
    stamps = [i * 3 * MS for i in range(100)]  # 333 Hz: tolerance 1.5 ms before an instant
    taken = control_stamps(sampler, stamps)
    assert taken[:4] == [0, 51 * MS, 99 * MS, 150 * MS]  # instants 0, 50, 100, 150 ms
    assert sampler.missed_steps == 0


def test_a_late_state_does_not_shift_the_grid():
    sampler = ControlSampler(50 * MS)
    stamps = [0, 2 * MS, 48 * MS, 58 * MS, 60 * MS, 98 * MS, 100 * MS]
    assert control_stamps(sampler, stamps) == [0, 58 * MS, 100 * MS]


def test_a_gap_longer_than_h_is_a_missed_step_and_re_anchors():
    sampler = ControlSampler(50 * MS)
    stamps = [i * 2 * MS for i in range(26)] + [200 * MS + i * 2 * MS for i in range(30)]
    results = [(s, sampler.offer(s)) for s in stamps]
    gap = [(s, r) for s, r in results if r.missed_steps]
    assert len(gap) == 1 and gap[0][0] == 200 * MS and gap[0][1].control
    assert gap[0][1].missed_steps == 2  # the instants at 100 and 150 ms had no state
    assert sampler.gaps == 1
    later = [s for s, r in results if r.control and s > 200 * MS]
    assert later == [250 * MS]


def test_a_gap_shorter_than_h_is_no_missed_step():
    sampler = ControlSampler(50 * MS)
    taken = control_stamps(sampler, [0, 10 * MS, 55 * MS, 100 * MS])
    assert taken == [0, 55 * MS, 100 * MS] and sampler.missed_steps == 0


def test_repeated_or_backward_stamps_are_ignored():
    sampler = ControlSampler(50 * MS)
    assert sampler.offer(100 * MS).control
    assert sampler.offer(100 * MS).stale
    assert sampler.offer(10 * MS).stale
    assert sampler.offer(150 * MS).control


def test_bad_period():
    with pytest.raises(ValueError, match="control_period"):
        ControlSampler(0)


def test_one_state_per_period_with_jittered_stamps_is_acted_on_every_time():
    sampler = ControlSampler(50 * MS)
    jitter = [0, 300_000, -300_000, 2 * MS, -2 * MS, 0, 1 * MS, -1 * MS]
    stamps = [k * 50 * MS + j for k, j in enumerate(jitter)]
    assert control_stamps(sampler, stamps) == stamps
    assert sampler.missed_steps == 0


def test_an_unserved_instant_is_served_by_the_next_state():
    sampler = ControlSampler(50 * MS)
    assert sampler.offer(0).control
    assert sampler.offer(50 * MS).control
    sampler.unserved()  # e.g. the state at 50 ms was malformed
    assert sampler.offer(52 * MS).control
    assert not sampler.offer(54 * MS).control
    assert sampler.offer(100 * MS).control and sampler.control_steps == 3
