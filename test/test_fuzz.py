"""Fuzzing every topic every node subscribes to (issue 9), the short run of ``delay-rl bench
fuzz_messages`` (``delay_rl_ros/bench/robustness/fuzz_messages.py``): random and adversarial
messages at the running stack; no node dies, every bad message is counted, weights and states
stay finite and within limits, the bag stays readable."""

from __future__ import annotations

import pytest

from delay_rl_ros.bench.robustness.fuzz_messages import fuzz

pytestmark = pytest.mark.dds


def test_no_node_dies_and_every_bad_message_is_counted(tmp_path):
    # 9 s at 200/s: 1800 messages (the sender catches up when late), each of the 52 topic x
    # kind combinations >= 19 times with seed 7; 509 bad for the learner and 374 for the sim
    r = fuzz(seconds=9.0, rate=200.0, seed=7, out=tmp_path)
    assert r["error"] is None, r
    assert r["sent"] > 1500
    assert sorted(r["alive_at_end"]) == sorted(r["exit_codes"]) and len(r["exit_codes"]) == 4
    assert set(r["exit_codes"].values()) == {0}, r["exit_codes"]
    assert r["logs_with_traceback"] == []
    # bad whatever the node's state: each one dropped and counted (others may be too)
    assert r["learner"]["bad_sent"] > 300 and r["learner"]["dropped"] >= r["learner"]["bad_sent"]
    assert r["sim"]["bad_sent"] > 200 and r["sim"]["dropped"] >= r["sim"]["bad_sent"]
    assert r["cmd_delay"]["received"] >= r["cmd_delay"]["sent"]
    # the learner went on learning from the sim between the garbage
    assert r["learner"]["observations"] > 200
    assert r["weights"]["finite"] and r["weights"]["max_abs"] <= r["weights"]["limit"]
    assert r["stack_states"] > 100 and r["stack_states_out_of_limits"] == 0
    assert r["learner_commands"] > 100 and r["learner_commands_out_of_limits"] == 0
    assert r["bag"]["readable"] and r["bag"]["messages"] > r["sent"] / 2
