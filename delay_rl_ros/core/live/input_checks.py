"""Checks on what the live learner hears, ROS-free: a joint state, its stamp, an echo.

Each check raises ``InputError`` (a ``ValueError``) with a one-line reason; the node drops the
message, counts it under that reason and warns, throttled. None of them keeps anything from a
rejected message, so one bad message cannot poison the learner's state.

A *plausible* observation stamp (``StampGate``):

* is finite and > 0 (a zero stamp is an unstamped message);
* is at most ``future_tolerance`` ahead of the node clock, when that clock runs (under
  ``use_sim_time`` it reads 0 until the first ``/clock``: then only the rules below apply);
* is after the last accepted stamp. A stamp up to ``gap_tolerance`` periods before it is a
  duplicate or reordered message: dropped. A stamp further back is either stale or the stamps
  of a restarted source (a simulator restarted, at ``real_time_factor`` ≠ 1 its clock starts
  behind the old one): the source counts as restarted — the timing state is reset and the
  stamp accepted — once ``restart_after`` such stamps in a row each follow the previous one
  within the gap tolerance, or at once when the node clock confirms the stamp (within
  ``future_tolerance`` of it). So a single stamp far in the future costs at most
  ``restart_after`` real ones.

Missed observations are counted here too, from accepted stamps only: a gap of ``n`` periods
between two accepted stamps is ``n − 1`` missed, up to the gap tolerance; a longer gap ends the
episode as interrupted (``LiveLearner``) and is counted there, a restart is counted as one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from operator import itemgetter

#: |angle| (rad) or |velocity| (rad/s) beyond this is not a measurement of the arm.
MAX_ABS_STATE = 1e6


class InputError(ValueError):
    """A message that fails a check; ``str()`` is the one-line reason. Reasons name what is
    wrong but hold no values, so a node counting drops per reason keeps a handful of keys
    whatever a fuzzer sends."""


def _taker(order: tuple[int, ...]):
    """``values`` → the tuple of ``values[k]`` for k in ``order`` (one C call per array)."""
    if len(order) == 1:
        k = order[0]
        return lambda values: (values[k],)
    return itemgetter(*order)


class JointStateReader:
    """``(φ1, …, φn, φ̇1, …, φ̇n)`` in ``joint_names`` order from a JointState's fields.

    With names, the arrays must have one entry per name (the JointState convention) and the
    names must hold each of ``joint_names`` once; without names the arrays are in
    ``joint_names`` order. The name order is looked up once per distinct name list.

    ``estimate_velocity``: a velocity may be missing (an empty ``velocity`` array) or NaN, as
    ros2_control's ``joint_state_broadcaster`` sends it for joints without a velocity
    interface; it is returned as NaN for ``JointStateFilter`` (core/live/joint_state_filter.py) to
    fill in. Positions must still be finite. Without it, both are refused as before.
    """

    def __init__(self, joint_names: Sequence[str], estimate_velocity: bool = False) -> None:
        self.joint_names = list(joint_names)
        self.estimate_velocity = estimate_velocity
        self._seen: list[str] = []
        self._order = tuple(range(len(self.joint_names)))
        self._identity = self._take = _taker(self._order)  # no names: joint_names order

    def read(self, names: Sequence[str], position: Sequence[float],
             velocity: Sequence[float]) -> tuple[float, ...]:
        n = len(names) if names else len(self.joint_names)
        no_velocity = self.estimate_velocity and len(velocity) == 0
        if len(position) != n or (len(velocity) != n and not no_velocity):
            what = "per name" if names else f"per joint of {self.joint_names} (no names)"
            if self.estimate_velocity:
                raise InputError(f"joint_states needs one position and one velocity (or no "
                                 f"velocities) {what}")
            raise InputError(f"joint_states needs one position and one velocity {what}")
        take = self._identity
        if names:
            if names != self._seen:
                listed = list(names)
                if any(listed.count(name) != 1 for name in self.joint_names):
                    raise InputError(f"joint_states names do not contain each of "
                                     f"{self.joint_names} once")
                self._seen, self._order = listed, tuple(listed.index(n) for n in
                                                        self.joint_names)
                self._take = _taker(self._order)
            take = self._take
        q = take(position)
        if self.estimate_velocity:
            v = (math.nan,) * len(q) if no_velocity else take(velocity)
            return self._positions_checked(q, v)
        x = q + take(velocity)
        for v in x:
            if not math.isfinite(v):
                raise InputError("joint_states contains NaN or inf")
            if abs(v) > MAX_ABS_STATE:
                raise InputError(f"joint_states value beyond ±{MAX_ABS_STATE:g}")
        return x

    def pick(self, values: Sequence[float]) -> tuple[float, ...] | None:
        """Another per-joint array of the last state read (``effort``) in ``joint_names``
        order; None where it has not one entry per joint or is not finite (not reported)."""
        if len(values) != len(self._seen or self.joint_names):
            return None
        out = tuple(float(values[k]) for k in self._order)
        return out if all(math.isfinite(v) for v in out) else None

    @staticmethod
    def _positions_checked(q: tuple[float, ...], v: tuple[float, ...]) -> tuple[float, ...]:
        """Positions finite and bounded; velocities bounded or NaN (to be estimated)."""
        for p in q:
            if not math.isfinite(p):
                raise InputError("joint_states position is NaN or inf")
            if abs(p) > MAX_ABS_STATE:
                raise InputError(f"joint_states value beyond ±{MAX_ABS_STATE:g}")
        for w in v:
            if math.isinf(w):
                raise InputError("joint_states contains NaN or inf")
            if abs(w) > MAX_ABS_STATE:
                raise InputError(f"joint_states value beyond ±{MAX_ABS_STATE:g}")
        return q + v


ACCEPT = "accept"
RESTART = "restart"


class StampGate:
    """Decides whether an observation stamp is plausible (module docstring); counts misses."""

    def __init__(self, h: float, gap_tolerance: float, future_tolerance: float,
                 restart_after: int = 3) -> None:
        if not (math.isfinite(future_tolerance) and future_tolerance > 0):
            raise ValueError(f"stamp_tolerance must be > 0, got {future_tolerance}")
        if restart_after < 1:
            raise ValueError(f"restart_after must be >= 1, got {restart_after}")
        self.h = h
        self.window = gap_tolerance * h
        self.future_tolerance = future_tolerance
        self.restart_after = restart_after
        self.last: float | None = None
        self.missed = 0
        self.restarts = 0
        self._behind: list[float] = []  # consecutive stamps far before the last accepted

    def reset(self) -> None:
        """Forget the last stamp (the node clock jumped back: a new time line begins)."""
        self.last = None
        self._behind.clear()

    def check(self, stamp: float, now: float | None) -> str:
        """``ACCEPT``, ``RESTART`` (accept after resetting the timing state) or InputError.

        ``now``: the node clock in the stamps' time base, None or 0 when it does not run yet.
        """
        if not (math.isfinite(stamp) and stamp > 0):
            raise InputError("joint_states stamp is not a time (zero, negative or not finite)")
        clock_runs = now is not None and now > 0
        if clock_runs and stamp > now + self.future_tolerance:
            raise InputError(f"joint_states stamp more than stamp_tolerance "
                             f"({self.future_tolerance:g} s) ahead of the node clock")
        last = self.last
        if last is None:
            return self._accept(stamp, restart=False)
        if stamp > last:
            self._behind.clear()
            return self._accept(stamp, restart=False)
        back = last - stamp
        if back <= self.window:
            raise InputError("joint_states stamp is not after the previous one "
                             "(duplicate or reordered)")
        if clock_runs and abs(stamp - now) <= self.future_tolerance:
            return self._accept(stamp, restart=True)
        behind = self._behind
        if behind and not 0 < stamp - behind[-1] <= self.window:
            behind.clear()
        behind.append(stamp)
        if len(behind) >= self.restart_after:
            return self._accept(stamp, restart=True)
        raise InputError(f"joint_states stamp far before the last accepted one (stale, or a "
                         f"restarted source once {self.restart_after} come in a row)")

    def _accept(self, stamp: float, restart: bool) -> str:
        if restart:
            self.restarts += 1
            self._behind.clear()
        elif self.last is not None and 1.5 * self.h < stamp - self.last <= self.window:
            self.missed += round((stamp - self.last) / self.h) - 1
        self.last = stamp
        return RESTART if restart else ACCEPT


def check_echo(command_stamp: float, effect_time: float, now: float | None,
               future_tolerance: float) -> None:
    """An actuation echo: both stamps times, the effect not before the command's stamp, and not
    ahead of the node clock (when it runs) by more than ``future_tolerance``."""
    if not (math.isfinite(command_stamp) and command_stamp > 0):
        raise InputError("actuation_echo time_ref is not a time (unstamped)")
    if not (math.isfinite(effect_time) and effect_time > 0):
        raise InputError("actuation_echo stamp is not a time")
    if effect_time < command_stamp:
        raise InputError("actuation_echo effect before the command's stamp")
    if now is not None and now > 0 and effect_time > now + future_tolerance:
        raise InputError(f"actuation_echo stamp more than stamp_tolerance "
                         f"({future_tolerance:g} s) ahead of the node clock")
