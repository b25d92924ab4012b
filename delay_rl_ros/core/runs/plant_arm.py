"""Arm learning runs on any plant engine (MuJoCo, or the analytic arm with reality knobs),
for any number of joints: the physics outside numba, the learning inside it.

``runs.arm.arm_run`` is one jitted loop and cannot call MuJoCo. Here each control step is one
Python iteration that does two things: the physics — per constant-command segment one
``mujoco.mj_step(model, data, nstep=n)`` (all RK4 sub-steps in C; the MuJoCo state lives in
``data`` from step to step, nothing is copied) or ``engine.advance`` for other engines — and
one call of the jitted ``_after_step``, which does everything ``arm_run`` does between two
integrations: the goal test and reward around the description's goal pose, ε-greedy selection
at s_{k+1}, the command's delay draw and effect instant, the next step's segments, the
effective action â_{k+1} and the dSARSA/dQ update of step k (``learning_step``).

Same timing model, order of random draws and update as ``arm_run``: on the analytic engine
with the paper's description the returns and weights are ``run_arm``'s bit for bit (tested),
so the two paths are one algorithm. ``randomize``: each episode draws the knobs
(``ArmDescription.draw_knobs``) and steps an engine made with them (MuJoCo: the compiled model
re-tuned in place, ``retune``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np

from delay_rl_ros.core.arm.arm_description import PAPER_ARM, ArmDescription
from delay_rl_ros.core.envs.two_link_arm import (
    DEFAULT_EPISODE_SECONDS,
    DEFAULT_H,
    GOAL_REWARD,
    STEP_REWARD,
    in_goal_region,
    is_absorbing,
    wrap_angle,
)
from delay_rl_ros.core.learning.agents import Method
from delay_rl_ros.core.learning.learning_step import coding_of, learning_step, pair_features
from delay_rl_ros.core.learning.q_functions import tile_q_grid_values
from delay_rl_ros.core.learning.td import clear_traces, epsilon_greedy, trace_capacity
from delay_rl_ros.core.plants.knobs import PlantKnobs
from delay_rl_ros.core.runs.arm import (
    EFFECTIVE_CONSTANT,
    EFFECTIVE_MEASURED,
    _augment_length,
    _draw_delay,
    _effective,
    _step_segments,
    checked_run_arguments,
    delay_sample_array,
    grid_row,
)
from delay_rl_ros.core.runs.plant_steppers import (  # noqa: F401 (their import path here)
    nominal_arrays,
    plant_engine,
    retune,
    stepper_for,
)

# ints[] slots of the loop state kept between the jitted calls
_PEND, _M, _A, _K = 0, 1, 2, 3
# flts[] slots
_DELAY_SUM, _DELAY_COUNT = 0, 1


@numba.njit(cache=True)
def _seed(seed):
    np.random.seed(seed)


@numba.njit(cache=True)
def _observe_n(qpos, qvel, continuous, hist, k, aug_m, out):
    """Learner state: positions (continuous joints wrapped to [−π, π)), velocities, then
    (augmented) the previous ``aug_m`` selected torques, newest first."""
    nj = qpos.shape[0]
    for j in range(nj):
        out[j] = wrap_angle(qpos[j]) if continuous[j] else qpos[j]
        out[nj + j] = qvel[j]
    L = hist.shape[0]
    for i in range(aug_m):
        p = k - 1 - i
        for j in range(nj):
            out[2 * nj + nj * i + j] = hist[p % L, j] if p >= 0 else 0.0


@numba.njit(cache=True)
def _issue(k, h, a, grid, hist, pend_time, pend_torque, ints, flts, delay, jitter,
           delay_samples, delay_trace):
    """Select-and-send bookkeeping of a_k: history, delay draw, pending effect."""
    nj = grid.shape[1]
    L = hist.shape[0]
    for j in range(nj):
        hist[k % L, j] = grid[a, j]
    d = _draw_delay(delay, jitter, delay_samples)
    pn = ints[_PEND]
    pend_time[pn] = k * h + d
    for j in range(nj):
        pend_torque[pn, j] = grid[a, j]
    ints[_PEND] = pn + 1
    c = int(flts[_DELAY_COUNT])
    if c < delay_trace.shape[0]:
        delay_trace[c] = d
    flts[_DELAY_SUM] += d
    flts[_DELAY_COUNT] += 1


@numba.njit(cache=True)
def _begin_episode(qpos, qvel, continuous, ints, flts, hist, pend_time, pend_torque, current,
                   seg_t, seg_d, obs, point_buf, state_buf, grid_feat, values, feat, a_eff,
                   index, count, slot_of, weights, inv_widths, periods, wrap_tiles, grid,
                   grid_coords, n_tilings, mask, epsilon, h, delay, jitter, delay_samples,
                   delay_trace, mode, n_frac, f_frac, delay_aware, aug_m, act):
    """Step 0 of an episode: select a_0 at s_0, issue it, step 0's segments and the features
    of the pair step 0 updates (``arm_run``'s episode start)."""
    clear_traces(index, count, slot_of)
    current[:] = 0.0
    ints[_PEND] = 0
    ints[_K] = 0
    _observe_n(qpos, qvel, continuous, hist, 0, aug_m, obs)
    tile_q_grid_values(weights, obs, inv_widths, periods, wrap_tiles, grid_coords, n_tilings,
                       mask, state_buf, grid_feat, values)
    a, _ = epsilon_greedy(values, epsilon, np.random.random(), np.random.random())
    ints[_A] = a
    _issue(0, h, a, grid, hist, pend_time, pend_torque, ints, flts, delay, jitter,
           delay_samples, delay_trace)
    m, pn = _step_segments(0.0, h, pend_time, pend_torque, ints[_PEND], current, seg_t, seg_d)
    ints[_M], ints[_PEND] = m, pn
    if delay_aware:
        _effective(mode, seg_t, seg_d, m, h, hist, 0, n_frac, f_frac, a_eff)
    code = (inv_widths, periods, wrap_tiles)
    pair_features(coding_of(delay_aware, False, False), obs, grid_row(grid, a, act), a_eff,
                  grid_feat[a], code, code, 0, n_tilings, mask, point_buf, point_buf, feat)
    return m


@numba.njit(cache=True)
def _after_step(qpos, qvel, continuous, goal_pose, goal_angle, goal_velocity, absorbing,
                episode_steps, ints, flts, hist, pend_time, pend_torque, current, seg_t, seg_d,
                obs_next, point_buf, state_buf, grid_feat, values, feat, feat_next, a_eff_next,
                index, value, count, slot_of, weights, inv_widths, periods, wrap_tiles, grid,
                grid_coords, n_tilings, mask, epsilon, gamma, step_size, decay, h, delay,
                jitter, delay_samples, delay_trace, mode, n_frac, f_frac, off_policy,
                delay_aware, aug_m, act):
    """After step k's physics: reward r_{k+1} (eq. 14 around the goal pose), and unless the
    step was terminal: select and issue a_{k+1}, step k+1's segments, update step k.
    Returns (r, terminal, segments of step k+1)."""
    k = ints[_K]
    _observe_n(qpos, qvel, continuous, hist, k + 1, aug_m, obs_next)
    inside = in_goal_region(obs_next, goal_pose, continuous, goal_angle, goal_velocity)
    r = GOAL_REWARD if inside else STEP_REWARD
    terminal = absorbing and inside
    coding = coding_of(delay_aware, False, False)
    code = (inv_widths, periods, wrap_tiles)
    if terminal:
        learning_step(coding, off_policy, weights, index, value, count, slot_of, feat,
                      feat_next, r, True, True, obs_next, act, a_eff_next, grid_feat[0], values,
                      code, code, 0, n_tilings, mask, point_buf, point_buf, gamma, step_size,
                      decay, 0.01)
        return r, True, 0
    tile_q_grid_values(weights, obs_next, inv_widths, periods, wrap_tiles, grid_coords,
                       n_tilings, mask, state_buf, grid_feat, values)
    a, explored = epsilon_greedy(values, epsilon, np.random.random(), np.random.random())
    ints[_A] = a
    _issue(k + 1, h, a, grid, hist, pend_time, pend_torque, ints, flts, delay, jitter,
           delay_samples, delay_trace)
    m, pn = _step_segments((k + 1) * h, h, pend_time, pend_torque, ints[_PEND], current, seg_t,
                        seg_d)
    ints[_M], ints[_PEND] = m, pn
    if delay_aware:
        _effective(mode, seg_t, seg_d, m, h, hist, k + 1, n_frac, f_frac, a_eff_next)
    learning_step(coding, off_policy, weights, index, value, count, slot_of, feat, feat_next,
                  r, False, (off_policy and explored) or k == episode_steps - 1, obs_next,
                  grid_row(grid, a, act), a_eff_next, grid_feat[a], values, code, code, 0,
                  n_tilings, mask, point_buf, point_buf, gamma, step_size, decay, 0.01)
    ints[_K] = k + 1
    return r, False, m


# ------------------------------------------------------------------------------- the run


def run_plant_arm(method: Method | str, engine, *, description: ArmDescription = PAPER_ARM,
                  delay_steps: float = 0.0, jitter: float = 0.0, effective: str = "measured",
                  n_episodes: int = 100, episode_seconds: float = DEFAULT_EPISODE_SECONDS,
                  alpha: float = 0.4, gamma: float = 0.98, epsilon: float = 0.05,
                  h: float = DEFAULT_H, q=None, seed: int = 0,
                  start_states: np.ndarray | None = None,
                  delay_samples: np.ndarray | None = None, aug_m: int | None = None,
                  learn: bool = True, delay_trace: np.ndarray | None = None,
                  goal_protocol: str = "hold", info: dict | None = None,
                  randomize: bool = False,
                  make_engine: Callable[[PlantKnobs], object] | None = None):
    """``runs.arm.run_arm`` on ``engine`` (a ``PlantEngine``, any number of joints, all
    actuated, in the description's joint order) with the description's torque grid, tile
    coding, goal pose and region and start distribution; returns
    ``(episode_returns, mean_command_delay_seconds, q)``.

    ``randomize``: every episode draws ``description.draw_knobs`` (from the run's seed) and
    steps the plant with them: a MuJoCo engine is re-tuned in place (``retune``), any other
    is rebuilt with ``make_engine(knobs)``. ``info`` receives ``steps``, ``episode_steps``,
    ``start_states`` and with ``randomize`` the ``knobs`` drawn (one ``PlantKnobs`` per
    episode).
    """
    meth = Method.parse(method) if isinstance(method, str) else method
    desc = description
    n_fr, f_fr = checked_run_arguments(effective, delay_steps, jitter, n_episodes)
    absorbing = is_absorbing(goal_protocol)
    aug_m = _augment_length(meth, aug_m, delay_steps)  # (no hybrid here)
    samples = delay_sample_array(delay_samples)
    q, grid = _checked_q(desc, engine, q, aug_m)
    steps = int(round(episode_seconds / h))
    rng = np.random.default_rng(seed)
    starts = desc.start_states(n_episodes, rng)  # drawn even when replaced: same seeds
    if start_states is not None:
        starts = np.ascontiguousarray(np.broadcast_to(start_states, starts.shape),
                                      dtype=np.float64)
    _seed(int(rng.integers(2**31)))
    knob_rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,)))
    b, begin_args, step_args = _step_arguments(
        meth, desc, q, grid, aug_m, steps, absorbing, effective, (n_fr + f_fr) * h, float(jitter),
        samples, delay_trace, h, float(gamma), float(alpha) if learn else 0.0,
        float(epsilon) if learn else 0.0)
    returns, lengths = np.zeros(n_episodes), np.zeros(n_episodes, dtype=np.int64)
    drawn: list[PlantKnobs] = []
    nominal = nominal_arrays(engine) if randomize and engine.name == "mujoco" else None
    original = engine.knobs
    stepper = stepper_for(engine)
    for ep in range(n_episodes):
        if randomize:
            knobs = desc.draw_knobs(knob_rng, engine.knobs if nominal is None else None)
            drawn.append(knobs)
            stepper = _randomized_stepper(engine, nominal, knobs, make_engine, stepper)
        returns[ep], lengths[ep] = _run_episode(stepper, starts[ep], steps, b, begin_args,
                                                step_args)
    if nominal is not None:
        retune(engine, nominal, original)
    if info is not None:
        info.update(steps=int(lengths.sum()), episode_steps=lengths, start_states=starts)
        if randomize:
            info["knobs"] = drawn
    return returns, b.flts[_DELAY_SUM] / max(b.flts[_DELAY_COUNT], 1), q


