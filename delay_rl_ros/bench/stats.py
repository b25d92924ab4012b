"""Robust summaries for benchmarks: medians and tail percentiles over many samples."""

from __future__ import annotations

import os

import numpy as np


def load_average() -> float:
    """The 1-minute load average now: other processes on the machine skew every figure, so a
    benchmark records it before and after instead of a note about the machine."""
    return round(os.getloadavg()[0], 2)


def summarize(samples_s, unit: str = "us") -> dict:
    """Median, p90, p99, max and count of durations given in seconds, in ``unit``."""
    scale = {"s": 1.0, "ms": 1e3, "us": 1e6}[unit]
    x = np.asarray(samples_s, dtype=np.float64) * scale
    return {"unit": unit, "n": int(x.size), "median": float(np.median(x)),
            "p90": float(np.percentile(x, 90)), "p99": float(np.percentile(x, 99)),
            "max": float(x.max()), "mean": float(x.mean())}
