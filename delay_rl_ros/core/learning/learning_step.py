"""The learning step: one TD(λ) update of eq. (8) and the successor pair it leaves behind.

Every learner of the product makes its updates here, in one jitted kernel: the jitted runs
(``runs.arm``, ``runs.plant_arm``, ``runs.wmaze``) call it from machine code, and the Python
agents (``agents.TDAgent``, ``agents.HybridAgent``, so the live learner, the replay of a bag and
fine-tuning) call the same kernel once per update. "Jitted equals Python" and "replay equals
live" then hold because there is one step, not because copies were kept in line.

A step is about the pair ``(s_k, u_k)`` whose features are in ``feat`` and its successor
``(s_{k+1}, u_{k+1})``. What ``u`` is depends on the coding (``CODING_*``):

* ``SELECTED``: the action as selected, ``a_k`` (SARSA, Q, augmented-state SARSA, and the
  W-maze's table, whose features the caller gives);
* ``EFFECTIVE``: the effective action ``â_k`` that acted on the plant (dSARSA, dQ: eq. 7/9, or
  the time-weighted mean of the measured segments);
* ``HYBRID``: both, in one table: the memoryless coding of ``(s, â)`` (the first ``n_mem``
  state values) then the augmented one of ``(i, a)`` (``q_functions.HybridTileQ``);
* ``HYBRID_PREVIOUS``: the hybrid whose memoryless half codes ``(s, a_{k−1})`` instead, the
  previous selected action as the augmented state holds it (its values ``n_mem`` on): a
  coding of the augmented *state*, the same for every current action (``dSARSA(λ)+hyb-prev``,
  issue 30).

The bootstrap is ``Q(s_{k+1}, u_{k+1})`` (the SARSA family) or ``max_a Q(s_{k+1}, a)`` over the
caller's ``next_values`` (the Q family); a terminal step has none (absorbing goal). Any number
of joints: the actions are vectors of any length, the state any number of values.
"""

from __future__ import annotations

import numba
import numpy as np

from delay_rl_ros.core.learning.q_functions import tile_q_features
from delay_rl_ros.core.learning.td import q_value, td_lambda_update

CODING_SELECTED = 0
CODING_EFFECTIVE = 1
CODING_HYBRID = 2
CODING_HYBRID_PREVIOUS = 3
#: An empty feature row: the kernel hashes the selected action's pair itself.
NO_FEATURES = np.zeros(0, dtype=np.int64)
#: Empty values: the SARSA family's bootstrap needs none.
NO_VALUES = np.zeros(0)


@numba.njit(cache=True)
def coding_of(delay_aware: bool, hybrid: bool, previous: bool) -> int:
    """The pair coding a method updates (module docstring); ``previous``: the hybrid's
    memoryless half codes ``a_{k−1}``."""
    if hybrid:
        return CODING_HYBRID_PREVIOUS if previous else CODING_HYBRID
    return CODING_EFFECTIVE if delay_aware else CODING_SELECTED


@numba.njit(cache=True, inline="always")
def pair_features(coding, obs, selected, effective, given, code, code_m, n_mem, n_tilings,
                  mask, point_buf, point_buf_m, out):
    """Active features of the pair ``(obs, u)`` into ``out``: ``u`` per ``coding``.

    ``code`` / ``code_m`` are (inv_widths, periods, wrap_tiles) of the main and (hybrid) the
    memoryless coding; ``given``, when not empty, is the selected action's pair's features,
    already hashed (the grid's, or a table's), and is copied instead of hashed again.
    ``HYBRID_PREVIOUS`` reads ``a_{k−1}`` from ``obs`` (its values ``n_mem`` on)."""
    if coding == CODING_EFFECTIVE:
        tile_q_features(obs, effective, code[0], code[1], code[2], n_tilings, mask, point_buf,
                        out)
        return
    start = 0
    if coding == CODING_HYBRID:
        tile_q_features(obs[:n_mem], effective, code_m[0], code_m[1], code_m[2], n_tilings,
                        mask, point_buf_m, out[:n_tilings])
        start = n_tilings
    elif coding == CODING_HYBRID_PREVIOUS:
        tile_q_features(obs[:n_mem], obs[n_mem:n_mem + selected.shape[0]], code_m[0],
                        code_m[1], code_m[2], n_tilings, mask, point_buf_m, out[:n_tilings])
        start = n_tilings
    if given.shape[0] > 0:
        for i in range(given.shape[0]):
            out[start + i] = given[i]
    else:
        tile_q_features(obs, selected, code[0], code[1], code[2], n_tilings, mask, point_buf,
                        out[start:])


