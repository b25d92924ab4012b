"""launch/real_arm.launch.py and the graph behind it (``graph.real_arm_graph``).

``launch``/``launch_ros`` are not installable here (docs/DESIGN.md §5), so the launch file runs
against stand-ins that record what it asks for: its arguments, and the nodes with their
namespace, parameters files, parameters and remaps for given argument values."""

from __future__ import annotations

import importlib.util
import sys
import types
from pathlib import Path

import pytest

from delay_rl_ros.core.live.learner_parameters import load_learner_parameters
from delay_rl_ros.graph import ROS2_CONTROL_COMMANDS, config_dir, real_arm_graph

REPO = Path(__file__).resolve().parents[1]


class _Recorded:
    def __init__(self, *args, **kwargs) -> None:
        self.args, self.kwargs = args, kwargs


class _Config:
    def __init__(self, name: str) -> None:
        self.name = name

    def perform(self, context: dict) -> str:
        return context[self.name]


def _launch_file(monkeypatch):
    launch = types.ModuleType("launch")
    launch.LaunchDescription = lambda entities: list(entities)
    actions = types.ModuleType("launch.actions")
    actions.DeclareLaunchArgument = _Recorded
    actions.OpaqueFunction = _Recorded
    subst = types.ModuleType("launch.substitutions")
    subst.LaunchConfiguration = _Config
    launch_ros = types.ModuleType("launch_ros")
    ros_actions = types.ModuleType("launch_ros.actions")
    ros_actions.Node = _Recorded
    for name, module in (("launch", launch), ("launch.actions", actions),
                         ("launch.substitutions", subst), ("launch_ros", launch_ros),
                         ("launch_ros.actions", ros_actions)):
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location("real_arm_launch",
                                                  REPO / "launch" / "real_arm.launch.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _launched(monkeypatch, **given) -> list[dict]:
    ld = _launch_file(monkeypatch).generate_launch_description()
    declared = {a.args[0]: a.kwargs["default_value"] for a in ld if "default_value" in a.kwargs}
    assert {"params_file", "namespace", "use_sim_time", "command_topic",
            "joint_states_topic"} <= set(declared)
    opaque = next(a for a in ld if "function" in a.kwargs)
    return [n.kwargs for n in opaque.kwargs["function"](declared | given)]


def test_the_launch_file_remaps_namespaces_and_passes_the_params_file(monkeypatch, tmp_path):
    params = tmp_path / "my_arm.yaml"
    params.write_text("/**:\n  ros__parameters:\n    joint_names: [a, b]\n")
    nodes = _launched(monkeypatch, params_file=str(params), namespace="arm1",
                      command_topic="/arm1/my_effort_controller/commands",
                      joint_states_topic="/arm1/joint_states", use_sim_time="true",
                      checkpoint="/tmp/x.ckpt", train="false")
    learner, recorder = nodes
    assert learner["executable"] == "learner_node" and learner["namespace"] == "arm1"
    assert learner["parameters"][0] == str(params)
    assert learner["parameters"][1] == {"publish_ros2_control": True, "use_sim_time": True,
                                        "checkpoint": "/tmp/x.ckpt", "train": False}
    assert dict(learner["remappings"]) == {
        ROS2_CONTROL_COMMANDS: "/arm1/my_effort_controller/commands",
        "joint_states": "/arm1/joint_states"}
    assert recorder["executable"] == "recorder_node" and recorder["namespace"] == "arm1"
    assert recorder["parameters"][1] == {"use_sim_time": True}


def test_the_launch_defaults_are_the_installed_real_arm_file_and_a_recorder(monkeypatch):
    nodes = _launched(monkeypatch)
    assert [n["executable"] for n in nodes] == ["learner_node", "recorder_node"]
    assert Path(nodes[0]["parameters"][0]) == config_dir() / "real_arm.yaml"
    assert dict(nodes[0]["remappings"])[ROS2_CONTROL_COMMANDS] == "/effort_controller/commands"
    assert nodes[0]["namespace"] == "" and "use_sim_time" not in nodes[0]["parameters"][1]
    assert len(_launched(monkeypatch, record="false", bag="")) == 1
    with pytest.raises(ValueError, match="true or false"):
        _launched(monkeypatch, record="yes")


def test_the_graph_without_launch_gives_the_same_command_line():
    learner, recorder = real_arm_graph(namespace="/arm1", bag="out/run1")
    args = learner.ros_args()
    assert args[:4] == ["-r", "__node:=learner_node", "-r", "__ns:=/arm1"]
    assert f"{ROS2_CONTROL_COMMANDS}:=/effort_controller/commands" in args
    assert recorder.parameters == {"output": "out/run1"}
    with pytest.raises(ValueError, match="command_topic"):
        real_arm_graph(command_topic="my topic")


def test_the_real_arm_parameters_are_the_learner_s_and_match_real_arm_md():
    params, warnings = load_learner_parameters(config_dir() / "real_arm.yaml")
    assert warnings == []
    assert params["publish_ros2_control"] and params["reset_service"] == ""
    assert params["delay_source"] == "identify" and params["torque_limits"] == [0.6, 0.4]
    text = (REPO / "docs" / "REAL_ARM.md").read_text()
    section = text[text.index("### Learning in `identify` mode"):text.index("## 4.")]
    train = section[section.index("delay-rl train arm"):section.index("--out arm.ckpt")]
    deploy = section[section.index("real_arm.launch.py"):]
    assert "--params-file ~/my_arm.yaml" in train  # the file §2 copies from real_arm.yaml
    assert "params_file:=$HOME/my_arm.yaml" in deploy.split("\n")[0]
    assert "cp $(ros2 pkg prefix delay_rl_ros)/share/delay_rl_ros/config/real_arm.yaml " \
        "~/my_arm.yaml" in text
    assert "-r effort_controller/commands:=" in text  # the command topic remap, shown
    assert "learn-from-bag bags/sample/ros2_control --out" in " ".join(text.split())


def test_bringup_reads_a_slash_star_params_file_into_the_run_s_learner_parameters(tmp_path):
    """The shipped files are keyed ``/**``; bringup's learner_parameters.yaml (learn-from-bag
    --params-file) still carries their values, under ``/**`` too."""
    import yaml

    from delay_rl_ros.bringup.results import write_learner_parameters
    from delay_rl_ros.graph import NodeSpec

    spec = NodeSpec("learner_node", "learner_node", config_dir() / "real_arm.yaml",
                    {"seed": 3, "use_sim_time": True})
    write_learner_parameters(tmp_path / "p.yaml", spec)
    values = yaml.safe_load((tmp_path / "p.yaml").read_text())["/**"]["ros__parameters"]
    assert values["torque_limits"] == [0.6, 0.4] and values["seed"] == 3
    assert "use_sim_time" not in values
    params, _ = load_learner_parameters(tmp_path / "p.yaml")
    assert params["joint_names"] == ["shoulder_joint", "elbow_joint"]


def test_the_launch_switch_equalize_puts_an_equalizer_before_the_controller(monkeypatch):
    learner, equalizer, recorder = _launched(monkeypatch, equalize="0.06")
    assert equalizer["executable"] == "delay_node" and equalizer["name"] == "cmd_equalizer"
    p = equalizer["parameters"][-1]
    assert (p["equalize"], p["equalize_target"], p["output_format"]) == (
        "fixed", 0.06, "float64_multi_array")
    assert p["input_topic"] == "command_unequalized"
    assert p["output_topic"] == "/effort_controller/commands"
    lp = learner["parameters"][1]
    assert lp["publish_ros2_control"] is False  # the equalizer publishes the array
    assert lp["delay_source"] == "fixed" and lp["fixed_delay_steps"] == pytest.approx(1.2)
    assert dict(learner["remappings"])["command"] == "command_unequalized"
    assert recorder["executable"] == "recorder_node"
    with pytest.raises(ValueError, match="fixed D in seconds only"):
        _launched(monkeypatch, equalize="p99")


def test_the_real_arm_equalizer_refuses_a_params_file_telling_another_tau(tmp_path):
    params = tmp_path / "arm.yaml"
    params.write_text("/**:\n  ros__parameters:\n    delay_source: fixed\n"
                      "    fixed_delay_steps: 0.74\n    control_period: 0.05\n")
    real_arm_graph(params_file=params, equalize="0.037")
    with pytest.raises(ValueError, match="learner is told τ = 0.74") as exc:
        real_arm_graph(params_file=params, equalize="0.06")
    assert "\n" not in str(exc.value)


def test_the_closed_loop_switch_equalize_tells_the_learner_d():
    from delay_rl_ros.graph import closed_loop_graph

    nodes = {n.name: n for n in closed_loop_graph(jitter=0.01, equalize="0.05")}
    assert nodes["cmd_delay"].parameters["equalize"] == "fixed"
    assert nodes["cmd_delay"].parameters["equalize_target"] == 0.05
    assert nodes["learner_node"].parameters["delay_source"] == "fixed"
    assert nodes["learner_node"].parameters["fixed_delay_steps"] == pytest.approx(1.0)
    nodes = {n.name: n for n in closed_loop_graph(jitter=0.01, equalize="p90")}
    assert nodes["cmd_delay"].parameters["equalize_quantile"] == pytest.approx(0.9)
    assert nodes["learner_node"].parameters["effective_action"] == "median"
    off = {n.name: n for n in closed_loop_graph(jitter=0.01)}
    assert "equalize" not in off["cmd_delay"].parameters


@pytest.mark.parametrize("kwargs, named", [
    (dict(jitter=0.01, equalize="0.02"), "below the minimum delay 27.000 ms"),
    (dict(equalize="p100"), "strictly between 0 and 1"),
    (dict(equalize="q0"), "strictly between 0 and 1"),
    (dict(equalize="0.05", learner_parameters={"delay_source": "fixed",
                                                "fixed_delay_steps": 0.74}), "told τ = 0.74"),
    (dict(equalize="p99", learner_parameters={"delay_source": "fixed",
                                               "fixed_delay_steps": 0.74}), "adapts"),
    (dict(equalize="p99", learner_parameters={"effective_action": "measured"}), "adapts"),
])
def test_bad_equalizer_input_to_the_closed_loop_is_one_line(kwargs, named):
    from delay_rl_ros.graph import closed_loop_graph

    with pytest.raises(ValueError, match=named) as exc:
        closed_loop_graph(**kwargs)
    assert "\n" not in str(exc.value)
