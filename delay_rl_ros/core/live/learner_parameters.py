"""The live learner's parameters and how a learner is built from them: one place for the node,
learning from a bag and the benchmarks (so a bag replays into exactly the node's learner).

``LEARNER_PARAMETERS`` maps each ``learner_node`` ROS parameter to (default, description);
``build_learner`` turns a complete parameter dict into the ``LiveLearner`` + ``TDAgent`` pair.
Every check raises a one-line ``ValueError`` naming the parameter. ``load_learner_parameters``
reads them as the node would from a ``--params-file`` (used by ``learn-from-bag``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from delay_rl_ros.core.envs.two_link_arm import (
    DEFAULT_EPISODE_SECONDS,
    GOAL_ANGLE,
    GOAL_VELOCITY,
    TORQUE_LIMITS,
    TORQUE_STEPS,
    ArmParameters,
    torque_grid,
)
from delay_rl_ros.core.identification.delay_identification import IdentifierConfig, ModelParameters
from delay_rl_ros.core.learning.agents import Method, check_rate, make_agent
from delay_rl_ros.core.live.learner_loop import LearnerLoop, LoopConfig
from delay_rl_ros.core.live.live_learner import LearnerConfig, LiveLearner
from delay_rl_ros.core.runs.arm import STATE_WIDTHS, paper_arm_q
from delay_rl_ros.core.validation import FLOAT_LIST, STRING_LIST, read_yaml

# The numbers are defined once: the arm's in core/envs/two_link_arm.py, the learner's timing in
# LearnerConfig (core/live/live_learner.py); this table only names them as ROS parameters.
_CONFIG = LearnerConfig
_LOOP = LoopConfig
_IDENT = IdentifierConfig
ARM_FIELDS = ("l1", "m1", "m2", "I1", "I2", "c1", "c2", "b1", "b2")
ARM_FIELDS_DEFAULT = tuple(float(getattr(ArmParameters(), f)) for f in ARM_FIELDS)

LEARNER_PARAMETERS: dict[str, tuple[Any, str]] = {
    "algorithm": ("dSARSA(0.92)", "paper name: dSARSA(λ), SARSA(λ), dQ(λ), dQ(0), Q(λ), "
                                  "SARSA(λ)+aug, dSARSA(λ)+hyb (the hybrid), "
                                  "dSARSA(λ)+hyb-prev (the hybrid coding (s, a_{k−1}))"),
    "alpha": (0.4, "learning rate α (per tiling: α/16)", (0.0, 1e3)),
    "gamma": (0.98, "discount γ", (0.0, 1.0)),
    "epsilon": (0.05, "ε of the ε-greedy policy", (0.0, 1.0)),
    "seed": (-1, "agent RNG seed; -1 = random", (-1, 2**31 - 1)),
    "control_period": (_CONFIG.h, "h: the learner's control period (s); joint_states may come "
                                  "faster (it acts on the first state at or after each instant)",
                                  (1e-4, 10.0)),
    "delay_source": (_CONFIG.delay_source, "echo | estimate (no echo: receipt−stamp+compute+"
                                           "actuation_latency) | fixed | identify (no echo: "
                                           "from the kink each torque change leaves in the "
                                           "joint positions)"),
    "fixed_delay_steps": (_CONFIG.fixed_delay_steps,
                          "τ used when delay_source is fixed (and by the hybrid's scores "
                          "until a delay is estimated)",
                          (0.0, 100.0)),
    "actuation_latency": (_CONFIG.actuation_latency,
                          "added to the estimated delay without echo (s)", (0.0, 10.0)),
    "identify_max_delay": (_IDENT.max_delay, "identify: longest control delay searched for (s)",
                           (1e-3, 10.0)),
    "identify_half_window": (_IDENT.half_window, "identify: half-width of the fit around an "
                                                 "effect instant (s; keep below h − 2·jitter)",
                             (1e-3, 1.0)),
    "identify_max_cost_ratio": (_IDENT.max_cost_ratio, "identify: accept a fit only if the "
                                                       "torque step cuts the residual variance "
                                                       "to this fraction", (0.0, 1.0)),
    "identify_use_velocity": (_IDENT.use_velocity, "identify: also fit joint_states.velocity "
                                                   "where the hardware measures it (not where "
                                                   "it is estimated from the positions)"),
    "identify_use_effort": (_IDENT.use_effort, "identify: also fit joint_states.effort (a "
                                               "drive's measured current or torque: the "
                                               "actuation echo it is); false where effort only "
                                               "echoes the command"),
    "identify_arm": (list(ARM_FIELDS_DEFAULT), "identify: the arm model [l1, m1, m2, I1, I2, c1, "
                                               "c2, b1, b2] (SI) whose inertia scales the step"),
    "identify_model": ("", "identify: the arm's MJCF or URDF (or a shipped model's name) whose "
                           "mass matrix and damping replace identify_arm; empty = identify_arm"),
    "echo_timeout": (_CONFIG.echo_timeout,
                     "a command not echoed within this is counted as lost (s)", (1e-3, 60.0)),
    "delay_window": (_CONFIG.delay_window, "samples in the running median of the control delay",
                     (1, 100000)),
    "effective_action": (_CONFIG.effective_action, "measured (each command weighted by when it "
                                                   "really acted) | median (eq. 9 with τ = "
                                                   "median delay / h)"),
    "episode_duration": (DEFAULT_EPISODE_SECONDS, "episode length (s)", (1e-3, 1e6)),
    "goal_angle": (GOAL_ANGLE, "eq. (14) goal region: |φ1|, |φ2| below this (rad)", (0.0, 10.0)),
    "goal_velocity": (GOAL_VELOCITY, "eq. (14) goal region: |φ̇1|, |φ̇2| below this (rad/s)",
                      (0.0, 100.0)),
    "goal_pose": (FLOAT_LIST, "centre of the goal region per joint (rad, joint_names order), "
                              "e.g. a model's goal keyframe ([1.5708, 0]: the vertical arm "
                              "upright); empty: the pose 0 (eq. 14)"),
    "end_on_goal": (_CONFIG.end_on_goal, "the absorbing goal protocol: +100 on reaching the goal "
                                         "region ends the episode as terminal (no bootstrap); "
                                         "false: hold (+100 per step in the region, episodes "
                                         "end by time)"),
    "train": (_CONFIG.train, "false: greedy policy (ε = 0), no updates; the checkpoint is "
                              "only read"),
    "augment_steps": (_CONFIG.augment_steps,
                      "previous actions in the augmented state (+aug and +hyb methods)", (0, 10)),
    "state_widths": ("pi", "tile widths: pi (π/10 rad, π rad/s) or paper (1/12 rad, 1/6 rad/s)"),
    "table_size": (2**22, "weights in the tile-coding hash table", (16, 2**30)),
    "joint_names": (["joint1", "joint2"], "joint order of states and commands"),
    "torque_limits": (list(TORQUE_LIMITS), "torque grid range per joint: ±limit (Nm)"),
    "torque_steps": (TORQUE_STEPS, "equidistant torques per joint in the grid (5: 5×5 actions)",
                     (2, 101)),
    "qos_depth": (500, "queue depth of joint_states and actuation_echo: what arrives while the "
                       "learner is busy waits here (keep >= the sim's late_tick_window / h)",
                       (1, 100000)),
    "publish_ros2_control": (False, "also publish effort_controller/commands"),
    "reset_service": ("/sim_node/reset", "std_srvs/Trigger called between episodes; "
                                         "empty: none"),
    "checkpoint": ("", "checkpoint file: resumed from on start, written periodically"),
    "trust_pickle": (False, "also read an old pickle checkpoint: a pickle can run any code "
                            "when loaded, so only one you wrote yourself (docs/RELIABILITY.md)"),
    "checkpoint_period": (30.0, "wall seconds between checkpoints, written in the background "
                                "(0: only at shutdown)", (0.0, 1e6)),
    "thread_priority": (0, "SCHED_FIFO priority (1-99) of the thread that serves observations; "
                           "0 = normal scheduling; falls back with a warning", (0, 99)),
    "cpu_affinity": ("", "CPUs that thread may run on, as taskset lists them ('1', '0,2-3'); "
                         "empty = no change"),
    "lock_memory": (False, "mlockall the process after start-up (weights never paged out)"),
    "gap_tolerance": (5.0, "a gap of more than this many periods between joint_states ends the "
                           "episode as interrupted (no update spans it)", (1.0, 1000.0)),
    "stamp_tolerance": (_LOOP.stamp_tolerance, "a joint_states/echo stamp more than this ahead "
                                               "of the node clock is dropped (s)", (1e-6, 1e6)),
    "state_timeout": (_LOOP.state_timeout, "wall seconds without joint_states before the "
                                           "watchdog ends the episode, commands zero torque and "
                                           "puts /diagnostics to ERROR", (1e-3, 3600.0)),
    "reset_timeout": (_LOOP.reset_timeout, "wall seconds a reset call may take; then a new "
                                           "episode begins without reset (counted)",
                                           (1e-3, 3600.0)),
    "estimate_velocity": (_LOOP.estimate_velocity,
                          "velocities missing (an empty array) or NaN in joint_states — "
                          "hardware without a velocity interface — are estimated from the "
                          "stamped positions (live/joint_state_filter.py); false: such a state "
                          "is dropped"),
    "continuous_joints": (STRING_LIST, "joints whose positions come unwrapped (ros2_control's "
                                       "continuous joints): wrapped to (-π, π] before tile "
                                       "coding and the goal test"),
    "rearm_after_silence": (_LOOP.rearm_after_silence,
                            "safety: false (a real arm): a silence of state_timeout disarms "
                            "until ~/arm; true (a simulator that restarts): learning resumes "
                            "when states come back"),
    "max_torque_step": (_LOOP.max_torque_step, "safety: Nm a joint's command may change from "
                                               "one control step to the next (a slew limit; "
                                               "the torque sent is what is learned); 0: none",
                        (0.0, 1e3)),
    "position_limits": (FLOAT_LIST,
                        "safety: [low, high] per joint (rad, joint_names order); a state outside "
                        "commands zero torque and disarms until ~/arm; empty: no limit"),
    "max_speed": (_LOOP.max_speed, "safety: |joint velocity| (rad/s) beyond which the learner "
                                   "commands zero torque and disarms; 0: no limit", (0.0, 1e6)),
    "diagnostics_period": (1.0, "wall seconds between /diagnostics messages (0: only on news)",
                           (0.0, 3600.0)),
}

#: The learner parameters that may change while the node runs → the check start-up applies too
#: (``TDAgent``'s); ``LiveLearner.apply_live_parameters`` applies them. All others are
#: read-only at run time: the tile coding, grid, timing and delay model fix the weights' meaning.
LIVE_LEARNER_PARAMETERS: dict[str, Callable[[Any], Any]] = {
    "alpha": lambda v: check_rate("alpha", v, 0.0, math.inf, low_open=True),
    "epsilon": lambda v: check_rate("epsilon", v, 0.0, 1.0),
    "train": bool,  # typed bool: rclpy refuses anything else
}


#: name → default of every learner parameter.
LEARNER_DEFAULTS: dict[str, Any] = {k: list(v[0]) if isinstance(v[0], list) else v[0]
                                   for k, v in LEARNER_PARAMETERS.items()}
#: name → (low, high) of the numeric parameters (the descriptors' ranges; checked offline too).
LEARNER_RANGES: dict[str, tuple] = {k: v[2] for k, v in LEARNER_PARAMETERS.items() if len(v) > 2}


def coerce_parameter(name: str, value: Any) -> Any:
    """``value`` as the type of the parameter's default (an int for a float is a float)."""
    default = LEARNER_DEFAULTS[name]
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
    elif isinstance(default, list):
        if isinstance(value, (list, tuple)):
            return list(value)
    raise ValueError(f"learner parameter '{name}' must be like {default!r}, got {value!r}")


