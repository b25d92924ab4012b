"""Two hosts over a veth link with a 2 s cut (issue 9, "To build: Two hosts").

sim + recorder in one network namespace, delay node + learner in another, DDS over UDPv4 only.
Skipped, with the reason, where network namespaces cannot be made (not root, no ``ip``).
Everything is judged from the recorder's bag: see ``delay_rl_ros.bench.robustness.two_hosts``.
"""

from __future__ import annotations

import pytest
from netns_skip import skip_without_netns

from delay_rl_ros.bench.robustness.two_hosts import stack_run
from delay_rl_ros.netns import TwoHosts, namespaces_left

pytestmark = pytest.mark.dds

H, TIMEOUT, CUT = 0.05, 0.25, 2.0


@pytest.fixture(scope="module")
def cut_run():
    with skip_without_netns():
        hosts = TwoHosts()
    names = dict(hosts.ns)
    try:
        yield stack_run(hosts, 9.0, cut_at=3.0, cut_s=CUT, h=H, command_timeout=TIMEOUT)
    finally:
        hosts.close()
        assert not namespaces_left(names.values()), "namespaces left behind"


def test_nothing_crashes_and_the_loop_closes_across_the_link(cut_run):
    assert cut_run["dead_before_stop"] == [] and cut_run["crashed"] == []
    assert cut_run["loop_latency"]["n"] > 50
    assert cut_run["loop_latency"]["median"] < 50  # ms, no delay injected


def test_the_sim_watchdog_zeroes_the_torque_within_timeout_plus_one_step(cut_run):
    cut = cut_run["cut"]
    assert cut["cut_s"] >= CUT
    assert cut["watchdog_zero_after_last_command_s"] is not None
    assert cut["watchdog_zero_after_last_command_s"] <= TIMEOUT + H + 1e-3


def test_control_resumes_and_the_bag_shows_the_gap(cut_run):
    cut = cut_run["cut"]
    assert cut["control_resumed_after_link_up_s"] is not None
    assert cut["control_resumed_after_link_up_s"] < 2.0
    assert cut["largest_command_gap_in_bag_s"] >= 0.9 * CUT  # the learner's side was cut off
    assert cut["largest_state_gap_in_bag_s"] <= 1.5 * H  # the sim's side recorded throughout


def test_the_learner_makes_no_update_across_the_cut(cut_run):
    assert cut_run["cut"]["updates_across_the_cut"] == 0
