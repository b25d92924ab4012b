"""One control delay estimated jointly from many torque steps, with its uncertainty.

Long because the model of the responses (the numba kernel), their scaling to χ² units and
the estimator that sums, fits, rejects and bootstraps them are one estimate, read together.

One torque step's kink in the joint positions is below the noise of a real encoder (a 0.3 Nm
step moves a joint ~0.5 mrad in 25 ms; a 12-bit encoder quantizes to 1.5 mrad). The delay
barely changes from step to step, so it is estimated from many at once. For a candidate common
delay ``d`` every torque change ``Δτ_m`` (command stamped ``t_m``) acts at ``e_m = t_m + d``;
around step k's effect instant, over the window ``|t − e_k| ≤ W`` (``joint_window``, longer than
the per-command fit's: the other steps' changes inside it are modelled too), each channel is a
polynomial (the smooth motion, degree p) plus the model's response to the changes inside it:

    position  φ_j(t) = P_j(t) + Σ_m ½ Δφ̈_mj · max(0, t − e_m)²                        (J1)
    velocity  φ̇_j(t) = P_j(t) + Σ_m Δφ̈_mj · max(0, t − e_m)
    effort    u_j(t)  = P_j(t) + g · Σ_m Δτ_mj · clip((t − e_m)/Δt, 0, 1)

with ``Δφ̈_m = M(φ2)⁻¹ Δτ_m`` (eq. I1; changes before the window are polynomials there and
absorbed by P, so p ≥ 2). Position and velocity responses have the model's amplitude (not
fitted: a candidate without a kink must cost); effort, a measured current or torque in unknown
units, has a gain ``g ≥ 0`` fitted per step (least squares, both joints). An effort sample at T
is taken as the mean torque over the period before it (a current averaged by the drive; or
ros2_control's read–update–write cycle, where a command written just after the read at T − Δt
first shows at the read at T), hence the one-period ramp. Velocity is used where
the hardware reports it (finite in the window), effort likewise: a change of measured effort
marks the effect instant directly (the actuation echo the drive gives anyway). Per step and
channel the residual sum of squares ``RSS_c(d)`` over the grid of candidates is scaled to
χ² units by the channel's own noise, the smallest residual variance over the grid::

    C_k(d) = Σ_c RSS_c(d) / σ̂²_c ,   σ̂²_c = min_d RSS_c(d) / (n_c(d) − p − 1)           (J2)

(per dof, times the window's nominal dof: windows of different candidates hold ±1 sample). The
joint estimate minimises the sum over the sliding set of the last ``joint_steps`` steps,

    d̂ = argmin_d S(d),   S(d) = Σ_k C_k(d)                                              (J3)

refined between grid points by a parabola. Only steps whose modelled response improves their own fit
somewhere (by ``STEP_SHOWS_CHI2``) are used: a command that did not act cannot say where one
acts. It starts from the minimum of the truncated sum
``Σ_k min(C_k(d) − min C_k, outlier_chi2)`` (each step at its own best gain), so that a minority
of disturbed steps cannot pull it; steps inconsistent with the fit (``C_k(d̂) − min C_k >
outlier_chi2`` and their own minimum farther than ``outlier_distance`` from d̂: a friction
reversal, a contact, a window disturbed otherwise) are left out and d̂ is fitted again. The
uncertainty is a bootstrap over steps (``bootstrap`` resamples of the set, each refitted by
J3): the standard error is their standard deviation, the 95 % interval their 2.5–97.5
percentiles. Resampling whole steps keeps what a curvature-based error would miss: model error
shared within a step and steps that disagree.

It refuses rather than guesses (``JointEstimate.refusal``), checked in this order: the
modelled responses do not explain the data (``Σ_k C⁰_k(d̂) − S(d̂) < min_gain``, C⁰ the same
fit without any response: commands that never acted); fewer than ``min_used_share`` (60 %) of
the steps offered are used (they disagree: a delay outside the searched range aliases onto
other steps' changes); fewer than ``min_steps`` used; the optimum at an edge of the searched
range; a 95 % interval wider than ±``max_uncertainty``.

With a first-order motor lag ``τ_m`` the lagged torque has the impulse of a step delayed by
``τ_m``: positions and velocities identify the equivalent dead time ``T_d + τ_m`` (what the
effective action of eq. 9 needs); the effort channel's step fit sits near ``T_d + τ_m ln 2``
(where the lagged torque is half-way), so with effort reported a motor lag biases the estimate
early by up to ~0.3 τ_m.

ROS-free; the per-step cost is a numba kernel.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numba
import numpy as np

CHANNELS = ("position", "velocity", "effort")
NOISE_FLOOR = (1e-4, 1e-3, 1e-3)
"""The smallest noise σ̂_c taken per channel (rad, rad/s, N·m; about a 16-bit encoder's
quantization): without noise a fit is near exact, and the model's own small error would
otherwise count as thousands of σ."""


@numba.njit(cache=True)
def _remove(x: np.ndarray, unit: np.ndarray, n: int) -> None:
    """x −= (x·unit) unit (unit of norm 1)."""
    dot = 0.0
    for k in range(n):
        dot += x[k] * unit[k]
    for k in range(n):
        x[k] -= dot * unit[k]


@numba.njit(cache=True)
def _dot_stacked(x: np.ndarray, z: np.ndarray, n: int) -> float:
    total = 0.0
    for j in range(2):
        for k in range(n):
            total += x[j, k] * z[j, k]
    return total


@numba.njit(cache=True)
def _remove_stacked(x: np.ndarray, unit: np.ndarray, n: int) -> None:
    """The same over both joints' samples at once: x, unit (2, n)."""
    dot = _dot_stacked(x, unit, n)
    for j in range(2):
        for k in range(n):
            x[j, k] -= dot * unit[j, k]


