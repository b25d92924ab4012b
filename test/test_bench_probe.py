"""The live benchmark's probe reads the echo stamps straight from the CDR bytes."""

import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import TimeReference

from delay_rl_ros.bench.speed.live import echo_stamps


@pytest.mark.parametrize("frame_id", ["", "a", "abc", "abcd", "sim_node/frame"])
def test_echo_stamps_match_the_deserialized_message(frame_id):
    m = TimeReference(source="sim_node")
    m.header.stamp.sec, m.header.stamp.nanosec = 1797216000, 123456789
    m.header.frame_id = frame_id
    m.time_ref.sec, m.time_ref.nanosec = 1797215999, 999999999
    effect, command = echo_stamps(serialize_message(m))
    assert effect == pytest.approx(1797216000.123456789, abs=1e-9)
    assert command == pytest.approx(1797215999.999999999, abs=1e-9)
