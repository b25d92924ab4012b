"""Compile (or load from numba's cache) every jitted kernel ahead of time.

``cache=True`` stores compiled kernels next to the modules (or in ``NUMBA_CACHE_DIR``), so the
first process after an install pays the compile once (``delay-rl warmup``, run by
``scripts/setup_venv.sh``) and every later start — the live learner's included — loads them in
milliseconds.
"""

from __future__ import annotations

import time

import numpy as np


def warmup() -> float:
    """Run each kernel once on representative inputs; returns the seconds it took."""
    t0 = time.perf_counter()
    from delay_rl_ros.core.envs.two_link_arm import torque_grid
    from delay_rl_ros.core.envs.wmaze import LARGE_WMAZE
    from delay_rl_ros.core.identification.delay_identification import (
        warm_up as warm_up_identification,
    )
    from delay_rl_ros.core.learning.agents import TDAgent
    from delay_rl_ros.core.learning.q_functions import TabularQ
    from delay_rl_ros.core.runs.arm import paper_arm_q, run_arm
    from delay_rl_ros.core.runs.wmaze import run_wmaze
    from delay_rl_ros.core.timing.effective_action import effective_action

    q = paper_arm_q(table_size=2**12)
    agent = TDAgent(q, "dSARSA(0.92)", alpha=0.4, gamma=0.98, epsilon=0.05, seed=0)
    s = np.zeros(4)
    a, _ = agent.select_action(s)
    agent.learn(s, torque_grid()[a], -1.0, s, torque_grid()[a])
    tab = TDAgent(TabularQ(2, 2), "dQ(0)", alpha=0.1, gamma=0.9, epsilon=0.1, seed=0)
    tab.learn(0, 1, -1.0, 1, 0)
    effective_action([[0.0, 0.0], [1.0, 1.0]], 1, 0.74)
    for method in ("dSARSA(0.92)", "SARSA(0.92)+aug", "dQ(0.92)", "dSARSA(0.92)+hyb"):
        for effective in ("measured", "constant"):
            run_arm(method, delay_steps=0.74, n_episodes=1, episode_seconds=0.1,
                    table_size=2**12, effective=effective)
    # the step-by-step env (tests, the Python-API baseline) and the hybrid's Python scores
    from delay_rl_ros.core.envs.delayed_arm import DelayedTwoLinkArmEnv

    env = DelayedTwoLinkArmEnv(delay_steps=0.74, seed=0)
    env.reset()
    env.step(torque_grid()[0])
    paper_arm_q(1, table_size=2**10, hybrid=True).grid_values(np.zeros(6))
    # the plant-engine runs (train arm --plant) and the plant knobs' integrator
    from delay_rl_ros.core.plants import PlantKnobs, make_engine
    from delay_rl_ros.core.runs.plant_arm import run_plant_arm

    run_plant_arm("dSARSA(0.92)", make_engine("analytic"), delay_steps=0.5, n_episodes=1,
                  episode_seconds=0.1)
    make_engine("analytic", knobs=PlantKnobs(coulomb_friction=0.01, motor_lag=0.01)).step(
        np.zeros(4), np.zeros(2), 0.05, np.zeros(2))
    run_wmaze(LARGE_WMAZE, "dSARSA(0.8)", 0.1, n_steps=100, eval_every=100)
    warm_up_identification()
    return time.perf_counter() - t0


if __name__ == "__main__":
    print(f"numba kernels ready in {warmup():.1f} s")
