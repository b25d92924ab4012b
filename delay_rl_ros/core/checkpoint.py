"""Learner checkpoints: weights, counters and RNG state in one file, written atomically.

The file is a pickle of ``TDAgent.state_dict()`` plus bookkeeping (episode count); it is only
ever read back by this package (the live learner resumes from it, ``learn-from-bag`` writes it).
"""

from __future__ import annotations

import os
import pickle
import threading
from pathlib import Path


def save_checkpoint(path: Path, state: dict) -> None:
    """Write ``state`` to ``path`` via a temporary file and a rename (never half-written)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        pickle.dump(state, f, protocol=pickle.HIGHEST_PROTOCOL)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load_checkpoint(path: Path) -> dict:
    """Read a checkpoint; a missing, truncated or foreign file raises a one-line ValueError."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            state = pickle.load(f)  # noqa: S301 - the package's own checkpoint format
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ValueError) as exc:
        raise ValueError(f"checkpoint {path} cannot be read: {exc}") from exc
    if not isinstance(state, dict) or "weights" not in state or "method" not in state:
        raise ValueError(f"checkpoint {path} is not a delay_rl_ros checkpoint")
    return state


class BackgroundSaver:
    """Writes checkpoints on a thread of its own, one at a time, so a learner in the middle of
    an episode does not stop for the write (32 MB of weights: ~35–150 ms plus the fsync).

    ``submit`` returns False, writing nothing, while the previous write runs (the caller keeps
    its snapshot for later); ``wait`` blocks until it is done. A failed write is kept in
    ``error`` (the learner logs it and goes on learning)."""

    def __init__(self) -> None:
        self._thread: threading.Thread | None = None
        self.error: Exception | None = None
        self.written = 0

    @property
    def busy(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def submit(self, path: Path, state: dict) -> bool:
        if self.busy:
            return False
        self._thread = threading.Thread(target=self._write, args=(Path(path), state),
                                        name="checkpoint", daemon=True)
        self._thread.start()
        return True

    def _write(self, path: Path, state: dict) -> None:
        try:
            save_checkpoint(path, state)
            self.written += 1
            self.error = None
        except Exception as exc:  # noqa: BLE001 - reported by the caller, never fatal here
            self.error = exc

    def wait(self, timeout: float | None = None) -> None:
        if self._thread is not None:
            self._thread.join(timeout)
