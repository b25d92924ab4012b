"""The closed-loop node graph, described once for ``delay-rl bringup`` and the launch file.

::

    sim_node ── joint_states ──────────────────────────────► learner_node
       ▲   └─── actuation_echo ────────────────────────────►     │
       │                                                         │ command_undelayed
       └── command ◄── cmd_delay (delay_node: delay, jitter) ◄───┘
    recorder_node (optional): every topic → bag
    equalize (optional): cmd_delay also holds each command to its state's stamp + D
    foxglove_node (optional): every topic → Foxglove WebSocket clients (a best-effort reader)
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from delay_rl_ros.core.envs.two_link_arm import DEFAULT_H, PAPER_DELAY
from delay_rl_ros.core.timing.equalizer import (
    check_learner_tau,
    check_target_reachable,
    parse_equalize,
)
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
    namespace: str = ""

    def ros_args(self) -> list[str]:
        """The ``--ros-args`` part of the command line that starts this node."""
        args = ["-r", f"__node:={self.name}"]
        if self.namespace:
            args += ["-r", f"__ns:={self.namespace}"]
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
    """``share/delay_rl_ros/<folder>``: the ament index's (colcon), else the source tree's,
    else a venv's (``pip install .``)."""
    try:
        from ament_index_python.packages import get_package_share_directory

        installed = Path(get_package_share_directory(PACKAGE)) / folder
        if installed.is_dir():
            return installed
    except Exception:  # noqa: BLE001 - not in an ament index: use the source tree
        pass
    venv = Path(sys.prefix) / "share" / PACKAGE / folder  # `pip install .` into a venv
    source = PACKAGE_ROOT.parent / folder
    return source if source.is_dir() or not venv.is_dir() else venv


def config_dir() -> Path:
    """``share/delay_rl_ros/config`` when installed (colcon, a venv), else the source tree's."""
    return share_dir("config")


#: what the learner and the controllers call the topics of a ros2_control arm
ROS2_CONTROL_COMMANDS = "effort_controller/commands"  # the learner's Float64MultiArray output


def real_arm_graph(params_file: str | Path | None = None, namespace: str = "",
                   command_topic: str = "/effort_controller/commands",
                   joint_states_topic: str = "/joint_states", use_sim_time: bool = False,
                   record: bool = True, bag: str = "", equalize: str = "off") -> list[NodeSpec]:
    """learner_node (and recorder_node) next to a ros2_control arm (docs/REAL_ARM.md).

    ``params_file``: the learner's parameters (default ``config/real_arm.yaml``); the same file
    goes to ``delay-rl train arm --params-file`` so the checkpoint matches. The learner's
    ``effort_controller/commands`` is remapped to ``command_topic`` (the effort controller's
    ``<name>/commands``) and its ``joint_states`` to ``joint_states_topic``; both nodes run in
    ``namespace``. The recorder records every topic (``bag``: its folder, empty = a dated one),
    so the run can be analysed and learned from later (``learn-from-bag``).

    ``equalize`` (``off`` or a fixed D in seconds): a delay node (``cmd_equalizer``) between
    the learner's stamped ``command`` and the controller holds each command to its state's
    stamp + D and publishes its effort as the controller's Float64MultiArray; the learner is
    told τ = D/h (``delay_source: fixed``) and no longer publishes the array itself. Only a
    fixed D: without an echo the learner could not follow an adapting one."""
    for name, topic in (("command_topic", command_topic),
                        ("joint_states_topic", joint_states_topic)):
        if not topic or any(c.isspace() for c in topic):
            raise ValueError(f"{name} must be a topic name, got {topic!r}")
    cfg = config_dir()
    sim_time = {"use_sim_time": True} if use_sim_time else {}
    learner_file = Path(params_file) if params_file else cfg / "real_arm.yaml"
    mode, target, _ = parse_equalize(equalize)
    if mode == "quantile":
        raise ValueError("equalize: the real arm takes a fixed D in seconds only (no echo: the "
                         f"learner could not follow an adapting D), got {equalize!r}")
    if mode == "off":
        learner = NodeSpec("learner_node", "learner_node", learner_file,
                           {"publish_ros2_control": True} | sim_time,
                           {ROS2_CONTROL_COMMANDS: command_topic,
                            "joint_states": joint_states_topic}, namespace)
        nodes = [learner]
    else:
        file_params = _learner_file_parameters(learner_file)
        h = float(file_params.get("control_period", DEFAULT_H))
        if file_params.get("delay_source") == "fixed":
            check_learner_tau(mode, target, h, file_params)
        learner = NodeSpec("learner_node", "learner_node", learner_file,
                           {"publish_ros2_control": False, "delay_source": "fixed",
                            "fixed_delay_steps": target / h} | sim_time,
                           {"command": "command_unequalized",
                            "joint_states": joint_states_topic}, namespace)
        equalizer = NodeSpec("delay_node", "cmd_equalizer", None,
                             {"input_topic": "command_unequalized",
                              "output_topic": command_topic,
                              "type": "sensor_msgs/msg/JointState", "equalize": "fixed",
                              "equalize_target": target,
                              "output_format": "float64_multi_array",
                              "thread_priority": EQUALIZER_PRIORITY,
                              "qos_depth": COMMAND_HISTORY} | sim_time, {}, namespace)
        nodes = [learner, equalizer]
    if record:
        nodes.append(NodeSpec("recorder_node", "recorder_node", cfg / "recorder_node.yaml",
                              ({"output": str(bag)} if bag else {}) | sim_time, {}, namespace))
    return nodes


#: SCHED_FIFO priority of an equalizing delay node's release thread (its accuracy is the
#: release's; the sim's tick thread runs at 50)
EQUALIZER_PRIORITY = 50


