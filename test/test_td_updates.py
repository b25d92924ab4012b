"""dSARSA(λ)/dQ(λ) updates against values computed by hand, and dQ(0)'s convergence claim."""

import math

import numpy as np
import pytest

from delay_rl_ros.core.learning.agents import AugmentedState, Method, TDAgent
from delay_rl_ros.core.learning.q_functions import TabularQ


def _chain_agent(method: str, alpha=0.5, gamma=0.9, epsilon=0.0) -> TDAgent:
    """A 3-state, 2-action chain with hand-set Q values."""
    q = TabularQ(3, 2)
    q.table[:] = [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]
    return TDAgent(q, method, alpha=alpha, gamma=gamma, epsilon=epsilon, seed=0)


def test_dsarsa_update_uses_effective_actions_and_traces():
    agent = _chain_agent("dSARSA(0.5)")
    # Step 0: the effective action in s0 was 1 (chosen two steps earlier), next effective is 0.
    d0 = agent.learn(0, 1, reward=-1.0, next_state=1, next_action=0)
    # δ0 = -1 + 0.9·Q(1,0) − Q(0,1) = -1 + 2.7 − 2 = −0.3;  Q(0,1) = 2 + 0.5·(−0.3) = 1.85
    assert d0 == pytest.approx(-0.3)
    assert agent.q.table[0, 1] == pytest.approx(1.85)
    # Step 1: pair (1, 0), successor (2, â=1).  δ1 = -1 + 0.9·6 − 3 = 1.4
    d1 = agent.learn(1, 0, reward=-1.0, next_state=2, next_action=1)
    assert d1 == pytest.approx(1.4)
    assert agent.q.table[1, 0] == pytest.approx(3.0 + 0.5 * 1.4)
    # The earlier pair's trace decayed to γλ = 0.45 before this update.
    assert agent.q.table[0, 1] == pytest.approx(1.85 + 0.5 * 1.4 * 0.45)
    # Untouched pairs stay as they were.
    assert agent.q.table[0, 0] == 1.0 and agent.q.table[2, 1] == 6.0


def test_dq_update_bootstraps_on_the_max():
    agent = _chain_agent("dQ(0)")
    d = agent.learn(0, 0, reward=0.5, next_state=2, next_action=0)
    # δ = 0.5 + 0.9·max(5, 6) − 1 = 4.9
    assert d == pytest.approx(4.9)
    assert agent.q.table[0, 0] == pytest.approx(1.0 + 0.5 * 4.9)
    assert len(agent.traces) == 0  # λ = 0: no trace survives the step


def test_terminal_update_ignores_successor_and_clears_traces():
    agent = _chain_agent("dSARSA(0.8)")
    d = agent.learn(1, 1, reward=-1.0, next_state=2, next_action=1, terminal=True)
    assert d == pytest.approx(-1.0 - 4.0)
    assert len(agent.traces) == 0


def test_watkins_cut_only_for_q_family():
    q_agent = _chain_agent("Q(0.8)")
    q_agent.learn(0, 0, -1.0, 1, 0, next_exploratory=True)
    assert len(q_agent.traces) == 0
    s_agent = _chain_agent("SARSA(0.8)")
    s_agent.learn(0, 0, -1.0, 1, 0, next_exploratory=True)
    assert len(s_agent.traces) == 1


def _random_mdp(rng, n_states=4, n_actions=2):
    p = rng.random((n_states, n_actions, n_states)) + 0.1
    p /= p.sum(axis=2, keepdims=True)
    r = rng.normal(size=(n_states, n_actions))
    return p, r


def _value_iteration(p, r, gamma, tol=1e-12):
    q = np.zeros_like(r)
    while True:
        q_new = r + gamma * p @ q.max(axis=1)
        if np.max(np.abs(q_new - q)) < tol:
            return q_new
        q = q_new


def _learn_with_delay(method: str, p, r, gamma, delay, steps, seed):
    """Uniformly random selection, plant executes a_{k−delay}; learn on â_k or a_k."""
    rng = np.random.default_rng(seed)
    n_states, n_actions = r.shape
    agent = TDAgent(TabularQ(n_states, n_actions), method, alpha=0.02, gamma=gamma,
                    epsilon=1.0, seed=seed)
    chosen = [int(rng.integers(n_actions)) for _ in range(delay)]
    s = 0
    for _ in range(steps):
        chosen.append(int(rng.integers(n_actions)))
        executed = chosen[-1 - delay]
        s_next = int(rng.choice(n_states, p=p[s, executed]))
        updated = executed if agent.method.delay_aware else chosen[-1]
        agent.learn(s, updated, r[s, executed], s_next, None)
        s = s_next
        del chosen[0]
    return agent.q.table.copy()


