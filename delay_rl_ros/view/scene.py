"""The arm's frames and the goal region as Foxglove messages (``foxglove.messages``). ROS-free.

The goal region of eq. (14) is a box in joint space, |φ1|, |φ2| < ``goal_angle``; drawn in the
arm's base frame it is where the elbow (an arc of radius l1) and the tip (the image of the box
under the forward kinematics, a filled triangle list) must be. Both are computed from the URDF's
joints, so the drawing matches the arm the 3D panel shows.
"""

from __future__ import annotations

import math

from foxglove import messages as fm

from delay_rl_ros.view.kinematics import (
    MOVABLE,
    Joint,
    Transform,
    Vector,
    _rotate,
    joint_transforms,
    movable_joint_names,
    quaternion_multiply,
)

GOAL_COLOR = fm.Color(r=0.1, g=0.75, b=0.25, a=0.9)
GOAL_LINE_THICKNESS = 0.006  # [m]
GOAL_FILL = fm.Color(r=0.1, g=0.75, b=0.25, a=0.35)
GRID_STEPS = 8  # joint-space grid per side whose image fills the tip's goal region


def timestamp(ns: int) -> fm.Timestamp:
    """Integer nanoseconds → a Foxglove timestamp."""
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return fm.Timestamp(sec=sec, nsec=nsec)


def frame_transforms(transforms: list[Transform], stamp_ns: int) -> fm.FrameTransforms:
    """``transforms`` as one ``foxglove.FrameTransforms`` message stamped ``stamp_ns``."""
    t = timestamp(stamp_ns)
    return fm.FrameTransforms(transforms=[
        fm.FrameTransform(timestamp=t, parent_frame_id=tf.parent, child_frame_id=tf.child,
                          translation=fm.Vector3(x=tf.translation[0], y=tf.translation[1],
                                                 z=tf.translation[2]),
                          rotation=fm.Quaternion(x=tf.rotation[0], y=tf.rotation[1],
                                                 z=tf.rotation[2], w=tf.rotation[3]))
        for tf in transforms])


def frame_origins(joints: list[Joint], positions: dict[str, float], root: str) -> dict[str, Vector]:
    """Where each link's origin is in ``root`` at ``positions`` (the tree walked from root)."""
    poses: dict[str, tuple[Vector, tuple]] = {root: ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))}
    pending = joint_transforms(joints, positions)
    while pending:
        ready = [tf for tf in pending if tf.parent in poses]
        if not ready:
            break  # the rest hangs off another root
        for tf in ready:
            p, q = poses[tf.parent]
            shift = _rotate(q, tf.translation)
            poses[tf.child] = (tuple(a + b for a, b in zip(p, shift, strict=True)),
                               quaternion_multiply(q, tf.rotation))
            pending.remove(tf)
    return {link: p for link, (p, _) in poses.items()}


def arm_frames(joints: list[Joint]) -> tuple[str, str, str]:
    """``(root, elbow, tip)`` of a two-joint arm: the first joint's parent, the second movable
    joint's child (whose origin is the elbow) and a link no joint hangs from (the tip)."""
    movable = [j for j in joints if j.type in MOVABLE]
    if len(movable) < 2:
        raise ValueError(f"the goal region needs an arm of two movable joints, the robot "
                         f"description has {len(movable)}")
    parents = {j.parent for j in joints}
    leaves = [j.child for j in joints if j.child not in parents]
    return movable[0].parent, movable[1].child, leaves[-1]


def goal_region_outline(joints: list[Joint], goal_angle: float
                        ) -> tuple[list[Vector], list[tuple[Vector, Vector, Vector]]]:
    """The elbow's arc and the tip's region (triangles) in the arm's root frame for
    |φ1|, |φ2| ≤ goal_angle.

    The tip's region is the image of the joint-space box, triangulated on a grid: the stretched
    arm (φ2 = 0, the goal itself) is a singular pose of the kinematics, where the image folds,
    so the image of the box's boundary alone would not outline it.
    """
    root, elbow, tip = arm_frames(joints)
    first, second = movable_joint_names(joints)[:2]
    n = GRID_STEPS
    steps = [-goal_angle + 2 * goal_angle * i / n for i in range(n + 1)]
    arc = [frame_origins(joints, {first: q1, second: 0.0}, root)[elbow] for q1 in steps]
    grid = [[frame_origins(joints, {first: q1, second: q2}, root)[tip] for q2 in steps]
            for q1 in steps]
    triangles = []
    for i in range(n):
        for j in range(n):
            a, b, c, d = grid[i][j], grid[i + 1][j], grid[i + 1][j + 1], grid[i][j + 1]
            triangles += [(a, b, c), (a, c, d)]
    return arc, triangles


def goal_region_scene(joints: list[Joint], goal_angle: float, stamp_ns: int) -> fm.SceneUpdate:
    """The goal region as a ``foxglove.SceneUpdate`` entity ``goal_region`` in the root frame."""
    if not (math.isfinite(goal_angle) and goal_angle > 0):
        raise ValueError(f"goal_angle must be a finite number > 0, got {goal_angle!r}")
    arc, triangles = goal_region_outline(joints, goal_angle)
    root = arm_frames(joints)[0]
    line = fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip,
                            thickness=GOAL_LINE_THICKNESS, color=GOAL_COLOR,
                            points=[fm.Point3(x=x, y=y, z=z) for x, y, z in arc])
    fill = fm.TriangleListPrimitive(color=GOAL_FILL, points=[
        fm.Point3(x=x, y=y, z=z) for triangle in triangles for x, y, z in triangle])
    return fm.SceneUpdate(entities=[fm.SceneEntity(
        timestamp=timestamp(stamp_ns), frame_id=root, id="goal_region", frame_locked=True,
        lines=[line], triangles=[fill])])
