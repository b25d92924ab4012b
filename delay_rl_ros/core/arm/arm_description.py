"""One description of the arm the learner controls: joints, torque grid, tile-coding ranges,
goal pose and region, start distribution and domain-randomization ranges.

``ArmDescription()`` is the paper's arm (Sec. IV-B) and reproduces today's numbers exactly:
two continuous joints, the 5×5 grid over ±1.5 × ±1 N·m, tiles of π/10 rad and π rad/s
(the state range [−π, π) × ±2π rad/s in 20 × 4 tiles), the goal region |φ| < 0.17 rad and
|φ̇| < 0.2 rad/s around the pose 0, starts at rest with angles uniform in [−π, π).
``from_yaml`` reads a small YAML file (``arm_description:`` section, ``EXAMPLE_YAML``),
``from_engine`` a MuJoCo model's limits and keyframes (``goal``: the goal pose; ``home``:
the start pose). Any number of joints (the live learner's too: ``LearnerParameters.arm``);
what still needs exactly two says so where it is (the paper's figures, the delay
identification).

The goal test is around the goal pose: ``|wrap(q − goal)| < goal_angle`` on continuous
joints (``|q − goal|`` on limited ones), ``|q̇| < goal_velocity``; with the pose 0 it is eq. (14)
bit for bit (``two_link_arm.arm_in_region``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from delay_rl_ros.core.arm.values import parse_number, pi_ranges, value_tuple
from delay_rl_ros.core.envs.two_link_arm import (
    GOAL_ANGLE,
    GOAL_REWARD,
    GOAL_VELOCITY,
    STEP_REWARD,
    TORQUE_LIMITS,
    TORQUE_STEPS,
    VELOCITY_LIMIT,
    in_goal_region,
)
from delay_rl_ros.core.plants.hold import HoldSpec
from delay_rl_ros.core.plants.knobs import PlantKnobs
from delay_rl_ros.core.validation import finite_number, read_yaml

POSITION_TILES = 20
"""Tiles across a joint's position range: 2π / 20 = π/10 rad for a continuous joint."""
VELOCITY_TILES = 4
"""Tiles across a joint's velocity range: 4π / 4 = π rad/s at ±2π rad/s."""
ACTION_TILE_WIDTH = 1.0  # [N·m] the paper's action tiles
HOME_START_SPREAD = 0.1  # [rad] a model's ``home`` start: uniform ± this around the pose

RANDOMIZE_DEFAULTS: dict[str, tuple[float, float]] = {
    "mass_scale": (0.8, 1.25),
    "damping_scale": (0.5, 2.0),
    "coulomb_friction": (0.0, 0.08),
    "armature": (0.0, 0.01),
    "motor_lag": (0.005, 0.02),
}
"""Domain-randomization ranges per ``PlantKnobs`` field (uniform draws): a payload of ±25 %,
damping off by 2×, up to 0.08 N·m of friction, up to 0.01 kg·m² of rotor and a 5–20 ms motor
(``core.plants.REAL_ARM``, the "real arm" of the benchmarks and studies, lies inside). Plausible
for a small arm, not measured on one; the lag stays above ~4 ms because MuJoCo integrates the
lag filter with RK4 at 10 ms sub-steps (stable only for a lag above sub-step / 2.8)."""

EXAMPLE_YAML = """\
arm_description:
  joints: [joint1, joint2]
  torque_limits: [1.5, 1.0]        # N·m, ±limit per joint
  torque_steps: 5                  # per joint: 5 x 5 actions
  continuous: [true, true]         # wrap at 2π (limited joints: false + position_ranges)
  position_ranges: [[-pi, pi], [-pi, pi]]
  velocity_limits: [2*pi, 2*pi]    # rad/s, the tile-coding range ±limit
  goal: {pose: [0, 0], angle: 0.17, velocity: 0.2}
  start: {low: [-pi, -pi], high: [pi, pi]}   # at rest, positions uniform
  randomize: {mass_scale: [0.8, 1.25], motor_lag: [0.005, 0.02]}
"""

def torque_grid_n(limits: tuple[float, ...], steps: int) -> np.ndarray:
    """(steps^n, n) torques, ``steps`` equidistant per joint over ±limits, first joint major
    (for two joints exactly ``two_link_arm.torque_grid``)."""
    axes = [np.linspace(-lim, lim, steps) for lim in limits]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(limits))
    grid.setflags(write=False)
    return grid


