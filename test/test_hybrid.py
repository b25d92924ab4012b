"""The hybrid learner dSARSA(λ)+hyb (issue 20 item 4): name, Q, update, jitted run, live learner.

* ``Method.parse`` knows '+hyb' (dSARSA only) and ``make_agent``/``build_learner`` build a
  ``HybridAgent`` on a ``HybridTileQ``;
* its Q adds the effective-action coding to the augmented one; one error moves both parts;
* the jitted arm run equals an independent step-by-step Python loop of ``HybridAgent`` +
  ``DelayedTwoLinkArmEnv`` (the same random stream: numba's generator is numpy's MT19937);
* the live learner feeds it and replays it bit for bit, and learn-from-bag rebuilds it.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_live_learner import drive_closed_loop

from delay_rl_ros.analysis.learn_from_bag import learn_from_bag
from delay_rl_ros.bench.speed.bags import simulate_stack
from delay_rl_ros.core.envs.delayed_arm import DelayedTwoLinkArmEnv
from delay_rl_ros.core.learning.agents import (
    AugmentedState,
    HybridAgent,
    Method,
    TDAgent,
    make_agent,
)
from delay_rl_ros.core.learning.learning_step import (
    CODING_EFFECTIVE,
    CODING_HYBRID,
    CODING_HYBRID_PREVIOUS,
    CODING_SELECTED,
    coding_of,
)
from delay_rl_ros.core.learning.q_functions import HybridTileQ
from delay_rl_ros.core.learning.td import epsilon_greedy
from delay_rl_ros.core.live.learner_parameters import build_learner, load_learner_parameters
from delay_rl_ros.core.live.live_learner import LearnerConfig, LiveLearner
from delay_rl_ros.core.runs.arm import paper_arm_q, random_start_states, run_arm

HYB = "dSARSA(0.92)+hyb"
PREV = "dSARSA(0.92)+hyb-prev"  # the memoryless half codes (s, a_{k−1}) (issue 30)
H = 0.05
TAU = 0.74


def _agent(table_size=2**16, seed=0, method=HYB) -> HybridAgent:
    q = paper_arm_q(1, table_size=table_size, hybrid=True, previous=method == PREV)
    return make_agent(q, method, alpha=0.4, gamma=0.98, epsilon=0.05, seed=seed)


def test_the_method_parses_and_only_after_dsarsa():
    m = Method.parse(HYB)
    assert (m.hybrid, m.augmented, m.delay_aware, m.family, m.lam) == (True, True, True,
                                                                       "SARSA", 0.92)
    assert m.name == HYB and m.update_action == "effective"
    assert not Method.parse("SARSA(0.92)+aug").hybrid
    for bad in ("SARSA(0.92)+hyb", "dQ(0.8)+hyb", "Q(0)+hyb"):
        with pytest.raises(ValueError, match="'\\+hyb' applies to dSARSA"):
            Method.parse(bad)
    assert isinstance(_agent(), HybridAgent)
    assert type(make_agent(paper_arm_q(table_size=2**10), "dSARSA(0.92)", alpha=0.4,
                           gamma=0.98, epsilon=0.05)) is TDAgent
    with pytest.raises(ValueError, match="previous action"):
        paper_arm_q(0, table_size=2**10, hybrid=True)


def test_q_is_the_effective_coding_plus_the_augmented_coding():
    q = paper_arm_q(1, table_size=2**12, hybrid=True)
    assert isinstance(q, HybridTileQ) and q.augmented.weights is q.weights
    assert q.n_active == 32 and q.delay_steps == pytest.approx(TAU)
    q.weights[:] = np.random.default_rng(0).normal(size=q.weights.size)
    i = np.array([0.3, -1.2, 0.5, -0.1, 0.75, -0.5])  # (s, a_{k−1})
    a = np.array([-1.5, 1.0])
    mem, aug = q.memoryless, q.augmented
    eff = TAU * i[4:] + (1 - TAU) * a  # eq. (9)
    np.testing.assert_allclose(q.predicted_effective(i, a), eff, atol=1e-15)
    expected = mem.value(i[:4], eff) + aug.value(i, a)
    assert q.value(i, a) == pytest.approx(expected, abs=1e-12)
    feats = q.features(i, a)
    assert feats.size == 32 and q.weights[feats].sum() == pytest.approx(expected, abs=1e-12)
    grid = q.action_grid
    np.testing.assert_allclose(
        q.grid_values(i), [mem.value(i[:4], TAU * i[4:] + (1 - TAU) * g) + aug.value(i, g)
                           for g in grid], atol=1e-12)
    # a measured effective action replaces the predicted one in the memoryless part only
    other = np.array([0.1, 0.2])
    assert q.value(i, a, effective=other) == pytest.approx(
        mem.value(i[:4], other) + aug.value(i, a), abs=1e-12)
    # two pairs that act alike on the plant share the memoryless features
    j = i.copy()
    j[4:] = (-0.75, 0.5)
    b = (eff - TAU * j[4:]) / (1 - TAU)
    np.testing.assert_array_equal(q.features(i, a)[:16], q.features(j, b, effective=eff)[:16])
    assert aug.value(j, b) != aug.value(i, a)


def test_prediction_follows_the_delay_beyond_one_step():
    q = paper_arm_q(2, table_size=2**10, hybrid=True)
    i = np.array([0.0, 0.0, 0.0, 0.0, 1.0, -1.0, -0.5, 0.5])  # (s, a_{k−1}, a_{k−2})
    q.delay_steps = 1.5  # â_k = 0.5·a_{k−2} + 0.5·a_{k−1}: the action sent does not act yet
    for a in q.action_grid[[0, 12, 24]]:
        np.testing.assert_allclose(q.predicted_effective(i, a), [0.25, -0.25], atol=1e-15)
    q.weights[:] = np.random.default_rng(1).normal(size=q.weights.size)
    np.testing.assert_allclose(  # one memoryless value for every grid action
        q.grid_values(i), [q.memoryless.value(i[:4], [0.25, -0.25]) + q.augmented.value(i, g)
                           for g in q.action_grid], atol=1e-12)
    q.delay_steps = 3.2  # older than the state holds: the oldest torque stands in
    np.testing.assert_allclose(q.predicted_effective(i, q.action_grid[3]), [-0.5, 0.5])
    q.delay_steps = 0.0
    np.testing.assert_allclose(q.predicted_effective(i, q.action_grid[3]), q.action_grid[3])
    with pytest.raises(ValueError, match="delay"):
        q.delay_steps = -1.0


def test_one_update_moves_both_codings_by_one_error():
    agent = _agent()
    q = agent.q
    i0, i1 = np.array([0.2, 0.1, 0.0, 0.0, 0.75, 0.0]), np.array([0.21, 0.1, 0.1, 0.0, 0.0, 0.5])
    a0, a1 = q.action_grid[7], q.action_grid[12]
    eff0 = TAU * i0[4:] + (1 - TAU) * a0
    eff1 = TAU * a0 + (1 - TAU) * a1
    mem_feats = q.memoryless.features(i0[:4], eff0)
    aug_feats = q.augmented.features(i0, a0)
    delta = agent.learn(i0, eff0, 1.0, i1, eff1, selected=(a0, a1))
    assert delta == pytest.approx(1.0)  # all weights were 0
    step = 0.4 / 32
    np.testing.assert_allclose(q.weights[aug_feats], step * 1.0)
    np.testing.assert_allclose(q.weights[mem_feats], step * 1.0)
    assert q.value(i0, a0, effective=eff0) == pytest.approx(0.4)  # the sum moved by α·δ
    assert len(agent.traces) == 32
    # the second error: target r + γ·Q(i1, a1 at eff1), one error for both parts
    before = q.weights.copy()
    q0, q1 = q.value(i0, a0, effective=eff0), q.value(i1, a1, effective=eff1)
    delta2 = agent.learn(i1, eff1, 0.0, i0, eff0, selected=(a1, a0))
    assert delta2 == pytest.approx(0.98 * q0 - q1, abs=1e-12)
    assert np.count_nonzero(q.weights != before) > 32  # the traces carry the first pair on
    with pytest.raises(ValueError, match="selected actions"):
        agent.learn(i0, eff0, 1.0, i1, eff1)
    agent.end_episode()
    assert len(agent.traces) == 0


WIDE = (1.0, 2.0)  # a goal region a nearly random policy reaches within a few steps


def _python_hybrid_run(seed: int, n_episodes: int, episode_seconds: float, table_size: int,
                       goal_protocol: str, goal: tuple[float, float], method: str = HYB):
    """The jitted run's protocol step by step through the public API (constant τ, eq. 9)."""
    rng = np.random.default_rng(seed)
    starts = random_start_states(n_episodes, rng)
    draws = np.random.RandomState(int(rng.integers(2**31)))  # = numba's np.random stream
    agent = _agent(table_size, method=method)
    q, grid = agent.q, agent.q.action_grid
    f = (TAU * H) / H  # the jitted run's nominal fraction
    q.delay_steps = f  # the scores predict â at it, as the jitted run's do
    env = DelayedTwoLinkArmEnv(delay_steps=TAU, episode_seconds=episode_seconds,
                               goal=goal_protocol, goal_angle=goal[0], goal_velocity=goal[1])
    returns = []

    def select(state):
        return epsilon_greedy(q.grid_values(state), 0.05, draws.random_sample(),
                              draws.random_sample())[0]

    for ep in range(n_episodes):
        agent.end_episode()
        x, _ = env.reset(options={"state": starts[ep]})
        aug = AugmentedState(TAU, np.zeros(2))
        chosen = [np.zeros(2)]  # a_{−1} = 0: the arm starts unactuated
        i = aug.state(x)
        a = select(i)
        aug.push(grid[a])
        chosen.append(grid[a])
        total = 0.0
        for k in range(env.episode_steps):
            x, r, terminated, _, _ = env.step(grid[a])
            total += r
            if terminated:  # absorbing goal: no successor, no selection
                eff = f * chosen[k] + (1.0 - f) * chosen[k + 1]
                agent.learn(i, eff, r, i, eff, terminal=True, selected=(grid[a], grid[a]))
                break
            i_next = aug.state(x)
            a_next = select(i_next)
            aug.push(grid[a_next])
            chosen.append(grid[a_next])
            eff = f * chosen[k] + (1.0 - f) * chosen[k + 1]
            eff_next = f * chosen[k + 1] + (1.0 - f) * chosen[k + 2]
            agent.learn(i, eff, r, i_next, eff_next, selected=(grid[a], grid[a_next]))
            i, a = i_next, a_next
        returns.append(total)
    return np.array(returns), q.weights


