"""The real-arm path over DDS: sim_node's ros2_control profile + learner_node in identify mode.

sim_node publishes ``joint_states`` at 500 Hz, takes ``Float64MultiArray`` commands only, adds a
30 ms drive latency nobody reports and publishes the truth on ``sim/actuation_truth``; the
learner acts every 50 ms (20 Hz) on those states with ``delay_source: identify``. Reported:

* missed control steps (gaps > h in the states the learner received; target 0), control steps
  taken vs the 20 per second expected, states the learner received vs the sim published;
* the lag of the learner: command arrival at the sim − the stamp of its observation (p50/p99);
  a learner falling behind its 500 Hz input would show it growing;
* the identified effect instants (``learner/identified_effect``) against the truth: per-command
  error p50/p95, share of commands identified; the running estimate against the truth's median;
* CPU per node, the learner's compute time, resident memory at start and end.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
from sensor_msgs.msg import TimeReference

from delay_rl_ros.bench.speed.live import _diag_of, _Probe, echo_stamps, sample_nodes
from delay_rl_ros.bench.stats import summarize
from delay_rl_ros.bringup.node_processes import Processes
from delay_rl_ros.graph import NodeSpec, config_dir
from delay_rl_ros.ros_env import isolated_ros_env

H = 0.05
DRIVE_LATENCY = 0.030


class _HardwareProbe(_Probe):
    def __init__(self, domain_id: int) -> None:
        super().__init__(domain_id)
        self.truth: list[tuple[float, float]] = []  # (arrival, effect)
        self.identified: dict[float, float] = {}  # command stamp -> identified effect
        self.node.create_subscription(TimeReference, "sim/actuation_truth", self._on_truth,
                                      1000, raw=True)
        self.node.create_subscription(TimeReference, "learner/identified_effect",
                                      self._on_identified, 1000, raw=True)

    def _on_truth(self, data: bytes) -> None:
        effect, arrival = echo_stamps(data)
        self.truth.append((arrival, effect))

    def _on_identified(self, data: bytes) -> None:
        effect, stamp = echo_stamps(data)
        self.identified[round(stamp, 6)] = effect


def _match_identified(identified: dict[float, float], truth: list[tuple[float, float]]):
    """Each applied command ↔ its identified effect: (lag, error, true delay, identified delay).

    The command stamp is the latest identified stamp before the arrival (h ≫ transport); the
    lag = arrival − that stamp. Commands without one within h/2 are skipped.
    """
    stamps = np.array(sorted(identified))
    lag, errors, true_delays, ident_delays = [], [], [], []
    for arrival, effect in truth:
        i = int(np.searchsorted(stamps, arrival, side="right")) - 1
        if i < 0 or arrival - stamps[i] >= H / 2:
            continue
        s = float(stamps[i])
        lag.append(arrival - s)
        errors.append(identified[s] - effect)
        true_delays.append(effect - s)
        ident_delays.append(identified[s] - s)
    return lag, errors, true_delays, ident_delays


def _identification(errors: list, true_delays: list, ident_delays: list,
                    applied: int) -> dict:
    """How many applied commands were identified, how well, and the delays' medians."""
    errors_ms = np.abs(np.array(errors)) * 1e3
    return {
        "identified_commands": len(errors),
        "identified_share_of_applied": len(errors) / max(1, applied),
        "identified_error_ms": ({"median": float(np.median(errors_ms)),
                                 "p95": float(np.percentile(errors_ms, 95)),
                                 "max": float(errors_ms.max())} if errors else None),
        "true_delay_ms_median": float(np.median(true_delays) * 1e3) if errors else None,
        "identified_delay_ms_median": float(np.median(ident_delays) * 1e3) if errors else None,
    }


