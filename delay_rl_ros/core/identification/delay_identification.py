"""The control delay identified from the joint states alone (``delay_source: identify``).

Long because it is one method: the derivation and assumptions below, the numba cost kernel (eq. I3),
the rule that picks the minimum and the online ``DelayIdentifier`` (which also feeds the joint
estimate of joint_delay.py and decides, per command, between its own kink and the joint
delay) are read and tested together; separating the cost from the rule that reads it would split
one idea.

Two layers. Per command (eqs. I1–I3 below): exact without noise and it follows jitter, but a
real encoder's noise hides one step's kink. Jointly (joint_delay.py, eqs. J1–J3): one delay
fitted to the last ``joint_steps`` torque steps, with a bootstrap uncertainty or a refusal. A
command's own kink is used when it agrees with a confident joint estimate (within
``jitter_tolerance`` and 3 standard errors) or, before there is one, when it is beyond doubt
(``J ≤ sure_cost_ratio · J₀``); otherwise a confident joint estimate places it at
``t_k + d̂`` (reason ``joint``), and without one it is not placed (``rejected``).

A real arm behind ros2_control does not say when a command took effect. It shows it: at the
effect instant ``e_k`` of command k the torque steps from ``a_{k−1}`` to ``a_k`` and, for rigid
drives, the joint accelerations step by

    Δφ̈ = M(φ)⁻¹ (a_k − a_{k−1})                                                       (I1)

(eq. 13: the Coriolis and damping terms are continuous in time, only τ jumps). The positions
therefore have a kink of known shape at ``e_k``; around it, over a short window ``|t − e| ≤ W``,

    φ_j(t) = Σ_{i≤p} c_ji s^i + ½ Δφ̈_j · max(0, t − e)² + noise,        s = (t − e)/W   (I2)

(a polynomial of degree p = ``poly_degree``, default 2, for the smooth motion — the jerk of the
velocity-dependent terms is small over ±W — and the kink with its amplitude from I1). For every
candidate ``e = t_k + d`` on a grid of delays ``d ∈ [min_delay, max_delay]`` the polynomial is
fitted by least squares to the measured positions minus the kink, per joint (the amplitude is
not fitted: that is what makes a candidate without a kink in its window cost much); the cost is
the residual variance

    J(e) = Σ_j RSS_j(e) / (2 (n(e) − p − 1))                                           (I3)

and ``ê_k`` is the earliest local minimum of J after the previous command's effect instant that
passes the test below and explains the data about as well as the best one (refined between grid
points by a parabola): the search range spans several control periods, and a later command with
the same torque step leaves the same kink later — never earlier, since the drive applies
commands in order. The identified delay of the command is ``T_d,k = ê_k − t_k``, the same
quantity an actuation echo gives (``t_k`` is the stamp of the observation the command was
computed from), so it feeds the effective action exactly as an echo does. A fit is accepted only
if the kink explains the data: ``J(ê) ≤ max_cost_ratio · J₀(ê)`` with ``J₀`` the same fit
without the kink (a torque change too small for the noise, or a window disturbed by something
else, is rejected, not guessed). Commands that do not change the torque (``|Δφ̈| <
min_accel_change``) cannot be identified — and need not be: where they take effect does not
change the effective action.

Assumptions: rigid drives (torque at the joint the instant the drive applies it), the inertia of
the dynamics model (``ArmParameters``; a wrong inertia scales the kink and the cost ratio, but
moves ``ê`` little — see the tests), positions only (no velocity is used: real joint velocities
are often coarse or filtered), white position noise, commands applied in the order sent (a FIFO
bus; ``delay_node`` with ``keep_order``), at most one torque change per window (so ``W`` should
stay below the shortest interval between effect instants, ``h − 2·jitter``). What breaks it:
torque saturation or current limits in the drive (the applied Δτ is not the commanded one;
commands are clamped to ``torque_limits`` here), velocity limits (the sim clips ``|φ̇| ≤ 2π``:
no kink while clipped; windows near ``velocity_limit`` are skipped), torque changes whose kink
``½|Δφ̈|W²`` is below the noise, backlash and elastic joints (the kink is smeared over the
play), friction steps at velocity reversals (an unmodelled kink), and contacts.

ROS-free; the candidate scan is a numba kernel.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numba
import numpy as np

from delay_rl_ros.core.envs.two_link_arm import TORQUE_LIMITS, VELOCITY_LIMIT, ArmParameters
from delay_rl_ros.core.identification.joint_delay import (
    JointDelayEstimator,
    JointEstimate,
    friction_regressors,
    smoothed_velocity,
    step_costs,
    step_terms,
    window_polynomial_basis,
)

N_JOINTS = 2
NEAR_BEST = 2.0
NEAR_FLOOR = 0.05
"""A second minimum whose J/J₀ is within ``NEAR_BEST`` of the best one's (or below
``NEAR_FLOOR``: without noise both are ~0, set by how well the polynomial fits) is a candidate
too: the same Δτ again, later."""


class ModelParameters:
    """The identification's arm given as eq. (13)'s vector ``[P1, P2, P3, b1, b2]`` (what
    ``ArmParameters.as_array`` gives), e.g. read off a MuJoCo model
    (``MujocoEngine.identification_parameters``)."""

    def __init__(self, p) -> None:
        p = np.asarray(p, dtype=np.float64).reshape(-1)
        if p.size != 5 or not np.all(np.isfinite(p)) or not np.all(p[:2] > 0):
            raise ValueError(f"the arm's parameters must be 5 finite numbers [P1, P2, P3, b1, "
                             f"b2] with P1, P2 > 0, got {p.tolist()}")
        self._p = p

    def as_array(self) -> np.ndarray:
        return self._p.copy()


@dataclass(frozen=True)
class IdentifierConfig:
    """Settings of the delay identification (seconds unless stated)."""

    min_delay: float = 0.0
    max_delay: float = 0.15
    half_window: float = 0.025
    """W of eq. (I2); at least 3 sample periods are used whatever this says."""
    resolution: float = 0.0005
    """Grid step of the candidate delays (refined below it by a parabola)."""
    min_accel_change: float = 0.5
    """|Δφ̈| (rad/s², eq. I1) below which a torque change is not identified."""
    poly_degree: int = 2
    """Degree of the smooth motion's polynomial in eq. (I2) (2 or 3)."""
    max_cost_ratio: float = 0.5
    """Accept a fit only if the kink cuts the residual variance to this fraction or less."""
    torque_limits: tuple[float, float] = TORQUE_LIMITS
    velocity_limit: float = VELOCITY_LIMIT
    """Joint speed (rad/s) where the plant clips velocity: commands whose window gets within 5 %
    of it are not identified (no kink while clipped). ``inf`` for an arm without one."""
    arm: ArmParameters | ModelParameters = field(default_factory=ArmParameters)
    buffer_seconds: float = 1.0
    joint_window: float = 0.08
    """W of the joint estimate's fit (joint_delay, eq. J1); at least 5 sample periods."""
    joint_resolution: float = 0.001
    """Grid step of the joint estimate's candidate delays (refined below it by a parabola; the
    summed cost is smooth, and the grid sets its cost: ~3 ms of computing per step at 1 ms)."""
    joint_steps: int = 80
    """Torque steps in the joint estimate's sliding set (4 s at h = 0.05 s)."""
    min_joint_steps: int = 20
    """Fewer steps used than this: the joint estimate refuses (a bootstrap over fewer steps
    understates the spread)."""
    max_uncertainty: float = 0.004
    """The joint estimate refuses while its 95 % interval is wider than ± this (s)."""
    use_velocity: bool = True
    """Fit the reported velocities too (where finite). Switch off for heavily filtered ones:
    a filter's lag would bias the delay."""
    use_effort: bool = True
    """Fit the reported effort (measured current or torque, where finite): its change marks the
    effect instant directly."""
    friction: bool = True
    """Fit a Coulomb friction per joint (F ≥ 0) in the joint estimate: its step at each velocity
    reversal is a kink of its own (core/identification/joint_delay.py, ``friction_regressors``)."""
    sure_cost_ratio: float = 0.05
    """Before the joint estimate is confident, a command's own kink is taken only if it cuts
    the residual variance to this fraction or less (noise-free data; under noise a kink passing
    ``max_cost_ratio`` can be spurious)."""
    jitter_tolerance: float = 0.015
    """A command's own kink (eq. I3) farther than this from stamp + the joint delay (and more
    than 3 standard errors) is taken for a spurious fit; the joint delay places it instead."""

    def __post_init__(self) -> None:
        if not self.velocity_limit > 0:
            raise ValueError(f"identify velocity_limit must be > 0, got {self.velocity_limit!r}")
        for name in ("max_delay", "half_window", "resolution", "min_accel_change",
                     "max_cost_ratio", "buffer_seconds"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"identify {name} must be > 0, got {v!r}")
        if not (math.isfinite(self.min_delay) and 0 <= self.min_delay < self.max_delay):
            raise ValueError(f"identify min_delay must be in [0, max_delay), got "
                             f"{self.min_delay!r}")
        for name in ("joint_window", "joint_resolution", "max_uncertainty", "jitter_tolerance",
                     "sure_cost_ratio"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"identify {name} must be > 0, got {v!r}")
        if not 2 <= self.min_joint_steps <= self.joint_steps:
            raise ValueError(f"identify min_joint_steps must be in [2, joint_steps "
                             f"{self.joint_steps}], got {self.min_joint_steps!r}")
        if self.buffer_seconds < self.max_delay + 2 * max(self.half_window, self.joint_window):
            raise ValueError("identify buffer_seconds must cover max_delay + 2 half_window "
                             "(and 2 joint_window)")
        if self.poly_degree not in (1, 2, 3):
            raise ValueError(f"identify poly_degree must be 1, 2 or 3, got {self.poly_degree!r}")
        if len(self.torque_limits) != N_JOINTS or not all(v > 0 for v in self.torque_limits):
            raise ValueError(f"torque_limits must be 2 positive numbers, got "
                             f"{self.torque_limits!r}")


