"""The TD(λ) update shared by every learner: live, offline experiments and learning from bags.

Q is linear in sparse binary features: ``Q(s, a) = Σ_i w[i]`` over the active features of
``(s, a)`` (one per tiling for tile coding, exactly one for a table). Eligibility traces are
*replacing* (paper eq. 3): the active features of the updated pair get trace 1, all others
decay by ``γλ``. They are kept sparse: a ring of (feature, value) ordered by last visit, a slot
index per feature for O(1) look-up, entries below ``cutoff`` dropped at the head, and a fixed
capacity (when full the oldest, i.e. smallest, trace is evicted), so memory is bounded however
long an episode runs.

The same kernel serves SARSA(λ), Q(λ), dSARSA(λ) and dQ(λ); they differ only in which action
the caller passes as the updated pair (selected ``a_k`` or effective ``â_k``, eq. 8) and in the
bootstrap value (``Q(s', a')`` or ``max_a Q(s', a)``), see ``agents.py``.
"""

from __future__ import annotations

import math

import numba
import numpy as np


class EligibilityTraces:
    """Sparse replacing traces over a weight table of ``table_size`` entries.

    A ring buffer of (feature, value) ordered by last visit: a revisited feature leaves a hole
    (index −1) where it was and is appended at the tail with trace 1, so values fall from tail
    to head and expired traces are dropped by advancing the head. Only the features touched in
    a step write ``slot_of``; nothing is ever shifted.
    """

    def __init__(self, table_size: int, capacity: int) -> None:
        if capacity < 1 or capacity & (capacity - 1):
            raise ValueError(f"trace capacity must be a power of two >= 1, got {capacity}")
        self.index = np.full(capacity, -1, dtype=np.int64)
        self.value = np.zeros(capacity, dtype=np.float64)
        self.ends = np.zeros(2, dtype=np.int64)  # [head, tail], counting appends
        self.slot_of = np.full(table_size, -1, dtype=np.int32)

    def clear(self) -> None:
        clear_traces(self.index, self.ends, self.slot_of)

    def as_dict(self) -> dict[int, float]:
        head, tail = (int(v) for v in self.ends)
        mask = self.index.size - 1
        pos = [c & mask for c in range(head, tail) if self.index[c & mask] >= 0]
        return {int(self.index[p]): float(self.value[p]) for p in pos}

    def __len__(self) -> int:
        return len(self.as_dict())


def trace_capacity(n_active: int, decay: float, cutoff: float, limit: int = 1 << 16) -> int:
    """Ring size for the traces alive at once: ``n_active`` per step for as many steps as
    ``decay^k ≥ cutoff``, rounded up to a power of two (and to ``limit`` at most)."""
    if decay <= 0.0:
        steps = 1
    elif decay >= 1.0 or cutoff <= 0.0:
        steps = limit
    else:
        steps = int(math.ceil(math.log(cutoff) / math.log(decay))) + 1
    need = min(max(1, limit), max(1, steps + 1) * n_active)
    return 1 << (need - 1).bit_length()


@numba.njit(cache=True)
def clear_traces(index: np.ndarray, ends: np.ndarray, slot_of: np.ndarray) -> None:
    mask = index.shape[0] - 1
    for c in range(ends[0], ends[1]):
        f = index[c & mask]
        if f >= 0:
            slot_of[f] = -1
            index[c & mask] = -1
    ends[0] = 0
    ends[1] = 0


@numba.njit(cache=True)
def q_value(weights: np.ndarray, features: np.ndarray) -> float:
    total = 0.0
    for i in range(features.shape[0]):
        total += weights[features[i]]
    return total


@numba.njit(cache=True)
def _set_trace_to_one(index, value, ends, slot_of, feature) -> None:
    """Replacing trace (eq. 3): the feature moves to the tail with trace 1."""
    mask = index.shape[0] - 1
    slot = slot_of[feature]
    if slot >= 0:
        index[slot] = -1  # leave a hole where it was
    if ends[1] - ends[0] > mask:  # full: evict the oldest (smallest) trace
        old = index[ends[0] & mask]
        if old >= 0:
            slot_of[old] = -1
            index[ends[0] & mask] = -1
        ends[0] += 1
    pos = ends[1] & mask
    index[pos] = feature
    value[pos] = 1.0
    slot_of[feature] = pos
    ends[1] += 1


@numba.njit(cache=True)
def td_lambda_update(weights: np.ndarray, index: np.ndarray, value: np.ndarray,
                     ends: np.ndarray, slot_of: np.ndarray, features: np.ndarray,
                     reward: float, bootstrap: float, terminal: bool, gamma: float,
                     step_size: float, decay: float, cutoff: float,
                     clear_after: bool) -> float:
    """One TD(λ) step on the pair whose active features are ``features``; returns δ.

    δ = r + γ·bootstrap·(1 − terminal) − Q(s, a)   (eqs. 2 and 8)
    e(features) ← 1; w ← w + step_size·δ·e; e ← γλ·e  (eq. 3, replacing traces)
    ``step_size`` is α per feature (α / number of tilings); ``decay`` is γλ. Traces are
    cleared instead of decayed when ``clear_after`` (Watkins' cut after exploration) or at the
    end of an episode (``terminal``).
    """
    target = reward if terminal else reward + gamma * bootstrap
    delta = target - q_value(weights, features)
    for i in range(features.shape[0]):
        _set_trace_to_one(index, value, ends, slot_of, features[i])
    if clear_after or terminal:
        g = step_size * delta
        mask = index.shape[0] - 1
        for c in range(ends[0], ends[1]):
            f = index[c & mask]
            if f >= 0:
                weights[f] += g * value[c & mask]
        clear_traces(index, ends, slot_of)
        return delta
    g = step_size * delta
    mask = index.shape[0] - 1
    for c in range(ends[0], ends[1]):  # apply and decay in one pass
        pos = c & mask
        f = index[pos]
        if f >= 0:
            weights[f] += g * value[pos]
            value[pos] *= decay
    head = ends[0]
    while head < ends[1]:  # traces fall from tail to head: drop the expired ones at the head
        pos = head & mask
        f = index[pos]
        if f >= 0:
            if value[pos] >= cutoff:
                break
            slot_of[f] = -1
            index[pos] = -1
        head += 1
    ends[0] = head
    return delta


@numba.njit(cache=True)
def epsilon_greedy(values: np.ndarray, epsilon: float, u_explore: float,
                   u_pick: float) -> tuple[int, bool]:
    """ε-greedy over ``values`` (eq. 5), ties broken uniformly; returns (action, exploratory).

    ``exploratory`` is True only when the chosen action is not greedy (a random pick that
    happens to be greedy does not cut Watkins' traces). Randomness comes in as two uniforms in
    [0, 1) so that the live learner's numpy Generator and numba's generator in the offline loops
    share this one kernel.
    """
    n = values.shape[0]
    best = values[0]
    ties = 1
    for a in range(1, n):
        if values[a] > best:
            best = values[a]
            ties = 1
        elif values[a] == best:
            ties += 1
    if u_explore < epsilon:
        a = min(int(u_pick * n), n - 1)
        return a, values[a] != best
    pick = min(int(u_pick * ties), ties - 1)
    for a in range(n):
        if values[a] == best:
            if pick == 0:
                return a, False
            pick -= 1
    return n - 1, False


@numba.njit(cache=True)
def argmax_random_ties(values: np.ndarray, u_pick: float) -> int:
    """Greedy action (eq. 4) with ties broken by ``u_pick``."""
    action, _ = epsilon_greedy(values, -1.0, 1.0, u_pick)
    return action
