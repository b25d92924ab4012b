"""The learner's journal: every call of the learner loop with the clock readings it used.

ROS-free. ``LearnerLoop`` (``core/live/learner_loop.py``) is a deterministic function of its calls
and of the clock readings it takes (the node clock for stamp checks and send times, the wall
clock for the watchdog and reset timeouts, ``perf_counter`` for compute times). The journal
records exactly those, one fixed-width entry per call, in the order the loop received them;
the joint states themselves are not repeated (they are in the bag, found by their stamp).
Feeding the same entries to a new loop (``replay``) reproduces the live learner bit for bit —
every decision that depended on wall-clock timing (an echo given up, a watchdog interrupt, a
reset given up, a clock jump, a run-time parameter change) is a recorded entry, not re-derived.

On the wire (``learner/journal``, ``std_msgs/Int64MultiArray``) a message is a flat array of
entries of ``WIDTH`` int64: a ``HEAD`` entry (message sequence number, the agent's update count
and episode before the message's first call), then the calls. Times are integer nanoseconds on
the clock named below; floats (run-time parameters) are their IEEE-754 bits.

============ ===================================================================================
code         fields (a, b, c, d, e)
============ ===================================================================================
HEAD         seq, updates, episode, entries in this message, 0
STATE        stamp, node clock of the stamp check, action (≥ 0 sent, ``NO_ACTION``,
             ``EPISODE_END``), send (or episode-end) time on the node clock, compute ns
ECHO         command stamp, effect instant, node clock of the check, 0, 0
SILENCE      0 … (the watchdog interrupted the episode: no state for ``state_timeout``)
RESET        outcome (``RESET_DONE``, ``RESET_FAILED``, ``RESET_GIVEN_UP``,
             ``RESET_UNAVAILABLE``), 0 …
CLOCK_JUMP   jump (ns, negative) …
PARAMETER    parameter code (``PARAMETER_CODES``), value bits, 0 …
ARM          1 armed / 0 disarmed, reason code (``DISARM_REASONS``), 0 …
============ ===================================================================================
"""

from __future__ import annotations

import struct
from array import array
from dataclasses import dataclass, field

import numpy as np

WIDTH = 6

HEAD, STATE, ECHO, SILENCE, RESET, CLOCK_JUMP, PARAMETER, ARM = range(1, 9)
CODE_NAMES = {HEAD: "head", STATE: "state", ECHO: "echo", SILENCE: "silence", RESET: "reset",
              CLOCK_JUMP: "clock_jump", PARAMETER: "parameter", ARM: "arm"}

NO_ACTION = -1     # the state was dropped, ignored, or not a control instant
EPISODE_END = -2   # the state ended the episode: nothing sent, the episode finished at ``d``

RESET_DONE, RESET_FAILED, RESET_GIVEN_UP, RESET_UNAVAILABLE = range(1, 5)
PARAMETER_CODES = {"alpha": 1, "epsilon": 2, "train": 3}
PARAMETER_NAMES = {v: k for k, v in PARAMETER_CODES.items()}
DISARM_REASONS = ("service", "estop", "position_limit", "speed_limit", "error", "silence")


def float_bits(value: float) -> int:
    """The IEEE-754 bits of ``value`` as a signed int64 (exact round trip)."""
    return struct.unpack("<q", struct.pack("<d", float(value)))[0]


def bits_float(bits: int) -> float:
    return struct.unpack("<d", struct.pack("<q", int(bits)))[0]


class JournalWriter:
    """Collects entries; ``take`` returns one message's data (HEAD first) and starts anew."""

    def __init__(self, enabled: bool = True) -> None:
        self._entries = array("q")
        self.seq = 0
        self._head = (0, 0)
        self.enabled = enabled  # False: a replay, whose own journal nobody reads

    def add(self, code: int, a: int = 0, b: int = 0, c: int = 0, d: int = 0, e: int = 0) -> int:
        """Append an entry; returns its position (for ``fill``)."""
        if not self.enabled:
            return 0
        at = len(self._entries)
        self._entries.extend((code, a, b, c, d, e))
        return at

    def fill(self, at: int, c: int, d: int = 0, e: int = 0) -> None:
        """Set fields c..e of the entry at ``at`` (known only once the call has run)."""
        if not self.enabled:
            return
        self._entries[at + 3], self._entries[at + 4], self._entries[at + 5] = c, d, e

    def mark(self, updates: int, episode: int) -> None:
        """The learner's counters before the next entry (taken into the next HEAD)."""
        if not self._entries:
            self._head = (updates, episode)

    def __len__(self) -> int:
        return len(self._entries) // WIDTH

    def take(self) -> array | None:
        """The data of the next journal message, or None when nothing was recorded."""
        if not self._entries:
            return None
        n = len(self)
        out = array("q", (HEAD, self.seq, self._head[0], self._head[1], n, 0))
        out.extend(self._entries)
        self.seq += 1
        self._entries = array("q")
        return out


@dataclass
class JournalGaps:
    """What a journal read from a bag lacks: messages missing by sequence number."""

    messages: int = 0
    missing_messages: int = 0
    first_seq: int | None = None
    bad_messages: int = 0
    warnings: list[str] = field(default_factory=list)


def join_messages(datas: list[np.ndarray]) -> tuple[np.ndarray, JournalGaps]:
    """The entries of journal messages (each a flat int64 array), HEADs checked and removed,
    in the learner's order (by sequence number: a recorder's receive times may reorder them);
    gaps in the sequence numbers are counted (a recorder that lost messages)."""
    gaps = JournalGaps()
    chunks: list[np.ndarray] = []
    last_seq: int | None = None
    good = []
    for data in datas:
        data = np.asarray(data, np.int64)
        if data.size < WIDTH or data.size % WIDTH or data[0] != HEAD \
                or data[4] != data.size // WIDTH - 1:
            gaps.bad_messages += 1
            continue
        good.append(data)
    good.sort(key=lambda d: int(d[1]))
    for data in good:
        seq = int(data[1])
        if seq == last_seq:
            continue  # the same message twice (a bag merged with itself)
        if last_seq is None:
            gaps.first_seq = seq
        elif seq != last_seq + 1:
            gaps.missing_messages += max(0, seq - last_seq - 1)
        last_seq = seq
        gaps.messages += 1
        chunks.append(data[WIDTH:].reshape(-1, WIDTH))
    if gaps.first_seq:
        gaps.warnings.append(f"the journal starts at message {gaps.first_seq}: the recorder "
                             "started after the learner, so the replay starts from a learner "
                             "that had already run")
    if gaps.missing_messages:
        gaps.warnings.append(f"{gaps.missing_messages} journal messages are missing: the replay "
                             "cannot equal the live learner exactly")
    if gaps.bad_messages:
        gaps.warnings.append(f"{gaps.bad_messages} journal messages are malformed and skipped")
    entries = np.concatenate(chunks) if chunks else np.zeros((0, WIDTH), np.int64)
    return entries, gaps
