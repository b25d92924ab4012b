"""``delay-rl train`` speed (issue 10): agent + environment steps per second on one core, with
every command's delay drawn from a measured empirical distribution, through the same
``train_run`` the CLI uses (the learner's full 2^22-weight table, chunks of 250 episodes).

Baseline in the same run: the same training at the distribution's median only (constant
delay, no sampling). Target: >= 100,000 steps/s per core with the sampling on.

Issue 22 rows: the same training on the MuJoCo plant (the paper's arm as MJCF, through
``core.runs.plant_arm``: one ``mj_step(nstep=n)`` per constant-command segment and one jitted
learning call per control step), nominal and with domain randomization (knobs drawn per
episode). Target: >= 10,000 steps/s per core on the nominal MuJoCo plant.
"""

from __future__ import annotations

import time

import numpy as np

from delay_rl_ros.core.live.learner_parameters import load_learner_parameters
from delay_rl_ros.experiments.delays import empirical_delay
from delay_rl_ros.experiments.train import CHUNK_EPISODES, TrainSpec, train_run


def _rates(spec: TrainSpec, repeats: int) -> dict:
    """Steps per wall second and per CPU second of this process (= per core: on a shared
    machine the wall rate also counts the time other jobs held the core)."""
    wall, cpu = [], []
    for rep in range(repeats):
        spec.seed = rep
        c0 = time.process_time()
        result, _ = train_run(spec)
        wall.append(result.steps_per_second)
        cpu.append(result.episodes * result.episode_steps / (time.process_time() - c0))
    return {"unit": "steps/s", "n": repeats, "median": float(np.median(wall)),
            "min": float(np.min(wall)), "max": float(np.max(wall)),
            "per_cpu_second_median": float(np.median(cpu)),
            "per_cpu_second_min": float(np.min(cpu)),
            "steps_per_repeat": spec.episodes * 60}


def run(quick: bool = False) -> dict:
    params, _ = load_learner_parameters("config/learner_node.yaml")
    rng = np.random.default_rng(0)
    # a live loop's shape: a floor at the injected delay, a skewed transport tail
    delays = empirical_delay(0.040 + rng.gamma(2.0, 0.006, 2000), "synthetic live loop")
    episodes = 2 * CHUNK_EPISODES if quick else 8 * CHUNK_EPISODES
    repeats = 3 if quick else 5
    warm = TrainSpec(params | {"table_size": 2**10}, delays, 10, eval_episodes=1)
    train_run(warm)  # kernels loaded before timing
    empirical = _rates(TrainSpec(params, delays, episodes, eval_episodes=1), repeats)
    median = _rates(TrainSpec(params, delays.at_median(), episodes, eval_episodes=1), repeats)
    plant_episodes = 50 if quick else 2 * CHUNK_EPISODES
    train_run(TrainSpec(params | {"table_size": 2**10}, delays, 2, eval_episodes=1,
                        plant="mujoco"))  # the plant path's kernels loaded before timing
    mujoco = _rates(TrainSpec(params, delays, plant_episodes, eval_episodes=1,
                              plant="mujoco"), repeats)
    randomized = _rates(TrainSpec(params, delays, plant_episodes, eval_episodes=1,
                                  plant="mujoco", randomize=True), repeats)
    return {"delay": delays.as_dict(),
            "train_empirical_delay_sampling": empirical | {"target": 100_000},
            "train_constant_delay_baseline": median,
            "sampling_cost": 1.0 - empirical["median"] / median["median"],
            "train_mujoco_paper_arm": mujoco | {"target": 10_000},
            "train_mujoco_paper_arm_randomized": randomized,
            "mujoco_over_analytic": mujoco["median"] / empirical["median"]}