def command_line_overrides(algorithm: str | None, params: list[str]) -> dict[str, Any]:
    """The learner parameters a command line sets: ``--algorithm``/``--method`` and every
    ``--param NAME=VALUE`` (later ones win), checked as ``parse_override`` checks them."""
    overrides: dict[str, Any] = {"algorithm": algorithm} if algorithm else {}
    overrides.update(parse_override(item) for item in params)
    return overrides


def parse_override(text: str) -> tuple[str, Any]:
    """``NAME=VALUE`` (or ``NAME:=VALUE``; VALUE in YAML) → (name, value)."""
    sep = ":=" if ":=" in text else "="
    name, eq, value = text.partition(sep)
    name = name.strip()
    if not eq or not name:
        raise ValueError(f"--param {text!r}: expected NAME=VALUE")
    if name not in LEARNER_DEFAULTS:
        raise ValueError(f"--param {name}: not a learner_node parameter "
                         f"(known: {', '.join(LEARNER_DEFAULTS)})")
    try:
        parsed = yaml.safe_load(value)
    except yaml.YAMLError:
        parsed = value
    return name, coerce_parameter(name, parsed)


def load_learner_parameters(params_file: str | Path | None = None,
                            overrides: dict[str, Any] | None = None,
                            node_name: str = "learner_node") -> tuple[dict[str, Any], list[str]]:
    """The learner's parameters: defaults < params file (``/**`` then ``node_name``) < overrides.

    Returns (parameters, warnings); keys the node does not declare are ignored with a warning,
    as the node ignores them. A file that is not a ROS parameters YAML is a one-line ValueError.
    """
    params = dict(LEARNER_DEFAULTS)
    warnings: list[str] = []
    if params_file is not None:
        path = Path(params_file)
        data = read_yaml(path, f"--params-file {path}")
        if not isinstance(data, dict):
            raise ValueError(f"--params-file {path}: expected '<node name>: ros__parameters: "
                             "{...}'")
        sections = [data.get("/**"), data.get(node_name), data.get(f"/{node_name}")]
        found = False
        foreign: list[str] = []
        accepted = 0
        for sec in sections:
            if not isinstance(sec, dict):
                continue
            values = sec.get("ros__parameters")
            if not isinstance(values, dict):
                continue
            found = True
            for name, value in values.items():
                if name in ("use_sim_time",):
                    continue
                if name not in LEARNER_DEFAULTS:
                    warnings.append(f"{path}: ignored '{name}' (not a learner_node parameter)")
                    foreign.append(name)
                    continue
                params[name] = coerce_parameter(name, value)
                accepted += 1
        if len(foreign) > accepted:  # a `/**` file of another node (sim_node's shares a few)
            listed = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
            raise ValueError(f"--params-file {path}: {len(foreign)} of its parameters ({listed}) "
                             f"are not learner_node parameters, {accepted} are: another "
                             "node's file?")
        if not found:
            raise ValueError(f"--params-file {path}: no '{node_name}:' or '/**:' section with "
                             "ros__parameters")
    for name, value in (overrides or {}).items():
        if name not in LEARNER_DEFAULTS:
            raise ValueError(f"learner parameter '{name}' does not exist")
        params[name] = coerce_parameter(name, value)
    for name, (low, high) in LEARNER_RANGES.items():  # what the node's descriptors enforce
        if not low <= params[name] <= high:
            raise ValueError(f"learner parameter '{name}' must be in [{low:g}, {high:g}], got "
                             f"{params[name]!r}")
    return params, warnings


