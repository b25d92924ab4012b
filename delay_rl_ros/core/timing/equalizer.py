"""The equalizer (a play-back buffer): every command acts at its state's stamp + a target delay D.

ROS-free, like ``delay_queue``: times are integer nanoseconds of the caller's clock, which must
be the clock the state stamps are on (the node clock; /clock under ``use_sim_time``). The
paper's footnote and the networked-control literature's play-back buffer: hold each command
until a fixed deadline, so a varying delay becomes a nearly constant, known one, the constant
delay dSARSA(λ) was made for (docs/DESIGN.md §6, "Equalize where the delay is made").

Rules:

* A command answering the state stamped ``s`` that becomes ready at ``r`` (ready: it would
  leave now without the equalizer) has the *natural delay* ``r − s``. It is released at
  ``s + D``; if ``r > s + D`` it is **late**: released at once (``r``), counted, its lateness
  ``r − (s + D)`` kept for ``/diagnostics``.
* Order is kept: a release is never before its predecessor's (a late command cannot be
  overtaken by a later one that was on time).
* ``mode``: ``fixed`` (D = ``target``), or ``quantile``: D follows the ``quantile`` of the
  natural delays of the last ``window`` commands, adapted slowly (each command closes ``rate``
  of the gap between D and the estimate) and bounded to [``min_target``, ``max_target``].
  D starts at ``target`` (0: at the first estimate, once ``warmup`` commands were seen; before
  that commands pass at their natural delay, as late ones do, but are not counted late).
* A stamp ahead of the ready time (clocks not in step) is held at most ``max_target``.
* The measured minimum natural delay over the window is tracked: a fixed D below it makes every
  command late (``below_minimum``), which the node reports as an error.

The schedule is a pure function of its inputs (stamp, ready time) and its parameters, so a
recorded run with it replays bit for bit: the learner sees the same echoes.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from delay_rl_ros.core.validation import finite_number

NS_PER_S = 1_000_000_000

#: equalizer modes: off (the delay node relays as before), fixed D, a quantile of the delay
EQUALIZE_MODES = ("off", "fixed", "quantile")
#: the quantile the quantile mode uses unless told otherwise: p99 (docs/RESULTS.md's study)
DEFAULT_QUANTILE = 0.99


def validate_quantile(value: Any, name: str = "equalize_quantile") -> float:
    """A quantile strictly inside (0, 1); one-line ValueError naming the parameter."""
    value = finite_number(name, value)
    if not 0.0 < value < 1.0:
        raise ValueError(f"parameter '{name}' must be a quantile strictly between 0 and 1 "
                         f"(e.g. 0.9 for p90), got {value!r}")
    return value


def parse_equalize(text: str) -> tuple[str, float, float]:
    """``off`` | seconds (``0.05``: fixed D) | ``pNN`` / ``qX`` (a quantile: ``p99`` = 0.99)
    → (mode, target seconds, quantile); one-line ValueError otherwise (the CLI's --equalize)."""
    t = str(text).strip().lower()
    if t in ("", "off", "none", "false"):
        return "off", 0.0, DEFAULT_QUANTILE
    if t[0] in "pq":
        try:
            q = float(t[1:]) / (100.0 if t[0] == "p" else 1.0)
        except ValueError:
            raise ValueError(f"--equalize: expected off, a delay in seconds, pNN or qX, "
                             f"got {text!r}") from None
        if not (math.isfinite(q) and 0.0 < q < 1.0):
            raise ValueError(f"--equalize: the quantile must be strictly between 0 and 1 "
                             f"(p1 … p99.9), got {text!r}")
        return "quantile", 0.0, q
    try:
        d = float(t)
    except ValueError:
        raise ValueError(f"--equalize: expected off, a delay in seconds (0.05), pNN (p99) or "
                         f"qX (q0.95), got {text!r}") from None
    if not (math.isfinite(d) and d > 0.0):
        raise ValueError(f"--equalize: a fixed target must be > 0 s, got {text!r}")
    return "fixed", d, DEFAULT_QUANTILE


def check_target_reachable(target: float, minimum: float, what: str = "the injected delay") -> None:
    """A fixed target below the smallest delay a command can have: one-line ValueError."""
    if target < minimum - 1e-12:
        raise ValueError(f"equalize target {target * 1e3:.3f} ms is below the minimum delay "
                         f"{minimum * 1e3:.3f} ms ({what}): every command would come late")


def check_learner_tau(mode: str, target: float, h: float, learner: dict) -> None:
    """An equalizer beside a learner told another τ: one-line ValueError.

    ``learner``: the learner's parameter overrides. A learner with ``delay_source: fixed``
    must be told τ = D/h (fixed mode); a quantile equalizer's D moves, so a fixed τ cannot
    follow it."""
    if mode == "off" or learner.get("delay_source") != "fixed":
        return
    if "fixed_delay_steps" not in learner:
        return
    tau = float(learner["fixed_delay_steps"])
    if mode == "quantile":
        raise ValueError(f"the quantile equalizer's D adapts, but the learner is told a fixed "
                         f"τ = {tau:g}: use a fixed --equalize target, or let the learner "
                         "measure (delay_source echo)")
    if abs(tau * h - target) > 1e-9:
        raise ValueError(f"the equalizer holds every command to D = {target * 1e3:g} ms "
                         f"(τ = {target / h:g}), but the learner is told τ = {tau:g} "
                         f"({tau * h * 1e3:g} ms)")


@dataclass
class EqualizerConfig:
    """The equalizer's parameters (seconds); ``validated`` checks them, one line each."""

    mode: str = "off"
    target: float = 0.0  # fixed: D; quantile: the starting D (0: the first estimate)
    quantile: float = DEFAULT_QUANTILE
    window: int = 200  # natural delays in the quantile estimate and the minimum
    rate: float = 0.02  # quantile: fraction of the gap to the estimate closed per command
    min_target: float = 0.0
    max_target: float = 0.5
    warmup: int = 20  # quantile: commands before D is set from the estimate

    def validated(self) -> EqualizerConfig:
        if self.mode not in EQUALIZE_MODES:
            raise ValueError(f"parameter 'equalize' must be one of {', '.join(EQUALIZE_MODES)}, "
                             f"got {self.mode!r}")
        for name in ("target", "min_target", "max_target"):
            v = finite_number(f"equalize_{name}", getattr(self, name))
            if v < 0:
                raise ValueError(f"parameter 'equalize_{name}' must be >= 0 s, got {v!r}")
        if self.mode == "fixed" and not self.target > 0:
            raise ValueError(f"parameter 'equalize_target' must be > 0 s with equalize: fixed, "
                             f"got {self.target!r}")
        if self.mode != "off":
            validate_quantile(self.quantile)
        if not self.min_target <= self.max_target:
            raise ValueError(f"parameter 'equalize_min_target' ({self.min_target!r}) must be <= "
                             f"'equalize_max_target' ({self.max_target!r})")
        if self.mode == "quantile" and self.target and not (
                self.min_target <= self.target <= self.max_target):
            raise ValueError(f"parameter 'equalize_target' ({self.target!r}) must lie in "
                             f"[equalize_min_target, equalize_max_target] = "
                             f"[{self.min_target!r}, {self.max_target!r}]")
        if not 0.0 < finite_number("equalize_rate", self.rate) <= 1.0:
            raise ValueError(f"parameter 'equalize_rate' must be in (0, 1], got {self.rate!r}")
        for name in ("window", "warmup"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"parameter 'equalize_{name}' must be an integer >= 1, "
                                 f"got {v!r}")
        return self


@dataclass
class EqualizerCounters:
    """What the equalizer did; ``late_*`` in ns."""

    commands: int = 0
    on_time: int = 0
    late: int = 0
    warmup: int = 0  # quantile mode before its first estimate: passed at the natural delay
    future_stamps: int = 0  # stamp ahead of the ready time (clocks out of step)
    late_max_ns: int = 0
    late_sum_ns: int = 0
    late_recent: deque = field(default_factory=lambda: deque(maxlen=1000))


def _quantile_ns(sorted_values: list[int], q: float) -> int:
    """The ``q`` quantile by linear interpolation (numpy's default), rounded to ns."""
    n = len(sorted_values)
    pos = q * (n - 1)
    i = int(math.floor(pos))
    j = min(i + 1, n - 1)
    return int(round(sorted_values[i] + (pos - i) * (sorted_values[j] - sorted_values[i])))


class Equalizer:
    """Release times of commands so that each acts at its stamp + D (module docstring)."""

    def __init__(self, config: EqualizerConfig) -> None:
        self.config = config.validated()
        c = self.config
        self.enabled = c.mode != "off"
        self._target_ns = int(round(c.target * NS_PER_S)) if c.target > 0 else None
        self._min_ns = int(round(c.min_target * NS_PER_S))
        self._max_ns = int(round(c.max_target * NS_PER_S))
        self._window: deque[int] = deque(maxlen=c.window)
        self._last_release_ns: int | None = None
        self.counters = EqualizerCounters()

    @property
    def target_ns(self) -> int | None:
        """The current D in ns (None: quantile mode before its first estimate)."""
        return self._target_ns

    @property
    def target(self) -> float:
        """The current D in seconds (NaN before the first estimate)."""
        return math.nan if self._target_ns is None else self._target_ns / NS_PER_S

    def measured_minimum_ns(self) -> int | None:
        """The smallest natural delay of the window (None: none yet)."""
        return min(self._window) if self._window else None

    def measured_quantile_ns(self) -> int | None:
        return (_quantile_ns(sorted(self._window), self.config.quantile)
                if self._window else None)

    def below_minimum(self) -> bool:
        """Whether D is below every natural delay of a full warm-up (every command late)."""
        low = self.measured_minimum_ns()
        return (self._target_ns is not None and low is not None
                and len(self._window) >= self.config.warmup and self._target_ns < low)

    def schedule(self, stamp_ns: int, ready_ns: int) -> int:
        """The release time of the command answering the state stamped ``stamp_ns`` that is
        ready to leave at ``ready_ns``; counts it (on time, late, warm-up)."""
        c, cnt = self.config, self.counters
        cnt.commands += 1
        natural = ready_ns - stamp_ns
        self._window.append(natural)
        target = self._target_ns
        if target is None:  # quantile mode, no estimate yet
            release = ready_ns
            cnt.warmup += 1
        elif natural < 0:  # the stamp is ahead of this clock: hold at most max_target
            cnt.future_stamps += 1
            release = min(stamp_ns + target, ready_ns + self._max_ns)
        elif natural > target:
            late = natural - target
            cnt.late += 1
            cnt.late_sum_ns += late
            cnt.late_max_ns = max(cnt.late_max_ns, late)
            cnt.late_recent.append(late)
            release = ready_ns
        else:
            cnt.on_time += 1
            release = stamp_ns + target
        if self._last_release_ns is not None and release < self._last_release_ns:
            release = self._last_release_ns
        self._last_release_ns = release
        if c.mode == "quantile":
            self._adapt()
        return release

    def _adapt(self) -> None:
        c = self.config
        if len(self._window) < c.warmup:
            return
        estimate = min(self._max_ns, max(self._min_ns, self.measured_quantile_ns()))
        if self._target_ns is None:
            self._target_ns = estimate
            return
        step = c.rate * (estimate - self._target_ns)
        self._target_ns = min(self._max_ns, max(self._min_ns,
                                                self._target_ns + int(round(step))))

    def shift(self, delta_ns: int) -> None:
        """The clock jumped by ``delta_ns``: the order constraint moves with it."""
        if self._last_release_ns is not None:
            self._last_release_ns += delta_ns

    def forget_order(self) -> None:
        """After a flush (everything held went out): no predecessor to wait for."""
        self._last_release_ns = None

    def lateness_summary(self) -> dict[str, float]:
        """Seconds: late count, fraction, mean/p99/max lateness (NaN without late commands)."""
        cnt = self.counters
        recent = sorted(cnt.late_recent)
        decided = cnt.on_time + cnt.late
        return {"late": cnt.late, "late_fraction": cnt.late / decided if decided else math.nan,
                "late_mean": cnt.late_sum_ns / cnt.late / NS_PER_S if cnt.late else math.nan,
                "late_p99": (_quantile_ns(recent, 0.99) / NS_PER_S) if recent else math.nan,
                "late_max": cnt.late_max_ns / NS_PER_S if cnt.late else math.nan}


def equalized_delays(delays, target: float):
    """Offline: the delays an equalizer at ``target`` makes of natural ``delays`` (seconds,
    a numpy array): ``max(d, D)`` (late ones stay late). The order constraint is not applied
    (i.i.d. draws have no predecessor); docs/RESULTS.md says so."""
    import numpy as np

    return np.maximum(np.asarray(delays, dtype=np.float64), float(target))
