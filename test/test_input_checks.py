"""Bad input never kills, poisons or misleads the learner (issue 9, "Found" 1, 2, 5, 6, 8).

ROS-free: the checks of ``core.live.input_checks``, the live learner's gap rule and the checkpoint
checks. Random and adversarial inputs come from hypothesis.
"""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from delay_rl_ros.core.learning.agents import TDAgent
from delay_rl_ros.core.live.checkpoint import load_agent_checkpoint, save_checkpoint
from delay_rl_ros.core.live.input_checks import (
    ACCEPT,
    MAX_ABS_STATE,
    RESTART,
    InputError,
    JointStateReader,
    StampGate,
    check_echo,
)
from delay_rl_ros.core.live.live_learner import LearnerConfig, LiveLearner
from delay_rl_ros.core.runs.arm import paper_arm_q

H = 0.05
T0 = 1_797_000_000.0  # a system-clock time: the stamps of a sim at real time
JOINTS = ["joint1", "joint2"]


# ------------------------------------------------------------------ joint states
def test_names_longer_than_the_arrays_are_refused_not_an_index_error():
    """Found 1: four names (two unknown, then joint1, joint2) and two-element arrays."""
    reader = JointStateReader(JOINTS)
    with pytest.raises(InputError, match="one position and one velocity per name"):
        reader.read(["a", "b", "joint1", "joint2"], [0.1, 0.2], [0.3, 0.4])
    # the same names with arrays of their length are a valid bigger robot
    assert reader.read(["a", "b", "joint1", "joint2"], [9, 9, 0.1, 0.2],
                       [9, 9, 0.3, 0.4]) == (0.1, 0.2, 0.3, 0.4)


@pytest.mark.parametrize("names, position, velocity, reason", [
    ([], [0.1], [0.1, 0.2], "per joint of"),
    (["joint1", "joint1"], [0.1, 0.2], [0.1, 0.2], "once"),
    (["joint2", "elbow"], [0.1, 0.2], [0.1, 0.2], "once"),
    ([], [math.nan, 0.0], [0.0, 0.0], "NaN or inf"),
    ([], [0.0, 0.0], [0.0, -math.inf], "NaN or inf"),
    ([], [0.0, 2 * MAX_ABS_STATE], [0.0, 0.0], "beyond"),
])
def test_malformed_states_are_refused_with_the_reason(names, position, velocity, reason):
    with pytest.raises(InputError, match=reason):
        JointStateReader(JOINTS).read(names, position, velocity)


_names = st.lists(st.sampled_from(["joint1", "joint2", "j3", "", "joint1 "]), max_size=5)
_values = st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=5)


@settings(max_examples=200, deadline=None)
@given(_names, _values, _values)
def test_any_joint_state_is_read_or_refused_never_an_exception_of_another_kind(names, pos, vel):
    try:
        x = JointStateReader(JOINTS).read(names, pos, vel)
    except InputError:
        return
    assert all(math.isfinite(v) and abs(v) <= MAX_ABS_STATE for v in x)


# ------------------------------------------------------------------ stamps
def _gate() -> StampGate:
    return StampGate(H, gap_tolerance=5.0, future_tolerance=2.0)


def test_a_future_stamp_is_refused_against_the_node_clock():
    """Found 2: ``sec = 2**31 − 1`` is dropped and the real states that follow are served."""
    gate, now = _gate(), T0
    assert gate.check(T0, now) == ACCEPT
    for _ in range(3):
        with pytest.raises(InputError, match="ahead of the node clock"):
            gate.check(2.0**31 - 1, now)
    assert [gate.check(T0 + k * H, now + k * H) for k in (1, 2, 3)] == [ACCEPT] * 3


def test_without_a_running_clock_a_future_stamp_costs_at_most_three_real_ones():
    """Under use_sim_time the node clock reads 0 until /clock: one poisoned stamp is let in,
    but three real stamps in a row after it are a restarted time line, not garbage."""
    gate = _gate()
    assert gate.check(T0, 0.0) == ACCEPT
    assert gate.check(2.0**31 - 1, 0.0) == ACCEPT
    for k in (1, 2):
        with pytest.raises(InputError, match="once 3 come in a row"):
            gate.check(T0 + k * H, 0.0)
    assert gate.check(T0 + 3 * H, 0.0) == RESTART
    assert gate.check(T0 + 4 * H, 0.0) == ACCEPT
    assert gate.restarts == 1 and gate.missed == 0