@numba.njit(cache=True, inline="always")
def learning_step(coding, off_policy, weights, index, value, ends, slot_of, feat, feat_next,
                  reward, terminal, cut_after, next_obs, next_selected, next_effective,
                  next_given, next_values, code, code_m, n_mem, n_tilings, mask, point_buf,
                  point_buf_m, gamma, step_size, decay, cutoff):
    """Update the pair ``feat`` by eq. (8) with replacing traces; returns δ.

    Unless ``terminal``, the successor's features are formed into ``feat_next`` and copied to
    ``feat`` (the pair the next step updates). ``cut_after`` clears the traces after the
    update: Watkins' cut after an exploratory selection (Q family) or a time limit (the
    episode's states do not continue; the last update still bootstraps)."""
    if terminal:
        return td_lambda_update(weights, index, value, ends, slot_of, feat, reward, 0.0, True,
                                gamma, step_size, decay, cutoff, True)
    pair_features(coding, next_obs, next_selected, next_effective, next_given, code, code_m,
                  n_mem, n_tilings, mask, point_buf, point_buf_m, feat_next)
    bootstrap = next_values.max() if off_policy else q_value(weights, feat_next)
    delta = td_lambda_update(weights, index, value, ends, slot_of, feat, reward, bootstrap,
                             False, gamma, step_size, decay, cutoff, cut_after)
    for i in range(feat.shape[0]):  # (a loop: a slice copy checks for overlap, per step)
        feat[i] = feat_next[i]
    return delta


@numba.njit(cache=True, inline="always")
def table_step(off_policy, weights, index, value, ends, slot_of, feat, reward, terminal,
               cut_after, next_feature, next_values, gamma, step_size, decay, cutoff):
    """``learning_step`` for a table (the W-mazes' coding): one feature per pair, the
    successor's ``next_feature`` given, ``next_values`` its row (the Q family's max). The
    same update; a kernel of its own because the general one costs a table's loop 2× its
    speed (docs/BENCHMARKS.md, the learning step)."""
    if terminal:
        return td_lambda_update(weights, index, value, ends, slot_of, feat, reward, 0.0, True,
                                gamma, step_size, decay, cutoff, True)
    bootstrap = next_values.max() if off_policy else weights[next_feature]
    delta = td_lambda_update(weights, index, value, ends, slot_of, feat, reward, bootstrap,
                             False, gamma, step_size, decay, cutoff, cut_after)
    feat[0] = next_feature
    return delta


