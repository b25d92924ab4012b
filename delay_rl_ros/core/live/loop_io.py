"""What ``LearnerLoop`` exchanges with its outside world: its settings (``LoopConfig``), the
outbox an adapter publishes after each call (``Outbox``), the clocks and command output it is
given (``LoopIO``), and the ns → s conversion of ROS stamps.

Apart from ``learner_loop`` because these are the loop's interface, not its sequence: the
node, the bag replay and the simulations build them without the loop's logic.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from delay_rl_ros.core.live.joint_state_filter import continuous_flags

NS = 1_000_000_000
#: ``header.frame_id`` of the learner's zero-torque safety commands (they answer no state).
ZERO_TORQUE_FRAME = "zero_torque"


def ns_to_seconds(ns: int) -> float:
    """Integer ns → float seconds exactly as ROS stamps convert (``sec + nanosec * 1e-9``)."""
    sec, nsec = divmod(int(ns), NS)
    return sec + nsec * 1e-9


@dataclass
class LoopConfig:
    """The loop's own settings (the learner's are ``LearnerConfig``)."""

    joint_names: Sequence[str] = ("joint1", "joint2")
    stamp_tolerance: float = 2.0   # s a stamp may be ahead of the node clock
    state_timeout: float = 1.0     # wall s without a state: interrupt, zero torque
    reset_timeout: float = 2.0     # wall s a reset may take
    reset: bool = True             # a reset service is called between episodes
    position_limits: Sequence[float] = ()  # [low1, high1, low2, high2] rad; empty: none
    max_speed: float = 0.0         # rad/s on any joint; 0: none
    estimate_velocity: bool = False  # missing/NaN velocities estimated from the positions
    continuous_joints: Sequence[str] = ()  # wrapped to (-π, π]
    rearm_after_silence: bool = False  # False: a silence disarms until ``arm`` (a real arm)
    max_torque_step: float = 0.0   # Nm a joint's command may change per control step; 0: any

    def __post_init__(self) -> None:
        for name in ("state_timeout", "reset_timeout"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"parameter '{name}' must be > 0, got {v!r}")
        limits = [float(v) for v in self.position_limits]
        n = len(self.joint_names)
        if limits and (len(limits) != 2 * n or any(
                not lo < hi for lo, hi in zip(limits[::2], limits[1::2], strict=True))):
            raise ValueError(f"position_limits must be [low, high] per joint ({2 * n} numbers, "
                             f"low < high), got {limits}")
        self.position_limits = tuple(limits)
        if not (math.isfinite(self.max_speed) and self.max_speed >= 0):
            raise ValueError(f"max_speed must be >= 0 (0: no limit), got {self.max_speed}")
        self.continuous = continuous_flags(self.joint_names, self.continuous_joints)
        if not (math.isfinite(self.max_torque_step) and self.max_torque_step >= 0):
            raise ValueError(f"max_torque_step must be >= 0 (0: no limit), got "
                             f"{self.max_torque_step}")


@dataclass
class Outbox:
    """What the adapter publishes after a call (then ``clear``)."""

    effective: list[tuple[int, np.ndarray]] = field(default_factory=list)  # (stamp ns, â_k)
    delay: float | None = None          # the delay estimate after this call's updates
    episodes: list[tuple[int, float, int]] = field(default_factory=list)  # (episode, R, goal)
    identified: list[tuple[int, int]] = field(default_factory=list)  # (stamp ns, effect ns)
    zero_torque: bool = False
    reset: bool = False                 # call the reset service now
    drops: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    infos: list[str] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)  # ERROR-level news (a limit, silence)

    def clear(self) -> None:
        """Empty it in place (cheap when nothing was put in: this runs after every call)."""
        for box in (self.effective, self.episodes, self.identified, self.drops, self.warnings,
                    self.infos, self.errors):
            if box:
                box.clear()
        self.delay, self.zero_torque, self.reset = None, False, False


@dataclass
class LoopIO:
    """The loop's outside world: clocks (ns) and the command output."""

    node_clock_ns: Callable[[], int]
    send: Callable[..., None]  # (stamp ns, action index[, the torque sent, when limited])
    wall: Callable[[], float] = time.monotonic
    perf: Callable[[], float] = time.perf_counter