def _hardware_specs(state_period: float, late_tick_window: float) -> list[NodeSpec]:
    """sim_node in its ros2_control profile (a hidden drive latency) and an identifying learner."""
    cfg = config_dir()
    return [
        NodeSpec("sim_node", "sim_node", cfg / "sim_node.yaml",
                 {"hardware_profile": "ros2_control", "publish_period": state_period,
                  "actuation_latency": DRIVE_LATENCY, "seed": 1,
                  "late_tick_window": late_tick_window}),
        NodeSpec("learner_node", "learner_node", cfg / "learner_node.yaml",
                 {"control_period": H, "delay_source": "identify", "publish_ros2_control": True,
                  "epsilon": 0.2, "seed": 1}),
    ]


def hardware_run(seconds: float, warmup: float = 5.0, state_period: float = 0.002,
                 late_tick_window: float = 0.5) -> dict:
    """One run. ``late_tick_window`` 0.5 s (the sim's default is 0.1): on a loaded VM the sim's
    tick thread can lose the CPU for > 0.1 s and would then skip reads — a hole in the states
    that real hardware (which samples on time; only the transport is late) would not have."""
    env = isolated_ros_env()
    specs = _hardware_specs(state_period, late_tick_window)
    procs = Processes(env, Path(tempfile.mkdtemp(prefix="bench_hardware_")))
    probe = _HardwareProbe(int(env["ROS_DOMAIN_ID"]))
    rss: dict[str, list[int]] = {s.name: [] for s in specs}
    cpu: dict[str, list[tuple[float, float]]] = {s.name: [] for s in specs}
    try:
        for spec in specs:
            procs.start(spec)
        deadline = time.monotonic() + 60
        while not (probe.truth and probe.identified) and time.monotonic() < deadline:
            probe.spin(0.1)
        probe.spin(warmup)
        probe.spin(1.5)
        d0, s0 = dict(_diag_of(probe, "learner_node")), dict(_diag_of(probe, "sim_node"))
        n_truth0 = len(probe.truth)
        wall0 = time.monotonic()
        sample_nodes(procs, probe, rss, cpu, seconds)
        wall = time.monotonic() - wall0
        probe.spin(1.5)
        d1, s1 = _diag_of(probe, "learner_node"), _diag_of(probe, "sim_node")
    finally:
        procs.stop()
        probe.close()

    def delta(a: dict, b: dict, key: str) -> float:
        return float(b.get(key, "nan")) - float(a.get(key, "nan"))

    truth = probe.truth[n_truth0:]
    lag, errors, true_delays, ident_delays = _match_identified(probe.identified, truth)
    memory = {name: {"start_mb": v[0] / 2**20, "end_mb": v[-1] / 2**20,
                     "change_pct": 100 * (v[-1] - v[0]) / v[0]} for name, v in rss.items() if v}
    return {
        "seconds": seconds, "control_period_s": H, "state_period_s": state_period,
        "sim_late_tick_window_s": late_tick_window,
        "drive_latency_s": DRIVE_LATENCY,
        "missed_control_steps": delta(d0, d1, "missed_control_steps"),
        "state_gaps": delta(d0, d1, "state_gaps"),
        "control_steps": delta(d0, d1, "control_steps"),
        "control_steps_expected": round(wall / H),
        "learner_received_states": delta(d0, d1, "received"),
        "sim_published_states": delta(s0, s1, "states_published"),
        "sim_ticks_skipped": delta(s0, s1, "ticks_skipped"),
        "dropped_inputs": float(d1.get("dropped_inputs", "nan")),
        "commands_applied": len(truth),
        "lag_observation_to_arrival": summarize(lag, "ms") if lag else None,
        **_identification(errors, true_delays, ident_delays, len(truth)),
        "learner_estimate_ms_end": float(d1.get("control_delay_s", "nan")) * 1e3,
        "learner_compute_us": {"p50": float(d1.get("compute_time_us_p50", "nan")),
                               "p99": float(d1.get("compute_time_us_p99", "nan"))},
        "cpu_percent_of_one_core": {name: 100 * (v[-1][1] - v[0][1]) / (v[-1][0] - v[0][0])
                                    for name, v in cpu.items() if len(v) > 1},
        "memory": memory,
    }


def run(quick: bool = False) -> dict:
    return {"targets": {"missed_control_steps": 0},
            "ros2_control_500hz_20hz_identify": hardware_run(30.0 if quick else 600.0)}
