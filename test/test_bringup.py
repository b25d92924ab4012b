"""``delay-rl bringup`` (the README's main job) as a user runs it: a real process over DDS."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from delay_rl_ros.core.arm.plant import SimConfig
from delay_rl_ros.processes import spawn

pytestmark = pytest.mark.dds
CLOCK_PERIOD = SimConfig.clock_period  # sim_node's /clock period (sim s), as bringup runs it

NODES = 3  # sim_node, cmd_delay, learner_node (+ recorder_node with --record)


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
        self.expected_nodes = NODES + ("--record" in args)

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
        assert len(self.nodes) == self.expected_nodes, self.nodes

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


def _assert_results_written(out: Path, sources: set[str], ran_steadily: bool = True) -> None:
    """The CSVs and the plot; every echoed delay at least the injected 37 ms and, when the
    loop ran for its duration (``ran_steadily``), down near it.

    Not for a run stopped as soon as the loop closed (a signal, a node killed): all of its
    echoes then come from the start-up backlog, and how low they got says when the stop came,
    not how the loop runs. Why the first echoes are late (issue 29 §5, traced on the busy
    2-core VM: DDS source stamps of states and commands, 3 busy processes, stop 0.15 s after
    "loop closed", 5 runs): the sim begins its run once it has matched the learner's
    subscriptions, while the learner is still finishing its start-up, and its first command,
    to state #0, left 155-400 ms (wall) after that state: 0.8-2.1 s of sim time at 5x real
    time. It then answers the states queued meanwhile one by one, each echo about one state
    period (50 ms sim) less late than the one before; on a busy machine it answers about as
    fast as they come (1-12 ms apart against 10 ms), so the backlog can outlast the window.
    Minimum echo delays of such stops: 0.056-0.161 s in those runs, 0.325 s and 0.501 s in
    two others (the test itself, and the same steps by hand), 0.108 s once in CI; a run that
    went on for its duration gets down to the floor."""
    delays = _rows(out / "control_delay.csv")
    assert {r["source"] for r in delays} >= sources
    echo = [float(r["delay_s"]) for r in delays if r["source"] == "sim_echo"]
    # never below the injected 37 ms, and down near it once the loop runs steadily. Neither
    # the median nor any single echo: at 5x real time a 0.1 s stall of a node on a loaded CI
    # machine is 0.5 s of sim time, and a stall at start-up (seen in a clean-clone CI run on a
    # fresh VM: 0.53, 0.51, 0.47, 0.42, ... s, the queued states answered one by one) can
    # fill half of a run that is signalled as soon as the loop closed
    # The floor is the injected 37 ms less one /clock period (sim_node's clock_period, 10 ms):
    # at 5x real time delay_node schedules on sim time, which it knows from the last /clock it
    # got, so a command that reaches it just before the next /clock is held from a time up to
    # one period behind the sim's (28.1 ms seen once, in a clean-clone run of the whole suite)
    assert all(d >= 0.037 - CLOCK_PERIOD for d in echo), sorted(echo)[:5]
    if ran_steadily:
        assert not echo or min(echo) < 0.1, sorted(echo)[:5]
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
    _assert_results_written(b.out, {"learner_estimate"}, ran_steadily=False)
    _assert_nodes_stopped_cleanly(b.out)
    assert "Traceback" not in b.output()


def test_nodes_end_when_bringup_is_killed_outright(bringup):
    b = bringup("--duration", "120")
    b.wait_for_output("loop closed", 60)
    b.proc.kill()  # SIGKILL: bringup's own clean-up cannot run
    b.proc.wait(10)
    assert b.nodes_alive(10) == []  # each got SIGTERM from the kernel (PR_SET_PDEATHSIG)


def _stamps(reader, topic: str, field: str = "header.stamp", stops: bool = False) -> list[int]:
    """The stamps of ``topic``; without the learner's zero-torque stops unless ``stops``."""
    out = []
    for conn, _, raw in reader.messages([c for c in reader.connections if c.topic == topic]):
        value = reader.deserialize(raw, conn.msgtype)
        header = getattr(value, "header", None)
        if header is not None and (header.frame_id == "zero_torque") != stops:
            continue
        for part in field.split("."):
            value = getattr(value, part)
        out.append(value.sec * 1_000_000_000 + value.nanosec)
    return out


