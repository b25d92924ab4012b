"""One control step of any plant engine under a fractional delay: consecutive constant-command
segments (a module of its own so that the environments can import it without the engines)."""

from __future__ import annotations

import numpy as np


def advance_segments(engine, x: np.ndarray, motor: np.ndarray,
                     seg_torques: np.ndarray, seg_durations: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """``(x', motor')`` after consecutive constant-command segments (m × n torques, m
    durations) on ``engine`` (a ``plants.PlantEngine``): a control step under a fractional
    delay, split at the effect instants as ``two_link_arm.arm_integrate_piecewise`` splits it
    (the same result for ``analytic``)."""
    for torque, duration in zip(np.asarray(seg_torques, dtype=np.float64),
                                np.asarray(seg_durations, dtype=np.float64), strict=True):
        if duration < 0:
            raise ValueError(f"segment durations must be >= 0, got {duration}")
        if duration > 0:
            x, motor, _ = engine.advance(x, motor, torque, float(duration))
    return x, motor
