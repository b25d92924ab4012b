"""Offline training of the live learner's Q function on the jitted simulated arm
(``delay-rl train arm``): measure the loop's delay, train here at it, deploy the checkpoint.

The Q function is the one ``build_learner`` makes from the learner parameters (tile coding,
hashing, table size, torque grid, augmented state, goal region, episode length, α, γ, ε), so
the checkpoint written here is exactly what ``learner_node`` (``checkpoint:=``), ``bringup
--checkpoint`` and ``learn-from-bag --resume`` load. Every simulated command's delay is drawn
from the ``DelayDistribution`` (``core/runs/arm.py``, ``delay_samples``).

Runs are trained in chunks of ``CHUNK_EPISODES`` episodes (deterministic for a seed whatever
the number of workers or the backend); a stop request (Ctrl-C, SIGTERM) is honoured between
chunks, and every run, done or stopped, ends with a greedy evaluation (ε = 0, no learning) from
the same start states. The best run by that evaluation is kept.

Several runs go to a backend (``backends``: the local process pool, or Ray tasks with
``--backend ray``). On the pool, the workers inherit a queue for the chunk progress and an
event for the stop request. Ray tasks cannot share either, so on Ray the progress bar moves
per finished run, and a stop drops the runs in flight (``backends`` never cancels a task; the
Ray instance or connection it opened is shut down) and keeps the finished ones.

One run (its spec, chunks, evaluation and checkpoint) is ``experiments.training_run``; this
module is the runs on a backend, re-exporting that one's names.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import threading
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path

from delay_rl_ros.core.live.checkpoint import save_checkpoint
from delay_rl_ros.experiments.backends import (
    LOCAL_NODE,
    BackendError,
    BackendSpec,
    open_backend,
)
from delay_rl_ros.experiments.training_run import (  # noqa: F401 (their import path here too)
    CHUNK_EPISODES,
    GOAL_REWARD,
    STEP_PENALTY,
    PlantRunner,
    RunResult,
    TrainSpec,
    check_layout,
    checkpoint_of,
    evaluate,
    goal_steps,
    sim_start_states,
    train_run,
)
from delay_rl_ros.processes import RUN_STOP_SIGNALS

# ------------------------------------------------------------------------------------ parallel


class TrainRunError(RuntimeError):
    """A run failed in its worker; the other runs were finished and the best of them kept."""


@dataclass
class TrainOutcome:
    results: list[RunResult]
    best: RunResult | None
    interrupted: bool
    signum: int | None = None  # the stop signal (SIGINT, SIGTERM) when interrupted
    tasks_per_node: dict[str, int] = field(default_factory=dict)  # Backend.tasks_per_node


_channel: tuple | None = None  # in a local pool worker: (progress queue, stop event)


def _pool_worker_init(queue, stop) -> None:
    """A local pool worker: chunk progress goes to ``queue``, and ``stop`` (set by the parent on
    Ctrl-C or SIGTERM) ends its run at the next chunk; a terminal's Ctrl-C, which reaches the
    workers too, is left to the parent."""
    global _channel
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _channel = (queue, stop)


def _train_task(item: tuple[TrainSpec, int]) -> tuple | None:
    """One run on a backend worker: ``("result", run, RunResult, checkpoint)`` or ``("error",
    run, message, None)``; None when a stop came before it started (local pool). On Ray there
    is no channel: no chunk progress, and the run is not stopped early."""
    spec, run = item
    progress, stop = None, (lambda: False)
    if _channel is not None:
        queue, event = _channel
        if event.is_set():
            return None
        progress, stop = (lambda n, mean: queue.put((run, n, mean))), event.is_set
    try:
        result, learner = train_run(spec, run, progress, stop)
        return "result", run, result, checkpoint_of(learner, spec, result)
    except Exception as exc:  # noqa: BLE001 - reported by the parent as one line
        return "error", run, f"{type(exc).__name__}: {exc}", None


class _Progress:
    """One bar over all runs' episodes, advanced per chunk (this process, the local pool) or
    per finished run (Ray); every episode counted once, from any thread."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.enabled, self.bar = total, enabled, None
        self.counted: dict[int, int] = {}
        self.finished: set[int] = set()
        self.lock = threading.Lock()

    def start(self) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=self.total, unit="ep", disable=not self.enabled,
                        dynamic_ncols=True, smoothing=0.1, mininterval=0.5)

    def chunk(self, run: int, n: int, mean: float) -> None:
        with self.lock:
            if self.bar is None or run in self.finished:
                return
            self.counted[run] = self.counted.get(run, 0) + n
            self.bar.update(n)
            self.bar.set_description(f"run {run} return {mean:6.1f}")

    def run_done(self, result: RunResult, best: RunResult) -> None:
        with self.lock:
            if self.bar is None:
                return
            self.finished.add(result.run)
            if result.run not in self.counted:
                self.bar.set_description(f"run {result.run} return {result.final_mean:6.1f}")
            self.bar.update(result.episodes - self.counted.get(result.run, 0))
            self.bar.set_postfix_str(f"best greedy {best.eval_mean:.0f}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def train(spec: TrainSpec, runs: int = 1, workers: int = 1, out: Path | None = None,
          progress_bar: bool = True, backend: BackendSpec | None = None) -> TrainOutcome:
    """Train ``runs`` seeds, keep the best by greedy evaluation and write it to ``out`` as soon
    as it is the best so far (Ctrl-C or SIGTERM keeps it).

    ``backend``: where the runs execute (default ``workers`` local processes; one run or one
    local worker: this process). In this process and on the local pool a stop ends every run
    at its next chunk and evaluates it; on Ray (``backends`` never cancels a task) the runs in
    flight are dropped and the finished ones kept, and the bar advances per finished run.
    Raises :class:`TrainRunError` after the other runs when a run failed, ``BackendError``
    when the backend lost one, ``BackendUnavailableError`` (a ValueError) when it cannot open.
    """
    if runs < 1:
        raise ValueError(f"--runs must be >= 1, got {runs}")
    if backend is None:
        if workers < 1:
            raise ValueError(f"--workers must be >= 1, got {workers}")
        backend = BackendSpec("local", workers)
    if backend.name == "local":
        backend = replace(backend, workers=max(1, min(backend.workers, runs)))
    progress = _Progress(runs * spec.episodes, progress_bar)
    kept = _Kept(out, progress)
    errors: list[str] = []
    try:
        if backend.name == "local" and backend.workers == 1:
            signum = _train_here(spec, runs, progress, kept)
        elif backend.name == "local":
            signum = _train_on_pool(spec, runs, backend, progress, kept, errors)
        else:
            signum = _train_on_ray(spec, runs, backend, progress, kept, errors)
    finally:
        progress.close()
    if errors:
        raise TrainRunError("; ".join(errors))
    kept.results.sort(key=lambda r: r.run)
    return TrainOutcome(kept.results, kept.best, signum is not None, signum,
                        dict(kept.tasks_per_node))