@pytest.mark.parametrize("goal_protocol, goal, episodes, method",
                         [("hold", (0.17, 0.2), 10, HYB), ("absorbing", WIDE, 40, HYB),
                          ("hold", (0.17, 0.2), 10, PREV), ("absorbing", WIDE, 40, PREV)])
def test_the_jitted_arm_run_equals_the_hybrid_agent_step_by_step(goal_protocol, goal, episodes,
                                                                 method):
    kwargs = dict(seed=5, n_episodes=episodes, episode_seconds=1.0, table_size=2**14,
                  goal_protocol=goal_protocol, goal=goal)
    ref_returns, ref_weights = _python_hybrid_run(**kwargs, method=method)
    info = {}
    returns, _, q = run_arm(method, delay_steps=TAU, effective="constant", info=info,
                            count_tiles=True, **kwargs)
    assert q.previous == (method == PREV)
    assert isinstance(q, HybridTileQ)
    if goal_protocol == "absorbing":
        assert (info["episode_steps"] < 20).sum() >= 3, "the test needs terminal updates"
    np.testing.assert_array_equal(returns, ref_returns)
    assert np.count_nonzero(ref_weights) > 500
    np.testing.assert_allclose(q.weights, ref_weights, rtol=1e-9, atol=1e-12)
    # the census counts the tiles of both codings: more than 16 per step of one pair
    assert info["tiles"]["distinct_tiles"] > 16 * info["steps"] * 1.2
    with pytest.raises(ValueError, match="HybridTileQ"):
        run_arm(method, delay_steps=TAU, n_episodes=1, q=paper_arm_q(1, table_size=2**10))
    with pytest.raises(ValueError, match="previous"):  # the Q's coding must be the method's
        run_arm(method, delay_steps=TAU, n_episodes=1,
                q=paper_arm_q(1, table_size=2**10, hybrid=True, previous=method != PREV))


