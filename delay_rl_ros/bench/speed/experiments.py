"""Experiment-runner speed: the full Fig. 3 sweep on all cores, and Fig. 7's steps/s per core.

Targets (issue 3): Fig. 3 as the paper ran it (5 methods × 8 α × 20 runs × 10⁶ steps, greedy
evaluations every 10⁴ steps included) in < 3 minutes on 2 cores; the Fig. 7 set (dSARSA(0.92)
and SARSA(0.92)+aug at τ_d = 0.74, arm environment + tile-coded agent) ≥ 100,000 steps/s per
core.

* Full mode runs the whole Fig. 3 sweep once through the runner (CSV and all; ~2 min on 2
  cores). Quick mode runs a proportional subset (1 run per setting, 10⁵ steps) and states the
  full time as an *extrapolation*: the workers' compute time × 200 / workers + the measured
  pool start-up.
* Baseline, measured in the same run: the same subset executed serially in this process
  (``execute`` one job after another, no pool), which gives the parallel speed-up.
* Fig. 7: the runner with one run per worker and method, plus the same runs serially in this
  process (one core, no contention).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from delay_rl_ros.bench.stats import load_average
from delay_rl_ros.core.warmup import warmup
from delay_rl_ros.experiments.runner import default_workers, execute, run_experiment
from delay_rl_ros.experiments.specs import FIG3_ALPHAS, WMAZE_METHODS, build_config, build_jobs

FULL_FIG3_RUNS = len(WMAZE_METHODS) * len(FIG3_ALPHAS) * 20
FULL_FIG3_STEPS = 1_000_000


def _fig3(out: Path, workers: int, runs: int, steps: int) -> dict:
    cfg = build_config("wmaze", "3", runs=runs, steps=steps, workers=workers, out=out)
    t0 = time.perf_counter()
    outcome = run_experiment(cfg, progress=False)
    wall = time.perf_counter() - t0
    elapsed = np.array([r.elapsed for r in outcome.results.values()])
    return {"runs": len(outcome.results), "steps_per_run": steps, "workers": workers,
            "wall_s": wall, "worker_busy_s": float(elapsed.sum()),
            "run_s_median": float(np.median(elapsed)),
            "run_s_p99": float(np.percentile(elapsed, 99)),
            "learning_steps": outcome.agent_steps,
            "learning_steps_per_s": outcome.agent_steps / wall,
            "pool_overhead_s": float(max(0.0, wall - elapsed.sum() / workers))}


def _serial(cfg_kwargs: dict, kind: str, figure: str) -> dict:
    """The jobs of a config executed one after another in this process (the baseline)."""
    jobs = build_jobs(build_config(kind, figure, **cfg_kwargs))
    t0 = time.perf_counter()
    times = []
    for job in jobs:
        res = execute(job)
        times.append(res.elapsed)
    wall = time.perf_counter() - t0
    steps = sum(j.agent_steps for j in jobs)
    return {"runs": len(jobs), "wall_s": wall, "run_s_median": float(np.median(times)),
            "steps": steps, "steps_per_s": steps / wall}


def _fig7(out: Path, workers: int, episodes: int) -> dict:
    cfg = build_config("arm", "7", runs=workers, episodes=episodes, workers=workers, out=out)
    outcome = run_experiment(cfg, progress=False)
    per_run = [(j.method, r.agent_steps(j) / r.elapsed) for j, r in outcome.pairs()]
    busy_rate = outcome.agent_steps / outcome.busy_seconds
    serial = {}
    for method in cfg.methods:
        job = next(j for j in outcome.jobs if j.method == method)
        res = execute(job)  # in this process, kernels already loaded by warmup
        serial[method] = job.agent_steps / res.elapsed
    return {
        "episodes_per_run": episodes, "steps_per_episode": 60, "workers": workers,
        "runs": len(outcome.results), "wall_s": outcome.wall_seconds,
        "steps_per_s_per_core_parallel_compute": busy_rate,
        "steps_per_s_per_core_parallel_wall": outcome.agent_steps / outcome.wall_seconds
        / workers,
        "steps_per_s_per_run": {m: float(np.median([r for mm, r in per_run if mm == m]))
                                for m in cfg.methods},
        "steps_per_s_single_core_in_process": serial,
        "target_per_core": 100_000,
    }


def run(quick: bool = False) -> dict:
    """JSON-able measurements; see the module docstring."""
    compile_s = warmup()
    workers = default_workers()
    load_before = load_average()  # other processes on the machine skew every rate
    with tempfile.TemporaryDirectory(prefix="bench_experiments_") as tmp:
        tmp = Path(tmp)
        sub_runs, sub_steps = 1, 100_000
        subset = _fig3(tmp / "subset", workers, sub_runs, sub_steps)
        baseline = _serial({"runs": sub_runs, "steps": sub_steps}, "wmaze", "3")
        scale = (20 / sub_runs) * (FULL_FIG3_STEPS / sub_steps)
        extrapolated = subset["worker_busy_s"] * scale / workers + subset["pool_overhead_s"]
        result = {
            "warmup_seconds": compile_s,
            "workers": workers,
            "fig3_subset": subset | {"note": "1 run per (method, α), 1e5 steps"},
            "fig3_subset_serial_baseline": baseline,
            "fig3_parallel_speedup_on_subset": baseline["wall_s"] / subset["wall_s"],
            "fig3_full_extrapolated_s": extrapolated,
            "fig3_full_extrapolation": f"worker compute of the subset × {scale:g} / {workers} "
                                       "workers + measured pool overhead",
            "fig3_full_extrapolated_from_serial_s": baseline["wall_s"] * scale / workers
            + subset["pool_overhead_s"],
            "fig3_full_extrapolation_from_serial": f"serial baseline × {scale:g} / {workers} "
                                                   "workers + pool overhead (perfect scaling)",
            "fig3_target_s_on_2_cores": 180,
        }
        if not quick:
            full = _fig3(tmp / "full", workers, 20, FULL_FIG3_STEPS)
            result["fig3_full_measured"] = full
        result["fig7"] = _fig7(tmp / "fig7", workers, 1000 if quick else 5000)
    result["load_average_1min_before"] = load_before
    result["load_average_1min_after"] = load_average()
    return result