class StepCoding:
    """A Q function's coding as ``learning_step`` takes it, with one learner's buffers: the
    Python face of the kernel (``agents.TDAgent.learn``).

    ``q`` is a ``TileCodedQ``, a ``HybridTileQ`` or a ``TabularQ`` (whose one feature per pair
    the caller's Q function computes, passed as ``given``). The kernel's arguments that do not
    change between updates are packed once (``_head``, ``_tail``): an update through Python
    costs about what the three kernel calls it replaced did."""

    def __init__(self, q, agent) -> None:
        self.q = q
        self.off_policy = agent.method.off_policy
        self.table = not hasattr(q, "coder") and not hasattr(q, "memoryless")
        self.hybrid = hasattr(q, "memoryless")
        empty = np.zeros(0)
        if self.table:
            coding, n_mem, n_tilings, mask = CODING_SELECTED, 0, 1, 0
            code = code_m = (empty, empty, np.zeros(0, dtype=np.int64))
            point_buf = point_buf_m = empty
            self.state_dims = None
        else:
            main, mem = (q.augmented, q.memoryless) if self.hybrid else (q, q)
            c, cm = main.coder, mem.coder
            coding = coding_of(agent.method.delay_aware, self.hybrid,
                               self.hybrid and q.previous)
            n_mem = mem.state_dims if self.hybrid else 0
            code = (c.inv_widths, c.periods, c.wrap_tiles)
            code_m = (cm.inv_widths, cm.periods, cm.wrap_tiles)
            n_tilings, mask = c.n_tilings, c.mask
            point_buf, point_buf_m = np.empty(c.dims), np.empty(cm.dims)
            self.state_dims, self._check_state = main.state_dims, main._state
        self.coding = coding
        self.feat = np.empty(q.n_active, dtype=np.int64)  # the pair the next update is about
        self.feat_next = np.empty(q.n_active, dtype=np.int64)
        self._pair_tail = (code, code_m, n_mem, n_tilings, mask, point_buf, point_buf_m,
                           self.feat)
        self._head = (coding, self.off_policy, q.weights, agent.traces.index,
                      agent.traces.value, agent.traces.ends, agent.traces.slot_of, self.feat,
                      self.feat_next)
        self._agent_traces = agent.traces
        self.rates_changed(agent)

    def rates_changed(self, agent) -> None:
        """Take the agent's γ, α per feature, γλ and trace cutoff (``TDAgent.set_rates``)."""
        self._tail = self._pair_tail[:7] + (agent.gamma, agent.step_size, agent.decay,
                                            agent.trace_cutoff)

    def state(self, s) -> np.ndarray:
        """``s`` as the kernel takes it (float64, one dimension; a one-line error otherwise)."""
        if (type(s) is np.ndarray and s.dtype == np.float64 and s.ndim == 1
                and s.shape[0] == self.state_dims):
            return s
        return self._check_state(s)

    def action(self, a) -> np.ndarray:
        """A torque vector (a grid index: its row) as the kernel takes it: float64, 1-d."""
        q = self.q
        if type(a) is np.ndarray and a.dtype == np.float64 and a.ndim == 1:
            v = a
        else:
            if np.ndim(a) == 0:
                a = q.action_grid[int(a)]
            v = np.array(a, dtype=np.float64).ravel()
        if v.shape[0] != q.action_dims:
            raise ValueError(f"action must have {q.action_dims} values, got {v.size}")
        return v

    def pair(self, state, selected, effective) -> np.ndarray:
        """Features of ``(state, u)`` into ``feat`` (``u`` per the coding); returns ``feat``."""
        if self.table:
            self.feat[:] = self.q.features(state, selected)
            return self.feat
        sel = self.action(selected)
        eff = sel if effective is selected else self.action(effective)
        pair_features(self.coding, self.state(state), sel, eff, NO_FEATURES, *self._pair_tail)
        return self.feat

    def update(self, reward: float, terminal: bool, cut_after: bool, next_state,
               next_selected, next_effective) -> float:
        """``learning_step`` on the pair in ``feat``: δ; ``feat`` then holds the successor's
        features unless ``terminal``."""
        q = self.q
        if self.table:
            return self._table_update(reward, terminal, cut_after, next_state, next_selected)
        if terminal:
            return learning_step(*self._head, reward, True, cut_after, NO_VALUES, NO_VALUES,
                                 NO_VALUES, NO_FEATURES, NO_VALUES, *self._tail)
        values = q.grid_values(next_state) if self.off_policy else NO_VALUES
        if next_selected is None or next_effective is None:  # the Q family may omit it:
            # its bootstrap is max_a Q; the successor's features formed are then unused
            next_selected = next_effective = np.zeros(q.action_dims)
        sel = self.action(next_selected)
        eff = sel if next_effective is next_selected else self.action(next_effective)
        return learning_step(*self._head, reward, False, cut_after, self.state(next_state), sel,
                             eff, NO_FEATURES, values, *self._tail)

    def _table_update(self, reward: float, terminal: bool, cut_after: bool, next_state,
                      next_action) -> float:
        """``table_step`` (a table's pair is one feature, ``q.features``)."""
        q, t, a = self.q, self._agent_traces, self._tail
        values = NO_VALUES
        nxt = 0
        if not terminal:
            values = q.grid_values(next_state) if self.off_policy else NO_VALUES
            nxt = int(q.features(next_state, next_action)[0]) if next_action is not None else 0
        return table_step(self.off_policy, q.weights, t.index, t.value, t.ends, t.slot_of,
                          self.feat, reward, terminal, cut_after, nxt, values, *a[7:])
