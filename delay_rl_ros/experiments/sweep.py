"""Parameter sweeps the paper leaves open: α × λ × delay (× methods × runs), final performance.

A grid (``alpha=0.1,0.2,0.4``, ``lambda=0.8,0.92``, ``delay=0.5,0.74,1.0``) expands, with the
methods, into the same :class:`~delay_rl_ros.experiments.specs.Job` s that ``delay-rl experiment``
runs (``build_jobs`` of a Fig. 3 config for the W-maze, of a Fig. 7 config for the arm), so a
sweep cell has the seeds, and therefore the results, of the experiment with those options. The
CSV has one row per run (long format, ``SWEEP_COLUMNS``): the run's final performance —
W-maze: Fig. 3's measure (mean of the evaluations in the last half of learning; lower is
better); arm: mean return over the last 10 % of episodes (higher is better). The plot shows it
against each swept parameter, per method, averaged over the other swept parameters, with the
95 % confidence interval of the mean (t distribution over the runs).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from delay_rl_ros.experiments.plots import save_figure
from delay_rl_ros.experiments.results import final_arm
from delay_rl_ros.experiments.runner import JobResult, _num
from delay_rl_ros.experiments.specs import ConfigError, ExperimentConfig, Job, build_config
from delay_rl_ros.experiments.stats import mean_confidence_band
from delay_rl_ros.experiments.streaming import CsvFormat

GRID_KEYS = ("alpha", "lambda", "delay")
SWEEP_COLUMNS = ("method", "lambda", "alpha", "delay", "jitter", "run", "seed", "final",
                 "diverged")
DEFAULTS = {"wmaze": {"alpha": (0.2,), "delay": (2.0,), "methods": ("dSARSA(0.8)", "SARSA(0.8)"),
                      "families": ("dSARSA", "SARSA")},
            "arm": {"alpha": (0.4,), "delay": (0.74,), "methods": ("dSARSA(0.92)", "SARSA(0.92)"),
                    "families": ("dSARSA", "SARSA")}}
_FAMILY_RE = re.compile(r"^(d?)(SARSA|Q)(\+aug)?$")


def parse_grid(items: list[str]) -> dict[str, tuple[float, ...]]:
    """``['alpha=0.1,0.2', 'lambda=0.8']`` → ``{'alpha': (0.1, 0.2), 'lambda': (0.8,)}``."""
    grid: dict[str, tuple[float, ...]] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not text.strip():
            raise ConfigError(f"--grid {item!r}: expected NAME=V1,V2,… (e.g. alpha=0.1,0.2)")
        if key not in GRID_KEYS:
            raise ConfigError(f"--grid {item!r}: unknown parameter {key!r}; choose from "
                              f"{', '.join(GRID_KEYS)}")
        if key in grid:
            raise ConfigError(f"--grid: {key} is given twice")
        values = []
        for part in text.split(","):
            try:
                v = float(part)
            except ValueError:
                raise ConfigError(f"--grid {item!r}: {part.strip()!r} is not a number") from None
            if not math.isfinite(v):
                raise ConfigError(f"--grid {item!r}: {part.strip()!r} is not finite")
            values.append(v)
        if len(set(values)) != len(values):
            raise ConfigError(f"--grid {item!r}: a value is given twice")
        if key == "lambda" and not all(0.0 <= v <= 1.0 for v in values):
            raise ConfigError(f"--grid {item!r}: λ must be in [0, 1]")
        grid[key] = tuple(values)
    return grid


def expand_methods(kind: str, methods: list[str] | None, lambdas: tuple[float, ...] | None
                   ) -> list[str]:
    """Method names: families × the λ grid (``dSARSA`` → ``dSARSA(0.8)`` …), or as given."""
    if lambdas is None:
        return list(methods or DEFAULTS[kind]["methods"])
    out = []
    for family in methods or DEFAULTS[kind]["families"]:
        m = _FAMILY_RE.match(family.strip())
        if m is None:
            raise ConfigError(f"--methods {family!r}: with a λ grid give methods without λ, "
                              "e.g. dSARSA SARSA dQ Q SARSA+aug")
        d, fam, aug = m.groups()
        out += [f"{d}{fam}({lam:g}){aug or ''}" for lam in lambdas]
    return out


def family_of(job: Job) -> str:
    """The method without its λ (``dSARSA(0.8)`` → ``dSARSA``), for the per-method lines."""
    return re.sub(r"\([^)]*\)", "", job.method)


def build_sweep(kind: str, grid: dict[str, tuple[float, ...]], *, methods: list[str] | None,
                runs: int, seed: int, workers: int, out: Path, steps: int | None = None,
                episodes: int | None = None, jitter: float | None = None
                ) -> ExperimentConfig:
    """The experiment config whose jobs are the sweep (validated like ``delay-rl experiment``)."""
    options = {"methods": expand_methods(kind, methods, grid.get("lambda")),
               "alphas": list(grid.get("alpha", DEFAULTS[kind]["alpha"])),
               "delays": list(grid.get("delay", DEFAULTS[kind]["delay"])),
               "runs": runs, "seed": seed, "workers": workers, "out": out}
    if kind == "wmaze":
        options |= {"steps": steps}
        return build_config("wmaze", "3", **options)
    options |= {"episodes": episodes, "jitter": jitter}
    return build_config("arm", "7", **options)


def final_of(job: Job, res: JobResult) -> float:
    """A run's final performance (see the module docstring)."""
    if job.kind == "wmaze":
        return res.tail_performance(job.steps)
    return final_arm(res.returns)


