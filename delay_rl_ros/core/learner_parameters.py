"""The live learner's parameters and how a learner is built from them: one place for the node,
learning from a bag and the benchmarks (so a bag replays into exactly the node's learner).

``LEARNER_PARAMETERS`` maps each ``learner_node`` ROS parameter to (default, description);
``build_learner`` turns a complete parameter dict into the ``LiveLearner`` + ``TDAgent`` pair.
Every check raises a one-line ``ValueError`` naming the parameter.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from delay_rl_ros.core.agents import Method, TDAgent
from delay_rl_ros.core.envs.two_link_arm import torque_grid
from delay_rl_ros.core.live_learner import LearnerConfig, LiveLearner
from delay_rl_ros.core.runs.arm import STATE_WIDTHS, paper_arm_q

LEARNER_PARAMETERS: dict[str, tuple[Any, str]] = {
    "algorithm": ("dSARSA(0.92)", "paper name: dSARSA(λ), SARSA(λ), dQ(λ), dQ(0), Q(λ), "
                                  "SARSA(λ)+aug"),
    "alpha": (0.4, "learning rate α (per tiling: α/16)"),
    "gamma": (0.98, "discount γ"),
    "epsilon": (0.05, "ε of the ε-greedy policy"),
    "seed": (-1, "agent RNG seed; -1 = random"),
    "control_period": (0.05, "h: the sampling period of joint_states (s)"),
    "delay_source": ("echo", "echo | estimate (no echo: receipt−stamp+compute+"
                             "actuation_latency) | fixed"),
    "fixed_delay_steps": (0.74, "τ used when delay_source is fixed"),
    "actuation_latency": (0.0, "added to the estimated delay without echo (s)"),
    "echo_timeout": (0.5, "a command not echoed within this is counted as lost (s)"),
    "delay_window": (21, "samples in the running median of the control delay"),
    "effective_action": ("measured", "measured (each command weighted by when it really "
                                     "acted) | median (eq. 9 with τ = median delay / h)"),
    "episode_duration": (3.0, "episode length (s)"),
    "goal_angle": (0.17, "eq. (14) goal region: |φ1|, |φ2| below this (rad)"),
    "goal_velocity": (0.2, "eq. (14) goal region: |φ̇1|, |φ̇2| below this (rad/s)"),
    "end_on_goal": (False, "also end an episode on entering the goal region"),
    "train": (True, "false: greedy policy only, no updates"),
    "augment_steps": (1, "previous actions in the augmented state (+aug methods)"),
    "state_widths": ("pi", "tile widths: pi (π/10 rad, π rad/s) or paper (1/12 rad, 1/6 rad/s)"),
    "table_size": (2**22, "weights in the tile-coding hash table"),
    "joint_names": (["joint1", "joint2"], "joint order of states and commands"),
    "torque_limits": ([1.5, 1.0], "torque grid range per joint: ±limit (Nm)"),
    "torque_steps": (5, "equidistant torques per joint in the grid (5: 5×5 actions)"),
    "qos_depth": (500, "queue depth of joint_states and actuation_echo: what arrives while the "
                       "learner is busy waits here (keep >= the sim's late_tick_window / h)"),
    "publish_ros2_control": (False, "also publish effort_controller/commands"),
    "reset_service": ("/sim_node/reset", "std_srvs/Trigger called between episodes; "
                                         "empty: none"),
    "checkpoint": ("", "checkpoint file: resumed from on start, written periodically"),
    "checkpoint_period": (30.0, "wall seconds between checkpoints, written in the background "
                                "(0: only at shutdown)"),
}

#: name → default of every learner parameter.
LEARNER_DEFAULTS: dict[str, Any] = {k: v[0] for k, v in LEARNER_PARAMETERS.items()}


def learner_torque_grid(params: dict[str, Any]) -> np.ndarray:
    """The action grid from ``torque_limits`` and ``torque_steps``."""
    limits = [float(v) for v in params["torque_limits"]]
    if len(limits) != 2 or not all(v > 0 for v in limits):
        raise ValueError(f"torque_limits must be 2 positive numbers, got {limits}")
    if params["torque_steps"] < 2:
        raise ValueError(f"torque_steps must be >= 2, got {params['torque_steps']}")
    return torque_grid(params["torque_steps"], tuple(limits))


def learner_config(params: dict[str, Any]) -> LearnerConfig:
    """The timing and episode settings (``LearnerConfig`` validates them)."""
    h = params["control_period"]
    if not h > 0:  # also NaN; before the division below
        raise ValueError(f"control_period must be > 0, got {h}")
    return LearnerConfig(
        h=h, delay_source=params["delay_source"],
        fixed_delay_steps=params["fixed_delay_steps"],
        actuation_latency=params["actuation_latency"], echo_timeout=params["echo_timeout"],
        delay_window=params["delay_window"], effective_action=params["effective_action"],
        episode_steps=max(1, round(params["episode_duration"] / h)),
        end_on_goal=params["end_on_goal"], train=params["train"],
        augment_steps=params["augment_steps"], goal_angle=params["goal_angle"],
        goal_velocity=params["goal_velocity"])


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
                    table_size=int(params["table_size"]), action_grid=learner_torque_grid(params))
    agent = TDAgent(q, method, alpha=params["alpha"], gamma=params["gamma"],
                    epsilon=params["epsilon"],
                    seed=None if params["seed"] < 0 else params["seed"])
    return LiveLearner(agent, config)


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
