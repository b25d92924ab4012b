"""Which joint states the learner acts on: its own control period, whatever the state rate.

A ros2_control arm publishes ``joint_states`` at the controller manager's rate (100–1000 Hz);
the learner acts every ``control_period`` h. Control instants lie on a grid ``c_i = c_0 + i·h``
anchored at the first state (integer nanoseconds: no drift). The state the learner acts on for
instant ``c_i`` is the **first state stamped at or after ``c_i − tol``** (below) — acted on the
moment it arrives. Waiting for "the latest state at or before ``c_i``" would need the next state
to know there is no later one, adding a state period of latency to every command, and a timer
aligned to the stamps would add the timer's wake-up jitter and a second clock; with the states
on the controller's grid (h a multiple of the state period, as at 500 Hz and h = 50 ms) the
first state at or after ``c_i`` *is* the state at ``c_i``. The step's stamp is that state's own
stamp, so delays stay measured from the real measurement instant.

"At or after" has a tolerance ``tol = min(h/4, ½ · the last state spacing)``: half a state
period at high rates (so the state on the instant is taken, not the one before), a quarter of h
when states come once per period with jittered stamps (49.7 ms after the last one is still the
next instant's state).

A gap in the states longer than ``h + tol`` (sensor, bus or DDS outage) is a missed step: the
sampler reports it and re-anchors the grid at the state after the gap, which starts a fresh step
sequence; the learner must make no TD update across the gap."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Sample:
    """The sampler's verdict on one state."""

    control: bool
    """Act on this state (a control instant)."""
    missed_steps: int = 0
    """Control steps lost to a gap just before this state (0: none)."""
    stale: bool = False
    """Stamped at or before the previous state: out of order or repeated (drop it)."""


class ControlSampler:
    """Control instants every ``period_ns`` from a stream of state stamps (ns, ascending)."""

    def __init__(self, period_ns: int) -> None:
        if period_ns <= 0:
            raise ValueError(f"control_period must be > 0, got {period_ns} ns")
        self.period_ns = int(period_ns)
        self._next_ns: int | None = None
        self._last_ns: int | None = None
        self._spacing_ns: int | None = None
        self._served: int | None = None  # the instant the last control state served
        self.control_steps = 0
        self.missed_steps = 0
        self.gaps = 0

    def unserved(self) -> None:
        """The last state taken as a control instant could not be used (a malformed message):
        the next state serves that instant instead."""
        if self._served is not None:
            self._next_ns, self.control_steps = self._served, self.control_steps - 1
            self._served = None

    def reset(self) -> None:
        """Forget the grid: the next state is a control instant (e.g. after a clock jump)."""
        self._next_ns = self._last_ns = self._spacing_ns = None

    def offer(self, stamp_ns: int) -> Sample:
        """Classify the state stamped ``stamp_ns``; stamps not after the last one are ignored."""
        stamp_ns = int(stamp_ns)
        last = self._last_ns
        self._served = None
        if last is not None and stamp_ns <= last:
            return Sample(False, stale=True)
        self._last_ns = stamp_ns
        h = self.period_ns
        tol = h // 4 if self._spacing_ns is None else min(h // 4, self._spacing_ns // 2)
        if last is not None:
            self._spacing_ns = stamp_ns - last
        if last is not None and stamp_ns - last > h + tol:
            # no state for longer than a control period: the steps in between are lost
            missed = max(1, (stamp_ns - self._next_ns) // h) if self._next_ns is not None else 1
            self.missed_steps += missed
            self.gaps += 1
            self._served = stamp_ns
            self._next_ns = stamp_ns + h
            self.control_steps += 1
            return Sample(True, missed)
        if self._next_ns is None or stamp_ns >= self._next_ns - tol:
            if self._next_ns is None:
                self._next_ns = stamp_ns
            self._served = self._next_ns
            # the grid, not this stamp, sets the next instant (a late state does not shift it)
            self._next_ns += h * (1 + max(0, stamp_ns - self._next_ns) // h)
            self.control_steps += 1
            return Sample(True)
        return Sample(False)
