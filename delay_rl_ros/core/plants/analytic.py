"""The ``analytic`` plant engine: the paper's two-link arm (eq. 13) with the reality knobs.

With the knobs neutral (or only mass and damping scaled) it integrates with
``two_link_arm.arm_integrate``, the product's reference, bit for bit. Friction, armature and
motor lag add terms eq. (13) does not have; ``arm_integrate_knobs`` below is the same RK4 with

    (M(φ) + a·I) φ̈ + C(φ, φ̇) φ̇ = u − f·tanh(φ̇ / FRICTION_VELOCITY)
    u̇ = (τ − u) / T_lag      (solved exactly inside a constant-command segment)

where a is the rotor armature, f the Coulomb friction and u the applied (lagged) torque.
"""

from __future__ import annotations

import dataclasses
import math

import numba
import numpy as np

from delay_rl_ros.core.envs.two_link_arm import (
    DEFAULT_MAX_SUBSTEP,
    TORQUE_LIMITS,
    VELOCITY_LIMIT,
    ArmParameters,
    _n_substeps,
    arm_integrate,
    wrap_angle,
)
from delay_rl_ros.core.plants.engine_base import EngineBase
from delay_rl_ros.core.plants.knobs import FRICTION_VELOCITY, PlantKnobs

JOINT_NAMES = ("joint1", "joint2")
UNWRAP_CHUNK = 0.25  # [s]
"""Longest span integrated at once when accumulating angles: at |φ̇| ≤ 2π rad/s a joint turns
less than π in it, so the wrapped difference is the true one."""


def scaled_parameters(params: ArmParameters, knobs: PlantKnobs) -> ArmParameters:
    """``params`` with masses and inertias × ``mass_scale`` and damping × ``damping_scale``."""
    s, d = knobs.mass_scale, knobs.damping_scale
    return dataclasses.replace(params, m1=params.m1 * s, m2=params.m2 * s, I1=params.I1 * s,
                               I2=params.I2 * s, b1=params.b1 * d, b2=params.b2 * d)


@numba.njit(cache=True)
def _accel_knobs(phi2: float, v1: float, v2: float, u1: float, u2: float, p: np.ndarray,
                 k: np.ndarray) -> tuple[float, float]:
    """φ̈ of eq. (13) plus armature k[0] on the diagonal and friction k[1]·tanh(φ̇/k[2])."""
    P1, P2, P3, b1, b2 = p[0], p[1], p[2], p[3], p[4]
    c = math.cos(phi2)
    s = math.sin(phi2)
    m11 = P1 + P2 + 2.0 * P3 * c + k[0]
    m12 = P2 + P3 * c
    m22 = P2 + k[0]
    t1 = u1 - k[1] * math.tanh(v1 / k[2])
    t2 = u2 - k[1] * math.tanh(v2 / k[2])
    r1 = t1 - ((b1 - P3 * v2 * s) * v1 - P3 * (v1 + v2) * s * v2)
    r2 = t2 - (P3 * v1 * s * v1 + b2 * v2)
    det = m11 * m22 - m12 * m12
    return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det


@numba.njit(cache=True)
def _lagged(u0: float, cmd: float, t: float, lag: float) -> float:
    """Applied torque t s into a segment: exact first-order response (lag 0: the command)."""
    if lag <= 0.0:
        return cmd
    return cmd + (u0 - cmd) * math.exp(-t / lag)


