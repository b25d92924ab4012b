"""Soak (issue 9): the stack at h = 2 ms (500 Hz) with recording, for 10 minutes.

sim_node + learner_node + recorder_node in their own processes on an isolated domain; the sim
starts its run once the learner and the recorder both subscribe, so the bag holds every state
from the first. Measured:

* observations the learner missed (its ``missed_observations``: gaps in the stamps it got) and
  the sim's skipped ticks, over the whole run;
* resident memory (RSS) of every process, sampled every ``sample_period`` after a warm-up:
  first and last sample, max, change in % (flat = within ±5 %);
* the bag after a clean stop: ``joint_states`` messages vs the sim's ``states_published`` and
  gaps in their stamps (a state lost anywhere between sim and disk shows as a gap), and the
  recorder's own count ("bag closed: N messages") vs what the bag holds.

``delay-rl bench soak`` runs 600 s (``--quick``: 30 s). Run it once, in the background, under
``nice``: it keeps both cores of a small VM busy.
"""

from __future__ import annotations

import re
import tempfile
import time
from pathlib import Path

import numpy as np
import psutil

from delay_rl_ros.analysis.cdr import header_stamp_ns
from delay_rl_ros.bag import open_bag
from delay_rl_ros.bench.speed.live import _diag_of, _Probe
from delay_rl_ros.bench.stats import load_average
from delay_rl_ros.bringup.node_processes import Processes
from delay_rl_ros.graph import NodeSpec, config_dir
from delay_rl_ros.ros_env import isolated_ros_env

PERIOD = 0.002
RECORDED = ("/joint_states", "/actuation_echo", "/command")


def _stamps_ns(reader, topic: str) -> np.ndarray:
    """header.stamp of every recorded message."""
    return np.array(sorted(header_stamp_ns(m.data) for m in reader.messages([topic])),
                    dtype=np.int64)


def _sample_memory(procs: Processes, probe, rss: dict[str, list[int]], seconds: float,
                   sample_period: float) -> None:
    """Every node's resident memory every ``sample_period`` for ``seconds``, and at the end."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for spec, proc, _ in procs.procs:
            rss[spec.name].append(psutil.Process(proc.pid).memory_info().rss)
        probe.spin(min(sample_period, max(0.0, end - time.monotonic())))
    for spec, proc, _ in procs.procs:
        rss[spec.name].append(psutil.Process(proc.pid).memory_info().rss)


def _bag_check(bag: Path, recorder_log: Path, period: float) -> dict:
    """The recorded bag against what the recorder says it wrote; gaps in the joint states."""
    closed = re.search(r"bag closed: (\d+) messages", recorder_log.read_text(errors="replace"))
    with open_bag(bag) as reader:
        counts = {t: info.message_count for t, info in reader.topics.items()}
        stamps = _stamps_ns(reader, "/joint_states")
        indexed = reader.indexed
    steps = np.round(np.diff(stamps) / (period * 1e9)).astype(np.int64) if stamps.size > 1 \
        else np.zeros(0, np.int64)
    return {"path": str(bag), "indexed": indexed, "counts": counts,
            "recorder_says_written": int(closed.group(1)) if closed else None,
            "bag_total": sum(counts.values()),
            "joint_states_gaps": int((steps > 1).sum()),
            "joint_states_missing_in_gaps": int(np.maximum(steps - 1, 0).sum()),
            "joint_states_duplicates": int((steps == 0).sum())}


def soak_run(seconds: float, period: float = PERIOD, warmup: float = 10.0,
             sample_period: float = 10.0) -> dict:
    """Run recorder, learner and sim for ``seconds``; their memory, counters and bag."""
    env = isolated_ros_env()
    cfg = config_dir()
    work = Path(tempfile.mkdtemp(prefix="bench_soak_"))
    bag = work / "bag"
    specs = [
        NodeSpec("recorder_node", "recorder_node", cfg / "recorder_node.yaml",
                 {"output": str(bag), "topics": list(RECORDED)}),
        NodeSpec("learner_node", "learner_node", cfg / "learner_node.yaml",
                 {"control_period": period, "episode_duration": 3.0, "seed": 1,
                  "reset_service": ""}),
        NodeSpec("sim_node", "sim_node", cfg / "sim_node.yaml",
                 {"publish_period": period, "seed": 1, "wait_for_subscribers": 2}),
    ]
    procs = Processes(env, work)
    probe = _Probe(int(env["ROS_DOMAIN_ID"]))
    rss: dict[str, list[int]] = {s.name: [] for s in specs}
    t_start = time.monotonic()
    try:
        for spec in specs:
            procs.start(spec)
        deadline = time.monotonic() + 60
        while not _diag_of(probe, "learner_node").get("observations", "0") != "0" \
                and time.monotonic() < deadline:
            probe.spin(0.2)
        probe.spin(warmup)
        _sample_memory(procs, probe, rss, seconds, sample_period)
        probe.spin(1.5)
        learner, sim = _diag_of(probe, "learner_node"), _diag_of(probe, "sim_node")
        dead = procs.dead()
    finally:
        procs.stop(timeout=20.0)
        probe.close()
    wall = time.monotonic() - t_start
    memory = {name: {"first_mb": v[0] / 2**20, "last_mb": v[-1] / 2**20,
                     "max_mb": max(v) / 2**20, "change_pct": 100 * (v[-1] - v[0]) / v[0],
                     "samples": len(v)}
              for name, v in rss.items() if v}
    return {
        "period_s": period, "seconds": seconds, "wall_s": wall, "dead_before_stop": dead,
        "learner": {k: float(learner.get(k, "nan")) for k in
                    ("received", "observations", "missed_observations", "dropped_inputs",
                     "lost_commands", "updates", "episodes")},
        "sim": {k: float(sim.get(k, "nan")) for k in
                ("states_published", "ticks_skipped", "watchdog_trips", "dropped_total")},
        "memory": memory,
        "memory_flat_5pct": all(abs(m["change_pct"]) <= 5.0 for m in memory.values()),
        "bag": _bag_check(bag, work / "recorder_node.log", period),
    }


def run(quick: bool = False) -> dict:
    """Entry point of ``delay-rl bench soak``."""
    before = load_average()
    result = soak_run(30.0 if quick else 600.0, warmup=5.0 if quick else 10.0,
                      sample_period=5.0 if quick else 10.0)
    return {"load_average_1min_before": before, "load_average_1min_after": load_average(),
            **result}
