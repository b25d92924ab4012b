"""The ``mujoco`` plant engine: any MJCF or URDF arm, stepped by MuJoCo (imported lazily).

The model's hinge and slide joints are the state (``nq == nv``: no free or ball joints), in the
model's order; ``joints`` names the actuated ones (default: all; the others, targets or passive
joints, are left alone). The engine replaces the model's actuators by one torque motor per
actuated joint (gear 1, what JointGroupEffortController commands), limited by the joint's
``actuatorfrcrange`` or by what the model's own motor could give (``gear`` × ``ctrlrange``,
``forcerange``). It steps with
RK4 at sub-steps of at most ``max_substep`` (the analytic plant's 10 ms), all sub-steps of a call
in one ``mj_step(..., nstep=n)`` so no Python runs between them.

Reality knobs (``PlantKnobs``): masses and inertias of all bodies × ``mass_scale``, joint damping
× ``damping_scale``, ``coulomb_friction`` as MuJoCo's ``frictionloss`` and ``armature`` added at
the actuated joints, ``motor_lag`` as the motors' first-order ``filter`` dynamics (``filterexact``
is badly integrated under RK4 in MuJoCo 4.1: measured 0.92 of the step after 6 time constants).
Unlike the analytic arm, velocities are not clipped: a real arm has no such clip. One engine
owns one ``MjData``: call it from one thread at a time (the sim's tick thread is the only one).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from delay_rl_ros.core.envs.two_link_arm import DEFAULT_MAX_SUBSTEP
from delay_rl_ros.core.plants.engine_base import EngineBase
from delay_rl_ros.core.plants.hold import HoldSpec
from delay_rl_ros.core.plants.knobs import PlantKnobs

MOTOR_PREFIX = "delay_rl_motor_"
HOLD_PREFIX = "delay_rl_hold_"


def _import_mujoco():
    try:
        import mujoco
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ValueError("plant 'mujoco' needs the mujoco package (pip install -r "
                         "requirements.txt)") from exc
    return mujoco


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _actuator_torque_limits(mj, spec, model_name: str, joints: Sequence[str]) -> np.ndarray:
    """Per joint of ``joints``: the largest torque the model's own actuators on it can give,
    ``|gear|`` × the smaller ``|ctrlrange|`` bound where the control is limited, capped by
    ``forcerange`` where the force is; inf where the model has none (or does not limit it).
    Read from the model as written, before the engine replaces its actuators."""
    limits = np.full(len(joints), np.inf)
    if not len(spec.actuators):
        return limits
    try:
        m = spec.compile()
    except Exception as exc:  # noqa: BLE001 - MuJoCo's compiler errors are many types
        raise ValueError(f"model {model_name}: MuJoCo cannot compile it: "
                         f"{str(exc).splitlines()[0]}") from exc
    for a in range(m.nu):
        if m.actuator_trntype[a] != mj.mjtTrn.mjTRN_JOINT:
            continue
        name = m.joint(int(m.actuator_trnid[a, 0])).name
        if name not in joints:
            continue
        gear = abs(float(m.actuator_gear[a, 0]))
        torque = math.inf
        if m.actuator_ctrllimited[a]:
            lo, hi = m.actuator_ctrlrange[a]
            torque = gear * min(abs(float(lo)), abs(float(hi)))
        if m.actuator_forcelimited[a]:
            lo, hi = m.actuator_forcerange[a]
            torque = min(torque, min(abs(float(lo)), abs(float(hi))))
        j = joints.index(name)
        limits[j] = torque if math.isinf(limits[j]) else max(limits[j], torque)
    return limits


def _load_spec(mj, path: Path):
    """The model file's MjSpec; a one-line ValueError if it is missing or does not parse."""
    if not path.is_file():
        raise ValueError(f"model file {str(path)!r} does not exist")
    try:
        return mj.MjSpec.from_file(str(path))
    except Exception as exc:  # noqa: BLE001 - MuJoCo's parser errors are many types
        raise ValueError(f"model {path.name}: MuJoCo cannot load it: "
                         f"{str(exc).splitlines()[0]}") from exc