def equalizer_parameters(equalize: str, learner: dict, minimum: float | None = None
                         ) -> tuple[dict, dict]:
    """(delay node parameters, learner parameters) of ``--equalize`` (``off`` | seconds |
    ``pNN``): the equalizer's mode and target, and the learner told D: a fixed D as
    ``delay_source: fixed`` with τ = D/h, a quantile one as ``effective_action: median`` (τ
    from the running median of the echoed delay, which the equalizer holds at D). One-line
    ValueError for a target below ``minimum`` (the injected delay's) or a learner told another
    τ (``learner``: the parameters the user gave it)."""
    mode, target, quantile = parse_equalize(equalize)
    if mode == "off":
        return {}, {}
    h = float(learner.get("control_period", DEFAULT_H))
    check_learner_tau(mode, target, h, learner)
    node = {"equalize": mode, "equalize_quantile": quantile,
            "thread_priority": EQUALIZER_PRIORITY}
    if mode == "fixed":
        if minimum is not None:
            check_target_reachable(target, minimum, "the injected delay − jitter")
        node["equalize_target"] = target
        told = {"delay_source": "fixed", "fixed_delay_steps": target / h}
    else:
        if learner.get("effective_action", "median") != "median":
            raise ValueError("a quantile equalizer's D adapts: the learner follows it with "
                             "effective_action median (τ from the echoed delay), not "
                             f"{learner['effective_action']!r}")
        told = {"effective_action": "median"}
    return node, {k: v for k, v in told.items() if k not in learner}


#: KEEP_LAST depth of the command path (the learner's writer, the delay node's reader and
#: writer): a reliable keep-last writer overwrites what a starved reader has not acknowledged
#: once this many newer commands exist (10 lost 16 commands of a recorded run with both cores
#: busy, 2026-12-18).
COMMAND_HISTORY = 100


def closed_loop_graph(delay: float = PAPER_DELAY, jitter: float = 0.0,
                      real_time_factor: float = 1.0,
                      algorithm: str = "dSARSA(0.92)", record: str | None = None,
                      seed: int = -1, learner_parameters: dict | None = None,
                      sim_parameters: dict | None = None, monitors: int = 0,
                      foxglove: dict | None = None, equalize: str = "off") -> list[NodeSpec]:
    """The nodes of the closed loop with ``delay`` (± ``jitter``) s on the command path;
    with ``foxglove`` (its parameters, e.g. ``{"port": 8765}``) also the live view's node;
    ``equalize`` (``off`` | D in seconds | ``p90``, ``p99``, …): the delay node also holds each
    command to its state's stamp + D, and the learner is told D (``equalizer_parameters``).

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
    eq_node, eq_learner = equalizer_parameters(equalize, dict(learner_parameters or {}),
                                               max(0.0, delay - jitter))
    nodes = [
        NodeSpec("sim_node", "sim_node", cfg / "sim_node.yaml",
                 {"real_time_factor": float(real_time_factor), "seed": seed,
                  "wait_for_subscribers": 1 + bool(record) + (foxglove is not None) + monitors}
                 | (sim_parameters or {})),
        NodeSpec("delay_node", "cmd_delay", None,
                 {"input_topic": "command_undelayed", "output_topic": "command",
                  "type": "sensor_msgs/msg/JointState", "delay": float(delay),
                  "jitter": float(jitter), "seed": seed,
                  # 1 s of commands at 5x: a relay starved of CPU loses none of them
                  "qos_depth": COMMAND_HISTORY} | eq_node | sim_time),
        NodeSpec("learner_node", "learner_node", cfg / "learner_node.yaml",
                 {"algorithm": algorithm, "seed": seed, "rearm_after_silence": True} | sim_time
                 | eq_learner | (learner_parameters or {}),  # a restarted sim: learning goes on
                 {"command": "command_undelayed"}),
    ]
    if record:
        nodes.append(NodeSpec("recorder_node", "recorder_node", cfg / "recorder_node.yaml",
                              {"output": str(record)} | sim_time))
    if foxglove is not None:
        nodes.append(NodeSpec("foxglove_node", "foxglove_node", cfg / "foxglove_node.yaml",
                              dict(foxglove)))
    return nodes


def _learner_file_parameters(path: Path) -> dict:
    """The learner's ros__parameters in a params file (``/**`` or ``learner_node``); {} when
    it cannot be read (the node reports that one)."""
    import yaml

    try:
        doc = yaml.safe_load(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError):
        return {}
    out: dict = {}
    for key in ("/**", "learner_node"):
        section = doc.get(key) if isinstance(doc, dict) else None
        if isinstance(section, dict):
            out |= section.get("ros__parameters") or {}
    return out


def launch_description(arguments: dict[str, tuple[str, str]],
                       make_graph: Callable[[dict[str, str]], list[NodeSpec]]):
    """A launch file's ``LaunchDescription``: ``arguments`` (name → (default, description))
    declared, and one ``launch_ros`` Node per ``NodeSpec`` of ``make_graph(values)``, with
    ``values`` the arguments as given. The launch files only choose their graph (``launch`` is
    imported here, when a launch file runs, never by the package otherwise)."""
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    def nodes(context):
        values = {name: LaunchConfiguration(name).perform(context) for name in arguments}
        return [Node(package=PACKAGE, executable=spec.executable, name=spec.name,
                     namespace=spec.namespace, output="screen",
                     parameters=([str(spec.params_file)] if spec.params_file else [])
                     + [spec.parameters],
                     remappings=list(spec.remappings.items()))
                for spec in make_graph(values)]

    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=doc)
         for name, (default, doc) in arguments.items()] + [OpaqueFunction(function=nodes)])
