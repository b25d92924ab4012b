"""The equalizer on the live stack at real-time factor 1 (issue 30, item 1, the live part).

    python docs/results/equalize/live_delays.py run --out DIR [--seconds 30]   # the runs
    python docs/results/equalize/live_delays.py table DIR [--json FILE]        # the table

``run``: one ``delay-rl bringup`` per mode (off, p90, p99, a fixed 50 ms) with the paper's
0.037 s ± 10 ms on the command path, recording every topic; ``table``: from each bag, the
echoed delay (effect − state stamp) of the commands answering a state in the run's second half
(the quantile modes' D has settled by then), its median, p5–p95 and p99, the delay node's
last diagnostics (late fraction, D) and the delay the equalizer added against ``off``'s
median. Learning is not measured: 30 s is ~10 episodes (docs/RESULTS.md says why).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

MODES = {"off": "off", "p90": "p90", "p99": "p99", "fixed50": "0.05"}
PERIOD_NS = 50_000_000  # the sim's states are stamped on this grid; zero-torque commands are not


def run(out: Path, seconds: float, seed: int) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for name, spec in MODES.items():
        cmd = [sys.executable, "-m", "delay_rl_ros.cli.main", "bringup", "--delay", "0.037",
               "--jitter", "0.01", "--duration", str(seconds), "--seed", str(seed),
               "--equalize", spec, "--record", str(out / f"bag_{name}"),
               "--out", str(out / f"bringup_{name}")]
        print(" ".join(cmd), flush=True)
        with open(out / f"load_{name}.txt", "w") as f:
            f.write(Path("/proc/loadavg").read_text())
        subprocess.run(cmd, check=True)


def _ns(t) -> int:
    return t.sec * 1_000_000_000 + t.nanosec


def measure(bag: Path) -> dict:
    from delay_rl_ros.bag import open_bag

    echoes, diag = [], None
    with open_bag(bag) as r:
        for m in r.messages(["/actuation_echo", "/diagnostics"]):
            msg = r.decode(m)
            if hasattr(msg, "time_ref"):
                if msg.source == "sim_node" and _ns(msg.time_ref) % PERIOD_NS == 0:
                    echoes.append((_ns(msg.time_ref), _ns(msg.header.stamp)))
            else:
                for s in msg.status:
                    if s.name.startswith("/cmd_delay:"):
                        diag = {kv.key: kv.value for kv in s.values}
    echoes.sort()
    t0, t1 = echoes[0][0], echoes[-1][0]
    half = [(e - s) * 1e-9 for s, e in echoes if s >= (t0 + t1) / 2]
    d = np.array(half)
    q = np.quantile(d, [0.05, 0.5, 0.95, 0.99])
    row = {"commands": len(d), "median_ms": q[1] * 1e3, "p5_ms": q[0] * 1e3,
           "p95_ms": q[2] * 1e3, "p99_ms": q[3] * 1e3, "spread_p5_p95_ms": (q[2] - q[0]) * 1e3,
           "mean_ms": float(d.mean()) * 1e3}
    if diag:
        for k in ("equalize_target", "late", "on_time", "late_fraction", "late_max",
                  "measured_quantile_delay", "release_error_p50", "release_error_p99",
                  "received", "relayed", "dropped_overflow"):
            if k in diag:
                row[k] = diag[k]
    return row


def table(folder: Path, out_json: Path | None) -> dict:
    rows = {name: measure(folder / f"bag_{name}") for name in MODES
            if (folder / f"bag_{name}").is_dir()}
    base = rows.get("off", {}).get("mean_ms")
    print(f"{'mode':<8} {'n':>4} {'median':>8} {'p5–p95':>16} {'spread':>7} {'p99':>7} "
          f"{'added':>7} {'D':>7} {'late %':>7}  load")
    for name, r in rows.items():
        added = r["mean_ms"] - base if base is not None else float("nan")
        r["added_mean_ms_vs_off"] = added
        load_file = folder / f"load_{name}.txt"
        r["load_before"] = load_file.read_text().split()[:3] if load_file.is_file() else None
        target = float(r.get("equalize_target", "nan")) * 1e3
        late = float(r.get("late_fraction", "nan")) * 100
        print(f"{name:<8} {r['commands']:>4} {r['median_ms']:8.2f} {r['p5_ms']:7.2f}–"
              f"{r['p95_ms']:<8.2f} {r['spread_p5_p95_ms']:7.2f} {r['p99_ms']:7.2f} "
              f"{added:7.2f} {target:7.2f} {late:7.2f}  {' '.join(r['load_before'] or [])}")
    if out_json:
        out_json.write_text(json.dumps(rows, indent=1) + "\n")
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--seconds", type=float, default=30.0)
    r.add_argument("--seed", type=int, default=1)
    t = sub.add_parser("table")
    t.add_argument("folder", type=Path)
    t.add_argument("--json", type=Path)
    args = ap.parse_args()
    if args.cmd == "run":
        run(args.out, args.seconds, args.seed)
    else:
        table(args.folder, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
