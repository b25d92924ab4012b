"""Where runs execute: a local process pool (default) or a Ray cluster, behind one interface.

:func:`open_backend` gives a :class:`Backend` whose ``map_unordered(fn, items)`` runs the
picklable ``fn`` on every item and yields the results as they finish (any order). ``fn`` must be
a module-level function and its result must depend on the item only (the runs derive their
seeds from the job's identity), so a result is the same whichever worker computes it, and a
task that Ray re-runs after its worker died gives the same result as the first attempt.

* ``local``: a ``spawn`` multiprocessing pool of ``workers`` processes, ``initializer`` run once
  in each. A worker process that dies (killed, out of memory) is not retried: the map raises
  :class:`BackendError` within ``poll_s`` (the pool alone would wait for its run forever).
* ``ray``: every item is one Ray task (1 CPU). Without ``address`` a private local Ray instance
  is started with ``workers`` CPUs (small object store, no dashboard, logs in a temporary
  folder) and shut down on exit; with ``address`` (``host:port`` of ``ray start --head``, or
  ``auto``) the backend joins that cluster and disconnects on exit. On a cluster, or on a Ray
  instance this process had already initialized (used as it is, left running), ``workers``
  (if > 0) caps the tasks in flight. A task whose worker process dies is retried up to
  ``max_retries`` times (Ray's system-failure retries); ``initializer`` runs once per Ray worker
  process, before its first task.

``ray`` is imported only when the ray backend is opened. Leaving the ``with`` block through an
exception (an interrupt, a failed task) stops what is still queued or running: a local pool is
terminated; a Ray instance or cluster connection this backend opened is shut down, which ends
the job and Ray kills its workers. Runs in flight on a Ray instance the process had initialized
itself are left to finish and their results dropped: ``ray.cancel`` is never called, because a
cancel that races with a task finishing aborts the driver inside Ray (a ``RAY_CHECK`` in
``TaskManager::CompletePendingTask``, "Tried to complete task that was not pending", Ray 2.60;
the same race as ray-project/ray#54798), which took pytest down with exit code 1 and no output.

Example (the interface ``delay-rl experiment``, ``delay-rl sweep`` and ``delay-rl train`` use)::

    spec = BackendSpec("ray", workers=2)
    with open_backend(spec, initializer=warm, initargs=("arm",)) as backend:
        for result in backend.map_unordered(execute, jobs):
            ...
"""

from __future__ import annotations

import multiprocessing as mp
import os
import shutil
import signal
import socket
import tempfile
import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from delay_rl_ros.processes import RUN_STOP_SIGNALS

BACKENDS = ("local", "ray")
RAY_OBJECT_STORE_BYTES = 100 * 1024**2  # a local instance: results are small (≤ 1 MB a run)
# A local instance on a loaded machine: Ray's raylet aborts when its agent or a worker takes
# longer than the defaults (~30 s / 60 s) to start (seen at load 17 on 2 cores); wait longer.
RAY_SLOW_START_CONFIG = {"agent_register_timeout_ms": 180_000,
                         "worker_register_timeout_seconds": 180}


class BackendError(RuntimeError):
    """A run could not be executed (a task failed after its retries, the cluster went away)."""


class BackendUnavailableError(ValueError):
    """The backend cannot be opened (ray not installed, address unreachable): a usage error."""


@dataclass(frozen=True)
class BackendSpec:
    """Which backend, and how big.

    ``workers``: local pool processes; Ray without ``address``: CPUs of the local instance it
    starts; Ray with ``address`` (or an already initialized Ray): tasks in flight at most
    (0 = as many as the cluster schedules).
    """

    name: str = "local"
    workers: int = 1
    address: str | None = None
    max_retries: int = 3

    def describe(self) -> str:
        if self.name == "local":
            return f"local pool, {self.workers} process(es)"
        if self.address:
            return f"Ray cluster at {self.address}"
        return f"local Ray instance, {self.workers} CPU(s)"


LOCAL_NODE = "local"  # the node name of the local pool's tasks in ``tasks_per_node``


class Backend:
    """The interface: ``map_unordered(fn, items)`` yields ``fn(item)`` for every item.

    ``tasks_per_node``: where the delivered results were computed, node → count (Ray: the IP
    address of the node that ran the task's successful attempt; the local pool:
    :data:`LOCAL_NODE`); a task Ray re-ran after its node was lost counts once, where it ran
    last. A sweep or training records it, to show which machines did the work.
    """

    workers: int
    tasks_per_node: dict[str, int]

    def map_unordered(self, fn: Callable, items: Iterable) -> Iterator:  # pragma: no cover
        raise NotImplementedError


