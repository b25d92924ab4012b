"""Accuracy of the delay identified from joint states (``delay_source: identify``), offline.

Two sweeps. ``sensors`` (the MuJoCo arm of bench/mujoco_arm.py, a plant that is not our model,
behind a 36 ms command-path latency, ``delay-rl identify``'s excitation): the error of the joint
delay estimate (identification/joint_delay.py) against position noise, encoder quantization, Coulomb
friction, motor lag and the channels reported, one factor at a time around the goal case (12-bit
encoder + 1 mrad noise at 500 Hz, positions only). ``plant_core`` (below): per-command
identification on the simulator's own plant.

The plant core the simulator node runs (``core.arm.plant.EventDrivenPlant``, the arm of eq. 13) is
driven by random commands from the 5×5 torque grid every h = 0.05 s (an exploring learner),
each taking effect ``d_k = max(0, d + U(−J, J))`` after its stamp; joint positions are sampled at
100 or 500 Hz with Gaussian noise and fed, with the commands, to ``DelayIdentifier``; the
running estimate is the learner's (``DelayEstimator``, median of the last 21 identified delays).

Reported per case: the error of the running estimate against the true delay (the true mean
``d`` and, with jitter, the median of the true delays in the same window), the error of each
command's identified effect instant, the share of torque changes identified, the commands until
the running estimate first comes within 2 ms of the truth and the share of commands from then on
for which it stays there.
"""

from __future__ import annotations

import itertools
import math
import time

import numpy as np

from delay_rl_ros.core.arm.plant import EventDrivenPlant, random_start_state
from delay_rl_ros.core.envs.two_link_arm import TwoLinkArm, torque_grid
from delay_rl_ros.core.identification.delay_identification import DelayIdentifier, IdentifierConfig
from delay_rl_ros.core.timing.delay_estimation import DelayEstimator

DELAYS = (0.010, 0.025, 0.037, 0.050, 0.075, 0.090)
JITTERS = (0.0, 0.010)
RATES = (100.0, 500.0)
NOISES = (0.0, 1e-4, 1e-3)
SETTLE_TOLERANCE = 0.002


def simulate(delay: float, jitter: float, rate: float, noise: float, commands: int,
             seed: int = 0, h: float = 0.05, config: IdentifierConfig | None = None,
             window: int = 21) -> dict:
    """One run: per command the true delay, the identified one (NaN if none) and the estimate."""
    rng = np.random.default_rng(seed)
    grid = torque_grid()
    arm = TwoLinkArm()
    ns = 1_000_000_000
    plant = EventDrivenPlant(arm, random_start_state(rng), 0, command_timeout_ns=10 * ns)
    stamps = np.arange(commands) * h + h
    true_delays = np.maximum(0.0, delay + rng.uniform(-jitter, jitter, commands)
                             if jitter > 0 else np.full(commands, delay))
    actions = grid[rng.integers(0, len(grid), commands)]
    effect_ns = [plant.command(int(round((s + d) * ns)), a)
                 for s, d, a in zip(stamps, true_delays, actions, strict=True)]
    true_delays = np.array(effect_ns) / ns - stamps  # as applied (order kept)
    ident = DelayIdentifier(config)
    estimator = DelayEstimator(window)
    identified = np.full(commands, np.nan)
    estimate = np.full(commands, np.nan)
    index = {round(s * ns): i for i, s in enumerate(stamps)}
    period = 1.0 / rate
    sample_times = np.arange(0.0, stamps[-1] + 0.5, period)
    sent = 0
    for t in sample_times:
        x = plant.advance_to(int(round(t * ns))).x
        q = x[:2] + (rng.normal(0.0, noise, 2) if noise > 0 else 0.0)
        ident.add_state(t, float(q[0]), float(q[1]))
        while sent < commands and stamps[sent] <= t + 1e-9:
            ident.add_command(stamps[sent], actions[sent])
            sent += 1
        for res in ident.poll():
            i = index[round(res.stamp * ns)]
            if res.effect_time is not None:
                identified[i] = res.delay
                estimator.add(max(0.0, res.delay))
            estimate[i] = estimator.estimate
    return {"true": true_delays, "identified": identified, "estimate": estimate,
            "changed": np.r_[True, np.any(actions[1:] != actions[:-1], axis=1)]}


