"""Plant engines: what integrates the arm between commands, behind one small interface.

* ``analytic`` (``AnalyticEngine``): the paper's two-link arm, today's numba integrator, the
  exact reference and the default.
* ``mujoco`` (``MujocoEngine``): any MJCF or URDF model (``model``) with the joints to actuate
  (``joints``), stepped by MuJoCo; ``mujoco`` is imported only when this engine is made.

Both take the reality knobs (``PlantKnobs``) and keep the same contract (``PlantEngine``), so the
sim node's event-driven plant, an offline environment or a domain-randomized trainer can step
either: ``engine.step(x, torque, h, motor)`` is one control period, ``advance_segments`` one
under a fractional delay (the torque switching inside it). The shipped models are in
``models_dir()`` (``share/delay_rl_ros/models`` when installed).
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np

from delay_rl_ros.core.envs.two_link_arm import DEFAULT_MAX_SUBSTEP, ArmParameters
from delay_rl_ros.core.plants.analytic import AnalyticEngine
from delay_rl_ros.core.plants.knobs import (
    REAL_ARM,
    REAL_ARM_SENSORS,
    VELOCITY_OUTPUTS,
    PlantKnobs,
    SensorKnobs,
    SensorModel,
)
from delay_rl_ros.core.plants.segments import advance_segments

PLANTS = ("analytic", "mujoco")
PAPER_ARM_MODEL = "two_link_arm.xml"
"""MJCF of the paper's horizontal arm (the same numbers as ``ArmParameters``)."""
VERTICAL_ARM_MODEL = "vertical_two_link_arm.xml"
"""MJCF of a two-link arm in the vertical plane with gravity; goal: swing up and hold."""


class PlantEngine(Protocol):
    """What every engine offers. State ``x`` = [positions, velocities] of its state joints
    (continuous joints' angles in [−π, π)); ``motor`` = applied torque per actuated joint."""

    name: str
    joint_names: tuple[str, ...]
    n_joints: int
    torque_limits: np.ndarray
    continuous: np.ndarray

    def clamp(self, torque: np.ndarray) -> np.ndarray: ...

    def advance(self, x: np.ndarray, motor: np.ndarray, torque: np.ndarray, duration: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...

    def step(self, x: np.ndarray, torque: np.ndarray, h: float,
             motor: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]: ...


def models_dir() -> Path:
    """``share/delay_rl_ros/models`` when installed with colcon, else the source tree's."""
    try:
        from ament_index_python.packages import get_package_share_directory

        installed = Path(get_package_share_directory("delay_rl_ros")) / "models"
        if installed.is_dir():
            return installed
    except Exception:  # noqa: BLE001 - not in an ament index: use the source tree
        pass
    return Path(__file__).resolve().parents[3] / "models"


def resolve_model(model: str | Path) -> Path:
    """A model file: the path itself if it exists, else a shipped model of that name."""
    path = Path(model)
    if path.is_file():
        return path
    shipped = models_dir() / path.name
    if path.name == str(model) and shipped.is_file():
        return shipped
    raise ValueError(f"parameter 'model': no file {str(model)!r} (shipped models: "
                     f"{', '.join(sorted(p.name for p in models_dir().glob('*.xml')))})")


def make_engine(plant: str = "analytic", model: str = "", joints: tuple[str, ...] = (),
                knobs: PlantKnobs | None = None, params: ArmParameters | None = None,
                max_substep: float = DEFAULT_MAX_SUBSTEP, hold=None) -> PlantEngine:
    """The engine ``plant`` with the reality ``knobs``: ``analytic`` takes ``params`` (the
    paper's arm by default) and no model; ``mujoco`` takes ``model`` (default: the paper's
    arm's MJCF), ``joints`` (default: all of the model's but the held ones) and ``hold``
    (``plants.hold.HoldSpec``: joints held at a pose by the plant's PD servos)."""
    if plant == "analytic":
        if hold is not None:
            raise ValueError("hold is for plant 'mujoco'; the analytic plant is the paper's "
                             "two-joint arm, both learned")
        if model or joints:
            raise ValueError("parameters 'model' and 'joints' are for plant 'mujoco'; plant "
                             "'analytic' is the paper's arm (set its numbers with arm.*)")
        return AnalyticEngine(params, knobs, max_substep)
    if plant == "mujoco":
        from delay_rl_ros.core.plants.mujoco_engine import MujocoEngine

        return MujocoEngine(resolve_model(model or PAPER_ARM_MODEL), joints, knobs, max_substep,
                            hold)
    raise ValueError(f"parameter 'plant' must be one of {', '.join(PLANTS)}, got {plant!r}")


__all__ = [
    "PAPER_ARM_MODEL",
    "PLANTS",
    "REAL_ARM",
    "REAL_ARM_SENSORS",
    "VELOCITY_OUTPUTS",
    "VERTICAL_ARM_MODEL",
    "AnalyticEngine",
    "advance_segments",
    "PlantEngine",
    "PlantKnobs",
    "SensorKnobs",
    "SensorModel",
    "make_engine",
    "models_dir",
    "resolve_model",
]
