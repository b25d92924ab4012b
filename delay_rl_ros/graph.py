"""The closed-loop node graph, described once for ``delay-rl bringup`` and the launch file.

::

    sim_node ── joint_states ──────────────────────────────► learner_node
       ▲   └─── actuation_echo ────────────────────────────►     │
       │                                                         │ command_undelayed
       └── command ◄── cmd_delay (delay_node: delay, jitter) ◄───┘
    recorder_node (optional): every topic → bag
    foxglove_node (optional): every topic → Foxglove WebSocket clients (a best-effort reader)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from delay_rl_ros.ros_env import PACKAGE_ROOT

PACKAGE = "delay_rl_ros"


@dataclass(frozen=True)
class NodeSpec:
    """One node of the graph: executable, node name, parameters file, overrides, remaps."""

    executable: str
    name: str
    params_file: Path | None = None
    parameters: dict = field(default_factory=dict)
    remappings: dict = field(default_factory=dict)

    def ros_args(self) -> list[str]:
        """The ``--ros-args`` part of the command line that starts this node."""
        args = ["-r", f"__node:={self.name}"]
        if self.params_file is not None:
            args += ["--params-file", str(self.params_file)]
        for key, value in self.parameters.items():
            args += ["-p", f"{key}:={_param_text(value)}"]
        for src, dst in self.remappings.items():
            args += ["-r", f"{src}:={dst}"]
        return args


def _param_text(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f"'{value}'"
    return repr(value)


def share_dir(folder: str) -> Path:
    """``share/delay_rl_ros/<folder>`` when installed with colcon, else the source tree's."""
    try:
        from ament_index_python.packages import get_package_share_directory

        installed = Path(get_package_share_directory(PACKAGE)) / folder
        if installed.is_dir():
            return installed
    except Exception:  # noqa: BLE001 - not in an ament index: use the source tree
        pass
    return PACKAGE_ROOT.parent / folder


def config_dir() -> Path:
    """``share/delay_rl_ros/config`` when installed with colcon, else the source tree's."""
    return share_dir("config")


def closed_loop_graph(delay: float = 0.037, jitter: float = 0.0, real_time_factor: float = 1.0,
                      algorithm: str = "dSARSA(0.92)", record: str | None = None,
                      seed: int = -1, learner_parameters: dict | None = None,
                      sim_parameters: dict | None = None, monitors: int = 0,
                      foxglove: dict | None = None) -> list[NodeSpec]:
    """The nodes of the closed loop with ``delay`` (± ``jitter``) s on the command path;
    with ``foxglove`` (its parameters, e.g. ``{"port": 8765}``) also the live view's node.

    The sim begins the run once the learner, the recorder (when recording) and ``monitors``
    further readers (bringup's status node) read its states and echoes: DDS gives a reader
    that matches late none of what was sent before, so none of them misses the first ones.
    """
    if not delay >= 0:
        raise ValueError(f"--delay must be >= 0, got {delay}")
    if not jitter >= 0:
        raise ValueError(f"--jitter must be >= 0, got {jitter}")
    if not real_time_factor > 0:
        raise ValueError(f"--real-time-factor must be > 0, got {real_time_factor}")
    cfg = config_dir()
    sim_time = {"use_sim_time": True} if real_time_factor != 1.0 else {}
    nodes = [
        NodeSpec("sim_node", "sim_node", cfg / "sim_node.yaml",
                 {"real_time_factor": float(real_time_factor), "seed": seed,
                  "wait_for_subscribers": 1 + bool(record) + (foxglove is not None) + monitors}
                 | (sim_parameters or {})),
        NodeSpec("delay_node", "cmd_delay", None,
                 {"input_topic": "command_undelayed", "output_topic": "command",
                  "type": "sensor_msgs/msg/JointState", "delay": float(delay),
                  "jitter": float(jitter), "seed": seed} | sim_time),
        NodeSpec("learner_node", "learner_node", cfg / "learner_node.yaml",
                 {"algorithm": algorithm, "seed": seed} | sim_time | (learner_parameters or {}),
                 {"command": "command_undelayed"}),
    ]
    if record:
        nodes.append(NodeSpec("recorder_node", "recorder_node", cfg / "recorder_node.yaml",
                              {"output": str(record)} | sim_time))
    if foxglove is not None:
        nodes.append(NodeSpec("foxglove_node", "foxglove_node", cfg / "foxglove_node.yaml",
                              dict(foxglove)))
    return nodes
