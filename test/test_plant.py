"""The simulator's ROS-free core: event-driven plant, watchdog, command validation, sim time."""

import math
import threading
import time

import numpy as np
import pytest

from delay_rl_ros.core.arm.plant import (
    ACTIVE,
    IDLE,
    TRIPPED,
    EventDrivenPlant,
    InvalidCommandError,
    SimConfig,
    Watchdog,
    clamp,
    random_start_state,
    torque_from_array,
    torque_from_joint_state,
)
from delay_rl_ros.core.envs.delayed_arm import DelayedTwoLinkArmEnv
from delay_rl_ros.core.envs.two_link_arm import ArmParameters, TwoLinkArm, arm_integrate_piecewise
from delay_rl_ros.core.timing import sim_clock

H = 0.05
H_NS = 50_000_000
MS = 1_000_000
X0 = np.array([0.3, -1.2, 1.5, -2.0])
P = ArmParameters().as_array()
NAMES = ("joint1", "joint2")


def _plant(timeout_s=10.0, x0=X0, t0=0, record=True):
    return EventDrivenPlant(TwoLinkArm(), x0, t0, sim_clock.seconds_to_ns(timeout_s),
                            record_segments=record)


# --- event-driven integration -----------------------------------------------------------------

def test_command_at_074h_equals_piecewise_integration():
    a_old, a_new = np.array([0.7, -0.4]), np.array([-1.2, 0.9])
    plant = _plant()
    plant.command(0, a_old)
    effect = plant.command(int(0.74 * H_NS), a_new)
    assert effect == 37 * MS
    sample = plant.advance_to(H_NS)
    expected = arm_integrate_piecewise(X0, np.array([a_old, a_new]), np.array([0.037, 0.013]),
                                       0.01, P)
    np.testing.assert_array_equal(sample.x, expected)
    np.testing.assert_allclose(
        sample.x, arm_integrate_piecewise(X0, np.array([a_old, a_new]),
                                          np.array([0.74 * H, 0.26 * H]), 0.01, P),
        rtol=0, atol=1e-12)
    np.testing.assert_array_equal(sample.torque, a_new)
    assert sample.t_ns == H_NS
    assert [d for d, _ in plant.segments] == pytest.approx([0.037, 0.013], abs=1e-15)
    # The arm did move differently from "switch at the step boundary" (the delay matters).
    rounded = arm_integrate_piecewise(X0, np.array([a_new]), np.array([H]), 0.01, P)
    assert np.max(np.abs(sample.x - rounded)) > 1e-4


def test_constant_fractional_delay_matches_delayed_env_over_many_steps():
    """Commands issued at t_k and arriving at t_k + 0.74 h: same states as the offline env."""
    rng = np.random.default_rng(3)
    commands = rng.uniform([-1.5, -1.0], [1.5, 1.0], size=(40, 2))
    env = DelayedTwoLinkArmEnv(delay_steps=0.74, start_state=X0)
    env.reset()
    plant = _plant()
    delay_ns = int(round(0.74 * H_NS))
    for k, a in enumerate(commands):
        x_env, *_ = env.step(a)
        plant.command(k * H_NS + delay_ns, a)
        sample = plant.advance_to((k + 1) * H_NS)
        np.testing.assert_allclose(sample.x, x_env, rtol=0, atol=1e-12)
    assert plant.commands_applied == 40  # the last one arrived inside the last step


def test_events_split_exactly_and_ticks_without_events_are_plain_integration():
    plant = _plant()
    s1 = plant.advance_to(H_NS)  # no command: zero torque
    np.testing.assert_array_equal(s1.x, TwoLinkArm().integrate(X0, [0, 0], H))
    plant.command(H_NS + 10 * MS, np.array([1.0, 0.5]))
    plant.command(H_NS + 30 * MS, np.array([-1.0, 0.2]))
    s2 = plant.advance_to(2 * H_NS)
    expected = arm_integrate_piecewise(s1.x, np.array([[0, 0], [1.0, 0.5], [-1.0, 0.2]]),
                                       np.array([0.01, 0.02, 0.02]), 0.01, P)
    np.testing.assert_array_equal(s2.x, expected)


