"""Scheduling overhead of the Ray backend against the local process pool (issue 13).

Goal: ≤ 5 % of the wall time for Fig. 3-sized runs (10⁶ W-maze steps, greedy evaluations every
10⁴ steps) on this machine's cores. The same jobs with the same seeds run on both backends, the
passes interleaved (local, ray, local, ray, …) so that other load on the machine hits both
alike; medians over the passes are compared.

Per pass and backend: ``startup_s`` (pool / Ray instance up and every worker's jitted kernels
loaded, by a warm-up map of one tiny job per worker), then ``wall_s`` of the timed map over the
jobs and the workers' summed compute time; ``overhead_s`` = wall − compute / workers (the time
not spent computing: scheduling, result transfer, load imbalance at the end). The verdict is the
ratio of the median walls (ray / local − 1) and the per-run difference of the medians, and —
robust to the two backends' workers getting different CPU shares under other load (Ray renices
its workers) — the difference of the median non-compute times per run.
Quick mode: 1 pair of passes, 10⁵-step runs (a smoke run, not the figure).
"""

from __future__ import annotations

import time

import numpy as np

from delay_rl_ros.bench.stats import load_average
from delay_rl_ros.experiments.backends import BackendSpec, cpu_count, open_backend
from delay_rl_ros.experiments.runner import _worker_init, execute
from delay_rl_ros.experiments.specs import FIG3_ALPHAS, build_config, build_jobs


def _jobs(steps: int) -> tuple[list, list]:
    cfg = build_config("wmaze", "3", methods=["dSARSA(0.8)", "SARSA(0.8)"],
                       alphas=list(FIG3_ALPHAS), runs=1, steps=steps)
    tiny = build_config("wmaze", "3", methods=["dSARSA(0.8)"], alphas=[0.1], runs=4,
                        steps=10_000)
    return build_jobs(cfg), build_jobs(tiny)


def _pass(name: str, workers: int, jobs: list, warm: list) -> dict:
    t0 = time.perf_counter()
    with open_backend(BackendSpec(name, workers), _worker_init, ("wmaze",)) as backend:
        list(backend.map_unordered(execute, warm[:max(workers, 1)]))
        startup = time.perf_counter() - t0
        t1 = time.perf_counter()
        results = list(backend.map_unordered(execute, jobs))
        wall = time.perf_counter() - t1
    busy = float(sum(r.elapsed for r in results))
    seeds = sorted((r.index, float(r.performance.sum())) for r in results)
    overhead = wall - busy / workers
    return {"backend": name, "startup_s": startup, "wall_s": wall, "compute_s": busy,
            "overhead_s": overhead, "overhead_fraction": overhead / wall, "runs": len(results),
            "results": seeds}


def run(quick: bool = False) -> dict:
    """JSON-able measurements; see the module docstring."""
    workers = cpu_count()
    steps = 100_000 if quick else 1_000_000
    pairs = 1 if quick else 3
    jobs, warm = _jobs(steps)
    load_before = load_average()
    passes = []
    for _ in range(pairs):
        for name in ("local", "ray"):
            passes.append(_pass(name, workers, jobs, warm))
    by = {n: [p for p in passes if p["backend"] == n] for n in ("local", "ray")}
    same = all(p["results"] == passes[0]["results"] for p in passes)
    for p in passes:
        del p["results"]
    med = {n: {k: float(np.median([p[k] for p in ps]))
               for k in ("startup_s", "wall_s", "compute_s", "overhead_s", "overhead_fraction")}
           for n, ps in by.items()}
    ratio = med["ray"]["wall_s"] / med["local"]["wall_s"]
    return {
        "workers": workers, "runs_per_pass": len(jobs), "steps_per_run": steps,
        "jobs": "dSARSA(0.8), SARSA(0.8) × the 8 α of Fig. 3, 1 run each, delay 2",
        "order": "interleaved: " + " ".join(p["backend"] for p in passes),
        "passes": passes, "median": med,
        "ray_over_local_wall_ratio": ratio,
        "ray_overhead_fraction_of_wall": ratio - 1.0,
        "ray_overhead_per_run_s": (med["ray"]["wall_s"] - med["local"]["wall_s"]) / len(jobs),
        "ray_minus_local_non_compute_per_run_s":
            (med["ray"]["overhead_s"] - med["local"]["overhead_s"]) / len(jobs),
        "ray_non_compute_fraction_of_wall": med["ray"]["overhead_fraction"],
        "local_non_compute_fraction_of_wall": med["local"]["overhead_fraction"],
        "note": "Ray starts its workers at niceness 19 (here: driver 10 → workers 19), the pool "
                "inherits the driver's; under other load compute times differ for that reason, "
                "so the non-compute time (wall − compute / workers) isolates the scheduling",
        "local_run_compute_s_median": med["local"]["compute_s"] / len(jobs),
        "target_overhead_fraction": 0.05,
        "same_results_every_pass": same,
        "load_average_1min_before": load_before, "load_average_1min_after": load_average(),
    }
