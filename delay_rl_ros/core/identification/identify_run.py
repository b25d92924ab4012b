"""One `delay-rl identify` run, ROS-free: excitation out, joint states in, the delay out.

Small torque steps ``±amplitude`` per joint in zero-impulse pairs (``excitation_torques``), one
per control period, answer the states on the learner's own control grid
(``control_sampler``); every state goes to the identifier (``delay_identification``, the joint
estimate of ``joint_delay``). States are read as the learner reads them
(``input_checks.JointStateReader``, continuous joints unwrapped as reported, velocities and
efforts fitted only where finite). A joint faster than ``max_speed`` aborts the run with zero
torque. ``nodes/identify_node.py`` adapts it to ROS; ``cli/identify.py`` prints its report.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from delay_rl_ros.core.identification.delay_identification import (
    DelayIdentifier,
    IdentifierConfig,
    excitation_torques,
)
from delay_rl_ros.core.live.control_sampler import ControlSampler
from delay_rl_ros.core.live.input_checks import InputError, JointStateReader

NS = 1_000_000_000


@dataclass
class IdentifyPlan:
    """What one run sends and when it gives up (the CLI's options)."""

    joint_names: Sequence[str] = ("joint1", "joint2")
    duration: float = 5.0
    control_period: float = 0.05
    amplitude: Sequence[float] = (0.3, 0.2)
    max_speed: float = 3.0
    seed: int = 0

    @property
    def steps(self) -> int:
        return max(2, int(self.duration / self.control_period))


@dataclass
class IdentifyRun:
    """Feed it states (``state``); it says what to send (``state``'s return value)."""

    plan: IdentifyPlan
    config: IdentifierConfig
    sent: int = 0
    aborted: str | None = None
    end: float | None = None  # stamp of the last (zero) command
    last_stamp: float | None = None
    results: list = field(default_factory=list)

    def __post_init__(self) -> None:
        self.ident = DelayIdentifier(self.config)
        self.sampler = ControlSampler(round(self.plan.control_period * NS))
        self.torques = excitation_torques(self.plan.steps, self.plan.amplitude, self.plan.seed)
        self.reader = JointStateReader(self.plan.joint_names, estimate_velocity=True)
        self._last_q: tuple[float, float] | None = None

    @property
    def done(self) -> bool:
        """Over: aborted, or every command's effect resolved after the last one."""
        return self.end is not None and (self.ident.pending == 0 or self.aborted is not None
                                         or (self.last_stamp or 0.0) > self.end + 1.0)

    def state(self, stamp: float, names, position, velocity, effort,
              may_send: bool = True) -> tuple[float, ...] | None:
        """One joint state; the torques to send now, or None. ``may_send``: someone listens
        to the commands (steps sent before would arrive late, in a burst)."""
        try:
            x = self.reader.read(names, position, velocity)
        except InputError:
            return None  # not our joints, or malformed: ignored
        n = len(self.plan.joint_names)
        q = tuple(float(v) for v in x[:n])
        extra = [self.reader.pick(a) for a in (velocity, effort)]  # NaN or missing: not fitted
        out = None
        last = self._last_q
        if last is not None and stamp > last[0]:
            speed = max(abs(a - b) for a, b in zip(q, last[1], strict=True)) / (stamp - last[0])
            if speed > self.plan.max_speed and self.aborted is None and self.end is None:
                self.aborted = (f"joint speed {speed:.2f} rad/s > --max-speed "
                                f"{self.plan.max_speed}")
                out, self.end = (0.0,) * n, stamp
        self._last_q, self.last_stamp = (stamp, q), stamp
        self.ident.add_state(stamp, *q, *extra)
        self.results.extend(self.ident.poll())
        if out is not None or not may_send and self.sent == 0:
            return out
        if self.end is None and self.sampler.offer(round(stamp * NS)).control:
            if self.sent < self.plan.steps:
                out = tuple(float(v) for v in self.torques[self.sent])
                self.sent += 1
            else:
                out, self.end = (0.0,) * n, stamp
            self.ident.add_command(stamp, out)
        return out

    def summary(self) -> dict:
        """The report: per-command results, the joint estimate, the delays' spread."""
        results, joint = self.results, self.ident.joint
        delays = np.array([r.delay for r in results if r.effect_time is not None])
        reasons: dict[str, int] = {}
        for r in results:
            reasons[r.reason] = reasons.get(r.reason, 0) + 1
        out = {"commands_sent": self.sent, "resolved": len(results),
               "identified": int(delays.size), "reasons": reasons, "aborted": self.aborted,
               "commands": [[r.stamp, r.effect_time] for r in results],
               "joint": joint.as_dict() if joint is not None else None}
        if delays.size:
            out |= {"delay_ms_median": float(np.median(delays) * 1e3),
                    "delay_ms_p5": float(np.percentile(delays, 5) * 1e3),
                    "delay_ms_p95": float(np.percentile(delays, 95) * 1e3)}
        return out
