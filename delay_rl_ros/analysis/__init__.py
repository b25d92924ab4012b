"""Bags of the live stack, ROS-free (no rclpy): used by ``learn-from-bag``, ``analyze``, the
replay test and the bag benchmark. Bags are opened only through
:func:`delay_rl_ros.bag.open_bag`.

* ``analysis.cdr`` — the fast decoder (and encoder) for the stack's message types;
* ``analysis.run`` — :func:`read_run`, the run reader: a bag's streams as arrays.

This package only re-exports their public names.
"""

from delay_rl_ros.analysis.cdr import (
    CDR_LE,
    NS,
    CdrError,
    JointStateData,
    decode_float64,
    decode_joint_state,
    decode_time_reference,
    encode_float64,
    encode_joint_state,
    encode_time_reference,
)
from delay_rl_ros.analysis.run import (
    EXPECTED_TYPES,
    RunStreams,
    RunTopics,
    read_run,
    running_median,
    stamp_seconds,
)

__all__ = [
    "CDR_LE", "EXPECTED_TYPES", "NS", "CdrError", "JointStateData", "RunStreams", "RunTopics",
    "decode_float64", "decode_joint_state", "decode_time_reference", "encode_float64",
    "encode_joint_state", "encode_time_reference", "read_run", "running_median",
    "stamp_seconds",
]