def test_command_after_the_tick_waits_for_the_next_step():
    plant = _plant()
    plant.advance_to(H_NS)
    plant.command(H_NS + 60 * MS, np.array([1.0, 1.0]))  # arrives in the step after next
    s = plant.advance_to(2 * H_NS)
    np.testing.assert_array_equal(s.torque, [0.0, 0.0])
    assert plant.pending == 1
    s = plant.advance_to(3 * H_NS)
    np.testing.assert_array_equal(s.torque, [1.0, 1.0])
    assert plant.pending == 0


def test_event_times_never_run_backwards():
    plant = _plant()
    plant.advance_to(H_NS)
    # A clock step backwards: the command takes effect at the plant's present instead.
    assert plant.command(H_NS - 5 * MS, np.array([0.1, 0.1])) == H_NS
    assert plant.command(H_NS + 7 * MS, np.array([0.2, 0.2])) == H_NS + 7 * MS
    assert plant.command(H_NS + 3 * MS, np.array([0.3, 0.3])) == H_NS + 7 * MS
    s = plant.advance_to(2 * H_NS)
    np.testing.assert_array_equal(s.torque, [0.3, 0.3])
    # advance_to an instant in the past returns the present
    assert plant.advance_to(H_NS).t_ns == 2 * H_NS


def test_reset_jumps_state_zeroes_torque_and_disarms_watchdog():
    plant = _plant(timeout_s=0.25)
    plant.command(0, np.array([1.0, 1.0]))
    plant.advance_to(H_NS)
    start = np.array([0.5, -0.3, 0.0, 0.0])
    plant.reset(H_NS + 20 * MS, start)
    s = plant.advance_to(2 * H_NS)
    # At rest with zero torque the arm stays exactly where it was put.
    np.testing.assert_array_equal(s.x, start)
    np.testing.assert_array_equal(s.torque, [0.0, 0.0])
    assert plant.watchdog.state == IDLE
    assert plant.advance_to(40 * H_NS).transitions == []  # nothing to time out after reset
    np.testing.assert_array_equal(plant.x, start)
    plant.command(40 * H_NS + MS, np.array([0.1, 0.1]))
    assert [t.kind for t in plant.advance_to(41 * H_NS).transitions] == ["started"]


# --- watchdog ------------------------------------------------------------------------------

def test_watchdog_zeroes_torque_exactly_at_timeout_and_resumes():
    a = np.array([1.0, -0.5])
    plant = _plant(timeout_s=0.25)
    plant.command(10 * MS, a)
    for k in range(1, 6):  # ticks at 50 … 250 ms: still active (deadline 260 ms)
        s = plant.advance_to(k * H_NS)
        np.testing.assert_array_equal(s.torque, a)
        assert [(t.kind, t.t_ns) for t in s.transitions] == ([("started", 10 * MS)] if k == 1
                                                             else [])
    s = plant.advance_to(6 * H_NS)  # 300 ms
    np.testing.assert_array_equal(s.torque, [0.0, 0.0])
    assert [(t.kind, t.t_ns) for t in s.transitions] == [("tripped", 260 * MS)]
    assert plant.watchdog.state == TRIPPED and plant.watchdog.trips == 1
    # Integrated with the torque up to exactly the deadline, then zero.
    expected = arm_integrate_piecewise(X0, np.array([[0, 0], a, [0, 0]]),
                                       np.array([0.01, 0.25, 0.04]), 0.01, P)
    np.testing.assert_allclose(s.x, expected, rtol=0, atol=1e-12)
    assert plant.advance_to(10 * H_NS).transitions == []  # trips once
    plant.command(10 * H_NS + MS, a)
    s = plant.advance_to(11 * H_NS)
    assert [t.kind for t in s.transitions] == ["resumed"]
    np.testing.assert_array_equal(s.torque, a)
    assert plant.watchdog.state == ACTIVE


