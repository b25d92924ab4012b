"""The live learner's parameters, once: one typed, validated set (``LearnerParameters``).

``learner_node`` declares them (``LEARNER_PARAMETERS``, derived from the fields below: name →
(default, description[, (low, high)])), the command lines and ``--params-file`` YAML files set
them (``core.live.parameter_files``), ``build_learner`` builds from them and
checkpoints record them (``as_dict``). Every check is here, in ``LearnerParameters``: a bad
value is one ``ValueError`` line naming the parameter, whoever gave it.

About the arm — joints, torque grid, position ranges, tiles, goal pose and region — the
parameters defer to one ``ArmDescription`` (``arm()``): the paper's arm shape made from
``joint_names``, ``torque_limits``, ``torque_steps``, ``goal_*`` and ``state_widths``, or, with
``arm_description`` set, the one that file gives (a YAML ``arm_description:`` section, a MuJoCo
model, or a checkpoint's record of the arm it was trained on). The learner's tiles, grid and
goal test are that description's, whatever the number of joints.

Long because most of it is the field table: one field per parameter with its description,
which the node shows (``ros2 param describe``); reading files and command lines is
``core.live.parameter_files``.
"""

from __future__ import annotations

import math
from collections.abc import KeysView, Sequence
from dataclasses import MISSING, Field, dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from delay_rl_ros.core.envs.two_link_arm import (
    DEFAULT_EPISODE_SECONDS,
    GOAL_ANGLE,
    GOAL_VELOCITY,
    TORQUE_LIMITS,
    TORQUE_STEPS,
    ArmParameters,
)
from delay_rl_ros.core.identification.delay_identification import IdentifierConfig
from delay_rl_ros.core.live.learner_loop import LoopConfig
from delay_rl_ros.core.live.live_learner import DELAY_SOURCES, LearnerConfig
from delay_rl_ros.core.validation import FLOAT_LIST, STRING_LIST

if TYPE_CHECKING:
    from delay_rl_ros.core.arm.arm_description import ArmDescription

# The numbers are defined once: the arm's in core/envs/two_link_arm.py, the learner's timing in
# LearnerConfig, the loop's in LoopConfig; the fields below only name them as parameters.
_CONFIG, _IDENT, _LOOP = LearnerConfig, IdentifierConfig, LoopConfig
ARM_FIELDS = ("l1", "m1", "m2", "I1", "I2", "c1", "c2", "b1", "b2")
ARM_FIELDS_DEFAULT = tuple(float(getattr(ArmParameters(), f)) for f in ARM_FIELDS)
#: the parameters an ``arm_description`` supplies (a set value must agree with it)
ARM_PARAMETERS = ("joint_names", "torque_limits", "torque_steps", "goal_angle", "goal_velocity",
                  "goal_pose")
STATE_WIDTH_NAMES = ("pi", "paper")


