"""Simulation time for the simulator node: the sim-time mapping, the tick grid, period jitter.

ROS-free (no rclpy) so the timing rules are unit-tested without DDS. All instants are integer
nanoseconds.

* ``SimClock`` maps a base clock onto sim time, ``sim = sim0 + rtf·(base − base0)``. At
  ``real_time_factor`` 1 the base is the system clock (``time.time_ns``, the clock ROS nodes use
  without ``use_sim_time``) and sim time *is* that clock, so stamps compare directly with the
  receive times of other nodes. At any other factor the base is the steady clock
  (``time.monotonic_ns``, immune to clock steps) and sim time starts at the system time of the
  node's start, running ``rtf`` times as fast; the node then publishes ``/clock``.
* ``TickSchedule`` is the merged grid of state ticks (every ``publish_period``) and ``/clock``
  ticks (every ``clock_period``, sim time) from a common origin; late wake-ups skip missed ticks
  instead of bursting them out.
* ``sleep_until`` waits for an absolute base-clock deadline: ``time.sleep`` to ``spin_margin``
  before it, then a short busy wait, which is what makes the period regular (a plain sleep wakes
  0.1–0.5 ms late with a long tail on a loaded machine).
* ``JitterStats`` accumulates ``|period − h|`` of the real publish instants in a 1 µs histogram,
  so percentiles over a run of any length cost constant memory.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

NS_PER_S = 1_000_000_000


def seconds_to_ns(seconds: float) -> int:
    """Float seconds → integer nanoseconds (rounded to the nearest)."""
    return int(round(seconds * NS_PER_S))


def ns_to_seconds(ns: int) -> float:
    """Integer nanoseconds → float seconds."""
    return ns / NS_PER_S


class SimClock:
    """Sim time from a base clock: ``sim = sim0 + rtf·(base − base0)`` (integer ns).

    ``base_ns`` and ``sim0_ns`` are for tests; by default the base is the system clock at
    ``rtf == 1`` (sim time = system time) and the steady clock otherwise, with sim time starting
    at the system time of construction.
    """

    def __init__(self, real_time_factor: float = 1.0,
                 base_ns: Callable[[], int] | None = None, sim0_ns: int | None = None) -> None:
        if not (math.isfinite(real_time_factor) and real_time_factor > 0):
            raise ValueError(f"parameter 'real_time_factor' must be a finite number > 0, "
                             f"got {real_time_factor!r}")
        self.rtf = float(real_time_factor)
        self.identity = self.rtf == 1.0 and base_ns is None and sim0_ns is None
        if base_ns is None:
            base_ns = time.time_ns if self.rtf == 1.0 else time.monotonic_ns
        self.base_ns = base_ns
        self.base0_ns = int(base_ns())
        if sim0_ns is None:
            sim0_ns = self.base0_ns if self.identity else time.time_ns()
        self.sim0_ns = int(sim0_ns)

    @property
    def publishes_clock(self) -> bool:
        """Whether sim time differs from the system clock, so ``/clock`` must be published."""
        return not self.identity

    def to_sim(self, base_ns: int) -> int:
        """Sim time at base-clock instant ``base_ns``."""
        if self.identity:
            return int(base_ns)
        return self.sim0_ns + int(round(self.rtf * (base_ns - self.base0_ns)))

    def to_base(self, sim_ns: int) -> int:
        """Base-clock instant at which sim time reaches ``sim_ns`` (the inverse of ``to_sim``)."""
        if self.identity:
            return int(sim_ns)
        return self.base0_ns + int(math.ceil((sim_ns - self.sim0_ns) / self.rtf))

    def now_ns(self) -> int:
        """The current sim time."""
        return self.to_sim(self.base_ns())

    def wall_seconds(self, sim_seconds: float) -> float:
        """How long ``sim_seconds`` of sim time last on the base clock."""
        return sim_seconds / self.rtf


def sleep_until(deadline_ns: int, now_ns: Callable[[], int], spin_margin_ns: int = 0,
                stop: threading.Event | None = None, max_chunk_ns: int = 100_000_000) -> bool:
    """Block until ``now_ns() >= deadline_ns``; False if ``stop`` got set first.

    Sleeps in chunks of at most ``max_chunk_ns`` (so ``stop`` is noticed within that), wakes
    ``spin_margin_ns`` early and busy-waits the rest for a precise wake-up.
    """
    while True:
        if stop is not None and stop.is_set():
            return False
        remaining = deadline_ns - now_ns()
        if remaining <= 0:
            return True
        if remaining > spin_margin_ns:
            time.sleep(min(remaining - spin_margin_ns, max_chunk_ns) / NS_PER_S)
            continue
        while now_ns() < deadline_ns:
            pass
        return True


@dataclass(frozen=True)
class Tick:
    """One instant of the tick grid: publish the state and/or ``/clock`` at sim time ``t_ns``."""

    t_ns: int
    state: bool
    clock: bool


class TickSchedule:
    """State ticks at ``origin + k·period`` merged with clock ticks at ``origin + j·clock_period``.

    ``next_tick()`` gives the next instant without consuming it; ``consume(now)`` returns the
    tick to act on and moves past it. A state tick always carries a ``/clock`` update too (when
    clock ticks are enabled), so the clock never lags a published state.

    A late wake-up (the tick thread did not get the CPU in time) still returns the missed state
    ticks one by one, oldest first, as long as they are at most ``catch_up_ns`` old: a real
    sensor samples at exact instants and only its transport is late, so the learner sees every
    measurement, stamped when it was taken (the plant integrates lazily, so the state at a past
    tick is still exact). Older ticks are skipped (counted in ``skipped``), which bounds the
    burst after a long stall; ``catch_up_ns`` = 0 always jumps to the latest due tick. Clock
    ticks that a state tick made obsolete are dropped; the returned instants never decrease.
    Integer arithmetic: the k-th state tick is exactly ``origin + k·period``.
    """

    def __init__(self, origin_ns: int, period_ns: int, clock_period_ns: int | None = None,
                 catch_up_ns: int = 0) -> None:
        if period_ns <= 0:
            raise ValueError(f"period_ns must be > 0, got {period_ns}")
        if clock_period_ns is not None and clock_period_ns <= 0:
            raise ValueError(f"clock_period_ns must be > 0, got {clock_period_ns}")
        if catch_up_ns < 0:
            raise ValueError(f"catch_up_ns must be >= 0, got {catch_up_ns}")
        self.catch_up_ns = int(catch_up_ns)
        self.origin_ns = int(origin_ns)
        self.period_ns = int(period_ns)
        self.clock_period_ns = None if clock_period_ns is None else int(clock_period_ns)
        self._k = 0
        self._j = 0
        self.skipped = 0

    def _state_t(self) -> int:
        return self.origin_ns + self._k * self.period_ns

    def _clock_t(self) -> int | None:
        if self.clock_period_ns is None:
            return None
        return self.origin_ns + self._j * self.clock_period_ns

    def next_tick(self) -> Tick:
        """The next instant of the grid (a state tick also updates the clock, if enabled)."""
        ts, tc = self._state_t(), self._clock_t()
        if tc is None:
            return Tick(ts, True, False)
        if ts <= tc:
            return Tick(ts, True, True)
        return Tick(tc, False, True)

    def consume(self, now_ns: int) -> Tick:
        """The tick to act on at ``now_ns`` (the latest due one of its kind); advance past it."""
        ts, tc = self._state_t(), self._clock_t()
        if tc is None or ts <= tc or ts <= now_ns:
            k_due = max(self._k, (now_ns - self.origin_ns) // self.period_ns)
            # The oldest tick still within catch_up_ns of now: ceil((now − window − origin)/h).
            k_oldest = -((self.origin_ns + self.catch_up_ns - now_ns) // self.period_ns)
            k = min(k_due, max(self._k, k_oldest))
            self.skipped += k - self._k
            self._k = k + 1
            t = self.origin_ns + k * self.period_ns
            if tc is not None:
                # Clock ticks up to this state tick are covered by the clock update it carries.
                self._j = max(self._j, (t - self.origin_ns) // self.clock_period_ns + 1)
            return Tick(t, True, tc is not None)
        j_due = max(self._j, (now_ns - self.origin_ns) // self.clock_period_ns)
        self._j = j_due + 1
        return Tick(self.origin_ns + j_due * self.clock_period_ns, False, True)


class JitterStats:
    """``|period − h|`` of successive events in a 1 µs histogram; percentiles over the whole run.

    ``add(t_ns)`` takes the instant of each event (any monotonic ns clock). Deviations beyond
    ``max_us`` land in the last bin (``max`` stays exact).
    """

    def __init__(self, period_ns: int, max_us: int = 100_000) -> None:
        self.period_ns = int(period_ns)
        self._hist = np.zeros(max_us + 1, dtype=np.int64)
        self._max_us = max_us
        self._last: int | None = None
        self.count = 0
        self.max_ns = 0
        self._sum_period_ns = 0

    def add(self, t_ns: int) -> None:
        """Record one event at ``t_ns``; the first one only starts the series."""
        if self._last is not None:
            period = t_ns - self._last
            dev = abs(period - self.period_ns)
            self._hist[min(dev // 1000, self._max_us)] += 1
            self.count += 1
            self._sum_period_ns += period
            if dev > self.max_ns:
                self.max_ns = dev
        self._last = t_ns

    def percentile_us(self, q: float) -> float:
        """The ``q``-th percentile (0–100) of ``|period − h|`` in µs (1 µs bins; NaN if empty)."""
        cum = np.cumsum(self._hist)  # its own total: consistent even while another thread adds
        total = int(cum[-1])
        if total == 0:
            return math.nan
        need = max(1, math.ceil(q / 100.0 * total))
        return float(min(int(np.searchsorted(cum, need)), self._max_us))

    @property
    def mean_period_s(self) -> float:
        """Mean measured period in seconds (NaN if empty)."""
        return math.nan if self.count == 0 else self._sum_period_ns / self.count / NS_PER_S

    def summary(self) -> dict[str, float]:
        """``count``, ``p50_us``, ``p99_us``, ``max_us``, ``mean_period_s``."""
        return {
            "count": float(self.count),
            "p50_us": self.percentile_us(50),
            "p99_us": self.percentile_us(99),
            "max_us": self.max_ns / 1000.0,
            "mean_period_s": self.mean_period_s,
        }
