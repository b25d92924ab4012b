"""``bench foxglove_front`` measures what it says: a client process gets every message the view
forwarded through the front, with a latency from the log time (the SDK's own port takes the same
code with another port and name)."""

from __future__ import annotations

from delay_rl_ros.bench.speed.foxglove_front import URDF, measure
from delay_rl_ros.core.envs.two_link_arm import GOAL_ANGLE
from delay_rl_ros.view.server import LoopView


def test_every_forwarded_message_reaches_the_client_with_its_latency():
    view = LoopView(URDF, port=0, goal_angle=GOAL_ANGLE, static_period=3600.0)
    try:
        result = measure(view, view.port, "foxglove.websocket.v1", seconds=0.3)
    finally:
        view.close()
    assert result["sent"] > 0 and result["received"] == result["sent"], result
    latency = result["latency_us"]
    assert 0 < latency["median"] <= latency["p99"] < 5e6, latency  # a positive clock difference
    assert result["view_process_cpu_percent_of_one_core"] > 0, result
