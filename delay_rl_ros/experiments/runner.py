"""Parallel experiment runs with crash-safe long-format CSV output.

Each :class:`~delay_rl_ros.experiments.specs.Job` runs in a worker process of a ``spawn``
multiprocessing pool (``execute`` calls the jitted core runs: ``run_wmaze`` / ``run_arm``).
As each run finishes, the main process appends all its CSV rows in one write and flushes, with
SIGINT/SIGTERM blocked for that moment, so the file never holds half a run. An interrupt
(Ctrl-C or SIGTERM) terminates the pool and leaves the runs already finished; a complete
experiment ends by rewriting the file with the runs in job order (atomic replace), so the final
CSV is byte-identical for a given seed whatever the worker count or finishing order.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from delay_rl_ros.experiments.specs import ExperimentConfig, Job, build_jobs
from delay_rl_ros.processes import Interrupted, ignore_signals, raise_interrupted_on

WMAZE_CURVE_COLUMNS = ("method", "lambda", "alpha", "delay", "run", "step", "performance",
                       "diverged")
WMAZE_FINAL_COLUMNS = ("method", "lambda", "alpha", "delay", "steps", "run", "seed",
                       "performance", "diverged")
ARM_COLUMNS = ("method", "lambda", "alpha", "delay_steps", "jitter", "effective", "run",
               "episode", "return")


def csv_columns(figure: str) -> tuple[str, ...]:
    """The CSV header of a figure."""
    if figure == "3":
        return WMAZE_FINAL_COLUMNS
    if figure == "4":
        return WMAZE_CURVE_COLUMNS
    return ARM_COLUMNS


@dataclass
class JobResult:
    """What a worker sends back for one run (small: no Q table)."""

    index: int
    elapsed: float  # seconds inside the worker
    eval_steps: np.ndarray | None = None  # W-maze: learning step of each evaluation
    performance: np.ndarray | None = None  # W-maze: sum of greedy trial times per evaluation
    diverged: bool = False
    returns: np.ndarray | None = None  # arm: return of each episode
    mean_delay_s: float = float("nan")  # arm: mean command delay actually simulated

    def tail_performance(self, steps: int) -> float:
        """Fig. 3's measure: mean of the evaluations in the last half of learning."""
        keep = self.eval_steps > steps - steps // 2
        return float(self.performance[keep].mean())

    def agent_steps(self, job: Job) -> int:
        """Learning steps done. A diverged W-maze run stops early; it counts up to its last
        evaluation before the Q-values blew up (a lower bound)."""
        if job.kind == "arm":
            return job.agent_steps
        if not self.diverged:
            return job.steps
        worst = 60 * 300
        real = len(self.performance)
        while real > 0 and self.performance[real - 1] == worst:
            real -= 1
        return real * job.eval_every


def execute(job: Job) -> JobResult:
    """Run one job (in a worker process): the core's jitted run, nothing re-implemented."""
    t0 = time.perf_counter()
    if job.kind == "wmaze":
        from delay_rl_ros.core.envs.wmaze import LARGE_WMAZE
        from delay_rl_ros.core.runs.wmaze import run_wmaze

        steps, perf, _, diverged = run_wmaze(LARGE_WMAZE, job.method, job.alpha,
                                             delay=int(job.delay), n_steps=job.steps,
                                             eval_every=job.eval_every, seed=job.seed)
        return JobResult(job.index, time.perf_counter() - t0, eval_steps=np.asarray(steps),
                         performance=np.asarray(perf), diverged=bool(diverged))
    from delay_rl_ros.core.runs.arm import run_arm

    returns, mean_delay, _ = run_arm(job.method, delay_steps=job.delay, jitter=job.jitter,
                                     effective="measured" if job.effective == "none"
                                     else job.effective,
                                     n_episodes=job.episodes, alpha=job.alpha,
                                     state_widths=job.state_widths, seed=job.seed)
    return JobResult(job.index, time.perf_counter() - t0, returns=np.asarray(returns),
                     mean_delay_s=float(mean_delay))


def _num(x: float) -> str:
    """Shortest round-trip text of a float (deterministic)."""
    return repr(float(x))


def format_rows(figure: str, job: Job, res: JobResult) -> str:
    """All CSV rows of one finished run (figure's columns, see ``docs/EXPERIMENTS.md``)."""
    if figure == "3":
        return (f"{job.method},{_num(job.lam)},{_num(job.alpha)},{int(job.delay)},{job.steps},"
                f"{job.run},{job.seed},{_num(res.tail_performance(job.steps))},"
                f"{int(res.diverged)}\n")
    if figure == "4":
        head = f"{job.method},{_num(job.lam)},{_num(job.alpha)},{int(job.delay)},{job.run},"
        tail = f",{int(res.diverged)}\n"
        return "".join(f"{head}{int(s)},{int(p)}{tail}"
                       for s, p in zip(res.eval_steps, res.performance, strict=True))
    head = (f"{job.method},{_num(job.lam)},{_num(job.alpha)},{_num(job.delay)},"
            f"{_num(job.jitter)},{job.effective},{job.run},")
    return "".join(f"{head}{e},{_num(r)}\n" for e, r in enumerate(res.returns, start=1))