def test_watchdog_regular_commands_never_trip_and_deadline_tie_keeps_torque():
    plant = _plant(timeout_s=0.25)
    for k in range(20):
        plant.command(k * 240 * MS, np.array([0.2, 0.2]))  # gaps just below the timeout
        kinds = [t.kind for t in plant.advance_to(k * 240 * MS + 100 * MS).transitions]
        assert kinds == (["started"] if k == 0 else [])
    wd = Watchdog(sim_clock.seconds_to_ns(0.25))
    assert wd.state == IDLE and wd.deadline() is None
    assert wd.feed(0) == IDLE
    assert wd.deadline() == 250 * MS
    assert wd.feed(MS) == ACTIVE
    plant = _plant(timeout_s=0.25)
    plant.command(0, np.array([0.2, 0.2]))
    plant.command(250 * MS, np.array([0.3, 0.3]))  # exactly at the deadline: in time
    s = plant.advance_to(300 * MS)
    assert [t.kind for t in s.transitions] == ["started"]
    np.testing.assert_array_equal(s.torque, [0.3, 0.3])


def test_watchdog_trip_inside_a_queue_of_later_commands():
    plant = _plant(timeout_s=0.1)
    plant.command(0, np.array([1.0, 1.0]))
    plant.command(300 * MS, np.array([0.5, 0.5]))  # both queued before the plant advances
    s = plant.advance_to(390 * MS)
    assert [(t.kind, t.t_ns) for t in s.transitions] == [("started", 0), ("tripped", 100 * MS),
                                                         ("resumed", 300 * MS)]
    assert [d for d, _ in plant.segments] == pytest.approx([0.1, 0.2, 0.09])
    s = plant.advance_to(400 * MS)  # the deadline is the tick instant: zero torque there
    assert [(t.kind, t.t_ns) for t in s.transitions] == [("tripped", 400 * MS)]
    np.testing.assert_array_equal(s.torque, [0.0, 0.0])


def test_watchdog_rejects_bad_timeout():
    with pytest.raises(ValueError):
        Watchdog(0)


# --- command validation ---------------------------------------------------------------------

def test_joint_state_command_orders():
    np.testing.assert_array_equal(torque_from_joint_state([], [0.3, -0.2], NAMES), [0.3, -0.2])
    np.testing.assert_array_equal(
        torque_from_joint_state(["joint1", "joint2"], [0.3, -0.2], NAMES), [0.3, -0.2])
    np.testing.assert_array_equal(
        torque_from_joint_state(["joint2", "joint1"], [0.3, -0.2], NAMES), [-0.2, 0.3])


@pytest.mark.parametrize("names, effort, reason", [
    ([], [float("nan"), 0.0], "non-finite effort"),
    ([], [0.0, float("inf")], "non-finite effort"),
    (["joint2", "joint1"], [float("-inf"), 0.0], "non-finite effort"),
    ([], [0.1], "wrong length"),
    ([], [0.1, 0.2, 0.3], "wrong length"),
    ([], [], "wrong length"),
    (["joint1", "joint2"], [0.1], "wrong length"),
    (["joint1", "elbow"], [0.1, 0.2], "unknown joint name"),
    (["joint1", "joint1"], [0.1, 0.2], "duplicate joint name"),
    (["joint1"], [0.1], "missing joint"),
])
def test_joint_state_command_rejections(names, effort, reason):
    with pytest.raises(InvalidCommandError) as info:
        torque_from_joint_state(names, effort, NAMES)
    assert info.value.reason == reason


def test_array_command():
    np.testing.assert_array_equal(torque_from_array([0.4, 0.5]), [0.4, 0.5])
    for data, reason in [([0.1], "wrong length"), ([0.1, 0.2, 0.3], "wrong length"),
                         ([float("nan"), 0.0], "non-finite effort"),
                         ([0.0, float("inf")], "non-finite effort")]:
        with pytest.raises(InvalidCommandError) as info:
            torque_from_array(data)
        assert info.value.reason == reason


def test_clamp_to_limits():
    out, clamped = clamp(np.array([3.0, -2.0]))
    np.testing.assert_array_equal(out, [1.5, -1.0])
    assert clamped
    out, clamped = clamp(np.array([1.5, -1.0]))
    np.testing.assert_array_equal(out, [1.5, -1.0])
    assert not clamped


