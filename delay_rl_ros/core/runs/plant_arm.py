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
    _draw_delay,
    _effective,
    _step_segments,
    checked_run_arguments,
    delay_sample_array,
    grid_row,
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


# ------------------------------------------------------------------------------- the physics


def retune(engine, nominal: dict[str, np.ndarray], knobs: PlantKnobs) -> None:
    """Set a compiled MuJoCo engine's model to ``knobs`` in place, from its ``nominal``
    arrays (``nominal_arrays``): what ``MujocoEngine(knobs=...)`` compiles, without the
    ~6 ms compile per episode. Motor lag needs the engine compiled with a lag (filter
    actuators); its time constant is set here."""
    m = engine.model
    m.body_mass[1:] = nominal["body_mass"][1:] * knobs.mass_scale
    m.body_inertia[1:] = nominal["body_inertia"][1:] * knobs.mass_scale
    m.dof_damping[:] = nominal["dof_damping"] * knobs.damping_scale
    dofs = m.jnt_dofadr[engine._jnt]
    m.dof_frictionloss[:] = nominal["dof_frictionloss"]
    m.dof_frictionloss[dofs] += knobs.coulomb_friction
    m.dof_armature[:] = nominal["dof_armature"]
    m.dof_armature[dofs] += knobs.armature
    if m.na:
        if not knobs.motor_lag > 0:
            raise ValueError("a MuJoCo engine compiled with motor lag needs a lag > 0 "
                             "(randomize.motor_lag must have low > 0)")
        m.actuator_dynprm[:, 0] = knobs.motor_lag
    elif knobs.motor_lag > 0:
        raise ValueError("motor_lag on a MuJoCo engine compiled without lag")
    engine.knobs = knobs


def nominal_arrays(engine) -> dict[str, np.ndarray]:
    """Copies of the model arrays ``retune`` scales (of an engine with neutral knobs)."""
    m = engine.model
    return {name: getattr(m, name).copy() for name in
            ("body_mass", "body_inertia", "dof_damping", "dof_frictionloss", "dof_armature")}