def _worker_init(kind: str) -> None:
    """Workers leave interrupts to the main process, which terminates the pool; they load the
    jitted kernels (numba cache) before the first job, so a job's time is its compute only."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if kind == "wmaze":
        from delay_rl_ros.core.envs.wmaze import LARGE_WMAZE
        from delay_rl_ros.core.runs.wmaze import run_wmaze

        run_wmaze(LARGE_WMAZE, "dSARSA(0.8)", 0.1, n_steps=100, eval_every=100)
    else:
        from delay_rl_ros.core.runs.arm import run_arm

        run_arm("dSARSA(0.92)", delay_steps=0.74, n_episodes=1, episode_seconds=0.1,
                table_size=2**12)


_BLOCK = {signal.SIGINT, signal.SIGTERM}


@dataclass
class Outcome:
    """The result of :func:`run_experiment`."""

    config: ExperimentConfig
    jobs: list[Job]
    results: dict[int, JobResult]  # by job index
    csv_path: Path
    complete: bool
    signum: int | None
    wall_seconds: float
    workers: int

    @property
    def agent_steps(self) -> int:
        return sum(r.agent_steps(self.jobs[i]) for i, r in self.results.items())

    @property
    def busy_seconds(self) -> float:
        return sum(r.elapsed for r in self.results.values())

    def pairs(self) -> list[tuple[Job, JobResult]]:
        """Finished runs in job order."""
        return [(self.jobs[i], self.results[i]) for i in sorted(self.results)]

    def timing_line(self) -> str:
        steps = self.agent_steps
        wall = max(self.wall_seconds, 1e-9)
        busy = max(self.busy_seconds, 1e-9)
        return (f"{len(self.results)} runs in {self.wall_seconds:.1f} s wall on {self.workers} "
                f"worker(s): {steps:,} agent-steps, {steps / wall:,.0f} steps/s overall, "
                f"{steps / wall / self.workers:,.0f} steps/s per worker "
                f"({steps / busy:,.0f} while computing)")


def prepare_out(out: Path, stem: str) -> Path:
    """Create ``out`` and check the CSV can be written there; errors name ``--out``."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        path = out / f"{stem}.csv"
        with open(path, "wb"):
            pass
    except OSError as exc:
        raise ValueError(f"--out {out}: cannot write there: {exc.strerror or exc}") from None
    return path


def run_experiment(cfg: ExperimentConfig, *, progress: bool | None = None,
                   on_result: Callable[[Job, JobResult], None] | None = None) -> Outcome:
    """Run every job of ``cfg`` on ``cfg.workers`` processes, appending rows to the CSV.

    ``progress``: tqdm bar on stderr (default: only when stderr is a terminal). Never raises on
    SIGINT/SIGTERM: returns an Outcome with ``complete=False`` and the signal number.
    """
    jobs = build_jobs(cfg)
    csv_path = prepare_out(cfg.out, cfg.stem)
    workers = max(1, min(cfg.workers, len(jobs)))
    if progress is None:
        progress = sys.stderr.isatty()
    results: dict[int, JobResult] = {}
    blocks: dict[int, tuple[int, int]] = {}  # job index -> (offset, length) in the CSV
    header = (",".join(csv_columns(cfg.figure)) + "\n").encode()
    complete, signum = False, None
    t0 = time.perf_counter()
    old_int = signal.signal(signal.SIGINT, signal.SIG_IGN)  # spawned workers inherit "ignore"
    old_term = signal.getsignal(signal.SIGTERM)
    pool = None
    bar = None
    with open(csv_path, "wb") as f:
        f.write(header)
        f.flush()
        try:
            pool = mp.get_context("spawn").Pool(workers, initializer=_worker_init,
                                                initargs=(cfg.kind,))
            raise_interrupted_on(signal.SIGINT, signal.SIGTERM)
            if progress:
                from tqdm import tqdm

                bar = tqdm(total=len(jobs), unit="run", file=sys.stderr, dynamic_ncols=True,
                           desc=cfg.stem)
            for res in pool.imap_unordered(execute, jobs, chunksize=1):
                job = jobs[res.index]
                data = format_rows(cfg.figure, job, res).encode()
                signal.pthread_sigmask(signal.SIG_BLOCK, _BLOCK)
                try:
                    blocks[res.index] = (f.tell(), len(data))
                    f.write(data)
                    f.flush()
                    results[res.index] = res
                finally:
                    signal.pthread_sigmask(signal.SIG_UNBLOCK, _BLOCK)
                if on_result is not None:
                    on_result(job, res)
                if bar is not None:
                    bar.update(1)
            complete = True
        except (Interrupted, KeyboardInterrupt) as exc:
            signum = getattr(exc, "signum", signal.SIGINT)
        finally:
            # no second interrupt may leave a half-written file or a running pool
            ignore_signals(signal.SIGINT, signal.SIGTERM)
            if bar is not None:
                bar.close()
            if pool is not None:
                if complete:
                    pool.close()
                else:
                    pool.terminate()
                pool.join()
    wall = time.perf_counter() - t0
    try:
        if complete:
            _rewrite_sorted(csv_path, header, blocks)
    finally:
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
    return Outcome(cfg, jobs, results, csv_path, complete, signum, wall, workers)


def _rewrite_sorted(path: Path, header: bytes, blocks: dict[int, tuple[int, int]]) -> None:
    """Rewrite the CSV with the runs in job order; atomic (temporary file + rename)."""
    tmp = path.with_name(path.name + ".tmp")
    with open(path, "rb") as src, open(tmp, "wb") as dst:
        dst.write(header)
        for index in sorted(blocks):
            offset, length = blocks[index]
            src.seek(offset)
            dst.write(src.read(length))
    os.replace(tmp, path)


def default_workers() -> int:
    """All cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1
