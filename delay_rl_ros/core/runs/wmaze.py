"""A whole W-maze learning run with periodic greedy evaluation (paper Sec. IV-A), jitted.

Per step k the agent selects ``a_k`` ε-greedily at ``s_k``; the plant executes
``x_k = a_{max(k−τ, 0)}`` (eq. 7). SARSA/Q update the pair ``(s_k, a_k)``, dSARSA/dQ the pair
``(s_k, x_k)`` (eq. 8). Every ``eval_every`` learning steps the greedy policy runs, with the same
delay, from each start cell for at most ``eval_max_steps`` steps; the performance is the sum of
the trial times (lower is better), as in Fig. 3 and 4.
"""

from __future__ import annotations

import numba
import numpy as np

from delay_rl_ros.core.envs.wmaze import GridMaze, maze_step
from delay_rl_ros.core.learning.agents import Method
from delay_rl_ros.core.learning.learning_step import table_step
from delay_rl_ros.core.learning.td import (
    argmax_random_ties,
    clear_traces,
    epsilon_greedy,
    trace_capacity,
)

N_ACTIONS = 4


@numba.njit(cache=True)
def _greedy_trials(weights, next_cell, goal_mask, start_cells, delay, max_steps) -> int:
    """Sum over start cells of the steps the delayed greedy policy needs (capped)."""
    total = 0
    history = np.zeros(delay + 1, dtype=np.int64)
    for i in range(start_cells.shape[0]):
        cell = start_cells[i]
        steps = 0
        while steps < max_steps:
            row = weights[cell * N_ACTIONS:(cell + 1) * N_ACTIONS]
            a = argmax_random_ties(row, np.random.random())
            if steps == 0:
                history[:] = a  # before a_0 existed, the plant runs a_0 (eq. 7, k < τ)
            history[1:] = history[:-1].copy()
            history[0] = a
            cell, _, done = maze_step(next_cell, goal_mask, cell, history[delay])
            steps += 1
            if done:
                break
        total += steps
    return total


@numba.njit(cache=True)
def wmaze_run(next_cell, goal_mask, start_cells, off_policy, delay_aware, lam, alpha, gamma,
              epsilon, delay, n_steps, eval_every, eval_max_steps, trace_cap, seed):
    """Learn for ``n_steps`` steps; returns (eval_steps, eval_performance, weights, diverged).

    Long because it is one compiled loop on purpose (learning, the periodic greedy evaluation
    and the divergence check in one jitted function): a run never leaves machine code and its
    order of random draws stays the one the fingerprint tests pin.
    """
    np.random.seed(seed)
    n_cells = next_cell.shape[0]
    weights = np.zeros(n_cells * N_ACTIONS)
    index = np.full(trace_cap, -1, dtype=np.int64)
    value = np.zeros(trace_cap)
    count = np.zeros(2, dtype=np.int64)  # trace ring [head, tail]
    slot_of = np.full(n_cells * N_ACTIONS, -1, dtype=np.int32)
    feat = np.zeros(1, dtype=np.int64)
    no_values = np.zeros(0)
    history = np.zeros(delay + 1, dtype=np.int64)  # history[i] = a_{k−i}
    n_evals = n_steps // eval_every
    eval_steps = np.zeros(n_evals, dtype=np.int64)
    eval_perf = np.zeros(n_evals, dtype=np.int64)
    decay = gamma * lam
    diverged = False

    k_total = 0
    e = 0
    while k_total < n_steps and not diverged:
        clear_traces(index, count, slot_of)
        cell = start_cells[int(np.random.random() * start_cells.shape[0])]
        a, _ = epsilon_greedy(weights[cell * N_ACTIONS:(cell + 1) * N_ACTIONS], epsilon,
                              np.random.random(), np.random.random())
        history[:] = a
        while k_total < n_steps:
            executed = history[delay]
            updated = executed if delay_aware else history[0]
            next_c, reward, done = maze_step(next_cell, goal_mask, cell, executed)
            feat[0] = cell * N_ACTIONS + updated
            k_total += 1
            if done:
                table_step(off_policy, weights, index, value, count, slot_of, feat, reward,
                           True, False, 0, no_values, gamma, alpha, decay, 0.01)
            else:
                row = weights[next_c * N_ACTIONS:(next_c + 1) * N_ACTIONS]
                a, explored = epsilon_greedy(row, epsilon, np.random.random(), np.random.random())
                history[1:] = history[:-1].copy()
                history[0] = a
                next_updated = history[delay] if delay_aware else a
                table_step(off_policy, weights, index, value, count, slot_of, feat, reward,
                           False, off_policy and explored, next_c * N_ACTIONS + next_updated,
                           row, gamma, alpha, decay, 0.01)
            if not np.isfinite(weights[feat[0]]) or abs(weights[feat[0]]) > 1e12:
                diverged = True
                break
            if k_total % eval_every == 0 and e < n_evals:
                eval_steps[e] = k_total
                eval_perf[e] = _greedy_trials(weights, next_cell, goal_mask, start_cells, delay,
                                              eval_max_steps)
                e += 1
            if done:
                break
            cell = next_c
    if diverged:  # Q-values went to infinity: every later evaluation times out everywhere
        worst = start_cells.shape[0] * eval_max_steps
        while e < n_evals:
            eval_steps[e] = (e + 1) * eval_every
            eval_perf[e] = worst
            e += 1
    return eval_steps, eval_perf, weights, diverged


def run_wmaze(maze: GridMaze, method: Method | str, alpha: float, *, delay: int = 2,
              gamma: float = 1.0, epsilon: float = 0.1, n_steps: int = 1_000_000,
              eval_every: int = 10_000, eval_max_steps: int = 300, seed: int = 0):
    """One run of the paper's W-maze protocol; see module docstring. Returns
    ``(eval_steps, performance, weights, diverged)``."""
    m = Method.parse(method) if isinstance(method, str) else method
    if m.augmented:
        raise ValueError("method: the W-maze runner has no augmented-state variant")
    if not alpha > 0:
        raise ValueError(f"alpha must be > 0, got {alpha}")
    if int(delay) != delay or delay < 0:
        raise ValueError(f"delay must be an integer >= 0 for the W-maze, got {delay}")
    if eval_every < 1 or n_steps < eval_every:
        raise ValueError(f"eval_every must be in [1, n_steps], got {eval_every}")
    cap = trace_capacity(1, gamma * m.lam, 0.01, limit=maze.n_cells * N_ACTIONS)
    return wmaze_run(np.ascontiguousarray(maze.next_cell), np.ascontiguousarray(maze.goal_mask),
                     np.ascontiguousarray(maze.start_cells), m.off_policy, m.delay_aware,
                     m.lam, float(alpha), float(gamma), float(epsilon), int(delay),
                     int(n_steps), int(eval_every), int(eval_max_steps), cap, int(seed))