def _step_arguments(meth: Method, desc: ArmDescription, q, grid: np.ndarray, aug_m: int,
                    steps: int, absorbing: bool, effective: str, delay: float, jitter: float,
                    samples: np.ndarray, delay_trace, h: float, gamma: float, alpha: float,
                    eps: float) -> tuple[_StepBuffers, tuple, tuple]:
    """The buffers a run's jitted steps share and the arguments of ``_begin_episode`` and
    ``_after_step`` after the joint state (the same objects every episode)."""
    c = q.coder
    step_size = alpha / c.n_tilings
    decay = gamma * meth.lam
    longest = max(delay + jitter, float(samples.max()) if samples.size else 0.0)
    b = _StepBuffers.allocate(q, grid, trace_capacity(q.n_active, decay, 0.01),
                              int(math.ceil(longest / h)) + 3)
    trace = np.zeros(0) if delay_trace is None else delay_trace
    mode = EFFECTIVE_MEASURED if effective == "measured" else EFFECTIVE_CONSTANT
    n_frac, f_frac = _constant_fraction(mode, delay, h)
    continuous = np.array(desc.continuous, dtype=np.bool_)
    goal_pose = np.array(desc.goal_pose, dtype=np.float64)
    weights = q.weights
    tail = (c.inv_widths, c.periods, c.wrap_tiles, grid, q.grid_coords, c.n_tilings, c.mask)
    begin_args = (continuous, b.ints, b.flts, b.hist, b.pend_time, b.pend_torque, b.current,
                  b.seg_t, b.seg_d, b.obs, b.point_buf, b.state_buf, b.grid_feat, b.values,
                  b.feat, b.a_eff, b.index, b.count, b.slot_of, weights, *tail, eps, h, delay,
                  jitter, samples, trace, mode, n_frac, f_frac, meth.delay_aware, aug_m,
                  b.act)
    step_args = (continuous, goal_pose, desc.goal_angle, desc.goal_velocity, absorbing, steps,
                 b.ints, b.flts, b.hist, b.pend_time, b.pend_torque, b.current, b.seg_t,
                 b.seg_d, b.obs_next, b.point_buf, b.state_buf, b.grid_feat, b.values, b.feat,
                 b.feat_next, b.a_eff_next, b.index, b.value, b.count, b.slot_of, weights,
                 *tail, eps, gamma, step_size, decay, h, delay, jitter, samples,
                 trace, mode, n_frac, f_frac, meth.off_policy, meth.delay_aware, aug_m, b.act)
    return b, begin_args, step_args


