"""Release schedule of the delay node: when each held message leaves, and which ones are dropped.

ROS-free so the timing rules are unit-tested without DDS. Times are integer nanoseconds of
whatever clock the caller uses (the node clock, /clock under ``use_sim_time``, or the steady wall
clock); the queue never reads a clock itself.

Rules (the node's parameters map 1:1 onto them):

* A message received at ``t`` is due at ``t + max(0, delay + u)``, ``u ~ Uniform[-jitter,
  +jitter]`` (drawn per message; the total is clipped at 0, so for ``jitter > delay`` the
  distribution has a point mass at 0).
* ``keep_order`` (default): a message is never due before its predecessor (its release time is
  raised to the predecessor's), so jitter delays but never reorders; ties leave in arrival order.
  Without it, jitter may reorder messages.
* ``drop_probability``: each received message is dropped at random (Bernoulli, at receipt,
  before it takes a queue slot).
* ``max_queue``: at most that many messages are held; a new message that finds the queue full
  evicts the **oldest held** (earliest received) one, like a KEEP_LAST history: for control
  the freshest data matters most. Evictions are counted in ``dropped_overflow``.
* Changing ``delay``/``jitter``/``drop_probability`` affects messages received afterwards only;
  already scheduled ones keep their release time.
* ``seed`` >= 0 makes the jitter and drop draws reproducible; -1 seeds from the OS.
"""

from __future__ import annotations

import heapq
import math
import random
from collections import deque
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from delay_rl_ros.core.validation import finite_number

T = TypeVar("T")

NS_PER_S = 1_000_000_000


def validate_delay(value: Any, name: str = "delay") -> float:
    """Seconds >= 0 (finite); raises ValueError naming the parameter."""
    value = finite_number(name, value)
    if value < 0.0:
        raise ValueError(f"parameter '{name}' must be >= 0 s, got {value!r}")
    return value


def validate_probability(value: Any, name: str = "drop_probability") -> float:
    """A probability in [0, 1]; raises ValueError naming the parameter."""
    value = finite_number(name, value)
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"parameter '{name}' must be in [0, 1], got {value!r}")
    return value


