"""A replay into a live graph loses nothing at its exit, on a busy machine too (issue 29 §1).

The replays and their subscriptions are ``bench.speed.replay``'s (``delay-rl bench replay``
runs ten per mode and measures what the wait costs); here five replays, one round, in the
default mode: their topics are a learner's input, so ``auto`` waits for the acknowledgements.
"""

from __future__ import annotations

import pytest

from delay_rl_ros.bench.speed.replay import MESSAGES, busy_core, replay_round, write_bag

pytestmark = pytest.mark.dds


def test_every_message_reaches_the_subscribers_with_one_core_kept_busy(tmp_path):
    """Five replays started together, each of 40 reliable messages to its own subscriber that
    exists before it (``--wait-for-subscribers 1``), one core kept busy: each exits only once
    its subscriber acknowledged everything, and every subscriber holds all 40. Before the wait,
    a replay could end before a busy subscriber had matched it, and what it had missed was
    never sent again (seen: 5 of 40, 39 of 40)."""
    bag = write_bag(tmp_path / "bag")
    with busy_core(120.0):
        rows = replay_round(bag, 5, "auto")
    for r in rows:
        assert r["exit"] == 0, r["log"]
        assert r["ack_wait_ms"] is not None, r["log"]  # it waited, and not in vain
        assert "not every subscriber acknowledged" not in r["log"], r["log"]
    assert [r["heard"] for r in rows] == [MESSAGES] * 5
