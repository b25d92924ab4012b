"""Reality knobs: how "the real arm" differs from its model, for both plant engines.

``PlantKnobs`` change the physics (payload, damping, Coulomb friction, rotor armature, motor
lag); ``SensorKnobs`` change what the encoders report (noise, quantization, wrapped or
accumulated angles, missing velocities). All are off by default: the nominal model, exactly.
Domain randomization draws ``PlantKnobs`` (``PlantKnobs.replace``) and builds an engine per draw.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from delay_rl_ros.core.validation import finite_number

FRICTION_VELOCITY = 0.05  # [rad/s]
"""The analytic plant's Coulomb friction is ``−f·tanh(φ̇/FRICTION_VELOCITY)``: a smooth sign that
RK4 with 10 ms sub-steps integrates stably for f up to ~0.3 N·m on the paper's arm (stiffness
f/FRICTION_VELOCITY over the smallest inertia). MuJoCo's ``frictionloss`` is its own soft
constraint instead, so the two engines agree in kind, not to the digit, under friction."""

VELOCITY_OUTPUTS = ("measured", "none", "nan_filled")
"""What ``joint_states.velocity`` carries: the (noisy) velocities, an empty array, or NaN per
joint (``joint_state_broadcaster`` without a velocity interface)."""


@dataclass(frozen=True)
class PlantKnobs:
    """Physics of the real arm relative to the model (all neutral by default).

    ``mass_scale`` multiplies every link's mass and inertia (a payload spread over the arm);
    ``damping_scale`` every joint's viscous damping; ``coulomb_friction`` [N·m] and
    ``armature`` [kg·m², rotor inertia reflected at the joint] are added at every actuated joint;
    ``motor_lag`` [s] is the time constant of a first-order lag from commanded to applied
    torque (0: the torque switches at once).
    """

    mass_scale: float = 1.0
    damping_scale: float = 1.0
    coulomb_friction: float = 0.0
    armature: float = 0.0
    motor_lag: float = 0.0

    def __post_init__(self) -> None:
        if finite_number("mass_scale", self.mass_scale) <= 0.0:
            raise ValueError(f"parameter 'mass_scale' must be > 0, got {self.mass_scale!r}")
        for name in ("damping_scale", "coulomb_friction", "armature", "motor_lag"):
            if finite_number(name, getattr(self, name)) < 0.0:
                raise ValueError(f"parameter '{name}' must be >= 0, got {getattr(self, name)!r}")

    @property
    def changes_dynamics(self) -> bool:
        """Friction, armature or lag: terms the paper's eq. (13) does not have."""
        return self.coulomb_friction > 0 or self.armature > 0 or self.motor_lag > 0

    def replace(self, **changes: float) -> PlantKnobs:
        """A copy with some knobs changed (validated)."""
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class SensorKnobs:
    """What the encoders report (all off by default: the true state, wrapped).

    ``position_noise`` [rad] and ``velocity_noise`` [rad/s]: standard deviations of Gaussian
    noise; ``encoder_bits``: positions quantized to 2π/2^bits (0 = not quantized; 12 bits =
    1.53 mrad); ``velocity_output``: one of ``VELOCITY_OUTPUTS``; ``unwrapped``: continuous
    joints report the accumulated angle (as ``joint_state_broadcaster`` does) instead of one in
    [−π, π).
    """

    position_noise: float = 0.0
    velocity_noise: float = 0.0
    encoder_bits: int = 0
    velocity_output: str = "measured"
    unwrapped: bool = False

    def __post_init__(self) -> None:
        for name in ("position_noise", "velocity_noise"):
            if finite_number(name, getattr(self, name)) < 0.0:
                raise ValueError(f"parameter '{name}' must be >= 0, got {getattr(self, name)!r}")
        bits = self.encoder_bits
        if isinstance(bits, bool) or not isinstance(bits, int) or not 0 <= bits <= 32:
            raise ValueError(f"parameter 'encoder_bits' must be an integer in [0, 32] "
                             f"(0 = not quantized), got {bits!r}")
        if self.velocity_output not in VELOCITY_OUTPUTS:
            raise ValueError(f"parameter 'velocity_output' must be one of "
                             f"{', '.join(VELOCITY_OUTPUTS)}, got {self.velocity_output!r}")
        if not isinstance(self.unwrapped, bool):
            raise ValueError(f"parameter 'unwrapped_positions' must be a bool, "
                             f"got {self.unwrapped!r}")

    @property
    def resolution(self) -> float:
        """One encoder count in rad (0: not quantized)."""
        return 2.0 * math.pi / 2**self.encoder_bits if self.encoder_bits else 0.0