def test_dq0_with_two_step_delay_converges_to_undelayed_optimum():
    """Sec. III-A: dQ(0) restores the state–action match, so it learns the undelayed Q*."""
    rng = np.random.default_rng(7)
    p, r = _random_mdp(rng)
    gamma = 0.8
    q_star = _value_iteration(p, r, gamma)
    q_dq = _learn_with_delay("dQ(0)", p, r, gamma, delay=2, steps=60_000, seed=3)
    q_q = _learn_with_delay("Q(0)", p, r, gamma, delay=2, steps=60_000, seed=3)
    err_dq = np.max(np.abs(q_dq - q_star))
    err_q = np.max(np.abs(q_q - q_star))
    scale = np.max(np.abs(q_star))
    assert err_dq < 0.05 * scale, (err_dq, q_dq, q_star)
    # Plain Q(0) learns about the wrong (chosen) action and misses Q* by far more.
    assert err_q > 4 * err_dq


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [({"alpha": -0.1}, "alpha"), ({"alpha": 0.0}, "alpha"), ({"gamma": 1.5}, "gamma"),
     ({"epsilon": -0.2}, "epsilon"), ({"method": "dSARSA(1.2)"}, "lambda"),
     ({"method": "dSARSA(-0.1)"}, "method"), ({"method": "TD(0.5)"}, "method"),
     ({"method": "dQ(0.5)+aug"}, "method")])
def test_invalid_parameters_name_the_parameter(kwargs, name):
    args = {"method": "dSARSA(0.8)", "alpha": 0.1, "gamma": 0.9, "epsilon": 0.1} | kwargs
    with pytest.raises(ValueError, match=name):
        TDAgent(TabularQ(3, 2), **args)


def test_method_names_round_trip():
    for name in ["dSARSA(0.8)", "SARSA(0.8)", "dQ(0)", "Q(0.8)", "dQ(0.8)", "SARSA(0.92)+aug"]:
        assert Method.parse(name).name == name
    assert Method.parse("dQ(0)") == Method("Q", True, 0.0)
    assert Method.parse("SARSA(0.92)+aug").augmented


def test_augmented_state_holds_previous_actions_newest_first():
    aug = AugmentedState(delay_steps=1.5, initial_action=[0.0, 0.0])
    assert aug.m == 2
    np.testing.assert_array_equal(aug.state([1.0]), [1.0, 0, 0, 0, 0])
    aug.push([1.0, 2.0])
    aug.push([3.0, 4.0])
    aug.push([5.0, 6.0])
    np.testing.assert_array_equal(aug.state([9.0]), [9.0, 5, 6, 3, 4])
    with pytest.raises(ValueError, match="delay_steps"):
        AugmentedState(-1, [0.0])


def test_checkpoint_round_trip_restores_weights_and_rng():
    a = _chain_agent("dSARSA(0.8)", epsilon=0.5)
    a.learn(0, 1, -1.0, 1, 0)
    saved = a.state_dict()
    picks = [a.select_action(1) for _ in range(20)]
    b = _chain_agent("dSARSA(0.8)", epsilon=0.5)
    b.load_state_dict(saved)
    np.testing.assert_array_equal(b.q.weights, saved["weights"])
    assert [b.select_action(1) for _ in range(20)] == picks
    with pytest.raises(ValueError, match="method"):
        _chain_agent("SARSA(0.8)").load_state_dict(saved)


def test_state_dict_can_copy_the_weights_into_a_given_buffer():
    a = _chain_agent("dSARSA(0.8)")
    a.learn(0, 1, -1.0, 1, 0)
    buffer = np.full_like(a.q.weights, np.nan)
    saved = a.state_dict(weights_out=buffer)
    assert saved["weights"] is buffer
    np.testing.assert_array_equal(buffer, a.q.weights)
    a.learn(1, 0, -1.0, 0, 1)
    assert not np.array_equal(buffer, a.q.weights)  # a snapshot, not a view


def test_background_saver_writes_one_checkpoint_at_a_time(tmp_path):
    from delay_rl_ros.core.live.checkpoint import BackgroundSaver, load_checkpoint

    a = _chain_agent("dSARSA(0.8)")
    saver = BackgroundSaver()
    assert saver.submit(tmp_path / "a.ckpt", a.state_dict())
    saver.wait()
    assert saver.written == 1 and saver.error is None and not saver.busy
    np.testing.assert_array_equal(load_checkpoint(tmp_path / "a.ckpt")["weights"],
                                  a.q.weights)
    # a write that fails is kept for the caller to report; the saver stays usable
    (tmp_path / "dir.ckpt.tmp").mkdir()
    assert saver.submit(tmp_path / "dir.ckpt", a.state_dict())
    saver.wait()
    assert isinstance(saver.error, OSError) and saver.written == 1
    assert saver.submit(tmp_path / "b.ckpt", a.state_dict())
    saver.wait()
    assert saver.error is None and saver.written == 2


