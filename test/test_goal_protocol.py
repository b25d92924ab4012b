"""The arm's goal protocols (issue 14): ``hold`` vs ``absorbing`` in the jitted run, the
Gymnasium-style env and the live learner, and the hash-table census of a run."""

import numpy as np
import pytest

from delay_rl_ros.core.envs.delayed_arm import DelayedTwoLinkArmEnv
from delay_rl_ros.core.envs.two_link_arm import is_absorbing
from delay_rl_ros.core.learning.agents import TDAgent
from delay_rl_ros.core.learning.tile_coding import census_stats
from delay_rl_ros.core.live.live_learner import LearnerConfig, LiveLearner
from delay_rl_ros.core.runs.arm import paper_arm_q, run_arm

WIDE = (1.0, 2.0)  # a goal region a nearly random policy reaches within a few steps
ALPHA, GAMMA = 0.4, 0.98


@pytest.mark.parametrize("method", ["dSARSA(0.92)", "SARSA(0.92)", "SARSA(0.92)+aug"])
def test_jitted_run_and_env_agree_step_by_step(method):
    info = {}
    run_arm(method, delay_steps=0.74, n_episodes=40, seed=5, goal=WIDE,
            goal_protocol="absorbing", table_size=2**16, info=info, trace_steps=10_000)
    trace, starts, lengths = info["trace"], info["start_states"], info["episode_steps"]
    assert len(trace) == lengths.sum() == info["steps"]
    assert (lengths < 60).sum() >= 5, "the test needs episodes that reach the goal"
    env = DelayedTwoLinkArmEnv(delay_steps=0.74, goal="absorbing", goal_angle=WIDE[0],
                               goal_velocity=WIDE[1])
    grid = env.action_grid
    row = 0
    for ep in range(40):
        env.reset(options={"state": starts[ep]})
        for k in range(lengths[ep]):
            t_ep, t_k, a, *x, r, term = trace[row]
            assert (t_ep, t_k) == (ep, k)
            x2, r2, terminated, truncated, _ = env.step(grid[int(a)])
            np.testing.assert_allclose(x2, x, rtol=0, atol=1e-9)
            assert (r2, terminated) == (r, bool(term))
            assert truncated == (k == 59 and not terminated)
            row += 1
        assert terminated or truncated  # the run ended the episode where the env did


def test_absorbing_return_is_100_minus_k_and_hold_collects_every_step():
    info = {}
    returns, _, _ = run_arm("dSARSA(0.92)", delay_steps=0.74, n_episodes=60, seed=2, goal=WIDE,
                            goal_protocol="absorbing", table_size=2**16, info=info)
    lengths = info["episode_steps"]
    reached = lengths < 60
    assert reached.sum() >= 5
    k = lengths[reached] - 1  # 0-based index of the step that ends in the goal
    np.testing.assert_array_equal(returns[reached], 100.0 - k)
    assert np.all(returns[~reached] <= -59.0)  # at most the last step in the goal
    # the env gives the same return for the same steps
    env = DelayedTwoLinkArmEnv(delay_steps=0.74, goal="absorbing", start_state=[0.5, 0.0, 0, 0],
                               goal_angle=WIDE[0], goal_velocity=WIDE[1])
    env.reset()
    total, steps, done = 0.0, 0, False
    while not done:
        _, r, term, trunc, _ = env.step([0.0, 0.0])
        total, steps, done = total + r, steps + 1, term or trunc
    assert term and total == 100.0 - (steps - 1)
    # hold: episodes always last 60 steps; returns are sums of +100 / -1 over all of them
    info = {}
    held, _, _ = run_arm("dSARSA(0.92)", delay_steps=0.74, n_episodes=60, seed=2, goal=WIDE,
                         table_size=2**16, info=info)
    assert np.all(info["episode_steps"] == 60) and info["steps"] == 3600
    inside = (held + 60) / 101
    np.testing.assert_array_equal(inside, np.round(inside))
    assert held.max() > 100  # some episode stayed in the region for several steps


@pytest.mark.parametrize("method", ["dSARSA(0.92)", "SARSA(0.92)", "dQ(0.92)"])
def test_jitted_terminal_update_does_not_bootstrap(method):
    # Start at rest inside a wide goal: the first step ends there, with Q = 16·w0 everywhere.
    q = paper_arm_q(table_size=2**16)
    w0 = 0.5
    q.weights[:] = w0
    returns, _, _ = run_arm(method, delay_steps=0.74, n_episodes=1, q=q, goal=(1.0, 5.0),
                            goal_protocol="absorbing", start_states=np.zeros(4))
    assert returns[0] == 100.0
    changed = np.flatnonzero(q.weights != w0)
    assert changed.size == 16
    no_bootstrap = w0 + ALPHA / 16 * (100.0 - 16 * w0)
    np.testing.assert_allclose(q.weights[changed], no_bootstrap, rtol=1e-12)
    # hold bootstraps the same first step from Q(s_1, ·) = 16·w0
    q2 = paper_arm_q(table_size=2**16)
    q2.weights[:] = w0
    run_arm(method, delay_steps=0.74, n_episodes=1, q=q2, goal=(1.0, 5.0), episode_seconds=0.05,
            start_states=np.zeros(4))
    bootstrapped = w0 + ALPHA / 16 * (100.0 + GAMMA * 16 * w0 - 16 * w0)
    np.testing.assert_allclose(q2.weights[q2.weights != w0], bootstrapped, rtol=1e-12)


