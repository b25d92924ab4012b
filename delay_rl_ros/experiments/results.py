"""Finished runs grouped by setting, for plots and summaries (from a run or from a CSV).

A *group* is one curve or bar of a figure: the runs that share method, α, delay, jitter and
effective-action mode and differ only in the run index (seed).
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from delay_rl_ros.core.learning.agents import Method
from delay_rl_ros.experiments.runner import JobResult, csv_columns
from delay_rl_ros.experiments.specs import Job


@dataclass(frozen=True)
class GroupKey:
    method: str
    alpha: float
    delay: float
    jitter: float = 0.0
    effective: str = "none"


@dataclass
class Group:
    """The runs of one setting, stacked: ``curves`` is runs × points."""

    key: GroupKey
    runs: list[int]
    x: np.ndarray  # evaluation steps (W-maze) or episode numbers 1… (arm)
    curves: np.ndarray
    finals: np.ndarray  # one number per run (Fig. 3 measure, or mean of last 10 % episodes)
    diverged: np.ndarray  # bool per run (always False for the arm)


def key_of(job: Job) -> GroupKey:
    return GroupKey(job.method, job.alpha, float(job.delay), job.jitter, job.effective)


def final_arm(returns: np.ndarray) -> float:
    """A run's final performance: mean return over its last 10 % of episodes (≥ 1)."""
    n = max(1, len(returns) // 10)
    return float(np.mean(returns[-n:]))


def group_results(pairs: list[tuple[Job, JobResult]]) -> list[Group]:
    """Groups in first-seen (= job) order; runs of unequal length are cut to the shortest."""
    by_key: dict[GroupKey, list[tuple[Job, JobResult]]] = {}
    for job, res in pairs:
        by_key.setdefault(key_of(job), []).append((job, res))
    groups = []
    for key, members in by_key.items():
        members.sort(key=lambda p: p[0].run)
        if members[0][0].kind == "wmaze":
            n = min(len(r.performance) for _, r in members)
            x = np.asarray(members[0][1].eval_steps[:n])
            curves = np.stack([r.performance[:n] for _, r in members]).astype(np.float64)
            finals = np.array([r.tail_performance(j.steps) for j, r in members])
            div = np.array([r.diverged for _, r in members])
        else:
            n = min(len(r.returns) for _, r in members)
            x = np.arange(1, n + 1)
            curves = np.stack([r.returns[:n] for _, r in members]).astype(np.float64)
            finals = np.array([final_arm(r.returns) for _, r in members])
            div = np.zeros(len(members), dtype=bool)
        groups.append(Group(key, [j.run for j, _ in members], x, curves, finals, div))
    return groups


def labels(groups: list[Group]) -> dict[GroupKey, str]:
    """Legend text per group: the method plus whatever differs between the groups."""
    keys = [g.key for g in groups]
    vary = {f: len({getattr(k, f) for k in keys}) > 1
            for f in ("method", "alpha", "delay", "jitter")}
    vary["effective"] = len({k.effective for k in keys if k.effective != "none"}) > 1
    out = {}
    for k in keys:
        parts = []
        if vary["method"] or not any(vary.values()):
            parts.append(k.method)
        if vary["effective"] and k.effective != "none":
            parts.append(k.effective if k.effective.startswith("equalized") else
                         "measured â" if k.effective == "measured" else "constant-τ â")
        if vary["alpha"]:
            parts.append(f"α={k.alpha:g}")
        if vary["delay"]:
            parts.append(f"τ_d={k.delay:g}")
        if vary["jitter"]:
            parts.append(f"jitter ±{k.jitter * 1e3:g} ms")
        out[k] = ", ".join(parts)
    return out


_FIG_RE = re.compile(r"^fig(.+)\.csv$")


def figure_of(path: Path) -> str:
    """The figure id from a CSV file name ``fig<id>.csv``."""
    m = _FIG_RE.match(path.name)
    if m is None:
        raise ValueError(f"{path}: not a figure CSV (expected a name like fig3.csv)")
    return m.group(1)


def load_csv(path: Path) -> tuple[str, list[tuple[Job, JobResult]]]:
    """Read a figure CSV back into (job, result) pairs (complete or interrupted file).

    Streams the rows (a full Fig. 7 CSV has 2.4 M), keeping only the measured values.
    """
    path = Path(path)
    figure = figure_of(path)
    expected = list(csv_columns(figure))
    col = {name: i for i, name in enumerate(expected)}
    kind = "wmaze" if figure in ("3", "4") else "arm"
    delay_col = col["delay"] if kind == "wmaze" else col["delay_steps"]
    try:
        f = open(path, newline="")
    except OSError as exc:
        raise FileNotFoundError(f"{path}: {exc.strerror}") from None
    # per run: identity -> (first row, x values, y values)
    runs: dict[tuple, tuple[list[str], list[float], list[float]]] = {}
    with f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header != expected:
            raise ValueError(f"{path}: header {header} is not fig{figure}'s {expected}")
        for line, row in enumerate(reader, start=2):
            if len(row) != len(expected):
                raise ValueError(f"{path}:{line}: expected {len(expected)} fields, "
                                 f"got {len(row)}")
            ident = (row[col["method"]], row[col["alpha"]], row[delay_col],
                     row[col["jitter"]] if kind == "arm" else "0.0",
                     row[col["effective"]] if kind == "arm" else "none", row[col["run"]])
            entry = runs.get(ident)
            if entry is None:
                entry = runs[ident] = (row, [], [])
            if figure == "3":
                entry[1].append(float(row[col["steps"]]))
                entry[2].append(float(row[col["performance"]]))
            elif figure == "4":
                entry[1].append(float(row[col["step"]]))
                entry[2].append(float(row[col["performance"]]))
            else:
                entry[2].append(float(row[col["return"]]))
    pairs = []
    for i, (ident, (first, xs, ys)) in enumerate(runs.items()):
        method, alpha, delay, jitter, effective, run = ident
        base = dict(index=i, kind=kind, method=method, lam=Method.parse(method).lam,
                    alpha=float(alpha), delay=float(delay), run=int(run), jitter=float(jitter),
                    effective=effective)
        if kind == "wmaze":
            steps = np.asarray(xs, dtype=np.int64)
            diverged = first[col["diverged"]] == "1"
            seed = int(first[col["seed"]]) if figure == "3" else -1
            job = Job(seed=seed, steps=int(steps.max()),
                      eval_every=int(steps[0]) if figure == "4" else int(steps.max()), **base)
            res = JobResult(i, 0.0, eval_steps=steps, performance=np.asarray(ys),
                            diverged=diverged)
        else:
            job = Job(seed=-1, episodes=len(ys), **base)
            res = JobResult(i, 0.0, returns=np.asarray(ys))
        pairs.append((job, res))
    return figure, pairs
