"""A plant that is not our own model, for testing the delay identification: MuJoCo's two-link arm.

The arm of eq. (13) with the paper's parameters (``core.envs.two_link_arm.ArmParameters``) as an
MJCF model — two hinges about z, inertials at c1/c2, viscous damping b1/b2, no gravity — stepped
by MuJoCo's own RK4, with what a real drive and encoder add and our model does not have:

* a command-path latency: a command sent at ``t`` reaches the drive at ``t + latency``;
* a first-order motor lag ``τ_m`` between the drive's set-point and the joint torque;
* Coulomb friction (MuJoCo's ``frictionloss``: dry friction with stiction);
* joint states at ``rate`` Hz: Gaussian noise on position and velocity, then encoder
  quantization to ``2π / 2^bits``; velocity optional (NaN, as ``joint_state_broadcaster``
  reports a joint without a velocity interface), effort = the measured joint torque (+ noise).

Used by ``bench/identify.py`` and ``test/test_delay_identification.py``; imports ``mujoco``
only when a plant is built (it is a test/bench dependency, not one of the product).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from delay_rl_ros.core.envs.two_link_arm import TORQUE_LIMITS, ArmParameters

PHYSICS_STEP = 0.00025
"""MuJoCo's time step (s): 8 steps per 500 Hz state; the latency is applied at this grain."""


@dataclass(frozen=True)
class SensorModel:
    """What the joint states carry (SI units); ``bits`` 0 = no quantization."""

    rate: float = 500.0
    position_noise: float = 0.0
    bits: int = 0
    velocity: bool = True
    velocity_noise: float = 0.0
    effort: bool = False
    effort_noise: float = 0.0


def arm_mjcf(arm: ArmParameters, friction: float = 0.0) -> str:
    """MJCF of the arm: hinges about z, inertial frames at c1 and c2, no gravity."""
    lim1, lim2 = TORQUE_LIMITS
    return f"""
<mujoco model="two_link_arm">
  <option timestep="{PHYSICS_STEP}" integrator="RK4" gravity="0 0 0"/>
  <worldbody>
    <body name="link1">
      <joint name="joint1" type="hinge" axis="0 0 1" damping="{arm.b1}"
             frictionloss="{friction}"/>
      <inertial pos="{arm.c1} 0 0" mass="{arm.m1}" diaginertia="{arm.I1} {arm.I1} {arm.I1}"/>
      <body name="link2" pos="{arm.l1} 0 0">
        <joint name="joint2" type="hinge" axis="0 0 1" damping="{arm.b2}"
               frictionloss="{friction}"/>
        <inertial pos="{arm.c2} 0 0" mass="{arm.m2}" diaginertia="{arm.I2} {arm.I2} {arm.I2}"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="joint1" ctrlrange="-{lim1} {lim1}" ctrllimited="true"/>
    <motor joint="joint2" ctrlrange="-{lim2} {lim2}" ctrllimited="true"/>
  </actuator>
</mujoco>"""


class MujocoArm:
    """The arm behind a drive with latency and lag, read by a noisy quantizing encoder.

    ``send(t, torque)`` queues a command (applied at ``t + latency``); ``run_to(t)`` steps the
    physics and returns the joint states sampled on the way as ``(t, position[2], velocity[2],
    effort[2])``; ``applied`` lists ``(send time, instant the drive applied it)``.
    """

    def __init__(self, latency: float, sensors: SensorModel | None = None,
                 motor_lag: float = 0.0, friction: float = 0.0,
                 arm: ArmParameters | None = None, start=(0.3, -0.2, 0.0, 0.0),
                 seed: int = 0) -> None:
        import mujoco

        self._mj = mujoco
        self.model = mujoco.MjModel.from_xml_string(arm_mjcf(arm or ArmParameters(), friction))
        self.data = mujoco.MjData(self.model)
        self.data.qpos[:] = start[:2]
        self.data.qvel[:] = start[2:]
        self.latency = float(latency)
        self.sensors = sensors or SensorModel()
        self.motor_lag = float(motor_lag)
        self._rng = np.random.default_rng(seed)
        self._queue: list[tuple[float, float, np.ndarray]] = []  # (apply at, sent, torque)
        self._setpoint = np.zeros(2)
        self._torque = np.zeros(2)
        self._step = 0
        self._period_steps = max(1, int(round(1.0 / (self.sensors.rate * PHYSICS_STEP))))
        self.applied: list[tuple[float, float]] = []

    @property
    def time(self) -> float:
        return self._step * PHYSICS_STEP

    def send(self, t: float, torque) -> None:
        self._queue.append((t + self.latency, t, np.asarray(torque, dtype=np.float64).copy()))

    def run_to(self, t_end: float) -> list[tuple[float, np.ndarray, np.ndarray, np.ndarray]]:
        states = []
        lag = 1.0 - math.exp(-PHYSICS_STEP / self.motor_lag) if self.motor_lag > 0 else 1.0
        while self.time < t_end - 1e-12:
            now = self.time
            while self._queue and self._queue[0][0] <= now + 1e-12:
                _, sent, torque = self._queue.pop(0)
                self._setpoint = torque
                self.applied.append((sent, now))
            self._torque += lag * (self._setpoint - self._torque)
            self.data.ctrl[:] = self._torque
            self._mj.mj_step(self.model, self.data)
            self._step += 1
            if self._step % self._period_steps == 0:
                states.append(self._read())
        return states

    def _read(self) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        s, rng = self.sensors, self._rng
        q = self.data.qpos.copy()
        if s.position_noise > 0:
            q += rng.normal(0.0, s.position_noise, 2)
        if s.bits:
            lsb = 2 * math.pi / 2**s.bits
            q = np.round(q / lsb) * lsb
        v = np.full(2, math.nan)
        if s.velocity:
            v = self.data.qvel.copy() + (rng.normal(0.0, s.velocity_noise, 2)
                                         if s.velocity_noise > 0 else 0.0)
        u = np.full(2, math.nan)
        if s.effort:
            u = self._torque.copy() + (rng.normal(0.0, s.effort_noise, 2)
                                       if s.effort_noise > 0 else 0.0)
        return self.time, q, v, u


__all__ = ["PHYSICS_STEP", "MujocoArm", "SensorModel", "arm_mjcf"]
