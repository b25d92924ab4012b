"""Gymnasium's ``Env`` and spaces when it is installed, small stand-ins when it is not.

The core must import and run without Gymnasium (a subprocess test removes it); the environments
(``delayed_arm``, ``wmaze``) derive from ``EnvBase`` and build their spaces from here, so the
stand-ins exist once.
"""

from __future__ import annotations

from typing import Any

import numpy as np

try:
    from gymnasium import Env as EnvBase
    from gymnasium.spaces import Box, Discrete
except ImportError:  # pragma: no cover - exercised by a subprocess test

    class Box:
        """Minimal stand-in for ``gymnasium.spaces.Box`` (bounds, shape, dtype, sample)."""

        def __init__(self, low: np.ndarray, high: np.ndarray, dtype: type = np.float64) -> None:
            self.low = np.asarray(low, dtype=dtype)
            self.high = np.asarray(high, dtype=dtype)
            self.shape = self.low.shape
            self.dtype = np.dtype(dtype)

        def contains(self, x: Any) -> bool:
            a = np.asarray(x)
            return a.shape == self.shape and bool(np.all((a >= self.low) & (a <= self.high)))

        def sample(self) -> np.ndarray:
            return np.random.default_rng().uniform(self.low, self.high).astype(self.dtype)

    class Discrete:
        """Minimal stand-in for ``gymnasium.spaces.Discrete`` (values ``0 … n−1``)."""

        def __init__(self, n: int) -> None:
            self.n = int(n)

        def contains(self, x: Any) -> bool:
            return isinstance(x, (int, np.integer)) and 0 <= int(x) < self.n

    class EnvBase:
        """Minimal stand-in for ``gymnasium.Env``: metadata and ``np_random``, seeded by
        ``reset(seed=...)`` (unseeded on first use)."""

        metadata: dict[str, Any] = {}
        render_mode: str | None = None
        _np_random: np.random.Generator | None = None

        @property
        def np_random(self) -> np.random.Generator:
            if self._np_random is None:
                self._np_random = np.random.default_rng()
            return self._np_random

        @np_random.setter
        def np_random(self, rng: np.random.Generator) -> None:
            self._np_random = rng

        def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> None:
            if seed is not None:
                self._np_random = np.random.default_rng(seed)

        def close(self) -> None:
            """Nothing to release."""


__all__ = ["Box", "Discrete", "EnvBase"]
