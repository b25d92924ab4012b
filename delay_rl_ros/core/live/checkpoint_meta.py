"""What a checkpoint's weights mean (``trained_for``, ``policy_metadata``) and the arm they were
trained on (``arm_metadata``): recorded when a checkpoint is written, compared with the
learner's parameters when one is resumed (``check_compatible``: a refusal naming every
difference; ``arm_notes``: notes, never a refusal), turned back into an arm description or
deployment parameters (``checkpoint_arm``, ``deployment_parameters``).

Apart from ``checkpoint`` (the file format and the learner's save/resume) because this is
the record's meaning, not its storage; ``checkpoint`` re-exports these names.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import TYPE_CHECKING, Any

from delay_rl_ros.core.live.checkpoint_file import (  # noqa: F401 (their import path here too)
    _REL_TOL,
    _same,
    _short,
    checkpoint_arm,
)

if TYPE_CHECKING:
    from delay_rl_ros.core.arm.arm_description import ArmDescription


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
