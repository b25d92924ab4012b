"""The jitted loop of the two-link-arm learning runs (paper Sec. IV-B): environment + tile-coded
agent, ``arm_run``; ``core.runs.arm.run_arm`` prepares its arguments and packs its results.

``arm_run`` is the whole learning run as one jitted loop (so a run never leaves machine code),
and the small ``@njit`` helpers above it are only its parts; the dynamics, TD update and tile
coding it calls are their own modules.

Timing per step k (``t_k = k·h``): the agent selects ``a_k`` at ``s_k``; the command takes effect
at ``t_k + d_k`` with ``d_k = max(0, T_d + U(−J, J))`` (``J = 0``: constant delay); the plant
applies whichever command arrived last (``two_link_arm`` docstring) and integrates
``[t_k, t_{k+1})`` piecewise at the effect instants. The effective action ``â_k`` is either the
exact time-weighted mean of the torques applied during the step (``measured``, what the sim's
echoes give the live learner) or eq. (9) generalised to ``τ = n + f`` with the nominal τ
(``constant``); without jitter both are the same.

With ``delay_samples`` (a measured empirical distribution, e.g. a live loop's echoed delays)
every command's ``d_k`` is drawn uniformly from those samples instead (``T_d`` is then their
median: the nominal τ of ``constant``).

Step k's update needs ``â_{k+1}``, which is known once ``a_{k+1}`` is issued (commands issued
later cannot act before ``t_{k+2}``), so the loop is: simulate step k, select ``a_{k+1}``, compute
step k+1's segments, update step k (eq. 8 with replacing traces), as the live learner's pending
queue does.

Episodes end by time limit: the last update bootstraps from the state at the limit (a time
limit is not a terminal state of the task). Under the ``absorbing`` goal protocol
(``two_link_arm.GOAL_PROTOCOLS``) a step that ends in the goal region also ends the episode, as a
terminal update without bootstrap.

Every update is ``learning_step.learning_step`` (the kernel of the Python agents too), with the
method's pair coding (``learning_step.coding_of``). The hybrid (``dSARSA(λ)+hyb``,
``agents.HybridAgent``) runs in the same loop: its pair has the augmented coding's features of
``(i, a)`` and the memoryless coding's of ``(s, â)`` (32 in all), its scores predict ``â`` of
each grid action at the nominal τ, its update uses the measured ``â``. ``dSARSA(λ)+hyb-prev``
(``previous``) codes ``(s, a_{k−1})`` in the memoryless half instead: one value per step,
added to every grid action's score.

``count_tiles`` keeps the set of distinct tiles the updates touched (``tile_coding`` census), so
a run can report how many weights it used and how many of its tiles share one.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from delay_rl_ros.core.envs.two_link_arm import (
    arm_goal_step,
    arm_integrate_piecewise,
)
from delay_rl_ros.core.learning.learning_step import (
    coding_of,
    learning_step,
    pair_features,
)
from delay_rl_ros.core.learning.q_functions import (
    predicted_effective_grid,
    tile_q_action_values,
    tile_q_features,
    tile_q_grid_values,
)
from delay_rl_ros.core.learning.td import clear_traces, epsilon_greedy, q_value
from delay_rl_ros.core.learning.tile_coding import (
    TILE_ID_MASK,
    census_add,
    census_new,
)
from delay_rl_ros.core.timing.effective_action import constant_delay_effective_action

EFFECTIVE_MEASURED = 0
EFFECTIVE_CONSTANT = 1
_NO_TORQUE = np.zeros(0)  # empty: zero torque in force before an episode's first command
TWO_PI = 2.0 * math.pi


@numba.njit(cache=True)
def _step_segments(t0, h, pend_time, pend_torque, pend_n, current, seg_t, seg_d):
    """Segments of ``[t0, t0+h)`` from the pending commands; consumes those that take effect.

    ``current`` (n joints) is the torque active at ``t0`` and becomes the one active at
    ``t0 + h``. Returns the number of segments written to ``seg_t`` (m×n) / ``seg_d`` (m,) and
    the new number of pending commands. Any number of joints (the columns of ``pend_torque``).
    """
    nj = current.shape[0]
    t1 = t0 + h
    m = 0
    start = t0
    while True:
        # next pending command to take effect before t1 (ties: the one issued later wins)
        best = -1
        for i in range(pend_n):
            if pend_time[i] < t1 and (best < 0 or pend_time[i] <= pend_time[best]):
                best = i
        end = t1 if best < 0 else max(start, pend_time[best])
        if end > start:
            for j in range(nj):
                seg_t[m, j] = current[j]
            seg_d[m] = end - start
            m += 1
            start = end
        if best < 0:
            break
        for j in range(nj):
            current[j] = pend_torque[best, j]
        pend_n -= 1  # remove by moving the last pending entry into its place
        pend_time[best] = pend_time[pend_n]
        for j in range(nj):
            pend_torque[best, j] = pend_torque[pend_n, j]
    return m, pend_n


@numba.njit(cache=True)
def _effective(mode, seg_t, seg_d, m, h, hist, k, n, f, out):
    """â_k: the time-weighted mean of the segments (``measured``), or eq. (9) at the nominal
    τ = n + f (zero torque before the episode's first command); any number of joints."""
    if mode == EFFECTIVE_MEASURED:
        nj = out.shape[0]
        for j in range(nj):
            out[j] = 0.0
        for i in range(m):
            for j in range(nj):
                out[j] += seg_t[i, j] * seg_d[i] / h
    else:
        constant_delay_effective_action(hist, k, n, f, _NO_TORQUE, out)


@numba.njit(cache=True)
def _observe(x, hist, k, aug_m, out):
    """Learner state: x, then (augmented) the previous aug_m selected torques, newest first."""
    out[:4] = x
    L = hist.shape[0]
    for i in range(aug_m):
        j = k - 1 - i
        out[4 + 2 * i] = hist[j % L, 0] if j >= 0 else 0.0
        out[5 + 2 * i] = hist[j % L, 1] if j >= 0 else 0.0


@numba.njit(cache=True)
def _tile_ids(state, action, inv_widths, periods, wrap_tiles, n_tilings, point_buf, out):
    """Identities (63-bit hashes) of the tiles of (state, action): ``& mask`` = the features."""
    tile_q_features(state, action, inv_widths, periods, wrap_tiles, n_tilings, TILE_ID_MASK,
                    point_buf, out)


@numba.njit(cache=True)
def grid_row(grid, a, out):
    """Grid action ``a`` copied into ``out`` (a writable buffer; the grid may be read-only)."""
    for j in range(out.shape[0]):
        out[j] = grid[a, j]
    return out


@numba.njit(cache=True)
def _draw_delay(delay, jitter, delay_samples):
    """One command's delay: a draw from ``delay_samples`` (the measured distribution) when it
    has any, else ``delay`` ± U(−jitter, jitter) clipped at 0, else ``delay``."""
    if delay_samples.shape[0] > 0:
        return delay_samples[np.random.randint(0, delay_samples.shape[0])]
    if jitter > 0:
        return max(0.0, delay + jitter * (2.0 * np.random.random() - 1.0))
    return delay


@numba.njit(cache=True)
def _add_effective_scores(weights, obs, grid, n_nom, f_nom, m_coding, n_tilings, mask,
                          state_buf_m, coords_m, feat_m, predicted, values_m, values):
    """Hybrid: ``values`` (Q_r(i, a) per grid action) += Q_m(s, ē(i, a)), ē predicted at the
    nominal τ = n_nom + f_nom (``q_functions.predicted_effective_grid``)."""
    rows = grid.shape[0] if predicted_effective_grid(obs[4:], grid, n_nom, f_nom,
                                                     predicted) else 1
    tile_q_action_values(weights, obs[:4], predicted, rows, m_coding[0], m_coding[1],
                         m_coding[2], n_tilings, mask, state_buf_m, coords_m, feat_m, values_m)
    for a in range(values.shape[0]):
        values[a] += values_m[a]


@numba.njit(cache=True)
def _add_previous_scores(weights, obs, m_coding, n_tilings, mask, point_buf_m, feat_prev,
                         values):
    """Hybrid, ``previous``: ``values`` += Q_m(s, a_{k−1}), one value for every grid action."""
    tile_q_features(obs[:4], obs[4:6], m_coding[0], m_coding[1], m_coding[2], n_tilings, mask,
                    point_buf_m, feat_prev)
    base = q_value(weights, feat_prev)
    for a in range(values.shape[0]):
        values[a] += base


@numba.njit(cache=True)
def arm_run(p, h, max_substep, episode_steps, n_episodes, start_states, delay, jitter,
            effective_mode, off_policy, delay_aware, aug_m, lam, alpha, gamma, epsilon,
            inv_widths, periods, wrap_tiles, grid, grid_coords, n_tilings, mask, weights,
            trace_cap, seed, goal_angle, goal_velocity, delay_samples, delay_trace, absorbing,
            count_tiles, trace, hybrid, m_coding, previous):
    """Learn for ``n_episodes`` episodes; returns (per-episode returns, mean measured delay,
    per-episode steps, tile census table, distinct tiles).

    ``start_states`` is (n_episodes, 4); ``weights`` is updated in place. ``delay_samples``
    (seconds; empty: ``delay`` ± ``jitter``) is the empirical distribution each command's delay
    is drawn from; ``delay_trace`` receives the first ``len(delay_trace)`` delays drawn.
    ``absorbing``: the goal region ends an episode as terminal. ``count_tiles``: fill the
    census (else it stays empty). ``trace`` (rows × 9, may have 0 rows): the first steps as
    ``episode, k, action index, x_{k+1} (4), r_{k+1}, terminal``. ``hybrid``: the weights
    also hold the memoryless coding ``m_coding`` = (inv_widths, periods, wrap tiles) of
    ``(s, â)``, and the other coding arguments are the augmented one's (module docstring);
    ``previous``: the memoryless coding is of ``(s, a_{k−1})``.

    Long because it is one compiled loop on purpose: a run never leaves machine code, and
    its order of random draws and of summation is what makes the results bit for bit those
    of ``plant_arm`` and the fingerprint tests; splitting it would cost calls per step.
    """
    np.random.seed(seed)
    code = (inv_widths, periods, wrap_tiles)
    n_actions = grid.shape[0]
    state_dims = 4 + 2 * aug_m
    index = np.full(trace_cap, -1, dtype=np.int64)
    value = np.zeros(trace_cap)
    count = np.zeros(2, dtype=np.int64)  # trace ring [head, tail]
    slot_of = np.full(weights.shape[0], -1, dtype=np.int32)
    step_size = alpha / (2 * n_tilings if hybrid else n_tilings)
    decay = gamma * lam
    n_samples = delay_samples.shape[0]
    longest = delay + jitter
    for i in range(n_samples):
        longest = max(longest, delay_samples[i])
    n_hold = int(math.ceil(longest / h)) + 3
    hist = np.zeros((n_hold + 2, 2))
    pend_time = np.zeros(n_hold + 2)
    pend_torque = np.zeros((n_hold + 2, 2))
    seg_t = np.zeros((n_hold + 4, 2))
    seg_d = np.zeros(n_hold + 4)
    current = np.zeros(2)
    obs = np.zeros(state_dims)
    obs_next = np.zeros(state_dims)
    point_buf = np.zeros(state_dims + 2)
    state_buf = np.zeros(state_dims)
    grid_feat = np.zeros((n_actions, n_tilings), dtype=np.int64)
    values = np.zeros(n_actions)
    n_active = 2 * n_tilings if hybrid else n_tilings
    feat = np.zeros(n_active, dtype=np.int64)  # the pair the next update is about
    feat_next = np.zeros(n_active, dtype=np.int64)
    coding = coding_of(delay_aware, hybrid, previous)
    n_mem = 4  # the hybrid's memoryless state: the arm's x
    a_eff = np.zeros(2)
    a_eff_next = np.zeros(2)
    returns = np.zeros(n_episodes)
    lengths = np.zeros(n_episodes, dtype=np.int64)
    keys = np.zeros(n_tilings, dtype=np.int64)
    act = np.zeros(2)
    # the hybrid: the grid's predicted effective actions
    feat_m = np.zeros((n_actions, n_tilings), dtype=np.int64)
    coords_m = np.zeros((n_tilings, n_actions, 2), dtype=np.int64)
    state_buf_m = np.zeros(4)
    predicted = np.zeros((n_actions, 2))
    values_m = np.zeros(n_actions)
    point_buf_m = np.zeros(6)
    keys_r = np.zeros(n_tilings, dtype=np.int64)
    feat_prev = np.zeros(n_tilings, dtype=np.int64)
    census = census_new(1 << 16 if count_tiles else 1)
    n_tiles = 0
    trace_row = 0
    n_frac, f_frac = 0, 0.0  # the nominal τ of eq. (9): ``constant`` and the hybrid's scores
    n_nom = int(math.floor(delay / h + 1e-9))
    f_nom = delay / h - n_nom
    if f_nom < 1e-9:
        f_nom = 0.0
    if effective_mode == EFFECTIVE_CONSTANT:
        n_frac, f_frac = n_nom, f_nom
    delay_sum = 0.0
    delay_count = 0

    for ep in range(n_episodes):
        clear_traces(index, count, slot_of)
        x = start_states[ep].copy()
        current[:] = 0.0
        pend_n = 0
        total = 0.0
        # step 0: select, issue, segments, effective action, features of the updated pair
        _observe(x, hist, 0, aug_m, obs)
        tile_q_grid_values(weights, obs, inv_widths, periods, wrap_tiles, grid_coords, n_tilings,
                           mask, state_buf, grid_feat, values)
        if hybrid and previous:
            _add_previous_scores(weights, obs, m_coding, n_tilings, mask, point_buf_m,
                                 feat_prev, values)
        elif hybrid:
            _add_effective_scores(weights, obs, grid, n_nom, f_nom, m_coding, n_tilings, mask,
                                  state_buf_m, coords_m, feat_m, predicted, values_m, values)
        a, _ = epsilon_greedy(values, epsilon, np.random.random(), np.random.random())
        hist[0, 0] = grid[a, 0]
        hist[0, 1] = grid[a, 1]
        d = _draw_delay(delay, jitter, delay_samples)
        pend_time[0] = d
        pend_torque[0, 0] = grid[a, 0]
        pend_torque[0, 1] = grid[a, 1]
        pend_n = 1
        if delay_count < delay_trace.shape[0]:
            delay_trace[delay_count] = d
        delay_sum += d
        delay_count += 1
        m, pend_n = _step_segments(0.0, h, pend_time, pend_torque, pend_n, current, seg_t, seg_d)
        if delay_aware or hybrid:
            _effective(effective_mode, seg_t, seg_d, m, h, hist, 0, n_frac, f_frac, a_eff)
        pair_features(coding, obs, grid_row(grid, a, act), a_eff, grid_feat[a], code, m_coding,
                      n_mem, n_tilings, mask, point_buf, point_buf_m, feat)
        if count_tiles and hybrid:
            _tile_ids(obs[:4], obs[4:6] if previous else a_eff, m_coding[0], m_coding[1],
                      m_coding[2], n_tilings, point_buf_m, keys)
            _tile_ids(obs, grid_row(grid, a, act), inv_widths, periods, wrap_tiles, n_tilings,
                      point_buf, keys_r)
        elif count_tiles:
            _tile_ids(obs, a_eff if delay_aware else grid_row(grid, a, act), inv_widths, periods,
                      wrap_tiles, n_tilings, point_buf, keys)
        for k in range(episode_steps):
            x = arm_integrate_piecewise(x, seg_t[:m], seg_d[:m], max_substep, p)
            r, terminal = arm_goal_step(x, absorbing, goal_angle, goal_velocity)
            total += r
            lengths[ep] = k + 1
            if trace_row < trace.shape[0]:
                trace[trace_row, 0] = ep
                trace[trace_row, 1] = k
                trace[trace_row, 2] = a
                trace[trace_row, 3:7] = x
                trace[trace_row, 7] = r
                trace[trace_row, 8] = terminal
                trace_row += 1
            if count_tiles:
                census, n_tiles = census_add(census, n_tiles, keys)
                if hybrid:
                    census, n_tiles = census_add(census, n_tiles, keys_r)
            if terminal:  # absorbing goal: no bootstrap, traces cleared, episode over
                learning_step(coding, off_policy, weights, index, value, count, slot_of, feat,
                              feat_next, r, True, True, obs, act, a_eff, grid_feat[a], values,
                              code, m_coding, n_mem, n_tilings, mask, point_buf, point_buf_m,
                              gamma, step_size, decay, 0.01)
                break
            # select a_{k+1} at s_{k+1} and issue it
            _observe(x, hist, k + 1, aug_m, obs_next)
            tile_q_grid_values(weights, obs_next, inv_widths, periods, wrap_tiles, grid_coords,
                               n_tilings, mask, state_buf, grid_feat, values)
            if hybrid and previous:
                _add_previous_scores(weights, obs_next, m_coding, n_tilings, mask,
                                     point_buf_m, feat_prev, values)
            elif hybrid:
                _add_effective_scores(weights, obs_next, grid, n_nom, f_nom, m_coding,
                                      n_tilings, mask, state_buf_m, coords_m, feat_m,
                                      predicted, values_m, values)
            a, explored = epsilon_greedy(values, epsilon, np.random.random(), np.random.random())
            L = hist.shape[0]
            hist[(k + 1) % L, 0] = grid[a, 0]
            hist[(k + 1) % L, 1] = grid[a, 1]
            t_next = (k + 1) * h
            d = _draw_delay(delay, jitter, delay_samples)
            pend_time[pend_n] = t_next + d
            pend_torque[pend_n, 0] = grid[a, 0]
            pend_torque[pend_n, 1] = grid[a, 1]
            pend_n += 1
            if delay_count < delay_trace.shape[0]:
                delay_trace[delay_count] = d
            delay_sum += d
            delay_count += 1
            m, pend_n = _step_segments(t_next, h, pend_time, pend_torque, pend_n, current,
                                       seg_t, seg_d)
            # update step k; its successor's pair is the one step k+1 updates
            if delay_aware or hybrid:  # â_{k+1}, measured (the hybrid's bootstrap too)
                _effective(effective_mode, seg_t, seg_d, m, h, hist, k + 1, n_frac, f_frac,
                           a_eff_next)
            learning_step(coding, off_policy, weights, index, value, count, slot_of, feat,
                          feat_next, r, False, (off_policy and explored) or k == episode_steps - 1,
                          obs_next, grid_row(grid, a, act), a_eff_next, grid_feat[a], values,
                          code, m_coding, n_mem, n_tilings, mask, point_buf, point_buf_m, gamma,
                          step_size, decay, 0.01)
            if count_tiles and hybrid:
                _tile_ids(obs_next[:4], obs_next[4:6] if previous else a_eff_next,
                          m_coding[0], m_coding[1], m_coding[2], n_tilings, point_buf_m, keys)
                _tile_ids(obs_next, grid_row(grid, a, act), inv_widths, periods, wrap_tiles,
                          n_tilings, point_buf, keys_r)
            elif count_tiles:
                _tile_ids(obs_next, a_eff_next if delay_aware else grid_row(grid, a, act),
                          inv_widths, periods, wrap_tiles, n_tilings, point_buf, keys)
        returns[ep] = total
    return returns, delay_sum / max(delay_count, 1), lengths, census, n_tiles
