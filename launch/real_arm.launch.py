"""ros2 launch delay_rl_ros real_arm.launch.py [params_file:=my_arm.yaml] [namespace:=arm]
    [command_topic:=/effort_controller/commands] [joint_states_topic:=/joint_states]
    [use_sim_time:=false] [record:=true] [bag:=BAG] [checkpoint:=CKPT] [train:=true]
    [equalize:=off|0.06]

learner_node and recorder_node next to a ros2_control arm (docs/REAL_ARM.md), from
``delay_rl_ros.graph.real_arm_graph``: the learner's ``effort_controller/commands`` remapped to
``command_topic`` (your effort controller's ``<name>/commands``), its ``joint_states`` to
``joint_states_topic``, both nodes in ``namespace``. Give ``delay-rl train arm --params-file``
the same ``params_file``: the learner refuses a checkpoint trained for other parameters.
With ``equalize:=D`` (seconds) a delay node between the learner and the controller holds each
command to its state's stamp + D (late ones go at once, counted in /diagnostics) and the
learner is told τ = D/h. Start the controller manager (and its controllers) yourself, with the
drives' own command watchdog on (docs/REAL_ARM.md, "What no software can do").
"""

import dataclasses

from delay_rl_ros.graph import config_dir, launch_description, real_arm_graph

ARGUMENTS = {
    "params_file": (str(config_dir() / "real_arm.yaml"),
                    "the learner's parameters (/**: ros__parameters); the file training used"),
    "namespace": ("", "namespace of the learner and the recorder"),
    "command_topic": ("/effort_controller/commands",
                      "the effort controller's command topic (std_msgs/Float64MultiArray)"),
    "joint_states_topic": ("/joint_states", "joint_state_broadcaster's topic"),
    "use_sim_time": ("false", "true: follow /clock (a simulated arm)"),
    "record": ("true", "also run recorder_node (every topic into a bag)"),
    "bag": ("", "the recorder's bag folder (empty: bags/rosbag2_<date>)"),
    "checkpoint": ("", "resume from / save to this checkpoint (empty: the params file's)"),
    "train": ("", "true | false (greedy, no updates); empty: the params file's"),
    "equalize": ("off", "off, or D in seconds: hold each command to its state's stamp + D "
                        "(a play-back buffer before the controller); the learner is told "
                        "tau = D/h"),
}


def _true(text: str) -> bool:
    if text.lower() not in ("true", "false"):
        raise ValueError(f"expected true or false, got {text!r}")
    return text.lower() == "true"


def _graph(value: dict[str, str]):
    graph = real_arm_graph(
        params_file=value["params_file"], namespace=value["namespace"],
        command_topic=value["command_topic"], joint_states_topic=value["joint_states_topic"],
        use_sim_time=_true(value["use_sim_time"]), record=_true(value["record"]),
        bag=value["bag"], equalize=value["equalize"])
    extra = {"checkpoint": value["checkpoint"]} if value["checkpoint"] else {}
    if value["train"]:
        extra["train"] = _true(value["train"])
    return [dataclasses.replace(spec, parameters=spec.parameters | extra)
            if spec.name == "learner_node" else spec for spec in graph]


def generate_launch_description():
    return launch_description(ARGUMENTS, _graph)
