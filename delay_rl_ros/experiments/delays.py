"""The control delay an offline run is trained at: a constant (± uniform jitter) or the empirical
distribution measured on a live loop (a bag's actuation echoes or learner estimates,
bringup's ``control_delay.csv``, or the per-step delays of a ``delay-rl identify --json`` report
for an arm with no echo).

Every reader raises a one-line ``ValueError`` naming the file for a missing, empty or corrupt
input and for negative or non-finite delays.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: bringup's ``control_delay.csv`` sources, the preferred first (the echoes are per command)
CSV_SOURCES = ("sim_echo", "learner_estimate")


@dataclass(frozen=True)
class DelayDistribution:
    """Per-command delays in seconds (``samples``), or a constant ``nominal`` ± ``jitter``."""

    nominal: float
    jitter: float = 0.0
    samples: np.ndarray = field(default_factory=lambda: np.zeros(0))
    source: str = "constant"

    @property
    def empirical(self) -> bool:
        return self.samples.size > 0

    def percentiles(self) -> tuple[float, float, float]:
        """(median, p5, p95) in seconds; uniform ± jitter for a parametric one (clipped at 0)."""
        if self.empirical:
            p5, p50, p95 = np.percentile(self.samples, [5, 50, 95])
            return float(p50), float(p5), float(p95)
        return (self.nominal, max(0.0, self.nominal - 0.9 * self.jitter),
                self.nominal + 0.9 * self.jitter)

    def describe(self) -> str:
        med, p5, p95 = self.percentiles()
        n = f"n={self.samples.size}" if self.empirical else (
            f"uniform ±{self.jitter * 1e3:.2f} ms" if self.jitter else "constant")
        return (f"delay {self.source}: median {med * 1e3:.2f} ms, p5 {p5 * 1e3:.2f} ms, "
                f"p95 {p95 * 1e3:.2f} ms, {n}")

    def at_median(self) -> DelayDistribution:
        """The same loop trained at its median only (constant delay)."""
        return DelayDistribution(self.percentiles()[0], 0.0, np.zeros(0),
                                 f"median of {self.source}")

    def as_dict(self) -> dict:
        med, p5, p95 = self.percentiles()
        return {"source": self.source, "median_s": med, "p5_s": p5, "p95_s": p95,
                "n": int(self.samples.size), "jitter_s": self.jitter,
                "empirical": self.empirical}


def constant_delay(delay: float, jitter: float = 0.0) -> DelayDistribution:
    """``--delay`` / ``--jitter``: both finite and >= 0."""
    if not (math.isfinite(delay) and delay >= 0):
        raise ValueError(f"--delay must be a finite number >= 0, got {delay}")
    if not (math.isfinite(jitter) and jitter >= 0):
        raise ValueError(f"--jitter must be a finite number >= 0, got {jitter}")
    return DelayDistribution(float(delay), float(jitter), np.zeros(0),
                             "constant" if jitter == 0 else "uniform")


def empirical_delay(samples, source: str) -> DelayDistribution:
    """An empirical distribution; ``source`` names where the samples came from (errors say it)."""
    d = np.asarray(samples, dtype=np.float64).ravel()
    if d.size == 0:
        raise ValueError(f"{source}: no delays in it")
    bad = ~np.isfinite(d) | (d < 0)
    if bad.any():
        raise ValueError(f"{source}: {int(bad.sum())} of {d.size} delays are negative or not "
                         f"finite (first: {d[bad][0]})")
    return DelayDistribution(float(np.median(d)), 0.0, d, source)


def delays_from_csv(path: Path) -> DelayDistribution:
    """bringup's ``control_delay.csv`` (``source,wall_time_s,delay_s``; the echoes' rows if
    any, else the learner's estimates) or any CSV with a ``delay_s`` column."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ValueError(f"--delay-from {path}: {getattr(exc, 'strerror', None) or exc}") \
            from None
    if not rows:
        raise ValueError(f"--delay-from {path}: empty (no rows after the header)")
    if "delay_s" not in rows[0]:
        raise ValueError(f"--delay-from {path}: no 'delay_s' column (columns: "
                         f"{', '.join(k for k in rows[0] if k)})")
    chosen, label = rows, "delay_s"
    if "source" in rows[0]:
        for source in CSV_SOURCES:
            picked = [r for r in rows if r["source"] == source]
            if picked:
                chosen, label = picked, source
                break
    try:
        values = [float(r["delay_s"]) for r in chosen]
    except (TypeError, ValueError):
        raise ValueError(f"--delay-from {path}: a 'delay_s' value is not a number") from None
    return empirical_delay(values, f"{path} ({label})")


def delays_from_bag(path: Path) -> DelayDistribution:
    """Per-command delays from a bag's actuation echoes (effect − command stamp); without
    echoes, the learner's recorded ``learner/control_delay`` estimates."""
    from delay_rl_ros.analysis import read_run
    from delay_rl_ros.bag import open_bag

    with open_bag(path) as reader:
        if reader.message_count == 0:
            raise ValueError(f"--delay-from {path}: the bag holds no messages")
        run = read_run(reader)
    if run.has_echoes:
        d = (run.echo_effect - run.echo_ref).astype(np.float64) * 1e-9
        return empirical_delay(d, f"{path} (actuation echoes)")
    if run.delay_value.size:
        return empirical_delay(run.delay_value, f"{path} (learner estimates)")
    raise ValueError(f"--delay-from {path}: the bag has neither actuation echoes nor "
                     f"learner/control_delay estimates")


def delays_from_identify(path: Path) -> DelayDistribution:
    """The report of ``delay-rl identify --json``: per identified torque step, its effect
    instant − the stamp of the state it answered (an arm with no echo)."""
    try:
        report = json.loads(path.read_text())
        pairs = report["commands"]
        d = [float(effect) - float(stamp) for stamp, effect in pairs if effect is not None]
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"--delay-from {path}: {getattr(exc, 'strerror', None) or exc}") \
            from None
    except (ValueError, KeyError, TypeError):
        raise ValueError(f"--delay-from {path}: not a 'delay-rl identify --json' report (a "
                         "'commands' list of [stamp, effect] pairs)") from None
    return empirical_delay(d, f"{path} (identified torque steps)")


def delays_from(path: str | Path) -> DelayDistribution:
    """``--delay-from PATH``: a ``.csv`` file, a ``.json`` identify report, else a bag
    (folder, .mcap or .db3)."""
    path = Path(path)
    if not path.exists():
        raise ValueError(f"--delay-from {path}: no such file or folder")
    if path.suffix.lower() == ".csv":
        return delays_from_csv(path)
    if path.suffix.lower() == ".json":
        return delays_from_identify(path)
    return delays_from_bag(path)