@numba.njit(cache=True)
def arm_integrate_knobs(x: np.ndarray, u: np.ndarray, cmd: np.ndarray, duration: float,
                        max_substep: float, p: np.ndarray, k: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
    """(state, applied torque) after ``duration`` s of the (clamped) command ``cmd``.

    ``x`` = [φ1, φ2, φ̇1, φ̇2] with accumulated (not wrapped) angles; ``u`` the applied torque at
    the start; ``k`` = [armature, friction, friction velocity, lag]. RK4 with the sub-steps of
    ``arm_integrate``, velocities clipped to ±2π after each.
    """
    q1, q2, v1, v2 = x[0], x[1], x[2], x[3]
    lag = k[3]
    out_u = np.empty(2)
    if duration <= 0.0:
        out_u[0], out_u[1] = u[0], u[1]
        return x.copy(), out_u
    n = _n_substeps(duration, max_substep)
    dt = duration / n
    for i in range(n):
        t0 = i * dt
        ua1, ua2 = _lagged(u[0], cmd[0], t0, lag), _lagged(u[1], cmd[1], t0, lag)
        um1 = _lagged(u[0], cmd[0], t0 + 0.5 * dt, lag)
        um2 = _lagged(u[1], cmd[1], t0 + 0.5 * dt, lag)
        ue1, ue2 = _lagged(u[0], cmd[0], t0 + dt, lag), _lagged(u[1], cmd[1], t0 + dt, lag)
        a1, a2 = _accel_knobs(q2, v1, v2, ua1, ua2, p, k)
        k1q1, k1q2, k1v1, k1v2 = v1, v2, a1, a2
        w1, w2 = v1 + 0.5 * dt * k1v1, v2 + 0.5 * dt * k1v2
        a1, a2 = _accel_knobs(q2 + 0.5 * dt * k1q2, w1, w2, um1, um2, p, k)
        k2q1, k2q2, k2v1, k2v2 = w1, w2, a1, a2
        w1, w2 = v1 + 0.5 * dt * k2v1, v2 + 0.5 * dt * k2v2
        a1, a2 = _accel_knobs(q2 + 0.5 * dt * k2q2, w1, w2, um1, um2, p, k)
        k3q1, k3q2, k3v1, k3v2 = w1, w2, a1, a2
        w1, w2 = v1 + dt * k3v1, v2 + dt * k3v2
        a1, a2 = _accel_knobs(q2 + dt * k3q2, w1, w2, ue1, ue2, p, k)
        k4q1, k4q2, k4v1, k4v2 = w1, w2, a1, a2
        q1 = q1 + dt / 6.0 * (k1q1 + 2.0 * k2q1 + 2.0 * k3q1 + k4q1)
        q2 = q2 + dt / 6.0 * (k1q2 + 2.0 * k2q2 + 2.0 * k3q2 + k4q2)
        v1 = min(max(v1 + dt / 6.0 * (k1v1 + 2.0 * k2v1 + 2.0 * k3v1 + k4v1), -VELOCITY_LIMIT),
                 VELOCITY_LIMIT)
        v2 = min(max(v2 + dt / 6.0 * (k1v2 + 2.0 * k2v2 + 2.0 * k3v2 + k4v2), -VELOCITY_LIMIT),
                 VELOCITY_LIMIT)
    out = np.empty(4)
    out[0], out[1], out[2], out[3] = q1, q2, v1, v2
    out_u[0] = _lagged(u[0], cmd[0], duration, lag)
    out_u[1] = _lagged(u[1], cmd[1], duration, lag)
    return out, out_u


class AnalyticEngine(EngineBase):
    """The paper's arm as a plant engine (see ``plants.PlantEngine`` for the contract)."""

    name = "analytic"

    def __init__(self, params: ArmParameters | None = None, knobs: PlantKnobs | None = None,
                 max_substep: float = DEFAULT_MAX_SUBSTEP) -> None:
        if not (math.isfinite(max_substep) and max_substep > 0):
            raise ValueError(f"max_substep must be a finite number > 0, got {max_substep!r}")
        self.knobs = PlantKnobs() if knobs is None else knobs
        self.params = scaled_parameters(ArmParameters() if params is None else params,
                                        self.knobs)
        self.max_substep = float(max_substep)
        self.p = self.params.as_array()
        self.k = np.array([self.knobs.armature, self.knobs.coulomb_friction, FRICTION_VELOCITY,
                           self.knobs.motor_lag], dtype=np.float64)
        self.joint_names = JOINT_NAMES
        self.n_joints = len(JOINT_NAMES)
        self.torque_limits = np.array(TORQUE_LIMITS, dtype=np.float64)
        self.continuous = np.ones(self.n_joints, dtype=bool)

    def advance(self, x: np.ndarray, motor: np.ndarray, torque: np.ndarray, duration: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x', motor', Δq)`` after ``duration`` s of the command ``torque`` (clamped).

        ``x`` and ``x'``: [φ1, φ2, φ̇1, φ̇2] with angles in [−π, π); ``motor``: the applied
        torque (differs from the command only under ``motor_lag``); ``Δq``: the true change of
        the angles (accumulated, for unwrapped reporting).
        """
        x = np.asarray(x, dtype=np.float64)
        cmd = self.clamp(torque)
        if not self.knobs.changes_dynamics:
            if duration <= 2 * UNWRAP_CHUNK:  # one call: |Δ| < π by the velocity limit
                out = arm_integrate(x, cmd, float(duration), self.max_substep, self.p)
                dq = np.array([wrap_angle(out[0] - x[0]), wrap_angle(out[1] - x[1])])
                return out, cmd, dq
            dq = np.zeros(2)
            out, left = x, float(duration)
            while left > 0.0:
                span = min(left, UNWRAP_CHUNK)
                nxt = arm_integrate(out, cmd, span, self.max_substep, self.p)
                dq += [wrap_angle(nxt[0] - out[0]), wrap_angle(nxt[1] - out[1])]
                out, left = nxt, left - span
            return out, cmd, dq
        raw, u = arm_integrate_knobs(x, np.asarray(motor, dtype=np.float64), cmd,
                                     float(duration), self.max_substep, self.p, self.k)
        dq = raw[:2] - x[:2]
        raw[0], raw[1] = wrap_angle(raw[0]), wrap_angle(raw[1])
        return raw, u, dq

