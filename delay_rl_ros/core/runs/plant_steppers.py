"""The plant side of ``plant_arm``'s runs: stepping a ``PlantEngine``'s constant-command
segments (MuJoCo through ``mj_step`` on its own ``MjData``, any other engine through
``advance``) and re-tuning a compiled MuJoCo model to an episode's knobs in place.

Apart from ``plant_arm`` because it is the physics alone: no learning, no numba.
"""

from __future__ import annotations

import math

import numpy as np

from delay_rl_ros.core.arm.arm_description import ArmDescription
from delay_rl_ros.core.plants.knobs import PlantKnobs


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
    return make_engine(plant, model, tuple(joints), knobs, params,
                       hold=description.hold if plant == "mujoco" else None)


def stepper_for(engine):
    """The fastest way to step ``engine``'s segments."""
    return _MujocoStepper(engine) if engine.name == "mujoco" else _EngineStepper(engine)
