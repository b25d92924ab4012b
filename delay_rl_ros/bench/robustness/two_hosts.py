"""Two hosts (issue 9): sim + recorder on one "host", delay node + learner on another.

The hosts are two Linux network namespaces joined by a veth pair (``delay_rl_ros.netns``,
made here and deleted afterwards; needs root or CAP_NET_ADMIN). DDS runs over UDPv4 only
(``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``: processes of one machine would otherwise talk through
shared memory, which a cut link does not stop) with discovery over the subnet (multicast route
on the veth). Optionally the link is cut (``ip link set down``) for ``cut_s`` seconds.

Everything is read from the recorder's bag afterwards (sim and recorder share a host, so a
state never misses the bag): the loop latency (echo: effect instant − observation stamp), the
watchdog (first zero-torque state after the last command before the cut), when control resumed
(first echo after the link is back), the gap in the learner's commands, and whether the learner
updated a step across the cut (a ``learner/effective_action`` of a step before the cut published
after the link was back: its reward came from a state after the cut).

``delay-rl bench two_hosts``: the latency across the link beside the same stack on one host
(default transports, localhost discovery), and a 2 s cut.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from delay_rl_ros.bench.stats import load_average, summarize
from delay_rl_ros.bringup.node_processes import Processes, node_command
from delay_rl_ros.graph import NodeSpec, config_dir
from delay_rl_ros.netns import NetnsUnavailableError, TwoHosts
from delay_rl_ros.processes import spawn
from delay_rl_ros.ros_env import isolated_ros_env

RECORDED = ["/joint_states", "/actuation_echo", "/command", "/learner/effective_action"]


class _NsProcesses(Processes):
    """``Processes`` whose nodes start inside a network namespace (``ns_of[name]``)."""

    def __init__(self, env: dict, log_dir: Path, ns_of: dict[str, str | None]) -> None:
        super().__init__(env, log_dir)
        self.ns_of = ns_of

    def start(self, spec: NodeSpec) -> None:
        import subprocess as sp
        log = open(self.log_dir / f"{spec.name}.log", "w")  # noqa: SIM115 - closed in stop()
        ns = self.ns_of.get(spec.name)
        cmd = [*(["ip", "netns", "exec", ns] if ns else []), *node_command(spec)]
        proc = spawn(cmd, env=self.env, stdout=log, stderr=sp.STDOUT, stdin=sp.DEVNULL)
        self.procs.append((spec, proc, log))


def _stamp(data: bytes, offset: int = 4) -> int:
    return (int.from_bytes(data[offset:offset + 4], "little", signed=True) * 10**9
            + int.from_bytes(data[offset + 4:offset + 8], "little"))


def _echo_stamps(data: bytes) -> tuple[int, int]:
    """(header.stamp, time_ref) of a serialized TimeReference, in ns."""
    length = int.from_bytes(data[12:16], "little")
    off = 12 + length
    off += -off % 4
    return _stamp(data), _stamp(data, 4 + off)


def _stack_specs(work: Path, h: float, command_timeout: float, delay: float) -> list[NodeSpec]:
    """The closed loop's four nodes: recorder, command delay, learner and sim."""
    cfg = config_dir()
    return [
        NodeSpec("recorder_node", "recorder_node", cfg / "recorder_node.yaml",
                 {"output": str(work / "bag"), "topics": RECORDED}),
        NodeSpec("delay_node", "cmd_delay", cfg / "delay_node.yaml",
                 {"input_topic": "command_undelayed", "output_topic": "command",
                  "type": "sensor_msgs/msg/JointState", "delay": delay}),
        NodeSpec("learner_node", "learner_node", cfg / "learner_node.yaml",
                 {"seed": 1, "reset_service": "", "checkpoint_period": 0.0,
                  "control_period": h, "rearm_after_silence": True},  # a cut link heals
                 {"command": "command_undelayed"}),
        NodeSpec("sim_node", "sim_node", cfg / "sim_node.yaml",
                 {"publish_period": h, "command_timeout": command_timeout, "seed": 1,
                  "wait_for_subscribers": 2}),
    ]


def _wait_until_closed(procs: _NsProcesses, specs: list[NodeSpec], work: Path) -> None:
    """Wait (up to 120 s) until the sim logs the learner's first command: the loop is closed."""
    deadline = time.monotonic() + 120
    sim_log = work / "sim_node.log"
    while time.monotonic() < deadline and "first valid command" not in sim_log.read_text(
            errors="replace"):
        time.sleep(0.2)
    if "first valid command" not in sim_log.read_text(errors="replace"):
        raise RuntimeError("the loop did not close within 120 s:\n" + "\n".join(
            f"--- {s.name}\n{procs.tail(s.name)}" for s in specs))


def _run_for(hosts: TwoHosts | None, seconds: float, cut_at: float | None,
             cut_s: float) -> tuple[int, int] | None:
    """Let the loop run ``seconds``, cutting the link at ``cut_at`` for ``cut_s``.

    The cut's (down, up) wall times in ns, or None without a cut.
    """
    if cut_at is None or hosts is None:
        time.sleep(seconds)
        return None
    time.sleep(cut_at)
    down = time.time_ns()
    hosts.link(False)
    time.sleep(cut_s)
    hosts.link(True)
    cut = (down, time.time_ns())
    time.sleep(max(0.0, seconds - cut_at - cut_s))
    return cut