def test_a_stale_stamp_alone_is_dropped_and_reordered_ones_too():
    gate = _gate()
    for k in range(5):
        gate.check(T0 + k * H, None)
    with pytest.raises(InputError, match="duplicate or reordered"):
        gate.check(T0 + 3 * H, None)
    with pytest.raises(InputError, match="before the last accepted"):
        gate.check(T0 - 100.0, None)
    assert gate.check(T0 + 5 * H, None) == ACCEPT  # the stale run is broken by a good stamp
    with pytest.raises(InputError, match="far before"):
        gate.check(T0 - 50.0, None)


def test_stamps_far_back_that_the_node_clock_confirms_restart_at_once():
    """A restarted sim whose /clock has already been heard (the jump callback missed)."""
    gate = _gate()
    gate.check(T0 + 60.0, T0 + 60.0)
    assert gate.check(T0 + 1.0, T0 + 1.0) == RESTART


@pytest.mark.parametrize("stamp", [0.0, -1.0, math.nan, math.inf])
def test_a_zero_or_non_time_stamp_is_refused_and_adds_no_missed_observations(stamp):
    """Found 6: a zero stamp followed by a normal one added ~7·10¹⁰ missed observations."""
    gate = _gate()
    gate.check(T0, None)
    with pytest.raises(InputError):
        gate.check(stamp, None)
    gate.check(T0 + H, None)
    assert gate.missed == 0
    gate.check(T0 + 4 * H, None)
    assert gate.missed == 2


@settings(max_examples=150, deadline=None)
@given(st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                          st.floats(min_value=T0 - 10, max_value=T0 + 10)), max_size=40))
def test_no_sequence_of_stamps_breaks_the_gate_or_keeps_it_deaf(stamps):
    gate = _gate()
    for s in stamps:
        try:
            gate.check(s, None)
        except InputError:
            pass
    assert gate.missed >= 0
    # real stamps after any garbage are heard again within restart_after of them
    base = max([T0 + 20] + [s + 1 for s in stamps if math.isfinite(s) and s < 1e10])
    verdicts = []
    for k in range(4):
        try:
            verdicts.append(gate.check(base + k * H, None))
        except InputError:
            verdicts.append("dropped")
    assert verdicts[-1] == ACCEPT and verdicts.count("dropped") <= 2


@pytest.mark.parametrize("ref, effect, reason", [
    (0.0, T0, "not a time"),
    (T0, math.nan, "not a time"),
    (T0, T0 - 0.1, "before the command"),
    (T0, T0 + 100.0, "ahead of the node clock"),
])
def test_bad_echoes_are_refused(ref, effect, reason):
    with pytest.raises(InputError, match=reason):
        check_echo(ref, effect, T0, 2.0)
    check_echo(T0, T0 + 0.037, T0, 2.0)


# ------------------------------------------------------------------ gaps (Found 5)
def _learner(**cfg) -> LiveLearner:
    agent = TDAgent(paper_arm_q(table_size=2**16), "dSARSA(0.92)", alpha=0.4, gamma=0.98,
                    epsilon=0.05, seed=0)
    return LiveLearner(agent, LearnerConfig(h=H, **cfg))


def _step(learner, t, x=(0.5, -0.25, 0.0, 0.0)):
    d = learner.observe(t, x)
    learner.command_sent(d.stamp, t + 1e-4, t + 2e-4)
    learner.echo(d.stamp, d.stamp + 0.037)
    return d, learner.process(t + 2e-4)