def learner_torque_grid(params: dict[str, Any]) -> np.ndarray:
    """The action grid from ``torque_limits`` and ``torque_steps``."""
    limits = [float(v) for v in params["torque_limits"]]
    if len(limits) != 2 or not all(v > 0 for v in limits):
        raise ValueError(f"torque_limits must be 2 positive numbers, got {limits}")
    if params["torque_steps"] < 2:
        raise ValueError(f"torque_steps must be >= 2, got {params['torque_steps']}")
    return torque_grid(params["torque_steps"], tuple(limits))


def _arm_model(values: list[float]) -> ArmParameters:
    try:
        return ArmParameters(**dict(zip(ARM_FIELDS, values, strict=True)))
    except ValueError as exc:
        raise ValueError(f"identify_arm: {exc}") from None


def model_parameters(model: str, label: str | None = None) -> ModelParameters:
    """The identification's arm read off a MuJoCo model (MJCF/URDF or a shipped name); a bad
    model is a one-line ValueError, prefixed by ``label`` (the parameter's name) when given."""
    from delay_rl_ros.core.plants import make_engine

    try:
        return ModelParameters(make_engine("mujoco", model).identification_parameters())
    except ValueError as exc:
        if label is None:
            raise
        raise ValueError(f"{label}: {exc}") from None


