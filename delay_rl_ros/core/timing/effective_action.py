"""The effective action: what really acted on the plant during a step (docs/DESIGN.md §2).

Step k covers ``[t_k, t_k + h)``. With a constant delay ``T_d = τ·h``, ``τ = n + f``
(``n`` whole steps, ``0 ≤ f < 1``), command ``a_{k−n−1}`` is active for the first ``f·h`` and
``a_{k−n}`` for the rest, so the time-weighted mean is

    â_k = f·a_{k−n−1} + (1 − f)·a_{k−n}

which is eq. (7) ``â_k = a_{k−τ}`` for integer τ and eq. (9) ``â_k = τ·a_{k−1} + (1−τ)·a_k``
for τ < 1. Commands before the first one (index < 0) are the plant's initial command (zero
torque for an arm). With measured effect times (jitter, a real arm) ``ActionTimeline`` gives the
exact weights of every command active in the step — beyond the paper, whose delays were constant.
"""

from __future__ import annotations

import bisect
import math
from typing import NamedTuple

import numba
import numpy as np


def split_delay(tau: float) -> tuple[int, float]:
    """τ = n + f with integer n ≥ 0 and 0 ≤ f < 1."""
    if not math.isfinite(tau) or tau < 0:
        raise ValueError(f"delay (tau) must be a finite number >= 0, got {tau}")
    n = int(math.floor(tau + 1e-12))
    f = tau - n
    return n, (0.0 if f < 1e-12 else f)


@numba.njit(cache=True)
def constant_delay_effective_action(history: np.ndarray, k: int, n: int, f: float,
                                    initial: np.ndarray, out: np.ndarray) -> None:
    """Eqs. (7) and (9), the one implementation: â_k = f·a_{k−n−1} + (1−f)·a_{k−n} from
    ``history[i % L] = a_i`` (rows; ``L = len(history)``, so a ring buffer of the last L
    actions serves as well as the whole history), into ``out``. Before the first command the
    plant applies ``initial`` (empty: zero torque)."""
    i_new = k - n
    i_old = k - n - 1
    L = history.shape[0]
    for j in range(out.shape[0]):
        before = initial[j] if initial.shape[0] else 0.0
        a_new = history[i_new % L, j] if i_new >= 0 else before
        a_old = history[i_old % L, j] if i_old >= 0 else before
        out[j] = f * a_old + (1.0 - f) * a_new


def effective_action(actions, k: int, tau: float, initial=None) -> np.ndarray:
    """Effective action of step ``k`` under constant relative delay ``tau`` (eqs. 7 and 9).

    ``actions[i]`` is the command chosen at step i (scalars or vectors).
    """
    history = np.atleast_2d(np.asarray(actions, dtype=np.float64))
    if history.shape[0] == 1 and np.ndim(actions) == 1:
        history = history.T
    if not 0 <= k < history.shape[0]:
        raise ValueError(f"k must index the action history (0..{history.shape[0] - 1}), got {k}")
    init = np.zeros(history.shape[1]) if initial is None else np.asarray(
        initial, dtype=np.float64).ravel()
    n, f = split_delay(tau)
    out = np.empty(history.shape[1])
    constant_delay_effective_action(history, k, n, f, init, out)
    return out


class StepWeights(NamedTuple):
    """The commands active during one step and the fraction of the step each was active (a
    named tuple: made once per live observation, at a third of a frozen dataclass's cost)."""

    command_ids: tuple[int, ...]
    weights: tuple[float, ...]
    mean_action: np.ndarray


class ActionTimeline:
    """Commands with their measured effect instants at the plant; time-weighted means over steps.

    The active command at time t is the one with the latest effect time ≤ t (the plant applies
    each command when it arrives). ``record`` accepts effect times out of order; ``prune`` drops
    what no future query needs, keeping memory bounded in a long run.
    """

    def __init__(self, initial_action, initial_id: int = -1) -> None:
        self._times: list[float] = []
        self._ids: list[int] = []
        self._actions: list[np.ndarray] = []
        self._initial = (initial_id, np.asarray(initial_action, dtype=np.float64).ravel().copy())

    def __len__(self) -> int:
        return len(self._times)

    @property
    def latest_effect_time(self) -> float:
        return self._times[-1] if self._times else -math.inf

    def record(self, effect_time: float, action, command_id: int) -> None:
        if not math.isfinite(effect_time):
            raise ValueError(f"effect_time must be finite, got {effect_time}")
        a = np.asarray(action, dtype=np.float64).ravel()
        i = bisect.bisect_right(self._times, effect_time)
        self._times.insert(i, float(effect_time))
        self._ids.insert(i, int(command_id))
        self._actions.insert(i, a)

    def has(self, command_id: int) -> bool:
        """Whether a command with this id has an effect time recorded."""
        return int(command_id) in self._ids

    def active_at(self, t: float) -> tuple[int, np.ndarray]:
        i = bisect.bisect_right(self._times, t) - 1
        return self._initial if i < 0 else (self._ids[i], self._actions[i])

    def step_weights(self, t0: float, t1: float) -> StepWeights:
        """Which commands acted during ``[t0, t1)`` and for what fraction of it."""
        if not t1 > t0:
            raise ValueError(f"step interval must have t1 > t0, got [{t0}, {t1})")
        ids, weights = [], []
        mean = np.zeros(self._initial[1].shape[0])  # np.zeros_like costs 6x as much
        i = bisect.bisect_right(self._times, t0) - 1
        start = t0
        cur_id, cur_a = self._initial if i < 0 else (self._ids[i], self._actions[i])
        j = i + 1
        while True:
            end = min(t1, self._times[j]) if j < len(self._times) else t1
            if end > start:
                w = (end - start) / (t1 - t0)
                if ids and ids[-1] == cur_id:
                    weights[-1] += w
                else:
                    ids.append(cur_id)
                    weights.append(w)
                mean += w * cur_a
            if end >= t1:
                break
            cur_id, cur_a = self._ids[j], self._actions[j]
            start = end
            j += 1
        return StepWeights(tuple(ids), tuple(weights), mean)

    def prune(self, before: float) -> None:
        """Forget commands superseded before ``before`` (the one active then is kept)."""
        i = bisect.bisect_right(self._times, before) - 1
        if i > 0:
            self._initial = (self._ids[i - 1], self._actions[i - 1])
            del self._times[:i], self._ids[:i], self._actions[:i]
