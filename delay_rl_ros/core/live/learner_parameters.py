"""How a learner is built from its parameters (``core.live.parameters.LearnerParameters``, the
one typed, validated set): one place for the node, learning from a bag, ``train arm`` and the
benchmarks (so a bag replays into exactly the node's learner).

``build_learner`` turns the parameters (a ``LearnerParameters`` or a mapping of them) into the
``LiveLearner`` + ``TDAgent`` pair, ``build_loop`` adds the loop. The tiles, torque grid and
goal test are those of the parameters' arm description (``LearnerParameters.arm``), for any
number of joints. The parameter table and its readers are re-exported from
``core.live.parameters``, where they are defined.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from delay_rl_ros.core.envs.two_link_arm import ArmParameters
from delay_rl_ros.core.identification.delay_identification import IdentifierConfig, ModelParameters
from delay_rl_ros.core.learning.agents import Method, check_rate, make_agent
from delay_rl_ros.core.learning.q_functions import HybridTileQ
from delay_rl_ros.core.live.learner_loop import LearnerLoop, LoopConfig
from delay_rl_ros.core.live.live_learner import LearnerConfig, LiveLearner
from delay_rl_ros.core.live.parameter_files import (  # noqa: F401 - re-exported
    coerce_parameter,
    command_line_overrides,
    load_learner_parameters,
    parse_override,
)
from delay_rl_ros.core.live.parameters import (  # noqa: F401 - the table, re-exported
    ARM_FIELDS,
    ARM_FIELDS_DEFAULT,
    LEARNER_DEFAULTS,
    LEARNER_PARAMETERS,
    LEARNER_RANGES,
    LearnerParameters,
)

#: The learner parameters that may change while the node runs → the check start-up applies too
#: (``TDAgent``'s); ``LiveLearner.apply_live_parameters`` applies them. All others are
#: read-only at run time: the tile coding, grid, timing and delay model fix the weights' meaning.
LIVE_LEARNER_PARAMETERS: dict[str, Callable[[Any], Any]] = {
    "alpha": lambda v: check_rate("alpha", v, 0.0, math.inf, low_open=True),
    "epsilon": lambda v: check_rate("epsilon", v, 0.0, 1.0),
    "train": bool,  # typed bool: rclpy refuses anything else
}


def _typed(params: Any) -> LearnerParameters:
    return LearnerParameters.from_dict(params)


def learner_torque_grid(params: Any) -> np.ndarray:
    """The action grid (torque_steps^n rows): the parameters' arm's."""
    return _typed(params).arm().torque_grid()


def _arm_model(values) -> ArmParameters:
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


def identifier_config(params: Any) -> IdentifierConfig:
    """The delay identification's settings (``delay_source: identify``)."""
    p = _typed(params)
    return IdentifierConfig(
        max_delay=p.identify_max_delay, half_window=p.identify_half_window,
        max_cost_ratio=p.identify_max_cost_ratio,
        use_velocity=p.identify_use_velocity, use_effort=p.identify_use_effort,
        # the identification fits the two-link arm (``delay_source: identify`` needs 2 joints)
        torque_limits=p.torque_limits if p.n_joints == 2 else IdentifierConfig.torque_limits,
        arm=(model_parameters(p.identify_model, "identify_model") if p.identify_model
             else _arm_model(p.identify_arm)),
        buffer_seconds=max(1.0, p.identify_max_delay + 4 * p.identify_half_window))


def learner_config(params: Any) -> LearnerConfig:
    """The timing and episode settings (``LearnerConfig`` validates them)."""
    p = _typed(params)
    return LearnerConfig(
        identify=identifier_config(p),
        h=p.control_period, delay_source=p.delay_source,
        fixed_delay_steps=p.fixed_delay_steps,
        actuation_latency=p.actuation_latency, echo_timeout=p.echo_timeout,
        delay_window=p.delay_window, effective_action=p.effective_action,
        episode_steps=max(1, round(p.episode_duration / p.control_period)),
        end_on_goal=p.end_on_goal, train=p.train,
        augment_steps=p.augment_steps, goal_angle=p.goal_angle,
        goal_velocity=p.goal_velocity, goal_pose=p.goal_pose,
        gap_tolerance=p.gap_tolerance)


def loop_config(params: Any) -> LoopConfig:
    """The learner loop's settings (input checks, watchdog, resets, safety limits)."""
    p = _typed(params)
    return LoopConfig(joint_names=p.joint_names, stamp_tolerance=p.stamp_tolerance,
                      state_timeout=p.state_timeout, reset_timeout=p.reset_timeout,
                      reset=bool(p.reset_service), position_limits=p.position_limits,
                      estimate_velocity=p.estimate_velocity,
                      continuous_joints=p.continuous_joints,
                      rearm_after_silence=p.rearm_after_silence,
                      max_torque_step=p.max_torque_step, max_speed=p.max_speed)


def build_loop(params: Any, io=None) -> LearnerLoop:
    """The learner and its loop (``io`` None: a replay), as the node builds them."""
    p = _typed(params)
    return LearnerLoop(build_learner(p), loop_config(p), io)


def learner_q(params: Any):
    """The learner's tile-coded Q: the arm description's tiles and grid (for the paper's arm
    ``runs.arm.paper_arm_q``'s, bit for bit), augmented by ``augment_steps`` previous actions
    for the +aug methods, both codings in one table for the hybrid."""
    p = _typed(params)
    method = Method.parse(p.algorithm)
    arm = p.arm()
    aug_m = p.augment_steps if method.augmented else 0
    if method.hybrid:
        if aug_m < 1:
            raise ValueError(f"the hybrid needs >= 1 previous action in its state, got {aug_m}")
        return HybridTileQ(arm.q_function(0, table_size=p.table_size),
                           arm.q_function(aug_m, table_size=p.table_size), p.fixed_delay_steps,
                           method.previous)
    return arm.q_function(aug_m, table_size=p.table_size)


def build_learner(params: Any) -> LiveLearner:
    """``LiveLearner`` + ``TDAgent`` (tile-coded Q, Sec. IV-B) from the learner parameters."""
    p = _typed(params)
    method = Method.parse(p.algorithm)
    config = learner_config(p)
    agent = make_agent(learner_q(p), method, alpha=p.alpha, gamma=p.gamma, epsilon=p.epsilon,
                       seed=None if p.seed < 0 else p.seed)
    learner = LiveLearner(agent, config, p.arm())
    learner.parameters = p  # what its checkpoints record (core/live/checkpoint.py)
    return learner


def warm_up(params: Any, steps: int = 4) -> None:
    """Drive a scratch learner of the same kind (small table) through a few steps and an
    episode end, so that the jitted kernels are loaded before the first real observation: a
    node that skips this answers its first states ~10–15 ms late. The real learner is not
    touched."""
    scratch = build_learner(_typed(params).with_changes(table_size=2**10, seed=0))
    h = scratch.config.h
    x = np.zeros(2 * scratch.grid.shape[1])
    for k in range(steps):
        d = scratch.observe(k * h, x)
        scratch.command_sent(d.stamp, k * h, k * h)
        scratch.echo(d.stamp, d.stamp + 0.5 * h)
        scratch.process((k + 1) * h)
    scratch.finish_episode(steps * h)