class _Kept:
    """The finished runs and the best by greedy evaluation, written to ``out`` when it is."""

    def __init__(self, out: Path | None, progress: _Progress) -> None:
        self.out, self.progress = out, progress
        self.results: list[RunResult] = []
        self.best: RunResult | None = None
        self.tasks_per_node: dict[str, int] = {}  # where the runs ran (the backend's)

    def __call__(self, result: RunResult, state: dict) -> None:
        self.results.append(result)
        # a tie goes to the lower run: the kept run does not depend on the finishing order
        if self.best is None or (result.eval_mean, -result.run) > (self.best.eval_mean,
                                                                   -self.best.run):
            self.best = result
            if self.out is not None:
                save_checkpoint(self.out, state)
        self.progress.run_done(result, self.best)

    def outcome(self, out: tuple | None, errors: list[str]) -> None:
        """A backend task's return value (:func:`_train_task`)."""
        if out is None:
            return
        kind, run, a, b = out
        if kind == "error":
            errors.append(f"run {run}: {a}")
        else:
            self(a, b)


class _StopRequest:
    """SIGINT/SIGTERM handlers that only note the first signal (and set ``event``); the runs
    then stop at their next chunk. Installed from the main thread only."""

    def __init__(self, event=None) -> None:
        self.signum: int | None = None
        self.event = event
        self.previous: dict = {}

    def __call__(self, signum: int, _frame=None) -> None:
        if self.signum is None:
            self.signum = int(signum)
        if self.event is not None:
            self.event.set()

    def __enter__(self) -> _StopRequest:
        if threading.current_thread() is threading.main_thread():
            self.previous = {s: signal.signal(s, self) for s in RUN_STOP_SIGNALS}
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self.previous.items():
            signal.signal(s, handler)


