"""What every plant engine does the same way on top of its own ``advance``: clamping a torque
to its limits and stepping one control period (a module of its own so that the engines can
share it without importing ``plants``)."""

from __future__ import annotations

import numpy as np


class EngineBase:
    """``clamp`` and ``step`` for an engine with ``n_joints``, ``torque_limits`` and
    ``advance`` (see ``plants.PlantEngine`` for the contract)."""

    n_joints: int
    torque_limits: np.ndarray

    def advance(self, x: np.ndarray, motor: np.ndarray, torque: np.ndarray, duration: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError

    def clamp(self, torque: np.ndarray) -> np.ndarray:
        """The torque clamped to the engine's limits (infinite where it has none)."""
        return np.clip(np.asarray(torque, dtype=np.float64), -self.torque_limits,
                       self.torque_limits)

    def step(self, x: np.ndarray, torque: np.ndarray, h: float,
             motor: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """One control period: ``(x', motor')`` (``motor`` None: zero applied torque before)."""
        x2, u, _ = self.advance(x, np.zeros(self.n_joints) if motor is None else motor,
                                torque, h)
        return x2, u