def friction_regressors(t: np.ndarray, velocity: np.ndarray, minv: np.ndarray,
                        deadband: float = 0.0) -> np.ndarray:
    """(n, 2, 2, 2): position [..., 0] and velocity [..., 1] response of joint j to a unit
    Coulomb friction ``−sign(φ̇_l)`` of joint l: at each reversal of ``velocity`` (reported, or
    estimated from the positions) the friction torque steps by ``∓2``, which acts like a torque
    change (eq. J1) through ``minv`` = M⁻¹. A reversal counts once the velocity has left
    ±``deadband`` on the other side (noise near zero would otherwise make many); it is placed
    at the last zero crossing before that."""
    n = t.size
    out = np.zeros((n, 2, 2, 2))
    for lj in range(2):
        v = velocity[:, lj]
        state, last_zero = 0.0, t[0]
        for k in range(1, n):
            if v[k - 1] * v[k] < 0:
                last_zero = t[k - 1] + (t[k] - t[k - 1]) * v[k - 1] / (v[k - 1] - v[k])
            sign = 1.0 if v[k] > deadband else (-1.0 if v[k] < -deadband else 0.0)
            if sign == 0.0 or sign == state:
                continue
            if state != 0.0:  # −sign(v) goes from state to −state: a step of −2·sign
                s = np.maximum(t - last_zero, 0.0)
                for j in range(2):
                    out[:, j, lj, 0] += 0.5 * minv[j, lj] * (-2.0 * sign) * s * s
                    out[:, j, lj, 1] += minv[j, lj] * (-2.0 * sign) * s
            state = sign
    return out