def test_the_previous_coding_parses_and_is_the_hybrids_only():
    m = Method.parse(PREV)
    assert (m.hybrid, m.previous, m.augmented, m.delay_aware) == (True, True, True, True)
    assert m.name == PREV and not Method.parse(HYB).previous
    for bad in ("SARSA(0.92)+hyb-prev", "dQ(0.8)+hyb-prev"):
        with pytest.raises(ValueError, match="'\\+hyb-prev' applies to dSARSA"):
            Method.parse(bad)
    with pytest.raises(ValueError, match="previous"):
        Method("SARSA", True, 0.92, augmented=True, previous=True)
    with pytest.raises(ValueError, match="previous=True"):  # a Q of the other coding
        make_agent(paper_arm_q(1, table_size=2**10, hybrid=True), PREV, alpha=0.4,
                   gamma=0.98, epsilon=0.05)


def test_the_previous_coding_codes_a_k_minus_1_for_every_action():
    q = paper_arm_q(1, table_size=2**12, hybrid=True, previous=True)
    assert q.previous and q.n_active == 32
    q.weights[:] = np.random.default_rng(2).normal(size=q.weights.size)
    i = np.array([0.3, -1.2, 0.5, -0.1, 0.75, -0.5])  # (s, a_{k−1})
    mem, aug = q.memoryless, q.augmented
    prev_feats = mem.features(i[:4], i[4:])
    for a in q.action_grid[[0, 7, 24]]:
        feats = q.features(i, a)
        np.testing.assert_array_equal(feats[:16], prev_feats)  # the memoryless half: a_{k−1}
        np.testing.assert_array_equal(feats[16:], aug.features(i, a))
        # the measured effective action does not enter it
        np.testing.assert_array_equal(q.features(i, a, effective=np.array([0.1, 0.2])), feats)
        assert q.value(i, a) == pytest.approx(mem.value(i[:4], i[4:]) + aug.value(i, a),
                                              abs=1e-12)
    # one memoryless value for every grid action: the scores' differences are the augmented
    # half's, so its greedy action is the augmented half's
    np.testing.assert_allclose(q.grid_values(i), mem.value(i[:4], i[4:]) + aug.grid_values(i),
                               atol=1e-12)
    assert np.argmax(q.grid_values(i)) == np.argmax(aug.grid_values(i))
    # the â coding of the same pair is another one
    old = paper_arm_q(1, table_size=2**12, hybrid=True)
    old.weights[:] = q.weights
    a = q.action_grid[3]
    assert not np.array_equal(old.features(i, a)[:16], prev_feats)
    np.testing.assert_array_equal(old.features(i, a)[:16],
                                  mem.features(i[:4], old.predicted_effective(i, a)))


