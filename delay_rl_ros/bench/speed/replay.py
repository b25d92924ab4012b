"""What a replay loses at its exit, and what waiting for the acknowledgements costs (issue 29 §1).

A bag of ``MESSAGES`` reliable JointStates 10 ms apart is replayed by ``replay_node``
processes started together, each onto its own ``/r<k>/joint_states`` (a learner's input, so
``wait_for_acked`` ``auto`` waits), each heard by a subscription of an in-process probe that
exists before the replay starts (``wait_for_subscribers`` 1: the live graph a learner is in),
while one core is kept busy by a spinning process. A reliable message whose first sending a
subscriber did not take (it came before that subscriber had matched the writer, which a busy
machine delays) is sent again only while its writer lives: a replay that exits at once can
lose it for good.

Per mode (``never``: exit after the last message; ``always``: wait for every acknowledgement,
what ``auto`` does here) and in the same run: the messages each subscriber holds once its
replay has exited (given ``SETTLE_S`` more to arrive), how many replays delivered all of them,
the replay's own wait for the acknowledgements (its final log line) and each process's wall
time from its start to its exit (median and p99).
"""

from __future__ import annotations

import contextlib
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from delay_rl_ros.bench.stats import load_average, summarize
from delay_rl_ros.graph import NodeSpec, config_dir
from delay_rl_ros.processes import spawn, stop_process_group

MESSAGES = 40
SETTLE_S = 1.0  # how long a subscriber may still receive after its replay exited
NS = 1_000_000_000
T0 = 1_750_000_000 * NS
ACKED = re.compile(r"acknowledged after ([0-9.]+) ms")


def write_bag(folder: Path, messages: int = MESSAGES) -> Path:
    """``messages`` reliable ``/a`` JointStates, 10 ms apart."""
    from delay_rl_ros.analysis import encode_joint_state
    from delay_rl_ros.bag import BagWriter, qos_profile_dict

    with BagWriter(folder) as w:
        a = w.add_topic("/a", "sensor_msgs/msg/JointState",
                        qos_profiles=[qos_profile_dict("unknown", 0, "reliable", "volatile")])
        for i in range(messages):
            t = T0 + i * 10_000_000
            w.write(a, encode_joint_state(t, ("joint1",), (i * 0.1,), (0.0,), ()), t)
    return folder


@contextlib.contextmanager
def busy_core(seconds: float) -> Iterator[subprocess.Popen]:
    """One CPU-bound process beside the block, ending by itself after ``seconds`` at most and
    killed when the block ends."""
    proc = spawn([sys.executable, "-c", "import time\nend = time.monotonic() + "
                  f"{float(seconds)}\nwhile time.monotonic() < end:\n    pass"])
    try:
        yield proc
    finally:
        proc.kill()
        proc.wait(10)


def replay_round(bag: Path, replays: int, mode: str, rate: float = 4.0,
                 timeout: float = 60.0) -> list[dict]:
    """``replays`` replays of ``bag`` started together on an isolated domain in ``mode``; per
    replay: exit code, messages its subscriber got, its ack wait (ms, None: it did not wait),
    its wall time (s) and its log. Every process is stopped, also on failure."""
    from sensor_msgs.msg import JointState

    from delay_rl_ros.bringup.node_processes import node_command
    from delay_rl_ros.bringup.probe import ProbeNode
    from delay_rl_ros.ros_env import isolated_ros_env

    env = isolated_ros_env()
    probe = ProbeNode("replay_probe", int(env["ROS_DOMAIN_ID"]))
    probe.spin_step = 0.005
    heard = [0] * replays
    for k in range(replays):
        probe.node.create_subscription(
            JointState, f"/r{k}/joint_states",
            lambda _m, k=k: heard.__setitem__(k, heard[k] + 1), 1000,  # reliable, keep 1000
            raw=True)
    logs = Path(tempfile.mkdtemp(prefix="bench_replay_"))
    procs: list[tuple[subprocess.Popen, Path, float]] = []
    ended: dict[int, float] = {}
    try:
        for k in range(replays):
            log = logs / f"replay{k}.log"
            with open(log, "w") as out:
                procs.append((spawn(node_command(NodeSpec(
                    "replay_node", "replay_node", config_dir() / "replay_node.yaml",
                    {"bag": str(bag), "rate": float(rate), "wait_for_subscribers": 1,
                     "wait_for_acked": mode}, {"/a": f"/r{k}/joint_states"})),
                    env=env, stdout=out, stderr=subprocess.STDOUT), log, time.monotonic()))

        def all_ended() -> bool:
            for k, (proc, _, _) in enumerate(procs):
                if k not in ended and proc.poll() is not None:
                    ended[k] = time.monotonic()
            return len(ended) == replays

        probe.spin_until(all_ended, timeout)
        probe.spin_until(lambda: min(heard) >= MESSAGES, SETTLE_S)
    finally:
        for proc, _, _ in procs:
            stop_process_group(proc)
        probe.close()
    rows = []
    for k, (proc, log, started) in enumerate(procs):
        text = log.read_text(errors="replace")
        acked = ACKED.search(text)
        rows.append({"exit": proc.returncode, "heard": heard[k],
                     "ack_wait_ms": float(acked.group(1)) if acked else None,
                     "wall_s": ended.get(k, float("nan")) - started, "log": text})
    return rows


def _summary(rows: list[dict]) -> dict:
    waits = [r["ack_wait_ms"] for r in rows if r["ack_wait_ms"] is not None]
    return {"heard": [r["heard"] for r in rows],
            "complete": f"{sum(r['heard'] == MESSAGES for r in rows)} of {len(rows)}",
            "exit_codes": sorted({r["exit"] for r in rows}, key=str),
            "wall_s": summarize([r["wall_s"] for r in rows], "s"),
            "ack_wait_ms": summarize(np.array(waits) / 1e3, "ms") if waits else None,
            "load_average_after": load_average()}


def run(quick: bool = False) -> dict:
    """The suite for ``delay-rl bench replay``, one core kept busy throughout. Delivery: per
    mode (``never``, then ``always``) ten replays (five with ``quick``) in rounds of five
    started together. Cost: single replays, the modes alternating, five of each (two with
    ``quick``): a replay's wall time from its start to its exit, alone on the domain (in a
    round of five the others' start-up hides it)."""
    rounds = 1 if quick else 2
    pairs = 2 if quick else 5
    out: dict = {"messages_per_replay": MESSAGES, "replays_per_round": 5, "rounds": rounds,
                 "single_replays_per_mode": pairs, "busy_processes": 1, "settle_s": SETTLE_S,
                 "load_average_before": load_average()}
    with tempfile.TemporaryDirectory(prefix="bench_replay_") as tmp:
        bag = write_bag(Path(tmp) / "bag")
        with busy_core(900.0):
            out["delivery"] = {
                mode: _summary([r for _ in range(rounds) for r in replay_round(bag, 5, mode)])
                for mode in ("never", "always")}
            single: dict[str, list[dict]] = {"never": [], "always": []}
            for _ in range(pairs):
                for mode, rows in single.items():
                    rows += replay_round(bag, 1, mode)
            out["cost_single_replay"] = {mode: _summary(rows) for mode, rows in single.items()}
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(run(quick="--quick" in sys.argv), indent=2))
