"""Jobs → a backend → a long-format CSV, written as each run finishes; resuming a partial CSV.

:func:`run_jobs` maps ``execute`` over the jobs on a backend (``backends``), appends all rows of
a finished run in one write and flushes, with SIGINT/SIGTERM blocked for that moment, so the
file never holds half a run. An interrupt (Ctrl-C or SIGTERM) stops the backend and keeps the
finished runs; a complete CSV is rewritten with the runs in job order (atomic replace), so it is
byte-identical for a given seed whatever the backend, the worker count or the finishing order.

With ``resume``, the runs already in the CSV (an interrupted or killed call with the same
options) are kept, not re-run: :func:`finished_runs` finds each run's block of rows by its
identity columns (method, α, delay, jitter, effective, run), drops a last run cut short by a
kill, and refuses a file holding runs that are not among the jobs.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from delay_rl_ros.experiments.backends import BackendSpec, open_backend
from delay_rl_ros.experiments.specs import Job
from delay_rl_ros.processes import (
    RUN_STOP_SIGNALS,
    Interrupted,
    deferred_interrupts,
    ignore_signals,
    raise_interrupted_on,
)

# CSV column -> (job attribute, type) of the columns that identify a run.
IDENTITY_COLUMNS = {"method": ("method", str), "alpha": ("alpha", float),
                    "delay": ("delay", float), "delay_steps": ("delay", float),
                    "jitter": ("jitter", float), "effective": ("effective", str),
                    "run": ("run", int)}


@dataclass(frozen=True)
class CsvFormat:
    """How one kind of CSV is written and read back.

    ``rows(job, result)``: all text rows of a finished run; ``expected_rows(job)``: how many a
    complete run has; ``parse(job, rows)``: the result rebuilt from its split rows (resume).
    """

    columns: tuple[str, ...]
    rows: Callable
    expected_rows: Callable[[Job], int]
    parse: Callable

    @property
    def header(self) -> bytes:
        return (",".join(self.columns) + "\n").encode()

    def identity_of_job(self, job: Job) -> tuple:
        return tuple(kind(getattr(job, attr)) for col, (attr, kind) in IDENTITY_COLUMNS.items()
                     if col in self.columns)

    def identity_of_row(self, row: list[str]) -> tuple:
        return tuple(kind(row[self.columns.index(col)])
                     for col, (_, kind) in IDENTITY_COLUMNS.items() if col in self.columns)


@dataclass
class Finished:
    """Runs already in a CSV: their byte blocks and rebuilt results, by job index."""

    blocks: dict[int, tuple[int, int]] = field(default_factory=dict)
    results: dict = field(default_factory=dict)
    end: int = 0  # file offset after the last complete run (a cut-short run is dropped)


def finished_runs(path: Path, fmt: CsvFormat, jobs: list[Job]) -> Finished:
    """Scan ``path`` (written by :func:`run_jobs`) for complete runs of ``jobs``."""
    by_identity = {fmt.identity_of_job(j): j for j in jobs}
    seed_col = fmt.columns.index("seed") if "seed" in fmt.columns else None
    out = Finished()
    with open(path, "rb") as f:
        head = f.readline()
        if head != fmt.header:
            raise ValueError(f"--resume: {path} has header {head.decode(errors='replace')!r}, "
                             f"not {','.join(fmt.columns)!r}")
        out.end = f.tell()
        blocks: list[list] = []  # [identity, start, rows, end offset]
        offset = out.end
        for line in f:
            if not line.endswith(b"\n"):
                break  # a run cut short by a kill: dropped
            row = line.decode().rstrip("\n").split(",")
            try:
                ident = fmt.identity_of_row(row)
            except (ValueError, IndexError):
                raise ValueError(f"--resume: {path}: unreadable row at byte {offset}") from None
            if not (blocks and blocks[-1][0] == ident):
                blocks.append([ident, offset, [], offset])
            blocks[-1][2].append(row)
            offset += len(line)
            blocks[-1][3] = offset
    seen: set[int] = set()
    pos = out.end
    for n, (ident, start, rows, end) in enumerate(blocks):
        job = by_identity.get(ident)
        if job is None:
            raise ValueError(f"--resume: {path} holds a run the options do not ask for "
                             f"({', '.join(map(str, ident))}); use the same options, or "
                             "another --out")
        if job.index in seen:
            raise ValueError(f"--resume: {path} holds run {', '.join(map(str, ident))} twice")
        if seed_col is not None and int(rows[0][seed_col]) != job.seed:
            raise ValueError(f"--resume: {path} was written with another --seed (run "
                             f"{', '.join(map(str, ident))} has seed {rows[0][seed_col]})")
        if len(rows) != fmt.expected_rows(job):
            if n == len(blocks) - 1:
                break  # the last run, cut short
            raise ValueError(f"--resume: {path}: run {', '.join(map(str, ident))} has "
                             f"{len(rows)} rows, expected {fmt.expected_rows(job)}")
        out.blocks[job.index] = (start, end - start)
        out.results[job.index] = fmt.parse(job, rows)
        seen.add(job.index)
        pos = end
    out.end = pos
    return out


@dataclass
class Streamed:
    """What :func:`run_jobs` did: every finished result (resumed ones included)."""

    results: dict  # job index -> result
    resumed: set[int]
    complete: bool
    signum: int | None
    wall_seconds: float
    workers: int
    tasks_per_node: dict[str, int] = field(default_factory=dict)  # Backend.tasks_per_node


def _continue_csv(f, fmt: CsvFormat, done: Finished) -> None:
    """Cut the CSV after its last complete run (``done.end``), or start it with its header."""
    if done.end:
        f.truncate(done.end)
        f.seek(done.end)
    else:
        f.write(fmt.header)
    f.flush()


def run_jobs(jobs: list[Job], execute: Callable, csv_path: Path, fmt: CsvFormat,
             backend: BackendSpec, *, initializer: Callable | None = None,
             initargs: tuple = (), resume: bool = False, progress: bool | None = None,
             desc: str = "runs", on_result: Callable | None = None) -> Streamed:
    """Run ``execute(job)`` for every job not already in the CSV (``resume``) on ``backend``.

    ``progress``: one tqdm bar over all jobs on stderr (default: when stderr is a terminal).
    Never raises on SIGINT/SIGTERM: returns ``complete=False`` and the signal number.
    """
    if progress is None:
        progress = sys.stderr.isatty()
    done = Finished()
    if resume and csv_path.is_file() and csv_path.stat().st_size > 0:
        done = finished_runs(csv_path, fmt, jobs)
    results = dict(done.results)
    blocks = dict(done.blocks)
    todo = [j for j in jobs if j.index not in results]
    complete, signum = False, None
    t0 = time.perf_counter()
    old_int = signal.signal(signal.SIGINT, signal.SIG_IGN)  # workers inherit "ignore"
    old_term = signal.getsignal(signal.SIGTERM)
    bar = None
    workers = backend.workers
    tasks_per_node: dict[str, int] = {}
    with open(csv_path, "r+b" if done.end else "wb") as f:
        _continue_csv(f, fmt, done)
        try:
            if not todo:
                complete = True
            else:
                with open_backend(backend, initializer, initargs) as pool:
                    workers, tasks_per_node = pool.workers, pool.tasks_per_node
                    raise_interrupted_on(*RUN_STOP_SIGNALS)
                    bar = _bar(progress, len(jobs), len(results), desc)
                    try:
                        _stream(pool, execute, todo, jobs, f, fmt, blocks, results, on_result,
                                bar)
                    finally:
                        # no second interrupt may leave a half-stopped backend or a torn row
                        ignore_signals(*RUN_STOP_SIGNALS)
                complete = True
        except (Interrupted, KeyboardInterrupt) as exc:
            signum = getattr(exc, "signum", signal.SIGINT)
        finally:
            ignore_signals(*RUN_STOP_SIGNALS)
            if bar is not None:
                bar.close()
    wall = time.perf_counter() - t0
    try:
        if complete:
            rewrite_sorted(csv_path, fmt.header, blocks)
    finally:
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
    return Streamed(results, set(done.results), complete, signum, wall, workers,
                    dict(tasks_per_node))


def _bar(progress: bool, total: int, initial: int, desc: str):
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="run", file=sys.stderr, dynamic_ncols=True,
                desc=desc)


def _stream(pool, execute, todo, jobs, f, fmt, blocks, results, on_result, bar) -> None:
    """Append each run's rows in one write as it finishes; a stop signal waits until the rows
    are written and the run is recorded (the CSV and ``results`` always hold the same runs)."""
    for res in pool.map_unordered(execute, todo):
        job = jobs[res.index]
        data = fmt.rows(job, res).encode()
        with deferred_interrupts():
            blocks[res.index] = (f.tell(), len(data))
            f.write(data)
            f.flush()
            results[res.index] = res
        if on_result is not None:
            on_result(job, res)
        if bar is not None:
            bar.update(1)


def rewrite_sorted(path: Path, header: bytes, blocks: dict[int, tuple[int, int]]) -> None:
    """Rewrite the CSV with the runs in job order; atomic (temporary file + rename)."""
    tmp = path.with_name(path.name + ".tmp")
    with open(path, "rb") as src, open(tmp, "wb") as dst:
        dst.write(header)
        for index in sorted(blocks):
            offset, length = blocks[index]
            src.seek(offset)
            dst.write(src.read(length))
    os.replace(tmp, path)


def write_json(path: Path, data: dict) -> None:
    """``data`` to ``path`` as JSON, atomically (a temporary file, then a rename)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    os.replace(tmp, path)