def test_a_gap_ends_the_episode_as_interrupted_and_no_update_spans_it():
    """Before: the last step before the gap was updated with a reward from the first state
    after it. Now the steps before the gap bootstrap from its last state."""
    learner = _learner()
    for k in range(10):
        _step(learner, T0 + k * H)
    assert learner.update_count == 8
    before = learner.steps[-1]
    goal = (0.0, 0.0, 0.0, 0.0)  # a rewarding state, so a reward across the gap would show
    d, _ = _step(learner, T0 + 9 * H + 3.0, goal)
    assert d.interrupted is not None and [s.k for s in d.interrupted] == [8]
    assert math.isnan(before.reward)  # never given the post-gap reward
    assert learner.interrupted_episodes == 1 and learner.episode == 0
    assert learner.k == 1 and learner.steps[0].stamp == T0 + 9 * H + 3.0
    assert learner.update_count == 9
    # a gap within the tolerance is an ordinary late state
    d, _ = _step(learner, T0 + 9 * H + 3.0 + 4 * H)
    assert d.interrupted is None and learner.interrupted_episodes == 1


def test_gap_tolerance_is_checked():
    with pytest.raises(ValueError, match="gap_tolerance must be > 1"):
        LearnerConfig(gap_tolerance=0.5)


def test_echoes_of_no_pending_command_are_counted():
    learner = _learner()
    _step(learner, T0)
    assert not learner.echo(T0 + 5.0, T0 + 5.1)
    assert not learner.echo(T0, T0 + 0.04)  # a second echo of the same command
    assert learner.unmatched_echoes == 2


# ------------------------------------------------------------------ checkpoints (Found 8)
def _agent(seed=0) -> TDAgent:
    return TDAgent(paper_arm_q(table_size=2**10), "dSARSA(0.92)", alpha=0.4, gamma=0.98,
                   epsilon=0.05, seed=seed)


def _saved(tmp_path, **change):
    state = _agent().state_dict() | {"episode": 3} | change
    path = tmp_path / "learner.ckpt"
    save_checkpoint(path, state)
    return path


def _nan_weights():
    w = _agent().q.weights.copy()
    w[17] = math.nan
    return w


@pytest.mark.parametrize("change, reason", [
    ({"weights": _nan_weights()}, "1 weights are NaN or inf"),
    ({"weights": np.zeros(2**11)}, "weights have shape"),
    ({"weights": "junk"}, "weights"),
    ({"rng": np.random.MT19937(1).state}, "RNG state is not a PCG64 state"),
    ({"rng": {"bit_generator": "PCG64", "state": "x"}}, "RNG state is not a PCG64 state"),
    ({"updates": -4}, "update count"),
    ({"episode": "three"}, "episode count"),
    ({"method": "SARSA(0.5)"}, "method is SARSA"),
])
def test_a_checkpoint_that_does_not_fit_is_refused_in_one_line_naming_the_file(
        tmp_path, change, reason):
    path = _saved(tmp_path, **change)
    agent = _agent(seed=1)
    before = agent.q.weights.copy(), agent.rng.bit_generator.state
    with pytest.raises(ValueError, match=reason) as err:
        load_agent_checkpoint(path, agent)
    message = str(err.value)
    assert message.startswith(f"checkpoint {path}: ") and "\n" not in message
    if "episode" not in change:  # the agent is untouched
        np.testing.assert_array_equal(agent.q.weights, before[0])
        assert agent.rng.bit_generator.state == before[1]


def test_a_checkpoint_without_its_fields_is_refused(tmp_path):
    path = tmp_path / "x.ckpt"
    save_checkpoint(path, {"weights": np.zeros(3), "method": "dSARSA(0.92)"})
    with pytest.raises(ValueError, match=r"not a delay_rl_ros checkpoint \(no updates, rng\)"):
        load_agent_checkpoint(path, _agent())
    path.write_bytes(pickle.dumps({"weights": np.zeros(3), "method": "dSARSA(0.92)"}))
    with pytest.raises(ValueError, match=r"not a delay_rl_ros checkpoint \(no updates, rng\)"):
        load_agent_checkpoint(path, _agent(), trust_pickle=True)


def test_a_good_checkpoint_loads(tmp_path):
    agent = _agent()
    agent.q.weights[:] = 0.25
    agent.updates = 12
    path = tmp_path / "ok.ckpt"
    save_checkpoint(path, agent.state_dict() | {"episode": 2})
    other = _agent(seed=9)
    assert load_agent_checkpoint(path, other)["episode"] == 2
    assert other.updates == 12 and np.all(other.q.weights == 0.25)