def summarize_run(run: dict, window: int = 21) -> dict:
    true, est, ident = run["true"], run["estimate"], run["identified"]
    n = len(true)
    running_truth = np.array([np.median(true[max(0, i - window + 1): i + 1]) for i in range(n)])
    ok = np.isfinite(est)
    err = np.abs(est - running_truth)
    within = ok & (err <= SETTLE_TOLERANCE)
    settled_at = int(np.argmax(within)) if within.any() else None
    stays = float(within[settled_at:].mean()) if settled_at is not None else 0.0
    # errors after the first window of identifications (the median needs a few samples)
    first = int(np.argmax(ok)) if ok.any() else n
    tail = err[min(n, first + window):]
    tail = tail[np.isfinite(tail)]
    per_command = np.abs(ident - true)[np.isfinite(ident)]
    changed = int(run["changed"].sum())
    return {
        "estimate_error_ms_median": float(np.median(tail) * 1e3) if tail.size else math.nan,
        "estimate_error_ms_p95": float(np.percentile(tail, 95) * 1e3) if tail.size else math.nan,
        "command_error_ms_median": (float(np.median(per_command) * 1e3)
                                    if per_command.size else math.nan),
        "command_error_ms_p95": (float(np.percentile(per_command, 95) * 1e3)
                                 if per_command.size else math.nan),
        "identified_share_of_changes": float(np.isfinite(ident).sum() / max(1, changed)),
        "commands_to_settle": settled_at,
        "share_within_tolerance_after": stays,
    }


def run_plant_core(quick: bool = False) -> dict:
    commands = 200 if quick else 600
    cases = []
    t0 = time.perf_counter()
    for delay, jitter, rate, noise in itertools.product(DELAYS, JITTERS, RATES, NOISES):
        result = simulate(delay, jitter, rate, noise, commands, seed=len(cases))
        cases.append({"delay_s": delay, "jitter_s": jitter, "rate_hz": rate, "noise_rad": noise}
                     | summarize_run(result))
    goals = {}
    for rate, noise, limit in ((500.0, 0.0, 2.0), (500.0, 1e-4, 5.0)):
        sel = [c["estimate_error_ms_median"] for c in cases
               if c["rate_hz"] == rate and c["noise_rad"] == noise]
        goals[f"{int(rate)}Hz_noise_{noise:g}"] = {
            "goal_median_ms": limit, "worst_case_median_ms": float(np.nanmax(sel)),
            "met": bool(np.nanmax(sel) <= limit)}
    return {"commands_per_case": commands, "h_s": 0.05, "window": 21,
            "settle_tolerance_ms": SETTLE_TOLERANCE * 1e3, "cases": cases, "goals": goals,
            "seconds": time.perf_counter() - t0}


