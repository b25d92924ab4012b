"""After a run: the figure, the summary table, ``figN.json`` (settings, timing, seeds) and the
compact per-run file ``figN_runs.npz`` (``run_data``)."""

from __future__ import annotations

import math
import time

import numpy as np

from delay_rl_ros.experiments import run_data
from delay_rl_ros.experiments.plots import plot_figure
from delay_rl_ros.experiments.results import group_results
from delay_rl_ros.experiments.runner import Outcome, csv_columns
from delay_rl_ros.experiments.streaming import write_json
from delay_rl_ros.experiments.summary import summarize


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def run_records(outcome: Outcome) -> list[dict]:
    """One record per finished run: identity, seed, time, steps. A run taken from the CSV by
    ``--resume`` was not timed in this invocation: ``resumed: true``, time and steps null."""
    out = []
    for job, res in outcome.pairs():
        rec = {"index": job.index, "method": job.method, "alpha": job.alpha,
               "delay_steps": job.delay, "run": job.run, "seed": job.seed,
               "elapsed_s": round(res.elapsed, 4), "agent_steps": res.agent_steps(job)}
        if job.index in outcome.resumed:
            rec |= {"resumed": True, "elapsed_s": None, "agent_steps": None}
        if job.kind == "wmaze":
            rec["diverged"] = res.diverged
        else:
            rec |= {"jitter": job.jitter, "effective": job.effective,
                    "mean_command_delay_s": _finite(res.mean_delay_s),
                    "goal": job.goal}
            if res.tiles is not None:  # hash table: distinct tiles/weights, collision rate
                rec["tiles"] = res.tiles
        out.append(rec)
    return out


def tile_summary(outcome: Outcome) -> list[dict]:
    """Per method (and delay): mean ± sd over runs of the hash-table census of each run."""
    by: dict[tuple, list[dict]] = {}
    for job, res in outcome.pairs():
        if job.kind == "arm" and res.tiles is not None:
            by.setdefault((job.method, job.delay, job.effective), []).append(res.tiles)
    out = []
    for (method, delay, effective), recs in by.items():
        row = {"method": method, "delay_steps": delay, "effective": effective,
               "runs": len(recs), "table_size": recs[0]["table_size"]}
        for name in ("distinct_tiles", "distinct_weights", "table_fill", "collision_rate"):
            v = np.array([r[name] for r in recs], dtype=np.float64)
            row[name + "_mean"] = float(v.mean())
            row[name + "_sd"] = float(v.std(ddof=1)) if v.size > 1 else 0.0
        out.append(row)
    return out


def finish(outcome: Outcome) -> tuple[str, dict]:
    """Complete runs: plot and summarize; always: write ``figN.json``; returns (text, metadata)."""
    cfg = outcome.config
    meta = {
        "figure": cfg.figure, "complete": outcome.complete,
        "interrupted_by": None if outcome.signum is None else int(outcome.signum),
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "config": cfg.to_json(), "csv": outcome.csv_path.name,
        "csv_columns": list(csv_columns(cfg.figure)),
        "runs_total": len(outcome.jobs), "runs_done": len(outcome.results),
        "timing": {"wall_seconds": outcome.wall_seconds, "workers": outcome.workers,
                   "agent_steps": outcome.agent_steps,
                   "worker_busy_seconds": outcome.busy_seconds,
                   "steps_per_second": outcome.agent_steps / max(outcome.wall_seconds, 1e-9),
                   "steps_per_second_per_worker":
                       outcome.agent_steps / max(outcome.wall_seconds, 1e-9) / outcome.workers},
    }
    text = ""
    if outcome.results and outcome.complete:
        groups = group_results(outcome.pairs())
        text, meta["summary"] = summarize(cfg.figure, groups)
        png = outcome.csv_path.with_suffix(".png")
        plot_figure(cfg.figure, groups, png, cfg.title(), cfg.smooth_window)
        meta["png"] = png.name
    meta["runs"] = run_records(outcome)
    tiles = tile_summary(outcome)
    if tiles:
        meta["tiles"] = tiles
    if outcome.results:  # the compact per-run file, from the CSV as the converter makes it
        runs_path = run_data.default_output(outcome.csv_path)
        run_data.save(run_data.from_csv(outcome.csv_path, meta), runs_path)
        meta["runs_file"] = runs_path.name
    write_json(outcome.csv_path.with_suffix(".json"), meta)
    return text, meta
