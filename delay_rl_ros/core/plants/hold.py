"""Joints the learner does not act on, held at a pose by the plant's own controller (issue 28,
item 2), the way LEO's published walking learned three of its seven joints and held the other
four with simple P controllers.

A held joint gets a PD servo of the plant, τ = kp (pose − q) − kd q̇ (N·m; kp in N·m/rad, kd in
N·m·s/rad), integrated by the physics engine with the rest of the arm (MuJoCo's position
actuator: ``gain`` kp, ``bias`` [0, −kp, −kd]), limited to the joint's torque range, plus, with
``gravity_compensation``, the model's gravity torque at that joint (``qfrc_bias`` at the
current pose, at rest), held over each ``advance`` call. The learner's own joints feel the held
links' weight and motion as they would on the robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from delay_rl_ros.core.validation import finite_number


def _per_joint(name: str, values: Any, n: int) -> tuple[float, ...]:
    """``values`` as n finite numbers (a single number applies to every joint)."""
    if isinstance(values, (int, float)) and not isinstance(values, bool):
        values = [values] * n
    try:
        out = tuple(finite_number(f"hold.{name}", v) for v in values)
    except TypeError:
        raise ValueError(f"hold.{name} must be a number or one per held joint, "
                         f"got {values!r}") from None
    if len(out) != n:
        raise ValueError(f"hold.{name} must have one value per held joint ({n}), got "
                         f"{len(out)}")
    return out


@dataclass(frozen=True)
class HoldSpec:
    """Which joints are held, where, and how stiffly (module docstring); validated here."""

    joints: tuple[str, ...]
    pose: tuple[float, ...]
    kp: tuple[float, ...]
    kd: tuple[float, ...]
    gravity_compensation: bool = True

    def __post_init__(self) -> None:
        names = tuple(self.joints)
        if not names or not all(isinstance(j, str) and j for j in names):
            raise ValueError(f"hold.joints must name the held joints, got {list(names)!r}")
        if len(set(names)) != len(names):
            raise ValueError(f"hold.joints must be distinct, got {list(names)!r}")
        n = len(names)
        object.__setattr__(self, "joints", names)
        object.__setattr__(self, "pose", _per_joint("pose", self.pose, n))
        object.__setattr__(self, "kp", _per_joint("kp", self.kp, n))
        object.__setattr__(self, "kd", _per_joint("kd", self.kd, n))
        if any(k <= 0 for k in self.kp) or any(k < 0 for k in self.kd):
            raise ValueError(f"hold.kp must be > 0 and hold.kd >= 0, got {list(self.kp)} and "
                             f"{list(self.kd)}")
        if not isinstance(self.gravity_compensation, bool):
            raise ValueError(f"hold.gravity_compensation must be true or false, got "
                             f"{self.gravity_compensation!r}")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> HoldSpec:
        """From the description's ``hold:`` section: ``joints``, ``pose`` (rad; default 0),
        ``kp``, ``kd`` (a number or one per joint), ``gravity_compensation`` (default true)."""
        if not isinstance(data, dict):
            raise ValueError(f"hold must be a mapping (joints, pose, kp, kd), got {data!r}")
        unknown = sorted(set(data) - {"joints", "pose", "kp", "kd", "gravity_compensation"})
        if unknown:
            raise ValueError(f"hold: unknown key(s) {unknown} (joints, pose, kp, kd, "
                             f"gravity_compensation)")
        joints = data.get("joints") or ()
        if isinstance(joints, str):
            joints = [joints]
        return cls(tuple(joints), data.get("pose", 0.0), data.get("kp", ()), data.get("kd", 0.0),
                   data.get("gravity_compensation", True))

    def as_dict(self) -> dict[str, Any]:
        return {"joints": list(self.joints), "pose": list(self.pose), "kp": list(self.kp),
                "kd": list(self.kd), "gravity_compensation": self.gravity_compensation}

    def check_pose(self, ranges: dict[str, tuple[float, float] | None]) -> None:
        """A one-line error for a pose outside its joint's range (``ranges``: None = unlimited)."""
        for name, q in zip(self.joints, self.pose, strict=True):
            r = ranges.get(name)
            if r is not None and not r[0] <= q <= r[1]:
                raise ValueError(f"hold.pose of {name} ({q:g} rad) is outside its range "
                                 f"[{r[0]:g}, {r[1]:g}]")
            if r is None and not -math.pi <= q <= math.pi:
                raise ValueError(f"hold.pose of {name} ({q:g} rad) must be within ±π (the "
                                 f"joint is continuous)")
