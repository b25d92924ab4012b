"""Whole two-link-arm learning runs (paper Sec. IV-B): ``run_arm`` checks and prepares the
arguments of the jitted loop ``core.runs.arm_loop.arm_run``, runs it and packs its results;
``paper_arm_q`` is the paper's tile coding. The timing model, the effective actions, the
episode ends and the hybrid are ``core.runs.arm_loop``'s docstring; the loop's names are
re-exported here.
"""

from __future__ import annotations

import math

import numpy as np

from delay_rl_ros.core.envs.two_link_arm import (
    DEFAULT_EPISODE_SECONDS,
    DEFAULT_H,
    DEFAULT_MAX_SUBSTEP,
    GOAL_ANGLE,
    GOAL_VELOCITY,
    PAPER_DELAY_STEPS,
    ArmParameters,
    is_absorbing,
    torque_grid,
)
from delay_rl_ros.core.learning.agents import Method
from delay_rl_ros.core.learning.q_functions import HybridTileQ, TileCodedQ
from delay_rl_ros.core.learning.td import trace_capacity
from delay_rl_ros.core.learning.tile_coding import census_stats
from delay_rl_ros.core.runs.arm_loop import (  # noqa: F401 (their import path here too)
    EFFECTIVE_CONSTANT,
    EFFECTIVE_MEASURED,
    TWO_PI,
    _draw_delay,
    _effective,
    _step_segments,
    arm_run,
    grid_row,
)
from delay_rl_ros.core.timing.effective_action import split_delay

#: State tile widths (φ1, φ2, φ̇1, φ̇2): ``pi`` is the group's later code (the default, it
#: reproduces Fig. 6), ``paper`` the paper's text (docs/RESULTS.md compares both).
STATE_WIDTHS = {"pi": (math.pi / 10, math.pi / 10, math.pi, math.pi),
                "paper": (1 / 12, 1 / 12, 1 / 6, 1 / 6)}


def paper_arm_q(aug_m: int = 0, state_widths=(math.pi / 10, math.pi / 10, math.pi, math.pi),
                n_tilings: int = 16, table_size: int = 2**22,
                action_grid: np.ndarray | None = None,
                hybrid: bool = False,
                delay_steps: float = PAPER_DELAY_STEPS,
                previous: bool = False) -> TileCodedQ | HybridTileQ:
    """The paper's tile coding (Sec. IV-B): 16 tilings, 1 Nm action tiles, 5×5 torque grid.

    State tile widths default to π/10 rad and π rad/s (the group's later code); the paper's text
    reads 1/12 rad and 1/6 rad/s — ``docs/RESULTS.md`` compares both. Angles wrap at 2π.
    Augmented-state SARSA adds 1 Nm tiles for each previous torque. ``action_grid`` replaces
    the paper's 5×5 grid over ±1.5 Nm × ±1 Nm (another arm's torque range). ``hybrid``: the
    hybrid's ``HybridTileQ``, the memoryless coding plus the ``aug_m`` one (>= 1) in one table,
    predicting effective actions at ``delay_steps`` (``previous``: the memoryless coding is of
    ``(s, a_{k−1})``, ``dSARSA(λ)+hyb-prev``).
    """
    if hybrid:
        if aug_m < 1:
            raise ValueError(f"the hybrid needs >= 1 previous action in its state, got {aug_m}")
        return HybridTileQ(paper_arm_q(0, state_widths, n_tilings, table_size, action_grid),
                           paper_arm_q(aug_m, state_widths, n_tilings, table_size, action_grid),
                           delay_steps, previous)
    widths = list(state_widths) + [1.0, 1.0] * aug_m
    periods = [TWO_PI, TWO_PI, 0.0, 0.0] + [0.0, 0.0] * aug_m
    grid = torque_grid() if action_grid is None else action_grid
    return TileCodedQ(widths, [1.0, 1.0], grid, n_tilings, table_size, periods)


def random_start_states(n: int, rng: np.random.Generator) -> np.ndarray:
    """Angles uniform in [−π, π), velocities zero (the env's convention)."""
    x = np.zeros((n, 4))
    x[:, :2] = rng.uniform(-math.pi, math.pi, size=(n, 2))
    return x