def _rows(job: Job, res: JobResult) -> str:
    delay = str(int(job.delay)) if job.kind == "wmaze" else _num(job.delay)
    return (f"{job.method},{_num(job.lam)},{_num(job.alpha)},{delay},{_num(job.jitter)},"
            f"{job.run},{job.seed},{_num(final_of(job, res))},{int(res.diverged)}\n")


def _parse(job: Job, rows: list[list[str]]) -> JobResult:
    final = float(rows[0][SWEEP_COLUMNS.index("final")])
    diverged = rows[0][SWEEP_COLUMNS.index("diverged")] == "1"
    if job.kind == "wmaze":
        return JobResult(job.index, 0.0, eval_steps=np.array([job.steps]),
                         performance=np.array([final]), diverged=diverged)
    return JobResult(job.index, 0.0, returns=np.array([final]))


SWEEP_FORMAT = CsvFormat(SWEEP_COLUMNS, _rows, lambda job: 1, _parse)


@dataclass
class Marginal:
    """Final performance at one value of one swept parameter, one method family."""

    parameter: str
    value: float
    method: str
    mean: float
    ci95: float
    runs: int


def _value(job: Job, parameter: str) -> float:
    return {"alpha": job.alpha, "lambda": job.lam, "delay": float(job.delay)}[parameter]


def marginals(pairs: list[tuple[Job, JobResult]], parameters: list[str]) -> list[Marginal]:
    """Per parameter, value and method family: mean and 95 % CI over all runs at that value."""
    out = []
    for p in parameters:
        cells: dict[tuple[str, float], list[float]] = {}
        for job, res in pairs:
            cells.setdefault((family_of(job), _value(job, p)), []).append(final_of(job, res))
        for (method, value), finals in sorted(cells.items(), key=lambda c: (c[0][0], c[0][1])):
            mean, half = mean_confidence_band(np.asarray(finals)[:, None], 0.95)
            out.append(Marginal(p, value, method, float(mean[0]),
                                float(half[0]) if len(finals) > 1 else float("nan"),
                                len(finals)))
    return out


def summarize_sweep(kind: str, pairs: list[tuple[Job, JobResult]]) -> tuple[str, dict]:
    """Per setting: mean ± 95 % CI over its runs; and the best setting per method family."""
    cells: dict[tuple, list[float]] = {}
    for job, res in pairs:
        cells.setdefault((job.method, job.alpha, float(job.delay)), []).append(
            final_of(job, res))
    better = min if kind == "wmaze" else max
    measure = ("final performance (sum of 60 greedy trial times, mean of the evaluations in the "
               "last half; lower is better)" if kind == "wmaze" else
               "final performance (mean return over the last 10 % of episodes; higher is better)")
    lines = [f"{measure}: mean ± 95 % CI over runs"]
    settings = []
    for (method, alpha, delay), finals in cells.items():
        mean, half = mean_confidence_band(np.asarray(finals)[:, None], 0.95)
        ci = float(half[0]) if len(finals) > 1 else float("nan")
        settings.append({"method": method, "alpha": alpha, "delay": delay,
                         "runs": len(finals), "final_mean": float(mean[0]),
                         "final_ci95": ci if math.isfinite(ci) else None})
        lines.append(f"  {method:<16} α={alpha:<6g} delay={delay:<5g} {mean[0]:10.1f} ± "
                     f"{ci:.1f}  ({len(finals)} runs)")
    best: dict[str, dict] = {}
    for s in settings:
        fam = re.sub(r"\([^)]*\)", "", s["method"])
        if fam not in best or better(best[fam]["final_mean"], s["final_mean"]) != \
                best[fam]["final_mean"]:
            best[fam] = s
    for fam, s in best.items():
        lines.append(f"  best {fam}: {s['method']} α={s['alpha']:g} delay={s['delay']:g} "
                     f"({s['final_mean']:.1f})")
    return "\n".join(lines), {"measure": measure, "settings": settings, "best": best}


def plot_sweep(kind: str, pairs: list[tuple[Job, JobResult]], parameters: list[str],
               path: Path, title: str) -> Path:
    """One panel per swept parameter: final performance per method family, 95 % CI bars."""
    from delay_rl_ros.experiments.plots import _pyplot

    plt = _pyplot()
    ms = marginals(pairs, parameters)
    fig, axes = plt.subplots(1, len(parameters), figsize=(4.2 * len(parameters), 4),
                             squeeze=False, sharey=True)
    for ax, p in zip(axes[0], parameters, strict=True):
        for method in dict.fromkeys(m.method for m in ms if m.parameter == p):
            pts = [m for m in ms if m.parameter == p and m.method == method]
            ax.errorbar([m.value for m in pts], [m.mean for m in pts],
                        yerr=[0 if math.isnan(m.ci95) else m.ci95 for m in pts],
                        marker="o", capsize=3, label=method)
        ax.set_xlabel({"alpha": "learning rate α", "lambda": "trace decay λ",
                       "delay": "control delay τ_d (steps)"}[p])
        if p == "alpha" and len({m.value for m in ms if m.parameter == p}) > 2:
            ax.set_xscale("log")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("final performance: sum of 60 trial times (lower is better)"
                          if kind == "wmaze" else "final return (last 10 % of episodes)")
    if kind == "wmaze":
        axes[0][0].set_yscale("log")
    axes[0][0].legend(fontsize=8)
    fig.suptitle(f"{title}\nmean over runs and the other swept parameters; bars: 95 % CI (t)",
                 fontsize=9)
    return save_figure(fig, path)