def _p(default: Any, doc: str, bounds: tuple[float, float] | None = None) -> Any:
    """A parameter's field: ``default`` as the node declares it (a list, or an empty typed
    list), its description and its bounds (the descriptor's range, checked offline too)."""
    meta = {"doc": doc, "declared": default, "bounds": bounds}
    if isinstance(default, list):
        return field(default=tuple(default), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class LearnerParameters:
    """Every learner_node parameter, typed (lists as tuples) and validated on construction."""

    algorithm: str = _p("dSARSA(0.92)", "paper name: dSARSA(λ), SARSA(λ), dQ(λ), dQ(0), Q(λ), "
                                        "SARSA(λ)+aug, dSARSA(λ)+hyb (the hybrid), "
                                        "dSARSA(λ)+hyb-prev (the hybrid coding (s, a_{k−1}))")
    alpha: float = _p(0.4, "learning rate α (per tiling: α/16)", (0.0, 1e3))
    gamma: float = _p(0.98, "discount γ", (0.0, 1.0))
    epsilon: float = _p(0.05, "ε of the ε-greedy policy", (0.0, 1.0))
    seed: int = _p(-1, "agent RNG seed; -1 = random", (-1, 2**31 - 1))
    control_period: float = _p(_CONFIG.h, "h: the learner's control period (s); joint_states "
                                          "may come faster (it acts on the first state at or "
                                          "after each instant)", (1e-4, 10.0))
    delay_source: str = _p(_CONFIG.delay_source, "echo | estimate (no echo: receipt−stamp+"
                                                  "compute+actuation_latency) | fixed | "
                                                  "identify (no echo: from the kink each torque "
                                                  "change leaves in the joint positions)")
    fixed_delay_steps: float = _p(_CONFIG.fixed_delay_steps,
                                  "τ used when delay_source is fixed (and by the hybrid's "
                                  "scores until a delay is estimated)", (0.0, 100.0))
    actuation_latency: float = _p(_CONFIG.actuation_latency,
                                  "added to the estimated delay without echo (s)", (0.0, 10.0))
    identify_max_delay: float = _p(_IDENT.max_delay, "identify: longest control delay searched "
                                                     "for (s)", (1e-3, 10.0))
    identify_half_window: float = _p(_IDENT.half_window, "identify: half-width of the fit "
                                                         "around an effect instant (s; keep "
                                                         "below h − 2·jitter)", (1e-3, 1.0))
    identify_max_cost_ratio: float = _p(_IDENT.max_cost_ratio,
                                        "identify: accept a fit only if the torque step cuts "
                                        "the residual variance to this fraction", (0.0, 1.0))
    identify_use_velocity: bool = _p(_IDENT.use_velocity,
                                     "identify: also fit joint_states.velocity where the "
                                     "hardware measures it (not where it is estimated from "
                                     "the positions)")
    identify_use_effort: bool = _p(_IDENT.use_effort,
                                   "identify: also fit joint_states.effort (a drive's measured "
                                   "current or torque: the actuation echo it is); false where "
                                   "effort only echoes the command")
    identify_arm: tuple[float, ...] = _p(list(ARM_FIELDS_DEFAULT),
                                         "identify: the arm model [l1, m1, m2, I1, I2, c1, c2, "
                                         "b1, b2] (SI) whose inertia scales the step")
    identify_model: str = _p("", "identify: the arm's MJCF or URDF (or a shipped model's name) "
                                 "whose mass matrix and damping replace identify_arm; empty = "
                                 "identify_arm")
    echo_timeout: float = _p(_CONFIG.echo_timeout,
                             "a command not echoed within this is counted as lost (s)",
                             (1e-3, 60.0))
    delay_window: int = _p(_CONFIG.delay_window,
                           "samples in the running median of the control delay", (1, 100000))
    effective_action: str = _p(_CONFIG.effective_action,
                               "measured (each command weighted by when it really acted) | "
                               "median (eq. 9 with τ = median delay / h)")
    episode_duration: float = _p(DEFAULT_EPISODE_SECONDS, "episode length (s)", (1e-3, 1e6))
    goal_angle: float = _p(GOAL_ANGLE, "eq. (14) goal region: |φ1|, |φ2| below this (rad)",
                           (0.0, 10.0))
    goal_velocity: float = _p(GOAL_VELOCITY, "eq. (14) goal region: |φ̇1|, |φ̇2| below this "
                                             "(rad/s)", (0.0, 100.0))
    goal_pose: tuple[float, ...] = _p(FLOAT_LIST,
                                      "centre of the goal region per joint (rad, joint_names "
                                      "order), e.g. a model's goal keyframe ([1.5708, 0]: the "
                                      "vertical arm upright); empty: the pose 0 (eq. 14)")
    end_on_goal: bool = _p(_CONFIG.end_on_goal,
                           "the absorbing goal protocol: +100 on reaching the goal region ends "
                           "the episode as terminal (no bootstrap); false: hold (+100 per step "
                           "in the region, episodes end by time)")
    train: bool = _p(_CONFIG.train, "false: greedy policy (ε = 0), no updates; the checkpoint "
                                    "is only read")
    augment_steps: int = _p(_CONFIG.augment_steps,
                            "previous actions in the augmented state (+aug and +hyb methods)",
                            (0, 10))
    state_widths: str = _p("pi", "tile widths: pi (π/10 rad, π rad/s) or paper (1/12 rad, "
                                 "1/6 rad/s)")
    table_size: int = _p(2**22, "weights in the tile-coding hash table", (16, 2**30))
    arm_description: str = _p("", "the arm (joints, torque grid, ranges and tiles, goal): an "
                                  "arm_description YAML, a MuJoCo model (MJCF/URDF or a shipped "
                                  "name), or a checkpoint (the arm it was trained on); empty: "
                                  "the paper's arm shape from joint_names, torque_limits, "
                                  "torque_steps, goal_* and state_widths")
    joint_names: tuple[str, ...] = _p(["joint1", "joint2"],
                                      "joint order of states and commands")
    torque_limits: tuple[float, ...] = _p(list(TORQUE_LIMITS),
                                          "torque grid range per joint: ±limit (Nm)")
    torque_steps: int = _p(TORQUE_STEPS, "equidistant torques per joint in the grid (5: 5×5 "
                                         "actions)", (2, 101))
    qos_depth: int = _p(500, "queue depth of joint_states and actuation_echo: what arrives "
                             "while the learner is busy waits here (keep >= the sim's "
                             "late_tick_window / h)", (1, 100000))
    publish_ros2_control: bool = _p(False, "also publish effort_controller/commands")
    reset_service: str = _p("/sim_node/reset", "std_srvs/Trigger called between episodes; "
                                               "empty: none")
    checkpoint: str = _p("", "checkpoint file: resumed from on start, written periodically")
    trust_pickle: bool = _p(False, "also read an old pickle checkpoint: a pickle can run any "
                                   "code when loaded, so only one you wrote yourself "
                                   "(docs/RELIABILITY.md)")
    checkpoint_period: float = _p(30.0, "wall seconds between checkpoints, written in the "
                                        "background (0: only at shutdown)", (0.0, 1e6))
    thread_priority: int = _p(0, "SCHED_FIFO priority (1-99) of the thread that serves "
                                 "observations; 0 = normal scheduling; falls back with a "
                                 "warning", (0, 99))
    cpu_affinity: str = _p("", "CPUs that thread may run on, as taskset lists them ('1', "
                               "'0,2-3'); empty = no change")
    lock_memory: bool = _p(False, "mlockall the process after start-up (weights never paged "
                                  "out)")
    gap_tolerance: float = _p(5.0, "a gap of more than this many periods between joint_states "
                                   "ends the episode as interrupted (no update spans it)",
                              (1.0, 1000.0))
    stamp_tolerance: float = _p(_LOOP.stamp_tolerance,
                                "a joint_states/echo stamp more than this ahead of the node "
                                "clock is dropped (s)", (1e-6, 1e6))
    state_timeout: float = _p(_LOOP.state_timeout,
                              "wall seconds without joint_states before the watchdog ends the "
                              "episode, commands zero torque and puts /diagnostics to ERROR",
                              (1e-3, 3600.0))
    reset_timeout: float = _p(_LOOP.reset_timeout,
                              "wall seconds a reset call may take; then a new episode begins "
                              "without reset (counted)", (1e-3, 3600.0))
    estimate_velocity: bool = _p(_LOOP.estimate_velocity,
                                 "velocities missing (an empty array) or NaN in joint_states — "
                                 "hardware without a velocity interface — are estimated from "
                                 "the stamped positions (live/joint_state_filter.py); false: "
                                 "such a state is dropped")
    continuous_joints: tuple[str, ...] = _p(STRING_LIST,
                                            "joints whose positions come unwrapped "
                                            "(ros2_control's continuous joints): wrapped to "
                                            "(-π, π] before tile coding and the goal test")
    rearm_after_silence: bool = _p(_LOOP.rearm_after_silence,
                                   "safety: false (a real arm): a silence of state_timeout "
                                   "disarms until ~/arm; true (a simulator that restarts): "
                                   "learning resumes when states come back")
    max_torque_step: float = _p(_LOOP.max_torque_step,
                                "safety: Nm a joint's command may change from one control step "
                                "to the next (a slew limit; the torque sent is what is "
                                "learned); 0: none", (0.0, 1e3))
    position_limits: tuple[float, ...] = _p(FLOAT_LIST,
                                            "safety: [low, high] per joint (rad, joint_names "
                                            "order); a state outside commands zero torque and "
                                            "disarms until ~/arm; empty: no limit")
    max_speed: float = _p(_LOOP.max_speed,
                          "safety: |joint velocity| (rad/s) beyond which the learner commands "
                          "zero torque and disarms; 0: no limit", (0.0, 1e6))
    diagnostics_period: float = _p(1.0, "wall seconds between /diagnostics messages (0: only "
                                        "on news)", (0.0, 3600.0))

    # ------------------------------------------------------------------ construction
    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, coerce(f.name, getattr(self, f.name)))
            bounds = f.metadata["bounds"]
            value = getattr(self, f.name)
            if bounds is not None and not bounds[0] <= value <= bounds[1]:
                raise ValueError(f"learner parameter '{f.name}' must be in [{bounds[0]:g}, "
                                 f"{bounds[1]:g}], got {value!r}")
        self._check()
        object.__setattr__(self, "_arm", self._resolve_arm())

    @classmethod
    def from_dict(cls, values: Any) -> LearnerParameters:
        """From a mapping of parameter names (missing ones: the defaults; a name that is not a
        learner parameter is an error); a ``LearnerParameters`` is returned as it is."""
        if isinstance(values, LearnerParameters):
            return values
        unknown = [k for k in values if k not in LEARNER_DEFAULTS]
        if unknown:
            raise ValueError(f"learner parameter '{unknown[0]}' does not exist")
        return cls(**dict(values))

    @classmethod
    def for_arm(cls, values: Any, arm: ArmDescription) -> LearnerParameters:
        """The parameters for an ``ArmDescription`` given in code (``train arm``'s: a model's,
        a YAML over it): its joints, grid and goal region replace the parameters', and its
        tiles are the learner's. Not a parameter itself: a checkpoint records the arm, and
        deploys it by ``arm_description: <the checkpoint>``."""
        plain = dict(values.as_dict() if isinstance(values, LearnerParameters) else values)
        paper = (1 / 12,) * arm.n_joints + (1 / 6,) * arm.n_joints
        widths = "paper" if tuple(arm.tile_widths) == paper else "pi"  # what it says of them
        plain |= arm.learner_overrides() | {"arm_description": "", "state_widths": widths}
        params = cls.from_dict(plain)
        object.__setattr__(params, "_arm", arm)
        return params

    def as_dict(self) -> dict[str, Any]:
        """Plain data (lists, as the node declares them): YAML, JSON, checkpoints."""
        return {f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v
                for f in fields(self)}

    def with_changes(self, **changes: Any) -> LearnerParameters:
        """A copy with some parameters changed (validated)."""
        return replace(self, **changes)

    def __getitem__(self, name: str) -> Any:
        """``params["alpha"]``: read like the mapping it is made from (``as_dict``'s values)."""
        if name not in LEARNER_DEFAULTS:
            raise KeyError(name)
        value = getattr(self, name)
        return list(value) if isinstance(value, tuple) else value

    def get(self, name: str, default: Any = None) -> Any:
        return self[name] if name in LEARNER_DEFAULTS else default

    def keys(self) -> KeysView[str]:
        """The parameter names (so ``dict(params)`` is ``as_dict()``)."""
        return LEARNER_DEFAULTS.keys()

    def __contains__(self, name: object) -> bool:
        return name in LEARNER_DEFAULTS

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def arm(self) -> ArmDescription:
        """The arm the learner controls (``ArmDescription``): tiles, grid, goal."""
        return self._arm

    # ------------------------------------------------------------------ checks
    def _check(self) -> None:
        from delay_rl_ros.core.learning.agents import Method
        from delay_rl_ros.core.live.delay_sources import EFFECTIVE_ACTIONS

        Method.parse(self.algorithm)  # one line naming the method
        if self.delay_source not in DELAY_SOURCES:
            raise ValueError(f"delay_source must be one of {', '.join(DELAY_SOURCES)}, "
                             f"got {self.delay_source!r}")
        if self.effective_action not in EFFECTIVE_ACTIONS:
            raise ValueError(f"effective_action must be one of {', '.join(EFFECTIVE_ACTIONS)}, "
                             f"got {self.effective_action!r}")
        if self.state_widths not in STATE_WIDTH_NAMES:
            raise ValueError(f"state_widths must be 'pi' or 'paper', got {self.state_widths!r}")
        n = self.n_joints
        if n < 1 or len(set(self.joint_names)) != n or not all(self.joint_names):
            raise ValueError(f"joint_names must be 1 or more distinct names, "
                             f"got {list(self.joint_names)}")
        if len(self.identify_arm) != len(ARM_FIELDS):
            raise ValueError(f"identify_arm must be {len(ARM_FIELDS)} numbers "
                             f"[{', '.join(ARM_FIELDS)}], got {list(self.identify_arm)}")
        if self.delay_source == "identify" and n != 2:
            raise ValueError(f"delay_source identify fits the two-link arm's model: it needs 2 "
                             f"joints, joint_names has {n}")

    def _check_arm_parameters(self) -> None:
        n = self.n_joints
        limits = self.torque_limits
        if len(limits) != n or not all(v > 0 and math.isfinite(v) for v in limits):
            raise ValueError(f"torque_limits must be {n} positive numbers (one per joint of "
                             f"joint_names), got {list(limits)}")
        if self.goal_pose and len(self.goal_pose) != n:
            raise ValueError(f"goal_pose must be empty (the pose 0) or {n} angles, one per "
                             f"joint of joint_names, got {list(self.goal_pose)}")

    def _resolve_arm(self) -> ArmDescription:
        """The ``ArmDescription``; with ``arm_description`` set, the parameters it supplies
        (``ARM_PARAMETERS``) take its values where left at their defaults, and one set to
        another value than the description's is an error."""
        from delay_rl_ros.core.arm.arm_description import ArmDescription

        if not self.arm_description:
            self._check_arm_parameters()
            return ArmDescription.from_learner_parameters(self)
        desc = read_arm_description(self.arm_description, self)
        if self.state_widths != "pi":
            raise ValueError("state_widths: the arm_description gives the tiles (its ranges or "
                             "tile_widths); leave state_widths at pi")
        given = desc.learner_overrides()
        for name in ARM_PARAMETERS:
            mine, default, theirs = self[name], LEARNER_DEFAULTS[name], given[name]
            if _same(mine, theirs) or (name == "goal_pose" and not mine and not any(theirs)):
                continue
            if not _same(mine, default):
                raise ValueError(f"{name} {mine} is not the arm_description's {theirs} "
                                 f"({self.arm_description}): leave it out or make them equal")
            object.__setattr__(self, name, tuple(theirs) if isinstance(theirs, list)
                               else theirs)
        return desc


