"""Core speed: one greedy selection + one dSARSA(λ) update, and arm env+agent steps per second.

Targets (issue 2): select over 25 actions + update with 16 tilings ≤ 50 µs median, ≤ 200 µs p99
through the public Python API; the tile-coded arm, environment + agent, ≥ 100,000 steps/s per
core. The baseline, measured in the same run, is the same arm learning driven step by step
through the Python API (``DelayedTwoLinkArmEnv`` + ``TDAgent``), i.e. without the jitted loop.

``arm_methods_jitted`` (issue 20): the jitted arm run of the hybrid ``dSARSA(0.92)+hyb`` beside
dSARSA(0.92) and SARSA(0.92)+aug, repeats interleaved so that the load of other jobs falls on
all three alike; per wall second and per CPU second of this process (= per core on a shared
machine). Target for the hybrid: >= 60,000 steps/s per core.
"""

from __future__ import annotations

import time

import numpy as np

from delay_rl_ros.bench.stats import load_average, summarize
from delay_rl_ros.core.envs.delayed_arm import DelayedTwoLinkArmEnv
from delay_rl_ros.core.learning.agents import TDAgent
from delay_rl_ros.core.runs.arm import paper_arm_q, run_arm
from delay_rl_ros.core.timing.effective_action import effective_action
from delay_rl_ros.core.warmup import warmup


def select_and_update_latency(samples: int) -> dict:
    """Per call of select_action + learn on a live-like stream of arm states."""
    q = paper_arm_q()
    agent = TDAgent(q, "dSARSA(0.92)", alpha=0.4, gamma=0.98, epsilon=0.05, seed=0)
    env = DelayedTwoLinkArmEnv(delay_steps=0.74, seed=0)
    s, _ = env.reset()
    grid = q.action_grid
    prev_s, prev_eff = s, np.zeros(2)
    times = np.empty(samples)
    for i in range(samples):
        s, r, _, trunc, info = env.step(grid[i % 25])
        t0 = time.perf_counter()
        a, _ = agent.select_action(s)
        agent.learn(prev_s, prev_eff, r, s, info["effective_torque"])
        times[i] = time.perf_counter() - t0
        prev_s, prev_eff = s, info["effective_torque"]
        if trunc:
            s, _ = env.reset()
            agent.end_episode()
    return summarize(times[samples // 10:], "us") | {"traces_at_end": len(agent.traces)}


def python_api_steps_per_second(steps: int) -> float:
    """Baseline: the arm learning loop written with the Python API, one step at a time."""
    q = paper_arm_q()
    agent = TDAgent(q, "dSARSA(0.92)", alpha=0.4, gamma=0.98, epsilon=0.05, seed=0)
    env = DelayedTwoLinkArmEnv(delay_steps=0.74, seed=0)
    tau = 0.74
    t0 = time.perf_counter()
    done = 0
    while done < steps:
        s, _ = env.reset()
        agent.end_episode()
        chosen = []
        a, _ = agent.select_action(s)
        chosen.append(q.action_grid[a])
        eff = effective_action(chosen, 0, tau)
        trunc = False
        while not trunc:
            s2, r, _, trunc, info = env.step(chosen[-1])
            a2, _ = agent.select_action(s2)
            chosen.append(q.action_grid[a2])
            eff2 = effective_action(chosen, len(chosen) - 1, tau)
            agent.learn(s, eff, r, s2, eff2)
            s, eff = s2, eff2
            done += 1
    return done / (time.perf_counter() - t0)


def jitted_steps_per_second(episodes: int, repeats: int) -> dict:
    rates = []
    for rep in range(repeats):
        t0 = time.perf_counter()
        returns, _, _ = run_arm("dSARSA(0.92)", delay_steps=0.74, n_episodes=episodes, seed=rep)
        rates.append(returns.size * 60 / (time.perf_counter() - t0))
    return {"unit": "steps/s", "n": repeats, "median": float(np.median(rates)),
            "min": float(np.min(rates)), "max": float(np.max(rates)),
            "steps_per_repeat": episodes * 60}


ARM_METHODS = ("dSARSA(0.92)", "SARSA(0.92)+aug", "dSARSA(0.92)+hyb")


def method_steps_per_second(methods, episodes: int, repeats: int) -> dict:
    """Per method: time per agent+environment step of each repeat (``summarize``: median, p99)
    and the steps/s they mean, by wall clock and by this process's CPU time."""
    wall = {m: [] for m in methods}
    cpu = {m: [] for m in methods}
    load_before = load_average()
    for rep in range(repeats):
        for m in methods:
            info: dict = {}
            t0, c0 = time.perf_counter(), time.process_time()
            run_arm(m, delay_steps=0.74, n_episodes=episodes, seed=rep, info=info)
            wall[m].append((time.perf_counter() - t0) / info["steps"])
            cpu[m].append((time.process_time() - c0) / info["steps"])
    out: dict = {"load_average_before": load_before, "load_average_after": load_average()}
    for m in methods:
        w, c = summarize(wall[m], "us"), summarize(cpu[m], "us")
        out[m] = {"us_per_step_wall": w, "us_per_step_cpu": c,
                  "steps_per_s_wall_median": 1e6 / w["median"],
                  "steps_per_s_wall_p99": 1e6 / w["p99"],
                  "steps_per_s_cpu_median": 1e6 / c["median"],
                  "steps_per_s_cpu_p99": 1e6 / c["p99"]}
    return out


def run(quick: bool = False) -> dict:
    compile_s = warmup()
    n = 2_000 if quick else 20_000
    latency = select_and_update_latency(n)
    jitted = jitted_steps_per_second(100 if quick else 1000, 3 if quick else 7)
    baseline = python_api_steps_per_second(3_000 if quick else 20_000)
    methods = method_steps_per_second(ARM_METHODS, 100 if quick else 1000, 3 if quick else 15)
    return {
        "warmup_seconds": compile_s,
        "select_plus_dsarsa_update": latency | {"target_median_us": 50, "target_p99_us": 200},
        "arm_env_plus_agent_jitted": jitted | {"target": 100_000},
        "arm_env_plus_agent_python_api_baseline": {"unit": "steps/s", "value": baseline},
        "speedup_over_python_api": jitted["median"] / baseline,
        "arm_methods_jitted": methods | {"target_hybrid_steps_per_s_per_core": 60_000},
    }
