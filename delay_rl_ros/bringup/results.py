"""What a closed-loop run writes: the learner's parameters (YAML), episode returns and
control delays (CSV), a two-panel PNG and a short summary."""

from __future__ import annotations

import csv
from pathlib import Path

from delay_rl_ros.graph import NodeSpec


def write_learner_parameters(path: Path, spec: NodeSpec) -> None:
    """The learner's parameters as a learner_node YAML: ``learn-from-bag --params-file`` then
    rebuilds exactly this run's learner from its bag."""
    import yaml

    params: dict = {}
    if spec.params_file is not None:
        data = yaml.safe_load(spec.params_file.read_text())
        for key in ("/**", "learner_node", "/learner_node"):  # as rcl applies them
            params |= (data.get(key) or {}).get("ros__parameters") or {}
    params |= {k: v for k, v in spec.parameters.items() if k != "use_sim_time"}
    with open(path, "w") as f:
        f.write("# the learner of this bringup run (learn-from-bag --params-file this)\n")
        yaml.safe_dump({"/**": {"ros__parameters": params}}, f, sort_keys=False)


def write_results(out: Path, monitor) -> str:
    """CSV of returns and delays, a two-panel PNG, and a one-paragraph summary."""
    with open(out / "episode_returns.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["episode", "wall_time_s", "return", "goal_steps"])
        goal = [g for _, g in monitor.goal_steps]
        w.writerows((i, f"{t:.3f}", r, f"{goal[i]:.0f}" if i < len(goal) else "")
                    for i, (t, r) in enumerate(monitor.returns))
    with open(out / "control_delay.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["source", "wall_time_s", "delay_s"])
        w.writerows(("learner_estimate", f"{t:.3f}", d) for t, d in monitor.estimates)
        w.writerows(("sim_echo", f"{t:.3f}", d) for t, d in monitor.truth)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    if monitor.returns:
        r = np.array([v for _, v in monitor.returns])
        ax1.plot(r, ".", alpha=0.4, label="episode")
        win = max(1, len(r) // 10)
        ax1.plot(np.convolve(r, np.ones(win) / win, mode="valid"), label=f"mean of {win}")
        ax1.legend()
    ax1.set_xlabel("episode")
    ax1.set_ylabel("return")
    ax1.set_title("Episode returns")
    if monitor.truth:
        t, d = zip(*monitor.truth, strict=True)
        ax2.plot(t, np.array(d) * 1e3, ".", ms=2, alpha=0.3, label="per command (sim echo)")
    if monitor.estimates:
        t, d = zip(*monitor.estimates, strict=True)
        ax2.plot(t, np.array(d) * 1e3, label="learner estimate (median)")
    ax2.set_xlabel("wall time (s)")
    ax2.set_ylabel("control delay (ms)")
    ax2.set_title("Measured control delay")
    ax2.legend()
    fig.tight_layout()
    fig.savefig(out / "bringup.png", dpi=100)
    plt.close(fig)
    lines = [f"episodes: {len(monitor.returns)}"]
    if len(monitor.returns) >= 5:
        r = np.array([v for _, v in monitor.returns])
        n = max(1, len(r) // 5)
        lines.append(f"mean return, first 20 %: {r[:n].mean():.1f}   "
                     f"last 20 %: {r[-n:].mean():.1f}")
    if monitor.goal_steps:
        g = np.array([v for _, v in monitor.goal_steps])
        lines.append(f"episodes reaching the goal region: {int((g > 0).sum())}/{g.size}, "
                     f"mean steps in it {g.mean():.1f}")
    if monitor.truth:
        d = np.array([v for _, v in monitor.truth])
        lines.append(f"control delay from echoes: median {np.median(d) * 1e3:.2f} ms, "
                     f"p99 {np.percentile(d, 99) * 1e3:.2f} ms")
    if monitor.estimates:
        lines.append(f"learner's last estimate: {monitor.estimates[-1][1] * 1e3:.2f} ms")
    lines.append(f"plot: {out / 'bringup.png'}")
    return "\n".join(lines)
