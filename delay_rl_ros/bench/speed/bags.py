"""Bag tools benchmark: ``analyze`` of a one-hour 20 Hz bag, ``learn-from-bag`` steps per second.

The bag is synthesised with :func:`~delay_rl_ros.bench.speed.stack_simulation.simulate_stack`
(re-exported here): the live stack's message flow, in one process and without DDS, in the
recorder's layout. One hour at h = 0.05 s is 72,000 joint states and as many commands,
delayed commands, echoes, delay estimates and effective actions (~430,000 messages).

Measurements (``run``):

* ``analyze``: wall time of :func:`delay_rl_ros.analysis.analyze.analyze_bag` on the bag
  (summary + the four PNGs), median of 3 runs (quick: a 10-minute bag, 1 run); baseline: one
  bare pass over all messages with the bag reader (no decoding), same bag, same run.
* ``learn_from_bag``: steps per second of the feed loop (median of 3) and end to end (read +
  decode + learn); baseline: the same ``LiveLearner`` selecting its own actions in the
  simulation (the live learner's cost per step without ROS).
"""

from __future__ import annotations

import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from delay_rl_ros.bench.speed.stack_simulation import SimulatedRun, simulate_stack
from delay_rl_ros.core.envs.two_link_arm import PAPER_DELAY

__all__ = ["SimulatedRun", "run", "simulate_stack"]


def _median_time(fn, repeats: int) -> tuple[float, list[float]]:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


def _time_learn_from_bag(bag: Path, sim: SimulatedRun, repeats: int) -> dict:
    """learn-from-bag's steps per second on ``bag``, and whether it learns what ``sim`` did."""
    from delay_rl_ros.analysis import read_run
    from delay_rl_ros.analysis.learn_from_bag import learn_from_run
    from delay_rl_ros.bag import open_bag
    from delay_rl_ros.core.live.learner_parameters import load_learner_parameters

    params, _ = load_learner_parameters(overrides={"seed": 1})
    with open_bag(bag) as r:
        t0 = time.perf_counter()
        streams = read_run(r)
        read_s = time.perf_counter() - t0
    rates, totals = [], []
    updates_equal = True
    for _ in range(repeats):
        t0 = time.perf_counter()
        learner, report = learn_from_run(streams, params)
        totals.append(time.perf_counter() - t0 + read_s)
        rates.append(report.steps_per_second)
        updates_equal &= bool(np.array_equal(learner.agent.q.weights,
                                             sim.learner.agent.q.weights))
    return {"steps": report.steps,
            "median_steps_per_s": statistics.median(rates),
            "runs_steps_per_s": rates,
            "end_to_end_median_s": statistics.median(totals),
            "read_and_decode_s": read_s,
            "target_steps_per_s": 20000,
            "weights_equal_live_reference": updates_equal,
            "baseline_live_learner_steps_per_s":
                sim.steps / sim.learner_seconds if sim.learner_seconds else 0}


def run(quick: bool = False) -> dict:
    """Synthesise the bag, time analyze and learn-from-bag (see the module docstring)."""
    from delay_rl_ros.analysis.analyze import analyze_bag
    from delay_rl_ros.bag import open_bag

    duration = 600.0 if quick else 3600.0
    repeats = 1 if quick else 3
    tmp = Path(tempfile.mkdtemp(prefix="delay_rl_bench_bags_"))
    try:
        t0 = time.perf_counter()
        sim = simulate_stack(tmp / "hour", duration, delay=PAPER_DELAY, jitter=0.002, seed=1)
        synth_s = time.perf_counter() - t0
        bag = tmp / "hour"
        size = sum(f.stat().st_size for f in bag.iterdir())

        def bare_pass():
            with open_bag(bag) as r:
                for _m in r.messages():
                    pass

        bare, _ = _median_time(bare_pass, repeats)
        n_out = [0]

        def analyze_once():
            n_out[0] += 1
            analyze_bag(bag, tmp / f"analysis{n_out[0]}")

        analyze_med, analyze_times = _median_time(analyze_once, repeats)
        return {
            "bag": {"duration_s": duration, "messages": sum(sim.counts.values()),
                    "joint_states": sim.counts.get("/joint_states", 0),
                    "size_bytes": size, "synthesis_s": synth_s},
            "analyze": {"median_s": analyze_med, "runs_s": analyze_times,
                        "target_s_for_one_hour": 30.0,
                        "baseline_bare_read_s": bare},
            "learn_from_bag": _time_learn_from_bag(bag, sim, repeats),
        }
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