def test_the_learning_step_codes_a_k_minus_1_and_keeps_the_other_codings():
    assert [coding_of(d, h, p) for d, h, p in ((False, False, False), (True, False, False),
                                               (True, True, False), (True, True, True))] == \
        [CODING_SELECTED, CODING_EFFECTIVE, CODING_HYBRID, CODING_HYBRID_PREVIOUS] == [0, 1, 2, 3]
    agent = _agent(method=PREV)
    q = agent.q
    assert agent._step.coding == CODING_HYBRID_PREVIOUS
    assert _agent()._step.coding == CODING_HYBRID
    i0, i1 = np.array([0.2, 0.1, 0.0, 0.0, 0.75, 0.0]), np.array([0.21, 0.1, 0.1, 0.0, 0.0, 0.5])
    a0, a1 = q.action_grid[7], q.action_grid[12]
    eff0 = TAU * i0[4:] + (1 - TAU) * a0
    eff1 = TAU * a0 + (1 - TAU) * a1
    prev_feats = q.memoryless.features(i0[:4], i0[4:])
    delta = agent.learn(i0, eff0, 1.0, i1, eff1, selected=(a0, a1))
    assert delta == pytest.approx(1.0)
    step = 0.4 / 32
    np.testing.assert_allclose(q.weights[prev_feats], step)  # (s, a_{k−1}) moved by α/32 · δ
    np.testing.assert_allclose(q.weights[q.augmented.features(i0, a0)], step)
    assert np.count_nonzero(q.weights) == 32  # and nothing else: not the tiles of (s, â)
    assert q.value(i0, a0) == pytest.approx(0.4)


