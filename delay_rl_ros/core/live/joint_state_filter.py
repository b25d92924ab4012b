"""Joint states as ros2_control sends them, made into the learner's state (ROS-free).

``joint_state_broadcaster`` publishes what the hardware interface exports:

* a joint without a velocity state interface has NaN velocity (or the whole ``velocity`` array
  is empty when no joint has one);
* a continuous joint's position is unwrapped (it keeps counting turns: 2π + 0.1 after a turn).

``JointStateFilter`` turns that into what tile coding and the goal test (eq. 14) expect:
positions of continuous joints wrapped to (−π, π], and every missing velocity estimated from
the stamped positions.

The velocity estimate (``VelocityEstimator``) is the slope of a least-squares line through the
joint's positions stamped within the last ``window`` seconds (at least the last two samples):

    v̂ = Σ (t_i − t̄)(q_i − q̄) / Σ (t_i − t̄)²

* Irregular stamps need nothing special: the fit uses the real stamps (a finite difference
  over stamps is the two-sample case).
* It is exact for a constant velocity; for an accelerating joint it lags by about
  ``window``/2 (it is the velocity at the window's mean stamp).
* Position noise σ (white, N samples spread evenly over W) gives a velocity noise of about
  σ·√(12 / (N·W²)): 1 mrad at 500 Hz over 20 ms (N = 11) is ≈ 0.05 rad/s, where a plain
  two-sample difference would give √2·σ/Δt ≈ 0.7 rad/s. Measured (constant 0.5 rad/s,
  10,000 samples): 0.048 rad/s RMS at 1 mrad noise, 0.017 at 12-bit quantization alone,
  0.052 with both.
* The positions it fits are unwrapped for continuous joints (each step taken as the shorter
  way round), so a hardware interface that wraps them itself does not make a 2π/Δt spike.
* The first sample, and the first after ``reset()`` or after a gap longer than ``max_gap``
  (or a stamp not after the previous one: a restarted source), has no previous one: the
  estimate is 0 and ``ready`` is False until a second sample arrives. Call ``reset()`` at an
  episode's reset: the arm is then moved by the reset, not by the policy.

Which joints are continuous: the learner parameter ``continuous_joints`` (joint names). Where
the robot's URDF is known, ``continuous_joints_from_urdf`` reads it from the joint types
(``type="continuous"``); the package's ros2_control description
(``urdf/two_link_arm_ros2_control.urdf``) declares both joints continuous, as the paper's arm
turns freely.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from pathlib import Path

from delay_rl_ros.core.arm.urdf import robot_element

TWO_PI = 2.0 * math.pi
#: default least-squares window (s): 10 samples at 500 Hz, 2–3 at 100 Hz; lag ≈ 10 ms
DEFAULT_WINDOW = 0.02
#: a gap between stamps longer than this (s) restarts the estimate
DEFAULT_MAX_GAP = 0.25
#: at most this many samples are kept per joint (a 1 kHz broadcaster: 20 in the window)
MAX_SAMPLES = 64


def wrap_angle(q: float) -> float:
    """``q`` wrapped to (−π, π] (π stays π, −π becomes π)."""
    return q - TWO_PI * math.ceil((q - math.pi) / TWO_PI)


class VelocityEstimator:
    """One joint's velocity from its stamped positions (module docstring: least squares over
    the last ``window`` seconds)."""

    def __init__(self, window: float = DEFAULT_WINDOW, max_gap: float = DEFAULT_MAX_GAP,
                 continuous: bool = False) -> None:
        if not (math.isfinite(window) and window > 0):
            raise ValueError(f"velocity window must be > 0 s, got {window}")
        if not (math.isfinite(max_gap) and max_gap > 0):
            raise ValueError(f"velocity max_gap must be > 0 s, got {max_gap}")
        self.window = window
        self.max_gap = max_gap
        self.continuous = continuous
        self._samples: deque[tuple[float, float]] = deque(maxlen=MAX_SAMPLES)
        self.velocity = 0.0
        self.restarts = 0

    @property
    def ready(self) -> bool:
        """True once the estimate rests on at least two samples."""
        return len(self._samples) >= 2

    def reset(self) -> None:
        """Forget the samples (an episode's reset, a restarted source)."""
        self._samples.clear()
        self.velocity = 0.0

    def update(self, stamp: float, position: float) -> float:
        """Add a sample; the velocity estimate (0 until ``ready``)."""
        samples = self._samples
        if samples:
            last_t, last_q = samples[-1]
            if not 0 < stamp - last_t <= self.max_gap:
                self.restarts += 1
                self.reset()
            elif self.continuous:  # the shorter way round from the previous sample
                position = last_q + wrap_angle(position - last_q)
        samples.append((stamp, position))
        cutoff = stamp - self.window
        while len(samples) > 2 and samples[0][0] < cutoff:
            samples.popleft()
        if len(samples) < 2:
            self.velocity = 0.0
            return 0.0
        t0, q0 = samples[-1]  # centred on the newest sample: well conditioned
        n = len(samples)
        st = sq = 0.0
        for t, q in samples:
            st += t - t0
            sq += q - q0
        mt, mq = st / n, sq / n
        num = den = 0.0
        for t, q in samples:
            dt = t - t0 - mt
            num += dt * (q - q0 - mq)
            den += dt * dt
        self.velocity = num / den if den > 0 else 0.0
        return self.velocity


class JointStateFilter:
    """Positions wrapped for continuous joints, velocities estimated where missing.

    ``continuous``: one flag per joint (the learner's ``joint_names`` order). ``update`` takes
    a state's stamp, positions and velocities (NaN, or an empty sequence, where the hardware
    reports none) and returns ``(positions, velocities)`` as the learner uses them. Every
    position passes through the estimator, so a joint whose velocity goes missing mid-run
    has its window ready."""

    def __init__(self, continuous: Sequence[bool], window: float = DEFAULT_WINDOW,
                 max_gap: float = DEFAULT_MAX_GAP) -> None:
        self.continuous = [bool(c) for c in continuous]
        self.estimators = [VelocityEstimator(window, max_gap, c) for c in self.continuous]
        self.estimated = 0  # velocities filled in so far

    @property
    def ready(self) -> bool:
        return all(e.ready for e in self.estimators)

    def reset(self) -> None:
        """Forget the position history of every joint (call at an episode's reset)."""
        for e in self.estimators:
            e.reset()

    def update(self, stamp: float, positions: Sequence[float],
               velocities: Sequence[float] = ()) -> tuple[list[float], list[float]]:
        n = len(self.estimators)
        if len(positions) != n or len(velocities) not in (0, n):
            raise ValueError(f"expected {n} positions and {n} or no velocities, got "
                             f"{len(positions)} and {len(velocities)}")
        q_out: list[float] = []
        v_out: list[float] = []
        for i, est in enumerate(self.estimators):
            q = float(positions[i])
            v_hat = est.update(stamp, q)
            v = float(velocities[i]) if velocities else math.nan
            if not math.isfinite(v):
                v = v_hat
                self.estimated += 1
            q_out.append(wrap_angle(q) if self.continuous[i] else q)
            v_out.append(v)
        return q_out, v_out

    def state(self, stamp: float, x: Sequence[float]) -> tuple[float, ...]:
        """The learner's ``(φ1, …, φn, φ̇1, …, φ̇n)`` from ``JointStateReader.read``'s output
        (NaN velocities where none was sent)."""
        n = len(self.estimators)
        q, v = self.update(stamp, x[:n], x[n:])
        return (*q, *v)


def continuous_flags(joint_names: Sequence[str], continuous_joints: Sequence[str]
                     ) -> list[bool]:
    """One flag per joint of ``joint_names``; a name in ``continuous_joints`` that is not a
    joint of the learner is a one-line ValueError (a typo would silently leave it unwrapped)."""
    unknown = [n for n in continuous_joints if n not in joint_names]
    if unknown:
        raise ValueError(f"continuous_joints names {unknown}, not among joint_names "
                         f"{list(joint_names)}")
    return [n in continuous_joints for n in joint_names]


def continuous_joints_from_urdf(urdf: str | Path, joint_names: Sequence[str] | None = None
                                ) -> list[str]:
    """Names of the ``type="continuous"`` joints of a URDF (a file path or the XML text;
    ``robot_description``), restricted to ``joint_names`` if given. One-line ValueError when
    it is not a URDF."""
    text = str(urdf)
    if not text.lstrip().startswith("<"):
        try:
            text = Path(urdf).read_text()
        except OSError as exc:
            raise ValueError(f"URDF {urdf}: {exc.strerror or exc}") from None
    root = robot_element(text)
    names = [j.get("name", "") for j in root.iter("joint") if j.get("type") == "continuous"]
    return [n for n in names if joint_names is None or n in joint_names]