def smoothed_velocity(t: np.ndarray, q: np.ndarray, half_samples: int = 5) -> np.ndarray:
    """Velocity from positions alone: the slope of a least-squares line over ±``half_samples``
    samples (centred, so without lag; used only for its sign, by the friction regressors)."""
    n = t.size
    if n < 2 * half_samples + 1:
        return np.gradient(q, t, axis=0) if n > 1 else np.zeros_like(q)
    k = np.arange(-half_samples, half_samples + 1, dtype=np.float64)
    spacing = float(np.median(np.diff(t)))
    weights = k[::-1] / (float(k @ k) * spacing)
    out = np.gradient(q, t, axis=0)
    for j in range(q.shape[1]):
        out[half_samples:n - half_samples, j] = np.convolve(q[:, j], weights, mode="valid")
    return out


@numba.njit(cache=True)
def window_polynomial_basis(t: np.ndarray, lo: int, n: int, e: float, half: float,
                            n_poly: int) -> tuple[np.ndarray, bool]:
    """An orthonormal basis (n_poly × n, modified Gram-Schmidt) of the polynomials of degree
    < ``n_poly`` in ``(t − e) / half`` over the ``n`` samples of ``t`` from ``lo``; False
    with it where it degenerates (a norm below 1e-12)."""
    basis = np.empty((n_poly, n))
    for k in range(n):
        s = (t[lo + k] - e) / half
        p = 1.0
        for a in range(n_poly):
            basis[a, k] = p
            p *= s
    for a in range(n_poly):
        for b in range(a):
            dot = 0.0
            for k in range(n):
                dot += basis[a, k] * basis[b, k]
            for k in range(n):
                basis[a, k] -= dot * basis[b, k]
        norm = 0.0
        for k in range(n):
            norm += basis[a, k] * basis[a, k]
        norm = math.sqrt(norm)
        if norm < 1e-12:
            return basis, False
        for k in range(n):
            basis[a, k] /= norm
    return basis, True


