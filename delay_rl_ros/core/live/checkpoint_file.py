"""The checkpoint file and the arm it records, with nothing of the learner parameters: what the
parameters themselves read (an ``arm_description`` that names a checkpoint) and what
``checkpoint`` (the learner's save/resume) and ``checkpoint_meta`` (the record's meaning) build
on, so that the three import in one direction. Both re-export these names. The format: see
``checkpoint``'s docstring."""

from __future__ import annotations

import io
import json
import math
import os
import pickle
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from delay_rl_ros.core.arm.arm_description import ArmDescription


#: What every checkpoint holds (``TDAgent.state_dict``).
CHECKPOINT_KEYS = ("method", "weights", "updates", "rng")


FORMAT_VERSION = 1


_META = "__meta__"


_ZIP_MAGIC = b"PK\x03\x04"


_PICKLE_HINT = ("an old pickle checkpoint: it can run code when loaded; if you wrote it "
                "yourself, load it with --trust-pickle (learner node: trust_pickle:=true) and "
                "it is saved in the new format next time")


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


#: relative tolerance of the float comparisons of ``check_compatible``
_REL_TOL = 1e-9


def checkpoint_arm(state: dict) -> ArmDescription | None:
    """The ``ArmDescription`` a checkpoint records (``trained_for``'s ``arm_description``, or
    ``trained_offline``'s) whose tiles are the ones its weights were learned on; None when it
    records none, or not the tiles (a checkpoint from before they were recorded learned the
    parameters' tiles, whatever its description says). A malformed record is a ValueError."""
    from delay_rl_ros.core.arm.arm_description import ArmDescription

    meta = state.get("trained_for")  # none: an old checkpoint, the parameters' tiles
    if not isinstance(meta, dict) or not isinstance(meta.get("tiles"), dict) \
            or "trained_for" not in state:
        return None
    desc = meta.get("arm_description")
    offline = state.get("trained_offline")
    if not isinstance(desc, dict) and isinstance(offline, dict):
        desc = offline.get("arm_description")
    if not isinstance(desc, dict):
        return None
    arm = ArmDescription.from_dict(desc)
    tiles = {"widths": list(arm.state_widths()), "wrapped": list(arm.continuous)}
    if not _same(tiles, meta["tiles"]):
        raise ValueError(f"its arm description's tiles {_short(tiles)} are not those it "
                         f"records {_short(meta['tiles'])}")
    return arm


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) or isinstance(b, float):
        try:
            return math.isclose(float(a), float(b), rel_tol=_REL_TOL, abs_tol=1e-12)
        except (TypeError, ValueError):
            return False
    return a == b


def _short(value: Any) -> str:
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} {_short(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list) and value and isinstance(value[0], list):  # the torque grid
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 2:
            lim = "/".join(f"{v:g}" for v in np.abs(arr).max(axis=0))
            steps = "x".join(str(len(np.unique(arr[:, j]))) for j in range(arr.shape[1]))
            return f"±{lim} Nm, {steps}"
    if isinstance(value, list):
        return "[" + ", ".join(_short(v) for v in value) + "]"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)
