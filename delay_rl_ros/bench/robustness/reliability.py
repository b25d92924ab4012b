"""Reliability table (issue 9): faults and bad input, what we did, what happened, what was lost.

Long because the four row groups below (nodes, bags, live stack, two hosts), each a few small
probes, make one table (docs/RELIABILITY.md) and share its row helpers; a group can move to a
module of its own when it grows.

Every row is measured when the suite runs (``delay-rl bench reliability``; ``python -m
delay_rl_ros.bench.robustness.reliability --markdown`` prints the table for
docs/RELIABILITY.md). Rows:

* bad messages and run-time parameters handed to nodes built in-process (no DDS);
* damaged bag files given to ``delay-rl bag`` (in subprocesses, as a user runs it);
* a live stack (sim + learner + recorder, h = 50 ms) whose recorder and then learner are
  SIGKILLed: what ``bag repair`` recovers, and how fast the sim's watchdog zeroes the torque;
* the stack on two hosts (network namespaces, ``bench/two_hosts.py``) with the link cut 2 s.

A row whose fault ends in an exception says so ("crash: ...") instead of failing the suite.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from delay_rl_ros.bench.stats import load_average

Row = dict[str, str]
REPO = Path(__file__).resolve().parents[3]


def _row(fault: str, action: str, outcome: str, lost: str) -> Row:
    return {"fault": fault, "action": action, "outcome": outcome, "lost": lost}


def _guard(fault: str, action: str, measure: Callable[[], tuple[str, str]]) -> Row:
    try:
        outcome, lost = measure()
    except Exception as exc:  # noqa: BLE001 - a crash is a result of the table
        outcome, lost = f"crash: {type(exc).__name__}: {exc}".splitlines()[0], "n/a"
    return _row(fault, action, outcome, lost)


# ---------------------------------------------------------------------------- in-process nodes


def _joint_state(t: float, names, position, velocity):
    from sensor_msgs.msg import JointState
    m = JointState(name=list(names), position=list(position), velocity=list(velocity))
    m.header.stamp.sec, m.header.stamp.nanosec = int(t), round((t % 1) * 1e9)
    return m


def _learner_bad_states(learner) -> tuple[str, str]:
    """NaN/inf, short and unknown-name states, then a good one, into the learner's callback."""
    bad = [_joint_state(0.05, ("joint1", "joint2"), (math.nan, 0), (0, 0)),
           _joint_state(0.10, ("joint1", "joint2"), (0,), (0, 0)),
           _joint_state(0.15, ("a", "b"), (0, 0), (0, 0)),
           _joint_state(0.20, ("joint1", "joint2"), (0, 0), (math.inf, 0))]
    for m in bad:
        learner._on_joint_state(m)
    learner._on_joint_state(_joint_state(0.25, ("joint1", "joint2"), (0, 0), (0, 0)))
    return (f"{learner.drops.total} of {len(bad)} dropped and counted, the next good "
            f"state served ({learner.observations} command)", "the bad ones only")


def _learner_mismatched_names(learner) -> tuple[str, str]:
    """A state with 4 names and 2 positions (issue 9, Found 1)."""
    before = learner.drops.total
    learner._on_joint_state(_joint_state(
        0.30, ("x", "y", "joint1", "joint2"), (0.0, 0.0), (0.0, 0.0)))
    return (f"dropped and counted ({learner.drops.total - before})"
            if learner.drops.total > before else "accepted", "the bad one only")


def _learner_bad_parameters(nodes, learner) -> tuple[str, str]:
    """Out-of-range parameter sets refused with a reason; a good one applied."""
    cases = [("alpha", -1.0), ("alpha", math.nan), ("epsilon", 5.0), ("gamma", 2.0),
             ("control_period", -0.05), ("checkpoint", "/nonexistent/c.npz")]
    refused = [n for n, v in cases if not nodes.set_parameter(learner, n, v)]
    ok = nodes.set_parameter(learner, "alpha", 1)
    return (f"{len(refused)} of {len(cases)} refused with a reason; alpha:=1 accepted "
            f"({ok}) and applied (alpha={learner.learner.agent.alpha})", "0")