def _actuated_joints(mj, spec, model_name: str, joints: Sequence[str],
                     hold: HoldSpec | None = None) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(the actuated joints: ``joints`` or all but the held, every joint); hinge and slide
    joints only; a ``hold`` checked against them (``_checked_hold``)."""
    all_joints = [j.name for j in spec.joints]
    if hold is not None and not joints:
        joints = tuple(j for j in all_joints if j not in hold.joints)
    bad = [j.name or "<unnamed>" for j in spec.joints
           if j.type not in (mj.mjtJoint.mjJNT_HINGE, mj.mjtJoint.mjJNT_SLIDE)]
    if bad or not all_joints:
        raise ValueError(f"model {model_name}: the mujoco plant needs hinge or slide joints "
                         f"only, got {'none' if not all_joints else ', '.join(bad)}")
    joints = tuple(joints) or tuple(all_joints)
    unknown = [j for j in joints if j not in all_joints]
    if unknown or len(set(joints)) != len(joints):
        raise ValueError(f"parameter 'joints' must name distinct joints of {model_name} "
                         f"({', '.join(all_joints)}), got {list(joints)!r}")
    if hold is not None:
        _checked_hold(spec, model_name, joints, tuple(all_joints), hold)
    return joints, tuple(all_joints)


def _motors_on(mj, spec, joints: tuple[str, ...], motor_lag: float,
               hold: HoldSpec | None = None, hold_limits: np.ndarray | None = None) -> None:
    """Replace the model's actuators by one unit-gain torque motor per actuated joint (a
    first-order filter of time constant ``motor_lag`` if > 0), then one PD servo per held
    joint (``plants.hold``: MuJoCo's position actuator, force-limited to ``hold_limits``);
    integrate with RK4."""
    for act in list(spec.actuators):
        spec.delete(act)
    for name in joints:
        act = spec.add_actuator(name=MOTOR_PREFIX + name, target=name,
                                trntype=mj.mjtTrn.mjTRN_JOINT)
        act.gainprm[0] = 1.0
        if motor_lag > 0:
            act.dyntype = mj.mjtDyn.mjDYN_FILTER
            act.dynprm[0] = motor_lag
    for i, name in enumerate(hold.joints if hold else ()):
        act = spec.add_actuator(name=HOLD_PREFIX + name, target=name,
                                trntype=mj.mjtTrn.mjTRN_JOINT)
        act.gainprm[0] = hold.kp[i]
        act.biastype = mj.mjtBias.mjBIAS_AFFINE
        act.biasprm[0:3] = [0.0, -hold.kp[i], -hold.kd[i]]
        if hold_limits is not None and math.isfinite(hold_limits[i]):
            act.forcelimited = True
            act.forcerange = [-hold_limits[i], hold_limits[i]]
    spec.option.integrator = mj.mjtIntegrator.mjINT_RK4


def _checked_hold(spec, model_name: str, joints: tuple[str, ...], all_joints: tuple[str, ...],
                  hold: HoldSpec) -> None:
    """One line for a held joint that is not in the model, is learned too, or is held outside
    its range."""
    for name in hold.joints:
        if name not in all_joints:
            raise ValueError(f"hold.joints: {name!r} is not a joint of {model_name} "
                             f"({', '.join(all_joints)})")
        if name in joints:
            raise ValueError(f"hold.joints: {name!r} is learned (in joints): a joint is "
                             f"either learned or held")
    ranges = {}
    for j in spec.joints:
        if j.name in hold.joints:
            limited = j.limited == 1 or (j.limited == 2 and j.range[0] < j.range[1])
            ranges[j.name] = (float(j.range[0]), float(j.range[1])) if limited else None
    hold.check_pose(ranges)


class MujocoEngine(EngineBase):
    """A MuJoCo model as a plant engine (see ``plants.PlantEngine`` for the contract)."""

    name = "mujoco"

    def __init__(self, model: str | Path, joints: Sequence[str] = (),
                 knobs: PlantKnobs | None = None,
                 max_substep: float = DEFAULT_MAX_SUBSTEP, hold: HoldSpec | None = None
                 ) -> None:
        mj = _import_mujoco()
        self._mj = mj
        if not (math.isfinite(max_substep) and max_substep > 0):
            raise ValueError(f"max_substep must be a finite number > 0, got {max_substep!r}")
        self.max_substep = float(max_substep)
        self.knobs = PlantKnobs() if knobs is None else knobs
        path = Path(model)
        spec = _load_spec(mj, path)
        self.model_path = path
        joints, all_joints = _actuated_joints(mj, spec, path.name, joints, hold)
        self.joint_names = joints
        self.state_joints = all_joints
        self.hold = hold
        authored = _actuator_torque_limits(mj, spec, path.name, joints)
        hold_limits = hold and _actuator_torque_limits(mj, spec, path.name, hold.joints)
        _motors_on(mj, spec, joints, self.knobs.motor_lag, hold, hold_limits)
        k = self.knobs
        try:
            m = spec.compile()
        except Exception as exc:  # noqa: BLE001
            raise ValueError(f"model {path.name}: MuJoCo cannot compile it: "
                             f"{str(exc).splitlines()[0]}") from exc
        if m.nq != m.nv:
            raise ValueError(f"model {path.name}: nq != nv")
        m.body_mass[1:] *= k.mass_scale
        m.body_inertia[1:] *= k.mass_scale
        m.dof_damping[:] *= k.damping_scale
        self._jnt = np.array([m.joint(j).id for j in joints])
        dofs = m.jnt_dofadr[self._jnt]
        m.dof_frictionloss[dofs] += k.coulomb_friction
        m.dof_armature[dofs] += k.armature
        self.model = m
        self.data = mj.MjData(m)
        self.n_joints = len(joints)
        self.nq = m.nq
        limited = m.jnt_actfrclimited[self._jnt].astype(bool)
        hi = np.minimum(np.abs(m.jnt_actfrcrange[self._jnt, 0]),
                        np.abs(m.jnt_actfrcrange[self._jnt, 1]))
        self.torque_limits = np.minimum(np.where(limited, hi, np.inf), authored)
        """Per actuated joint: the joint's ``actuatorfrcrange``, or what the model's own motor on
        it could give (``gear`` × ``ctrlrange``, ``forcerange``), whichever is smaller."""
        self.qpos_index = m.jnt_qposadr[self._jnt].copy()
        """Per actuated joint: its position's index in ``qpos`` (other joints: targets,
        objects, passive joints, are state joints the learner does not act on)."""
        self.qvel_index = m.jnt_dofadr[self._jnt].copy()
        all_ids = np.arange(m.njnt)
        self.continuous = ((m.jnt_type[all_ids] == mj.mjtJoint.mjJNT_HINGE)
                           & ~m.jnt_limited[all_ids].astype(bool))
        """Per state joint: an unlimited hinge, reported in [−π, π) unless unwrapped."""
        self.goal = self.keyframe("goal")
        """The model's ``goal`` keyframe positions (None: it has none)."""
        self.home = self.keyframe("home")
        self._init_hold(hold)

    def _init_hold(self, hold: HoldSpec | None) -> None:
        """The held joints' indices, their servos' setpoints, the gravity scratch data."""
        m = self.model
        ids = [m.joint(j).id for j in hold.joints] if hold is not None else []
        self._hold_dofs = m.jnt_dofadr[ids].copy() if ids else np.zeros(0, dtype=np.int64)
        """Per held joint: its index in ``qvel``."""
        self.hold_index = m.jnt_qposadr[ids].copy() if ids else np.zeros(0, dtype=np.int64)
        """Per held joint: its index in ``qpos``."""
        if hold is not None:
            self.data.ctrl[self.n_joints:] = hold.pose
        gravity = hold is not None and hold.gravity_compensation
        self._gravity = self._mj.MjData(m) if gravity else None

    def hold_reset(self) -> None:
        """The held joints at their pose, at rest, their servos' setpoints on it (the start
        of an episode); nothing without a hold."""
        if self.hold is None:
            return
        self.data.qpos[self.hold_index] = self.hold.pose
        self.data.qvel[self._hold_dofs] = 0.0
        self.data.ctrl[self.n_joints:] = self.hold.pose

    def hold_step(self) -> None:
        """Before a step from ``data``'s state: the hold's gravity compensation there."""
        if self._gravity is not None:
            self._hold_gravity(self.data.qpos)

    def _hold_gravity(self, qpos: np.ndarray) -> None:
        """The model's gravity torque at the held joints at ``qpos`` (at rest), applied over
        the next call (``qfrc_applied``): the hold's gravity compensation."""
        g = self._gravity
        g.qpos[:] = qpos
        g.qvel[:] = 0.0
        self._mj.mj_forward(self.model, g)
        self.data.qfrc_applied[:] = 0.0
        self.data.qfrc_applied[self._hold_dofs] = g.qfrc_bias[self._hold_dofs]

    def identification_parameters(self) -> np.ndarray:
        """``[P1, P2, P3, b1, b2]`` of eq. (13)'s form (``ArmParameters.as_array``), read off the
        model: the mass matrix M(φ2) at φ2 = 0 and π/2 (``mj_fullM``) and the joint damping, for
        ``delay_identification`` to predict the kink a torque step makes. A two-joint serial arm
        only; rotor armature adds to M's diagonal, which this form cannot hold: it is left out
        of m22 (small beside the links' inertia on the arms shipped)."""
        mj, m = self._mj, self.model
        if m.nv != 2 or self.n_joints != 2:
            raise ValueError(f"model {self.model_path.name}: identification needs a two-joint "
                             f"arm, it has {m.nv} degrees of freedom")
        data = mj.MjData(m)
        mass = []
        for phi2 in (0.0, math.pi / 2):
            data.qpos[:] = (0.0, phi2)
            mj.mj_forward(m, data)
            full = np.zeros((2, 2))
            mj.mj_fullM(m, data, full)
            mass.append(full)
        p3 = mass[0][0, 1] - mass[1][0, 1]
        p2 = mass[1][0, 1]
        p1 = mass[1][0, 0] - m.dof_armature[0] - p2
        damping = m.dof_damping[m.jnt_dofadr[self._jnt]]
        return np.array([p1, p2, p3, damping[0], damping[1]], dtype=np.float64)

    def keyframe(self, name: str) -> np.ndarray | None:
        """qpos of the keyframe ``name``, or None."""
        m = self.model
        for i in range(m.nkey):
            if m.key(i).name == name:
                return m.key_qpos[i].copy()
        return None

    def advance(self, x: np.ndarray, motor: np.ndarray, torque: np.ndarray, duration: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x', motor', Δq)`` after ``duration`` s of the command ``torque`` (clamped).

        ``x`` = [positions of all state joints, their velocities], continuous joints' angles
        in [−π, π); ``motor`` the applied torques; ``Δq`` the true change of the positions.
        """
        d, m, nq = self.data, self.model, self.nq
        x = np.asarray(x, dtype=np.float64)
        cmd = self.clamp(torque)
        if duration <= 0.0:
            return x.copy(), np.array(motor, dtype=np.float64), np.zeros(nq)
        n = max(1, math.ceil(duration / self.max_substep - 1e-9))
        m.opt.timestep = duration / n
        d.qpos[:] = x[:nq]
        d.qvel[:] = x[nq:]
        d.ctrl[:self.n_joints] = cmd
        if self._gravity is not None:
            self._hold_gravity(d.qpos)
        if m.na:
            d.act[:] = motor
        self._mj.mj_step(m, d, nstep=n)
        out = np.concatenate((d.qpos, d.qvel))
        dq = d.qpos - x[:nq]
        out[:nq] = np.where(self.continuous, _wrap(out[:nq]), out[:nq])
        u = d.act.copy() if m.na else cmd
        return out, u, dq