def checked_run_arguments(effective: str, delay_steps: float, jitter: float,
                          n_episodes: int) -> tuple[int, float]:
    """The arguments every arm run checks alike (ValueError if off); returns
    ``split_delay(delay_steps)``."""
    if effective not in ("measured", "constant"):
        raise ValueError(f"effective must be 'measured' or 'constant', got {effective!r}")
    n, f = split_delay(delay_steps)
    if not jitter >= 0:
        raise ValueError(f"jitter must be >= 0, got {jitter}")
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    return n, f


def delay_sample_array(delay_samples) -> np.ndarray:
    """``delay_samples`` (seconds, None: none) as the contiguous float64 array a run draws
    from; ValueError unless finite and >= 0."""
    samples = np.zeros(0) if delay_samples is None else np.ascontiguousarray(
        delay_samples, dtype=np.float64).ravel()
    if samples.size and not (np.all(np.isfinite(samples)) and samples.min() >= 0):
        raise ValueError("delay_samples must be finite and >= 0")
    return samples


def run_arm(method: Method | str, *, delay_steps: float = 0.0, jitter: float = 0.0,
            effective: str = "measured", n_episodes: int = 1000,
            episode_seconds: float = DEFAULT_EPISODE_SECONDS, alpha: float = 0.4,
            gamma: float = 0.98, epsilon: float = 0.05, h: float = DEFAULT_H,
            state_widths=(math.pi / 10, math.pi / 10, math.pi, math.pi),
            table_size: int = 2**22, params: ArmParameters | None = None, seed: int = 0,
            q: TileCodedQ | None = None, start_states: np.ndarray | None = None,
            goal: tuple[float, float] = (GOAL_ANGLE, GOAL_VELOCITY),
            delay_samples: np.ndarray | None = None, aug_m: int | None = None,
            learn: bool = True, delay_trace: np.ndarray | None = None,
            goal_protocol: str = "hold", info: dict | None = None, count_tiles: bool = False,
            trace_steps: int = 0):
    """One run of the paper's arm protocol (λ from the method name); returns
    ``(episode_returns, mean_command_delay_seconds, q)``.

    ``start_states`` (n_episodes × 4) replaces the random starts; ``goal`` is eq. (14)'s region
    (|φ| bound, |φ̇| bound); ``goal_protocol`` ``hold`` or ``absorbing`` (``arm_loop`` docstring).
    ``delay_samples`` (seconds, finite, >= 0) replaces the constant delay ± jitter by draws
    from that empirical distribution; ``delay_steps`` is then the nominal τ (its median / h) of
    ``effective='constant'`` and of the augmented state's length. ``aug_m`` fixes the augmented
    state's length (the live learner's ``augment_steps``). ``learn=False`` runs the greedy
    policy (ε = 0, α = 0: ``q`` is left unchanged). ``delay_trace`` (float64) is filled with the
    first delays drawn (commands in order). ``info`` (a dict) receives ``steps``
    (agent+environment steps done), ``episode_steps`` (per episode), ``start_states``, with
    ``count_tiles`` the table census (``census_stats``: distinct tiles and weights, table fill,
    collision rate) and, for ``trace_steps`` > 0, the first steps' ``trace`` (``arm_run``).
    """
    m = Method.parse(method) if isinstance(method, str) else method
    n, f = checked_run_arguments(effective, delay_steps, jitter, n_episodes)
    if not 0 < alpha:
        raise ValueError(f"alpha must be > 0, got {alpha}")
    absorbing = is_absorbing(goal_protocol)
    aug_m = _augment_length(m, aug_m, delay_steps)
    samples = delay_sample_array(delay_samples)
    q = _run_q(m, q, aug_m, state_widths, table_size, n + f)
    q_main = q.augmented if m.hybrid else q  # the coding of the loop's main arguments
    q_mem = q.memoryless if m.hybrid else q
    c, cm = q_main.coder, q_mem.coder
    steps = int(round(episode_seconds / h))
    rng = np.random.default_rng(seed)
    starts = random_start_states(n_episodes, rng)  # drawn even when replaced: same seeds
    if start_states is not None:
        starts = _writable_starts(start_states, n_episodes)
    cap = trace_capacity(q.n_active, gamma * m.lam, 0.01)
    mode = EFFECTIVE_MEASURED if effective == "measured" else EFFECTIVE_CONSTANT
    trace = np.zeros((max(0, int(trace_steps)), 9))
    returns, mean_delay, lengths, census, n_tiles = arm_run(
        (params or ArmParameters()).as_array(), h, DEFAULT_MAX_SUBSTEP, steps, n_episodes,
        starts, (n + f) * h, float(jitter), mode, m.off_policy, m.delay_aware, aug_m, m.lam,
        float(alpha) if learn else 0.0, float(gamma), float(epsilon) if learn else 0.0,
        c.inv_widths, c.periods, c.wrap_tiles,
        q.action_grid, q_main.grid_coords, c.n_tilings, c.mask, q.weights, cap,
        int(rng.integers(2**31)), float(goal[0]), float(goal[1]), samples,
        np.zeros(0) if delay_trace is None else delay_trace, absorbing, bool(count_tiles),
        trace, m.hybrid, (cm.inv_widths, cm.periods, cm.wrap_tiles), m.previous)
    if info is not None:
        _fill_info(info, lengths, starts, census if count_tiles else None, n_tiles,
                   q.weights.shape[0], trace if trace_steps > 0 else None)
    return returns, mean_delay, q