# --- sim time ------------------------------------------------------------------------------

class FakeBase:
    def __init__(self, t=1_000):
        self.t = t

    def __call__(self):
        return self.t


def test_sim_clock_mapping_faster_than_real_time():
    base = FakeBase(1_000)
    clock = sim_clock.SimClock(5.0, base_ns=base, sim0_ns=7_000_000_000)
    assert clock.publishes_clock
    assert clock.now_ns() == 7_000_000_000
    base.t += 1_000_000_000  # one second of base time
    assert clock.now_ns() == 12_000_000_000
    for sim in (7_000_000_000, 7_000_000_003, 9_123_456_789):
        b = clock.to_base(sim)
        assert clock.to_sim(b) >= sim and clock.to_sim(b - 1) < sim  # first base instant
    assert clock.wall_seconds(0.05) == pytest.approx(0.01)


def test_sim_clock_slower_than_real_time_and_identity():
    base = FakeBase(0)
    slow = sim_clock.SimClock(0.5, base_ns=base, sim0_ns=0)
    base.t = 2_000_000_000
    assert slow.now_ns() == 1_000_000_000
    real = sim_clock.SimClock(1.0)
    assert not real.publishes_clock
    before = time.time_ns()
    now = real.now_ns()
    assert before <= now <= time.time_ns()  # rtf 1: sim time is the system clock
    assert real.to_base(now) == now


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_sim_clock_rejects_bad_factor(bad):
    with pytest.raises(ValueError, match="real_time_factor"):
        sim_clock.SimClock(bad)


def test_sim_clock_default_fast_starts_at_system_time_on_steady_base():
    clock = sim_clock.SimClock(5.0)
    assert abs(clock.now_ns() - time.time_ns()) < 50 * MS
    t0 = clock.now_ns()
    time.sleep(0.02)
    assert clock.now_ns() - t0 >= 5 * 20 * MS


# --- tick grid -------------------------------------------------------------------------------

def test_tick_schedule_state_only_and_skips_when_late():
    s = sim_clock.TickSchedule(1000, H_NS)
    assert s.next_tick().t_ns == 1000
    assert s.consume(1000).t_ns == 1000
    assert s.consume(1000 + H_NS + 5).t_ns == 1000 + H_NS
    late = s.consume(1000 + 4 * H_NS + 7)  # ticks 2, 3 missed
    assert late.t_ns == 1000 + 4 * H_NS and late.state and not late.clock
    assert s.skipped == 2
    assert s.next_tick().t_ns == 1000 + 5 * H_NS


