"""One control delay estimated jointly from many torque steps, with its uncertainty.

One torque step's kink in the joint positions is below the noise of a real encoder (a 0.3 Nm
step moves a joint ~0.5 mrad in 25 ms; a 12-bit encoder quantizes to 1.5 mrad). The delay
barely changes from step to step, so it is estimated from many at once. For a candidate common
delay ``d`` every torque change ``Δτ_m`` (command stamped ``t_m``) acts at ``e_m = t_m + d``;
around step k's effect instant, over the window ``|t − e_k| ≤ W`` (``joint_window``, longer than
the per-command fit's: the other steps' changes inside it are modelled too), each channel is a
polynomial (the smooth motion, degree p) plus the model's response to the changes inside it:

    position  φ_j(t) = P_j(t) + Σ_m ½ Δφ̈_mj · max(0, t − e_m)²                        (J1)
    velocity  φ̇_j(t) = P_j(t) + Σ_m Δφ̈_mj · max(0, t − e_m)
    effort    u_j(t)  = P_j(t) + g · Σ_m Δτ_mj · H(t − e_m)

with ``Δφ̈_m = M(φ2)⁻¹ Δτ_m`` (eq. I1; changes before the window are polynomials there and
absorbed by P, so p ≥ 2). Position and velocity responses have the model's amplitude (not
fitted: a candidate without a kink must cost); effort, a measured current or torque in unknown
units, has a gain ``g ≥ 0`` fitted per step (least squares, both joints). Velocity is used where
the hardware reports it (finite in the window), effort likewise: a change of measured effort
marks the effect instant directly (the actuation echo the drive gives anyway). Per step and
channel the residual sum of squares ``RSS_c(d)`` over the grid of candidates is scaled to
χ² units by the channel's own noise, the smallest residual variance over the grid::

    C_k(d) = Σ_c RSS_c(d) / σ̂²_c ,   σ̂²_c = min_d RSS_c(d) / (n_c(d) − p − 1)           (J2)

(per dof, times the window's nominal dof: windows of different candidates hold ±1 sample). The
joint estimate minimises the sum over the sliding set of the last ``joint_steps`` steps,

    d̂ = argmin_d S(d),   S(d) = Σ_k C_k(d)                                              (J3)

refined between grid points by a parabola. Steps inconsistent with it (``C_k(d̂) − min C_k >
outlier_chi2``: a friction reversal, a contact, a window disturbed otherwise) are left out and
d̂ is fitted again. The uncertainty is a bootstrap over steps (``bootstrap`` resamples of the
set, each refitted by J3): the standard error is their standard deviation, the 95 % interval
their 2.5–97.5 percentiles. Resampling whole steps keeps what a curvature-based error would
miss: model error shared within a step and steps that disagree.

It refuses rather than guesses (``JointEstimate.refusal``): fewer than ``min_steps`` steps
used; the modelled responses do not explain the data (``Σ_k C⁰_k(d̂) − S(d̂) < min_gain``,
C⁰ the same fit without any response: commands that never acted); the optimum at an edge of
the searched range; a 95 % interval wider than ±``max_uncertainty``.

With a first-order motor lag ``τ_m`` the lagged torque has the impulse of a step delayed by
``τ_m``: positions and velocities identify the equivalent dead time ``T_d + τ_m`` (what the
effective action of eq. 9 needs); the effort channel's step fit sits at ``T_d + τ_m ln 2``.

ROS-free; the per-step cost is a numba kernel.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numba
import numpy as np

CHANNELS = ("position", "velocity", "effort")


@numba.njit(cache=True)
def step_costs(t: np.ndarray, q: np.ndarray, v: np.ndarray, u: np.ndarray, use_v: bool,
               use_u: bool, focus: float, change_t: np.ndarray, dacc: np.ndarray,
               dtau: np.ndarray, first: float, resolution: float, m: int, half: float,
               n_poly: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RSS per channel with the responses of J1 (``rss``) and without (``rss0``), (m, 3), and
    the window's sample count (m), for the candidates ``d = first + i·resolution``; inf where
    the samples do not cover the window. ``change_t``: stamps of the torque changes near the
    focus step (stamp ``focus``), ``dacc``/``dtau`` (n_changes, 2) their Δφ̈ and Δτ."""
    rss = np.full((m, 3), np.inf)
    rss0 = np.full((m, 3), np.inf)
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
        basis = np.empty((n_poly, n))
        for k in range(n):
            s = (t[lo + k] - e) / half
            p = 1.0
            for a in range(n_poly):
                basis[a, k] = p
                p *= s
        degenerate = False
        for a in range(n_poly):  # orthonormal (modified Gram-Schmidt)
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
                degenerate = True
                break
            for k in range(n):
                basis[a, k] /= norm
        if degenerate:
            continue
        y = np.empty(n)
        r = np.empty(n)
        for c in range(3):
            if (c == 1 and not use_v) or (c == 2 and not use_u):
                continue
            data = q if c == 0 else (v if c == 1 else u)
            total, total0, cross, rr = 0.0, 0.0, 0.0, 0.0
            for j in range(2):
                for k in range(n):
                    y[k] = data[lo + k, j] - data[lo, j]
                    r[k] = 0.0
                for mm in range(change_t.shape[0]):
                    em = change_t[mm] + d
                    if em <= t[lo] or em >= t[hi - 1]:
                        continue  # before the window: a polynomial there; after: nothing
                    for k in range(n):
                        s = t[lo + k] - em
                        if s > 0.0:
                            if c == 0:
                                r[k] += 0.5 * dacc[mm, j] * s * s
                            elif c == 1:
                                r[k] += dacc[mm, j] * s
                            else:
                                r[k] += dtau[mm, j]
                for a in range(n_poly):  # project both out of the polynomial
                    dy, dr = 0.0, 0.0
                    for k in range(n):
                        dy += basis[a, k] * y[k]
                        dr += basis[a, k] * r[k]
                    for k in range(n):
                        y[k] -= dy * basis[a, k]
                        r[k] -= dr * basis[a, k]
                for k in range(n):
                    total0 += y[k] * y[k]
                    total += (y[k] - r[k]) * (y[k] - r[k])
                    cross += y[k] * r[k]
                    rr += r[k] * r[k]
            rss0[i, c] = total0
            if c == 2:  # effort: fitted gain g >= 0
                rss[i, c] = total0 - cross * cross / rr if (cross > 0.0 and rr > 0.0) else total0
            else:
                rss[i, c] = total
    return rss, rss0, count


