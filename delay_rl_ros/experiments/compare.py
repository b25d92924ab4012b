"""Arm learning curves compared over time (issue 14): Welch tests per block of episodes, the
episodes where one method overtakes another, and several runs' figures side by side.

* ``block_tests``: per block of ``block`` episodes, each run's mean return in the block, then
  Welch's t-test between two curves' runs (``stats.welch_ttest``).
* ``crossings``: episodes where the difference of the two mean curves (each run smoothed by a
  trailing moving average) changes sign; the last one is where the final order starts.
* ``plot_panels``: one panel per figure CSV (e.g. the two goal protocols), 95 % bands.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from delay_rl_ros.experiments.plots import save_figure
from delay_rl_ros.experiments.results import Group, group_results, labels, load_csv
from delay_rl_ros.experiments.stats import mean_confidence_band, moving_average, welch_ttest


def load_panel(spec: str) -> list[Group]:
    """Groups of one or more figure CSVs (``a.csv,b.csv``: runs of the same figure split over
    several files, e.g. one method per file)."""
    pairs = []
    for part in spec.split(","):
        _, p = load_csv(Path(part))
        pairs.extend(p)
    if not pairs:
        raise ValueError(f"{spec}: no rows")
    return group_results(pairs)


def block_tests(a: Group, b: Group, block: int = 2000) -> list[dict]:
    """Welch's t-test of the per-run mean return, block by block (episodes [start, end))."""
    n = min(a.curves.shape[1], b.curves.shape[1])
    out = []
    for start in range(0, n, block):
        end = min(n, start + block)
        xa = a.curves[:, start:end].mean(axis=1)
        xb = b.curves[:, start:end].mean(axis=1)
        row = {"episodes": [start + 1, end], "mean_a": float(xa.mean()),
               "mean_b": float(xb.mean()), "t": None, "df": None, "p_value": None}
        if xa.size >= 2 and xb.size >= 2:
            w = welch_ttest(xa, xb)
            row |= {"t": w.t, "df": w.df, "p_value": w.p_value}
        out.append(row)
    return out


def crossings(a: Group, b: Group, smooth: int = 500) -> list[int]:
    """Episodes (1-based) at which mean(a) − mean(b) of the smoothed curves changes sign and
    keeps the new sign for at least ``smooth`` episodes (or to the end): where one method
    overtakes the other, without the flickering of two flat, equal curves."""
    n = min(a.curves.shape[1], b.curves.shape[1])
    d = (moving_average(a.curves[:, :n], smooth).mean(axis=0)
         - moving_average(b.curves[:, :n], smooth).mean(axis=0))
    sign = np.sign(d)
    out, current = [], 0.0
    i = 0
    while i < n:
        if sign[i] != 0 and sign[i] != current:
            end = min(n, i + smooth)
            if np.all(sign[i:end] == sign[i]):
                if current != 0:
                    out.append(i + 1)
                current = sign[i]
                i = end
                continue
        i += 1
    return out


def compare_groups(groups: list[Group], block: int = 2000, smooth: int = 500) -> list[dict]:
    """Every pair of curves: block-wise Welch tests and sign changes of their difference."""
    names = labels(groups)
    out = []
    for a, b in itertools.combinations(groups, 2):
        n = min(a.curves.shape[1], b.curves.shape[1])
        tail = max(1, n // 10)
        ahead = names[a.key] if a.curves[:, n - tail:n].mean() >= b.curves[:, n - tail:n].mean() \
            else names[b.key]
        out.append({"a": names[a.key], "b": names[b.key], "runs_a": len(a.runs),
                    "runs_b": len(b.runs), "smooth": smooth,
                    "crossings": crossings(a, b, smooth), "ahead_at_end": ahead,
                    "blocks": block_tests(a, b, block)})
    return out


def format_comparison(title: str, comparisons: list[dict]) -> str:
    lines = [title]
    for c in comparisons:
        lines.append(f"  {c['a']} ({c['runs_a']} runs) vs {c['b']} ({c['runs_b']} runs); "
                     f"sign changes of the difference of the {c['smooth']}-episode smoothed "
                     f"means at episodes: {c['crossings'] or 'none'}; ahead over the last "
                     f"10 %: {c['ahead_at_end']}")
        lines.append(f"  {'episodes':>13} {'mean a':>9} {'mean b':>9} {'t':>7} {'df':>6} "
                     f"{'p':>9}")
        for r in c["blocks"]:
            lo, hi = r["episodes"]
            tail = (f"{r['t']:7.2f} {r['df']:6.1f} {r['p_value']:9.2g}" if r["t"] is not None
                    else f"{'-':>7} {'-':>6} {'-':>9}")
            lines.append(f"  {lo:>6}–{hi:<6} {r['mean_a']:9.1f} {r['mean_b']:9.1f} {tail}")
    return "\n".join(lines)


def plot_panels(panels: list[tuple[str, list[Group]]], path: Path, smooth: int) -> Path:
    """One subplot per panel, curves with their 95 % confidence band of the mean."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(6.2 * len(panels), 4.3), squeeze=False)
    for ax, (title, groups) in zip(axes[0], panels, strict=True):
        names = labels(groups)
        for g in groups:
            mean, half = mean_confidence_band(moving_average(g.curves, smooth), 0.95)
            (line,) = ax.plot(g.x, mean, lw=1.2, label=f"{names[g.key]} ({len(g.runs)} runs)")
            ax.fill_between(g.x, mean - half, mean + half, color=line.get_color(), alpha=0.25,
                            lw=0)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("episode")
        ax.set_ylabel(f"return per episode (moving average over {smooth})")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    return save_figure(fig, path)
