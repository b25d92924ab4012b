"""Learner checkpoints: weights, counters and RNG state in one file, written atomically.

The file is a pickle of ``TDAgent.state_dict()`` plus bookkeeping (episode count); it is only
ever read back by this package (the live learner resumes from it, ``learn-from-bag`` writes it).
"""

from __future__ import annotations

import os
import pickle
import threading
from pathlib import Path

#: What every checkpoint holds (``TDAgent.state_dict``).
CHECKPOINT_KEYS = ("method", "weights", "updates", "rng")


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
    missing = [k for k in CHECKPOINT_KEYS if k not in state] if isinstance(state, dict) else []
    if not isinstance(state, dict) or missing:
        why = f" (no {', '.join(missing)})" if missing else ""
        raise ValueError(f"checkpoint {path} is not a delay_rl_ros checkpoint{why}")
    return state


def load_agent_checkpoint(path: Path, agent) -> dict:
    """Read a checkpoint and load it into ``agent`` (``TDAgent.load_state_dict``); a file that
    does not fit (NaN weights, another shape or method, a foreign RNG state) raises one line
    naming the file, and the agent is left as it was. Returns the state (for the counters)."""
    state = load_checkpoint(path)
    try:
        agent.load_state_dict(state)
    except (ValueError, TypeError, KeyError) as exc:
        raise ValueError(f"checkpoint {path}: {' '.join(str(exc).split())}") from None
    episode = state.get("episode", 0)
    if isinstance(episode, bool) or not isinstance(episode, int) or episode < 0:
        raise ValueError(f"checkpoint {path}: episode count {episode!r} is not a count")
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


def checkpoint_state(learner, weights_out=None) -> dict:
    """What a learner's checkpoint holds: the agent's state (weights, counters, RNG; the
    weights copied into ``weights_out`` if given) and the episode count. ``learner`` is a
    ``LiveLearner``."""
    return learner.agent.state_dict(weights_out) | {"episode": learner.episode}


def resume_learner(learner, path: str | Path) -> dict:
    """Start ``learner`` (a ``LiveLearner``) from the checkpoint at ``path``; the state read."""
    state = load_agent_checkpoint(Path(path), learner.agent)
    learner.episode = int(state.get("episode", 0))
    return state
