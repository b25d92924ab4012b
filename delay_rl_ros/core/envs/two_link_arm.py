"""The two-link manipulator of Schuitema et al. 2010, Sec. IV-B, with exact sub-step control delay.

This is the single implementation of the arm's dynamics in the product: the jitted experiment loop,
the Gymnasium-style ``delayed_arm.DelayedTwoLinkArmEnv`` and the ROS simulator node all call the
kernels below. Long because dynamics, reward and delayed step are one model, read and checked
together against the paper's equations.

## Dynamics (eq. 13)

Two rigid links move in the horizontal plane (no gravity), both joints actuated::

    M(φ) φ̈ + C(φ, φ̇) φ̇ = τ                                                        (13)

    M = [[P1 + P2 + 2 P3 cos φ2,  P2 + P3 cos φ2],
         [P2 + P3 cos φ2,         P2           ]]
    C = [[b1 − P3 φ̇2 sin φ2,   −P3 (φ̇1 + φ̇2) sin φ2],
         [P3 φ̇1 sin φ2,         b2                 ]]

    P1 = m1 c1² + m2 l1² + I1,   P2 = m2 c2² + I2,   P3 = m2 l1 c2

with l1 = 0.4 m, m1 = 1.25 kg, m2 = 0.8 kg, I1 = 0.066 kg·m², I2 = 0.043 kg·m² (about the links'
centres of mass), c1 = c2 = 0.2 m (joint to centre of mass), b1 = 0.08, b2 = 0.02 N·m·s (viscous
joint damping). These are the values of the same group's later code (GRL, ``dynamics/tlm``) and of
Buşoniu et al.'s book; the paper cites them only as "[7]". With b = 0 and τ = 0 the kinetic energy
½ φ̇ᵀ M φ̇ and the momentum (M φ̇)₁ are conserved (Ṁ − 2C is skew-symmetric), which the tests use.

State ``x = [φ1, φ2, φ̇1, φ̇2]`` (float64[4]); φ2 is relative to link 1. Limits: |τ1| ≤ 1.5 Nm,
|τ2| ≤ 1 Nm (commands are clamped), |φ̇i| ≤ 2π rad/s (clipped after every integration sub-step),
angles wrapped to [−π, π) after every sub-step. Integration: classic RK4 with equal sub-steps of
at most ``max_substep`` (default 0.01 s, i.e. 5 sub-steps per h = 0.05 s step; docs/DESIGN.md
§4).

## Reward (eq. 14)

    r = +100  if |φ1|, |φ2| < 0.17 rad and |φ̇1|, |φ̇2| < 0.2 rad/s   (strict inequalities)
    r = −1    otherwise (time penalty)                                                 (14)

Goal protocol (``GOAL_PROTOCOLS``; the paper's text allows both readings, docs/RESULTS.md):

* ``hold`` (default, GRL's balancing task): the goal region is not absorbing; the episode goes
  on, and the agent collects +100 per step it keeps the arm there.
* ``absorbing``: the first step that ends in the region gets +100 and ends the episode as a
  terminal state (no bootstrap). An episode reaching the region at step k (0-based: k steps of
  −1 before it) returns 100 − k.

``arm_goal_step`` is the one implementation both protocols share (jitted runs, env, learner).

## Control delay

Command ``a_k`` is chosen from the observation at ``t_k = k·h`` and takes effect at ``t_k + d_k``.
At any instant the active torque is the command with the latest effect time ≤ now (ties: the one
issued later); before the first command takes effect it is zero. This is apply-at-arrival, as the
ROS simulator node does it: a command that arrives late (jitter can reorder commands) still
replaces the torque when it arrives. A step integrates ``[t_k, t_k + h)`` piecewise, split exactly
at every effect instant inside it (``arm_integrate_piecewise``), so a fractional delay is never
rounded to a sub-step.

* Constant delay T_d = τ·h, τ = n + f (n integer, 0 ≤ f < 1): during ``[t_k, t_k + f·h)`` command
  ``a_{k−n−1}`` is active and during ``[t_k + f·h, t_k + h)`` command ``a_{k−n}`` (zero torque for
  indices < 0) — ``arm_delayed_step``. The time-weighted mean is the effective action of
  docs/DESIGN.md §2, eq. (9) ``â_k = τ·a_{k−1} + (1−τ)·a_k`` for τ < 1, eq. (7)
  ``â_k = a_{k−τ}`` for integer τ.
* Jitter J (``delayed_arm.DelayedTwoLinkArmEnv``): each command's delay is drawn independently,
  ``d_k = max(0, T_d + u_k)``, ``u_k ~ U(−J, +J)``; when J > T_d the clipping puts probability
  (J − T_d)/(2J) on d_k = 0 exactly. Commands may then arrive out of order (see above).

## Start states and episode length (not in the paper)

Default: both angles uniform in [−π, π), both velocities zero; episodes of 3 s (60 steps of
h = 0.05 s), ended by truncation only. Evidence: the same group's later library GRL (W. Caarls,
TU Delft, ``base/src/environments/tlm.cpp``) implements exactly this arm (same parameters, damping
0.08/0.02, torque limits ±1.5/±1 Nm, velocity limit 2π) and its "original balancing task"
(``task/tlm/balancing``) starts every episode at rest with ``φ1, φ2 ~ U[0, 2π)`` — the same
distribution as U[−π, π) after wrapping — and ends it when the time exceeds 3 s, with a
non-absorbing goal. GRL's later quadratic-cost regulator variant (``task/tlm/regulator``) instead
starts near φ = (π, 0) and runs 10 s; it uses a different reward, so we follow the balancing task,
whose sparse-goal structure matches eq. (14). Buşoniu et al.'s ApproxRL toolbox was not available
to check. A fixed 4-vector ``start_state`` (or ``reset(options={"state": x})``) overrides the
random start, and ``episode_seconds`` the length.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

TWO_PI = 2.0 * math.pi
TORQUE_LIMITS = (1.5, 1.0)  # [N·m]
"""|τ1| ≤ 1.5 Nm, |τ2| ≤ 1 Nm."""
VELOCITY_LIMIT = TWO_PI  # [rad/s]
"""|φ̇1|, |φ̇2| ≤ 2π rad/s."""
GOAL_ANGLE = 0.17  # [rad] eq. (14): |φ1|, |φ2| below this
GOAL_VELOCITY = 0.2  # [rad/s] eq. (14): |φ̇1|, |φ̇2| below this
GOAL_REWARD = 100.0  # eq. (14), per step inside the goal region
STEP_REWARD = -1.0  # eq. (14), per step elsewhere
GOAL_PROTOCOLS = ("hold", "absorbing")
"""``hold``: +100 per step in the goal region, episodes end by time; ``absorbing``: +100 on
reaching it, the episode ends there as terminal."""
DEFAULT_H = 0.05  # [s] sampling period h
DEFAULT_MAX_SUBSTEP = DEFAULT_H / 5  # [s] longest RK4 sub-step
DEFAULT_EPISODE_SECONDS = 3.0  # [s] episode length (60 steps of h)
PAPER_DELAY_STEPS = 0.74  # τ_d of the paper's arm experiments (Sec. IV-B), relative to h
PAPER_DELAY = 0.037  # [s] = PAPER_DELAY_STEPS · DEFAULT_H: the stack's injected delay
TORQUE_STEPS = 5
"""Equidistant torques per joint in the discrete action grid (5 × 5 = 25 actions)."""


@dataclass(frozen=True)
class ArmParameters:
    """Physical parameters of the arm (SI units); ``as_array`` gives the kernels' vector."""

    l1: float = 0.4  # [m] length of link 1
    m1: float = 1.25  # [kg] mass of link 1
    m2: float = 0.8  # [kg] mass of link 2
    I1: float = 0.066  # [kg·m²] inertia of link 1 about its centre of mass
    I2: float = 0.043  # [kg·m²] inertia of link 2 about its centre of mass
    c1: float = 0.2  # [m] joint 1 to the centre of mass of link 1
    c2: float = 0.2  # [m] joint 2 to the centre of mass of link 2
    b1: float = 0.08  # [N·m·s] viscous damping of joint 1 (torque b1·φ̇1)
    b2: float = 0.02  # [N·m·s] viscous damping of joint 2 (torque b2·φ̇2)

    def __post_init__(self) -> None:
        for name in ("l1", "m1", "m2", "I1", "I2", "c1", "c2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        for name in ("b1", "b2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")

    def as_array(self) -> np.ndarray:
        """``[P1, P2, P3, b1, b2]`` (float64), the form every kernel takes as ``p``."""
        return np.array([
            self.m1 * self.c1**2 + self.m2 * self.l1**2 + self.I1,
            self.m2 * self.c2**2 + self.I2,
            self.m2 * self.l1 * self.c2,
            self.b1,
            self.b2,
        ], dtype=np.float64)


# ---------------------------------------------------------------------------------------------
# Jitted kernels (float64). Scalar helpers keep the RK4 loop free of allocations.
# ---------------------------------------------------------------------------------------------

@numba.njit(cache=True)
def wrap_angle(a: float) -> float:
    """Wrap an angle to [−π, π) (π itself maps to −π); angles already inside are unchanged."""
    if -math.pi <= a < math.pi:
        return a
    w = (a + math.pi) % TWO_PI - math.pi
    return -math.pi if w >= math.pi else w  # the modulo can round up to exactly 2π


@numba.njit(cache=True)
def _clip(v: float, limit: float) -> float:
    return min(max(v, -limit), limit)


@numba.njit(cache=True)
def clamp_torque(torque: np.ndarray) -> np.ndarray:
    """Torque command clamped to |τ1| ≤ 1.5, |τ2| ≤ 1 Nm (a new float64[2])."""
    out = np.empty(2)
    out[0] = _clip(torque[0], TORQUE_LIMITS[0])
    out[1] = _clip(torque[1], TORQUE_LIMITS[1])
    return out


@numba.njit(cache=True)
def _accelerations(phi2: float, dphi1: float, dphi2: float, tau1: float, tau2: float,
                   p: np.ndarray) -> tuple[float, float]:
    """φ̈ solving eq. (13) M φ̈ = τ − C φ̇ by Cramer's rule (M is SPD, det = P1·P2 − P3²cos²φ2)."""
    P1, P2, P3, b1, b2 = p[0], p[1], p[2], p[3], p[4]
    c = math.cos(phi2)
    s = math.sin(phi2)
    m11 = P1 + P2 + 2.0 * P3 * c
    m12 = P2 + P3 * c
    m22 = P2
    r1 = tau1 - ((b1 - P3 * dphi2 * s) * dphi1 - P3 * (dphi1 + dphi2) * s * dphi2)
    r2 = tau2 - (P3 * dphi1 * s * dphi1 + b2 * dphi2)
    det = m11 * m22 - m12 * m12
    return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det


@numba.njit(cache=True)
def arm_derivatives(x: np.ndarray, torque: np.ndarray, p: np.ndarray) -> np.ndarray:
    """dx/dt = [φ̇1, φ̇2, φ̈1, φ̈2] of eq. (13) for the given (unclamped) torque."""
    dd1, dd2 = _accelerations(x[1], x[2], x[3], torque[0], torque[1], p)
    dx = np.empty(4)
    dx[0] = x[2]
    dx[1] = x[3]
    dx[2] = dd1
    dx[3] = dd2
    return dx


@numba.njit(cache=True)
def _n_substeps(duration: float, max_substep: float) -> int:
    """Number of equal RK4 sub-steps: ceil(duration/max_substep − 1e-9), at least 1."""
    return max(1, int(math.ceil(duration / max_substep - 1e-9)))


@numba.njit(cache=True)
def _integrate_segment(x: np.ndarray, tau1: float, tau2: float, duration: float,
                       max_substep: float, p: np.ndarray) -> None:
    """In place: RK4 over ``duration`` at constant (already clamped) torque; clip, wrap."""
    if duration <= 0.0:
        return
    n = _n_substeps(duration, max_substep)
    dt = duration / n
    q1, q2, v1, v2 = x[0], x[1], x[2], x[3]
    for _ in range(n):
        a1, a2 = _accelerations(q2, v1, v2, tau1, tau2, p)
        k1q1, k1q2, k1v1, k1v2 = v1, v2, a1, a2
        w1, w2 = v1 + 0.5 * dt * k1v1, v2 + 0.5 * dt * k1v2
        a1, a2 = _accelerations(q2 + 0.5 * dt * k1q2, w1, w2, tau1, tau2, p)
        k2q1, k2q2, k2v1, k2v2 = w1, w2, a1, a2
        w1, w2 = v1 + 0.5 * dt * k2v1, v2 + 0.5 * dt * k2v2
        a1, a2 = _accelerations(q2 + 0.5 * dt * k2q2, w1, w2, tau1, tau2, p)
        k3q1, k3q2, k3v1, k3v2 = w1, w2, a1, a2
        w1, w2 = v1 + dt * k3v1, v2 + dt * k3v2
        a1, a2 = _accelerations(q2 + dt * k3q2, w1, w2, tau1, tau2, p)
        k4q1, k4q2, k4v1, k4v2 = w1, w2, a1, a2
        q1 = wrap_angle(q1 + dt / 6.0 * (k1q1 + 2.0 * k2q1 + 2.0 * k3q1 + k4q1))
        q2 = wrap_angle(q2 + dt / 6.0 * (k1q2 + 2.0 * k2q2 + 2.0 * k3q2 + k4q2))
        v1 = _clip(v1 + dt / 6.0 * (k1v1 + 2.0 * k2v1 + 2.0 * k3v1 + k4v1), VELOCITY_LIMIT)
        v2 = _clip(v2 + dt / 6.0 * (k1v2 + 2.0 * k2v2 + 2.0 * k3v2 + k4v2), VELOCITY_LIMIT)
    x[0], x[1], x[2], x[3] = q1, q2, v1, v2


@numba.njit(cache=True)
def arm_integrate(x: np.ndarray, torque: np.ndarray, duration: float, max_substep: float,
                  p: np.ndarray) -> np.ndarray:
    """State after ``duration`` seconds of constant (clamped) torque; ``duration = 0`` copies x.

    RK4 with n = ceil(duration/max_substep − 1e-9) equal sub-steps, velocities clipped to ±2π
    and angles wrapped after each.
    """
    if duration < 0.0:
        raise ValueError("duration must be >= 0")
    if not max_substep > 0.0:
        raise ValueError("max_substep must be > 0")
    out = x.astype(np.float64)
    _integrate_segment(out, _clip(torque[0], TORQUE_LIMITS[0]), _clip(torque[1], TORQUE_LIMITS[1]),
                       duration, max_substep, p)
    return out


@numba.njit(cache=True)
def arm_integrate_piecewise(x: np.ndarray, seg_torques: np.ndarray, seg_durations: np.ndarray,
                            max_substep: float, p: np.ndarray) -> np.ndarray:
    """State after the constant-torque segments ``seg_torques[i]`` (m×2) for ``seg_durations[i]``.

    Each segment gets its own equal sub-steps, so a switch inside a control step is integrated
    exactly where it happens; zero-length segments are skipped. Same result as chaining
    ``arm_integrate`` over the segments.
    """
    if seg_torques.shape[0] != seg_durations.shape[0] or seg_torques.shape[1] != 2:
        raise ValueError("seg_torques must be (m, 2) and seg_durations (m,)")
    if not max_substep > 0.0:
        raise ValueError("max_substep must be > 0")
    out = x.astype(np.float64)
    for i in range(seg_durations.shape[0]):
        if seg_durations[i] < 0.0:
            raise ValueError("seg_durations must be >= 0")
        _integrate_segment(out, _clip(seg_torques[i, 0], TORQUE_LIMITS[0]),
                           _clip(seg_torques[i, 1], TORQUE_LIMITS[1]),
                           seg_durations[i], max_substep, p)
    return out


@numba.njit(cache=True)
def arm_delayed_step(x: np.ndarray, torque_old: np.ndarray, torque_new: np.ndarray, frac: float,
                     h: float, max_substep: float, p: np.ndarray) -> np.ndarray:
    """One control step [t_k, t_k + h) under a constant delay τ = n + f (``frac`` = f ∈ [0, 1)).

    ``torque_old = a_{k−n−1}`` is active during [t_k, t_k + f·h) and ``torque_new = a_{k−n}``
    during [t_k + f·h, t_k + h); pass zeros for indices < 0 (the arm starts unactuated).
    ``effective_action.split_delay`` gives (n, f). Shares ``arm_integrate_piecewise`` with the env.
    """
    if not 0.0 <= frac < 1.0:
        raise ValueError("frac must be in [0, 1)")
    seg_torques = np.empty((2, 2))
    seg_torques[0, 0], seg_torques[0, 1] = torque_old[0], torque_old[1]
    seg_torques[1, 0], seg_torques[1, 1] = torque_new[0], torque_new[1]
    seg_durations = np.empty(2)
    seg_durations[0] = frac * h
    seg_durations[1] = h - frac * h
    return arm_integrate_piecewise(x, seg_torques, seg_durations, max_substep, p)


@numba.njit(cache=True)
def arm_in_region(x: np.ndarray, goal_angle: float, goal_velocity: float) -> bool:
    """|φ1|, |φ2| < goal_angle and |φ̇1|, |φ̇2| < goal_velocity."""
    return (abs(x[0]) < goal_angle and abs(x[1]) < goal_angle
            and abs(x[2]) < goal_velocity and abs(x[3]) < goal_velocity)


@numba.njit(cache=True)
def in_goal_region(obs, goal_pose, continuous, goal_angle, goal_velocity):
    """|wrap(q − goal)| < goal_angle (limited joints: |q − goal|) and |q̇| < goal_velocity on
    every joint, for any number of joints (``ArmDescription.in_goal``, the plant-stepping runs);
    the pose 0 gives ``arm_in_region`` exactly."""
    nj = goal_pose.shape[0]
    for j in range(nj):
        d = obs[j] - goal_pose[j]
        if continuous[j]:
            d = wrap_angle(d)
        if not abs(d) < goal_angle:
            return False
    for j in range(nj):
        if not abs(obs[nj + j]) < goal_velocity:
            return False
    return True


@numba.njit(cache=True)
def arm_region_reward(x: np.ndarray, goal_angle: float, goal_velocity: float) -> float:
    """Eq. (14) with a configurable goal region (a real arm's task may need another tolerance)."""
    return GOAL_REWARD if arm_in_region(x, goal_angle, goal_velocity) else STEP_REWARD


@numba.njit(cache=True)
def arm_goal_step(x: np.ndarray, absorbing: bool, goal_angle: float,
                  goal_velocity: float) -> tuple[float, bool]:
    """(reward, terminal) of a step ending in ``x``: eq. (14), and under the ``absorbing``
    protocol the region is terminal (``hold``: never terminal)."""
    inside = arm_in_region(x, goal_angle, goal_velocity)
    return (GOAL_REWARD if inside else STEP_REWARD), (absorbing and inside)


def is_absorbing(goal: str) -> bool:
    """``goal`` must be one of ``GOAL_PROTOCOLS``; True for ``absorbing``."""
    if goal not in GOAL_PROTOCOLS:
        raise ValueError(f"goal must be one of {', '.join(GOAL_PROTOCOLS)}, got {goal!r}")
    return goal == "absorbing"


@numba.njit(cache=True)
def arm_in_goal(x: np.ndarray) -> bool:
    """Eq. (14)'s goal region: |φ1|, |φ2| < 0.17 rad and |φ̇1|, |φ̇2| < 0.2 rad/s."""
    return arm_in_region(x, GOAL_ANGLE, GOAL_VELOCITY)


@numba.njit(cache=True)
def arm_reward(x: np.ndarray) -> float:
    """Eq. (14): +100 inside the goal region, −1 (time penalty) elsewhere."""
    return arm_region_reward(x, GOAL_ANGLE, GOAL_VELOCITY)


@numba.njit(cache=True)
def arm_kinetic_energy(x: np.ndarray, p: np.ndarray) -> float:
    """½ φ̇ᵀ M(φ) φ̇ — conserved without torque and damping."""
    P1, P2, P3 = p[0], p[1], p[2]
    c = math.cos(x[1])
    v1, v2 = x[2], x[3]
    return 0.5 * ((P1 + P2 + 2.0 * P3 * c) * v1 * v1 + 2.0 * (P2 + P3 * c) * v1 * v2
                  + P2 * v2 * v2)


def torque_grid(steps: int = TORQUE_STEPS,
                limits: tuple[float, float] = TORQUE_LIMITS) -> np.ndarray:
    """(steps², 2) torques, ``steps`` equidistant per joint over ±``limits``, row-major τ1
    major (another arm's torque range through ``limits``)."""
    if steps < 2:
        raise ValueError(f"steps must be >= 2, got {steps}")
    t1 = np.linspace(-limits[0], limits[0], steps)
    t2 = np.linspace(-limits[1], limits[1], steps)
    grid = np.stack(np.meshgrid(t1, t2, indexing="ij"), axis=-1).reshape(-1, 2)
    grid.setflags(write=False)
    return grid


def checked_state(x: Any, name: str) -> np.ndarray:
    """A finite float64[4] state with wrapped angles and velocities inside the limit."""
    try:
        state = np.array(x, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a 4-vector [phi1, phi2, dphi1, dphi2], got {x!r}") \
            from exc
    if state.shape != (4,) or not np.all(np.isfinite(state)):
        raise ValueError(f"{name} must be a finite 4-vector [phi1, phi2, dphi1, dphi2], got {x!r}")
    if np.any(np.abs(state[2:]) > VELOCITY_LIMIT):
        raise ValueError(f"{name} velocities must be within ±2π rad/s, got {state[2:]}")
    state[0] = wrap_angle(state[0])
    state[1] = wrap_angle(state[1])
    return state


class TwoLinkArm:
    """The arm as the ROS simulator node uses it: integrate from the last event to "now"."""

    def __init__(self, params: ArmParameters | None = None,
                 max_substep: float = DEFAULT_MAX_SUBSTEP) -> None:
        if not (math.isfinite(max_substep) and max_substep > 0):
            raise ValueError(f"max_substep must be a finite number > 0, got {max_substep!r}")
        self.params = ArmParameters() if params is None else params
        self.max_substep = float(max_substep)
        self.p = self.params.as_array()

    def integrate(self, x: Sequence[float] | np.ndarray, torque: Sequence[float] | np.ndarray,
                  duration: float) -> np.ndarray:
        """State after ``duration`` s of constant torque (clamped to the limits)."""
        return arm_integrate(np.asarray(x, dtype=np.float64), np.asarray(torque, dtype=np.float64),
                             float(duration), self.max_substep, self.p)

    def integrate_piecewise(self, x: Sequence[float] | np.ndarray, seg_torques: Any,
                            seg_durations: Any) -> np.ndarray:
        """State after consecutive constant-torque segments (m×2 torques, m durations)."""
        return arm_integrate_piecewise(
            np.asarray(x, dtype=np.float64),
            np.asarray(seg_torques, dtype=np.float64).reshape(-1, 2),
            np.asarray(seg_durations, dtype=np.float64).reshape(-1),
            self.max_substep, self.p)
