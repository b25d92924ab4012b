"""The learning step's cost on its three paths (issue 27): jitted arm runs, W-maze runs and a live
observation through the Python agents, each as median and p99 over repeats.

* ``arm``: ``run_arm`` (environment + tile-coded agent, one jitted loop) for dSARSA(0.92),
  SARSA(0.92)+aug and the hybrid at τ_d = 0.74, in steps per CPU second of this process;
* ``wmaze``: ``run_wmaze`` (large W-maze, dSARSA(0), delay 2, greedy evaluations included) in
  agent steps per CPU second;
* ``live_observation``: one observation of the live learner (``LiveLearner``: observe, select,
  send, echo, the update it releases) on a synthetic stream, in µs of CPU per observation;
  through ``TDAgent.learn``, i.e. the kernel called from Python.

The repeats of the three are interleaved so that other jobs' load falls on each alike; the
machine floor (a bare Python loop of the same length) is measured in the same run. To compare
two commits, run the suite in each checkout in turn (``docs/BENCHMARKS.md``).
"""

from __future__ import annotations

import time

import numpy as np

from delay_rl_ros.bench.stats import load_average, summarize
from delay_rl_ros.core.envs.wmaze import LARGE_WMAZE
from delay_rl_ros.core.agents import make_agent
from delay_rl_ros.core.live_learner import LearnerConfig, LiveLearner
from delay_rl_ros.core.runs.arm import paper_arm_q, run_arm
from delay_rl_ros.core.runs.wmaze import run_wmaze
from delay_rl_ros.core.warmup import warmup

ARM_METHODS = ("dSARSA(0.92)", "SARSA(0.92)+aug", "dSARSA(0.92)+hyb")


def _cpu(fn) -> tuple[float, object]:
    t0 = time.process_time()
    out = fn()
    return time.process_time() - t0, out


def _arm(method: str, episodes: int) -> float:
    info: dict = {}
    dt, _ = _cpu(lambda: run_arm(method, delay_steps=0.74, n_episodes=episodes, seed=1,
                                 table_size=2**20, info=info))
    return info["steps"] / dt


def _wmaze(steps: int) -> float:
    dt, _ = _cpu(lambda: run_wmaze(LARGE_WMAZE, "dSARSA(0)", 0.4, delay=2, n_steps=steps,
                                   eval_every=steps // 4, seed=1))
    return steps / dt


def _live(observations: int) -> float:
    """CPU seconds per observation of a LiveLearner fed a synthetic arm stream with echoes."""
    q = paper_arm_q(table_size=2**20)
    agent = make_agent(q, "dSARSA(0.92)", alpha=0.4, gamma=0.98, epsilon=0.05, seed=0)
    learner = LiveLearner(agent, LearnerConfig(delay_source="echo", episode_steps=60))
    rng = np.random.default_rng(0)
    states = rng.uniform(-3, 3, (observations, 4))
    h = learner.config.h

    def feed() -> None:
        for k in range(observations):
            t = k * h
            d = learner.observe(t, states[k])
            if d.episode_over:  # the node sends nothing then
                learner.finish_episode(t)
                continue
            learner.command_sent(d.stamp, t, t)
            learner.echo(d.stamp, t + 0.74 * h)
            learner.process(t)

    dt, _ = _cpu(feed)
    return dt / observations


def _floor(n: int) -> float:
    """CPU seconds per iteration of a bare Python loop (the machine's floor, this run)."""
    dt, _ = _cpu(lambda: sum(i * i for i in range(n)))
    return dt / n


def run(quick: bool = False) -> dict:
    """Median and p99 of each figure over interleaved repeats."""
    warmup()
    repeats = 3 if quick else 9
    episodes, maze_steps, observations = (100, 20_000, 500) if quick else (1000, 200_000, 3000)
    load_before = load_average()
    arm = {m: [] for m in ARM_METHODS}
    maze, live, floor = [], [], []
    for _ in range(repeats):
        for m in ARM_METHODS:
            arm[m].append(_arm(m, episodes))
        maze.append(_wmaze(maze_steps))
        live.append(_live(observations))
        floor.append(_floor(200_000))

    def low(values: list[float]) -> float:  # the p99 of a rate: its 1st percentile
        return float(np.percentile(values, 1))

    return {
        "load_average_before": load_before, "load_average_after": load_average(),
        "repeats": repeats,
        "arm_steps_per_cpu_s": {m: {"median": float(np.median(v)), "p99": low(v), "runs": v}
                                for m, v in arm.items()},
        "wmaze_agent_steps_per_cpu_s": {"median": float(np.median(maze)), "p99": low(maze),
                                        "runs": maze},
        "live_observation_cpu_us": summarize(live, "us"),
        "machine_floor_loop_us": summarize(floor, "us"),
    }