def _every_node_int_for_float(nodes, tmp: Path) -> tuple[str, str]:
    """Each node built with an integer literal for a float parameter."""
    from delay_rl_ros.nodes.delay_node import DelayNode
    from delay_rl_ros.nodes.learner_node import LearnerNode
    from delay_rl_ros.nodes.recorder_node import RecorderNode
    from delay_rl_ros.nodes.replay_node import ReplayNode
    from delay_rl_ros.nodes.sim_node import SimNode

    built = [
        nodes.make(LearnerNode, "reset_service:=''", "table_size:=4096", "alpha:=1"),
        nodes.make(SimNode, "command_timeout:=1", node_name="rel_sim"),
        nodes.make(DelayNode, "delay:=1", "type:=std_msgs/msg/Float64"),
        nodes.make(RecorderNode, f"output:={tmp / 'bag'}", "flush_period:=1"),
        nodes.make(ReplayNode, f"bag:={REPO / 'bags' / 'sample' / 'run'}", "rate:=2",
                   "start_delay:=60", "exit_when_done:=false"),
    ]
    return f"{len(built)} of 5 nodes started", "0"


def _sim_bad_commands(nodes) -> tuple[str, str]:
    """NaN and wrong-length commands into the sim's callback; what its diagnostics say."""
    from sensor_msgs.msg import JointState

    from delay_rl_ros.nodes.common import level_name
    from delay_rl_ros.nodes.sim_node import SimNode

    sim = next(n for n in nodes.nodes if isinstance(n, SimNode))
    sent: list = []
    sim.diagnostics._pub.publish = sent.append
    for effort in ([math.nan, 0.0], [0.0], [1e300, 0.0, 1.0]):
        sim._on_command(JointState(effort=effort))
    sim.publish_diagnostics()
    st = sent[-1].status[0]
    return (f"{sim._drops.total} of 3 dropped, counted; /diagnostics "
            f"{level_name(st.level)}: {st.message}", "the bad ones only")


def node_rows() -> list[Row]:
    """Bad inputs into the nodes' callbacks and parameters, nodes in this process."""
    from delay_rl_ros.bench.in_process import InProcessNodes
    from delay_rl_ros.nodes.learner_node import LearnerNode

    rows: list[Row] = []
    nodes = InProcessNodes()
    tmp = Path(tempfile.mkdtemp(prefix="reliability_nodes_"))
    try:
        learner = nodes.make(LearnerNode, "reset_service:=''", "table_size:=4096", "seed:=1")
        learner.command_pub.publish = lambda m: None
        rows.append(_guard("learner: joint states with NaN/inf, wrong length, unknown names",
                           "called the subscription callback",
                           lambda: _learner_bad_states(learner)))
        rows.append(_guard("learner: 4 names, 2 positions (issue 9 Found 1)",
                           "called the subscription callback",
                           lambda: _learner_mismatched_names(learner)))
        rows.append(_guard("learner: ros2 param set alpha=-1, NaN, epsilon=5, gamma=2, "
                           "control_period=-0.05, checkpoint=missing",
                           "node.set_parameters (the service's path)",
                           lambda: _learner_bad_parameters(nodes, learner)))
        rows.append(_guard("every node: -p FLOAT:=1 (an integer literal)",
                           "built each node with one",
                           lambda: _every_node_int_for_float(nodes, tmp)))
        rows.append(_guard("sim: commands with NaN, wrong length", "called the callback",
                           lambda: _sim_bad_commands(nodes)))
    finally:
        nodes.close()
        shutil.rmtree(tmp, ignore_errors=True)
    return rows


# ---------------------------------------------------------------------------- bag files


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "delay_rl_ros.cli.main", *args],
                          capture_output=True, text=True, timeout=120)


