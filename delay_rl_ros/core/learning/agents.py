"""TD(λ) agents under control delay: SARSA(λ), Q(λ), dSARSA(λ), dQ(λ), augmented-state SARSA(λ)
and the hybrid dSARSA(λ)+hyb.

All but the hybrid are one ``TDAgent`` with a ``Method``:

* the *family* picks the bootstrap of eq. (8): SARSA uses ``Q(s_{k+1}, â_{k+1})``, Q uses
  ``max_a Q(s_{k+1}, a)``; the Q family cuts traces after an exploratory selection (Watkins);
* *delay-aware* methods (the 'd' prefix) update the effective action ``â_k`` that really acted
  on the plant (eq. 7 or 9) instead of the action ``a_k`` just chosen; ``Method.update_action``
  tells the caller which of the two to pass;
* ``+aug`` marks SARSA(λ) on the augmented state ``(s, a_{k−1}, …, a_{k−⌈τ⌉})`` (Katsikopoulos &
  Engelbrecht 2003); the caller builds the augmented state with ``AugmentedState``;
* ``+hyb`` marks the hybrid (``HybridAgent``, after dSARSA only): SARSA(λ) on the augmented
  state whose Q adds dSARSA(λ)'s effective-action coding, see ``HybridAgent``. It takes the
  augmented state like ``+aug``; ``+hyb-prev`` is the hybrid whose added coding is of
  ``(s, a_{k−1})``.

Selection is ε-greedy (eq. 5) over the action grid at the learner's state (``s_k``, or the
augmented one).
"""

from __future__ import annotations

import math
import re
from collections import deque
from dataclasses import dataclass

import numpy as np

from delay_rl_ros.core.learning.learning_step import StepCoding
from delay_rl_ros.core.learning.td import (
    EligibilityTraces,
    argmax_random_ties,
    epsilon_greedy,
    trace_capacity,
)

_METHOD_RE = re.compile(r"^(d?)(SARSA|Q)\(([0-9]*\.?[0-9]+)\)(\+aug|\+hyb-prev|\+hyb)?$")


@dataclass(frozen=True)
class Method:
    """A learning method as the paper names it: ``dSARSA(0.8)``, ``dQ(0)``, ``SARSA(0.92)+aug``,
    or the hybrid ``dSARSA(0.92)+hyb`` (``augmented`` is True for it too: it reads the
    augmented state). ``dSARSA(0.92)+hyb-prev`` is the hybrid whose memoryless half codes
    ``(s, a_{k−1})`` instead of ``(s, â)`` (``previous``; issue 30, docs/RESULTS.md)."""

    family: str  # "SARSA" or "Q"
    delay_aware: bool
    lam: float
    augmented: bool = False
    hybrid: bool = False
    previous: bool = False  # the hybrid's memoryless half: (s, a_{k−1}), not (s, â)

    @classmethod
    def parse(cls, name: str) -> Method:
        m = _METHOD_RE.match(name.strip().replace(" ", ""))
        if m is None:
            raise ValueError(
                f"unknown method {name!r}: expected e.g. 'dSARSA(0.8)', 'SARSA(0.8)', 'dQ(0)', "
                "'Q(0.8)', 'dQ(0.8)', 'SARSA(0.92)+aug', 'dSARSA(0.92)+hyb' or "
                "'dSARSA(0.92)+hyb-prev'")
        d, family, lam, suffix = m.groups()
        if suffix == "+aug" and (d or family != "SARSA"):
            raise ValueError(f"unknown method {name!r}: '+aug' applies to SARSA(λ) only")
        if suffix in ("+hyb", "+hyb-prev") and not (d and family == "SARSA"):
            raise ValueError(f"unknown method {name!r}: '{suffix}' applies to dSARSA(λ) only")
        return cls(family, bool(d), float(lam), bool(suffix), suffix in ("+hyb", "+hyb-prev"),
                   suffix == "+hyb-prev")

    def __post_init__(self) -> None:
        if self.family not in ("SARSA", "Q"):
            raise ValueError(f"method family must be 'SARSA' or 'Q', got {self.family!r}")
        if not 0.0 <= self.lam <= 1.0:
            raise ValueError(f"lambda must be in [0, 1], got {self.lam}")
        if self.hybrid and not (self.augmented and self.delay_aware and self.family == "SARSA"):
            raise ValueError("the hybrid is dSARSA(λ) on the augmented state: it needs "
                             "family 'SARSA', delay_aware and augmented")
        if self.previous and not self.hybrid:
            raise ValueError("'previous' (the memoryless half codes a_{k−1}) is the hybrid's")

    @property
    def name(self) -> str:
        prefix = "d" if self.delay_aware else ""
        suffix = ("+hyb-prev" if self.previous else "+hyb" if self.hybrid
                  else "+aug" if self.augmented else "")
        return f"{prefix}{self.family}({self.lam:g}){suffix}"

    @property
    def update_action(self) -> str:
        """Which action the update is about: ``"effective"`` (â_k) or ``"selected"`` (a_k)."""
        return "effective" if self.delay_aware else "selected"

    @property
    def off_policy(self) -> bool:
        return self.family == "Q"


