"""What the live view serves: the loop's topics with their ros2msg schemas, and the derived ones.

ROS-free. Every topic of the closed loop is forwarded as the CDR bytes DDS delivered, under the
schema text a bag of the same topic carries (:func:`delay_rl_ros.bag.schema.message_definition`,
encoding ``ros2msg``, message encoding ``cdr``): Foxglove decodes both the same way. The view adds
``/robot_description`` (the URDF as ``std_msgs/msg/String``), ``/tf`` (``foxglove.FrameTransforms``
computed from the joint states) and ``/goal_region`` (a ``foxglove.SceneUpdate``).
"""

from __future__ import annotations

from dataclasses import dataclass

from delay_rl_ros.bag.schema import message_definition

JOINT_STATE = "sensor_msgs/msg/JointState"
FLOAT64 = "std_msgs/msg/Float64"
TIME_REFERENCE = "sensor_msgs/msg/TimeReference"
STRING = "std_msgs/msg/String"
CDR = "cdr"

DEFAULT_HOST = "127.0.0.1"  # localhost only; another address is an explicit choice
DEFAULT_PORT = 8765  # Foxglove's default WebSocket port
FOXGLOVE_LAYOUT = "delay_rl_ros.foxglove.json"  # in share/delay_rl_ros/layouts (layouts/)

JOINT_STATES_TOPIC = "joint_states"
ROBOT_DESCRIPTION_TOPIC = "/robot_description"
TF_TOPIC = "/tf"
GOAL_REGION_TOPIC = "/goal_region"


@dataclass(frozen=True)
class LoopTopic:
    """One forwarded topic: its name as the nodes publish it (relative names resolve in the
    view node's namespace) and its ROS message type."""

    name: str
    type: str


#: The closed loop's topics (docs/NODES.md): states, commands, effective actions, the learner's
#: figures, the sim's echoes, ros2_control's effort commands and every node's diagnostics.
LOOP_TOPICS: tuple[LoopTopic, ...] = (
    LoopTopic(JOINT_STATES_TOPIC, JOINT_STATE),
    LoopTopic("command", JOINT_STATE),
    LoopTopic("command_undelayed", JOINT_STATE),
    LoopTopic("actuation_echo", TIME_REFERENCE),
    LoopTopic("learner/effective_action", JOINT_STATE),
    LoopTopic("learner/control_delay", FLOAT64),
    LoopTopic("learner/episode_return", FLOAT64),
    LoopTopic("learner/episode_goal_steps", FLOAT64),
    LoopTopic("learner/identified_effect", TIME_REFERENCE),
    LoopTopic("effort_controller/commands", "std_msgs/msg/Float64MultiArray"),
    LoopTopic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"),
)


@dataclass(frozen=True)
class ChannelSpec:
    """A Foxglove channel of ros2msg schema: topic, schema name, schema text, encodings."""

    topic: str
    schema_name: str
    schema_text: str
    schema_encoding: str = "ros2msg"
    message_encoding: str = CDR


def ros2_channel(topic: str, type_name: str) -> ChannelSpec:
    """The channel for ``topic`` of ``type_name``, its schema exactly as a bag stores it."""
    encoding, text = message_definition(type_name)
    return ChannelSpec(topic, type_name, text, encoding)


def absolute(name: str, namespace: str = "/") -> str:
    """``name`` resolved in ``namespace`` the way ROS resolves a relative topic name."""
    if name.startswith("/"):
        return name
    return f"{namespace.rstrip('/')}/{name}"