def _digest(folder: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(folder.iterdir()):
        h.update(p.name.encode() + p.read_bytes())
    return h.hexdigest()


def _one_line(proc: subprocess.CompletedProcess) -> str:
    lines = proc.stderr.strip().splitlines()
    return f"exit {proc.returncode}, {len(lines)} line(s) on stderr" + (
        ", traceback" if "Traceback" in proc.stderr else "")


def _chunks_of(path: Path):
    """The MCAP file's chunk indexes in file order."""
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        return sorted(make_reader(fh).get_summary().chunk_indexes,
                      key=lambda c: c.chunk_start_offset)


def _bag_flipped(sample: Path, work: Path) -> tuple[str, str]:
    """Flip bytes in every chunk and the footer: repair refuses, --force keeps the original."""
    bag = work / "flipped"
    shutil.copytree(sample, bag)
    path = bag / "run_0.mcap"
    data = bytearray(path.read_bytes())
    rng = np.random.default_rng(1)
    for c in _chunks_of(path):
        for off in rng.integers(c.chunk_start_offset + 40,
                                c.chunk_start_offset + c.chunk_length, 3):
            data[off] ^= 0xFF
    data[-200] ^= 0xFF
    path.write_bytes(bytes(data))
    before = _digest(bag)
    refused = _cli("bag", "repair", str(bag))
    same = _digest(bag) == before
    forced = _cli("bag", "repair", "--force", str(bag))
    orig = (bag / "run_0.mcap.orig").read_bytes() == bytes(data)
    return (f"repair: {_one_line(refused)}, input unchanged: {same}; --force: exit "
            f"{forced.returncode}, original kept as .orig: {orig}",
            "0 (nothing written without --force)")


def _bag_cut(sample: Path, work: Path, total: int) -> tuple[str, str]:
    """Cut the file inside a chunk two thirds in, without metadata; what repair keeps."""
    bag = work / "cut"
    shutil.copytree(sample, bag)
    path = bag / "run_0.mcap"
    cs = _chunks_of(path)
    k = len(cs) * 2 // 3
    path.write_bytes(path.read_bytes()[:cs[k].chunk_start_offset + cs[k].chunk_length // 2])
    (bag / "metadata.yaml").unlink()
    proc = _cli("bag", "repair", str(bag))
    kept = int(json.loads(_cli("bag", "info", "--json", str(bag)).stdout)["message_count"])
    return (f"repair exit {proc.returncode}; {kept} of {total} messages kept; "
            f"original kept: {(bag / 'run_0.mcap.orig').exists()}",
            f"{total - kept}: the half chunk before the cut and all after it")


def _bag_unreadable(work: Path) -> tuple[str, str]:
    """The flipped bag's damaged original, without metadata, through bag info [--verify]."""
    bag = work / "flipped"
    (bag / "run_0.mcap").write_bytes((bag / "run_0.mcap.orig").read_bytes())
    (bag / "metadata.yaml").unlink(missing_ok=True)
    a, b = _cli("bag", "info", str(bag)), _cli("bag", "info", "--verify", str(bag))
    return f"info: {_one_line(a)}; info --verify: {_one_line(b)}", "0"


def bag_rows() -> list[Row]:
    """Damaged copies of the sample bag through ``delay-rl bag repair`` and ``bag info``."""
    rows: list[Row] = []
    work = Path(tempfile.mkdtemp(prefix="reliability_bags_"))
    sample = REPO / "bags" / "sample" / "run"
    try:
        total = int(json.loads(_cli("bag", "info", "--json", str(sample)).stdout)
                    ["message_count"])
        rows.append(_guard(f"bag: flipped bytes in every chunk ({total} messages)",
                           "delay-rl bag repair, then --force",
                           lambda: _bag_flipped(sample, work)))
        rows.append(_guard("bag: file cut inside a chunk (a killed writer, no index)",
                           "delay-rl bag repair", lambda: _bag_cut(sample, work, total)))
        rows.append(_guard("bag: no readable message", "delay-rl bag info [--verify]",
                           lambda: _bag_unreadable(work)))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return rows


# ---------------------------------------------------------------------------- live stack


def _live_specs(work: Path, h: float, timeout: float) -> dict:
    """Two recorders (one to be killed, one watching), the learner and the sim."""
    from delay_rl_ros.graph import NodeSpec, config_dir

    cfg = config_dir()
    return {
        "killed": NodeSpec("recorder_node", "rec_killed", cfg / "recorder_node.yaml",
                           {"output": str(work / "killed"),
                            "topics": ["/joint_states", "/actuation_echo"]}),
        "watch": NodeSpec("recorder_node", "rec_watch", cfg / "recorder_node.yaml",
                          {"output": str(work / "watch"),
                           "topics": ["/joint_states", "/actuation_echo"]}),
        "learner": NodeSpec("learner_node", "learner_node", cfg / "learner_node.yaml",
                            {"seed": 1, "reset_service": "", "checkpoint_period": 0.0}),
        "sim": NodeSpec("sim_node", "sim_node", cfg / "sim_node.yaml",
                        {"publish_period": h, "command_timeout": timeout, "seed": 1,
                         "wait_for_subscribers": 3}),
    }


def _run_and_kill(procs, probe, run_seconds: float) -> tuple[int, int, list[str]]:
    """Run the loop, SIGKILL the first recorder, 2 s later the learner; who is alive 2 s on.

    The kill times (wall clock, ns) of the recorder and of the learner, and the alive nodes.
    """
    from delay_rl_ros.bench.speed.live import _diag_of

    pid = {s.name: p for s, p, _ in procs.procs}
    deadline = time.monotonic() + 90  # node start-up (jit) is slow on a loaded machine
    while (float(_diag_of(probe, "learner_node").get("observations", 0)) < 1
           and time.monotonic() < deadline):
        probe.spin(0.2)
    probe.spin(run_seconds)
    kill_ns = time.time_ns()
    os.killpg(pid["rec_killed"].pid, signal.SIGKILL)
    time.sleep(2.0)
    learner_kill_ns = time.time_ns()
    os.killpg(pid["learner_node"].pid, signal.SIGKILL)
    time.sleep(2.0)
    return kill_ns, learner_kill_ns, [n for n in ("sim_node", "rec_watch")
                                      if pid[n].poll() is None]


def _recorder_kill_row(states: list, killed_bag: Path, kill_ns: int) -> Row:
    """What the repaired bag of the killed recorder kept, against the watching recorder's."""
    from delay_rl_ros.analysis.cdr import header_stamp_ns
    from delay_rl_ros.bag import open_bag

    repair = _cli("bag", "repair", str(killed_bag))
    with open_bag(killed_bag) as r:
        got = {header_stamp_ns(m.data) for m in r.messages(["/joint_states"])}
    before_kill = [t for t, _ in states if t < kill_ns - 10**9]
    lost_at = [i for i, t in enumerate(before_kill) if t not in got]
    lost_old = len(lost_at)
    newest = max(got) if got else 0
    return _row(
        "recorder SIGKILLed while recording (h = 50 ms)",
        "kill -9, then delay-rl bag repair",
        f"repair exit {repair.returncode}; last state kept {(kill_ns - newest) / 1e9:.2f} s "
        f"before the kill (flush_period 0.5 s); states older than 1 s: "
        f"{len(before_kill) - lost_old} of {len(before_kill)} kept"
        + (f" (missing: state no. {', '.join(map(str, lost_at[:5]))} of the run)"
           if lost_at else ""),
        f"{lost_old} older than 1 s; the last {(kill_ns - newest) / 1e9:.2f} s")


def _learner_kill_row(states: list, decoded: dict, echoes: list, learner_kill_ns: int,
                      alive: list[str], h: float, timeout: float) -> Row:
    """When the sim zeroed the torque after the learner's last command took effect."""
    last_echo = max((t for t in echoes if t < learner_kill_ns + 10**9), default=None)
    zero = next((t for t, _ in states if last_echo is not None and t > last_echo
                 and list(decoded[t].effort) == [0.0, 0.0]), None)
    if last_echo is None or zero is None:
        outcome = "no zero-torque state found after the learner's last command"
    else:
        outcome = (f"torque zeroed {(zero - last_echo) / 1e9 * 1e3:.0f} ms after the last "
                   f"command took effect (command_timeout {timeout * 1e3:.0f} ms + one "
                   f"step {h * 1e3:.0f} ms); sim and recorder alive: "
                   f"{alive == ['sim_node', 'rec_watch']}")
    return _row("learner SIGKILLed mid-run", "kill -9; read the sim's joint states",
                outcome, "commands: none sent after the kill")


def live_rows(run_seconds: float = 6.0) -> list[Row]:
    """SIGKILL a recorder and then the learner of a running stack; what the bags and sim show."""
    from delay_rl_ros.analysis.cdr import header_stamp_ns
    from delay_rl_ros.bag import open_bag
    from delay_rl_ros.bench.speed.live import _Probe
    from delay_rl_ros.bringup.node_processes import Processes
    from delay_rl_ros.ros_env import isolated_ros_env

    env = isolated_ros_env()
    work = Path(tempfile.mkdtemp(prefix="reliability_live_"))
    h, timeout = 0.05, 0.25
    procs = Processes(env, work)
    specs = _live_specs(work, h, timeout)
    rows: list[Row] = []
    probe = _Probe(int(env["ROS_DOMAIN_ID"]))
    try:
        for spec in specs.values():
            procs.start(spec)
        kill_ns, learner_kill_ns, alive = _run_and_kill(procs, probe, run_seconds)
    finally:
        procs.stop()
        probe.close()
    try:
        with open_bag(work / "watch") as r:
            states = [(header_stamp_ns(m.data), m) for m in r.messages(["/joint_states"])]
            echoes = [m.log_time_ns for m in r.messages(["/actuation_echo"])]
            decoded = {t: r.decode(m) for t, m in states}
        rows.append(_recorder_kill_row(states, work / "killed", kill_ns))
        rows.append(_learner_kill_row(states, decoded, echoes, learner_kill_ns, alive, h,
                                      timeout))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return rows


def link_rows() -> list[Row]:
    """A 2 s cut of the link between two hosts (network namespaces), if they can be made."""
    from delay_rl_ros.bench.robustness.two_hosts import stack_run
    from delay_rl_ros.netns import NetnsUnavailableError, TwoHosts

    fault = ("network link cut for 2 s (sim + recorder on one host, delay node + learner on "
             "the other)")
    try:
        hosts = TwoHosts()
    except NetnsUnavailableError as exc:
        return [_row(fault, "ip link set down / up", f"skipped: {exc}", "n/a")]

    def measure() -> tuple[str, str]:
        r = stack_run(hosts, 9.0, cut_at=3.0)
        c = r["cut"]
        return (f"watchdog zeroed the torque {c['watchdog_zero_after_last_command_s']:.3f} s "
                f"after the last command (bound {c['watchdog_bound_s']:.2f} s); control resumed "
                f"{c['control_resumed_after_link_up_s']:.3f} s after the link came back; "
                f"crashed: {r['crashed'] or 'none'}; learner updates across the cut: "
                f"{c['updates_across_the_cut']}",
                f"commands for {c['largest_command_gap_in_bag_s']:.2f} s (the cut); states: "
                f"largest gap in the bag {c['largest_state_gap_in_bag_s']:.3f} s")

    try:
        return [_guard(fault, "ip link set down, 2 s, up; read the recorder's bag", measure)]
    finally:
        hosts.close()


# ---------------------------------------------------------------------------- entry points


def markdown(rows: list[Row]) -> str:
    out = ["| fault or input | what we did | what happened | messages lost |",
           "|---|---|---|---|"]
    out += [f"| {r['fault']} | {r['action']} | {r['outcome']} | {r['lost']} |" for r in rows]
    return "\n".join(out)


def run(quick: bool = False) -> dict:
    """Entry point of ``delay-rl bench reliability`` (``quick``: without the live stack)."""
    t0, before = time.perf_counter(), load_average()
    rows = node_rows() + bag_rows() + ([] if quick else live_rows() + link_rows())
    return {"load_average_1min_before": before, "load_average_1min_after": load_average(),
            "rows": rows, "markdown": markdown(rows), "seconds": time.perf_counter() - t0}


if __name__ == "__main__":
    result = run(quick="--quick" in sys.argv)
    print(result["markdown"] if "--markdown" in sys.argv else json.dumps(result, indent=2))
