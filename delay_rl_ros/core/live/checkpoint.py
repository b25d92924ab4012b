"""Learner checkpoints: weights, counters, RNG state and what the policy was trained for, in one
file that cannot run code when loaded, written atomically.

Format (version ``FORMAT_VERSION``): a NumPy ``.npz`` archive (a zip; the file keeps whatever
name the user gives it) holding the state's arrays (``weights``) and one ``uint8`` array
``__meta__``: the UTF-8 JSON of every other entry (method, rates, counters, the RNG state, the
episode count, ``trained_for``, ``trained_offline``, ...). It is read with
``numpy.load(allow_pickle=False)`` and ``json.loads``: neither can run code.

``trained_for`` (``policy_metadata``) is what the weights mean: arm model, torque grid, h, goal
protocol, region and pose, joint names, table size, tile widths and method. ``resume_learner``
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

import hashlib
import io
import json
import math
import os
import pickle
import threading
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
#: relative tolerance of the float comparisons of ``check_compatible``
_REL_TOL = 1e-9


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


# ------------------------------------------------------------------------- what it was for
def policy_metadata(params) -> dict[str, Any]:
    """What a policy trained with the learner parameters ``params`` (a ``LearnerParameters`` or
    a mapping of them) is for: the entries that fix the meaning of its weights and of its task
    (``check_compatible`` compares them), the joints and tiles its arm description gives."""
    from delay_rl_ros.core.learning.agents import Method
    from delay_rl_ros.core.live.learner_parameters import ARM_FIELDS, LearnerParameters

    p = LearnerParameters.from_dict(params)
    method = Method.parse(p.algorithm)
    arm = p.arm()
    return {
        "method": method.name,
        "arm": dict(zip(ARM_FIELDS, p.identify_arm, strict=True)),
        "torque_grid": arm.torque_grid().tolist(),
        "h": p.control_period,
        "goal_protocol": "absorbing" if p.end_on_goal else "hold",
        "goal_region": [p.goal_angle, p.goal_velocity],
        "goal_pose": list(p.goal_pose) or [0.0] * p.n_joints,
        "joint_names": list(p.joint_names),
        "table_size": p.table_size,
        "state_widths": p.state_widths,
        "augment_steps": p.augment_steps if method.augmented else 0,
        "tiles": {"widths": list(arm.state_widths()), "wrapped": list(arm.continuous)},
    }


#: metadata key → the learner parameters that set it (named in a refusal)
_PARAMETER_OF = {
    "method": "algorithm", "arm": "identify_arm", "torque_grid": "torque_limits/torque_steps",
    "h": "control_period", "goal_protocol": "end_on_goal",
    "goal_region": "goal_angle/goal_velocity", "goal_pose": "goal_pose",
    "joint_names": "joint_names",
    "table_size": "table_size", "state_widths": "state_widths", "augment_steps": "augment_steps",
    "tiles": "arm_description",
}


#: the ``trained_for`` entries of the arm a policy was trained on (``arm_metadata``)
ARM_KEYS = ("arm_description", "plant", "model", "randomize")


def model_identity(path: str | Path | None) -> dict[str, str] | None:
    """A model file as a checkpoint names it: its file name and the SHA-256 of its content (not
    its path: the same model elsewhere is the same model). None: no model file."""
    if not path:
        return None
    path = Path(path)
    return {"name": path.name, "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}


def arm_metadata(description, plant: str = "analytic", model: str | Path | None = None,
                 randomize: bool = False) -> dict[str, Any]:
    """What ``trained_for`` records of the arm a policy was trained on: the ``ArmDescription``
    (``as_dict``, its model by file name), the plant engine, the model file
    (``model_identity``) and the domain randomization (on/off and, when on, its ranges)."""
    desc = description.as_dict()
    desc["model"] = Path(desc["model"]).name if desc.get("model") else ""
    return {"arm_description": desc, "plant": str(plant), "model": model_identity(model),
            "randomize": {"on": bool(randomize),
                          "ranges": desc["randomize"] if randomize else {}}}


def arm_notes(meta: dict[str, Any] | None, arm: dict[str, Any] | None) -> list[str]:
    """The differences between the arm a checkpoint's ``trained_for`` was trained on and
    ``arm`` (an ``arm_metadata``: where it runs now), one short line each; informational (a
    policy trained on a model runs on the real arm). Nothing when either does not say."""
    if not isinstance(meta, dict) or not arm:
        return []
    notes = []
    for key in ARM_KEYS:
        if key in meta and key in arm and not _same(meta[key], arm[key]):
            was, now = meta[key], arm[key]
            if key == "model":
                was, now = (_model_text(m) for m in (was, now))
            elif key == "arm_description" and isinstance(was, dict) and isinstance(now, dict):
                fields = [k for k in now if k in was and not _same(was[k], now[k])]
                was = {k: was[k] for k in fields}
                now = {k: now[k] for k in fields}
            notes.append(f"trained with {key} {_short(was)}, here {_short(now)}")
    return notes


def _model_text(model: Any) -> str:
    if not isinstance(model, dict):
        return "none" if not model else str(model)
    return f"{model.get('name')} (sha256 {str(model.get('sha256', ''))[:12]})"


def describe_arm(meta: dict[str, Any] | None) -> str:
    """One line on the arm a ``trained_for`` was trained on ('' when it does not say); any
    shape of entry is shown, none raises (a checkpoint is user input)."""
    if not isinstance(meta, dict) or "plant" not in meta:
        return ""
    model = meta.get("model")
    desc, rnd = meta.get("arm_description"), meta.get("randomize")
    goal = desc.get("goal") if isinstance(desc, dict) else None
    pose = goal.get("pose") if isinstance(goal, dict) else None
    on = rnd.get("on") if isinstance(rnd, dict) else rnd
    where = f" {_model_text(model)}" if model else ""
    return (f"trained on plant {meta['plant']}{where}, goal pose {_short(pose)}, "
            f"randomize {'on' if on else 'off'}")


def checkpoint_arm(state: dict) -> ArmDescription | None:
    """The ``ArmDescription`` a checkpoint records (``trained_for``'s ``arm_description``, or
    ``trained_offline``'s) whose tiles are the ones its weights were learned on; None when it
    records none, or not the tiles (a checkpoint from before they were recorded learned the
    parameters' tiles, whatever its description says). A malformed record is a ValueError."""
    from delay_rl_ros.core.arm.arm_description import ArmDescription

    meta = _trained_for(state)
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


def deployment_parameters(state: dict, path: str | Path | None = None
                          ) -> tuple[dict[str, Any], dict[str, Any]]:
    """What a checkpoint written by ``train arm`` needs where it is deployed: the learner
    parameters its ``trained_for`` compares (``trained_offline.params``'s) and, for a policy
    trained on a MuJoCo model, sim_node's ``plant``, ``model``, ``joints`` and
    ``start_distribution: model``. ``({}, {})`` for a checkpoint that does not say. With its
    ``path``, an arm whose tiles the parameters alone do not give (limited joints, other
    ranges) is deployed by ``arm_description: <the checkpoint>``."""
    offline = state.get("trained_offline")
    if not isinstance(offline, dict) or not isinstance(offline.get("params"), dict):
        return {}, {}
    names = {n for v in _PARAMETER_OF.values() for n in v.split("/")}
    learner = {k: v for k, v in offline["params"].items() if k in names}
    if path is not None and not learner.get("arm_description"):
        from delay_rl_ros.core.live.learner_parameters import LEARNER_DEFAULTS, LearnerParameters

        arm = checkpoint_arm(state)
        plain = LearnerParameters.from_dict(LEARNER_DEFAULTS | learner).arm()
        if arm is not None and not same_layout(arm, plain):
            learner["arm_description"] = str(Path(path).resolve())
    plant = offline.get("plant") or {}
    sim: dict[str, Any] = {}
    if isinstance(plant, dict) and plant.get("plant") == "mujoco":
        model = str(plant.get("model") or "")
        if model and Path(model).is_file():
            model = str(Path(model).resolve())
        sim = {"plant": "mujoco", "model": model, "start_distribution": "model"}
        if plant.get("joints"):
            sim["joints"] = [str(j) for j in plant["joints"]]
    return learner, sim


def same_layout(a: ArmDescription, b: ArmDescription) -> bool:
    """Whether two arm descriptions give the same Q layout (tiles, wraps, grid)."""
    return (a.joints == b.joints and _same(a.state_widths(), b.state_widths())
            and a.continuous == b.continuous
            and _same(a.torque_grid().tolist(), b.torque_grid().tolist()))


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


def check_compatible(meta: dict[str, Any] | None, params: dict[str, Any],
                     where: str = "checkpoint", arm: dict[str, Any] | None = None) -> list[str]:
    """Refuse (one-line ValueError naming every difference) a policy trained for something
    other than what the learner parameters ``params`` describe. ``meta`` is a checkpoint's
    ``trained_for`` (None: an old checkpoint that does not say; nothing to compare; an entry it
    lacks is not compared). Returns ``arm_notes(meta, arm)``: the arm's differences, which
    only inform (the plant, its model, the domain randomization)."""
    if meta is None:
        return []
    if not isinstance(meta, dict):
        raise ValueError(f"{where}: trained_for is not a mapping")
    want = policy_metadata(params)
    joints = meta.get("joint_names")
    hint = ("; a checkpoint deploys only on the joints it was trained for (joint_names, "
            "arm_description)")
    if isinstance(joints, list) and len(joints) != len(want["joint_names"]):
        # another number of joints: the grid, the pose and the tiles differ with it
        raise ValueError(f"{where} was trained for another setup: joint_names {_short(joints)} "
                         f"(this learner: {_short(want['joint_names'])}){hint}")
    want = dict(sorted(want.items(), key=lambda kv: kv[0] != "joint_names"))  # joints first
    diffs = [f"{key} {_short(meta[key])} (this learner: {_short(value)}, "
             f"parameter {_PARAMETER_OF[key]})"
             for key, value in want.items() if key in meta and not _same(meta[key], value)]
    if diffs:
        other_joints = joints is not None and not _same(joints, want["joint_names"])
        raise ValueError(f"{where} was trained for another setup: {'; '.join(diffs)}"
                         f"{hint if other_joints else ''}")
    return arm_notes(meta, arm)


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


def _trained_for(state: dict) -> dict | None:
    """``trained_for``, or for an old ``train arm`` checkpoint, from its recorded parameters."""
    if "trained_for" in state:
        return state["trained_for"]
    offline = state.get("trained_offline")
    if isinstance(offline, dict) and isinstance(offline.get("params"), dict):
        from delay_rl_ros.core.live.learner_parameters import LEARNER_DEFAULTS
        try:
            return policy_metadata(LEARNER_DEFAULTS | offline["params"])
        except (KeyError, TypeError, ValueError):
            return None
    return None


def _load_into(path: Path, agent, state: dict) -> dict:
    try:
        agent.load_state_dict(state)
    except (ValueError, TypeError, KeyError) as exc:
        raise ValueError(f"checkpoint {path}: {' '.join(str(exc).split())}") from None
    episode = state.get("episode", 0)
    if isinstance(episode, bool) or not isinstance(episode, int) or episode < 0:
        raise ValueError(f"checkpoint {path}: episode count {episode!r} is not a count")
    return state