class _MujocoStepper:
    """Segments on a MuJoCo engine, the state kept in its ``MjData`` (no copies)."""

    def __init__(self, engine) -> None:
        import mujoco

        self.mj_step = mujoco.mj_step
        self.engine, self.model, self.data = engine, engine.model, engine.data
        self.max_substep = engine.max_substep
        # the learner's joints are the actuated ones; the model's others (a target, passive
        # joints) start each episode where the model puts them (qpos0, at rest)
        self.qi, self.vi = engine.qpos_index, engine.qvel_index
        self.ctrl = self.data.ctrl[:engine.n_joints]  # the learner's motors (then held ones)
        self.hold = getattr(engine, "hold", None) is not None
        self.all_actuated = (engine.n_joints == engine.nq  # in the model's order: no copies
                             and np.array_equal(self.qi, np.arange(engine.nq))
                             and np.array_equal(self.vi, np.arange(engine.nq)))

    def _state(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.data
        if self.all_actuated:
            return d.qpos, d.qvel
        return d.qpos[self.qi], d.qvel[self.vi]

    def reset(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d, nj = self.data, self.engine.n_joints
        if self.all_actuated:
            d.qpos[:] = x[:nj]
            d.qvel[:] = x[nj:]
        else:
            d.qpos[:] = self.model.qpos0
            d.qvel[:] = 0.0
            d.qpos[self.qi] = x[:nj]
            d.qvel[self.vi] = x[nj:]
        d.ctrl[:] = 0.0
        if self.hold:
            self.engine.hold_reset()
        if self.model.na:
            d.act[:] = 0.0
        return self._state()

    def run(self, seg_t: np.ndarray, seg_d: np.ndarray, m: int) -> tuple[np.ndarray,
                                                                        np.ndarray]:
        model, d, step, sub = self.model, self.data, self.mj_step, self.max_substep
        lim = self.engine.torque_limits
        for i in range(m):
            dur = seg_d[i]
            n = max(1, math.ceil(dur / sub - 1e-9))
            model.opt.timestep = dur / n
            np.clip(seg_t[i], -lim, lim, out=self.ctrl)
            if self.hold:
                self.engine.hold_step()
            step(model, d, nstep=n)
        return self._state()


class _EngineStepper:
    """Segments on any ``PlantEngine`` through ``advance`` (the analytic arm with knobs)."""

    def __init__(self, engine) -> None:
        self.engine = engine
        self.nq = engine.n_joints
        self.x = np.zeros(2 * self.nq)
        self.motor = np.zeros(self.nq)

    def reset(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.x = np.array(x, dtype=np.float64)
        self.motor = np.zeros(self.nq)
        return self.x[:self.nq], self.x[self.nq:]

    def run(self, seg_t: np.ndarray, seg_d: np.ndarray, m: int) -> tuple[np.ndarray,
                                                                        np.ndarray]:
        x, motor = self.x, self.motor
        for i in range(m):
            x, motor, _ = self.engine.advance(x, motor, seg_t[i], float(seg_d[i]))
        self.x, self.motor = x, motor
        return x[:self.nq], x[self.nq:]


def plant_engine(plant: str, model: str, description: ArmDescription,
                 randomize: bool = False, joints: tuple[str, ...] = (), params=None):
    """The engine a run on ``plant`` steps: with ``randomize`` on MuJoCo and a motor-lag range
    in the description, compiled with the lag filter (``retune`` sets its time constant per
    episode). ``params``: the analytic arm's numbers."""
    from delay_rl_ros.core.plants import make_engine

    lag = randomize and plant == "mujoco" and description.randomize.get(
        "motor_lag", (0.0, 0.0))[1] > 0
    knobs = PlantKnobs(motor_lag=description.randomize["motor_lag"][0]) if lag else None
    return make_engine(plant, model, tuple(joints), knobs, params)


def stepper_for(engine):
    """The fastest way to step ``engine``'s segments."""
    return _MujocoStepper(engine) if engine.name == "mujoco" else _EngineStepper(engine)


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
    nj = desc.n_joints
    if engine.n_joints != nj or tuple(engine.joint_names) != tuple(desc.joints):
        raise ValueError(f"the engine's joints {list(engine.joint_names)} are not the "
                         f"description's {list(desc.joints)}")
    n_fr, f_fr = checked_run_arguments(effective, delay_steps, jitter, n_episodes)
    absorbing = is_absorbing(goal_protocol)
    if aug_m is None or not meth.augmented:
        aug_m = int(math.ceil(delay_steps - 1e-12)) if meth.augmented else 0
    samples = delay_sample_array(delay_samples)
    if q is None:
        q = desc.q_function(aug_m)
    c = q.coder
    grid = np.ascontiguousarray(q.action_grid)
    if grid.shape[1] != nj or q.state_dims != 2 * nj + nj * aug_m:
        raise ValueError(f"q has {q.state_dims} state and {grid.shape[1]} action dimensions; "
                         f"the description needs {2 * nj + nj * aug_m} and {nj}")
    steps = int(round(episode_seconds / h))
    rng = np.random.default_rng(seed)
    starts = desc.start_states(n_episodes, rng)
    if start_states is not None:
        starts = np.ascontiguousarray(np.broadcast_to(start_states, (n_episodes, 2 * nj)),
                                      dtype=np.float64)
    _seed(int(rng.integers(2**31)))
    knob_rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,)))

    alpha_run = float(alpha) if learn else 0.0
    eps = float(epsilon) if learn else 0.0
    step_size = alpha_run / c.n_tilings
    decay = float(gamma) * meth.lam
    cap = trace_capacity(q.n_active, decay, 0.01)
    index = np.full(cap, -1, dtype=np.int64)
    value = np.zeros(cap)
    count = np.zeros(2, dtype=np.int64)
    slot_of = np.full(q.weights.shape[0], -1, dtype=np.int32)
    delay = (n_fr + f_fr) * h
    longest = max(delay + jitter, float(samples.max()) if samples.size else 0.0)
    n_hold = int(math.ceil(longest / h)) + 3
    hist = np.zeros((n_hold + 2, nj))
    pend_time = np.zeros(n_hold + 2)
    pend_torque = np.zeros((n_hold + 2, nj))
    seg_t = np.zeros((n_hold + 4, nj))
    seg_d = np.zeros(n_hold + 4)
    current = np.zeros(nj)
    dims = q.state_dims
    obs, obs_next = np.zeros(dims), np.zeros(dims)
    point_buf, state_buf = np.zeros(dims + nj), np.zeros(dims)
    grid_feat = np.zeros((grid.shape[0], c.n_tilings), dtype=np.int64)
    values = np.zeros(grid.shape[0])
    feat = np.zeros(c.n_tilings, dtype=np.int64)
    feat_next = np.zeros(c.n_tilings, dtype=np.int64)
    a_eff, a_eff_next = np.zeros(nj), np.zeros(nj)
    act = np.zeros(nj)  # a grid row, writable
    ints = np.zeros(4, dtype=np.int64)
    flts = np.zeros(2)
    trace = np.zeros(0) if delay_trace is None else delay_trace
    mode = EFFECTIVE_MEASURED if effective == "measured" else EFFECTIVE_CONSTANT
    n_frac, f_frac = 0, 0.0
    if mode == EFFECTIVE_CONSTANT:
        n_frac = int(math.floor(delay / h + 1e-9))
        f_frac = delay / h - n_frac
        f_frac = 0.0 if f_frac < 1e-9 else f_frac
    continuous = np.array(desc.continuous, dtype=np.bool_)
    goal_pose = np.array(desc.goal_pose, dtype=np.float64)
    weights = q.weights
    returns = np.zeros(n_episodes)
    lengths = np.zeros(n_episodes, dtype=np.int64)
    drawn: list[PlantKnobs] = []
    nominal = nominal_arrays(engine) if randomize and engine.name == "mujoco" else None
    original = engine.knobs
    stepper = stepper_for(engine)
    tail = (c.inv_widths, c.periods, c.wrap_tiles, grid, q.grid_coords, c.n_tilings, c.mask)

    for ep in range(n_episodes):
        if randomize:
            knobs = desc.draw_knobs(knob_rng, engine.knobs if nominal is None else None)
            drawn.append(knobs)
            if nominal is not None:
                retune(engine, nominal, knobs)
            else:
                if make_engine is None:
                    raise ValueError("randomize on a non-MuJoCo engine needs make_engine")
                stepper = stepper_for(make_engine(knobs))
        qpos, qvel = stepper.reset(starts[ep])
        m = _begin_episode(qpos, qvel, continuous, ints, flts, hist, pend_time, pend_torque,
                           current, seg_t, seg_d, obs, point_buf, state_buf, grid_feat, values,
                           feat, a_eff, index, count, slot_of, weights, *tail, eps, h, delay,
                           float(jitter), samples, trace, mode, n_frac, f_frac,
                           meth.delay_aware, aug_m, act)
        total = 0.0
        done = 0
        while done < steps:
            done += 1
            qpos, qvel = stepper.run(seg_t, seg_d, m)
            r, terminal, m = _after_step(
                qpos, qvel, continuous, goal_pose, desc.goal_angle, desc.goal_velocity,
                absorbing, steps, ints, flts, hist, pend_time, pend_torque, current, seg_t,
                seg_d, obs_next, point_buf, state_buf, grid_feat, values, feat, feat_next,
                a_eff_next, index, value, count, slot_of, weights, *tail, eps, float(gamma),
                step_size, decay, h, delay, float(jitter), samples, trace, mode, n_frac,
                f_frac, meth.off_policy, meth.delay_aware, aug_m, act)
            total += r
            if terminal:
                break
        lengths[ep] = done
        returns[ep] = total
    if nominal is not None:
        retune(engine, nominal, original)
    if info is not None:
        info["steps"] = int(lengths.sum())
        info["episode_steps"] = lengths
        info["start_states"] = starts
        if randomize:
            info["knobs"] = drawn
    return returns, flts[_DELAY_SUM] / max(flts[_DELAY_COUNT], 1), q
