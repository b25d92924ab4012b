"""The four figures of ``analyze`` (see :mod:`delay_rl_ros.analysis.analyze`), one function each.

Each ``_draw_*`` takes the run's streams and the summary and returns a drawn, unsaved figure;
time axes are in seconds since ``summary["start_ns"]``. A figure whose data is missing is still
drawn, with a note saying what the bag lacks.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from delay_rl_ros.analysis import NS, RunStreams

FIGURES = ("control_delay.png", "tau_estimate.png", "episode_returns.png",
           "joint_trajectories.png")


def _save(fig, path: Path, dpi: int) -> Path:
    """Lay out, write and close one figure; its path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _no_data(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes)


def write_figures(run: RunStreams, summary: dict, out: Path) -> list[Path]:
    """The four PNGs of the module docstring (each written also when its data is missing)."""
    import matplotlib

    matplotlib.use("Agg")
    return [_save(fig, out / name, dpi) for name, fig, dpi in draw_figures(run, summary)]


def draw_figures(run: RunStreams, summary: dict):
    """Each of the four figures as (file name, figure, dpi), drawn but not saved (tests read
    their axes back); time axes in seconds since ``summary["start_ns"]``."""
    yield FIGURES[0], _draw_control_delay(run, summary), 90
    yield FIGURES[1], _draw_tau_estimate(run, summary), 90
    yield FIGURES[2], _draw_episode_returns(run), 90
    yield FIGURES[3], _draw_joint_trajectories(run, summary), 80


def _seconds(ns: np.ndarray, summary: dict) -> np.ndarray:
    return (ns - (summary["start_ns"] or 0)) / NS


def _draw_control_delay(run: RunStreams, summary: dict):
    """The echoed control delay over time (with the learner's estimate) and its histogram."""
    import matplotlib.pyplot as plt

    delays_ms = (run.echo_effect - run.echo_ref) / 1e6
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4), gridspec_kw={"width_ratios": [2, 1]})
    if run.echo_ref.size:
        a1.plot(_seconds(run.echo_log, summary), delays_ms, ".", ms=2, alpha=0.4,
                rasterized=True, label="per command (echo)")
        if run.delay_value.size:
            a1.plot(_seconds(run.delay_log, summary), run.delay_value * 1e3, lw=1,
                    label="learner estimate")
        a1.legend(loc="upper right")
        a2.hist(delays_ms, bins=min(100, max(10, run.echo_ref.size // 20)))
        med = float(np.median(delays_ms))
        a2.axvline(med, color="k", lw=1, ls="--", label=f"median {med:.2f} ms")
        a2.legend()
    else:
        _no_data(a1, f"no {run.topics.echo} in this bag")
        _no_data(a2, "no echoes")
    a1.set_xlabel("time since bag start (s)")
    a1.set_ylabel("control delay (ms)")
    a1.set_title("Control delay from the actuation echoes")
    a2.set_xlabel("control delay (ms)")
    a2.set_ylabel("commands")
    a2.set_title("Histogram")
    return fig


def _draw_tau_estimate(run: RunStreams, summary: dict):
    """The learner's τ estimate against the echoed τ, per command and as its running median."""
    import matplotlib.pyplot as plt

    h = summary["settings"]["control_period"]
    delays_ms = (run.echo_effect - run.echo_ref) / 1e6
    fig, ax = plt.subplots(figsize=(10, 4))
    truth = summary.get("_truth", np.zeros(0))
    if run.echo_ref.size:
        ax.plot(_seconds(run.echo_log, summary), delays_ms / 1e3 / h, ".", ms=2, alpha=0.3,
                color="0.5", rasterized=True, label="echoed τ per command")
    if run.delay_value.size:
        if truth.size:
            ax.plot(_seconds(run.delay_log, summary), truth / h, lw=2, color="C2",
                    label=f"echoed τ, median of the last {summary['settings']['delay_window']}")
        ax.plot(_seconds(run.delay_log, summary), run.delay_value / h, lw=1, color="C1",
                label="learner's τ estimate")
    if run.echo_ref.size or run.delay_value.size:
        ax.legend(loc="upper right")
    else:
        _no_data(ax, "no echoes and no learner/control_delay in this bag")
    ax.set_xlabel("time since bag start (s)")
    ax.set_ylabel(f"τ = T_d / h  (h = {h * 1e3:.1f} ms)")
    ax.set_title("The learner's delay estimate against the sim's echoed truth")
    return fig


def _draw_episode_returns(run: RunStreams):
    """Every episode's return and, with enough episodes, their moving mean."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    r = run.return_value
    if r.size:
        ax.plot(np.arange(1, r.size + 1), r, ".", alpha=0.5, label="episode")
        win = max(1, r.size // 10)
        if r.size >= 2 * win > 0 and win > 1:
            ax.plot(np.arange(win, r.size + 1), np.convolve(r, np.ones(win) / win, "valid"),
                    label=f"mean of {win}")
        ax.legend()
    else:
        _no_data(ax, f"no {run.topics.episode_return} in this bag")
    ax.set_xlabel("episode")
    ax.set_ylabel("return")
    ax.set_title("Per-episode return")
    return fig


def _draw_joint_trajectories(run: RunStreams, summary: dict):
    """Each joint's angle, its rate and the applied torques over the states' stamps (three
    panels, one line per joint)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(12, 8), sharex=True)
    n = len(run.joint_names)
    if run.js_stamp.size:
        ts = _seconds(run.js_stamp, summary)
        for j in range(n):
            y = run.js_x[:, j].astype(np.float64)
            cut = np.flatnonzero(np.abs(np.diff(y)) > np.pi) + 1  # no lines where it wraps
            axes[0].plot(np.insert(ts, cut, np.nan), np.insert(y, cut, np.nan), lw=0.6,
                         label=f"φ{j + 1}", rasterized=True)
            axes[1].plot(ts, run.js_x[:, n + j], lw=0.6, label=f"dφ{j + 1}/dt",
                         rasterized=True)
            axes[2].plot(ts, run.js_effort[:, j], lw=0.6, label=f"τ{j + 1}", rasterized=True)
        for ax in axes:
            ax.legend(loc="upper right")
    else:
        _no_data(axes[0], f"no {run.topics.joint_states} in this bag")
    axes[0].set_ylabel("angle (rad)")
    axes[1].set_ylabel("rate (rad/s)")
    axes[2].set_ylabel("torque (Nm)")
    axes[2].set_xlabel("stamp − bag start (s)")
    axes[0].set_title("Joint trajectories (joint_states)")
    return fig