def identifier_config(params: dict[str, Any]) -> IdentifierConfig:
    """The delay identification's settings (``delay_source: identify``)."""
    arm = [float(v) for v in params.get("identify_arm", ARM_FIELDS_DEFAULT)]
    if len(arm) != len(ARM_FIELDS):
        raise ValueError(f"identify_arm must be {len(ARM_FIELDS)} numbers "
                         f"[{', '.join(ARM_FIELDS)}], got {arm}")
    p = LEARNER_DEFAULTS | dict(params)
    max_delay = float(p["identify_max_delay"])
    half = float(p["identify_half_window"])
    model = str(p.get("identify_model", "") or "")
    return IdentifierConfig(
        max_delay=max_delay, half_window=half,
        max_cost_ratio=float(p["identify_max_cost_ratio"]),
        use_velocity=bool(p["identify_use_velocity"]), use_effort=bool(p["identify_use_effort"]),
        torque_limits=tuple(float(v) for v in p["torque_limits"]),
        arm=model_parameters(model, "identify_model") if model else _arm_model(arm),
        buffer_seconds=max(1.0, max_delay + 4 * half))


def learner_config(params: dict[str, Any]) -> LearnerConfig:
    """The timing and episode settings (``LearnerConfig`` validates them)."""
    h = params["control_period"]
    if not h > 0:  # also NaN; before the division below
        raise ValueError(f"control_period must be > 0, got {h}")
    goal_pose = list(params.get("goal_pose") or ())
    n = len(params["joint_names"])
    if goal_pose and len(goal_pose) != n:
        raise ValueError(f"goal_pose must be empty (the pose 0) or {n} angles, one per joint "
                         f"of joint_names, got {goal_pose}")
    return LearnerConfig(
        identify=identifier_config(params),
        h=h, delay_source=params["delay_source"],
        fixed_delay_steps=params["fixed_delay_steps"],
        actuation_latency=params["actuation_latency"], echo_timeout=params["echo_timeout"],
        delay_window=params["delay_window"], effective_action=params["effective_action"],
        episode_steps=max(1, round(params["episode_duration"] / h)),
        end_on_goal=params["end_on_goal"], train=params["train"],
        augment_steps=params["augment_steps"], goal_angle=params["goal_angle"],
        goal_velocity=params["goal_velocity"], goal_pose=tuple(goal_pose),
        gap_tolerance=params["gap_tolerance"])