REAL_ARM = PlantKnobs(mass_scale=1.2, damping_scale=1.5, coulomb_friction=0.05, armature=0.01,
                      motor_lag=0.008)
"""A plausible "real arm" for the paper's arm (a 20 % payload, 1.5× damping, 0.05 N·m of
friction, 0.01 kg·m² of rotor, an 8 ms motor): the benchmarks' knob rows, the fine-tuning
study and the sim-to-real study (``experiments/sim_to_real.py``). Inside the default
randomization ranges; plausible for a small arm, not measured on one."""
REAL_ARM_SENSORS = SensorKnobs(position_noise=0.001, velocity_noise=0.02, encoder_bits=12)
"""Its encoders: 1 mrad and 0.02 rad/s of Gaussian noise, positions in 12-bit counts
(1.53 mrad), as the identification tests use."""


def describe_knobs(plant: PlantKnobs, sensors: SensorKnobs) -> str:
    """The knobs that differ from the nominal model, as ``name=value`` (``nominal``: none)."""
    changed = [f"{f.name}={getattr(k, f.name)}" for k, default in
               ((plant, PlantKnobs()), (sensors, SensorKnobs()))
               for f in dataclasses.fields(k) if getattr(k, f.name) != getattr(default, f.name)]
    return ", ".join(changed) or "nominal"


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class SensorModel:
    """The encoders: true accumulated positions and velocities in, reported values out."""

    def __init__(self, knobs: SensorKnobs, rng: np.random.Generator,
                 continuous: np.ndarray | None = None) -> None:
        self.knobs = knobs
        self.rng = rng
        self.continuous = continuous
        """Joints wrapped when ``unwrapped`` is off (None: all)."""

    def measure(self, wrapped: np.ndarray, accumulated: np.ndarray, velocities: np.ndarray
                ) -> tuple[list[float], list[float]]:
        """``(position, velocity)`` lists for ``joint_states`` from the true state: the angles
        both wrapped (continuous joints in [−π, π)) and accumulated. Noise is added, then the
        noisy accumulated angle is quantized (as an encoder counts) and wrapped again unless
        ``unwrapped``. With neither quantization nor unwrapping the wrapped angles are used as
        they are (plus noise), so the nominal sim publishes exactly the plant's state."""
        k = self.knobs
        base = accumulated if (k.unwrapped or k.encoder_bits) else wrapped
        q = np.array(base, dtype=np.float64)
        n = q.size
        if k.position_noise > 0:
            q = q + self.rng.normal(0.0, k.position_noise, n)
        if k.encoder_bits:
            q = np.round(q / k.resolution) * k.resolution
            if not k.unwrapped:
                wrapped_q = _wrap(q)
                q = (wrapped_q if self.continuous is None
                     else np.where(self.continuous, wrapped_q, q))
        if k.velocity_output == "none":
            return q.tolist(), []
        if k.velocity_output == "nan_filled":
            return q.tolist(), [math.nan] * n
        v = np.array(velocities, dtype=np.float64)
        if k.velocity_noise > 0:
            v = v + self.rng.normal(0.0, k.velocity_noise, n)
        return q.tolist(), v.tolist()