@dataclass(frozen=True)
class Identification:
    """What became of one command: its effect instant, or why none was identified."""

    stamp: float
    effect_time: float | None
    """Identified ``ê_k`` (None: not identified)."""
    reason: str = "identified"
    """``identified`` (its own kink, eq. I3), ``joint`` (stamp + the joint delay estimate,
    identification/joint_delay.py), ``no torque change``, ``rejected`` (no kink of its own and no
    confident joint estimate), ``velocity limit`` or ``no data``."""
    cost_ratio: float = math.nan
    uncertainty: float = math.nan
    """Standard error of ``effect_time`` (s) where the joint estimate gave it."""

    @property
    def delay(self) -> float | None:
        return None if self.effect_time is None else self.effect_time - self.stamp


@numba.njit(cache=True)
def _window_costs(t: np.ndarray, q: np.ndarray, e: float, half_window: float,
                  dacc1: float, dacc2: float, n_poly: int) -> tuple[float, float, int]:
    """(J with the kink, J₀ without, n) of eqs. (I2)/(I3) for the samples within W of e."""
    lo = np.searchsorted(t, e - half_window)
    hi = np.searchsorted(t, e + half_window, side="right")
    n = hi - lo
    if (n < n_poly + 2 or t[lo] > e - 0.5 * half_window
            or t[hi - 1] < e + 0.5 * half_window):
        return math.inf, math.inf, n  # too few samples, or not on both sides of e
    basis, ok = window_polynomial_basis(t, lo, n, e, half_window, n_poly)
    if not ok:
        return math.inf, math.inf, n
    rss, rss0 = 0.0, 0.0
    y = np.empty(n)
    y0 = np.empty(n)
    for j in range(2):
        dacc = dacc1 if j == 0 else dacc2
        for i in range(n):
            ramp = t[lo + i] - e
            kink = 0.5 * dacc * ramp * ramp if ramp > 0.0 else 0.0
            y0[i] = q[lo + i, j] - q[lo, j]
            y[i] = y0[i] - kink
        for a in range(n_poly):
            dot, dot0 = 0.0, 0.0
            for i in range(n):
                dot += basis[a, i] * y[i]
                dot0 += basis[a, i] * y0[i]
            for i in range(n):
                y[i] -= dot * basis[a, i]
                y0[i] -= dot0 * basis[a, i]
        for i in range(n):
            rss += y[i] * y[i]
            rss0 += y0[i] * y0[i]
    dof = 2.0 * (n - n_poly)
    return rss / dof, rss0 / dof, n