def read_arm_description(source: str, params: LearnerParameters | None = None
                         ) -> ArmDescription:
    """The ``ArmDescription`` named by an ``arm_description`` parameter: a YAML file with an
    ``arm_description:`` section, a checkpoint that records its arm, or a MuJoCo model (a file
    or a shipped name; its actuated joints, or ``joint_names`` where they were set). One-line
    ValueError naming the parameter."""
    from delay_rl_ros.core.arm.arm_description import ArmDescription

    path = Path(source)
    what = f"arm_description {source}"
    try:
        if path.suffix in (".yaml", ".yml"):
            return ArmDescription.from_yaml(path)
        if path.is_file() and path.read_bytes()[:4] == b"PK\x03\x04":
            from delay_rl_ros.core.live.checkpoint_file import checkpoint_arm, load_checkpoint

            desc = checkpoint_arm(load_checkpoint(path))
            if desc is None:
                raise ValueError("the checkpoint does not record the arm it was trained on")
            return desc
        from delay_rl_ros.core.plants import make_engine

        joints = ()
        if params is not None and list(params.joint_names) != LEARNER_DEFAULTS["joint_names"]:
            joints = tuple(params.joint_names)
        steps = params.torque_steps if params is not None else TORQUE_STEPS
        return ArmDescription.from_engine(make_engine("mujoco", source, joints),
                                          torque_steps=steps)
    except ValueError as exc:
        text = " ".join(str(exc).split())
        raise ValueError(text if text.startswith(what) else f"{what}: {text}") from None


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) or isinstance(b, float):
        try:
            return math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=1e-15)
        except (TypeError, ValueError):
            return False
    return a == b


