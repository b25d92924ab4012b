"""What more joints cost (issue 28, item 6): training and one live observation for n = 2, 3
and 4 joints, beside today's two-joint figure (the paper's analytic arm), in the same run.

* ``train``: ``run_plant_arm`` (dSARSA(0.92), τ_d = 0.8, the product coding: k = 5 levels per
  joint, 5ⁿ actions) on a MuJoCo chain of n links in the vertical plane, in control steps per
  CPU second of this process (one core); for n = 3 also on the shipped
  ``three_link_vertical_arm.xml``; for n = 2 also on the analytic plant (the jitted paper's
  arm), today's figure;
* ``observation``: one observation of the live learner (``LiveLearner`` over the chain's
  description: observe, select over the 5ⁿ grid, send, echo, the update it releases) in CPU µs,
  the cost of the learning step as the live path pays it;
* the machine's floor (a bare Python loop) in the same run.

Repeats are interleaved so that other jobs' load falls on each alike; rates are reported as
median and p99 (the 1st percentile of a rate), costs as median and p99.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from delay_rl_ros.bench.stats import load_average, summarize
from delay_rl_ros.core.arm.arm_description import ArmDescription
from delay_rl_ros.core.learning.agents import make_agent
from delay_rl_ros.core.live.live_learner import LearnerConfig, LiveLearner
from delay_rl_ros.core.plants import make_engine
from delay_rl_ros.core.runs.plant_arm import run_plant_arm
from delay_rl_ros.core.warmup import warmup

JOINT_COUNTS = (2, 3, 4)
DELAY_STEPS = 0.8


def chain_mjcf(n: int) -> str:
    """An n-link arm in the vertical plane (hinges about −y, gravity), one motor per joint:
    0.3 m links of 1.0, 0.7, 0.4, 0.3 … kg, motors of 4, 3, 1.5, 1 … N·m, hanging at rest."""
    masses = [1.0, 0.7, 0.4] + [0.3] * max(0, n - 3)
    limits = [4.0, 3.0, 1.5] + [1.0] * max(0, n - 3)
    body = ""
    for i in reversed(range(n)):
        body = (f'<body name="l{i}" pos="{0.3 if i else 0} 0 0"><joint name="j{i}" '
                f'type="hinge" axis="0 -1 0" damping="0.04"/><inertial pos="0.15 0 0" '
                f'mass="{masses[i]}" diaginertia="0.005 0.005 0.005"/>{body}</body>')
    motors = "".join(f'<motor joint="j{i}" ctrllimited="true" ctrlrange="{-limits[i]} '
                     f'{limits[i]}"/>' for i in range(n))
    home = " ".join(["-1.5707963267948966"] + ["0"] * (n - 1))
    goal = " ".join(["1.5707963267948966"] + ["0"] * (n - 1))
    return (f'<mujoco><compiler angle="radian" inertiafromgeom="false"/><option '
            f'timestep="0.01" integrator="RK4" gravity="0 0 -9.81"/><worldbody>{body}'
            f'</worldbody><actuator>{motors}</actuator><keyframe><key name="home" '
            f'qpos="{home}"/><key name="goal" qpos="{goal}"/></keyframe></mujoco>')


def _train_rate(engine, desc: ArmDescription, episodes: int, seed: int) -> float:
    """Control steps per CPU second of ``run_plant_arm`` on ``engine``."""
    info: dict = {}
    t0 = time.process_time()
    run_plant_arm("dSARSA(0.92)", engine, description=desc, n_episodes=episodes,
                  delay_steps=DELAY_STEPS, seed=seed, info=info)
    return info["steps"] / (time.process_time() - t0)


def _observation_cost(desc: ArmDescription, observations: int) -> float:
    """CPU seconds per observation of a LiveLearner over ``desc`` fed a synthetic stream."""
    q = desc.q_function(table_size=2**20)
    agent = make_agent(q, "dSARSA(0.92)", alpha=0.4, gamma=0.98, epsilon=0.05, seed=0)
    learner = LiveLearner(agent, LearnerConfig(delay_source="echo", episode_steps=60), desc)
    rng = np.random.default_rng(0)
    states = rng.uniform(-3, 3, (observations, 2 * desc.n_joints))
    h = learner.config.h
    t0 = time.process_time()
    for k in range(observations):
        t = k * h
        d = learner.observe(t, states[k])
        if d.episode_over:
            learner.finish_episode(t)
            continue
        learner.command_sent(d.stamp, t, t)
        learner.echo(d.stamp, t + DELAY_STEPS * h)
        learner.process(t)
    return (time.process_time() - t0) / observations


def _floor(n: int) -> float:
    t0 = time.process_time()
    sum(i * i for i in range(n))
    return (time.process_time() - t0) / n


def run(quick: bool = False) -> dict:
    """Median and p99 of each figure over interleaved repeats."""
    warmup()
    repeats = 3 if quick else 7
    episodes, observations = (20, 300) if quick else (150, 2000)
    load_before = load_average()
    with tempfile.TemporaryDirectory(prefix="bench_arms_") as tmp:
        engines = {}
        for n in JOINT_COUNTS:
            path = Path(tmp) / f"chain{n}.xml"
            path.write_text(chain_mjcf(n))
            engines[f"mujoco chain n={n}"] = make_engine("mujoco", str(path))
        engines["mujoco three_link_vertical_arm.xml"] = make_engine(
            "mujoco", "three_link_vertical_arm.xml")
        engines["analytic paper arm n=2"] = make_engine("analytic")
        descs = {name: (ArmDescription() if name.startswith("analytic")
                        else ArmDescription.from_engine(e)) for name, e in engines.items()}
        train = {name: [] for name in engines}
        observe = {n: [] for n in JOINT_COUNTS}
        floor = []
        for r in range(repeats):
            for name, engine in engines.items():
                train[name].append(_train_rate(engine, descs[name], episodes, seed=r))
            for n in JOINT_COUNTS:
                observe[n].append(_observation_cost(descs[f"mujoco chain n={n}"],
                                                    observations))
            floor.append(_floor(200_000))

    def low(values: list[float]) -> float:  # the p99 of a rate: its 1st percentile
        return float(np.percentile(values, 1))

    obs = {f"n={n}": summarize(v, "us") for n, v in observe.items()}
    base = obs["n=2"]["median"]
    return {
        "load_average_before": load_before, "load_average_after": load_average(),
        "repeats": repeats, "episodes": episodes, "observations": observations,
        "coding": "product: 5 levels per joint, 5^n actions",
        "train_steps_per_cpu_s": {name: {"median": float(np.median(v)), "p99": low(v),
                                         "runs": v} for name, v in train.items()},
        "observation_cpu_us": obs,
        "observation_cost_vs_n2": {k: v["median"] / base for k, v in obs.items()},
        "machine_floor_loop_us": summarize(floor, "us"),
    }