def check_rate(name: str, value: float, low: float, high: float, low_open: bool = False) -> float:
    """``value`` as a float if finite and within the bounds, else a one-line ValueError."""
    value = float(value)
    ok = math.isfinite(value) and (value > low if low_open else value >= low) and value <= high
    if not ok:
        bound = "(" if low_open else "["
        raise ValueError(f"{name} must be in {bound}{low:g}, {high:g}], got {value}")
    return value


_check_rate = check_rate  # the old private name, for code written against it


class TDAgent:
    """An ε-greedy TD(λ) learner over any Q function of ``q_functions`` (table or tiles).

    Args:
        q: the action-value function (``TabularQ`` or ``TileCodedQ``).
        method: a ``Method`` or its name (``"dSARSA(0.8)"``).
        alpha: learning rate α (divided by the number of active features per pair).
        gamma: discount γ.
        epsilon: exploration rate ε.
        seed: seeds the agent's numpy Generator (selection and tie-breaking).
        trace_cutoff: traces below this are dropped.
    """

    def __init__(self, q, method: Method | str, alpha: float, gamma: float, epsilon: float,
                 seed: int | None = None, trace_cutoff: float = 0.01) -> None:
        self.method = Method.parse(method) if isinstance(method, str) else method
        self.alpha = check_rate("alpha", alpha, 0.0, math.inf, low_open=True)
        self.gamma = check_rate("gamma", gamma, 0.0, 1.0)
        self.epsilon = check_rate("epsilon", epsilon, 0.0, 1.0)
        self.trace_cutoff = check_rate("trace_cutoff", trace_cutoff, 0.0, 1.0)
        self.q = q
        self.step_size = self.alpha / q.n_active
        self.decay = self.gamma * self.method.lam
        capacity = trace_capacity(q.n_active, self.decay, self.trace_cutoff)
        self.traces = EligibilityTraces(q.weights.size, capacity)
        self.rng = np.random.default_rng(seed)
        self.updates = 0
        self.off_policy = self.method.off_policy
        self._step = StepCoding(q, self)
        self._keep: tuple | None = None  # the last update's successor (s', a', a'_selected)

    def set_rates(self, alpha: float | None = None, epsilon: float | None = None) -> None:
        """Change α and/or ε while learning (run-time parameters), with the checks of
        ``__init__``; nothing changes if either is refused."""
        new_alpha = self.alpha if alpha is None else check_rate("alpha", alpha, 0.0, math.inf,
                                                                low_open=True)
        new_epsilon = self.epsilon if epsilon is None else check_rate("epsilon", epsilon,
                                                                      0.0, 1.0)
        self.alpha, self.epsilon = new_alpha, new_epsilon
        self.step_size = self.alpha / self.q.n_active
        self._step.rates_changed(self)

    def select_action(self, state) -> tuple[int, bool]:
        """ε-greedy grid action at ``state``: (action index, exploratory)."""
        u = self.rng.random(2)
        return epsilon_greedy(self.q.grid_values(state), self.epsilon, u[0], u[1])

    def greedy_action(self, state) -> int:
        return argmax_random_ties(self.q.grid_values(state), self.rng.random())

    def bootstrap(self, next_state, next_action) -> float:
        """The value of the successor in eq. (8): Q(s', a') for SARSA, max_a Q(s', a) for Q."""
        if self.method.off_policy:
            return float(np.max(self.q.grid_values(next_state)))
        return self.q.value(next_state, next_action)

    def learn(self, state, action, reward: float, next_state, next_action,
              terminal: bool = False, next_exploratory: bool = False,
              selected=None) -> float:
        """One update of eq. (8) with replacing traces (eq. 3); returns the TD error δ.

        ``action``/``next_action`` are ``a_k``/``a_{k+1}`` for SARSA and Q, ``â_k``/``â_{k+1}``
        for dSARSA and dQ (``method.update_action``); ``next_action`` is unused by the Q family
        and when ``terminal``. ``next_exploratory`` cuts the Q family's traces (Watkins).
        ``selected`` (``(a_k, a_{k+1})`` as chosen) is read by ``HybridAgent`` only. The update
        is ``learning_step``'s, the one the jitted runs make.
        """
        if not math.isfinite(reward):
            raise ValueError(f"reward must be finite, got {reward}")
        a_k, a_next = (action, next_action) if selected is None else selected
        step = self._step
        # the live learner's successive updates share a pair: this update's (s, a) is the last
        # one's (s', a'), the same objects, whose features the kernel left in step.feat
        last = self._keep
        if last is None or last[0] is not state or last[1] is not action or last[2] is not a_k:
            step.pair(state, a_k, action)
        delta = step.update(float(reward), bool(terminal),
                            bool(self.off_policy and next_exploratory), next_state, a_next,
                            next_action)
        self._keep = (None if terminal or next_action is None
                      else (next_state, next_action, a_next))
        self.updates += 1
        return float(delta)

    def end_episode(self) -> None:
        """Traces are reset to 0 at the start of a new episode (Sec. II-B)."""
        self.traces.clear()
        self._keep = None

    def state_dict(self, weights_out: np.ndarray | None = None) -> dict:
        """Everything needed to resume: weights, counters, RNG state (for checkpoints).

        ``weights_out``: copy the weights into this array (allocated once, so a periodic
        checkpoint does not page in 32 MB of fresh memory each time) instead of a new one."""
        if weights_out is None:
            weights = self.q.weights.copy()
        else:
            np.copyto(weights_out, self.q.weights)
            weights = weights_out
        return {"method": self.method.name, "alpha": self.alpha, "gamma": self.gamma,
                "epsilon": self.epsilon, "weights": weights,
                "updates": self.updates, "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        """Resume from ``state_dict()``'s output; a state that does not fit this agent (shape,
        method, non-finite weights, counters, another RNG's state) raises a one-line
        ValueError and leaves the agent unchanged."""
        try:
            weights = np.asarray(state["weights"], dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"weights are not an array of numbers ({exc})") from None
        if weights.shape != self.q.weights.shape:
            raise ValueError(f"weights have shape {weights.shape}, "
                             f"expected {self.q.weights.shape}")
        if state["method"] != self.method.name:
            raise ValueError(f"method is {state['method']}, agent is {self.method.name}")
        bad = int(weights.size - np.count_nonzero(np.isfinite(weights)))
        if bad:
            raise ValueError(f"{bad} weights are NaN or inf")
        updates = state.get("updates")
        if isinstance(updates, bool) or not isinstance(updates, (int, np.integer)) or updates < 0:
            raise ValueError(f"update count {updates!r} is not a count")
        rng = type(self.rng.bit_generator)()
        try:
            rng.state = state["rng"]
        except (TypeError, ValueError, KeyError) as exc:
            raise ValueError(f"RNG state is not a {type(rng).__name__} state "
                             f"({' '.join(str(exc).split())})") from None
        self.q.weights[:] = weights
        self.updates = int(updates)
        self.rng.bit_generator.state = rng.state
        self.traces.clear()


class HybridAgent(TDAgent):
    """dSARSA(λ)+hyb: SARSA(λ) on the augmented state ``i = (s, a_{k−1}, …, a_{k−m})`` with
    dSARSA(λ)'s effective-action coding added to the augmented one.

    ``Q(i, a) = w·φ_m(s, â) + w·φ_r(i, a)`` (``q_functions.HybridTileQ``) is one linear
    function of the augmented pair: ``â``, the effective action, is a function of ``(i, a)``
    (eq. 9), so the sum is fitted to the Bellman equation of the augmented MDP, where
    ``(i, a)`` is Markov, and its features include the augmented learner's (the hope: its
    asymptote). The memoryless features ``φ_m(s, â)`` are shared by every ``(a_{k−1}, a)``
    that acts alike on the plant, so early on they generalise as dSARSA(λ)'s do (the hope:
    its early speed). One TD error per step (eq. 8 on the sum, the selected successor's value)
    moves both parts; step size α / 32 (both codings' features), one set of traces.

    ``learn`` takes the effective ``â_k``/``â_{k+1}`` as ``action``/``next_action`` (what
    acted, measured when the stack measures it) and ``selected = (a_k, a_{k+1})``; the
    policy's scores predict ``â`` at ``q.delay_steps`` (the live learner keeps it at its
    delay estimate).

    Measured (docs/RESULTS.md): at τ_d = 0.74 it ends above both dSARSA(λ) and SARSA(λ)+aug
    under both goal protocols; at τ_d ≤ 0.5 under ``hold`` it learns and unlearns and ends below
    both. ``dSARSA(λ)+hyb-prev`` (``q.previous``) codes ``(s, a_{k−1})`` in the memoryless half
    instead: a baseline of the augmented state that changes no decision; it does not unlearn and
    ends far above both at τ_d 0.24, 0.5 and 0.74, below dSARSA(λ) at 1.5 in a pilot (issue 30,
    docs/RESULTS.md "The hybrid's collapse"). The first hybrid (2026-12-18, a separate
    memoryless part learned by dSARSA(λ)'s own error, the residual by the sum's) plateaued
    under ``hold``: RESULTS.md keeps its study.
    """

    def __init__(self, q, method: Method | str, alpha: float, gamma: float, epsilon: float,
                 seed: int | None = None, trace_cutoff: float = 0.01) -> None:
        super().__init__(q, method, alpha, gamma, epsilon, seed, trace_cutoff)
        if not self.method.hybrid:
            raise ValueError(f"HybridAgent needs a '+hyb' method, got {self.method.name}")
        if not hasattr(q, "memoryless"):
            raise ValueError("HybridAgent needs a HybridTileQ (q_functions)")
        if q.previous != self.method.previous:
            raise ValueError(f"{self.method.name} needs a HybridTileQ with "
                             f"previous={self.method.previous}")

    def learn(self, state, action, reward: float, next_state, next_action,
              terminal: bool = False, next_exploratory: bool = False,
              selected=None) -> float:
        """One step: ``state``/``next_state`` are augmented (``i_k``, ``i_{k+1}``),
        ``action``/``next_action`` the effective ``â_k``/``â_{k+1}``, ``selected`` the chosen
        ``(a_k, a_{k+1})``. Returns δ."""
        if selected is None:
            raise ValueError("the hybrid's update needs the selected actions (a_k, a_{k+1})")
        return super().learn(state, action, reward, next_state, next_action, terminal,
                             next_exploratory, selected)


def make_agent(q, method: Method | str, **kwargs) -> TDAgent:
    """The agent for ``method``: ``HybridAgent`` for '+hyb', else ``TDAgent`` (same arguments)."""
    m = Method.parse(method) if isinstance(method, str) else method
    return (HybridAgent if m.hybrid else TDAgent)(q, m, **kwargs)


class AugmentedState:
    """Builds ``(s, a_{k−1}, …, a_{k−m})`` for augmented-state SARSA(λ), m = ⌈τ⌉.

    Holds the last ``m`` selected actions (vectors); before any exists, ``initial`` is used.
    """

    def __init__(self, delay_steps: float, initial_action) -> None:
        if not math.isfinite(delay_steps) or delay_steps < 0:
            raise ValueError(f"delay_steps must be >= 0, got {delay_steps}")
        self.m = int(math.ceil(delay_steps - 1e-12))
        self._initial = np.asarray(initial_action, dtype=np.float64).ravel()
        self._past: deque[np.ndarray] = deque(maxlen=max(self.m, 1))
        self.reset()

    def reset(self) -> None:
        self._past.clear()
        for _ in range(self.m):
            self._past.appendleft(self._initial.copy())

    def state(self, s) -> np.ndarray:
        """The augmented state of ``s`` given the actions pushed so far (newest first)."""
        parts = [np.asarray(s, dtype=np.float64).ravel()]
        if self.m:
            parts.extend(reversed(self._past))
        return np.concatenate(parts)

    def push(self, action) -> None:
        """Record the action just selected (it becomes a_{k−1} of the next state)."""
        if self.m:
            self._past.append(np.asarray(action, dtype=np.float64).ravel().copy())
