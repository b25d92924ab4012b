"""Whole two-link-arm learning runs (paper Sec. IV-B), jitted: environment + tile-coded agent.

Long because ``arm_run`` is the whole learning run as one jitted loop (so a run never leaves
machine code), and the small ``@njit`` helpers above it and ``run_arm``'s Python set-up and result
packing are only its parts; the dynamics, TD update and tile coding it calls are their own modules.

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
    DEFAULT_EPISODE_SECONDS,
    DEFAULT_H,
    DEFAULT_MAX_SUBSTEP,
    GOAL_ANGLE,
    GOAL_VELOCITY,
    PAPER_DELAY_STEPS,
    ArmParameters,
    arm_goal_step,
    arm_integrate_piecewise,
    is_absorbing,
    torque_grid,
)
from delay_rl_ros.core.learning.agents import Method
from delay_rl_ros.core.learning.learning_step import (
    coding_of,
    learning_step,
    pair_features,
)
from delay_rl_ros.core.learning.q_functions import (
    HybridTileQ,
    TileCodedQ,
    predicted_effective_grid,
    tile_q_action_values,
    tile_q_features,
    tile_q_grid_values,
)
from delay_rl_ros.core.learning.td import clear_traces, epsilon_greedy, q_value, trace_capacity
from delay_rl_ros.core.learning.tile_coding import (
    TILE_ID_MASK,
    census_add,
    census_new,
    census_stats,
)
from delay_rl_ros.core.timing.effective_action import constant_delay_effective_action, split_delay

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


#: State tile widths (φ1, φ2, φ̇1, φ̇2): ``pi`` is the group's later code (the default, it
#: reproduces Fig. 6), ``paper`` the paper's text (docs/RESULTS.md compares both).
STATE_WIDTHS = {"pi": (math.pi / 10, math.pi / 10, math.pi, math.pi),
                "paper": (1 / 12, 1 / 12, 1 / 6, 1 / 6)}


def paper_arm_q(aug_m: int = 0, state_widths=(math.pi / 10, math.pi / 10, math.pi, math.pi),
                n_tilings: int = 16, table_size: int = 2**22,
                action_grid: np.ndarray | None = None,
                hybrid: bool = False,
                delay_steps: float = PAPER_DELAY_STEPS,
                previous: bool = False) -> TileCodedQ | HybridTileQ:
    """The paper's tile coding (Sec. IV-B): 16 tilings, 1 Nm action tiles, 5×5 torque grid.

    State tile widths default to π/10 rad and π rad/s (the group's later code); the paper's text
    reads 1/12 rad and 1/6 rad/s — ``docs/RESULTS.md`` compares both. Angles wrap at 2π.
    Augmented-state SARSA adds 1 Nm tiles for each previous torque. ``action_grid`` replaces
    the paper's 5×5 grid over ±1.5 Nm × ±1 Nm (another arm's torque range). ``hybrid``: the
    hybrid's ``HybridTileQ``, the memoryless coding plus the ``aug_m`` one (>= 1) in one table,
    predicting effective actions at ``delay_steps`` (``previous``: the memoryless coding is of
    ``(s, a_{k−1})``, ``dSARSA(λ)+hyb-prev``).
    """
    if hybrid:
        if aug_m < 1:
            raise ValueError(f"the hybrid needs >= 1 previous action in its state, got {aug_m}")
        return HybridTileQ(paper_arm_q(0, state_widths, n_tilings, table_size, action_grid),
                           paper_arm_q(aug_m, state_widths, n_tilings, table_size, action_grid),
                           delay_steps, previous)
    widths = list(state_widths) + [1.0, 1.0] * aug_m
    periods = [TWO_PI, TWO_PI, 0.0, 0.0] + [0.0, 0.0] * aug_m
    grid = torque_grid() if action_grid is None else action_grid
    return TileCodedQ(widths, [1.0, 1.0], grid, n_tilings, table_size, periods)


def random_start_states(n: int, rng: np.random.Generator) -> np.ndarray:
    """Angles uniform in [−π, π), velocities zero (the env's convention)."""
    x = np.zeros((n, 4))
    x[:, :2] = rng.uniform(-math.pi, math.pi, size=(n, 2))
    return x


def checked_run_arguments(effective: str, delay_steps: float, jitter: float,
                          n_episodes: int) -> tuple[int, float]:
    """The arguments every arm run checks alike (ValueError if off); returns
    ``split_delay(delay_steps)``."""
    if effective not in ("measured", "constant"):
        raise ValueError(f"effective must be 'measured' or 'constant', got {effective!r}")
    n, f = split_delay(delay_steps)
    if not jitter >= 0:
        raise ValueError(f"jitter must be >= 0, got {jitter}")
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    return n, f


def delay_sample_array(delay_samples) -> np.ndarray:
    """``delay_samples`` (seconds, None: none) as the contiguous float64 array a run draws
    from; ValueError unless finite and >= 0."""
    samples = np.zeros(0) if delay_samples is None else np.ascontiguousarray(
        delay_samples, dtype=np.float64).ravel()
    if samples.size and not (np.all(np.isfinite(samples)) and samples.min() >= 0):
        raise ValueError("delay_samples must be finite and >= 0")
    return samples


def run_arm(method: Method | str, *, delay_steps: float = 0.0, jitter: float = 0.0,
            effective: str = "measured", n_episodes: int = 1000,
            episode_seconds: float = DEFAULT_EPISODE_SECONDS, alpha: float = 0.4,
            gamma: float = 0.98, epsilon: float = 0.05, h: float = DEFAULT_H,
            state_widths=(math.pi / 10, math.pi / 10, math.pi, math.pi),
            table_size: int = 2**22, params: ArmParameters | None = None, seed: int = 0,
            q: TileCodedQ | None = None, start_states: np.ndarray | None = None,
            goal: tuple[float, float] = (GOAL_ANGLE, GOAL_VELOCITY),
            delay_samples: np.ndarray | None = None, aug_m: int | None = None,
            learn: bool = True, delay_trace: np.ndarray | None = None,
            goal_protocol: str = "hold", info: dict | None = None, count_tiles: bool = False,
            trace_steps: int = 0):
    """One run of the paper's arm protocol (λ from the method name); returns
    ``(episode_returns, mean_command_delay_seconds, q)``.

    ``start_states`` (n_episodes × 4) replaces the random starts; ``goal`` is eq. (14)'s region
    (|φ| bound, |φ̇| bound); ``goal_protocol`` ``hold`` or ``absorbing`` (module docstring).
    ``delay_samples`` (seconds, finite, >= 0) replaces the constant delay ± jitter by draws
    from that empirical distribution; ``delay_steps`` is then the nominal τ (its median / h) of
    ``effective='constant'`` and of the augmented state's length. ``aug_m`` fixes the augmented
    state's length (the live learner's ``augment_steps``). ``learn=False`` runs the greedy
    policy (ε = 0, α = 0: ``q`` is left unchanged). ``delay_trace`` (float64) is filled with the
    first delays drawn (commands in order). ``info`` (a dict) receives ``steps``
    (agent+environment steps done), ``episode_steps`` (per episode), ``start_states``, with
    ``count_tiles`` the table census (``census_stats``: distinct tiles and weights, table fill,
    collision rate) and, for ``trace_steps`` > 0, the first steps' ``trace`` (``arm_run``).
    """
    m = Method.parse(method) if isinstance(method, str) else method
    n, f = checked_run_arguments(effective, delay_steps, jitter, n_episodes)
    if not 0 < alpha:
        raise ValueError(f"alpha must be > 0, got {alpha}")
    absorbing = is_absorbing(goal_protocol)
    aug_m = _augment_length(m, aug_m, delay_steps)
    samples = delay_sample_array(delay_samples)
    q = _run_q(m, q, aug_m, state_widths, table_size, n + f)
    q_main = q.augmented if m.hybrid else q  # the coding of the loop's main arguments
    q_mem = q.memoryless if m.hybrid else q
    c, cm = q_main.coder, q_mem.coder
    steps = int(round(episode_seconds / h))
    rng = np.random.default_rng(seed)
    starts = random_start_states(n_episodes, rng)  # drawn even when replaced: same seeds
    if start_states is not None:
        starts = _writable_starts(start_states, n_episodes)
    cap = trace_capacity(q.n_active, gamma * m.lam, 0.01)
    mode = EFFECTIVE_MEASURED if effective == "measured" else EFFECTIVE_CONSTANT
    trace = np.zeros((max(0, int(trace_steps)), 9))
    returns, mean_delay, lengths, census, n_tiles = arm_run(
        (params or ArmParameters()).as_array(), h, DEFAULT_MAX_SUBSTEP, steps, n_episodes,
        starts, (n + f) * h, float(jitter), mode, m.off_policy, m.delay_aware, aug_m, m.lam,
        float(alpha) if learn else 0.0, float(gamma), float(epsilon) if learn else 0.0,
        c.inv_widths, c.periods, c.wrap_tiles,
        q.action_grid, q_main.grid_coords, c.n_tilings, c.mask, q.weights, cap,
        int(rng.integers(2**31)), float(goal[0]), float(goal[1]), samples,
        np.zeros(0) if delay_trace is None else delay_trace, absorbing, bool(count_tiles),
        trace, m.hybrid, (cm.inv_widths, cm.periods, cm.wrap_tiles), m.previous)
    if info is not None:
        _fill_info(info, lengths, starts, census if count_tiles else None, n_tiles,
                   q.weights.shape[0], trace if trace_steps > 0 else None)
    return returns, mean_delay, q


def _augment_length(m: Method, aug_m: int | None, delay_steps: float) -> int:
    """The augmented state's length: ``aug_m`` if given (augmented methods only), else
    ⌈delay_steps⌉; at least 1 for the hybrid (its residual always sees a_{k−1})."""
    if aug_m is None or not m.augmented:
        aug_m = int(math.ceil(delay_steps - 1e-12)) if m.augmented else 0
        if m.hybrid:
            aug_m = max(1, aug_m)
    return aug_m


def _writable_starts(start_states, n_episodes: int) -> np.ndarray:
    """``start_states`` broadcast to (n_episodes, 4) as a writable copy: a read-only array
    (e.g. cached start states) would be another signature of the jitted loop, compiled
    again."""
    return np.array(np.broadcast_to(start_states, (n_episodes, 4)), dtype=np.float64)


def _run_q(m: Method, q, aug_m: int, state_widths, table_size: int, tau: float):
    """The Q function a run of ``m`` learns: ``q``, or the paper's coding for it when None;
    ValueError if ``q`` is the wrong kind for the method. A hybrid's ``delay_steps`` is set to
    the run's nominal τ (the scores the run learns with are the ones q gives after it)."""
    if q is None:
        q = paper_arm_q(aug_m, state_widths, table_size=table_size, hybrid=m.hybrid,
                        delay_steps=tau, previous=m.previous)
    if m.hybrid != isinstance(q, HybridTileQ):
        raise ValueError(f"{m.name} needs {'a HybridTileQ' if m.hybrid else 'a TileCodedQ'}")
    if m.hybrid and q.previous != m.previous:
        raise ValueError(f"{m.name} needs a HybridTileQ with previous={m.previous}")
    if m.hybrid:
        q.delay_steps = tau
    return q


def _fill_info(info: dict, lengths: np.ndarray, starts: np.ndarray, census, n_tiles: int,
               table_size: int, trace) -> None:
    """``run_arm``'s ``info``: steps, per-episode steps, start states; with ``census`` (not
    None) the tile census, with ``trace`` (not None) the steps it recorded."""
    info["steps"] = int(lengths.sum())
    info["episode_steps"] = lengths
    info["start_states"] = starts
    if census is not None:
        ids = census[census >= 0]
        assert ids.size == n_tiles
        info["tiles"] = census_stats(ids, table_size)
        info["tile_ids"] = ids
    if trace is not None:
        info["trace"] = trace[:min(int(lengths.sum()), trace.shape[0])]