def test_background_saver_refuses_a_second_write_while_busy(tmp_path, monkeypatch):
    import threading

    from delay_rl_ros.core.live import checkpoint

    release = threading.Event()
    real_save = checkpoint.save_checkpoint

    def slow_save(path, state):
        release.wait(10)
        real_save(path, state)

    monkeypatch.setattr(checkpoint, "save_checkpoint", slow_save)
    saver = checkpoint.BackgroundSaver()
    state = _chain_agent("dSARSA(0.8)").state_dict()
    assert saver.submit(tmp_path / "a.ckpt", state)
    assert saver.busy and not saver.submit(tmp_path / "b.ckpt", state)
    release.set()
    saver.wait()
    assert (tmp_path / "a.ckpt").exists() and not (tmp_path / "b.ckpt").exists()


def test_sparse_traces_equal_dense_replacing_traces():
    """The ring of sparse traces gives the same weights as dense eq. (3) traces."""
    from delay_rl_ros.core.learning.td import EligibilityTraces, td_lambda_update, trace_capacity

    rng = np.random.default_rng(0)
    n, decay, cutoff, step, gamma = 200, 0.9, 0.01, 0.1, 0.9
    w, w_dense, e = np.zeros(n), np.zeros(n), np.zeros(n)
    traces = EligibilityTraces(n, trace_capacity(3, decay, cutoff))
    for _ in range(3000):
        feats = rng.integers(0, 40, 3)  # repeats inside one step too (hash collisions)
        r, boot, terminal = rng.normal(), rng.normal(), bool(rng.random() < 0.02)
        td_lambda_update(w, traces.index, traces.value, traces.ends, traces.slot_of, feats, r,
                         boot, terminal, gamma, step, decay, cutoff, False)
        delta = (r if terminal else r + gamma * boot) - w_dense[feats].sum()
        e[feats] = 1.0
        w_dense += step * delta * e
        e *= decay
        e[e < cutoff] = 0.0
        if terminal:
            e[:] = 0.0
    np.testing.assert_allclose(w, w_dense, rtol=0, atol=1e-12)
    live = traces.as_dict()
    assert set(live) == set(np.flatnonzero(e).tolist())
    assert len(traces) <= traces.index.size


def test_one_module_makes_the_updates():
    """Issue 27: the learning step is written once. Only ``learning/learning_step.py`` calls the TD
    update kernel; a second copy of the step (a jitted loop or an agent calling
    ``td_lambda_update`` itself) fails here."""
    import ast
    from pathlib import Path

    import delay_rl_ros

    root = Path(delay_rl_ros.__file__).parent
    callers = set()
    for path in root.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call):
                f = node.func
                name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
                if name == "td_lambda_update":
                    callers.add(path.relative_to(root).as_posix())
    assert callers == {"core/learning/learning_step.py"}


@pytest.mark.parametrize("n", [1, 3, 7])
def test_the_learning_step_for_any_number_of_joints(n):
    """Issue 27: the one learning step takes an n-joint arm's pair. Through the Python agent
    (the kernel called from Python) one dSARSA update is eq. (8) by hand: the features are the
    Q function's own, δ = r + γ·Q(s', â') − Q(s, â), every active weight moves α/16·δ."""
    from delay_rl_ros.core.arm.arm_description import ArmDescription

    desc = ArmDescription(joints=tuple(f"j{i}" for i in range(n)), torque_limits=(1.0,) * n,
                          torque_steps=3, goal_pose=(0.0,) * n,
                          position_ranges=((-math.pi, math.pi),) * n,
                          velocity_limits=(2 * math.pi,) * n, continuous=(True,) * n,
                          start_low=(-math.pi,) * n, start_high=(math.pi,) * n)
    q = desc.q_function(table_size=2**16)
    assert q.n_actions == 3**n
    agent = TDAgent(q, "dSARSA(0.5)", alpha=0.4, gamma=0.9, epsilon=0.0, seed=0)
    rng = np.random.default_rng(n)
    q.weights[:] = rng.normal(size=q.weights.size)
    s, s2 = rng.uniform(-3, 3, 2 * n), rng.uniform(-3, 3, 2 * n)
    a, a2 = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
    f, f2 = q.features(s, a), q.features(s2, a2)
    before = q.weights.copy()
    expected = -1.0 + 0.9 * before[f2].sum() - before[f].sum()
    delta = agent.learn(s, a, -1.0, s2, a2)
    assert delta == pytest.approx(expected, rel=1e-12)
    moved = np.flatnonzero(q.weights != before)
    assert set(moved) == set(f)
    np.testing.assert_allclose(q.weights[f] - before[f], 0.4 / 16 * expected, rtol=1e-12)
