"""The equalizer study (issue 30, item 1): does holding commands to a constant delay D help?

``delay-rl experiment equalize --out DIR [--runs 20] [--episodes N] [--workers 2]`` runs, per
jitter model, four learners (dSARSA(0.92), α 0.4, ``hold``), ``runs`` runs each with the same
seeds across learners and models (paired):

* ``constant``: nominal τ = median delay / h (eq. 9), the delays as they come;
* ``measured``: the exact per-step effective action, the delays as they come;
* ``equalized p90`` / ``equalized p99``: every delay raised to D = that quantile of the model
  (``core.timing.equalizer.equalized_delays``: late ones stay late), the learner told τ = D/h.

Jitter models (seconds; ``jitter_models``), each ``MODEL_SAMPLES`` draws with a fixed seed so
they are recomputed bit for bit:

* ``uniform``: 0.037 + U(−0.010, 0.010) (the jitter figure's);
* ``lognormal``: 0.032 + 0.005·exp(N(0, 1)) (median 37 ms, heavy right tail);
* ``loaded``: 0.037 + the 20 Hz loop latency (measurement → effect) of the closed loop measured
  beside a CPU-bound job (three orphaned nodes of a 5× closed loop), ``docs/results/
  bench_live.json`` (2026-12-14): a piecewise-linear quantile function through its p50, p90,
  p99 and max, from a floor of two DDS hops (2 × (hop + dispatch) medians of the same file).

Writes ``DIR/equalize_<model>_runs.npz`` (the per-run format of ``run_data``, figure
``equalize``: one curve per learner) and ``DIR/equalize.json`` (the models' quantiles, D,
fraction late, mean delay added, and the summary). ``recompute`` reads the npz files through
the manifest and ``equalize_report`` adds the delay figures and paired tests.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np

from delay_rl_ros.core.envs.two_link_arm import GOAL_REWARD, PAPER_DELAY, STEP_REWARD
from delay_rl_ros.core.timing.equalizer import equalized_delays

FIGURE = "equalize"
METHOD = "dSARSA(0.92)"
ALPHA = 0.4
H = 0.05
EPISODE_STEPS = 60
MODEL_SAMPLES = 200_000
MODELS = ("uniform", "lognormal", "loaded")
LEARNERS = ("constant", "measured", "equalized p90", "equalized p99")
BENCH_FILE = Path(__file__).resolve().parents[2] / "docs" / "results" / "bench_live.json"


def loaded_knots(bench: Path = BENCH_FILE) -> tuple[np.ndarray, np.ndarray]:
    """(probabilities, latencies in s) of the loaded model's quantile function."""
    live = json.loads(Path(bench).read_text())["suites"]["live"]
    lat = live["at_20hz"]["loop_latency_sim_measurement_to_effect"]
    hop = live["baseline_relay_round_trip"]
    floor = 2 * (hop["one_hop_dds_transport"]["median"] + hop["executor_dispatch"]["median"])
    ms = np.array([floor, lat["median"], lat["p90"], lat["p99"], lat["max"]])
    return np.array([0.0, 0.5, 0.9, 0.99, 1.0]), ms * 1e-3


def jitter_models(samples: int = MODEL_SAMPLES) -> dict[str, np.ndarray]:
    """Every model's delay draws (seconds), the same on every machine."""
    out = {}
    rng = np.random.default_rng(30_001)
    out["uniform"] = PAPER_DELAY + rng.uniform(-0.010, 0.010, samples)
    rng = np.random.default_rng(30_002)
    out["lognormal"] = 0.032 + 0.005 * np.exp(rng.standard_normal(samples))
    rng = np.random.default_rng(30_003)
    p, lat = loaded_knots()
    out["loaded"] = PAPER_DELAY + np.interp(rng.uniform(0.0, 1.0, samples), p, lat)
    return out


def cell(model: np.ndarray, learner: str) -> dict:
    """The delays the learner's commands see and the τ it is told (steps)."""
    median = float(np.median(model))
    if learner in ("constant", "measured"):
        return {"samples": model, "tau": median / H, "effective": learner, "target": math.nan,
                "late_fraction": math.nan, "added_mean": 0.0}
    q = float(learner.split("p")[-1]) / 100
    target = float(np.quantile(model, q))
    eq = equalized_delays(model, target)
    return {"samples": eq, "tau": target / H, "effective": "constant", "target": target,
            "late_fraction": float(np.mean(model > target)),
            "added_mean": float(np.mean(eq) - np.mean(model))}


def goal_steps(returns) -> np.ndarray:
    """Steps in the goal region per ``hold`` episode from its return (R = 100 g − (60 − g))."""
    return (np.asarray(returns, dtype=np.float64) - EPISODE_STEPS * STEP_REWARD) / (
        GOAL_REWARD - STEP_REWARD)