@dataclass
class _Recorded:
    """What the recorder's bag holds of the loop (stamps and times in ns)."""

    states: list[tuple[int, list[float]]]   # (stamp, effort) of each joint state
    echoes: list[tuple[int, int]]           # (effect instant, command stamp)
    commands: list[int]                     # log time of each delayed command
    effective: list[tuple[int, int]]        # (stamp, publish time) of each effective action


def _read_recording(bag: Path) -> _Recorded:
    from delay_rl_ros.bag import open_bag

    with open_bag(bag) as r:
        return _Recorded(
            states=[(_stamp(m.data), list(r.decode(m).effort))
                    for m in r.messages(["/joint_states"])],
            echoes=[_echo_stamps(m.data) for m in r.messages(["/actuation_echo"])],
            commands=[m.log_time_ns for m in r.messages(["/command"])],
            effective=[(_stamp(m.data), m.publish_time_ns) for m in
                       r.messages(["/learner/effective_action"])])


def _cut_result(rec: _Recorded, cut: tuple[int, int], command_timeout: float,
                h: float) -> dict:
    """How the loop went through the cut: the watchdog's stop, the resume, the gaps."""
    down, up = cut
    zero_torque = {t for t, effort in rec.states if effort == [0.0, 0.0]}
    # commands that took effect while the link was going down count as the last ones
    before = [e for e, _ in rec.echoes if e < up]
    after = [e for e, _ in rec.echoes if e > up]
    last_effect = max(before) if before else None
    zero = min((t for t in zero_torque if last_effect is not None and t > last_effect),
               default=None)
    commands = rec.commands
    gaps = np.diff(np.array(commands, dtype=np.int64)) / 1e9 if len(commands) > 1 else []
    stamps = np.array([t for t, _ in rec.states], dtype=np.int64)
    state_gap = float(np.max(np.diff(stamps)) / 1e9) if stamps.size > 1 else None
    return {
        "cut_s": (up - down) / 1e9,
        "watchdog_zero_after_last_command_s": (zero - last_effect) / 1e9
        if zero is not None else None,
        "watchdog_bound_s": command_timeout + h,
        "control_resumed_after_link_up_s": (min(after) - up) / 1e9 if after else None,
        "largest_command_gap_in_bag_s": float(np.max(gaps)) if len(gaps) else None,
        "largest_state_gap_in_bag_s": state_gap,
        "updates_across_the_cut": sum(1 for stamp, pub in rec.effective
                                      if stamp < down and pub > up),
    }


def stack_run(hosts: TwoHosts | None, seconds: float, cut_at: float | None = None,
              cut_s: float = 2.0, h: float = 0.05, command_timeout: float = 0.25,
              delay: float = 0.0) -> dict:
    """The closed loop with a recorder; across ``hosts`` (None: one host); optional cut."""
    work = Path(tempfile.mkdtemp(prefix="bench_two_hosts_"))
    env = isolated_ros_env()
    if hosts is not None:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
        env["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"
    specs = _stack_specs(work, h, command_timeout, delay)
    ns_of = ({"recorder_node": hosts.ns["a"], "sim_node": hosts.ns["a"],
              "cmd_delay": hosts.ns["b"], "learner_node": hosts.ns["b"]} if hosts else {})
    procs = _NsProcesses(env, work, ns_of)
    cut: tuple[int, int] | None = None
    try:
        for spec in specs:
            procs.start(spec)
        _wait_until_closed(procs, specs, work)
        cut = _run_for(hosts, seconds, cut_at, cut_s)
        dead = procs.dead()
    finally:
        if hosts is not None:
            try:
                hosts.link(True)
            except NetnsUnavailableError:
                pass
        procs.stop(timeout=10.0)
    logs = {s.name: (work / f"{s.name}.log").read_text(errors="replace") for s in specs}
    rec = _read_recording(work / "bag")
    loop = [(effect - obs) / 1e9 for effect, obs in rec.echoes
            if obs > 0 and (cut is None or not cut[0] - 10**9 < effect < cut[1] + 2 * 10**9)]
    result = {"across_link": hosts is not None, "h_s": h, "injected_delay_s": delay,
              "seconds": seconds, "dead_before_stop": dead,
              "loop_latency": summarize(loop, "ms") if loop else None,
              "bag_counts": {"joint_states": len(rec.states), "actuation_echo": len(rec.echoes),
                             "command": len(rec.commands),
                             "effective_action": len(rec.effective)},
              "crashed": [n for n, text in logs.items() if "Traceback" in text]}
    if cut is not None:
        result["cut"] = _cut_result(rec, cut, command_timeout, h)
    shutil.rmtree(work, ignore_errors=True)
    return result


def run(quick: bool = False) -> dict:
    """Entry point of ``delay-rl bench two_hosts``: same host, across the link, with a cut."""
    seconds = 10.0 if quick else 30.0
    out: dict = {"load_average_1min_before": load_average()}
    out["same_host"] = stack_run(None, seconds)
    try:
        hosts = TwoHosts()
    except NetnsUnavailableError as exc:
        out["two_hosts"] = {"skipped": str(exc)}
        return out
    try:
        out["two_hosts"] = stack_run(hosts, seconds)
        out["two_hosts_cut"] = stack_run(hosts, seconds, cut_at=seconds / 3)
    finally:
        hosts.close()
    out["load_average_1min_after"] = load_average()
    return out