def _run_episode(stepper, start: np.ndarray, steps: int, b: _StepBuffers, begin_args: tuple,
                 step_args: tuple) -> tuple[float, int]:
    """One episode from ``start``: the physics on ``stepper``, the learning in the jitted
    ``_begin_episode`` / ``_after_step`` (their arguments after the joint state); returns the
    return and the number of steps."""
    qpos, qvel = stepper.reset(start)
    m = _begin_episode(qpos, qvel, *begin_args)
    total = 0.0
    done = 0
    while done < steps:
        done += 1
        qpos, qvel = stepper.run(b.seg_t, b.seg_d, m)
        r, terminal, m = _after_step(qpos, qvel, *step_args)
        total += r
        if terminal:
            break
    return total, done


def _checked_q(desc: ArmDescription, engine, q, aug_m: int):
    """``q`` (None: the description's coding for ``aug_m``) and its torque grid as a
    contiguous array; ValueError if its dimensions or the engine's joints are not the
    description's."""
    nj = desc.n_joints
    if engine.n_joints != nj or tuple(engine.joint_names) != tuple(desc.joints):
        raise ValueError(f"the engine's joints {list(engine.joint_names)} are not the "
                         f"description's {list(desc.joints)}")
    if q is None:
        q = desc.q_function(aug_m)
    grid = np.ascontiguousarray(q.action_grid)
    if grid.shape[1] != nj or q.state_dims != 2 * nj + nj * aug_m:
        raise ValueError(f"q has {q.state_dims} state and {grid.shape[1]} action dimensions; "
                         f"the description needs {2 * nj + nj * aug_m} and {nj}")
    return q, grid


