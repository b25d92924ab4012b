"""The τ_d sweep of the hybrid with the 'previous' coding (issue 30, item 2), from the committed
per-run files: ``python docs/results/hybrid/hybrid_prev_table.py [--png FILE] [--json FILE]``.

Per τ_d: the final (mean return over the last 10 % of the 20,000 episodes, as every per-run file
stores it) of ``dSARSA(0.92)+hyb-prev``, ``dSARSA(0.92)``, ``SARSA(0.92)+aug`` and the
redesigned ``dSARSA(0.92)+hyb`` (where committed), mean ± sd and 95 % t CI; the new learner
against the better of dSARSA(λ) and the augmented learner at that τ_d (the one with the
higher mean final): the difference with its 95 % Welch CI, the two-sided Welch p and the
one-sided p of "worse" (H1: new < better), Holm-corrected over the τ_d cells; and per learner
the 1,000-episode blocks that 'unlearned' (below −40 after an earlier block above 100).

The runs of different methods have their own seeds (``specs.derive_seed`` puts the method in
a run's identity), so the arms are independent samples: the tests are Welch's, not paired.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy import stats

from delay_rl_ros.experiments import run_data
from delay_rl_ros.experiments.stats import holm

RUNS = Path(__file__).resolve().parents[1] / "runs"
NEW, DS, AUG, HYB = ("dSARSA(0.92)+hyb-prev", "dSARSA(0.92)", "SARSA(0.92)+aug",
                     "dSARSA(0.92)+hyb")
#: the per-run files of the sweep: the new learner's per τ_d, then the committed baselines
NEW_FILES = ("hybrid_prev_tau0.24_runs.npz", "hybrid_prev_tau0.74_runs.npz",
             "hybrid_prev_tau0.5_runs.npz", "hybrid_prev_tau1.5_runs.npz",
             "hybrid_prev_tau0_runs.npz")
BASE_FILES = ("tau_sweep_hold_runs.npz", "tau_sweep_hold_seed1_runs.npz", "tau0_hold_runs.npz",
              "tau0_hold_seed1_runs.npz",
              "figdelay1.5_runs.npz", "tau_sweep_hold_hybrid_runs.npz",
              "tau_sweep_hold_hybrid_seed1_runs.npz")


def load(files) -> dict[tuple[str, float], dict]:
    """(method, τ_d) → finals, 100-episode block curves and seeds of every run in ``files``
    (hold, 20,000 episodes, α 0.4, 2²²: checked)."""
    cells: dict[tuple[str, float], dict] = {}
    for name in files:
        d = run_data.load(RUNS / name)
        r = d.runs
        for i in range(len(d)):
            if str(r["goal"][i]) != "hold" or int(r["length"][i]) != 20000 \
                    or float(r["alpha"][i]) != 0.4 or int(r["table_size"][i]) != 2**22 \
                    or float(r["jitter"][i]) != 0.0:
                raise ValueError(f"{name}: run {i} is not the sweep's protocol")
            key = (str(r["method"][i]), float(r["delay"][i]))
            c = cells.setdefault(key, {"final": [], "curves": [], "seed": [], "files": set()})
            c["final"].append(float(r["final"][i]))
            c["curves"].append(d.curves[i])
            c["seed"].append(int(r["seed"][i]))
            c["files"].add(name)
    for c in cells.values():
        c["final"] = np.array(c["final"])
        c["curves"] = np.array(c["curves"])
        c["files"] = sorted(c["files"])
        if len(set(c["seed"])) != len(c["seed"]):
            raise ValueError("a run is in two files")
    return cells


def unlearned_blocks(curves: np.ndarray, high: float = 100.0, low: float = -40.0) -> int:
    """1,000-episode blocks below ``low`` after an earlier block above ``high``, all runs."""
    n = curves.shape[1] // 10
    b = curves[:, :n * 10].reshape(curves.shape[0], n, 10).mean(axis=2)
    above = np.maximum.accumulate(b > high, axis=1)
    before = np.concatenate([np.zeros((b.shape[0], 1), bool), above[:, :-1]], axis=1)
    return int((before & (b < low)).sum())


def ci95(x: np.ndarray) -> float:
    return float(stats.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / np.sqrt(x.size))


def welch_ci(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float, float, float]:
    """(mean difference, CI low, CI high, two-sided p, one-sided p of a < b), Welch."""
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    se = np.sqrt(va + vb)
    df = (va + vb) ** 2 / (va ** 2 / (a.size - 1) + vb ** 2 / (b.size - 1))
    diff = a.mean() - b.mean()
    half = stats.t.ppf(0.975, df) * se
    two = stats.ttest_ind(a, b, equal_var=False).pvalue
    less = stats.ttest_ind(a, b, equal_var=False, alternative="less").pvalue
    return float(diff), float(diff - half), float(diff + half), float(two), float(less)


def table() -> dict:
    cells = load(NEW_FILES + BASE_FILES)
    taus = sorted({t for m, t in cells if m == NEW})
    rows = []
    for tau in taus:
        row = {"tau": tau, "learners": {}}
        for m in (NEW, DS, AUG, HYB):
            c = cells.get((m, tau))
            if c is None:
                continue
            f = c["final"]
            row["learners"][m] = {"runs": int(f.size), "mean": float(f.mean()),
                                  "sd": float(f.std(ddof=1)), "ci95": ci95(f),
                                  "unlearned_blocks": unlearned_blocks(c["curves"]),
                                  "blocks": int(c["curves"].shape[0] * (c["curves"].shape[1]
                                                                        // 10)),
                                  "files": c["files"]}
        base = [m for m in (DS, AUG) if m in row["learners"]]
        if len(base) == 2:
            better = max(base, key=lambda m: row["learners"][m]["mean"])
            d, lo, hi, p2, p_less = welch_ci(cells[(NEW, tau)]["final"],
                                             cells[(better, tau)]["final"])
            row["against_better"] = {"better": better, "difference": d, "ci95": [lo, hi],
                                     "p_two_sided": p2, "p_worse": p_less}
        rows.append(row)
    tested = [r for r in rows if "against_better" in r]
    for r, p in zip(tested, holm([r["against_better"]["p_worse"] for r in tested]),
                    strict=True):
        r["against_better"]["p_worse_holm"] = p
    for r, p in zip(tested, holm([r["against_better"]["p_two_sided"] for r in tested]),
                    strict=True):
        r["against_better"]["p_two_sided_holm"] = p
    return {"about": __doc__.split("\n\n")[0], "rows": rows}


#: the issue's sweep grid of τ_d (1.0 has no committed cells of any learner)
GRID = (0.0, 0.24, 0.5, 0.74, 1.0, 1.5)


def segments(taus: list[float]) -> list[list[float]]:
    """``taus`` cut into runs of neighbours on :data:`GRID` (a line is drawn within a run)."""
    out: list[list[float]] = []
    for t in sorted(taus):
        if out and GRID.index(t) == GRID.index(out[-1][-1]) + 1:
            out[-1].append(t)
        else:
            out.append([t])
    return out


def plot(result: dict, png: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for k, (m, mark, line) in enumerate(((NEW, "o", "-"), (DS, "s", "--"), (AUG, "^", "--"),
                                         (HYB, "x", ":"))):
        dodge = 0.012 * (k - 1.5)  # the learners side by side, not hidden behind each other
        pts = [(r["tau"], r["learners"][m]) for r in result["rows"] if m in r["learners"]]
        if not pts:
            continue
        bars = ax.errorbar([t + dodge for t, _ in pts], [v["mean"] for _, v in pts],
                           yerr=[v["ci95"] for _, v in pts], fmt=mark, capsize=3,
                           label=f"{m} ({'/'.join(str(v['runs']) for _, v in pts)} runs)")
        # lines only between neighbours of the sweep's grid: none across a τ_d not run (1.0)
        for seg in segments([t for t, _ in pts]):
            ax.plot([t + dodge for t in seg], [dict(pts)[t]["mean"] for t in seg], line,
                    color=bars.lines[0].get_color())
    ax.set_xlabel("τ_d (steps; the learners drawn 0.012 apart; no line across τ_d 1.0, not run)")
    ax.set_ylabel("final return (last 10 %), mean ± 95 % CI")
    ax.set_title("hold, 20,000 episodes, 2^22: the hybrid with (s, a_{k−1})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(png, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--png")
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    result = table()
    print("| τ_d | learner | runs | final mean ± sd [95 % CI] | unlearned 1,000-ep. blocks |")
    for r in result["rows"]:
        for m, v in r["learners"].items():
            print(f"| {r['tau']:g} | {m} | {v['runs']} | {v['mean']:.1f} ± {v['sd']:.1f} "
                  f"[{v['mean'] - v['ci95']:.1f}, {v['mean'] + v['ci95']:.1f}] | "
                  f"{v['unlearned_blocks']} / {v['blocks']} |")
    print("\n| τ_d | better of the two | new − better [95 % CI] | p two-sided (Holm) | "
          "p worse, one-sided (Holm) |")
    for r in result["rows"]:
        a = r.get("against_better")
        if a:
            print(f"| {r['tau']:g} | {a['better']} | {a['difference']:+.1f} "
                  f"[{a['ci95'][0]:+.1f}, {a['ci95'][1]:+.1f}] | {a['p_two_sided']:.2g} "
                  f"({a['p_two_sided_holm']:.2g}) | {a['p_worse']:.2g} "
                  f"({a['p_worse_holm']:.2g}) |")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    if args.png:
        plot(result, args.png)
    return 0


if __name__ == "__main__":
    sys.exit(main())