# Short runs of every older coding, recorded with the code before the 'previous' coding was
# added (commit f36bff3): (method, τ_d, sum of returns, sum of weights, sum of |weights|).
OLD_CODINGS = [
    ("dSARSA(0.92)", 0.74, 107.0, -585.0306152755086, 1357.5612947920736),
    ("SARSA(0.92)+aug", 0.24, 3541.0, 6809.446396672375, 9813.65143404051),
    ("dSARSA(0.92)+hyb", 0.24, 3642.0, 6311.140779649972, 8715.599404666453),
    ("SARSA(0.92)", 0.5, 2127.0, 3011.6015727119275, 4908.497908108915),
    ("dQ(0.92)", 0.5, 1218.0, 4682.231552046624, 4848.964405934192),
]


@pytest.mark.parametrize("method, tau, returns, w_sum, w_abs", OLD_CODINGS)
def test_the_older_codings_learn_as_before_the_previous_coding(method, tau, returns, w_sum,
                                                               w_abs):
    r, _, q = run_arm(method, delay_steps=tau, n_episodes=30, seed=7, table_size=2**12,
                      episode_seconds=1.0, goal=(1.0, 2.0))
    assert (float(r.sum()), float(q.weights.sum()), float(np.abs(q.weights).sum())) == \
        (returns, w_sum, w_abs)


@pytest.mark.parametrize("method", [HYB, PREV])
def test_the_live_learner_feeds_the_hybrid_and_replays_it_exactly(method):
    def learner(seed):
        return LiveLearner(_agent(seed=seed, method=method),
                           LearnerConfig(h=H, episode_steps=12))

    def env():
        return DelayedTwoLinkArmEnv(delay_steps=TAU, jitter=0.004, episode_seconds=0.6, seed=5)

    live = learner(11)
    _, actions = drive_closed_loop(live, env(), 3)
    replay = learner(999)
    drive_closed_loop(replay, env(), 3, actions)
    assert live.update_count == replay.update_count == 3 * 12
    # its scores predict â at the delay the learner estimated from the echoes
    assert live.agent.q.delay_steps == pytest.approx(live.delay_estimate / H)
    assert live.agent.q.delay_steps == pytest.approx(TAU, abs=0.004 / H)
    np.testing.assert_array_equal(live.agent.q.weights, replay.agent.q.weights)
    assert live.augment is not None and live.augment.m == 1


def test_build_learner_and_learn_from_bag_rebuild_the_hybrid(tmp_path):
    params = {"algorithm": HYB, "table_size": 2**16}
    built = build_learner(load_learner_parameters(overrides=params | {"seed": 1})[0])
    assert isinstance(built.agent, HybridAgent) and isinstance(built.agent.q, HybridTileQ)
    prev = build_learner(load_learner_parameters(overrides=params | {"algorithm": PREV})[0])
    assert prev.agent.method.previous and prev.agent.q.previous
    sim = simulate_stack(tmp_path / "run", 20.0, params=params, seed=13)
    learner, report = learn_from_bag(tmp_path / "run",
                                     load_learner_parameters(overrides=params | {"seed": 13})[0],
                                     tmp_path / "out.ckpt")
    np.testing.assert_array_equal(learner.agent.q.weights, sim.learner.agent.q.weights)
    assert report.updates == sim.learner.agent.updates > 300