def chi2_curves(rss: np.ndarray, rss0: np.ndarray, count: np.ndarray,
                n_poly: int) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """Eq. (J2): one step's costs with and without the responses, in χ² units, and the
    channels that contributed."""
    dof = 2.0 * (count - n_poly)
    ok = count > n_poly
    curve = np.zeros(rss.shape[0])
    curve0 = np.zeros(rss.shape[0])
    used = []
    nominal = float(np.median(dof[ok])) if ok.any() else 0.0
    for c, name in enumerate(CHANNELS):
        finite = ok & np.isfinite(rss[:, c])
        if not finite.any():
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            per_dof = np.where(finite, rss[:, c] / dof, np.inf)
            per_dof0 = np.where(finite, rss0[:, c] / dof, np.inf)
        s2 = float(np.min(per_dof))
        if not s2 > 0:
            s2 = max(float(np.min(per_dof0)), 1e-30) * 1e-6  # noise-free: a fit near exact
        curve += per_dof * nominal / s2
        curve0 += per_dof0 * nominal / s2
        used.append(name)
    curve[~ok] = np.inf
    curve0[~ok] = np.inf
    return curve, curve0, tuple(used)


def refined_minimum(values: np.ndarray) -> float:
    """Index of the minimum of ``values``, refined between grid points by a parabola."""
    i = int(np.argmin(values))
    if 0 < i < values.size - 1:
        a, b, c = values[i - 1], values[i], values[i + 1]
        curvature = a - 2.0 * b + c
        if np.isfinite(curvature) and curvature > 0:
            return i + 0.5 * float((a - c) / curvature)
    return float(i)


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


