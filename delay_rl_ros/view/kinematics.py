"""The arm's frames from its URDF and a joint state: what robot_state_publisher would send.

ROS-free. :func:`load_urdf` reads the joints of a URDF (name, type, parent and child link,
origin ``xyz``/``rpy``, axis); :func:`joint_transforms` turns joint positions into one
parent → child transform per joint, ``T = T_origin · R(axis, q)`` (URDF's joint convention),
translation plus a unit quaternion ``(x, y, z, w)``. Fixed joints are included (their transform
never changes); a movable joint missing from the joint state is left out, as
robot_state_publisher does. The URDF is parsed with ``xml.etree`` (no entities, no code run).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from delay_rl_ros.core.arm.urdf import robot_element

Quaternion = tuple[float, float, float, float]
Vector = tuple[float, float, float]
MOVABLE = ("revolute", "continuous", "prismatic")


class UrdfError(ValueError):
    """The robot description cannot be used (not XML, a joint without parent/child, ...)."""


@dataclass(frozen=True)
class Joint:
    """One URDF joint: its name, type, links, origin (xyz, rpy) and unit axis."""

    name: str
    type: str
    parent: str
    child: str
    xyz: Vector = (0.0, 0.0, 0.0)
    rpy: Vector = (0.0, 0.0, 0.0)
    axis: Vector = (1.0, 0.0, 0.0)


@dataclass(frozen=True)
class Transform:
    """Pose of ``child`` in ``parent``: translation [m] and rotation quaternion (x, y, z, w)."""

    parent: str
    child: str
    translation: Vector
    rotation: Quaternion


def _floats(text: str | None, default: Vector, what: str) -> Vector:
    if text is None:
        return default
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError:
        raise UrdfError(f"{what}: '{text}' is not three numbers") from None
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise UrdfError(f"{what}: '{text}' is not three finite numbers")
    return values  # type: ignore[return-value]


def parse_urdf(text: str) -> list[Joint]:
    """The joints of the URDF document ``text`` in file order; UrdfError if unusable."""
    try:
        root = robot_element(text, "robot description")
    except ValueError as exc:
        raise UrdfError(str(exc)) from None
    joints = []
    for j in root.findall("joint"):
        name, kind = j.get("name", ""), j.get("type", "")
        parent, child = j.find("parent"), j.find("child")
        if not name or parent is None or child is None or not parent.get("link") \
                or not child.get("link"):
            raise UrdfError(f"joint '{name}' needs a name, a parent link and a child link")
        origin, axis = j.find("origin"), j.find("axis")
        xyz = _floats(origin.get("xyz") if origin is not None else None, (0.0, 0.0, 0.0),
                      f"joint {name} origin xyz")
        rpy = _floats(origin.get("rpy") if origin is not None else None, (0.0, 0.0, 0.0),
                      f"joint {name} origin rpy")
        ax = _floats(axis.get("xyz") if axis is not None else None, (1.0, 0.0, 0.0),
                     f"joint {name} axis")
        norm = math.sqrt(sum(a * a for a in ax))
        if kind in MOVABLE and norm == 0:
            raise UrdfError(f"joint {name}: axis is zero")
        joints.append(Joint(name, kind, parent.get("link"), child.get("link"), xyz, rpy,
                            tuple(a / norm for a in ax) if norm else ax))  # type: ignore[arg-type]
    return joints


def load_urdf(path: str | Path) -> tuple[str, list[Joint]]:
    """The text of the URDF at ``path`` and its joints; UrdfError naming the file if unusable."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise UrdfError(f"{path}: {exc.strerror}") from None
    try:
        return text, parse_urdf(text)
    except UrdfError as exc:
        raise UrdfError(f"{path}: {exc}") from None


def quaternion_multiply(a: Quaternion, b: Quaternion) -> Quaternion:
    """Hamilton product ``a · b`` of (x, y, z, w) quaternions (rotate by b, then by a)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def rpy_quaternion(rpy: Vector) -> Quaternion:
    """URDF's fixed-axis roll, pitch, yaw (R = Rz(yaw) · Ry(pitch) · Rx(roll)) as (x, y, z, w)."""
    r, p, y = (0.5 * v for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), \
        math.cos(y), math.sin(y)
    return (sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


def axis_angle_quaternion(axis: Vector, angle: float) -> Quaternion:
    """Rotation by ``angle`` [rad] about the unit vector ``axis`` as (x, y, z, w)."""
    s = math.sin(0.5 * angle)
    return (axis[0] * s, axis[1] * s, axis[2] * s, math.cos(0.5 * angle))


def joint_transforms(joints: list[Joint], positions: Mapping[str, float]) -> list[Transform]:
    """Parent → child transforms of ``joints`` at ``positions`` (joint name → rad or m).

    A movable joint without a finite position in ``positions`` is skipped.
    """
    out = []
    for j in joints:
        origin = rpy_quaternion(j.rpy)
        if j.type in MOVABLE:
            q = positions.get(j.name)
            if q is None or not math.isfinite(q):
                continue
            if j.type == "prismatic":
                # the child moves by q along the axis expressed in the joint (origin) frame
                shift = _rotate(origin, tuple(q * a for a in j.axis))  # type: ignore[arg-type]
                out.append(Transform(j.parent, j.child,
                                     tuple(o + s for o, s in zip(j.xyz, shift, strict=True)),
                                     origin))  # type: ignore[arg-type]
                continue
            origin = quaternion_multiply(origin, axis_angle_quaternion(j.axis, q))
        out.append(Transform(j.parent, j.child, j.xyz, origin))
    return out


def _rotate(q: Quaternion, v: Vector) -> Vector:
    x, y, z, _ = quaternion_multiply(quaternion_multiply(q, (v[0], v[1], v[2], 0.0)),
                                     (-q[0], -q[1], -q[2], q[3]))
    return (x, y, z)


def movable_joint_names(joints: list[Joint]) -> list[str]:
    """Names of the joints a joint state moves, in URDF order."""
    return [j.name for j in joints if j.type in MOVABLE]