@numba.njit(cache=True)
def _mass_inverse_times(phi2: float, dtau1: float, dtau2: float,
                        p: np.ndarray) -> tuple[float, float]:
    """Δφ̈ = M(φ2)⁻¹ Δτ, eq. (I1) (M of eq. 13)."""
    P1, P2, P3 = p[0], p[1], p[2]
    c = math.cos(phi2)
    m11 = P1 + P2 + 2.0 * P3 * c
    m12 = P2 + P3 * c
    m22 = P2
    det = m11 * m22 - m12 * m12
    return (m22 * dtau1 - m12 * dtau2) / det, (m11 * dtau2 - m12 * dtau1) / det


def _mass_inverse(phi2: float, p: np.ndarray) -> np.ndarray:
    """M(φ2)⁻¹ of eq. 13 as a 2×2 array (columns: the response to a unit torque per joint)."""
    return np.array([_mass_inverse_times(phi2, 1.0, 0.0, p),
                     _mass_inverse_times(phi2, 0.0, 1.0, p)]).T


@numba.njit(cache=True)
def candidate_costs(t: np.ndarray, q: np.ndarray, stamp: float, min_delay: float,
                    max_delay: float, resolution: float, half_window: float,
                    dtau1: float, dtau2: float, p: np.ndarray,
                    n_poly: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """J and J₀ (eq. I3, with and without the kink) at every candidate
    ``stamp + min_delay + i·resolution``; inf where the samples do not cover the window.

    ``t`` ascending sample times, ``q`` (n, 2) unwrapped positions.
    """
    m = int(math.floor((max_delay - min_delay) / resolution + 1e-9)) + 1
    costs = np.empty(m)
    costs0 = np.empty(m)
    for i in range(m):
        e = stamp + min_delay + i * resolution
        k = min(max(np.searchsorted(t, e), 0), t.shape[0] - 1)
        dacc1, dacc2 = _mass_inverse_times(q[k, 1], dtau1, dtau2, p)
        costs[i], costs0[i], _ = _window_costs(t, q, e, half_window, dacc1, dacc2, n_poly)
    return costs, costs0


def pick_effect_instant(costs: np.ndarray, costs0: np.ndarray, first: float, resolution: float,
                        after: float, max_cost_ratio: float) -> tuple[float, float]:
    """(ê, J/J₀ there) from the candidate costs; ê NaN when no candidate is acceptable.

    Candidates at or before ``after`` (the previous command's effect instant: the drive applies
    commands in order) are excluded. Of the candidates that pass the cost-ratio test, those
    whose J/J₀ is near the best one's form runs; the minimum of the **earliest** run wins: a
    later command with the same torque step (common on a 5×5 grid) leaves the same kink later,
    never earlier.
    """
    e = first + resolution * np.arange(costs.size)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(costs0 > 0, costs / costs0, np.where(costs == 0, 0.0, np.inf))
    valid = np.isfinite(costs) & (e > after) & (ratio <= max_cost_ratio)
    if not valid.any():
        finite = np.isfinite(costs) & (e > after)
        return math.nan, (float(np.min(ratio[finite])) if finite.any() else math.nan)
    c = np.where(valid, costs, np.inf)
    r = np.where(valid, ratio, np.inf)
    near = r <= max(NEAR_BEST * r.min(), NEAR_FLOOR)
    # the earliest run of candidates near the best; its own minimum
    start = int(np.argmax(near))
    stop = start + (int(np.argmin(near[start:])) if not near[start:].all() else near.size - start)
    i = start + int(np.argmin(c[start:stop]))
    e_best = float(e[i])
    if 0 < i < costs.size - 1 and np.isfinite(c[i - 1]) and np.isfinite(c[i + 1]):
        curvature = c[i - 1] - 2.0 * c[i] + c[i + 1]
        if curvature > 0.0:
            e_best += 0.5 * resolution * float((c[i - 1] - c[i + 1]) / curvature)
    return e_best, float(ratio[i])


class DelayIdentifier:
    """Joint states and sent commands in, identified effect instants out, in command order.

    ``add_state(t, φ1, φ2[, velocity, effort])`` for every joint state (any rate; velocity and
    effort: 2 values each, NaN where the hardware has none), ``add_command(stamp, torque)`` for
    every command sent (``stamp``: the observation it answers), ``poll()`` returns the commands
    whose window of candidates the states now cover, oldest first. Every torque step also feeds
    the joint estimate (``joint``, joint_delay.py); once it is confident, a command without
    an acceptable kink of its own is placed at ``stamp + d̂`` (reason ``joint``).
    """

    def __init__(self, config: IdentifierConfig | None = None) -> None:
        self.config = cfg = config or IdentifierConfig()
        self._p = cfg.arm.as_array()
        self._limits = np.asarray(cfg.torque_limits, dtype=np.float64)
        self._t: deque[float] = deque()
        self._q: deque[tuple[float, float]] = deque()
        self._v: deque[tuple[float, float]] = deque()
        self._u: deque[tuple[float, float]] = deque()
        self._raw: tuple[float, float] | None = None
        self._unwrap = [0.0, 0.0]
        self._commands: deque[tuple[float, np.ndarray]] = deque()
        # every torque change sent (stamp, Δτ), for the joint fit's windows, and the steps
        # waiting for the states to cover the joint fit's (longer) windows
        self._changes: deque[tuple[float, np.ndarray]] = deque()
        self._joint_queue: deque[float] = deque()
        self._last_sent = np.zeros(N_JOINTS)
        self._last_torque = np.zeros(N_JOINTS)
        self._last_effect = -math.inf
        self.joint_estimator = JointDelayEstimator(
            cfg.min_delay, cfg.joint_resolution, cfg.joint_steps, cfg.min_joint_steps,
            cfg.max_uncertainty)
        self.identified = 0
        self.rejected = 0
        self.unchanged = 0
        self.from_joint = 0
        """Of ``identified``: placed by the joint estimate."""

    def reset(self, forget_delay: bool = False) -> None:
        """Forget pending commands and the torque history (a new episode / after a gap); the
        joint estimate's steps stay (the delay does not change with the episode) unless
        ``forget_delay``."""
        self._commands.clear()
        self._changes.clear()
        self._joint_queue.clear()
        self._last_sent = np.zeros(N_JOINTS)
        self._last_torque = np.zeros(N_JOINTS)
        self._last_effect = -math.inf
        if forget_delay:
            self.joint_estimator.clear()

    @property
    def joint(self) -> JointEstimate:
        """The latest joint delay estimate (``refusal`` says why it is not confident)."""
        return self.joint_estimator.latest

    @property
    def latest_time(self) -> float:
        return self._t[-1] if self._t else -math.inf

    def add_state(self, t: float, phi1: float, phi2: float, velocity=None,
                  effort=None) -> None:
        """A measured joint state at ``t`` (wrapped angles are unwrapped here)."""
        if self._t and t <= self._t[-1]:
            return  # out of order or repeated: the fit needs ascending times
        if self._raw is not None:
            for j, v in enumerate((phi1, phi2)):
                jump = v - self._raw[j]
                if jump > math.pi:
                    self._unwrap[j] -= 2 * math.pi
                elif jump < -math.pi:
                    self._unwrap[j] += 2 * math.pi
        self._raw = (phi1, phi2)
        self._t.append(float(t))
        self._q.append((phi1 + self._unwrap[0], phi2 + self._unwrap[1]))
        self._v.append(_pair(velocity))
        self._u.append(_pair(effort))
        horizon = t - self.config.buffer_seconds
        while self._t[0] < horizon:
            self._t.popleft()
            self._q.popleft()
            self._v.popleft()
            self._u.popleft()

    def add_command(self, stamp: float, torque) -> None:
        """Command computed from the observation at ``stamp``; the plant clamps it to limits."""
        a = np.clip(np.asarray(torque, dtype=np.float64).ravel()[:N_JOINTS],
                    -self._limits, self._limits)
        self._commands.append((float(stamp), a))
        if np.any(a != self._last_sent):
            self._changes.append((float(stamp), a - self._last_sent))
        self._last_sent = a
        while self._changes and self._changes[0][0] < stamp - self.config.buffer_seconds:
            self._changes.popleft()

    @property
    def pending(self) -> int:
        return len(self._commands)

    def poll(self) -> list[Identification]:
        """Identify every command whose candidates' windows the states now cover."""
        cfg = self.config
        out: list[Identification] = []
        half, joint_half = self._half_windows()
        while self._commands:
            stamp, torque = self._commands[0]
            if self.latest_time < stamp + cfg.max_delay + half:
                break
            self._commands.popleft()
            out.append(self._identify(stamp, torque, half))
        while self._joint_queue:
            stamp = self._joint_queue[0]
            if self.latest_time < stamp + cfg.max_delay + joint_half:
                break
            self._joint_queue.popleft()
            self._joint_step(stamp, joint_half)
        return out

    def _half_windows(self) -> tuple[float, float]:
        cfg = self.config
        if len(self._t) < 2:
            return cfg.half_window, cfg.joint_window
        spacing = (self._t[-1] - self._t[0]) / (len(self._t) - 1)
        return max(cfg.half_window, 3.0 * spacing), max(cfg.joint_window, 5.0 * spacing)

    def _identify(self, stamp: float, torque: np.ndarray, half: float) -> Identification:
        cfg = self.config
        dtau = torque - self._last_torque
        self._last_torque = torque
        t, q, _, _ = self._slice(stamp + cfg.min_delay - half, stamp + cfg.max_delay + half)
        if len(t) < cfg.poly_degree + 2:
            return Identification(stamp, None, "no data")
        dacc = _mass_inverse_times(float(q[len(q) // 2, 1]), dtau[0], dtau[1], self._p)
        if math.hypot(*dacc) < cfg.min_accel_change:
            self.unchanged += 1
            return Identification(stamp, None, "no torque change")
        if self._too_fast(t, q):
            self.rejected += 1
            return Identification(stamp, None, "velocity limit")
        self._joint_queue.append(stamp)
        joint = self.joint
        costs, costs0 = candidate_costs(t, q, stamp, cfg.min_delay, cfg.max_delay,
                                        cfg.resolution, half, float(dtau[0]), float(dtau[1]),
                                        self._p, cfg.poly_degree + 1)
        e, ratio = pick_effect_instant(costs, costs0, stamp + cfg.min_delay, cfg.resolution,
                                       self._last_effect, cfg.max_cost_ratio)
        # its own kink counts where it agrees with a confident joint estimate, or, before there
        # is one, where it is beyond doubt: under noise a kink passing the test can be spurious
        if math.isfinite(e):
            if joint.confident:
                agrees = abs(e - stamp - joint.delay) <= max(cfg.jitter_tolerance,
                                                             3.0 * joint.stderr)
            else:
                agrees = ratio <= cfg.sure_cost_ratio
            if not agrees:
                e = math.nan
        if math.isfinite(e):
            self.identified += 1
            e = min(max(e, stamp + cfg.min_delay), stamp + cfg.max_delay)
            self._last_effect = e
            return Identification(stamp, e, "identified", ratio)
        if joint.confident:
            self.identified += 1
            self.from_joint += 1
            e = stamp + joint.delay
            self._last_effect = max(self._last_effect, e)
            return Identification(stamp, e, "joint", ratio, joint.stderr)
        if math.isnan(ratio):
            return Identification(stamp, None, "no data")
        self.rejected += 1
        return Identification(stamp, None, "rejected", ratio)

    def _slice(self, lo: float, hi: float) -> tuple[np.ndarray, ...]:
        """Times, positions, velocities and efforts of the states in [lo, hi]."""
        t_all = np.fromiter(self._t, dtype=np.float64)
        i0 = int(np.searchsorted(t_all, lo))
        i1 = int(np.searchsorted(t_all, hi, side="right"))
        rows = [np.asarray(list(buf)[i0:i1], dtype=np.float64).reshape(-1, N_JOINTS)
                for buf in (self._q, self._v, self._u)]
        return (t_all[i0:i1], *rows)

    def _too_fast(self, t: np.ndarray, q: np.ndarray) -> bool:
        """Near the plant's velocity limit somewhere in the window (no kink while clipped)."""
        span = min(5, len(t) - 1)
        if span < 1:
            return False
        speed = np.abs(q[span:] - q[:-span]) / (t[span:] - t[:-span])[:, None]
        return bool(speed.max() >= 0.95 * self.config.velocity_limit)

    def _joint_step(self, stamp: float, half: float) -> None:
        """This step's cost (eqs. J1, J2) into the joint estimate."""
        cfg = self.config
        t, q, v, u = self._slice(stamp + cfg.min_delay - half, stamp + cfg.max_delay + half)
        if len(t) < 10 or self._too_fast(t, q):
            return
        # the torque changes whose response can fall in this step's windows
        reach = cfg.max_delay - cfg.min_delay + 2 * half
        changes = [(s, d) for s, d in self._changes if abs(s - stamp) <= reach]
        change_t = np.array([c[0] for c in changes])
        dtau = np.array([c[1] for c in changes]).reshape(-1, N_JOINTS)
        lag = self.joint.delay if self.joint.confident else 0.5 * (cfg.min_delay + cfg.max_delay)
        dacc = np.empty_like(dtau)
        for m, (s, d) in enumerate(zip(change_t, dtau, strict=True)):
            k = min(int(np.searchsorted(t, s + lag)), len(t) - 1)
            dacc[m] = _mass_inverse_times(float(q[k, 1]), d[0], d[1], self._p)
        use_v = bool(cfg.use_velocity and np.isfinite(v).all())
        use_u = bool(cfg.use_effort and np.isfinite(u).all())
        n_poly = max(3, cfg.poly_degree + 1)
        m = int(math.floor((cfg.max_delay - cfg.min_delay) / cfg.joint_resolution + 1e-9)) + 1
        if cfg.friction:
            reported = bool(np.isfinite(v).all())
            speed = v if reported else smoothed_velocity(t, q)
            # a reversal counts beyond half the velocity's sample-to-sample noise (chosen on the
            # MuJoCo sweep: a wider band misplaced real reversals, none made spurious ones)
            deadband = 0.5 * float(np.std(np.diff(speed, axis=0))) / math.sqrt(2.0)
            friction = friction_regressors(t, speed, _mass_inverse(float(q[len(q) // 2, 1]),
                                                                   self._p), deadband)
        else:
            friction = np.zeros((len(t), 2, 2, 2))
        abc, count = step_costs(t, q, v, u, use_v, use_u, friction, stamp, change_t, dacc, dtau,
                                cfg.min_delay, cfg.joint_resolution, m, half, n_poly,
                                float(np.median(np.diff(t))))
        self.joint_estimator.add(step_terms(abc, count, n_poly))


def _pair(values) -> tuple[float, float]:
    """Two floats of a velocity or effort (NaN where missing)."""
    if values is None:
        return (math.nan, math.nan)
    try:
        a, b = float(values[0]), float(values[1])
    except (IndexError, TypeError, ValueError):
        return (math.nan, math.nan)
    return (a, b)


def excitation_torques(steps: int, amplitude, seed: int = 0) -> np.ndarray:
    """A safe excitation for ``delay-rl identify``: (steps, 2) torques ``±amplitude`` per joint
    in pairs ``(+a, −a)`` with random signs ``a``: every step changes the torque of at least one
    joint (identifiable), and each pair's impulse is zero, so the arm does not wind up speed."""
    amp = np.abs(np.asarray(amplitude, dtype=np.float64).ravel()[:N_JOINTS])
    if steps < 1 or amp.size != N_JOINTS or not np.all(np.isfinite(amp)):
        raise ValueError(f"excitation needs steps >= 1 and 2 finite amplitudes, got {steps}, "
                         f"{amplitude!r}")
    rng = np.random.default_rng(seed)
    out = np.empty((steps, N_JOINTS))
    previous = np.zeros(N_JOINTS)
    for k in range(0, steps, 2):
        a = amp * rng.choice((-1.0, 1.0), N_JOINTS)
        while np.array_equal(a, previous) and amp.any():  # keep a change at the pair start
            a = amp * rng.choice((-1.0, 1.0), N_JOINTS)
        out[k] = a
        if k + 1 < steps:
            out[k + 1] = -a
        previous = -a
    return out


def warm_up() -> None:
    """Load the jitted kernels (the first call compiles or reads them from the cache)."""
    t = np.linspace(0.0, 0.2, 101)
    q = np.zeros((101, 2))
    for degree in (1, 2, 3):  # the signature _identify calls it with (n_poly given)
        candidate_costs(t, q, 0.0, 0.0, 0.1, 0.01, 0.015, 1.0, 0.0, ArmParameters().as_array(),
                        degree + 1)
    one = np.ones((1, 2))
    step_costs(t, q, q, q, True, True, np.zeros((101, 2, 2, 2)), 0.0, np.zeros(1), one, one,
               0.0, 0.01, 5, 0.02, 3, 0.002)


__all__ = ["DelayIdentifier", "Identification", "IdentifierConfig", "JointEstimate",
           "candidate_costs",
           "excitation_torques", "pick_effect_instant", "warm_up"]