def test_tick_schedule_catch_up_publishes_missed_ticks_oldest_first():
    s = sim_clock.TickSchedule(0, H_NS, catch_up_ns=3 * H_NS)
    assert s.consume(0).t_ns == 0
    now = 2 * H_NS + 7  # woke up late: ticks 1 and 2 are due
    assert [s.consume(now).t_ns for _ in range(2)] == [H_NS, 2 * H_NS]
    assert s.skipped == 0 and s.next_tick().t_ns == 3 * H_NS
    now = 10 * H_NS + 1  # a long stall: only ticks within 3 h of now are still sent
    sent = []
    while s.next_tick().t_ns <= now:
        sent.append(s.consume(now).t_ns // H_NS)
    assert sent == [8, 9, 10] and s.skipped == 5  # ticks 3..7 skipped


def _random_late_wakeups(catch_up_ns: int) -> tuple[list[int], int]:
    rng = np.random.default_rng(1)
    s = sim_clock.TickSchedule(0, 50, 7, catch_up_ns=catch_up_ns)
    last, states, now = -1, [], 0
    for _ in range(3000):
        tick = s.next_tick()
        now = max(now, tick.t_ns) + int(rng.integers(0, 2) * rng.integers(0, 200))
        got = s.consume(now)
        assert tick.t_ns <= got.t_ns <= now and got.t_ns > last
        last = got.t_ns
        if got.state:
            assert got.t_ns % 50 == 0 and got.clock
            assert now - got.t_ns <= max(catch_up_ns, 49)
            states.append(got.t_ns)
    assert len(states) + s.skipped == states[-1] // 50 + 1  # every state tick: sent or skipped
    return states, s.skipped


def test_tick_schedule_catch_up_with_clock_ticks_stays_monotonic():
    caught_up, skipped = _random_late_wakeups(120)
    jumped, jumped_skipped = _random_late_wakeups(0)
    assert skipped < 0.6 * jumped_skipped and len(caught_up) > len(jumped)


def test_tick_schedule_merges_clock_ticks():
    s = sim_clock.TickSchedule(0, 50, 20)
    seen = []
    for _ in range(8):
        tick = s.next_tick()
        got = s.consume(tick.t_ns)
        assert got == tick
        seen.append((got.t_ns, got.state, got.clock))
    assert seen == [(0, True, True), (20, False, True), (40, False, True), (50, True, True),
                    (60, False, True), (80, False, True), (100, True, True), (120, False, True)]


def test_tick_schedule_random_late_wakeups_stay_monotonic():
    rng = np.random.default_rng(0)
    s = sim_clock.TickSchedule(0, 50, 7)
    last, states = -1, []
    for _ in range(2000):
        tick = s.next_tick()
        now = tick.t_ns + int(rng.integers(0, 3) * rng.integers(0, 120))
        got = s.consume(now)
        assert got.t_ns <= now and got.t_ns >= tick.t_ns
        assert got.t_ns > last
        last = got.t_ns
        if got.state:
            assert got.t_ns % 50 == 0 and got.clock
            states.append(got.t_ns)
    assert len(states) + s.skipped == states[-1] // 50 + 1  # every state tick: sent or skipped


def test_tick_schedule_rejects_bad_periods():
    with pytest.raises(ValueError):
        sim_clock.TickSchedule(0, 0)
    with pytest.raises(ValueError):
        sim_clock.TickSchedule(0, 10, 0)


# --- jitter statistics and sleeping ---------------------------------------------------------

def test_jitter_stats_percentiles():
    st = sim_clock.JitterStats(1000 * 1000)  # 1 ms nominal
    assert math.isnan(st.percentile_us(50))
    t = 0
    st.add(t)
    devs_us = [0] * 90 + [10] * 9 + [500]
    for i, d in enumerate(devs_us):
        t += 1_000_000 + (d * 1000 if i % 2 else -d * 1000)
        st.add(t)
    summary = st.summary()
    assert summary["count"] == 100
    assert summary["p50_us"] == 0
    assert summary["p99_us"] == 10
    assert summary["max_us"] == 500
    assert st.percentile_us(100) == 500


def test_sleep_until_reaches_deadline_and_honours_stop():
    deadline = time.monotonic_ns() + 20 * MS
    assert sim_clock.sleep_until(deadline, time.monotonic_ns, spin_margin_ns=300_000)
    now = time.monotonic_ns()
    assert now >= deadline
    assert now - deadline < 20 * MS  # generous: a loaded CI machine
    stop = threading.Event()
    threading.Timer(0.02, stop.set).start()
    t0 = time.monotonic()
    assert not sim_clock.sleep_until(time.monotonic_ns() + 10_000 * MS, time.monotonic_ns, 0, stop,
                           max_chunk_ns=10 * MS)
    assert time.monotonic() - t0 < 1.0


# --- configuration ----------------------------------------------------------------------------

def test_default_config_is_valid():
    cfg = SimConfig()
    assert cfg.joint_names == NAMES
    assert cfg.publish_period == 0.05 and cfg.command_timeout == 0.25
    assert cfg.real_time_factor == 1.0 and cfg.start_state == ()
    assert cfg.period_ns == H_NS and cfg.command_timeout_ns == 250 * MS


@pytest.mark.parametrize("field, value", [
    ("publish_period", -0.01), ("publish_period", 0.0), ("publish_period", float("nan")),
    ("publish_period", "fast"), ("publish_period", 1e-5),
    ("command_timeout", 0.0), ("real_time_factor", -2.0), ("clock_period", 0.0),
    ("start_state", (0.1, 0.2)), ("start_state", (0.0, 0.0, 7.0, 0.0)),
    ("start_state", (0.0, float("nan"), 0.0, 0.0)), ("seed", -2), ("seed", 1.5),
    ("max_substep", 0.0), ("diagnostics_period", -1.0), ("spin_margin", -0.001),
    ("spin_margin", 1.0), ("drop_warn_period", -1.0), ("late_tick_window", -0.01),
    ("joint_names", ("a",)), ("joint_names", ("a", "a")), ("joint_names", ("a", "")),
])
def test_config_rejects_bad_values_naming_the_parameter(field, value):
    with pytest.raises(ValueError, match=f"'{field}'"):
        SimConfig(**{field: value})


def test_config_wall_period_limit_uses_real_time_factor():
    SimConfig(publish_period=0.001, real_time_factor=5.0)  # 200 µs wall: fine
    with pytest.raises(ValueError, match="publish_period"):
        SimConfig(publish_period=0.001, real_time_factor=50.0)


def test_config_arm_parameters():
    assert SimConfig.arm_from({"l1": 0.5, "b1": 0.0}) == ArmParameters(l1=0.5, b1=0.0)
    with pytest.raises(ValueError, match="'arm.m1'"):
        SimConfig.arm_from({"m1": -1.0})
    with pytest.raises(ValueError, match="'arm.b2'"):
        SimConfig.arm_from({"b2": -0.1})


def test_start_states():
    cfg = SimConfig(start_state=(4.0, 0.1, 0.5, 0.0))
    x = cfg.start(np.random.default_rng(0))
    np.testing.assert_allclose(x, [4.0 - 2 * math.pi, 0.1, 0.5, 0.0])  # angle wrapped
    rand = [random_start_state(np.random.default_rng(7)) for _ in range(2)]
    np.testing.assert_array_equal(rand[0], rand[1])  # seeded: reproducible
    xs = np.array([SimConfig().start(np.random.default_rng(s)) for s in range(200)])
    assert np.all(xs[:, :2] >= -math.pi) and np.all(xs[:, :2] < math.pi)
    assert np.all(xs[:, 2:] == 0.0)
    assert xs[:, 0].min() < -2.5 and xs[:, 0].max() > 2.5


def test_spin_margin_capped_at_half_the_wall_period():
    assert SimConfig().spin_margin_ns == 300_000
    assert SimConfig(publish_period=0.0004).spin_margin_ns == 200_000
    assert SimConfig(real_time_factor=5.0, clock_period=0.002).spin_margin_ns == 200_000


def test_shipped_yaml_lists_every_parameter_with_its_default():
    import dataclasses
    from pathlib import Path

    import yaml

    path = Path(__file__).resolve().parents[1] / "config" / "sim_node.yaml"
    params = yaml.safe_load(path.read_text())["/**"]["ros__parameters"]
    defaults = SimConfig()
    fields = {f.name for f in dataclasses.fields(SimConfig)}
    assert set(params) == fields
    for name in fields - {"arm"}:
        expected = getattr(defaults, name)
        got = params[name]
        assert (tuple(got) if isinstance(got, list) else got) == expected, name
    assert SimConfig.arm_from(params["arm"]) == ArmParameters()


def test_clone_integrates_ahead_without_touching_the_original():
    plant = _plant(timeout_s=0.1)
    plant.command(10 * MS, np.array([1.0, -1.0]))
    version = plant.version
    ahead = plant.clone()
    s_ahead = ahead.advance_to(3 * H_NS)  # trips the clone's watchdog at 110 ms
    assert plant.t_ns == 0 and plant.pending == 1 and plant.watchdog.state == IDLE
    np.testing.assert_array_equal(plant.x, X0)
    s = plant.advance_to(3 * H_NS)
    np.testing.assert_array_equal(s.x, s_ahead.x)
    np.testing.assert_array_equal(s.torque, s_ahead.torque)
    assert s.transitions == s_ahead.transitions
    assert ahead.watchdog.trips == plant.watchdog.trips == 1
    assert plant.version == version  # integrating is not an input
    plant.command(4 * H_NS, np.array([0.0, 0.0]))
    assert plant.version == version + 1 and ahead.version == version
