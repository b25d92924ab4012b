"""The arm as a Gymnasium environment under a (possibly jittered) control delay.

The dynamics, reward and delay model are ``two_link_arm``'s (its docstring has the equations);
this module only steps them one control period at a time, split exactly at every command's
effect instant, on eq. (13) or on a plant engine (``core.plants``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from delay_rl_ros.core.envs.gym_base import Box, EnvBase
from delay_rl_ros.core.envs.two_link_arm import (
    DEFAULT_EPISODE_SECONDS,
    DEFAULT_H,
    DEFAULT_MAX_SUBSTEP,
    GOAL_ANGLE,
    GOAL_VELOCITY,
    TORQUE_LIMITS,
    TORQUE_STEPS,
    VELOCITY_LIMIT,
    ArmParameters,
    arm_goal_step,
    arm_integrate_piecewise,
    checked_state,
    clamp_torque,
    is_absorbing,
    torque_grid,
    wrap_angle,
)
from delay_rl_ros.core.plants.segments import advance_segments


def _check_number(name: str, value: Any, *, positive: bool) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(v) or (v <= 0 if positive else v < 0):
        raise ValueError(f"{name} must be {'> 0' if positive else '>= 0'}, got {value!r}")
    return v


class DelayedTwoLinkArmEnv(EnvBase):
    """The arm under a (possibly jittered) control delay, one control step of ``h`` per ``step``.

    Observation: ``[φ1, φ2, φ̇1, φ̇2]`` measured at ``t_k = k·h``. Action: a torque pair (clamped
    to the limits); ``action_grid`` lists the 25 discrete torques of the paper. The command given
    at step k takes effect at ``t_k + d_k`` (module docstring: "Control delay"). ``step`` returns
    ``info`` with ``t`` (time of the returned observation, t_{k+1}), ``effective_torque`` (the
    time-weighted mean torque applied during [t_k, t_{k+1}) — the effective action of
    docs/DESIGN.md §2), ``segments`` (``(start_offset, duration, torque)`` in seconds from t_k,
    in order) and
    ``command_delay`` (d_k of the command just given, seconds). Reward: eq. (14) of the new
    state. ``engine``: a plant engine (``core.plants``, e.g. the MuJoCo paper arm with reality
    knobs) integrates the same segments instead of eq. (13). ``goal="hold"``: episodes never
    terminate, they are truncated after
    ``episode_steps`` steps; ``goal="absorbing"``: a step ending in the goal region terminates
    the episode (``arm_goal_step``). ``goal_angle``/``goal_velocity``: eq. (14)'s region.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, *, h: float = DEFAULT_H, delay_steps: float = 0.0, jitter: float = 0.0,
                 episode_seconds: float = DEFAULT_EPISODE_SECONDS,
                 start_state: str | Sequence[float] | np.ndarray = "random",
                 max_substep: float = DEFAULT_MAX_SUBSTEP, params: ArmParameters | None = None,
                 seed: int | None = None, goal: str = "hold", goal_angle: float = GOAL_ANGLE,
                 goal_velocity: float = GOAL_VELOCITY, engine=None) -> None:
        self.h = _check_number("h", h, positive=True)
        self.goal = goal
        self._absorbing = is_absorbing(goal)
        self.goal_angle = _check_number("goal_angle", goal_angle, positive=True)
        self.goal_velocity = _check_number("goal_velocity", goal_velocity, positive=True)
        self.delay_steps = _check_number("delay_steps", delay_steps, positive=False)
        self.jitter = _check_number("jitter", jitter, positive=False)
        self.episode_seconds = _check_number("episode_seconds", episode_seconds, positive=True)
        self.max_substep = _check_number("max_substep", max_substep, positive=True)
        if isinstance(start_state, str):
            if start_state != "random":
                raise ValueError(f"start_state must be 'random' or a 4-vector, got {start_state!r}")
            self._start_state: np.ndarray | None = None
        else:
            self._start_state = checked_state(start_state, "start_state")
        if params is None:
            params = ArmParameters()
        elif not isinstance(params, ArmParameters):
            raise ValueError(f"params must be an ArmParameters, got {type(params).__name__}")
        self.params = params
        self.engine = engine
        """A two-joint plant engine (``core.plants.make_engine``: a MuJoCo model with reality
        knobs) that integrates the steps instead of this module's eq. (13); None: eq. (13)."""
        if engine is not None and getattr(engine, "n_joints", None) != 2:
            raise ValueError("engine must be a two-joint plant engine (core.plants.make_engine)")
        self._motor = np.zeros(2)  # the engine's applied torque (its motor lag's state)
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
            raise ValueError(f"seed must be None or an int >= 0, got {seed!r}")
        self._initial_seed = seed

        self.delay_seconds = self.delay_steps * self.h
        self.episode_steps = max(1, math.ceil(self.episode_seconds / self.h - 1e-9))
        self._p = params.as_array()
        self.action_grid = torque_grid(TORQUE_STEPS)
        limits = np.array(TORQUE_LIMITS, dtype=np.float64)
        self.action_space = Box(low=-limits, high=limits, dtype=np.float64)
        state_high = np.array([math.pi, math.pi, VELOCITY_LIMIT, VELOCITY_LIMIT])
        self.observation_space = Box(low=-state_high, high=state_high, dtype=np.float64)

        self._x: np.ndarray | None = None
        self._k = 0
        # Commands that still matter, as (issue step j, delay d_j, torque): effect at j·h + d_j.
        self._commands: list[tuple[int, float, np.ndarray]] = []

    @property
    def state(self) -> np.ndarray:
        """Current state [φ1, φ2, φ̇1, φ̇2] (a copy)."""
        if self._x is None:
            raise RuntimeError("call reset() first")
        return self._x.copy()

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode at rest (or at ``options["state"]``) with no command active."""
        if seed is None and self._initial_seed is not None:
            seed = self._initial_seed
        self._initial_seed = None
        super().reset(seed=seed)
        if options is not None and "state" in options:
            self._x = checked_state(options["state"], 'options["state"]')
        elif self._start_state is not None:
            self._x = self._start_state.copy()
        else:
            angles = self.np_random.uniform(-math.pi, math.pi, size=2)
            self._x = np.array([wrap_angle(angles[0]), wrap_angle(angles[1]), 0.0, 0.0])
        self._k = 0
        self._commands = []
        self._motor = np.zeros(2)
        return self._x.copy(), {"t": 0.0}

    def _sample_delay(self) -> float:
        if self.jitter == 0.0:
            return self.delay_seconds
        return max(0.0, self.delay_seconds + self.np_random.uniform(-self.jitter, self.jitter))

    def _segments(self, k: int) -> list[tuple[float, float, np.ndarray]]:
        """Step k's (start, duration, torque) pieces, split at every effect instant inside it.

        The torque at t_k is the one with the latest effect time <= t_k (ties: issued later);
        zero before any.
        """
        h = self.h
        active = np.zeros(2)
        active_key = (-math.inf, -1)
        events = []
        for j, d, a in self._commands:
            offset = (j - k) * h + d  # effect time relative to t_k, exact for j == k
            if offset <= 0.0:
                if (offset, j) > active_key:
                    active_key, active = (offset, j), a
            elif offset < h:
                events.append((offset, j, a))
        events.sort(key=lambda e: (e[0], e[1]))
        segments: list[tuple[float, float, np.ndarray]] = []
        start = 0.0
        for offset, _, a in events:
            if offset > start:
                segments.append((start, offset - start, active))
            active, start = a, offset
        segments.append((start, h - start, active))
        return segments

    def _forget_applied(self, k: int) -> None:
        """After step k keep what can still matter: the command active at t_{k+1} and those
        not yet effective."""
        h = self.h
        keep, last_key, last = [], (-math.inf, -1), None
        for j, d, a in self._commands:
            offset = (j - k - 1) * h + d
            if offset > 0.0:
                keep.append((j, d, a))
            elif (offset, j) > last_key:
                last_key, last = (offset, j), (j, d, a)
        self._commands = keep if last is None else [last, *keep]

    def step(self, torque: Sequence[float] | np.ndarray
             ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Issue ``torque`` at t_k and integrate [t_k, t_k + h), split at every effect instant."""
        if self._x is None:
            raise RuntimeError("call reset() before step()")
        command = np.asarray(torque, dtype=np.float64).reshape(-1)
        if command.shape != (2,) or not np.all(np.isfinite(command)):
            raise ValueError(f"torque must be a finite 2-vector, got {torque!r}")
        k, h = self._k, self.h
        delay = self._sample_delay()
        self._commands.append((k, delay, clamp_torque(command)))

        segments = self._segments(k)
        seg_torques = np.array([s[2] for s in segments], dtype=np.float64)
        seg_durations = np.array([s[1] for s in segments], dtype=np.float64)
        if self.engine is None:
            self._x = arm_integrate_piecewise(self._x, seg_torques, seg_durations,
                                              self.max_substep, self._p)
        else:
            self._x, self._motor = advance_segments(self.engine, self._x, self._motor,
                                                    seg_torques, seg_durations)
        effective = (seg_durations @ seg_torques) / h

        self._forget_applied(k)
        self._k = k + 1

        info = {
            "t": self._k * h,
            "effective_torque": effective,
            "segments": [(s, dur, a.copy()) for s, dur, a in segments],
            "command_delay": delay,
        }
        reward, terminated = arm_goal_step(self._x, self._absorbing, self.goal_angle,
                                           self.goal_velocity)
        truncated = self._k >= self.episode_steps and not terminated
        return self._x.copy(), float(reward), bool(terminated), truncated, info