@numba.njit(cache=True)
def step_costs(t: np.ndarray, q: np.ndarray, v: np.ndarray, u: np.ndarray, use_v: bool,
               use_u: bool, friction: np.ndarray, focus: float, change_t: np.ndarray,
               dacc: np.ndarray, dtau: np.ndarray, first: float, resolution: float, m: int,
               half: float, n_poly: int, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Per candidate ``d = first + i·resolution`` and channel, ``(A, B, C)`` = ``(|y⊥|², y⊥·r⊥,
    |r⊥|²)``, y the data, r the responses of J1, ⊥ the part outside the polynomial (and the
    friction responses): the RSS at gain g is ``A − 2gB + g²C`` (m, 3, 3); and the window's
    sample count (m). NaN where the samples do not cover the window. ``change_t``: stamps of
    the torque changes near the focus step (stamp ``focus``), ``dacc``/``dtau``
    (n_changes, 2) their Δφ̈ and Δτ;
    ``friction`` (n, 2, 2, 2): the position and velocity responses of joint j to a unit Coulomb
    friction of joint l (``friction_regressors``), fitted (least squares) as nuisances;
    ``spacing``: the sample period Δt (the effort sample at T is the mean torque over
    [T − Δt, T]).

    Long because it is one jitted loop over candidates × channels × samples, kept whole so the
    window's work arrays stay local to one compiled function and the summation order (which
    the identification tests pin) does not move."""
    abc = np.full((m, 3, 3), np.nan)
    count = np.zeros(m)
    n_all = t.shape[0]
    for i in range(m):
        d = first + i * resolution
        e = focus + d
        lo = np.searchsorted(t, e - half)
        hi = np.searchsorted(t, e + half, side="right")
        n = hi - lo
        if n < n_poly + 3 or lo >= n_all or t[lo] > e - 0.8 * half or t[hi - 1] < e + 0.8 * half:
            continue
        count[i] = n
        basis, ok = window_polynomial_basis(t, lo, n, e, half, n_poly)
        if not ok:
            continue
        y = np.empty((2, n))
        r = np.empty((2, n))
        fa = np.empty((2, 2, n))  # friction regressors: [friction of joint l, joint, sample]
        for c in range(3):
            if (c == 1 and not use_v) or (c == 2 and not use_u):
                continue
            data = q if c == 0 else (v if c == 1 else u)
            for j in range(2):
                for k in range(n):
                    y[j, k] = data[lo + k, j] - data[lo, j]
                    r[j, k] = 0.0
                    for lj in range(2):
                        fa[lj, j, k] = friction[lo + k, j, lj, c] if c < 2 else 0.0
                for mm in range(change_t.shape[0]):
                    em = change_t[mm] + d
                    if em <= t[lo] or em >= t[hi - 1]:
                        continue  # before the window: a polynomial there; after: nothing
                    for k in range(n):
                        s = t[lo + k] - em
                        if s > 0.0:
                            if c == 0:
                                r[j, k] += 0.5 * dacc[mm, j] * s * s
                            elif c == 1:
                                r[j, k] += dacc[mm, j] * s
                        if c == 2:  # the sample after e_m shows the change in proportion
                            r[j, k] += dtau[mm, j] * min(1.0, max(0.0, s / spacing))
                for a in range(n_poly):  # project everything out of the polynomial
                    _remove(y[j], basis[a], n)
                    _remove(r[j], basis[a], n)
                    _remove(fa[0, j], basis[a], n)
                    _remove(fa[1, j], basis[a], n)
            if c < 2:  # and out of the friction responses (both joints at once)
                for lj in range(2):
                    if lj == 1:
                        _remove_stacked(fa[1], fa[0], n)
                    norm = math.sqrt(_dot_stacked(fa[lj], fa[lj], n))
                    if norm < 1e-12:
                        continue
                    for j in range(2):
                        for k in range(n):
                            fa[lj, j, k] /= norm
                    _remove_stacked(y, fa[lj], n)
                    _remove_stacked(r, fa[lj], n)
            abc[i, c, 0] = _dot_stacked(y, y, n)
            abc[i, c, 1] = _dot_stacked(y, r, n)
            abc[i, c, 2] = _dot_stacked(r, r, n)
    return abc, count


@dataclass(frozen=True)
class StepTerms:
    """One step's cost (eq. J2) over the candidates as a quadratic in the common gain g:
    ``C_k(d, g) = q0 − 2g·q1 + g²·q2 + effort``; ``zero``: the same fit without any response."""

    q0: np.ndarray
    q1: np.ndarray
    q2: np.ndarray
    effort: np.ndarray
    zero: np.ndarray
    channels: tuple[str, ...]

    def at(self, gain: float) -> np.ndarray:
        return self.q0 - 2.0 * gain * self.q1 + gain * gain * self.q2 + self.effort


def step_terms(abc: np.ndarray, count: np.ndarray, n_poly: int) -> StepTerms:
    """Eq. (J2): ``step_costs``'s sums scaled to χ² units by each channel's own noise (the
    smallest residual variance over the candidates, at the step's best gain)."""
    m = count.size
    dof = 2.0 * (count - n_poly)
    ok = (count > n_poly) & np.isfinite(abc[:, 0, 0])
    terms = {name: np.zeros(m) for name in ("q0", "q1", "q2", "effort", "zero")}
    used = []
    nominal = float(np.median(dof[ok])) if ok.any() else 0.0
    for c, name in enumerate(CHANNELS):
        finite = ok & np.isfinite(abc[:, c, 0])
        if not finite.any():
            continue
        a, b, cc = (np.where(finite, abc[:, c, x], 0.0) for x in range(3))
        with np.errstate(divide="ignore", invalid="ignore"):
            best = np.where((b > 0) & (cc > 0), a - b * b / cc, a)
            scale = np.where(finite, nominal / dof, 0.0)
        s2 = float(np.min((best * scale)[finite])) / nominal if nominal > 0 else 0.0
        scale = scale / max(s2, NOISE_FLOOR[c] ** 2)
        terms["zero"] += a * scale
        if name == "effort":  # its own gain per step (unknown units), g >= 0
            terms["effort"] += best * scale
        else:
            terms["q0"] += a * scale
            terms["q1"] += b * scale
            terms["q2"] += cc * scale
        used.append(name)
    for value in terms.values():
        value[~ok] = np.inf if value is terms["q0"] or value is terms["zero"] else 0.0
    return StepTerms(**terms, channels=tuple(used))


@numba.njit(cache=True)
def _resampled_sums(draws: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Σ_k rows[draws[b, k]] per resample b (a loop, not BLAS: a multi-threaded matrix product
    on a loaded 2-core machine took 10× longer)."""
    out = np.zeros((draws.shape[0], rows.shape[1]))
    for b in range(draws.shape[0]):
        for k in range(draws.shape[1]):
            row = rows[draws[b, k]]
            for c in range(rows.shape[1]):
                out[b, c] += row[c]
    return out


def refined_minimum(values: np.ndarray) -> float:
    """Index of the minimum of ``values``, refined between grid points by a parabola."""
    return float(refined_minima(values[None, :])[0])


def refined_minima(rows: np.ndarray) -> np.ndarray:
    """``refined_minimum`` of every row."""
    i = np.argmin(rows, axis=1)
    inner = (i > 0) & (i < rows.shape[1] - 1)
    r = np.arange(rows.shape[0])
    a = rows[r, np.maximum(i - 1, 0)]
    b = rows[r, i]
    c = rows[r, np.minimum(i + 1, rows.shape[1] - 1)]
    curvature = a - 2.0 * b + c
    with np.errstate(invalid="ignore", divide="ignore"):
        shift = np.where(inner & np.isfinite(curvature) & (curvature > 0),
                         0.5 * (a - c) / curvature, 0.0)
    return i + shift


@dataclass(frozen=True)
class JointEstimate:
    """The common delay of the recent torque steps, or why there is none (``refusal``)."""

    delay: float
    """d̂ (s); NaN when refused for lack of data."""
    stderr: float
    ci95: tuple[float, float]
    steps_used: int
    steps_offered: int
    refusal: str | None
    channels: tuple[str, ...] = ()

    @property
    def confident(self) -> bool:
        return self.refusal is None

    def as_dict(self) -> dict:
        ms = 1e3
        return {"delay_ms": self.delay * ms, "stderr_ms": self.stderr * ms,
                "ci95_ms": [self.ci95[0] * ms, self.ci95[1] * ms],
                "steps_used": self.steps_used, "steps_offered": self.steps_offered,
                "channels": list(self.channels), "refusal": self.refusal}


NO_ESTIMATE = JointEstimate(math.nan, math.nan, (math.nan, math.nan), 0, 0,
                            "no torque steps yet")


GAIN_RANGE = (0.5, 2.0)
"""Bounds of the common gain g of the kinematic responses (a model inertia off by up to 2×)."""
STEP_SHOWS_CHI2 = 9.0
"""A step is used only if its modelled response improves its own fit somewhere by this much
(χ² units: 3 σ)."""
BOOTSTRAP_SPAN = 0.025
"""Half-width (s) of the candidates around d̂ a bootstrap resample is refitted over."""


class JointDelayEstimator:
    """The sliding set of steps' costs (J2) in, the joint estimate (J3) out.

    ``fit_gain``: the position and velocity responses share one gain g (≥ 0, within
    ``GAIN_RANGE``), fitted with d: a wrong inertia scales every step's response alike and would
    otherwise bias d̂. The bootstrap refits d at the fitted g."""

    def __init__(self, first: float, resolution: float, max_steps: int = 80,
                 min_steps: int = 10, max_uncertainty: float = 0.005,
                 outlier_chi2: float = 25.0, min_gain: float = 25.0, bootstrap: int = 200,
                 fit_gain: bool = True, min_used_share: float = 0.6,
                 outlier_distance: float = 0.005, seed: int = 0) -> None:
        self.first, self.resolution = float(first), float(resolution)
        self.min_steps, self.max_uncertainty = int(min_steps), float(max_uncertainty)
        self.outlier_chi2, self.min_gain = float(outlier_chi2), float(min_gain)
        self.bootstrap, self.fit_gain = int(bootstrap), bool(fit_gain)
        self.min_used_share = float(min_used_share)
        self.outlier_distance = float(outlier_distance)
        self._rng = np.random.default_rng(seed)
        self._steps: deque[StepTerms] = deque(maxlen=int(max_steps))
        self._parts: np.ndarray | None = None  # the steps' terms stacked, oldest first
        self.latest = NO_ESTIMATE
        self.gain = 1.0
        """The fitted common gain of the latest estimate."""

    def clear(self) -> None:
        self._steps.clear()
        self._parts = None
        self.latest = NO_ESTIMATE

    def add(self, terms: StepTerms) -> JointEstimate:
        """One step's terms; returns (and keeps as ``latest``) the new joint estimate. A step
        whose data do not cover every candidate's window is left out (it would narrow the
        searched range for all the others)."""
        if np.isfinite(terms.q0).all() and np.isfinite(terms.zero).all():
            row = np.array([[terms.q0, terms.q1, terms.q2, terms.effort, terms.zero]])
            full = len(self._steps) == self._steps.maxlen
            self._steps.append(terms)
            if self._parts is None:
                self._parts = row
            else:
                self._parts = np.concatenate([self._parts[1:] if full else self._parts, row])
            self.latest = self._estimate()
        return self.latest

    def _delay_at(self, index: float) -> float:
        return self.first + index * self.resolution

    def _profile(self, q0, q1, q2, e) -> tuple[np.ndarray, np.ndarray]:
        """S(d) at the best common gain g(d), and g(d) (rows: sets of steps)."""
        if self.fit_gain:
            with np.errstate(divide="ignore", invalid="ignore"):
                g = np.clip(np.where(q2 > 0, q1 / q2, 1.0), *GAIN_RANGE)
        else:
            g = np.ones_like(q0)
        return q0 - 2.0 * g * q1 + g * g * q2 + e, g

    def _estimate(self) -> JointEstimate:
        offered = len(self._steps)
        if offered == 0:
            return NO_ESTIMATE
        parts = self._parts  # every step's terms are finite (``add``)
        columns = np.ones(parts.shape[2], dtype=bool)
        # a robust start: each step's cost at its own best gain, truncated at outlier_chi2
        # (a minority of disturbed steps, however sharp, cannot pull the start to them)
        own, _ = self._profile(*(parts[:, x] for x in range(4)))
        # a step whose modelled response improves its fit nowhere shows no response at all
        # (a command that did not act, a drive that was off): it cannot say where one is
        shows = np.max(parts[:, 4] - own, axis=1) >= STEP_SHOWS_CHI2
        own -= np.min(own, axis=1, keepdims=True)
        i = int(np.argmin(np.minimum(own[shows], self.outlier_chi2).sum(axis=0))) \
            if shows.any() else int(np.argmin(own.sum(axis=0)))
        keep = self._consistent(own, i) & shows
        for _ in range(2):  # fit, drop the steps inconsistent with it, fit again
            if keep.sum() < 2:
                keep[:] = True
                break
            total, g = self._profile(*parts[keep, :4].sum(axis=0))
            i = int(np.argmin(total))
            each = parts[:, 0] - 2 * g[i] * parts[:, 1] + g[i] ** 2 * parts[:, 2] + parts[:, 3]
            keep_next = self._consistent(each - np.min(each, axis=1, keepdims=True), i) & shows
            if keep_next.sum() < 2 or np.array_equal(keep_next, keep):
                break
            keep = keep_next
        used = int(keep.sum())
        total, g = self._profile(*parts[keep, :4].sum(axis=0))
        index = refined_minimum(total)
        delay = self._delay_at(index)
        i = int(round(index))
        self.gain = float(g[i])
        gain = float(parts[keep, 4, i].sum() - total[i])
        channels = tuple(ch for ch in CHANNELS
                         if any(ch in s.channels for k, s in zip(keep, self._steps, strict=True)
                                if k))
        lo_b, hi_b, stderr = self._bootstrap(parts[keep], i)
        finite = np.flatnonzero(columns)
        if gain < self.min_gain:
            why = (f"the torque steps do not show in the joint states (the modelled responses "
                   f"explain Δχ² = {gain:.0f} < {self.min_gain:g}): are the commands applied?")
        elif used < self.min_used_share * offered:
            why = (f"the torque steps disagree: only {used} of {offered} are consistent with "
                   f"one delay ({delay * 1e3:.1f} ms): does it vary, is it outside the searched "
                   f"range, or is the arm disturbed?")
        elif used < self.min_steps:
            why = (f"only {used} informative torque steps of {offered} (need "
                   f"{self.min_steps}): excite longer or with larger steps")
        elif not finite[0] < i < finite[-1]:
            why = (f"the best delay {delay * 1e3:.1f} ms is at the edge of the searched range "
                   f"[{self._delay_at(finite[0]) * 1e3:.0f}, "
                   f"{self._delay_at(finite[-1]) * 1e3:.0f}] ms: widen it")
        elif not max(hi_b - delay, delay - lo_b) <= self.max_uncertainty:
            why = (f"too uncertain: 95 % interval [{lo_b * 1e3:.1f}, {hi_b * 1e3:.1f}] ms "
                   f"around {delay * 1e3:.1f} ms is wider than ±{self.max_uncertainty * 1e3:g} "
                   f"ms ({used} steps): excite longer or with larger steps")
        else:
            why = None
        return JointEstimate(delay, stderr, (lo_b, hi_b), used, offered, why, channels)

    def _consistent(self, shifted: np.ndarray, i: int) -> np.ndarray:
        """Steps consistent with candidate i: within ``outlier_chi2`` of their own minimum
        there, or with their own minimum within ``outlier_distance`` of it (without noise the
        model's own small error alone would exceed any χ² threshold)."""
        near = np.abs(np.argmin(shifted, axis=1) - i) * self.resolution <= self.outlier_distance
        return (shifted[:, i] <= self.outlier_chi2) | near

    def _bootstrap(self, parts: np.ndarray, around: int) -> tuple[float, float, float]:
        """95 % interval and standard error of d̂ over resamples of the steps (each refitted
        within ``BOOTSTRAP_SPAN`` of the full fit's grid index ``around``: a resample's optimum
        farther out makes the interval too wide to accept anyway)."""
        n = parts.shape[0]
        if self.bootstrap < 2 or n < 2:
            return math.nan, math.nan, math.nan
        span = int(round(BOOTSTRAP_SPAN / self.resolution))
        lo, hi = max(0, around - span), min(parts.shape[2], around + span + 1)
        draws = self._rng.integers(0, n, (self.bootstrap, n))
        rows = np.ascontiguousarray(parts[:, :4, lo:hi]).reshape(n, -1)
        sums = _resampled_sums(draws, rows).reshape(self.bootstrap, 4, hi - lo)
        totals, _ = self._profile(*(sums[:, x] for x in range(4)))
        delays = self._delay_at(lo + refined_minima(totals))
        low, high = np.percentile(delays, (2.5, 97.5))
        return float(low), float(high), float(np.std(delays))


__all__ = ["CHANNELS", "GAIN_RANGE", "JointDelayEstimator", "JointEstimate", "NO_ESTIMATE",
           "StepTerms", "friction_regressors", "refined_minima", "refined_minimum",
           "smoothed_velocity",
           "step_costs", "step_terms"]