def test_train_arm_trains_the_hybrid_and_the_live_learner_resumes_it(tmp_path):
    from delay_rl_ros.core.live.checkpoint import save_checkpoint
    from delay_rl_ros.experiments.delays import DelayDistribution
    from delay_rl_ros.experiments.train import TrainSpec, checkpoint_of, train_run

    params = load_learner_parameters(overrides={"algorithm": HYB, "table_size": 2**14})[0]
    delays = DelayDistribution(TAU * H)
    spec = TrainSpec(params, delays, episodes=200, seed=1, eval_episodes=5)
    result, trained = train_run(spec)
    assert isinstance(trained.agent, HybridAgent) and np.any(trained.agent.q.weights != 0)
    ckpt = tmp_path / "h.ckpt"
    save_checkpoint(ckpt, checkpoint_of(trained, spec, result))
    from delay_rl_ros.analysis.learn_from_bag import resume_learner

    live = build_learner(params)
    resume_learner(live, ckpt)
    rng = np.random.default_rng(0)
    for _ in range(50):
        i = np.concatenate([rng.uniform(-3, 3, 4), live.grid[rng.integers(25)]])
        np.testing.assert_array_equal(trained.agent.q.grid_values(i), live.agent.q.grid_values(i))


def test_grid_features_equal_the_point_features_on_any_grid_order():
    """The grid evaluation (the hybrid's speed: precomputed action coordinates, the first
    action dimension hashed once per run of rows sharing it) gives the point-by-point
    features for any order of the grid's rows."""
    from delay_rl_ros.core.learning.tile_coding import TileCoder, grid_coordinates, grid_features

    rng = np.random.default_rng(3)
    coder = TileCoder([0.3, 0.3, 3.0, 3.0, 1.0, 1.0, 1.0, 1.0], 16, 2**20,
                      [2 * np.pi, 2 * np.pi, 0, 0, 0, 0, 0, 0])
    grid = paper_arm_q(table_size=2**10).action_grid
    out = np.empty((25, 16), dtype=np.int64)
    for order in (np.arange(25), rng.permutation(25)):
        g = grid[order]
        coords = grid_coordinates(g * coder.inv_widths[6:], 6, 16, coder.wrap_tiles)
        for _ in range(20):
            i = np.concatenate([rng.uniform(-4, 4, 4), g[rng.integers(25)]])
            grid_features(coder.scale(np.concatenate([i, g[0]]))[:6], coder.wrap_tiles, coords,
                          16, coder.mask, out)
            for a in range(25):
                np.testing.assert_array_equal(out[a], coder.features(np.concatenate([i, g[a]])))


def test_the_committed_hybrid_runs_recompute_the_published_numbers():
    """docs/RESULTS.md's hybrid tables come from docs/results/hybrid/*.npz (a sample)."""
    import importlib.util
    from pathlib import Path

    from scipy import stats

    path = Path(__file__).resolve().parents[1] / "docs/results/hybrid/hybrid_table.py"
    spec = importlib.util.spec_from_file_location("hybrid_table", path)
    table = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(table)
    hold, absorbing = table.load("hold"), table.load("absorbing")
    assert {b.shape for b in hold.values()} == {(10, 200)}
    assert table.final(hold[HYB]).mean() == pytest.approx(90.0, abs=0.05)
    assert table.auc(hold[table.AUG]).mean() == pytest.approx(382.0, abs=0.05)
    assert table.episodes_to_zero(hold[HYB]) == 2900
    assert table.episodes_to_zero(absorbing[table.AUG]) == 14700
    assert table.final(absorbing[HYB]).mean() == pytest.approx(56.1, abs=0.05)
    p = stats.ttest_ind(table.final(absorbing[HYB]), table.final(absorbing[table.AUG]),
                        equal_var=False).pvalue
    assert p == pytest.approx(0.003, abs=0.0005)
    assert table.holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])


