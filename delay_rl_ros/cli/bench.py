"""``delay-rl bench``: run benchmark suites, print JSON (and write it with ``--out``)."""

from __future__ import annotations

import importlib
import json
import os
import platform
import time
from pathlib import Path

from delay_rl_ros.cli.main import UsageError

#: suite name → module: ``speed`` (figures with targets), ``robustness`` (soaks, faults, fuzzing)
SUITES = {name: f"delay_rl_ros.bench.speed.{name}" for name in (
    "core", "experiments", "backends", "train", "delay_node", "sim_node", "live", "recorder",
    "bags", "identify", "hardware", "plants", "foxglove", "foxglove_front", "replay",
    "learning", "arms")} | {
    name: f"delay_rl_ros.bench.robustness.{module}" for name, module in (
        ("soak", "soak"), ("reliability", "reliability"), ("two_hosts", "two_hosts"),
        ("ray_cluster", "ray_cluster"),
        ("faults", "faults"), ("fuzz", "fuzz_inputs"), ("fuzz_messages", "fuzz_messages"))}


def machine() -> dict:
    import numpy as np

    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "numpy": np.__version__, "platform": platform.platform()}


def available_suites() -> list[str]:
    return list(SUITES)


def register(subparsers) -> None:
    p = subparsers.add_parser("bench", help="run benchmarks, print JSON",
                              description=__doc__)
    p.add_argument("suites", nargs="*", metavar="SUITE",
                   help=f"suites to run (default: all available: {', '.join(available_suites())})")
    p.add_argument("--quick", action="store_true", help="fewer samples (smoke run)")
    p.add_argument("--out", type=Path, help="also write the JSON to this file")
    p.set_defaults(func=run)


def run(args) -> int:
    suites = args.suites or available_suites()
    unknown = [s for s in suites if s not in available_suites()]
    if unknown:
        raise UsageError(f"unknown suite(s) {', '.join(unknown)}; "
                         f"available: {', '.join(available_suites())}")
    report = {"machine": machine(), "quick": bool(args.quick),
              "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "suites": {}}
    for name in suites:
        t0 = time.perf_counter()
        result = importlib.import_module(SUITES[name]).run(quick=args.quick)
        report["suites"][name] = result | {"suite_seconds": time.perf_counter() - t0}
    text = json.dumps(report, indent=2)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    return 0
