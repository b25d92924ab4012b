"""Shared fixtures: ``ros`` gives a RosHarness on its own random DDS domain, closed afterwards;
``live_run`` is one recorded live run shared by the tests that learn from and replay its bag.

A failing test is also reported at once on stderr, in a few lines (test id and the assertion),
so a CI log that is cut short still names every failure before the cut.

Under ``pytest -n N`` (pytest-xdist, as ``scripts/test.sh`` runs the suite) each worker hands out
only its own slice of the DDS domains (``delay_rl_ros.ros_env.domain_round``), set here before
any test imports the product; the node processes a test starts inherit it.
"""

import os
import sys

import pytest

if os.environ.get("PYTEST_XDIST_WORKER", "").startswith("gw"):
    os.environ["DELAY_RL_DOMAIN_SLICE"] = "{}/{}".format(
        int(os.environ["PYTEST_XDIST_WORKER"][2:]), int(os.environ["PYTEST_XDIST_WORKER_COUNT"]))


@pytest.fixture
def ros():
    from ros_harness import RosHarness

    harness = RosHarness()
    try:
        yield harness
    finally:
        harness.close()


@pytest.fixture(scope="session")
def live_run(tmp_path_factory):
    """One ``test_learn_from_bag.LiveRun`` of 9 s (sim + cmd_delay 0.037 + learner with a
    checkpoint + recorder, on a harness of its own), read-only for its users: learn-from-bag
    rebuilds its checkpoint from its bag, the replay test feeds its bag to a fresh learner.
    One run for both (the same parameters) instead of one each: ~13 s of the suite."""
    from ros_harness import RosHarness
    from test_learn_from_bag import LIVE_PARAMETERS, LiveRun

    harness = RosHarness()
    try:
        return LiveRun(harness, tmp_path_factory.mktemp("live_run"), 9.0, LIVE_PARAMETERS)
    finally:
        harness.close()


# ``scripts/test.sh`` runs the suite in two parts: ``-n 2 --dist loadgroup -m "not serial"``,
# then ``-m serial`` alone. "serial" here: the files whose bounds are milliseconds of wall-clock
# time (the measured delay within 2 ms, identify's torque steps and tracking, the replay's
# timing, the sim's 1 ms period, the equalizer, restarts at real-time factor 5), the two tests
# that keep cores busy on purpose,
# and the tests of the shared recorded live run (a session fixture, recorded once). Beside a
# second worker they failed in clean-clone runs (a different few each time); alone they are the
# suite as it always ran. The Ray tests of one file share their instance (one xdist group).
TIMED = {"test_closed_loop", "test_crash_restart", "test_delay_node", "test_delay_node_equalize",
         "test_identify_cli", "test_identify_deploy", "test_identify_tracking", "test_replay",
         "test_replay_delivery", "test_sim_node"}
BUSY = {"test_bringup.py::test_a_recorded_run_is_complete_from_the_first_state[busy cores]"}
BY_FILE = {"test_ray_backend"}


@pytest.hookimpl(tryfirst=True)  # before "-m" deselects by marker
def pytest_collection_modifyitems(config, items) -> None:
    for item in items:
        module = item.path.stem
        if (module in TIMED or "live_run" in getattr(item, "fixturenames", ())
                or item.nodeid.split("/")[-1] in BUSY):
            item.add_marker(pytest.mark.serial)
        elif module in BY_FILE:
            item.add_marker(pytest.mark.xdist_group(module))


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    if not report.failed:
        return
    crash = getattr(report.longrepr, "reprcrash", None)
    what = crash.message if crash is not None else str(report.longrepr)
    lines = what.strip().splitlines() or ["(no message)"]
    print(f"\nFAILED {report.nodeid} ({report.when}): " + "\n    ".join(lines[:6])[:1500],
          file=sys.stderr, flush=True)
