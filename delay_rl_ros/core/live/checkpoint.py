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

import io
import json
import os
import pickle
import threading
from pathlib import Path
from typing import Any

import numpy as np

from delay_rl_ros.core.live.checkpoint_meta import (  # noqa: F401 (their import path here too)
    ARM_KEYS,
    _trained_for,
    arm_metadata,
    arm_notes,
    check_compatible,
    checkpoint_arm,
    deployment_parameters,
    describe_arm,
    model_identity,
    policy_metadata,
    same_layout,
)

#: What every checkpoint holds (``TDAgent.state_dict``).
CHECKPOINT_KEYS = ("method", "weights", "updates", "rng")
FORMAT_VERSION = 1
_META = "__meta__"
_ZIP_MAGIC = b"PK\x03\x04"
_PICKLE_HINT = ("an old pickle checkpoint: it can run code when loaded; if you wrote it "
                "yourself, load it with --trust-pickle (learner node: trust_pickle:=true) and "
                "it is saved in the new format next time")


# ------------------------------------------------------------------------------ file format
def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def _write(f, state: dict) -> None:
    """``state`` in the checkpoint format to the binary file ``f`` (its ndarray entries as
    arrays, the rest as JSON)."""
    arrays = {k: np.ascontiguousarray(v) for k, v in state.items() if isinstance(v, np.ndarray)}
    meta = {k: _jsonable(v) for k, v in state.items() if k not in arrays}
    meta["format"] = FORMAT_VERSION
    for name, a in arrays.items():
        if a.dtype == object:
            raise ValueError(f"checkpoint entry {name!r} is an object array")
    blob = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    np.savez(f, **arrays, **{_META: blob})  # a file object: no ".npz" appended to the name


def checkpoint_bytes(state: dict) -> bytes:
    """``state`` in the checkpoint format, in memory (tests, the fuzzer)."""
    buf = io.BytesIO()
    _write(buf, state)
    return buf.getvalue()


def save_checkpoint(path: Path, state: dict) -> None:
    """Write ``state`` to ``path`` via a temporary file and a rename (never half-written)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            _write(f, state)
            f.flush()
            os.fsync(f.fileno())
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)


def _read_npz(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as npz:
        if _META not in npz.files:
            raise ValueError("no metadata entry")
        meta = json.loads(npz[_META].tobytes().decode())
        if not isinstance(meta, dict):
            raise ValueError("metadata is not a JSON object")
        arrays = {k: npz[k] for k in npz.files if k != _META}
    meta.pop("format", None)
    return meta | arrays


def load_checkpoint(path: Path, trust_pickle: bool = False) -> dict:
    """Read a checkpoint; a missing, truncated or foreign file raises a one-line ValueError.
    An old pickle checkpoint is read only with ``trust_pickle``."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError as exc:
        raise ValueError(f"checkpoint {path} cannot be read: {exc.strerror or exc}") from None
    try:
        if head == _ZIP_MAGIC:
            state = _read_npz(path)
        elif head[:1] == b"\x80" and not trust_pickle:
            raise ValueError(f"checkpoint {path} is {_PICKLE_HINT}")
        elif trust_pickle:
            with open(path, "rb") as f:
                state = pickle.load(f)  # noqa: S301 - only on the user's explicit trust
        else:
            raise ValueError(f"checkpoint {path} is not a delay_rl_ros checkpoint "
                             "(not an .npz archive)")
    except ValueError as exc:
        if str(exc).startswith(f"checkpoint {path}"):
            raise
        raise ValueError(f"checkpoint {path} cannot be read: {' '.join(str(exc).split())}") \
            from None
    except Exception as exc:  # noqa: BLE001 - zip, zlib, pickle, JSON: any junk is one line
        why = " ".join(str(exc).split()) or type(exc).__name__
        raise ValueError(f"checkpoint {path} cannot be read ({type(exc).__name__}: {why})") \
            from None
    missing = [k for k in CHECKPOINT_KEYS if k not in state] if isinstance(state, dict) else []
    if not isinstance(state, dict) or missing:
        why = f" (no {', '.join(missing)})" if missing else ""
        raise ValueError(f"checkpoint {path} is not a delay_rl_ros checkpoint{why}")
    return state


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