def _seed(run: int) -> int:
    from delay_rl_ros.experiments.specs import derive_seed

    return derive_seed(0, f"equalize|{run}")


def _job(args):
    model_name, learner, run, episodes = args
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from delay_rl_ros.core.runs.arm import run_arm

    c = cell(jitter_models()[model_name], learner)
    t0 = time.perf_counter()
    returns, mean_delay, _ = run_arm(METHOD, delay_steps=c["tau"], effective=c["effective"],
                                     n_episodes=episodes, alpha=ALPHA, seed=_seed(run),
                                     delay_samples=c["samples"])
    return model_name, learner, run, np.asarray(returns), float(mean_delay), \
        time.perf_counter() - t0


def delay_table() -> dict:
    """Per model: quantiles of the natural delay; per learner: D, τ, late fraction, added."""
    table = {}
    for name, model in jitter_models().items():
        row = {"median_ms": float(np.median(model)) * 1e3,
               "p5_ms": float(np.quantile(model, 0.05)) * 1e3,
               "p95_ms": float(np.quantile(model, 0.95)) * 1e3,
               "p99_ms": float(np.quantile(model, 0.99)) * 1e3,
               "min_ms": float(model.min()) * 1e3, "max_ms": float(model.max()) * 1e3,
               "learners": {}}
        for learner in LEARNERS:
            c = cell(model, learner)
            row["learners"][learner] = {"tau": c["tau"], "target_ms": c["target"] * 1e3,
                                        "late_fraction": c["late_fraction"],
                                        "added_mean_ms": c["added_mean"] * 1e3}
        table[name] = row
    return table


