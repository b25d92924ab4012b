"""Environments of the paper's experiments (ROS-free): the W-mazes and the two-link manipulator.

Importing this package registers them with Gymnasium when it is installed, so
``gymnasium.make("delay_rl_ros/TwoLinkArm-v0", delay_steps=0.74)`` or
``gymnasium.make("delay_rl_ros.core.envs:delay_rl_ros/LargeWMaze-v0")`` work.
"""

from delay_rl_ros.core.envs.delayed_arm import DelayedTwoLinkArmEnv
from delay_rl_ros.core.envs.two_link_arm import ArmParameters, TwoLinkArm
from delay_rl_ros.core.envs.wmaze import LARGE_WMAZE, WMAZE, DelayedGridMazeEnv, GridMaze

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

# The environments and their parameters; the jitted kernels (arm_derivatives, maze_step, ...)
# are imported from their modules, two_link_arm and wmaze.
__all__ = [
    "GYM_IDS", "LARGE_WMAZE", "WMAZE", "ArmParameters", "DelayedGridMazeEnv",
    "DelayedTwoLinkArmEnv", "GridMaze", "TwoLinkArm", "register_gymnasium_envs",
]