# ----------------------------------------------------------------------------- MuJoCo sweep
def simulate_mujoco(latency: float, sensors, steps: int = 121, friction: float = 0.0,
                    motor_lag: float = 0.0, h: float = 0.05, amplitude=(0.3, 0.2),
                    seed: int = 0, config: IdentifierConfig | None = None,
                    excitation: str = "identify") -> dict:
    """``delay-rl identify``'s excitation (or the learner's random grid commands) on the MuJoCo
    arm (bench/mujoco_arm.py); per command the identification and the joint estimate after it.

    The truth a delay is scored against is the equivalent dead time ``latency + motor_lag``
    (identification/joint_delay.py: what the effective action needs; the applied instants are on the
    physics grid, within 0.25 ms of ``t + latency``)."""
    from delay_rl_ros.bench.mujoco_arm import MujocoArm
    from delay_rl_ros.core.identification.delay_identification import excitation_torques

    plant = MujocoArm(latency, sensors, motor_lag=motor_lag, friction=friction, seed=seed)
    if excitation == "identify":
        torques = excitation_torques(steps, amplitude, seed)
    else:
        grid = torque_grid()
        torques = grid[np.random.default_rng(seed).integers(0, len(grid), steps)]
    ident = DelayIdentifier(config)
    every = max(1, int(round(h * sensors.rate)))
    results, joint = [], []
    sent = 0
    n_states = 0
    while sent < steps or ident.pending:
        for t, q, v, u in plant.run_to(plant.time + 1.0 / sensors.rate):
            ident.add_state(t, float(q[0]), float(q[1]), v, u)
            n_states += 1
            if n_states % every == 0:
                tau = torques[sent] if sent < steps else np.zeros(2)
                if sent <= steps:
                    plant.send(t, tau)
                    ident.add_command(t, tau)
                sent += 1
            for res in ident.poll():
                results.append(res)
                joint.append(ident.joint)
        if plant.time > (steps + 10) * h:
            break
    truth = latency + motor_lag
    applied = dict(plant.applied)
    return {"results": results, "joint": joint, "truth": truth, "applied": applied,
            "changed": int(np.sum(np.any(np.diff(np.vstack([np.zeros(2), torques, np.zeros(2)]),
                                                 axis=0) != 0, axis=1)))}


def summarize_mujoco(run: dict) -> dict:
    """Errors of the joint estimate (each confident one after a step) and of each command's
    effect instant, and the shares of the steps used and of the commands placed."""
    truth, results, joint = run["truth"], run["results"], run["joint"]
    confident = [j for j in joint if j.confident]
    final = joint[-1] if joint else None
    err = np.array([abs(j.delay - truth) for j in confident])
    placed = [r for r in results if r.effect_time is not None]
    per_command = np.array([abs(r.delay - truth) for r in placed])
    out = {
        "joint_error_ms_median": float(np.median(err) * 1e3) if err.size else None,
        "joint_error_ms_p95": float(np.percentile(err, 95) * 1e3) if err.size else None,
        "confident_share": len(confident) / max(1, len(joint)),
        "final_delay_ms": final.delay * 1e3 if final else None,
        "final_stderr_ms": final.stderr * 1e3 if final else None,
        "final_ci95_ms": [final.ci95[0] * 1e3, final.ci95[1] * 1e3] if final else None,
        "final_refusal": final.refusal if final else "no steps",
        "steps_used_share": (final.steps_used / max(1, final.steps_offered)) if final else 0.0,
        "placed_share_of_changes": len(placed) / max(1, run["changed"]),
        "command_error_ms_median": (float(np.median(per_command) * 1e3)
                                    if per_command.size else None),
        "own_kink_share": sum(r.reason == "identified" for r in results) / max(1, len(results)),
    }
    if final is not None:
        out["channels"] = list(final.channels)
        out["ci_covers_truth"] = bool(final.ci95[0] <= truth <= final.ci95[1])
    return out


SENSOR_LATENCY = 0.036
BASELINE = {"noise_rad": 1e-3, "bits": 12, "friction_nm": 0.0, "motor_lag_s": 0.0,
            "channels": "position"}
"""The goal case: a 12-bit encoder, 1 mrad position noise, 500 Hz, positions only."""
GOAL_MEDIAN_MS = 3.0
GOAL_USED_SHARE = 0.8
CHANNEL_SETS = {"position": {"velocity": False, "effort": False},
                "position+velocity": {"velocity": True, "effort": False},
                "position+effort": {"velocity": False, "effort": True}}
VELOCITY_NOISE = 0.005  # [rad/s]
EFFORT_NOISE = 0.01  # [N·m]