def loop_config(params: dict[str, Any]) -> LoopConfig:
    """The learner loop's settings (input checks, watchdog, resets, safety limits)."""
    return LoopConfig(joint_names=tuple(params["joint_names"]),
                      stamp_tolerance=params["stamp_tolerance"],
                      state_timeout=params["state_timeout"],
                      reset_timeout=params["reset_timeout"], reset=bool(params["reset_service"]),
                      position_limits=tuple(params.get("position_limits") or ()),
                      estimate_velocity=bool(params.get("estimate_velocity", False)),
                      continuous_joints=tuple(params.get("continuous_joints") or ()),
                      rearm_after_silence=bool(params.get("rearm_after_silence", False)),
                      max_torque_step=float(params.get("max_torque_step", 0.0)),
                      max_speed=float(params.get("max_speed", 0.0)))


def build_loop(params: dict[str, Any], io=None) -> LearnerLoop:
    """The learner and its loop (``io`` None: a replay), as the node builds them."""
    return LearnerLoop(build_learner(params), loop_config(params), io)


def build_learner(params: dict[str, Any]) -> LiveLearner:
    """``LiveLearner`` + ``TDAgent`` (tile-coded Q, Sec. IV-B) from the learner parameters."""
    if len(params["joint_names"]) != 2:
        raise ValueError(f"joint_names must name 2 joints, got {list(params['joint_names'])}")
    method = Method.parse(params["algorithm"])
    if params["state_widths"] not in STATE_WIDTHS:
        raise ValueError(f"state_widths must be 'pi' or 'paper', got "
                         f"{params['state_widths']!r}")
    config = learner_config(params)
    aug_m = config.augment_steps if method.augmented else 0
    q = paper_arm_q(aug_m, STATE_WIDTHS[params["state_widths"]],
                    table_size=int(params["table_size"]), action_grid=learner_torque_grid(params),
                    hybrid=method.hybrid, delay_steps=config.fixed_delay_steps,
                    previous=method.previous)
    agent = make_agent(q, method, alpha=params["alpha"], gamma=params["gamma"],
                       epsilon=params["epsilon"],
                       seed=None if params["seed"] < 0 else params["seed"])
    learner = LiveLearner(agent, config)
    learner.parameters = dict(params)  # what its checkpoints record (core/live/checkpoint.py)
    return learner


def warm_up(params: dict[str, Any], steps: int = 4) -> None:
    """Drive a scratch learner of the same kind (small table) through a few steps and an
    episode end, so that the jitted kernels are loaded before the first real observation: a
    node that skips this answers its first states ~10–15 ms late. The real learner is not
    touched."""
    scratch = build_learner(dict(params) | {"table_size": 2**10, "seed": 0})
    h = scratch.config.h
    x = np.zeros(4)
    for k in range(steps):
        d = scratch.observe(k * h, x)
        scratch.command_sent(d.stamp, k * h, k * h)
        scratch.echo(d.stamp, d.stamp + 0.5 * h)
        scratch.process((k + 1) * h)
    scratch.finish_episode(steps * h)