def _position_ranges(data: dict[str, Any], n: int, default) -> tuple:
    """``position_ranges`` of an arm description section: ``n`` pairs, or ``default``."""
    if "position_ranges" not in data:
        return default
    raw = data["position_ranges"]
    if not isinstance(raw, (list, tuple)) or len(raw) != n:
        raise ValueError(f"arm description 'position_ranges' must be {n} pairs")
    return tuple(value_tuple("position_ranges", r, 2) for r in raw)


def _randomize(data: dict[str, Any], default: dict) -> dict:
    """``randomize`` of an arm description section (knob: [low, high]), or ``default``'s."""
    if "randomize" not in data:
        return dict(default)
    rnd = data["randomize"] or {}
    if not isinstance(rnd, dict):
        raise ValueError("arm description 'randomize' must map knob: [low, high]")
    return {k: value_tuple(f"randomize.{k}", v, 2) for k, v in rnd.items()}


@dataclass(frozen=True)
class ArmDescription:
    """The arm as the learner sees it (defaults: the paper's arm). Per-joint tuples are in
    ``joints`` order; positions in rad (m for slide joints), velocities in rad/s."""

    joints: tuple[str, ...] = ("joint1", "joint2")
    torque_limits: tuple[float, ...] = TORQUE_LIMITS
    torque_steps: int = TORQUE_STEPS
    continuous: tuple[bool, ...] = (True, True)
    position_ranges: tuple[tuple[float, float], ...] = pi_ranges(2)
    velocity_limits: tuple[float, ...] = (VELOCITY_LIMIT, VELOCITY_LIMIT)
    goal_pose: tuple[float, ...] = (0.0, 0.0)
    goal_angle: float = GOAL_ANGLE
    goal_velocity: float = GOAL_VELOCITY
    start_low: tuple[float, ...] = (-math.pi, -math.pi)
    start_high: tuple[float, ...] = (math.pi, math.pi)
    randomize: dict[str, tuple[float, float]] = field(
        default_factory=lambda: dict(RANDOMIZE_DEFAULTS))
    tile_widths: tuple[float, ...] = ()
    """Tile widths (2 per joint: positions, then velocities) instead of the ranges' (the
    learner's ``state_widths: paper``); empty: from the ranges (``state_widths``)."""
    model: str = ""
    """The MuJoCo model it was read from (empty: the paper's analytic arm)."""
    hold: HoldSpec | None = None
    """The model's joints the plant holds at a pose (``plants.hold``), not learned."""

    def __post_init__(self) -> None:
        n = len(self.joints)
        if n < 1 or len(set(self.joints)) != n or not all(isinstance(j, str) and j
                                                          for j in self.joints):
            raise ValueError(f"arm description 'joints' must be distinct names, "
                             f"got {list(self.joints)!r}")
        if both := [j for j in (self.hold.joints if self.hold else ()) if j in self.joints]:
            raise ValueError(f"arm description: {', '.join(both)} both learned (joints) and "
                             f"held (hold.joints): a joint is one or the other")
        for name in ("torque_limits", "continuous", "position_ranges", "velocity_limits",
                     "goal_pose", "start_low", "start_high"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"arm description '{name}' must have {n} values (one per "
                                 f"joint), got {len(getattr(self, name))}")
        if self.tile_widths and (len(self.tile_widths) != 2 * n
                                 or not all(w > 0 for w in self.tile_widths)):
            raise ValueError(f"arm description 'tile_widths' must be {2 * n} numbers > 0, "
                             f"got {list(self.tile_widths)}")
        for name in ("torque_limits", "velocity_limits"):
            if not all(v > 0 and math.isfinite(v) for v in getattr(self, name)):
                raise ValueError(f"arm description '{name}' must be > 0, "
                                 f"got {list(getattr(self, name))}")
        steps = self.torque_steps
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 2:
            raise ValueError(f"arm description 'torque_steps' must be an integer >= 2, "
                             f"got {steps!r}")
        for lo, hi in self.position_ranges:
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"arm description 'position_ranges' must be [low, high] "
                                 f"with low < high, got {list(self.position_ranges)}")
        for name in ("goal_angle", "goal_velocity"):
            if not finite_number(name, getattr(self, name)) > 0:
                raise ValueError(f"arm description '{name}' must be > 0, "
                                 f"got {getattr(self, name)!r}")
        if any(lo > hi for lo, hi in zip(self.start_low, self.start_high, strict=True)):
            raise ValueError(f"arm description 'start': low {list(self.start_low)} must be "
                             f"<= high {list(self.start_high)}")
        known = {f.name for f in fields(PlantKnobs)}
        for knob, rng in self.randomize.items():
            if knob not in known:
                raise ValueError(f"arm description 'randomize': {knob!r} is not a knob "
                                 f"({', '.join(sorted(known))})")
            if len(rng) != 2 or not rng[0] <= rng[1]:
                raise ValueError(f"arm description 'randomize.{knob}' must be [low, high], "
                                 f"got {list(rng)}")
            PlantKnobs().replace(**{knob: rng[0]}).replace(**{knob: rng[1]})  # in the domain

    # ------------------------------------------------------------------ derived
    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def state_dims(self) -> int:
        return 2 * self.n_joints

    def torque_grid(self) -> np.ndarray:
        """The discrete actions (torque_steps^n rows)."""
        return torque_grid_n(self.torque_limits, self.torque_steps)

    def state_widths(self) -> tuple[float, ...]:
        """Tile widths: each position range over ``POSITION_TILES``, each velocity range
        (±limit) over ``VELOCITY_TILES`` — π/10 rad and π rad/s for the paper's arm —
        unless ``tile_widths`` gives them."""
        if self.tile_widths:
            return tuple(self.tile_widths)
        pos = tuple((hi - lo) / POSITION_TILES for lo, hi in self.position_ranges)
        vel = tuple(2.0 * v / VELOCITY_TILES for v in self.velocity_limits)
        return pos + vel

    def state_periods(self) -> tuple[float, ...]:
        """2π for continuous joints' angles, 0 (no wrap) for the rest and the velocities."""
        return tuple(2.0 * math.pi if c else 0.0 for c in self.continuous) + \
            (0.0,) * self.n_joints

    def q_function(self, aug_m: int = 0, n_tilings: int = 16, table_size: int = 2**22):
        """The tile-coded Q of this arm (for the paper's arm ``runs.arm.paper_arm_q``'s);
        the augmented state adds one 1 N·m tile per previous torque of each joint."""
        from delay_rl_ros.core.learning.q_functions import TileCodedQ

        n = self.n_joints
        widths = list(self.state_widths()) + [ACTION_TILE_WIDTH] * (n * aug_m)
        periods = list(self.state_periods()) + [0.0] * (n * aug_m)
        return TileCodedQ(widths, [ACTION_TILE_WIDTH] * n, self.torque_grid(), n_tilings,
                          table_size, periods)

    def start_states(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """(n, 2·joints) starts at rest, positions uniform in [start_low, start_high) (the
        paper's arm: ``runs.arm.random_start_states``, draw for draw)."""
        x = np.zeros((n, self.state_dims))
        x[:, :self.n_joints] = rng.uniform(np.array(self.start_low), np.array(self.start_high),
                                           size=(n, self.n_joints))
        return x

    def in_goal(self, x) -> bool:
        """Whether the learner state ``x`` (positions, velocities, ...) is in the goal region
        around the goal pose: the training runs' test (``two_link_arm.in_goal_region``)."""
        return bool(in_goal_region(np.asarray(x, dtype=np.float64),
                                   np.asarray(self.goal_pose, dtype=np.float64),
                                   np.asarray(self.continuous, dtype=np.bool_),
                                   self.goal_angle, self.goal_velocity))

    def goal_step(self, x, absorbing: bool) -> tuple[float, bool]:
        """(reward, terminal) of a step ending in ``x``: eq. (14) around the goal pose, terminal
        under the ``absorbing`` protocol (``two_link_arm.arm_goal_step`` around the pose 0)."""
        inside = self.in_goal(x)
        return (GOAL_REWARD if inside else STEP_REWARD), bool(absorbing and inside)

    def draw_knobs(self, rng: np.random.Generator, base: PlantKnobs | None = None
                   ) -> PlantKnobs:
        """One domain-randomization draw: each knob in ``randomize`` uniform in its range
        (knobs not listed keep ``base``'s value), in a fixed (sorted) order."""
        draws = {k: float(rng.uniform(*self.randomize[k])) for k in sorted(self.randomize)}
        return (base or PlantKnobs()).replace(**draws)

    def learner_overrides(self) -> dict[str, Any]:
        """The learner_node parameters this description fixes (deploy with the same);
        ``goal_pose`` empty for the pose 0 (the parameter's default)."""
        return {"joint_names": list(self.joints), "torque_limits": list(self.torque_limits),
                "torque_steps": self.torque_steps, "goal_angle": self.goal_angle,
                "goal_velocity": self.goal_velocity,
                "goal_pose": list(self.goal_pose) if any(self.goal_pose) else []}

    def as_dict(self) -> dict[str, Any]:
        """Plain data (the YAML section's shape; what a checkpoint would carry)."""
        return {"joints": list(self.joints), "torque_limits": list(self.torque_limits),
                "torque_steps": self.torque_steps, "continuous": list(self.continuous),
                "position_ranges": [list(r) for r in self.position_ranges],
                "velocity_limits": list(self.velocity_limits),
                "goal": {"pose": list(self.goal_pose), "angle": self.goal_angle,
                         "velocity": self.goal_velocity},
                "start": {"low": list(self.start_low), "high": list(self.start_high)},
                "randomize": {k: list(v) for k, v in self.randomize.items()},
                "tile_widths": list(self.tile_widths), "model": self.model,
                "hold": self.hold.as_dict() if self.hold else None}

    # ------------------------------------------------------------------ readers
    @classmethod
    def from_dict(cls, data: dict[str, Any], base: ArmDescription | None = None
                  ) -> ArmDescription:
        """A description from the YAML section's shape; keys left out keep ``base``'s (the
        paper's arm) where the joint count allows, else their per-joint defaults."""
        if not isinstance(data, dict):
            raise ValueError(f"arm description must be a mapping, got {type(data).__name__}")
        allowed = {"joints", "torque_limits", "torque_steps", "continuous", "position_ranges",
                   "velocity_limits", "goal", "start", "randomize", "tile_widths", "model",
                   "hold"}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise ValueError(f"arm description: unknown key(s) {', '.join(unknown)} "
                             f"(known: {', '.join(sorted(allowed))})")
        base = base or cls()
        joints = tuple(value_tuple("joints", data["joints"], None, str)) if "joints" in data \
            else base.joints
        n = len(joints)
        same = n == base.n_joints

        def per_joint(key: str, attr: str, default):
            if key in data:
                return value_tuple(key, data[key], n)
            return getattr(base, attr) if same else tuple(default for _ in range(n))

        cont = tuple(value_tuple("continuous", data["continuous"], n, bool)) \
            if "continuous" in data else (base.continuous if same else (True,) * n)
        ranges = _position_ranges(data, n, base.position_ranges if same else pi_ranges(n))
        goal = data.get("goal", {}) or {}
        start = data.get("start", {}) or {}
        if not isinstance(goal, dict) or not isinstance(start, dict):
            raise ValueError("arm description 'goal' and 'start' must be mappings")
        kwargs: dict[str, Any] = {
            "joints": joints, "continuous": cont, "position_ranges": ranges,
            "torque_limits": per_joint("torque_limits", "torque_limits", 1.0),
            "torque_steps": data.get("torque_steps", base.torque_steps),
            "velocity_limits": per_joint("velocity_limits", "velocity_limits", VELOCITY_LIMIT),
            "goal_pose": value_tuple("goal.pose", goal["pose"], n) if "pose" in goal
            else (base.goal_pose if same else (0.0,) * n),
            "goal_angle": parse_number("goal.angle", goal.get("angle", base.goal_angle)),
            "goal_velocity": parse_number("goal.velocity",
                                          goal.get("velocity", base.goal_velocity)),
            "start_low": value_tuple("start.low", start["low"], n) if "low" in start
            else tuple(r[0] for r in ranges),
            "start_high": value_tuple("start.high", start["high"], n) if "high" in start
            else tuple(r[1] for r in ranges),
            "model": str(data.get("model", base.model)),
            "tile_widths": value_tuple("tile_widths", data["tile_widths"], 2 * n)
            if data.get("tile_widths") else (base.tile_widths if same else ()),
        }
        hold = data.get("hold", base.hold)  # None in the YAML: nothing held
        return cls(**kwargs, randomize=_randomize(data, base.randomize),
                   hold=HoldSpec.from_dict(hold) if isinstance(hold, dict) else hold)

    @classmethod
    def from_yaml(cls, path: str | Path, base: ArmDescription | None = None
                  ) -> ArmDescription:
        """Read the ``arm_description:`` section of a YAML file (safe loader)."""
        path = Path(path)
        data = read_yaml(path, f"arm description {path}")
        if not isinstance(data, dict) or "arm_description" not in data:
            raise ValueError(f"arm description {path}: expected an 'arm_description:' section")
        try:
            return cls.from_dict(data["arm_description"], base)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None

    @classmethod
    def from_engine(cls, engine, torque_steps: int = TORQUE_STEPS,
                    velocity_limit: float = VELOCITY_LIMIT) -> ArmDescription:
        """The description a MuJoCo engine's model gives: its actuated joints (the model's
        other joints, a target or passive joints, are not the learner's), torque limits from
        ``actuatorfrcrange`` or the model's motors (``MujocoEngine.torque_limits``), position
        ranges from joint ``range`` (unlimited hinges: continuous, [−π, π)), the ``goal``
        keyframe as the goal pose (else 0), the ``home`` keyframe ± ``HOME_START_SPREAD`` as
        the start (else uniform over the ranges). Limits the model lacks are one-line errors
        (a torque grid needs a range); velocities have no limit in MJCF: ``velocity_limit``."""
        m = engine.model
        limits = tuple(float(v) for v in engine.torque_limits)
        if not all(math.isfinite(v) and v > 0 for v in limits):
            raise ValueError(f"model {engine.model_path.name}: every actuated joint needs a "
                             f"torque range (actuatorfrcrange, or a motor's gear × ctrlrange "
                             f"or forcerange) for the torque grid, got {list(limits)}")
        state = list(engine.state_joints)
        continuous = [bool(engine.continuous[state.index(j)]) for j in engine.joint_names]
        ranges = []
        for name, cont in zip(engine.joint_names, continuous, strict=True):
            j = m.joint(name)
            ranges.append((-math.pi, math.pi) if cont
                          else (float(j.range[0]), float(j.range[1])))
        n = len(ranges)
        at = np.asarray(engine.qpos_index)
        goal = engine.goal[at] if engine.goal is not None else np.zeros(n)
        home = engine.home[at] if engine.home is not None else None
        if home is not None:
            low = tuple(float(h) - HOME_START_SPREAD for h in home)
            high = tuple(float(h) + HOME_START_SPREAD for h in home)
        else:
            low, high = tuple(r[0] for r in ranges), tuple(r[1] for r in ranges)
        return cls(joints=tuple(engine.joint_names), torque_limits=limits,
                   torque_steps=torque_steps, continuous=tuple(continuous),
                   position_ranges=tuple(ranges), velocity_limits=(velocity_limit,) * n,
                   goal_pose=tuple(float(g) for g in goal), start_low=low, start_high=high,
                   model=str(engine.model_path), hold=getattr(engine, "hold", None))

    @classmethod
    def from_learner_parameters(cls, params) -> ArmDescription:
        """The paper's arm shape as the learner parameters set it up, for their number of
        joints: ``joint_names``, the torque grid, goal pose and region, ``state_widths``
        (pi: from the ranges; paper: 1/12 rad and 1/6 rad/s), every joint wrapped at 2π with
        ±2π rad/s; with two joints what ``train arm`` on the analytic plant uses."""
        widths = params.get("state_widths", "pi")
        if widths not in ("pi", "paper"):
            raise ValueError(f"state_widths must be 'pi' or 'paper', got {widths!r}")
        n = len(params["joint_names"])
        paper = (1 / 12,) * n + (1 / 6,) * n  # core.runs.arm.STATE_WIDTHS["paper"] for n = 2
        return cls(joints=tuple(params["joint_names"]),
                   torque_limits=tuple(float(v) for v in params["torque_limits"]),
                   torque_steps=params["torque_steps"], continuous=(True,) * n,
                   position_ranges=pi_ranges(n), velocity_limits=(VELOCITY_LIMIT,) * n,
                   goal_angle=float(params["goal_angle"]),
                   goal_velocity=float(params["goal_velocity"]),
                   goal_pose=tuple(float(v) for v in params.get("goal_pose") or ())
                   or (0.0,) * n, start_low=(-math.pi,) * n, start_high=(math.pi,) * n,
                   tile_widths=() if widths == "pi" else paper)

    def with_changes(self, **changes: Any) -> ArmDescription:
        """A copy with some fields changed (validated)."""
        return replace(self, **changes)


PAPER_ARM = ArmDescription()
"""The paper's arm (Sec. IV-B): the default description."""