def _augment_length(m: Method, aug_m: int | None, delay_steps: float) -> int:
    """The augmented state's length: ``aug_m`` if given (augmented methods only), else
    ⌈delay_steps⌉; at least 1 for the hybrid (its residual always sees a_{k−1})."""
    if aug_m is None or not m.augmented:
        aug_m = int(math.ceil(delay_steps - 1e-12)) if m.augmented else 0
        if m.hybrid:
            aug_m = max(1, aug_m)
    return aug_m


def _writable_starts(start_states, n_episodes: int) -> np.ndarray:
    """``start_states`` broadcast to (n_episodes, 4) as a writable copy: a read-only array
    (e.g. cached start states) would be another signature of the jitted loop, compiled
    again."""
    return np.array(np.broadcast_to(start_states, (n_episodes, 4)), dtype=np.float64)


def _run_q(m: Method, q, aug_m: int, state_widths, table_size: int, tau: float):
    """The Q function a run of ``m`` learns: ``q``, or the paper's coding for it when None;
    ValueError if ``q`` is the wrong kind for the method. A hybrid's ``delay_steps`` is set to
    the run's nominal τ (the scores the run learns with are the ones q gives after it)."""
    if q is None:
        q = paper_arm_q(aug_m, state_widths, table_size=table_size, hybrid=m.hybrid,
                        delay_steps=tau, previous=m.previous)
    if m.hybrid != isinstance(q, HybridTileQ):
        raise ValueError(f"{m.name} needs {'a HybridTileQ' if m.hybrid else 'a TileCodedQ'}")
    if m.hybrid and q.previous != m.previous:
        raise ValueError(f"{m.name} needs a HybridTileQ with previous={m.previous}")
    if m.hybrid:
        q.delay_steps = tau
    return q


def _fill_info(info: dict, lengths: np.ndarray, starts: np.ndarray, census, n_tiles: int,
               table_size: int, trace) -> None:
    """``run_arm``'s ``info``: steps, per-episode steps, start states; with ``census`` (not
    None) the tile census, with ``trace`` (not None) the steps it recorded."""
    info["steps"] = int(lengths.sum())
    info["episode_steps"] = lengths
    info["start_states"] = starts
    if census is not None:
        ids = census[census >= 0]
        assert ids.size == n_tiles
        info["tiles"] = census_stats(ids, table_size)
        info["tile_ids"] = ids
    if trace is not None:
        info["trace"] = trace[:min(int(lengths.sum()), trace.shape[0])]
