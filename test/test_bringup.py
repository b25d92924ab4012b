"""``delay-rl bringup`` (the README's main job) as a user runs it: a real process over DDS."""

from __future__ import annotations

import csv
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from delay_rl_ros.processes import spawn

pytestmark = pytest.mark.dds

NODES = 3  # sim_node, cmd_delay, learner_node


class Bringup:
    """One ``delay-rl bringup`` process, its output in a file, and the node processes it started."""

    def __init__(self, out: Path, *args: str) -> None:
        self.out = out
        self.log_path = out.parent / f"{out.name}.log"
        self._log = open(self.log_path, "w")  # noqa: SIM115 - closed in close()
        self.proc = spawn([sys.executable, "-m", "delay_rl_ros.cli.main", "bringup",
                           "--real-time-factor", "5", "--seed", "3", "--out", str(out), *args],
                          stdout=self._log, stderr=subprocess.STDOUT)
        self.nodes: list[psutil.Process] = []

    def output(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def wait_for_output(self, text: str, timeout: float) -> None:
        end = time.monotonic() + timeout
        while text not in self.output():
            if self.proc.poll() is not None or time.monotonic() > end:
                raise AssertionError(f"no {text!r} from bringup (exit {self.proc.poll()}):\n"
                                     f"{self.output()[-3000:]}")
            time.sleep(0.05)
        self.nodes = psutil.Process(self.proc.pid).children()
        assert len(self.nodes) == NODES, self.nodes

    def nodes_alive(self, timeout: float) -> list[str]:
        """The node command lines still running after ``timeout`` s."""
        _, alive = psutil.wait_procs(self.nodes, timeout=timeout)
        return [" ".join(p.cmdline()[:3]) for p in alive if p.is_running()]

    def close(self) -> None:
        for p in [self.proc, *self.nodes]:
            try:
                p.kill()
            except (ProcessLookupError, psutil.NoSuchProcess):
                pass
        self.proc.wait(10)
        self._log.close()


@pytest.fixture
def bringup(tmp_path):
    started: list[Bringup] = []

    def start(*args: str) -> Bringup:
        started.append(Bringup(tmp_path / "out", *args))
        return started[-1]

    yield start
    for b in started:
        b.close()


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _assert_results_written(out: Path, sources: set[str]) -> None:
    delays = _rows(out / "control_delay.csv")
    assert {r["source"] for r in delays} >= sources
    echo = [float(r["delay_s"]) for r in delays if r["source"] == "sim_echo"]
    assert all(0.037 <= d < 0.5 for d in echo)  # injected 37 ms + transport at 5x real time
    assert (out / "episode_returns.csv").read_text().startswith("episode,wall_time_s,return")
    assert (out / "bringup.png").stat().st_size > 10_000


def _assert_nodes_stopped_cleanly(out: Path) -> None:
    for log in sorted((out / "logs").glob("*.log")):
        assert "Traceback" not in log.read_text(errors="replace"), log.name


def test_runs_the_loop_for_its_duration_and_writes_the_results(bringup):
    b = bringup("--duration", "5")
    b.wait_for_output("loop closed", 60)
    assert b.proc.wait(60) == 0, b.output()[-3000:]
    assert b.nodes_alive(5) == []
    _assert_results_written(b.out, {"learner_estimate", "sim_echo"})
    _assert_nodes_stopped_cleanly(b.out)
    assert "episodes:" in b.output() and "Traceback" not in b.output()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
def test_kill_or_a_closed_terminal_stops_the_nodes_and_keeps_the_results(bringup, sig):
    b = bringup("--duration", "120")
    b.wait_for_output("loop closed", 60)  # the learner's delay estimates have come in
    b.proc.send_signal(sig)
    assert b.proc.wait(30) == 128 + sig, b.output()[-3000:]
    assert f"{signal.Signals(sig).name}: stopping the nodes" in b.output()
    assert b.nodes_alive(5) == []
    _assert_results_written(b.out, {"learner_estimate"})
    _assert_nodes_stopped_cleanly(b.out)
    assert "Traceback" not in b.output()


def test_nodes_end_when_bringup_is_killed_outright(bringup):
    b = bringup("--duration", "120")
    b.wait_for_output("loop closed", 60)
    b.proc.kill()  # SIGKILL: bringup's own clean-up cannot run
    b.proc.wait(10)
    assert b.nodes_alive(10) == []  # each got SIGTERM from the kernel (PR_SET_PDEATHSIG)
