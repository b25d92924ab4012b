"""Shared fixtures: ``ros`` gives a RosHarness on its own random DDS domain, closed afterwards.

A failing test is also reported at once on stderr, in a few lines (test id and the assertion),
so a CI log that is cut short still names every failure before the cut.
"""

import sys

import pytest


@pytest.fixture
def ros():
    from ros_harness import RosHarness

    harness = RosHarness()
    try:
        yield harness
    finally:
        harness.close()


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    if not report.failed:
        return
    crash = getattr(report.longrepr, "reprcrash", None)
    what = crash.message if crash is not None else str(report.longrepr)
    lines = what.strip().splitlines() or ["(no message)"]
    print(f"\nFAILED {report.nodeid} ({report.when}): " + "\n    ".join(lines[:6])[:1500],
          file=sys.stderr, flush=True)