def _constant_fraction(mode: int, delay: float, h: float) -> tuple[int, float]:
    """τ = n + f of ``delay`` in steps for the ``constant`` effective action (else 0, 0.0)."""
    n_frac, f_frac = 0, 0.0
    if mode == EFFECTIVE_CONSTANT:
        n_frac = int(math.floor(delay / h + 1e-9))
        f_frac = delay / h - n_frac
        f_frac = 0.0 if f_frac < 1e-9 else f_frac
    return n_frac, f_frac


def _randomized_stepper(engine, nominal, knobs: PlantKnobs, make_engine, stepper):
    """The stepper of an episode with ``knobs``: the MuJoCo engine re-tuned in place
    (``nominal`` its arrays: the same ``stepper``), else one of ``make_engine(knobs)``."""
    if nominal is not None:
        retune(engine, nominal, knobs)
        return stepper
    if make_engine is None:
        raise ValueError("randomize on a non-MuJoCo engine needs make_engine")
    return stepper_for(make_engine(knobs))


@dataclass
class _StepBuffers:
    """The arrays the jitted ``_begin_episode`` / ``_after_step`` share from step to step:
    the trace ring, the command history and pending queue, the step's segments, the codings'
    scratch and the loop's integer / float state (``ints``, ``flts`` slots)."""

    index: np.ndarray
    value: np.ndarray
    count: np.ndarray
    slot_of: np.ndarray
    hist: np.ndarray
    pend_time: np.ndarray
    pend_torque: np.ndarray
    seg_t: np.ndarray
    seg_d: np.ndarray
    current: np.ndarray
    obs: np.ndarray
    obs_next: np.ndarray
    point_buf: np.ndarray
    state_buf: np.ndarray
    grid_feat: np.ndarray
    values: np.ndarray
    feat: np.ndarray
    feat_next: np.ndarray
    a_eff: np.ndarray
    a_eff_next: np.ndarray
    act: np.ndarray
    ints: np.ndarray
    flts: np.ndarray

    @classmethod
    def allocate(cls, q, grid: np.ndarray, cap: int, n_hold: int) -> _StepBuffers:
        """For ``q`` with ``grid``, a trace ring of ``cap`` and ``n_hold`` commands in
        flight."""
        nj, dims, n_tilings = grid.shape[1], q.state_dims, q.coder.n_tilings
        return cls(
            index=np.full(cap, -1, dtype=np.int64), value=np.zeros(cap),
            count=np.zeros(2, dtype=np.int64),
            slot_of=np.full(q.weights.shape[0], -1, dtype=np.int32),
            hist=np.zeros((n_hold + 2, nj)), pend_time=np.zeros(n_hold + 2),
            pend_torque=np.zeros((n_hold + 2, nj)), seg_t=np.zeros((n_hold + 4, nj)),
            seg_d=np.zeros(n_hold + 4), current=np.zeros(nj),
            obs=np.zeros(dims), obs_next=np.zeros(dims),
            point_buf=np.zeros(dims + nj), state_buf=np.zeros(dims),
            grid_feat=np.zeros((grid.shape[0], n_tilings), dtype=np.int64),
            values=np.zeros(grid.shape[0]),
            feat=np.zeros(n_tilings, dtype=np.int64),
            feat_next=np.zeros(n_tilings, dtype=np.int64),
            a_eff=np.zeros(nj), a_eff_next=np.zeros(nj),
            act=np.zeros(nj),  # a grid row, writable
            ints=np.zeros(4, dtype=np.int64), flts=np.zeros(2))