def run_study(out: Path, runs: int = 20, episodes: int = 10_000, workers: int = 2,
              models: tuple[str, ...] = MODELS, log=print) -> dict:
    """Run every cell; write the per-run files and ``equalize.json``; the report dict."""
    from multiprocessing import get_context

    from delay_rl_ros.experiments import run_data

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(m, learner, r, episodes) for m in models for learner in LEARNERS
            for r in range(runs)]
    results: dict = {}
    t0 = time.perf_counter()
    with get_context("spawn").Pool(workers) as pool:
        for i, (m, learner, r, ret, mean_delay, wall) in enumerate(
                pool.imap_unordered(_job, jobs)):
            results[(m, learner, r)] = (ret, mean_delay, wall)
            if (i + 1) % 10 == 0 or i + 1 == len(jobs):
                log(f"{i + 1}/{len(jobs)} runs, {time.perf_counter() - t0:.0f} s")
    wall = time.perf_counter() - t0
    table = delay_table()
    for m in models:
        rows = {f: [] for f in ("method", "effective", "goal", "lam", "alpha", "delay",
                                "jitter", "final", "run", "seed", "table_size", "length",
                                "diverged")}
        curves = []
        for learner in LEARNERS:
            for r in range(runs):
                ret, mean_delay, _ = results[(m, learner, r)]
                tau = table[m]["learners"][learner]["tau"]
                values = {"method": METHOD, "effective": learner, "goal": "hold", "lam": 0.92,
                          "alpha": ALPHA, "delay": tau, "jitter": 0.0,
                          "final": float(np.mean(ret[-max(1, len(ret) // 10):])), "run": r,
                          "seed": _seed(r), "table_size": 2**22, "length": len(ret),
                          "diverged": False}
                for f, v in values.items():
                    rows[f].append(v)
                curves.append(run_data._block_means(ret, run_data.BLOCK_EPISODES))
        x = np.minimum(np.arange(1, len(curves[0]) + 1) * run_data.BLOCK_EPISODES, episodes)
        settings = {"format": run_data.FORMAT, "figure": FIGURE, "kind": "arm",
                    "block_episodes": run_data.BLOCK_EPISODES, "model": m,
                    "config": {"runs": runs, "episodes": episodes, "method": METHOD,
                               "alpha": ALPHA, "goal": "hold", "learners": list(LEARNERS)},
                    "source_csv": None, "complete": True,
                    "mean_command_delay_s": {f"{learner}|{r}": results[(m, learner, r)][1]
                                             for learner in LEARNERS for r in range(runs)}}
        nan = np.full(len(curves), np.nan)
        data = run_data.RunData(settings, run_data._typed(rows), x.astype(np.float64),
                                np.stack(curves), {f: nan.copy() for f in run_data.CENSUS_FIELDS})
        run_data.save(data, out / f"equalize_{m}_runs.npz")
    report = {"runs": runs, "episodes": episodes, "workers": workers, "wall_s": wall,
              "cpu_s": sum(v[2] for v in results.values()), "delays": table,
              "summary": {m: equalize_report(run_data.load(out / f"equalize_{m}_runs.npz"))[1]
                          for m in models}}
    (out / "equalize.json").write_text(json.dumps(report, indent=1) + "\n")
    return report


def report_again(out: Path, models: tuple[str, ...] = MODELS) -> dict:
    """Re-derive ``equalize.json``'s summary from the per-run files in ``out`` (the runs' and
    the machine's figures kept): what ``recompute`` checks the committed JSON against."""
    from delay_rl_ros.experiments import run_data

    path = Path(out) / "equalize.json"
    report = json.loads(path.read_text())
    report["delays"] = delay_table()
    report["summary"] = {m: equalize_report(run_data.load(Path(out) / f"equalize_{m}_runs.npz"))[1]
                         for m in models}
    path.write_text(json.dumps(report, indent=1) + "\n")
    return report


def equalize_report(data) -> tuple[str, dict]:
    """The study's figures of one model's per-run file: per learner the final return and goal
    steps (mean ± sd), D, late fraction, mean delay added (recomputed from the model), mean
    command delay drawn, and the paired t-test of each learner against ``constant``."""
    from scipy import stats

    model = data.settings["model"]
    table = delay_table()[model]
    r = data.runs
    lines = [f"  equalizer study, model {model}: natural delay median "
             f"{table['median_ms']:.2f} ms, p5–p95 {table['p5_ms']:.2f}–{table['p95_ms']:.2f}, "
             f"p99 {table['p99_ms']:.2f}, max {table['max_ms']:.2f} ms"]
    out: dict = {"model": model, "delays": table, "learners": {}}
    finals, aucs = {}, {}
    for learner in dict.fromkeys(r["effective"]):
        idx = np.flatnonzero(r["effective"] == learner)
        idx = idx[np.argsort(r["run"][idx])]
        f = r["final"][idx]
        finals[learner] = dict(zip(r["seed"][idx].tolist(), f.tolist(), strict=True))
        # learning speed: the mean return over the whole run (the area under its curve)
        auc = np.nanmean(data.curves[idx], axis=1)
        aucs[learner] = dict(zip(r["seed"][idx].tolist(), auc.tolist(), strict=True))
        g = goal_steps(f)
        delays = data.settings.get("mean_command_delay_s", {})
        drawn = [delays.get(f"{learner}|{int(x)}", math.nan) for x in r["run"][idx]]
        row = table["learners"][learner]
        out["learners"][learner] = {
            "runs": len(idx), "final_mean": float(f.mean()), "final_sd": float(f.std(ddof=1)),
            "goal_steps_mean": float(g.mean()), "goal_steps_sd": float(g.std(ddof=1)),
            "goal_time_s_mean": float(g.mean()) * H,
            "whole_run_mean": float(auc.mean()), "whole_run_sd": float(auc.std(ddof=1)),
            "tau": row["tau"], "target_ms": row["target_ms"],
            "late_fraction": row["late_fraction"], "added_mean_ms": row["added_mean_ms"],
            "mean_command_delay_ms": float(np.mean(drawn)) * 1e3}
        lines.append(f"    {learner:<14} τ {row['tau']:.3f}  final {f.mean():7.1f} ± "
                     f"{f.std(ddof=1):5.1f}  goal steps {g.mean():5.2f} ± {g.std(ddof=1):4.2f}"
                     f"  whole-run mean {auc.mean():7.1f} ± {auc.std(ddof=1):5.1f}"
                     + (f"  D {row['target_ms']:.2f} ms, late {100 * row['late_fraction']:.2f} %"
                        f", added {row['added_mean_ms']:.2f} ms"
                        if learner.startswith("equalized") else ""))
    for what, values in (("final", finals), ("whole_run", aucs)):
        base = values.get("constant", {})
        key = "paired_vs_constant" if what == "final" else "paired_whole_run_vs_constant"
        out[key] = {}
        for learner, f in values.items():
            if learner == "constant":
                continue
            seeds = sorted(set(f) & set(base))
            d = np.array([f[s] - base[s] for s in seeds])
            if len(d) < 2:
                continue
            t = stats.ttest_rel([f[s] for s in seeds], [base[s] for s in seeds])
            out[key][learner] = {"pairs": len(d), "mean": float(d.mean()),
                                 "sd": float(d.std(ddof=1)), "p_value": float(t.pvalue)}
            lines.append(f"    paired {what} {learner} − constant: {d.mean():+.1f} ± "
                         f"{d.std(ddof=1):.1f} ({len(d)} pairs, p = {t.pvalue:.2g})")
    return "\n".join(lines), out
