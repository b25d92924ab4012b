"""Running the closed loop as node processes (``delay-rl bringup``, the main job, ``bench
live``): node processes, the monitor node, one run's session, its CSV/PNG results."""

from delay_rl_ros.bringup.monitor import LoopError, Monitor
from delay_rl_ros.bringup.node_processes import Processes, executable_command, node_command
from delay_rl_ros.bringup.results import write_learner_parameters, write_results
from delay_rl_ros.bringup.session import (
    RECORDED_FROM_THE_START,
    START_ORDER,
    STOP_SIGNALS,
    LoopRun,
    run_loop,
)

__all__ = ["LoopError", "LoopRun", "Monitor", "Processes", "RECORDED_FROM_THE_START",
           "START_ORDER", "STOP_SIGNALS", "executable_command", "node_command",
           "run_loop",
           "write_learner_parameters", "write_results"]