class _LocalBackend(Backend):
    poll_s = 0.5  # how often a wait for the next result checks that no worker died

    def __init__(self, pool, workers: int) -> None:
        self.pool = pool
        self.workers = workers
        self.processes: dict[int, object] = {}  # every worker process seen, by pid
        self.tasks_per_node = {}
        self._note_workers()  # now: a worker that dies is reaped from the pool within 0.1 s

    def map_unordered(self, fn: Callable, items: Iterable) -> Iterator:
        results = self.pool.imap_unordered(fn, list(items), chunksize=1)
        while True:
            waiting = False
            try:
                result = results.next(timeout=self.poll_s)
            except StopIteration:
                return
            except mp.TimeoutError:
                waiting = True
            if waiting:
                self._check_workers()  # outside the except: no TimeoutError chained to it
            else:
                self.tasks_per_node[LOCAL_NODE] = self.tasks_per_node.get(LOCAL_NODE, 0) + 1
                yield result

    def _check_workers(self) -> None:
        """Raise :class:`BackendError` when a worker process died (killed, out of memory):
        the pool would replace it but never deliver its run, so the wait would never end."""
        self._note_workers()
        for proc in self.processes.values():
            code = proc.exitcode
            if code not in (None, 0):
                try:
                    how = f"signal {signal.Signals(-code).name}" if code < 0 else f"exit {code}"
                except ValueError:
                    how = f"exit {code}"
                raise BackendError(f"a local worker process died ({how}); its run is lost")

    def _note_workers(self) -> None:
        for proc in list(getattr(self.pool, "_pool", ())):  # the pool's current workers
            self.processes.setdefault(proc.pid, proc)


_initialized: set = set()  # in a Ray worker process: initializers already run


def _ray_call(fn: Callable, item, initializer: Callable | None, initargs: tuple):
    """What a Ray task runs: the worker's initializer once, then ``fn(item)``; returns
    ``(the node's IP address, fn(item))``."""
    import ray

    if initializer is not None:
        key = (initializer.__module__, initializer.__qualname__, initargs)
        if key not in _initialized:
            initializer(*initargs)
            _initialized.add(key)
    return ray.util.get_node_ip_address(), fn(item)


class _RayBackend(Backend):
    def __init__(self, ray, spec: BackendSpec, initializer, initargs, shared: bool) -> None:
        self.ray = ray
        self.shared = shared  # a cluster or instance this backend did not start
        self.spec = spec
        self.initializer = initializer
        self.initargs = tuple(initargs)
        self.remote = ray.remote(num_cpus=1, max_retries=spec.max_retries)(_ray_call)
        self.pending: list = []
        self.tasks_per_node = {}
        self.workers = spec.workers if spec.workers > 0 else \
            int(ray.cluster_resources().get("CPU", 1))

    def map_unordered(self, fn: Callable, items: Iterable) -> Iterator:
        ray = self.ray
        queue = list(items)
        queue.reverse()  # pop() from the end = submit in item order
        limit = self.spec.workers if self.shared and self.spec.workers > 0 else len(queue)
        pending = self.pending

        def submit() -> None:
            while queue and len(pending) < limit:
                pending.append(self.remote.remote(fn, queue.pop(), self.initializer,
                                                  self.initargs))

        submit()
        while pending:
            ready, rest = _wait_deferring_signals(ray, pending)
            pending[:] = rest
            submit()
            for ref in ready:
                try:
                    node, result = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    first = str(exc).strip().splitlines()
                    raise BackendError(f"a Ray task failed after {self.spec.max_retries} "
                                       f"retries: {type(exc).__name__}: "
                                       f"{first[-1] if first else ''}") from exc
                self.tasks_per_node[node] = self.tasks_per_node.get(node, 0) + 1
                yield result

    def cancel(self) -> None:
        """Forget the runs in flight (see the module docstring: no ``ray.cancel``); the
        ``ray.shutdown`` of an instance this backend started ends them."""
        self.pending.clear()