class JointDelayEstimator:
    """The sliding set of steps' χ² curves (J2) in, the joint estimate (J3) out."""

    def __init__(self, first: float, resolution: float, max_steps: int = 80,
                 min_steps: int = 10, max_uncertainty: float = 0.005,
                 outlier_chi2: float = 25.0, min_gain: float = 25.0, bootstrap: int = 200,
                 seed: int = 0) -> None:
        self.first, self.resolution = float(first), float(resolution)
        self.min_steps, self.max_uncertainty = int(min_steps), float(max_uncertainty)
        self.outlier_chi2, self.min_gain = float(outlier_chi2), float(min_gain)
        self.bootstrap = int(bootstrap)
        self._rng = np.random.default_rng(seed)
        self._curves: deque[tuple[np.ndarray, np.ndarray, tuple[str, ...]]] = deque(
            maxlen=int(max_steps))
        self.latest = NO_ESTIMATE

    def clear(self) -> None:
        self._curves.clear()
        self.latest = NO_ESTIMATE

    def add(self, curve: np.ndarray, curve0: np.ndarray, channels: tuple[str, ...]
            ) -> JointEstimate:
        """One step's curves; returns (and keeps as ``latest``) the new joint estimate."""
        if np.isfinite(curve).any():
            self._curves.append((curve, curve0, channels))
        self.latest = self._estimate()
        return self.latest

    def _delay_at(self, index: float) -> float:
        return self.first + index * self.resolution

    def _estimate(self) -> JointEstimate:
        offered = len(self._curves)
        if offered == 0:
            return NO_ESTIMATE
        c = np.array([x[0] for x in self._curves])
        c0 = np.array([x[1] for x in self._curves])
        columns = np.all(np.isfinite(c), axis=0) & np.all(np.isfinite(c0), axis=0)
        if not columns.any():
            return JointEstimate(math.nan, math.nan, (math.nan, math.nan), 0, offered,
                                 "no candidate delay covered by every step's data")
        c = np.where(columns, c, np.inf)
        c0 = np.where(columns, c0, np.inf)
        shifted = c - np.min(c, axis=1, keepdims=True)  # each step's own minimum at 0
        keep = np.ones(offered, dtype=bool)
        for _ in range(2):  # fit, drop the steps inconsistent with it, fit again
            i = int(np.argmin(shifted[keep].sum(axis=0)))
            keep_next = shifted[:, i] <= self.outlier_chi2
            if keep_next.sum() < 2 or np.array_equal(keep_next, keep):
                break
            keep = keep_next
        used = int(keep.sum())
        index = refined_minimum(c[keep].sum(axis=0))
        delay = self._delay_at(index)
        i = int(round(index))
        gain = float((c0[keep, i] - c[keep, i]).sum())
        channels = tuple(ch for ch in CHANNELS
                         if any(ch in x[2] for k, x in zip(keep, self._curves, strict=True) if k))
        lo_b, hi_b, stderr = self._bootstrap(c[keep])
        finite = np.flatnonzero(columns)
        if used < self.min_steps:
            why = (f"only {used} informative torque steps of {offered} (need "
                   f"{self.min_steps}): excite longer or with larger steps")
        elif gain < self.min_gain:
            why = (f"the torque steps do not show in the joint states (the modelled responses "
                   f"explain Δχ² = {gain:.0f} < {self.min_gain:g}): are the commands applied?")
        elif not finite[0] < i < finite[-1]:
            why = (f"the best delay {delay * 1e3:.1f} ms is at the edge of the searched range "
                   f"[{self._delay_at(finite[0]) * 1e3:.0f}, "
                   f"{self._delay_at(finite[-1]) * 1e3:.0f}] ms: widen it")
        elif max(hi_b - delay, delay - lo_b) > self.max_uncertainty:
            why = (f"too uncertain: 95 % interval [{lo_b * 1e3:.1f}, {hi_b * 1e3:.1f}] ms "
                   f"around {delay * 1e3:.1f} ms is wider than ±{self.max_uncertainty * 1e3:g} "
                   f"ms ({used} steps): excite longer or with larger steps")
        else:
            return JointEstimate(delay, stderr, (lo_b, hi_b), used, offered, None, channels)
        return JointEstimate(delay, stderr, (lo_b, hi_b), used, offered, why, channels)

    def _bootstrap(self, curves: np.ndarray) -> tuple[float, float, float]:
        """95 % interval and standard error of d̂ over resamples of the steps."""
        n = curves.shape[0]
        if self.bootstrap < 2 or n < 2:
            return math.nan, math.nan, math.nan
        draws = self._rng.integers(0, n, (self.bootstrap, n))
        weights = np.zeros((self.bootstrap, n))
        np.add.at(weights, (np.arange(self.bootstrap)[:, None], draws), 1.0)
        finite = np.isfinite(curves).all(axis=0)
        totals = np.full((self.bootstrap, curves.shape[1]), np.inf)
        totals[:, finite] = weights @ curves[:, finite]
        delays = np.array([self._delay_at(refined_minimum(row)) for row in totals])
        lo, hi = np.percentile(delays, (2.5, 97.5))
        return float(lo), float(hi), float(np.std(delays))


__all__ = ["CHANNELS", "JointDelayEstimator", "JointEstimate", "NO_ESTIMATE", "chi2_curves",
           "refined_minimum", "step_costs"]
