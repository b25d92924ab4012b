"""Feeding a recorded journal back to a ``LearnerLoop`` (``learn-from-bag``): the same calls
with the recorded clock readings, hence the same learner bit for bit.

Apart from ``learner_loop`` because it is the loop's other caller (besides the node), not the
loop; ``learner_loop`` re-exports ``replay`` and ``ReplayResult`` for their old import path.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from delay_rl_ros.core.live import journal

if TYPE_CHECKING:  # learner_loop imports this module
    from delay_rl_ros.core.live.learner_loop import LearnerLoop


@dataclass
class ReplayResult:
    """What feeding a journal did, and what the loop published on the way."""

    calls: int = 0
    states: int = 0
    commands: int = 0
    missing_states: int = 0       # STATE entries whose joint state the bag lacks
    missing_commanded: int = 0    # … of which the live learner answered
    effective: dict[int, np.ndarray] = field(default_factory=dict)  # stamp ns → â_k
    delays: list[float] = field(default_factory=list)  # each published delay estimate, in order
    episode_returns: list[float] = field(default_factory=list)


def replay(loop: LearnerLoop, entries: np.ndarray,
           state_of: Callable[[int], tuple[Sequence[str], Sequence[float], Sequence[float],
                                           Sequence[float]] | None]
           ) -> ReplayResult:
    """Feed a journal's entries (``journal.join_messages``) to ``loop`` (built with ``io``
    None): the same calls with the recorded clock readings. ``state_of(stamp_ns)`` gives the
    recorded joint state (names, position, velocity, effort), or None if the bag lacks it."""
    res = ReplayResult()
    out = loop.out
    for row in np.asarray(entries, np.int64).tolist():
        code, fields = row[0], row[1:]
        res.calls += 1
        if code == journal.STATE:
            msg = state_of(fields[0])
            if msg is None:
                res.missing_states += 1
                res.missing_commanded += fields[2] != journal.NO_ACTION
                continue
            res.states += 1
            res.commands += fields[2] >= 0
            loop.state(fields[0], *msg, recorded=fields)
        elif code == journal.ECHO:
            loop.echo(fields[0], fields[1], recorded=fields)
        elif code == journal.SILENCE:
            loop._mark()
            loop.journal.add(journal.SILENCE)
            loop.silence()
        elif code == journal.RESET:
            loop.reset_result(fields[0])
        elif code == journal.CLOCK_JUMP:
            loop.clock_jumped(fields[0])
        elif code == journal.PARAMETER:
            name = journal.PARAMETER_NAMES[fields[0]]
            value = journal.bits_float(fields[1])
            loop.set_parameters({name: bool(value) if name == "train" else value})
        elif code == journal.ARM:
            loop.arm(bool(fields[0]), journal.DISARM_REASONS[fields[1]])
        for stamp_ns, effective in out.effective:
            res.effective[stamp_ns] = effective
        if out.delay is not None:
            res.delays.append(out.delay)
        res.episode_returns.extend(r for _e, r, _g in out.episodes)
        out.clear()
    return res
