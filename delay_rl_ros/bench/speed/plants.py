"""Plant engines (issue 22): control steps per second of ``mujoco`` beside ``analytic``.

A control step is one ``engine.step(x, torque, h)`` of h = 0.05 s (RK4, 10 ms sub-steps: five
``mj_step`` sub-steps in one ``mj_step(nstep=5)`` call for MuJoCo), driven from Python one step
at a time, as an offline environment would call it, from random torques of the arm's grid.
Each call is timed; the rate of a repeat is steps / (wall time of that repeat), and also per CPU
second of this process (= per core on a shared machine). Rows: the paper's arm on both engines,
the paper's arm with friction, armature and motor lag on both, the vertical arm with gravity,
and MuJoCo's own stepping without the engine's Python (``mj_step(nstep=5)`` alone, a floor).
Target: mujoco >= 10,000 control steps/s per core.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from delay_rl_ros.bench.stats import load_average, summarize
from delay_rl_ros.core.envs.two_link_arm import DEFAULT_H, TORQUE_LIMITS
from delay_rl_ros.core.plants import (
    PAPER_ARM_MODEL,
    REAL_ARM,
    VERTICAL_ARM_MODEL,
    make_engine,
)

TARGET = 10_000
"""mujoco control steps per second per core (issue 22)."""


def _torques(rng: np.random.Generator, n: int, limits: np.ndarray) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, (n, len(limits))) * np.minimum(limits, 10.0)


def _engine_rates(engine, steps: int, repeats: int) -> dict:
    rng = np.random.default_rng(0)
    taus = _torques(rng, steps, engine.torque_limits)
    n = len(engine.continuous)
    engine.step(np.zeros(2 * n), taus[0], DEFAULT_H)  # kernels loaded before timing
    wall, cpu, per_step = [], [], []
    for _ in range(repeats):
        x, motor = np.zeros(2 * n), np.zeros(engine.n_joints)
        times = np.empty(steps)
        c0, w0 = time.process_time(), time.perf_counter()
        for i in range(steps):
            t0 = time.perf_counter()
            x, motor = engine.step(x, taus[i], DEFAULT_H, motor)
            times[i] = time.perf_counter() - t0
            if i % 60 == 59:  # a new episode every 3 s, as training does
                x = np.zeros(2 * n)
        wall.append(steps / (time.perf_counter() - w0))
        cpu.append(steps / (time.process_time() - c0))
        per_step.append(times)
    return {"control_steps_per_second": {
                "unit": "steps/s", "n": repeats, "median": float(np.median(wall)),
                "min": float(np.min(wall)), "max": float(np.max(wall)),
                "per_cpu_second_median": float(np.median(cpu)),
                "per_cpu_second_min": float(np.min(cpu))},
            "per_control_step": summarize(np.concatenate(per_step), "us"),
            "steps_per_repeat": steps}


def _raw_mujoco_rate(steps: int, repeats: int) -> dict:
    """MuJoCo's own stepping of the paper's arm: set state and torque, ``mj_step(nstep=5)``."""
    import mujoco

    engine = make_engine("mujoco", PAPER_ARM_MODEL)
    m, d = engine.model, engine.data
    m.opt.timestep = DEFAULT_H / 5
    taus = _torques(np.random.default_rng(0), steps, engine.torque_limits)
    rates = []
    for _ in range(repeats):
        w0 = time.perf_counter()
        for i in range(steps):
            d.ctrl[:] = taus[i]
            mujoco.mj_step(m, d, nstep=5)
        rates.append(steps / (time.perf_counter() - w0))
    return {"unit": "steps/s", "n": repeats, "median": float(np.median(rates)),
            "min": float(np.min(rates)), "max": float(np.max(rates))}


def run(quick: bool = False) -> dict:
    steps, repeats = (3_000, 3) if quick else (20_000, 7)
    load_before = load_average()
    rows = {
        "analytic_paper_arm": _engine_rates(make_engine("analytic"), steps, repeats),
        "mujoco_paper_arm": _engine_rates(make_engine("mujoco", PAPER_ARM_MODEL), steps,
                                          repeats),
        "analytic_paper_arm_real_arm_knobs": _engine_rates(
            make_engine("analytic", knobs=REAL_ARM), steps, repeats),
        "mujoco_paper_arm_real_arm_knobs": _engine_rates(
            make_engine("mujoco", PAPER_ARM_MODEL, knobs=REAL_ARM), steps, repeats),
        "mujoco_vertical_arm": _engine_rates(make_engine("mujoco", VERTICAL_ARM_MODEL), steps,
                                             repeats),
    }
    raw = _raw_mujoco_rate(steps, repeats)
    mj = rows["mujoco_paper_arm"]["control_steps_per_second"]
    return {"h_s": DEFAULT_H, "torque_limits": list(TORQUE_LIMITS),
            "real_arm_knobs": dataclasses.asdict(REAL_ARM),
            **rows,
            "mujoco_mj_step_only_paper_arm": raw,
            "target_mujoco_steps_per_second": TARGET,
            "mujoco_meets_target_per_cpu_second": mj["per_cpu_second_median"] >= TARGET,
            "mujoco_over_analytic": mj["median"]
            / rows["analytic_paper_arm"]["control_steps_per_second"]["median"],
            "load_average_1min_before": load_before, "load_average_1min_after": load_average()}