def test_the_redesigned_hybrids_committed_runs_recompute_the_published_numbers():
    """docs/RESULTS.md's tables of the redesigned hybrid (2026-12-24) come from
    docs/results/hybrid/hybrid_2_*.npz (a sample)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "docs/results/hybrid/hybrid_table.py"
    spec = importlib.util.spec_from_file_location("hybrid_table", path)
    table = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(table)
    hold, absorbing = table.load("hold", "hybrid_2"), table.load("absorbing", "hybrid_2")
    assert {b.shape for b in (*hold.values(), *absorbing.values())} == {(20, 400)}
    assert table.final(hold[HYB]).mean() == pytest.approx(1441.5, abs=0.05)
    assert table.final(hold[table.AUG]).mean() == pytest.approx(985.9, abs=0.05)
    assert table.auc(absorbing[table.DS]).mean() == pytest.approx(36.1, abs=0.05)
    assert (table.episodes_to_zero(hold[HYB]), table.episodes_to_zero(hold[table.DS])) == \
        (2900, 2600)
    assert table.episodes_to_zero(absorbing[HYB]) == 8600
    ratio = table.final(absorbing[HYB]).mean() / table.final(absorbing[table.AUG]).mean()
    assert ratio == pytest.approx(1.05, abs=0.005)
    assert table.episodes_to_zero(absorbing[table.DS]) == 5900


def test_the_previous_codings_committed_sweep_recomputes_the_published_numbers():
    """docs/RESULTS.md's "The hybrid's collapse" tables come from the committed per-run files
    (docs/results/hybrid/hybrid_prev_table.py; a sample)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "docs/results/hybrid/hybrid_prev_table.py"
    spec = importlib.util.spec_from_file_location("hybrid_prev_table", path)
    table = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(table)
    rows = {r["tau"]: r for r in table.table()["rows"]}
    new = {tau: r["learners"][PREV] for tau, r in rows.items()}
    assert sorted(new) == [0.0, 0.24, 0.5, 0.74, 1.5]
    assert all(v["runs"] == 20 for v in new.values())  # 1.5: the 20-run cell, not the pilot
    assert all(r["learners"][m]["runs"] == 20 for r in rows.values()
               for m in ("dSARSA(0.92)", "SARSA(0.92)+aug"))  # τ_d 0: seeds 0 and 1
    assert new[0.24]["mean"] == pytest.approx(1858.2, abs=0.05)
    assert new[0.5]["mean"] == pytest.approx(1823.6, abs=0.05)
    at15 = rows[1.5]["against_better"]
    assert at15["better"] == "dSARSA(0.92)"
    assert new[1.5]["mean"] == pytest.approx(-6.2, abs=0.05)
    assert new[1.5]["sd"] == pytest.approx(32.3, abs=0.05)
    assert at15["difference"] == pytest.approx(-31.4, abs=0.05)
    assert at15["ci95"] == pytest.approx([-47.9, -15.0], abs=0.05)
    assert at15["p_worse"] == pytest.approx(0.00026, abs=5e-6)
    assert at15["p_worse_holm"] == pytest.approx(0.0013, abs=5e-5)
    at0 = rows[0.0]["against_better"]
    assert new[0.0]["mean"] == pytest.approx(1853.4, abs=0.05)
    assert new[0.0]["sd"] == pytest.approx(659.8, abs=0.05)
    assert new[0.0]["unlearned_blocks"] == 25
    assert at0["better"] == "SARSA(0.92)+aug"
    assert rows[0.0]["learners"]["SARSA(0.92)+aug"]["mean"] == pytest.approx(949.5, abs=0.05)
    assert at0["difference"] == pytest.approx(903.9, abs=0.05)
    assert at0["p_worse_holm"] == 1.0
    assert new[0.74]["mean"] == pytest.approx(1683.1, abs=0.05)
    assert new[0.24]["unlearned_blocks"] == 0
    assert rows[0.24]["learners"][HYB]["unlearned_blocks"] == 192
    assert rows[0.24]["learners"]["dSARSA(0.92)"]["unlearned_blocks"] == 20
    better = rows[0.74]["against_better"]
    assert better["better"] == "SARSA(0.92)+aug"
    assert better["difference"] == pytest.approx(948.0, abs=0.05)
