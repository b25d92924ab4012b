"""What every node shares, one module per idea (topic_tools' ToolBaseNode is the model):

* ``process``: ``run_node`` — the entry point, exit codes, the stop signals — and spinning
  through bad input;
* ``base``: ``DelayRlNode`` (parameter table, diagnostics and their timer, drop counter, fatal
  errors, close) and ``RelayNode`` (topic discovery of the nodes that copy topics);
* ``parameters``: declaring a parameter table, run-time checks;
* ``messages``: bad-input accounting, draining queues, the QoS rules, message types, stamps;
* ``diagnostics``: the ``/diagnostics`` convention;
* ``realtime``: a thread's priority, affinity and locked memory.

A node imports what it uses from here (``from delay_rl_ros.nodes.common import ...``)."""

from delay_rl_ros.nodes.common.base import (
    ZERO_TORQUE_ACK_S,
    DelayRlNode,
    RelayNode,
    StopRequested,
)
from delay_rl_ros.nodes.common.diagnostics import HARDWARE_ID, Diagnostics, level_name
from delay_rl_ros.nodes.common.messages import (
    DropCounter,
    clock_qos,
    drain,
    import_message_type,
    qos_for_publishers,
    seconds_to_stamp,
    sensor_qos,
    stamp_to_seconds,
)
from delay_rl_ros.nodes.common.parameters import (
    LiveChecks,
    ParameterTable,
    check_bool,
    check_number,
    coerce_float,
    declare_parameters,
)
from delay_rl_ros.nodes.common.process import (
    INPUT_ERRORS,
    STOP_SIGNALS,
    check_params_files,
    run_node,
    spin_through_bad_input,
)
from delay_rl_ros.nodes.common.realtime import apply_realtime, parse_cpu_list

__all__ = [
    "HARDWARE_ID", "INPUT_ERRORS", "STOP_SIGNALS", "ZERO_TORQUE_ACK_S", "DelayRlNode",
    "Diagnostics", "DropCounter",
    "LiveChecks", "ParameterTable", "RelayNode", "StopRequested", "apply_realtime",
    "check_bool", "check_number", "check_params_files", "clock_qos", "coerce_float",
    "declare_parameters", "drain", "import_message_type", "level_name", "parse_cpu_list",
    "qos_for_publishers", "run_node", "seconds_to_stamp", "sensor_qos", "spin_through_bad_input",
    "stamp_to_seconds",
]