def _train_here(spec: TrainSpec, runs: int, progress: _Progress, kept: _Kept) -> int | None:
    """The runs one after the other in this process."""
    progress.start()
    with _StopRequest() as stop:
        for run in range(runs):
            if stop.signum is not None:
                break
            result, learner = train_run(spec, run, partial(progress.chunk, run),
                                        lambda: stop.signum is not None)
            kept(result, checkpoint_of(learner, spec, result))
    kept.tasks_per_node = {LOCAL_NODE: len(kept.results)}
    return stop.signum


def _drain(queue, progress: _Progress) -> None:
    """The local pool workers' chunk progress, until the None the parent puts last."""
    try:
        while (message := queue.get()) is not None:
            progress.chunk(*message)
    except (EOFError, OSError, ValueError):  # the queue broke with a terminated pool
        pass


def _train_on_pool(spec: TrainSpec, runs: int, backend: BackendSpec, progress: _Progress,
                   kept: _Kept, errors: list[str]) -> int | None:
    """The runs on the local process pool, chunk progress and stops through a queue and an
    event that the workers inherit (their initializer)."""
    ctx = mp.get_context("spawn")  # the pool's context (backends.open_backend)
    queue, event = ctx.Queue(), ctx.Event()
    drain = threading.Thread(target=_drain, args=(queue, progress), daemon=True)
    with _StopRequest(event) as stop:
        try:
            with open_backend(backend, _pool_worker_init, (queue, event)) as pool:
                progress.start()
                kept.tasks_per_node = pool.tasks_per_node
                drain.start()
                for out in pool.map_unordered(_train_task, [(spec, r) for r in range(runs)]):
                    kept.outcome(out, errors)
        except BackendError:
            if stop.signum is None:
                raise
            # the stop signal went to the whole process group (``timeout``, a service
            # manager): it also ended the workers; the finished runs are kept
        finally:  # the pool has ended: its workers' last progress is in the queue
            queue.put(None)
            if drain.is_alive():
                drain.join(5)
            queue.close()
    return stop.signum


def _train_on_ray(spec: TrainSpec, runs: int, backend: BackendSpec, progress: _Progress,
                  kept: _Kept, errors: list[str]) -> int | None:
    """The runs as Ray tasks: a stop raises :class:`Interrupted` out of the wait, which ends
    the Ray instance or connection the backend opened (the runs in flight are lost)."""
    from delay_rl_ros.processes import (
        Interrupted,
        deferred_interrupts,
        ignore_signals,
        raise_interrupted_on,
    )

    previous = {s: signal.getsignal(s) for s in RUN_STOP_SIGNALS}
    try:
        with open_backend(backend) as pool:
            progress.start()
            kept.tasks_per_node = pool.tasks_per_node
            raise_interrupted_on(*RUN_STOP_SIGNALS)
            try:
                for out in pool.map_unordered(_train_task, [(spec, r) for r in range(runs)]):
                    with deferred_interrupts():  # no torn best checkpoint
                        kept.outcome(out, errors)
            finally:  # a second signal must not interrupt the backend's shutdown
                ignore_signals(*RUN_STOP_SIGNALS)
    except (Interrupted, KeyboardInterrupt) as exc:
        return int(getattr(exc, "signum", signal.SIGINT))
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    return None