def validate_max_queue(value: Any, name: str = "max_queue") -> int:
    """A whole number of messages >= 1; raises ValueError naming the parameter."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"parameter '{name}' must be an integer >= 1, got {value!r}")
    return value


def validate_seed(value: Any, name: str = "seed") -> int:
    """-1 (random) or a non-negative integer; raises ValueError naming the parameter."""
    if isinstance(value, bool) or not isinstance(value, int) or value < -1:
        raise ValueError(f"parameter '{name}' must be -1 (random) or an integer >= 0, "
                         f"got {value!r}")
    return value


def seconds_to_ns(seconds: float) -> int:
    """Float seconds → integer nanoseconds (rounded)."""
    return int(round(seconds * NS_PER_S))


def _seconds_stored_in_ns(name: str, doc: str) -> property:
    """A property in seconds kept as integer nanoseconds in ``_<name>_ns``; its setter
    validates like ``validate_delay``."""
    attr = f"_{name}_ns"

    def get(self) -> float:
        return getattr(self, attr) / NS_PER_S

    def set_(self, value: float) -> None:
        setattr(self, attr, seconds_to_ns(validate_delay(value, name)))

    return property(get, set_, doc=doc)


@dataclass
class DelayCounters:
    """What happened to the messages handed to the queue."""

    received: int = 0
    relayed: int = 0
    dropped_random: int = 0
    dropped_overflow: int = 0


class DelayQueue(Generic[T]):
    """Holds messages until their release time; see the module docstring for the rules."""

    def __init__(self, delay: float = 0.0, jitter: float = 0.0, drop_probability: float = 0.0,
                 max_queue: int = 1000, keep_order: bool = True, seed: int = -1) -> None:
        self.delay = delay
        self.jitter = jitter
        self.drop_probability = drop_probability
        self.max_queue = validate_max_queue(max_queue)
        self.keep_order = bool(keep_order)
        seed = validate_seed(seed)
        self._rng = random.Random(None if seed == -1 else seed)
        self.counters = DelayCounters()
        # heap of [release_ns, seq, item]; entries whose seq is not in _alive are evicted
        # tombstones that are discarded when they reach the top.
        self._heap: list[list] = []
        self._alive: set[int] = set()
        self._arrival: deque[int] = deque()  # seqs in arrival order (may hold released ones)
        self._seq = 0
        self._last_release_ns: int | None = None

    # -- parameters (validated; apply to messages received afterwards) --------------------------
    delay = _seconds_stored_in_ns("delay", "Mean delay, seconds.")
    jitter = _seconds_stored_in_ns("jitter", "Half-width of the uniform jitter, seconds.")

    @property
    def drop_probability(self) -> float:
        return self._drop_p

    @drop_probability.setter
    def drop_probability(self, value: float) -> None:
        self._drop_p = validate_probability(value, "drop_probability")

    # -- queue -----------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._alive)

    def push(self, item: T, now_ns: int, adjust=None) -> int | None:
        """Take a message received at ``now_ns``; its release time, or None if dropped at random.

        If the queue is full the oldest held message is evicted (counted as overflow).
        ``adjust`` (the equalizer's ``schedule`` bound to the message's stamp): maps the release
        time the delay and jitter give to the one used (before the order rule).
        """
        c = self.counters
        c.received += 1
        if self._drop_p > 0.0 and self._rng.random() < self._drop_p:
            c.dropped_random += 1
            return None
        wait = self._delay_ns
        if self._jitter_ns > 0:
            wait += round(self._rng.uniform(-self._jitter_ns, self._jitter_ns))
        release = now_ns + max(0, wait)
        if adjust is not None:
            release = adjust(release)
        if self.keep_order and self._last_release_ns is not None:
            release = max(release, self._last_release_ns)
        if len(self._alive) >= self.max_queue:
            self._evict_oldest()
        self._last_release_ns = release
        seq = self._seq
        self._seq += 1
        heapq.heappush(self._heap, [release, seq, item])
        self._alive.add(seq)
        self._arrival.append(seq)
        return release

    def _evict_oldest(self) -> None:
        while self._arrival[0] not in self._alive:
            self._arrival.popleft()
        self._alive.discard(self._arrival.popleft())
        self.counters.dropped_overflow += 1

    def _discard_tombstones(self) -> None:
        heap = self._heap
        while heap and heap[0][1] not in self._alive:
            heapq.heappop(heap)

    def next_release_ns(self) -> int | None:
        """Release time of the next held message, or None when the queue is empty."""
        self._discard_tombstones()
        return self._heap[0][0] if self._heap else None

    def pop_due(self, now_ns: int) -> list[tuple[int, T]]:
        """Remove and return ``(release_ns, item)`` of every message due at ``now_ns``, in order."""
        out: list[tuple[int, T]] = []
        heap = self._heap
        while heap and heap[0][0] <= now_ns:
            release, seq, item = heapq.heappop(heap)
            if seq in self._alive:
                self._alive.discard(seq)
                out.append((release, item))
        arrival = self._arrival
        while arrival and arrival[0] not in self._alive:
            arrival.popleft()
        self.counters.relayed += len(out)
        return out

    def cap_pending(self, cap_ns: int) -> int:
        """Bring every held message due after ``cap_ns`` forward to ``cap_ns`` (ties leave in
        arrival order): a zero-torque command flushes what the equalizer holds, so nothing
        older acts after it. How many were moved."""
        moved = 0
        for entry in self._heap:
            if entry[0] > cap_ns and entry[1] in self._alive:
                entry[0] = cap_ns
                moved += 1
        if moved:
            heapq.heapify(self._heap)
        if self._last_release_ns is not None:
            self._last_release_ns = min(self._last_release_ns, cap_ns)
        return moved

    def shift(self, delta_ns: int) -> None:
        """Move every pending release time by ``delta_ns`` (the clock jumped by that much).

        Keeps the remaining wait of each held message when, e.g., a simulator resets /clock.
        """
        for entry in self._heap:
            entry[0] += delta_ns
        if self._last_release_ns is not None:
            self._last_release_ns += delta_ns

    def clear(self) -> int:
        """Forget every held message (counted as overflow drops); how many were held."""
        n = len(self._alive)
        self.counters.dropped_overflow += n
        self._heap.clear()
        self._alive.clear()
        self._arrival.clear()
        return n


class LatenessStats:
    """Release error (actual − scheduled, ns) over the last ``window`` releases: p50/p99/max."""

    def __init__(self, window: int = 1000) -> None:
        self._buf: deque[int] = deque(maxlen=window)
        self.count = 0

    def add(self, lateness_ns: int) -> None:
        self._buf.append(lateness_ns)
        self.count += 1

    def summary(self) -> dict[str, float]:
        """Seconds: ``p50``, ``p99``, ``max`` of the window (NaN when empty), and ``n``."""
        if not self._buf:
            return {"p50": math.nan, "p99": math.nan, "max": math.nan, "n": 0}
        data = sorted(self._buf)
        n = len(data)

        def q(p: float) -> float:
            return data[min(n - 1, int(math.ceil(p * n)) - 1)] / NS_PER_S

        return {"p50": q(0.5), "p99": q(0.99), "max": data[-1] / NS_PER_S, "n": n}


class WakeMargin:
    """How early a sleeping release thread should wake: p90 of its recent oversleeps, capped.

    Timed waits on this kind of machine wake 0.1–0.5 ms late; waking that much early and
    spinning the rest puts releases within tens of µs of their due time at a small CPU cost.
    """

    def __init__(self, cap_ns: int, window: int = 50) -> None:
        self.cap_ns = max(0, int(cap_ns))
        self._buf: deque[int] = deque(maxlen=window)
        self._margin = self.cap_ns // 2

    def add(self, oversleep_ns: int) -> None:
        """Record one wake-up that came ``oversleep_ns`` after the requested instant."""
        self._buf.append(max(0, oversleep_ns))
        data = sorted(self._buf)
        self._margin = min(self.cap_ns, data[int(0.9 * (len(data) - 1))])

    def margin_ns(self) -> int:
        return self._margin


# ------------------------------------------------------------------------------- the node's
# parameters: delay_node's table (name → (default, description)); the ones in
# RUNTIME_VALIDATORS may change at run time
PARAMETERS: dict[str, tuple[Any, str]] = {
    "input_topic": ("input", "Topic to relay from (relative: remappable)."),
    "output_topic": ("output", "Topic to relay to (relative: remappable)."),
    "type": ("", "Explicit message type, e.g. 'sensor_msgs/msg/JointState', used when no "
             "publisher exists yet; empty = take it from the input topic's publishers."),
    "delay": (0.0, "Mean added delay [s] >= 0; settable at run time (applies to messages "
              "received afterwards)."),
    "jitter": (0.0, "Jitter half-width [s] >= 0: each message waits delay + U(-jitter, "
               "+jitter), clipped at >= 0; settable at run time."),
    "drop_probability": (0.0, "Probability in [0, 1] that a received message is dropped; "
                         "settable at run time."),
    "keep_order": (True, "True: a message never leaves before its predecessor (jitter "
                   "delays, never reorders). False: jitter may reorder."),
    "max_queue": (1000, "Messages held at most; when full, a new message evicts the OLDEST "
                  "held one (counted as dropped_overflow)."),
    "seed": (-1, "Seed of the jitter/drop random draws (-1: random from the OS)."),
    "use_wall_clock": (False, "Schedule on the steady wall clock instead of the node clock "
                       "(which follows /clock under use_sim_time)."),
    "release_thread": (True, "Release from a dedicated thread sleeping until each message is "
                       "due (sub-ms precise) when the schedule clock is the wall/system clock; "
                       "false, or use_sim_time, uses a re-armed ROS timer on the node clock."),
    "release_spin_max": (0.001, "Release thread: wake up to this much [s] before a message "
                         "is due and yield-spin the rest; the margin adapts to the measured "
                         "wake-up lateness (p90), this caps it. 0 = never spin."),
    "thread_priority": (0, "SCHED_FIFO priority (1-99) of the release thread, so releases keep "
                        "time on a loaded machine; 0 = normal scheduling (without the "
                        "permission the node warns and runs on)."),
    "qos_depth": (10, "KEEP_LAST depth of the input subscription and output publisher."),
    "discovery_period": (0.2, "Seconds between looks for a publisher on input_topic while "
                         "none has been found."),
    "diagnostics_period": (1.0, "Seconds between /diagnostics messages (0 disables)."),
    # the equalizer (core/timing/equalizer.py): each command acts at its state's stamp + D
    "equalize": ("off", "off | fixed | quantile: hold each stamped message (JointState "
                 "command) until its header stamp + D (a play-back buffer); a message ready "
                 "after that deadline leaves at once and is counted late."),
    "equalize_target": (0.0, "fixed: D [s] > 0; quantile: the starting D (0: the first "
                        "estimate)."),
    "equalize_quantile": (0.99, "quantile: D follows this quantile of the measured delay "
                          "(stamp to ready), strictly in (0, 1)."),
    "equalize_window": (200, "quantile: measured delays in the estimate (and the minimum)."),
    "equalize_rate": (0.02, "quantile: fraction of the gap to the estimate D closes per "
                      "message, in (0, 1] (slow adaptation)."),
    "equalize_min_target": (0.0, "quantile: lower bound of D [s]."),
    "equalize_max_target": (0.5, "quantile: upper bound of D [s]; also the longest a message "
                            "stamped ahead of the clock is held."),
    "equalize_warmup": (20, "quantile: messages measured before D is first set."),
    "output_format": ("same", "same (relay the bytes) | float64_multi_array (equalize on a "
                      "JointState input: publish its effort as std_msgs/Float64MultiArray, "
                      "the ros2_control effort controller's command)."),
}

RUNTIME_VALIDATORS = {
    "delay": lambda v: validate_delay(v, "delay"),
    "jitter": lambda v: validate_delay(v, "jitter"),
    "drop_probability": lambda v: validate_probability(v, "drop_probability"),
}


def positive_seconds(name: str, value: Any, allow_zero: bool = False) -> float:
    """A parameter in seconds: > 0 (or >= 0), else a one-line ValueError naming it."""
    value = validate_delay(value, name)
    if not (value >= 0.0 if allow_zero else value > 0.0):
        raise ValueError(f"parameter '{name}' must be {'>= 0' if allow_zero else '> 0'}, "
                         f"got {value!r}")
    return value
