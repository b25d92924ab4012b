"""Environments of the paper's experiments (ROS-free): the W-mazes and the two-link manipulator.

Importing this package registers them with Gymnasium when it is installed, so
``gymnasium.make("delay_rl_ros/TwoLinkArm-v0", delay_steps=0.74)`` or
``gymnasium.make("delay_rl_ros.core.envs:delay_rl_ros/LargeWMaze-v0")`` work.
"""

from delay_rl_ros.core.envs.delayed_arm import DelayedTwoLinkArmEnv
from delay_rl_ros.core.envs.two_link_arm import (
    ArmParameters,
    TwoLinkArm,
    arm_delayed_step,
    arm_derivatives,
    arm_in_goal,
    arm_integrate,
    arm_integrate_piecewise,
    arm_kinetic_energy,
    arm_reward,
    clamp_torque,
    torque_grid,
    wrap_angle,
)
from delay_rl_ros.core.envs.wmaze import (
    LARGE_WMAZE,
    WMAZE,
    DelayedGridMazeEnv,
    GridMaze,
    maze_step,
    optimal_total_trial_time,
    shortest_path_lengths,
)

GYM_IDS = {
    "delay_rl_ros/TwoLinkArm-v0": ("delay_rl_ros.core.envs.delayed_arm:DelayedTwoLinkArmEnv", {}),
    "delay_rl_ros/WMaze-v0": ("delay_rl_ros.core.envs.wmaze:DelayedGridMazeEnv", {"maze": WMAZE}),
    "delay_rl_ros/LargeWMaze-v0": ("delay_rl_ros.core.envs.wmaze:DelayedGridMazeEnv",
                                   {"maze": LARGE_WMAZE}),
}


def register_gymnasium_envs() -> bool:
    """Register the environments with Gymnasium (idempotent); False when it is not installed."""
    try:
        import gymnasium
    except ImportError:
        return False
    for env_id, (entry_point, kwargs) in GYM_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point, kwargs=kwargs)
    return True


register_gymnasium_envs()

__all__ = [
    "GYM_IDS",
    "LARGE_WMAZE",
    "WMAZE",
    "ArmParameters",
    "DelayedGridMazeEnv",
    "DelayedTwoLinkArmEnv",
    "GridMaze",
    "TwoLinkArm",
    "arm_delayed_step",
    "arm_derivatives",
    "arm_in_goal",
    "arm_integrate",
    "arm_integrate_piecewise",
    "arm_kinetic_energy",
    "arm_reward",
    "clamp_torque",
    "maze_step",
    "optimal_total_trial_time",
    "register_gymnasium_envs",
    "shortest_path_lengths",
    "torque_grid",
    "wrap_angle",
]
