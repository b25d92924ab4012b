"""The short summary table printed at the end of an experiment (and stored in figN.json).

* Fig. 3: per α (rows) × method (columns): mean ± sd over runs of the final performance, and how
  many runs diverged.
* Fig. 4: per curve: final performance mean ± sd.
* Arm figures: per curve: mean ± sd over runs of the mean return in the last 10 % of episodes,
  with its 95 % confidence interval; for Fig. 7 and the extra figures also Welch's t-test
  between every pair of curves (two-sided p-value, ``scipy.stats`` through ``stats``).
"""

from __future__ import annotations

import itertools

import numpy as np

from delay_rl_ros.experiments.plots import BAND_FIGURES
from delay_rl_ros.experiments.results import Group, labels
from delay_rl_ros.experiments.stats import mean_confidence_band, welch_ttest


def _sd(x: np.ndarray) -> float:
    return float(x.std(ddof=1)) if x.size > 1 else 0.0


def summarize(figure: str, groups: list[Group]) -> tuple[str, dict]:
    """(text table, JSON-able dict) for ``figure``."""
    names = labels(groups)
    lines: list[str] = []
    data: dict = {"groups": []}
    for g in groups:
        mean, half = mean_confidence_band(g.finals[:, None], 0.95)
        data["groups"].append({
            "label": names[g.key], "method": g.key.method, "alpha": g.key.alpha,
            "delay_steps": g.key.delay, "jitter": g.key.jitter, "effective": g.key.effective,
            "runs": len(g.runs), "final_mean": float(mean[0]), "final_sd": _sd(g.finals),
            "final_ci95": float(half[0]), "diverged_runs": int(g.diverged.sum())})
    if figure == "3":
        methods = list(dict.fromkeys(g.key.method for g in groups))
        alphas = sorted({g.key.alpha for g in groups})
        cell = {(g.key.method, g.key.alpha): g for g in groups}
        lines.append("final performance (sum of 60 trial times, mean of the evaluations in "
                     "the last half; lower is better), mean ± sd over runs [diverged runs]")
        lines.append(f"{'alpha':>7} " + "".join(f"{m:>22}" for m in methods))
        for a in alphas:
            row = f"{a:>7g} "
            for m in methods:
                g = cell.get((m, a))
                if g is None:
                    row += f"{'-':>22}"
                    continue
                text = f"{g.finals.mean():.0f} ± {_sd(g.finals):.0f}"
                if g.diverged.any():
                    text += f" [{int(g.diverged.sum())}]"
                row += f"{text:>22}"
            lines.append(row)
        return "\n".join(lines), data
    if figure == "4":
        lines.append("final performance (mean of the evaluations in the last half; lower is "
                     "better)")
        for g in groups:
            div = f"  [{int(g.diverged.sum())} diverged]" if g.diverged.any() else ""
            lines.append(f"  {g.key.method:<14} α={g.key.alpha:<6g} {g.finals.mean():8.0f} ± "
                         f"{_sd(g.finals):.0f}  ({len(g.runs)} runs){div}")
        return "\n".join(lines), data
    width = max(len(names[g.key]) for g in groups)
    lines.append("final performance: mean return over the last 10 % of episodes, "
                 "mean ± sd over runs [95 % CI of the mean]")
    for g, d in zip(groups, data["groups"], strict=True):
        lines.append(f"  {names[g.key]:<{width}}  {d['final_mean']:8.1f} ± {d['final_sd']:6.1f}"
                     f"  [{d['final_mean'] - d['final_ci95']:.1f}, "
                     f"{d['final_mean'] + d['final_ci95']:.1f}]  ({len(g.runs)} runs)")
    if figure in BAND_FIGURES:
        data["welch"] = []
        for a, b in itertools.combinations(groups, 2):
            if len(a.runs) < 2 or len(b.runs) < 2:
                continue
            w = welch_ttest(a.finals, b.finals)
            data["welch"].append({"a": names[a.key], "b": names[b.key], "t": w.t, "df": w.df,
                                  "p_value": w.p_value})
            lines.append(f"  Welch t-test {names[a.key]} vs {names[b.key]}: t = {w.t:.2f}, "
                         f"df = {w.df:.1f}, p = {w.p_value:.3g}")
    return "\n".join(lines), data
