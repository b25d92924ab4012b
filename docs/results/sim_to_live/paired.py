"""Compare two ways of training the same policies, seed by seed: sim-to-live sessions A and B.

    python docs/results/sim_to_live/paired.py --a A_summary.json [...] --b B_summary.json [...]
        [--train-at-a measured] [--train-at-b median] [--method 'dSARSA(0.92)'] [--json OUT]

A deployment of A and one of B pair when they have the same method and training seed (and the
chosen ``train_at`` each); with the same ``--eval-seed`` both met the same live start states.
Per pair the difference B − A of the live mean return and of the offline reference (the mean of
6 delay draws at the measured distribution, same 50 start states); over the pairs: the mean
difference with a 95 % bootstrap interval (10,000 resamples of the pairs, seeded), the
Wilcoxon signed-rank p-value (two-sided, ``scipy.stats.wilcoxon``) and how many pairs B wins.
Seeds differ more from each other than the two trainings do, hence pairs, not two groups.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy import stats

FIELDS = {"live": "live_mean_return", "offline_reference": "offline_reference_mean_return"}


def _deployments(paths: list[Path], train_at: str | None, method: str | None) -> dict:
    out = {}
    for path in paths:
        for d in json.loads(path.read_text())["deployments"]:
            if d["live_error"] or (train_at and d["train_at"] != train_at) \
                    or (method and d["method"] != method):
                continue
            key = (d["method"], d["seed"])
            if key in out:
                raise SystemExit(f"{path}: {key} twice (give --train-at-a/-b)")
            out[key] = d
    return out


def compare(a: dict, b: dict, resamples: int = 10_000) -> dict:
    """Per method: the paired statistics of B − A (see the module docstring)."""
    rng = np.random.default_rng(0)
    result = {}
    for method in sorted({m for m, _ in a} & {m for m, _ in b}):
        seeds = sorted(s for m, s in a if m == method and (m, s) in b)
        row: dict = {"pairs": len(seeds), "seeds": seeds}
        for name, field in FIELDS.items():
            va = np.array([a[(method, s)][field] for s in seeds])
            vb = np.array([b[(method, s)][field] for s in seeds])
            diff = vb - va
            boot = diff[rng.integers(0, len(diff), (resamples, len(diff)))].mean(axis=1)
            p = (float(stats.wilcoxon(vb, va).pvalue) if len(diff) >= 2 and np.any(diff != 0)
                 else float("nan"))
            row[name] = {"mean_a": float(va.mean()), "mean_b": float(vb.mean()),
                         "mean_diff": float(diff.mean()),
                         "mean_diff_ci95": [float(np.quantile(boot, 0.025)),
                                            float(np.quantile(boot, 0.975))],
                         "wilcoxon_p": p, "b_wins": int((diff > 0).sum())}
        result[method] = row
    return result


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--a", nargs="+", type=Path, required=True, help="session A's summaries")
    p.add_argument("--b", nargs="+", type=Path, required=True, help="session B's summaries")
    p.add_argument("--train-at-a", help="only A's deployments trained at this (default: all)")
    p.add_argument("--train-at-b", help="only B's deployments trained at this (default: all)")
    p.add_argument("--method", help="only this method (default: every method in both)")
    p.add_argument("--json", type=Path, help="also write the comparison here")
    args = p.parse_args(argv)
    a = _deployments(args.a, args.train_at_a, args.method)
    b = _deployments(args.b, args.train_at_b, args.method)
    result = compare(a, b)
    for method, row in result.items():
        for name in FIELDS:
            r = row[name]
            lo, hi = r["mean_diff_ci95"]
            print(f"{method:16s} {name:17s} {row['pairs']:2d} pairs: A {r['mean_a']:7.1f}  "
                  f"B {r['mean_b']:7.1f}  B − A {r['mean_diff']:+7.1f} [{lo:+.1f}, {hi:+.1f}]  "
                  f"Wilcoxon p = {r['wilcoxon_p']:.3f}  B wins {r['b_wins']}/{row['pairs']}")
    if args.json:
        args.json.write_text(json.dumps({"a": [str(x) for x in args.a],
                                         "b": [str(x) for x in args.b],
                                         "train_at_a": args.train_at_a,
                                         "train_at_b": args.train_at_b,
                                         "methods": result}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