def _wait_deferring_signals(ray, pending: list, poll_s: float = 0.25) -> tuple[list, list]:
    """``ray.wait`` for one finished task, with SIGINT/SIGTERM handlers deferred meanwhile.

    A Python signal handler that raises inside Ray's native wait leaves it returning with an
    exception set (SystemError); so the handlers only note the signal there, and the original
    handler runs right after the wait, in plain Python (``processes.Interrupted`` then stops the
    run as it does with the local pool).
    """
    if threading.current_thread() is not threading.main_thread():
        return ray.wait(pending, num_returns=1)
    noted: list[int] = []
    while True:
        old = {s: signal.signal(s, lambda signum, _frame: noted.append(signum))
               for s in RUN_STOP_SIGNALS}
        try:
            ready, rest = ray.wait(pending, num_returns=1, timeout=poll_s)
        finally:
            for s, handler in old.items():
                signal.signal(s, handler)
        if noted:
            handler = old[noted[0]]
            if callable(handler):
                handler(noted[0], None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(noted[0])
        if ready:
            return ready, rest


def check_reachable(address: str, timeout: float = 5.0, what: str = "--address") -> None:
    """Raise :class:`BackendUnavailableError` unless ``host:port`` accepts a TCP connection (Ray
    itself retries an unreachable address for minutes); ``what`` names where it came from."""
    if address == "auto" or "://" in address:
        return
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise BackendUnavailableError(f"{what} {address!r}: expected HOST:PORT (e.g. "
                                 "10.0.0.5:6379, what 'ray start --head' prints) or 'auto'")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            pass
    except OSError as exc:
        raise BackendUnavailableError(f"{what} {address}: no Ray cluster reachable there "
                                 f"({exc.strerror or exc}); start one with 'ray start --head'"
                                 ) from None


def _import_ray():
    try:
        import ray
    except ImportError as exc:
        raise BackendUnavailableError(f"--backend ray: ray is not installed ({exc}); "
                                 "pip install -r requirements.txt") from None
    return ray


@contextmanager
def _ray_backend(spec: BackendSpec, initializer, initargs) -> Iterator[Backend]:
    import logging

    ray = _import_ray()
    started = shared = False
    tmp = None
    if spec.address:
        check_reachable(spec.address)
        try:
            ray.init(address=spec.address, logging_level=logging.ERROR, log_to_driver=False)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise BackendUnavailableError(
                f"--address {spec.address}: cannot join the Ray cluster: "
                f"{str(exc).strip().splitlines()[0]} (does this machine have the cluster's "
                "auth token? RAY_AUTH_TOKEN, see docs/CLUSTER.md)") from None
        started = shared = True
    elif ray.is_initialized():
        shared = True
    else:
        tmp = tempfile.mkdtemp(prefix="delay_rl_ray_")  # Ray's sockets and logs, removed after
        ray.init(num_cpus=spec.workers, object_store_memory=RAY_OBJECT_STORE_BYTES,
                 include_dashboard=False, _temp_dir=tmp, logging_level=logging.ERROR,
                 log_to_driver=False, _system_config=RAY_SLOW_START_CONFIG)
        started = True
    backend = _RayBackend(ray, spec, initializer, initargs, shared)
    try:
        yield backend
    except BaseException:
        backend.cancel()
        raise
    finally:
        if started:
            ray.shutdown()
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)


@contextmanager
def open_backend(spec: BackendSpec, initializer: Callable | None = None,
                 initargs: tuple = ()) -> Iterator[Backend]:
    """A :class:`Backend` for ``spec``; cleans up (pool joined / Ray shut down) on exit."""
    if spec.name not in BACKENDS:
        raise BackendUnavailableError(f"--backend must be one of {', '.join(BACKENDS)}, "
                                 f"got {spec.name!r}")
    if spec.workers < 0 or (spec.name == "local" and spec.workers < 1):
        raise BackendUnavailableError(f"--workers must be >= 1, got {spec.workers}")
    if spec.name == "ray":
        with _ray_backend(spec, initializer, initargs) as backend:
            yield backend
        return
    if spec.address:
        raise BackendUnavailableError("--address needs --backend ray")
    pool = mp.get_context("spawn").Pool(spec.workers, initializer=initializer,
                                        initargs=initargs)
    ok = False
    try:
        yield _LocalBackend(pool, spec.workers)
        ok = True
    finally:
        if ok:
            pool.close()
        else:
            pool.terminate()
        pool.join()


def cpu_count() -> int:
    """All cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1
