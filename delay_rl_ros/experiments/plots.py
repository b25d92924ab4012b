"""The figures in the paper's form (matplotlib, Agg backend, no display needed).

* Fig. 3: final performance (mean over runs) against α, log α axis.
* Fig. 4: learning curves (mean over runs) against learning steps.
* Fig. 6: arm learning curves, mean over runs, smoothed by a moving average over episodes.
* Fig. 7 and the extra arm figures: the same, with the 95 % confidence band of the mean
  (t distribution over runs, computed on the smoothed per-run curves).
"""

from __future__ import annotations

from pathlib import Path

from delay_rl_ros.experiments.results import Group, labels
from delay_rl_ros.experiments.stats import mean_confidence_band, moving_average

BAND_FIGURES = ("7", "jitter", "delay1.5", "equalize")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_figure(figure: str, groups: list[Group], path: Path, title: str,
                smooth: int = 1, episodes_per_point: int = 1) -> Path:
    """Write ``path`` (PNG) for ``figure`` from grouped results; returns the path.

    ``episodes_per_point``: arm curves of block means (per-run data, ``run_data``): ``smooth``
    counts blocks, the label says episodes.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    names = labels(groups)
    if figure == "3":
        by_method: dict[str, list[Group]] = {}
        for g in groups:
            by_method.setdefault(g.key.method, []).append(g)
        for method, gs in by_method.items():
            gs.sort(key=lambda g: g.key.alpha)
            alphas = [g.key.alpha for g in gs]
            means = [g.finals.mean() for g in gs]
            ax.plot(alphas, means, marker="o", label=method)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("learning rate α (log scale)")
        ax.set_ylabel("final performance: sum of 60 trial times\n"
                      "(mean of evaluations in last half; lower is better)")
    elif figure == "4":
        for g in groups:
            ax.plot(g.x, g.curves.mean(axis=0), label=f"{g.key.method}, α={g.key.alpha:g}")
        ax.set_yscale("log")
        ax.set_xlabel("learning steps")
        ax.set_ylabel("performance: sum of 60 trial times\n(lower is better)")
    else:
        for g in groups:
            smoothed = moving_average(g.curves, smooth)
            if figure in BAND_FIGURES:
                mean, half = mean_confidence_band(smoothed, 0.95)
                (line,) = ax.plot(g.x, mean, label=names[g.key], lw=1.2)
                ax.fill_between(g.x, mean - half, mean + half, color=line.get_color(),
                                alpha=0.25, lw=0)
            else:
                ax.plot(g.x, smoothed.mean(axis=0), label=names[g.key], lw=1.2)
        ax.set_xlabel("episode")
        ylabel = "return per episode"
        if smooth * episodes_per_point > 1:
            ylabel += f"\n(moving average over {smooth * episodes_per_point} episodes)"
        ax.set_ylabel(ylabel)
        if figure in BAND_FIGURES:
            lo, hi = min(len(g.runs) for g in groups), max(len(g.runs) for g in groups)
            runs = f"{lo}" if lo == hi else f"{lo}–{hi}"
            ax.text(0.01, 0.98, f"mean of {runs} runs; band: 95 % confidence of the mean (t)",
                    transform=ax.transAxes, va="top", fontsize=8)
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def save_figure(fig, path: Path, dpi: int = 110) -> Path:
    """Lay out, write (making its folder) and close one figure; its path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def side_by_side(images: list[Path], titles: list[str], path: Path, dpi: int = 110) -> Path:
    """Committed figure PNGs as panels of one figure, each under its title (the protocol
    comparisons of docs/RESULTS.md are drawn from the single-protocol figures this way)."""
    plt = _pyplot()
    pictures = [plt.imread(str(p)) for p in images]
    height = max(p.shape[0] for p in pictures) / dpi
    width = sum(p.shape[1] for p in pictures) / dpi
    fig, axes = plt.subplots(1, len(pictures), figsize=(width, height + 0.45), squeeze=False)
    for ax, picture, title in zip(axes[0], pictures, titles, strict=True):
        ax.imshow(picture)
        ax.set_title(title, fontsize=11)
        ax.axis("off")
    fig.tight_layout()
    return save_figure(fig, path, dpi=dpi)