def _learner(end_on_goal, method="dSARSA(0.92)"):
    q = paper_arm_q(table_size=2**16)
    q.weights[:] = 0.5
    agent = TDAgent(q, method, alpha=ALPHA, gamma=GAMMA, epsilon=0.05, seed=0)
    cfg = LearnerConfig(delay_source="fixed", fixed_delay_steps=0.74, end_on_goal=end_on_goal)
    return LiveLearner(agent, cfg)


@pytest.mark.parametrize("end_on_goal", [True, False])
def test_live_learner_absorbing_goal_is_a_terminal_update(end_on_goal):
    learner = _learner(end_on_goal)
    calls = []
    real = learner.agent.learn

    def spy(*args, **kwargs):
        q_before = learner.agent.q.value(args[0], args[1])
        delta = real(*args, **kwargs)
        calls.append((kwargs.get("terminal", False), args[2], delta - (args[2] - q_before)))
        return delta
    learner.agent.learn = spy
    outside = np.array([1.0, 0.0, 0.0, 0.0])
    path = [outside, outside, outside, np.zeros(4), np.zeros(4)]
    h = learner.config.h
    for k, x in enumerate(path):
        d = learner.observe(k * h, x)
        if d.episode_over:
            break
        learner.command_sent(d.stamp, k * h, k * h)
        learner.process(k * h)
    assert d.episode_over == end_on_goal
    if not end_on_goal:
        return
    assert learner.goal_reached and d.episode_return == 100 - 2  # s_3 in the goal: step k = 2
    learner.finish_episode((k + 1) * h)  # the node's call: terminal by the learner's own rule
    terminal, reward, discounted_next = calls[-1]  # δ − (r − Q(s, a)) = γ·Q(s', a')
    assert terminal and reward == 100.0
    assert discounted_next == pytest.approx(0.0, abs=1e-12)  # no bootstrap
    assert all(not t and abs(g) > 1 for t, _, g in calls[:-1])  # the others bootstrap
    assert not learner.goal_reached  # reset for the next episode


def test_goal_protocol_names_are_checked():
    assert is_absorbing("absorbing") and not is_absorbing("hold")
    with pytest.raises(ValueError, match="goal must be one of hold, absorbing"):
        run_arm("dSARSA(0.92)", goal_protocol="terminal")
    with pytest.raises(ValueError, match="goal must be one of"):
        DelayedTwoLinkArmEnv(goal="sticky")


@pytest.mark.parametrize("method", ["dSARSA(0.92)", "SARSA(0.92)+aug"])
def test_tile_census_counts_exactly_the_weights_updated(method):
    info = {}
    _, _, q = run_arm(method, delay_steps=0.74, n_episodes=20, seed=3, table_size=2**12,
                      info=info, count_tiles=True)
    touched = np.flatnonzero(q.weights)  # zero-initialised: every updated weight moved
    ids = info["tile_ids"]
    assert len(np.unique(ids)) == len(ids) == info["tiles"]["distinct_tiles"]
    np.testing.assert_array_equal(np.unique(ids & (2**12 - 1)), touched)
    t = info["tiles"]
    assert t["distinct_weights"] == touched.size
    assert t["distinct_tiles"] > t["distinct_weights"]  # a 4096-weight table must collide
    assert 0 < t["collision_rate"] <= 1


def test_census_stats_counts_shared_weights():
    st = census_stats(np.array([1, 2, 1 + 8, 1 + 16, 5], dtype=np.int64), 8)
    assert st == {"table_size": 8, "distinct_tiles": 5, "distinct_weights": 3,
                  "table_fill": 3 / 8, "collision_rate": 3 / 5}


def test_block_tests_and_crossings_on_known_curves():
    from delay_rl_ros.experiments.compare import block_tests, crossings
    from delay_rl_ros.experiments.results import Group, GroupKey

    rng = np.random.default_rng(0)
    x = np.arange(1, 401)
    # a is ahead for 200 episodes, then b is ahead by a lot: one crossing near episode 200
    base = np.where(x <= 200, 10.0, -10.0)
    a = Group(GroupKey("dSARSA(0.92)", 0.4, 0.74), list(range(8)), x,
              base + rng.normal(0, 1, (8, 400)), np.zeros(8), np.zeros(8, bool))
    b = Group(GroupKey("SARSA(0.92)+aug", 0.4, 0.74), list(range(8)), x,
              rng.normal(0, 1, (8, 400)), np.zeros(8), np.zeros(8, bool))
    blocks = block_tests(a, b, block=100)
    assert [r["episodes"] for r in blocks] == [[1, 100], [101, 200], [201, 300], [301, 400]]
    assert all(r["p_value"] < 1e-6 for r in blocks)
    assert blocks[0]["t"] > 0 > blocks[-1]["t"]
    c = crossings(a, b, smooth=20)
    assert len(c) == 1 and 200 <= c[0] <= 215