@pytest.fixture
def busy_cores(request):
    """With ``request.param`` true: a busy process on each core for the test's duration (the
    recorded run must replay bit for bit under load too)."""
    procs = []
    if request.param:
        procs = [spawn([sys.executable, "-c", "while True: pass"]) for _ in range(os.cpu_count()
                                                                               or 2)]
    yield request.param
    for p in procs:
        p.kill()
        p.wait(10)


@pytest.mark.parametrize("busy_cores", [pytest.param(False, marks=pytest.mark.slow), True],
                         ids=["idle", "busy cores"], indirect=True)  # CI: the harder case
def test_a_recorded_run_is_complete_from_the_first_state(bringup, tmp_path, busy_cores):
    """DDS gives a late reader nothing sent before it matched: bringup starts the recorder
    first, the sim last and only once every reader is there, and stops in reverse. The bag
    replays into the live learner's checkpoint bit for bit (its journal), also while every core
    is kept busy by another process."""
    from rosbags.highlevel import AnyReader

    from delay_rl_ros.analysis.learn_from_bag import learn_from_bag
    from delay_rl_ros.core.live.checkpoint import load_checkpoint
    from delay_rl_ros.core.live.learner_parameters import load_learner_parameters

    bag, ckpt = tmp_path / "bag", tmp_path / "learner.ckpt"
    b = bringup("--duration", "4", "--record", str(bag), "--checkpoint", str(ckpt))
    b.wait_for_output("loop closed", 60)
    assert b.proc.wait(60) == 0, b.output()[-3000:]
    with AnyReader([bag]) as reader:  # an independent reader
        states = _stamps(reader, "/joint_states")
        commands = _stamps(reader, "/command_undelayed")
        delayed = _stamps(reader, "/command")
        echoed = _stamps(reader, "/actuation_echo", "time_ref")
        effective = _stamps(reader, "/learner/effective_action")
        zeros = _stamps(reader, "/command_undelayed", stops=True)
    first = min(states)
    # zero torque at every episode's end and at the learner's shutdown (issue 19; under
    # use_sim_time its node-clock stamp can equal the last state's, /clock's resolution)
    assert zeros and max(zeros) >= max(commands)
    # the learner answered the run's first state, and the bag has it all from there
    assert min(commands) == min(delayed) == min(echoed) == min(effective) == first
    assert set(commands) <= set(states) and len(commands) > 50
    # the delay node holds the last command when the sim (and with it /clock) stops first
    assert set(delayed) <= set(commands)
    assert all(c > max(delayed) for c in set(commands) - set(delayed))
    # the bag, the learner's parameters and its checkpoint are what learn-from-bag needs
    params, _ = load_learner_parameters(b.out / "learner_parameters.yaml", {})
    learner, report = learn_from_bag(bag, params)
    assert report.replay == "journal" and report.journal_missing_states == 0, report.lines()
    assert report.commands_without_state == 0 and report.commands == len(commands)
    assert report.episodes_recorded == report.episodes > 0
    assert report.episode_end_mismatches == 0
    # ... and rebuild the live learner bit for bit: the same updates, episodes, weights, and
    # every effective action and delay estimate it published
    live = load_checkpoint(ckpt)
    assert learner.agent.updates == live["updates"] > 50
    assert learner.episode == live["episode"]
    np.testing.assert_array_equal(learner.agent.q.weights, live["weights"])
    assert report.effective_matched == report.effective_compared > 50
    assert report.delay_max_abs_diff == 0.0


@pytest.mark.parametrize("victim", ["cmd_delay", "learner_node"])
def test_a_node_that_dies_is_named_and_the_others_are_stopped_cleanly(bringup, victim):
    """Issue 9: bringup notices a dead node, says which, stops the rest and keeps the results."""
    b = bringup("--duration", "120")
    b.wait_for_output("loop closed", 60)
    node = next(p for p in b.nodes if victim in " ".join(p.cmdline()))
    node.kill()  # SIGKILL: a crash
    assert b.proc.wait(30) == 1, b.output()[-3000:]
    out = b.output()
    assert f"{victim} stopped unexpectedly (exit -9); stopping the other nodes" in out
    assert f"error: {victim} died during the run" in out
    assert b.nodes_alive(5) == []
    _assert_results_written(b.out, {"learner_estimate"}, ran_steadily=False)
    _assert_nodes_stopped_cleanly(b.out)
    assert "Traceback" not in out