def sensor_cases() -> list[dict]:
    """One factor at a time around ``BASELINE``, plus a noise-free reference."""
    cases = [dict(BASELINE, noise_rad=0.0, bits=0, factor="reference")]
    cases += [dict(BASELINE, noise_rad=v, factor="noise") for v in (0.0, 2.5e-4, 5e-4, 1e-3, 2e-3)]
    cases += [dict(BASELINE, bits=b, factor="bits") for b in (10, 11, 13, 14)]
    cases += [dict(BASELINE, friction_nm=f, factor="friction") for f in (0.02, 0.05, 0.1)]
    cases += [dict(BASELINE, motor_lag_s=lag, factor="motor_lag") for lag in (0.004, 0.008, 0.016)]
    cases += [dict(BASELINE, channels=c, factor="channels") for c in CHANNEL_SETS
              if c != "position"]
    cases += [dict(BASELINE, factor="learner_grid")]
    return cases


def run_sensor_case(case: dict, seeds, steps: int) -> dict:
    from delay_rl_ros.bench.mujoco_arm import SensorModel

    chans = CHANNEL_SETS[case["channels"]]
    sensors = SensorModel(rate=500.0, position_noise=case["noise_rad"], bits=case["bits"],
                          velocity=chans["velocity"], velocity_noise=VELOCITY_NOISE,
                          effort=chans["effort"], effort_noise=EFFORT_NOISE)
    errors, used, placed, confident, covered = [], [], [], [], []
    for seed in seeds:
        run = simulate_mujoco(SENSOR_LATENCY, sensors, steps, friction=case["friction_nm"],
                              motor_lag=case["motor_lag_s"], seed=seed,
                              excitation="grid" if case["factor"] == "learner_grid"
                              else "identify")
        errors += [abs(j.delay - run["truth"]) for j in run["joint"] if j.confident]
        s = summarize_mujoco(run)
        used.append(s["steps_used_share"])
        placed.append(s["placed_share_of_changes"])
        confident.append(s["confident_share"])
        covered.append(s.get("ci_covers_truth", False))
    err = np.array(errors)
    return case | {
        "runs": len(seeds), "steps_per_run": steps,
        "error_ms_median": float(np.median(err) * 1e3) if err.size else None,
        "error_ms_p95": float(np.percentile(err, 95) * 1e3) if err.size else None,
        "steps_used_share": float(np.mean(used)),
        "placed_share_of_changes": float(np.mean(placed)),
        "confident_share": float(np.mean(confident)),
        "final_ci_covers_truth": float(np.mean(covered)),
    }


def run_sensors(quick: bool = False) -> dict:
    seeds = range(1) if quick else range(3)
    steps = 121  # 6 s of `delay-rl identify`'s default excitation, as in the report
    t0 = time.perf_counter()
    cases = [run_sensor_case(c, seeds, steps) for c in sensor_cases()]
    base = next(c for c in cases if c["factor"] == "noise" and c["noise_rad"] == 1e-3)
    met = (base["error_ms_median"] is not None and base["error_ms_median"] <= GOAL_MEDIAN_MS
           and base["steps_used_share"] >= GOAL_USED_SHARE)
    return {"latency_s": SENSOR_LATENCY, "rate_hz": 500.0, "h_s": 0.05,
            "truth": "latency + motor lag (the equivalent dead time)",
            "velocity_noise_rad_s": VELOCITY_NOISE, "effort_noise_nm": EFFORT_NOISE,
            "cases": cases,
            "goal": {"case": "12 bit + 1 mrad, 500 Hz, positions only",
                     "median_ms_max": GOAL_MEDIAN_MS, "used_share_min": GOAL_USED_SHARE,
                     "median_ms": base["error_ms_median"],
                     "used_share": base["steps_used_share"], "met": bool(met)},
            "seconds": time.perf_counter() - t0}


def run(quick: bool = False) -> dict:
    return {"sensors": run_sensors(quick), "plant_core": run_plant_core(quick)}
