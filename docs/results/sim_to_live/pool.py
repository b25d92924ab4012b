"""Pool sim-to-live sessions (policies of different seeds, e.g. made with ``--first-seed``) into
one table: the ratio's 95 % bootstrap is over all their policies, as in one session.

    python docs/results/sim_to_live/pool.py A_summary.json B_summary.json [--json OUT]

Reads each session's ``summary.json`` (per deployment: the live, the offline one-draw and the
offline reference mean returns over its live episodes; a summary written before the reference
was recorded per deployment needs ``delay-rl sim-to-live --out DIR --report-again`` first).
A policy's goal steps are ``n · (mean + T)``,
so the per-policy sums, and with them ``ratio_ci``, follow from the means exactly. A (method,
trained-at, seed) that appears twice is refused; deployments with a ``live_error`` are left out,
as in a session's own groups.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from delay_rl_ros.experiments.sim_to_live import episode_steps_of, ratio_ci


def _pairs(ds: list[dict], field: str) -> list:
    """Per policy, n episodes at its mean returns: the same sums as its episodes."""
    return [(np.full(d["live_episodes"], d["live_mean_return"]),
             np.full(d["live_episodes"], d[field])) for d in ds]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("summaries", nargs="+", type=Path, help="sessions' summary.json files")
    p.add_argument("--json", type=Path, help="also write the pooled table here")
    args = p.parse_args(argv)
    T = episode_steps_of()
    seen: dict[tuple, Path] = {}
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for path in args.summaries:
        for d in json.loads(path.read_text())["deployments"]:
            key = (d["method"], d["train_at"], d["seed"])
            if key in seen:
                print(f"{path}: {key} is also in {seen[key]}", file=sys.stderr)
                return 2
            seen[key] = path
            if not d["live_error"]:
                groups[(d["method"], d["train_at"])].append(d)
    table = {}
    for (method, train_at), ds in sorted(groups.items()):
        point, lo, hi = ratio_ci(_pairs(ds, "offline_reference_mean_return"), T)
        one, one_lo, one_hi = ratio_ci(_pairs(ds, "offline_mean_return"), T)
        n = sum(d["live_episodes"] for d in ds)

        def mean(f: str, ds=ds, n=n) -> float:
            return sum(d[f] * d["live_episodes"] for d in ds) / n
        row = table[f"{method} @ {train_at}"] = {
            "policies": len(ds), "seeds": sorted(d["seed"] for d in ds), "live_episodes": n,
            "live_median_ms_range": [min(d["live_median_ms"] for d in ds),
                                     max(d["live_median_ms"] for d in ds)],
            "live_mean_return": mean("live_mean_return"),
            "live_goal_pct": mean("live_goal_pct"),
            "offline_mean_return": mean("offline_mean_return"),
            "offline_goal_pct": mean("offline_goal_pct"),
            "offline_reference_mean_return": mean("offline_reference_mean_return"),
            "ratio_vs_offline_at_measured": point, "ratio_vs_offline_at_measured_ci95": [lo, hi],
            "ratio_one_draw": one, "ratio_one_draw_ci95": [one_lo, one_hi],
            "policies_below_floor_offline": sum(d["offline_reference_mean_return"] < -T + 5
                                                for d in ds)}
        print(f"{method:16s} @ {train_at:8s} {len(ds):2d} policies, {n} live eps: "
              f"live {row['live_mean_return']:7.1f} ({row['live_goal_pct']:.0f} %), offline "
              f"one draw {row['offline_mean_return']:7.1f} ({row['offline_goal_pct']:.0f} %), "
              f"reference {row['offline_reference_mean_return']:7.1f}; ratio {point:.2f} "
              f"[{lo:.2f}, {hi:.2f}] (one draw {one:.2f} [{one_lo:.2f}, {one_hi:.2f}])")
    if args.json:
        args.json.write_text(json.dumps({"sources": [str(s) for s in args.summaries],
                                         "groups": table}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