def _declared(f: Field) -> Any:
    default = f.metadata["declared"]
    return list(default) if isinstance(default, list) else default


_FIELDS = {f.name: f for f in fields(LearnerParameters)}

#: name → (default, description[, (low, high)]) of every learner_node parameter, for the
#: node's declarations (``nodes.common.declare_parameters``; an empty list typed).
LEARNER_PARAMETERS: dict[str, tuple] = {
    name: (f.metadata["declared"], f.metadata["doc"])
    + ((f.metadata["bounds"],) if f.metadata["bounds"] is not None else ())
    for name, f in _FIELDS.items()}
#: name → default of every learner parameter (plain lists).
LEARNER_DEFAULTS: dict[str, Any] = {name: _declared(f) for name, f in _FIELDS.items()}
#: name → (low, high) of the numeric parameters (the descriptors' ranges).
LEARNER_RANGES: dict[str, tuple] = {name: f.metadata["bounds"] for name, f in _FIELDS.items()
                                    if f.metadata["bounds"] is not None}
assert all(f.default is not MISSING for f in _FIELDS.values())


def _is_list(value: Any) -> bool:
    """A list, tuple, ``array.array`` (rclpy's double arrays) or 1-d ndarray; not a string."""
    if isinstance(value, np.ndarray):
        return value.ndim == 1
    return isinstance(value, Sequence) and not isinstance(value, (str, bytes))


def coerce(name: str, value: Any) -> Any:
    """``value`` as the parameter's type (an int for a float is that float, a list a tuple of
    its element type); anything else is a one-line ValueError naming the parameter."""
    default = _FIELDS[name].metadata["declared"]
    element = getattr(default, "element", None)
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
    elif isinstance(default, float):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif isinstance(default, int):
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif isinstance(default, str):
        if isinstance(value, str):
            return value
    elif isinstance(default, list) and _is_list(value):
        element = element or (type(default[0]) if default else None)
        if element is float and all(isinstance(v, (int, float, np.floating, np.integer))
                                    and not isinstance(v, bool) for v in value):
            return tuple(float(v) for v in value)
        if element is str and all(isinstance(v, str) for v in value):
            return tuple(value)
    raise ValueError(f"learner parameter '{name}' must be like {_declared(_FIELDS[name])!r}, "
                     f"got {value!r}")
