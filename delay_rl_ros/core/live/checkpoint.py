"""Learner checkpoints: weights, counters, RNG state and what the policy was trained for, in one
file that cannot run code when loaded, written atomically.

Format (version ``FORMAT_VERSION``): a NumPy ``.npz`` archive (a zip; the file keeps whatever
name the user gives it) holding the state's arrays (``weights``) and one ``uint8`` array
``__meta__``: the UTF-8 JSON of every other entry (method, rates, counters, the RNG state, the
episode count, ``trained_for``, ``trained_offline``, ...). It is read with
``numpy.load(allow_pickle=False)`` and ``json.loads``: neither can run code.

``trained_for`` (``policy_metadata``; ``core.live.checkpoint_meta``) is what the weights
mean: arm model, torque grid, h, goal protocol, region and pose, joint names, table size,
tile widths and method. ``resume_learner``
refuses a checkpoint whose ``trained_for`` differs from the learner's parameters with one line
naming every difference (``check_compatible``). A policy trained offline also records the arm
it was trained on (``arm_metadata``: the description, plant, model file by name and content hash,
domain randomization); the learner cannot see its plant, so a difference there is a note, never
a refusal (``arm_notes``), and a resumed learner keeps the record in its own checkpoints.

Checkpoints written before this format are pickles. They load only with ``trust_pickle=True``
(``--trust-pickle`` on the command line, ``trust_pickle`` for the learner node): a pickle from
someone else can run any code when loaded (docs/RELIABILITY.md).
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

from delay_rl_ros.core.live.checkpoint_file import (  # noqa: F401 (their import path here too)
    _META,
    _PICKLE_HINT,
    _ZIP_MAGIC,
    CHECKPOINT_KEYS,
    FORMAT_VERSION,
    _jsonable,
    _read_npz,
    _write,
    checkpoint_arm,
    checkpoint_bytes,
    load_checkpoint,
    save_checkpoint,
)
from delay_rl_ros.core.live.checkpoint_meta import (  # noqa: F401 (their import path here too)
    ARM_KEYS,
    _trained_for,
    arm_metadata,
    arm_notes,
    check_compatible,
    deployment_parameters,
    describe_arm,
    model_identity,
    policy_metadata,
    same_layout,
)

# ------------------------------------------------------------------------------ file format


def load_agent_checkpoint(path: Path, agent, trust_pickle: bool = False) -> dict:
    """Read a checkpoint and load it into ``agent`` (``TDAgent.load_state_dict``); a file that
    does not fit (NaN weights, another shape or method, a foreign RNG state) raises one line
    naming the file, and the agent is left as it was. Returns the state (for the counters)."""
    return _load_into(Path(path), agent, load_checkpoint(path, trust_pickle))


# ---------------------------------------------------------------------------- the learner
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


def learner_parameters_of(learner) -> dict[str, Any] | None:
    """The learner parameters ``build_learner`` made ``learner`` from (None if not known)."""
    return getattr(learner, "parameters", None)


def checkpoint_state(learner, weights_out=None) -> dict:
    """What a learner's checkpoint holds: the agent's state (weights, counters, RNG; the
    weights copied into ``weights_out`` if given), the episode count and, for a learner made by
    ``build_learner``, ``trained_for`` (and a resumed one's ``trained_offline``). ``learner`` is
    a ``LiveLearner``."""
    state = learner.agent.state_dict(weights_out) | {"episode": learner.episode}
    params = learner_parameters_of(learner)
    if params is not None:
        arm = getattr(learner, "arm", None)
        if not arm and params.get("arm_description"):  # a live arm of its own: say which
            arm = {"arm_description": arm_metadata(params.arm())["arm_description"]}
        state["trained_for"] = policy_metadata(params) | (arm or {})
    if getattr(learner, "trained_offline", None):
        state["trained_offline"] = learner.trained_offline
    return state


def resume_learner(learner, path: str | Path, trust_pickle: bool | None = None) -> dict:
    """Start ``learner`` (a ``LiveLearner``) from the checkpoint at ``path``; the state read.
    A checkpoint trained for other parameters than the learner's (``check_compatible``) is
    refused in one line before anything is loaded. ``trust_pickle`` None: the learner
    parameter of that name (false unless set). The arm it was trained on (``ARM_KEYS``) goes
    to ``learner.arm`` unless the learner has its own, ``trained_offline`` to the learner's:
    the checkpoints it writes keep saying both."""
    path = Path(path)
    params = learner_parameters_of(learner)
    if trust_pickle is None:
        trust_pickle = bool((params or {}).get("trust_pickle", False))
    state = load_checkpoint(path, trust_pickle)
    if params is not None:
        check_compatible(_trained_for(state), params, f"checkpoint {path}")
    _load_into(path, learner.agent, state)
    learner.episode = int(state.get("episode", 0))
    meta = _trained_for(state)
    if isinstance(meta, dict) and not getattr(learner, "arm", None):
        learner.arm = {k: meta[k] for k in ARM_KEYS if k in meta} or None
    if isinstance(state.get("trained_offline"), dict):  # kept: bringup deploys from it again
        learner.trained_offline = state["trained_offline"]
    return state


def _load_into(path: Path, agent, state: dict) -> dict:
    try:
        agent.load_state_dict(state)
    except (ValueError, TypeError, KeyError) as exc:
        raise ValueError(f"checkpoint {path}: {' '.join(str(exc).split())}") from None
    episode = state.get("episode", 0)
    if isinstance(episode, bool) or not isinstance(episode, int) or episode < 0:
        raise ValueError(f"checkpoint {path}: episode count {episode!r} is not a count")
    return state
