"""A Ray cluster on two hosts (issue 29 item 6): the head on one, a worker on the other.

The hosts are two network namespaces joined by a veth pair (``delay_rl_ros.netns``). The head
(``ray start --head --block``) runs on host a, a worker node (``ray start --address``) on host
b, each with its own CPUs, temporary folder and this session's auth token; the driver (``delay-rl
sweep`` / ``train`` with ``--address``) runs on host a, as docs/CLUSTER.md tells a user to run it
on the head. The nodes get this process's environment with ``PYTHONPATH`` at this checkout, so
their workers import the same code. The head declares a node lost after 3 missed health checks
1 s apart (Ray's defaults: 5 missed, 3 s apart).

:class:`RayOnTwoHosts` makes the namespaces, starts and stops the nodes; ``close`` stops them by
PID, SIGKILLs whatever is left in the namespaces and deletes them (also when the start failed).
:meth:`RayOnTwoHosts.kill_worker` SIGKILLs every process of host b: a lost machine.

``delay-rl bench ray_cluster``: a wmaze sweep and a ``train arm --runs 4`` on the cluster and on
the local pool (same results, tasks on both nodes), the wall times interleaved, and the worker
killed mid-sweep (the sweep finishes on the head, every run once, the same CSV).
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil

from delay_rl_ros.bench.stats import load_average
from delay_rl_ros.netns import NetnsUnavailableError, TwoHosts
from delay_rl_ros.processes import spawn

REPO = Path(__file__).resolve().parents[3]
PORT = 6379  # each host has its own port space: no clash with another Ray on this machine
CLI = [sys.executable, "-m", "delay_rl_ros.cli.main"]
FAST_NODE_DEATH = {"health_check_period_ms": 1000, "health_check_timeout_ms": 1000,
                   "health_check_failure_threshold": 3, "health_check_initial_delay_ms": 1000}
SLOW_START = {"agent_register_timeout_ms": 180_000, "worker_register_timeout_seconds": 180}


class RayUnavailableError(RuntimeError):
    """The Ray cluster could not be started (ray missing, a node did not come up)."""


def ray_executable() -> str:
    """``ray`` of this Python environment (the venv's bin), not whichever is first on PATH."""
    path = Path(sys.executable).with_name("ray")
    if not path.is_file():
        raise RayUnavailableError(f"no 'ray' beside {sys.executable} (pip install -r "
                                  "requirements.txt)")
    return str(path)


class RayOnTwoHosts:
    """Ray head on host a (``head_cpus``), one worker node on host b (``worker_cpus``)."""

    def __init__(self, head_cpus: int = 1, worker_cpus: int = 1,
                 start_timeout: float = 180.0) -> None:
        ray = ray_executable()
        self.hosts = TwoHosts()  # NetnsUnavailableError: nothing made
        self.address = f"{self.hosts.addr['a']}:{PORT}"
        self.env = os.environ | {
            "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(16),
            "PYTHONPATH": os.pathsep.join([str(REPO), *filter(None, [
                os.environ.get("PYTHONPATH")])]),
            "RAY_USAGE_STATS_ENABLED": "0"} | {
            f"RAY_{k}": str(v) for k, v in (FAST_NODE_DEATH | SLOW_START).items()}
        self.env.pop("RAY_ADDRESS", None)
        self.temp = Path(tempfile.mkdtemp(prefix="delay_rl_ray2_"))
        self.nodes: dict[str, subprocess.Popen] = {}
        self.stop_waiting = threading.Event()
        self.worker_cpus = worker_cpus
        self.start_timeout = start_timeout
        try:
            self._start("a", [ray, "start", "--head", f"--port={PORT}",
                              f"--node-ip-address={self.hosts.addr['a']}",
                              f"--num-cpus={head_cpus}", "--include-dashboard=false"])
            self._wait_nodes(1)
            self.start_worker()
        except BaseException:
            self.close(grace_s=2.0)  # a node that did not come up needs no clean stop
            raise

    def _start(self, side: str, cmd: list[str]) -> None:
        log = open(self.temp / f"ray_{side}.log", "ab")  # noqa: SIM115 - the child keeps its copy
        try:
            self.nodes[side] = spawn(
                [*self.hosts.exec_prefix(side), *cmd, "--block", "--disable-usage-stats",
                 f"--temp-dir={self.temp / side}", "--object-store-memory=80000000"],
                env=self.env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        finally:
            log.close()

    def start_worker(self) -> None:
        """(Re)start host b's worker node and wait until the head counts it."""
        if "b" in self.nodes and self.nodes["b"].poll() is None:
            return
        self._start("b", [ray_executable(), "start", f"--address={self.address}",
                          f"--node-ip-address={self.hosts.addr['b']}",
                          f"--num-cpus={self.worker_cpus}"])
        self._wait_nodes(2)

    def _wait_nodes(self, n: int) -> None:
        """Until ``ray status`` on host a lists ``n`` alive nodes."""
        deadline = time.monotonic() + self.start_timeout
        text = ""
        while time.monotonic() < deadline:
            for side, proc in self.nodes.items():
                if proc.poll() is not None:
                    raise RayUnavailableError(f"ray start on host {side} exited "
                                              f"{proc.returncode}: {self.log_tail(side)}")
            try:
                proc = subprocess.run([*self.hosts.exec_prefix("a"), ray_executable(),
                                       "status", f"--address={self.address}"],
                                      capture_output=True, text=True, env=self.env,
                                      timeout=max(1.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                continue  # the head's GCS not up yet: ray status waits for it
            text = proc.stdout
            active = text.split("Active:", 1)[-1].split("Pending:", 1)[0]
            if proc.returncode == 0 and active.count("node_") >= n:
                return
            time.sleep(1.0)
        raise RayUnavailableError(f"{n} Ray node(s) not up within {self.start_timeout:.0f} s: "
                                  f"{text.strip()[-500:]} {self.log_tail('a')}")

    def log_tail(self, side: str, chars: int = 800) -> str:
        path = self.temp / f"ray_{side}.log"
        return path.read_text(errors="replace")[-chars:] if path.is_file() else ""

    def driver(self, args: list[str], via_environment: bool = False) -> subprocess.Popen:
        """``delay-rl ARGS --backend ray --address HEAD`` started on host a (the head), or
        with ``RAY_ADDRESS=HEAD`` in its environment instead of ``--address``."""
        where = [] if via_environment else ["--address", self.address]
        env = self.env | ({"RAY_ADDRESS": self.address} if via_environment else {})
        return subprocess.Popen([*self.hosts.exec_prefix("a"), *CLI, *args, "--backend", "ray",
                                 *where], env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)

    def task_pids(self, side: str) -> list[int]:
        """Host ``side``'s Ray workers that are executing a task (title ``ray::_ray_call``)."""
        out = []
        for pid in self.hosts.pids(side):
            try:
                if psutil.Process(pid).cmdline()[:1] == ["ray::_ray_call"]:
                    out.append(pid)
            except psutil.Error:
                pass
        return out

    def kill_worker_mid_task(self, timeout: float = 120.0, poll_s: float = 0.05) -> bool:
        """Wait until host b executes a task, then :meth:`kill_worker`; False if it never did
        within ``timeout`` (or the cluster's driver ended first: ``self.stop_waiting`` set)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not self.stop_waiting.is_set():
            if self.task_pids("b"):
                self.kill_worker()
                return True
            time.sleep(poll_s)
        return False

    def kill_worker(self) -> int:
        """SIGKILL every process on host b (its raylet, workers, ``ray start``): the machine is
        lost. Returns how many were killed."""
        killed = 0
        for pid in self.hosts.pids("b"):
            try:
                os.kill(pid, signal.SIGKILL)
                killed += 1
            except ProcessLookupError:
                pass
        proc = self.nodes.pop("b", None)
        if proc is not None:
            proc.wait(10)
        return killed

    def close(self, grace_s: float = 30.0) -> None:
        """Stop the nodes (SIGTERM to ``ray start --block``, which stops its processes; SIGKILL
        after ``grace_s``), kill whatever is left in the namespaces by PID, delete the
        namespaces and the temp folder."""
        for side in ("b", "a"):
            proc = self.nodes.pop(side, None)
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(grace_s)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(10)
        for side in ("a", "b"):
            for _ in range(3):
                pids = self.hosts.pids(side)
                if not pids:
                    break
                for pid in pids:
                    try:
                        os.kill(pid, signal.SIGKILL)
                    except ProcessLookupError:
                        pass
                time.sleep(0.5)
        self.hosts.close()
        shutil.rmtree(self.temp, ignore_errors=True)


def train_args(out: Path, episodes: int) -> list[str]:
    """``delay-rl train arm --runs 4`` with a small table: the JSON report on stdout."""
    return ["train", "arm", "--delay", "0.037", "--runs", "4", "--episodes", str(episodes),
            "--table-size", str(2**14), "--eval-episodes", "5", "--json", "--no-progress",
            "--out", str(out)]


def json_report(stdout: str) -> dict:
    """The JSON object a ``--json`` command printed among its other lines."""
    return json.JSONDecoder().raw_decode(stdout[stdout.index("{"):])[0]


def compare_train(a: Path, b: Path) -> bool:
    """Two ``train`` checkpoints hold the same weights and the same kept run (seed, returns),
    ignoring the runs' timings."""
    from delay_rl_ros.core.live.checkpoint import load_checkpoint

    def without_timing(state: dict) -> dict:
        run = {k: v for k, v in state["trained_offline"]["run"].items()
               if k not in ("train_seconds", "steps_per_second")}
        return {k: v for k, v in state.items() if k not in ("weights", "trained_offline")} | {
            "run": run}

    sa, sb = load_checkpoint(a), load_checkpoint(b)
    return bool(np.array_equal(sa["weights"], sb["weights"])) and \
        repr(without_timing(sa)) == repr(without_timing(sb))


def _timed(cmd: list[str], env: dict | None = None, timeout: float = 900.0) -> tuple[float, str]:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd[-12:])} exited {proc.returncode}: "
                           f"{proc.stderr.strip()[-1500:]}")
    return time.perf_counter() - t0, proc.stdout


def on_cluster(cluster: RayOnTwoHosts, args: list[str], kill: bool = False,
               via_environment: bool = False) -> dict:
    """``delay-rl ARGS`` driven from the head's host (:meth:`RayOnTwoHosts.driver`); with
    ``kill``, host b is lost as soon as it executes a task. Raises unless the command exits 0.
    Returns its ``process_s``, ``stdout`` and ``worker_killed_mid_task``."""
    killed: list[bool] = []
    cluster.stop_waiting.clear()
    killer = threading.Thread(target=lambda: killed.append(cluster.kill_worker_mid_task()))
    t0 = time.perf_counter()
    driver = cluster.driver(args, via_environment)
    if kill:
        killer.start()
    try:
        out, err = driver.communicate(timeout=900)
    finally:
        cluster.stop_waiting.set()
        if kill:
            killer.join(15)
        if driver.poll() is None:
            driver.kill()
            driver.wait(10)
    if driver.returncode != 0:
        raise RuntimeError(f"on the cluster: {' '.join(args[:2])} exited {driver.returncode}: "
                           f"{err.strip()[-1500:]}")
    return {"process_s": time.perf_counter() - t0, "stdout": out,
            "worker_killed_mid_task": killed == [True] if kill else None}


def _sweep_pass(where: str, cluster: RayOnTwoHosts, args: list[str], out: Path,
                kill: bool = False) -> dict:
    if where == "local":
        process_s, _ = _timed([*CLI, *args, "--workers", "2", "--out", str(out)])
        extra: dict = {}
    else:
        cluster.start_worker()
        extra = on_cluster(cluster, [*args, "--out", str(out)], kill)
        process_s = extra.pop("process_s")
        extra.pop("stdout")
    meta = json.loads((out / "sweep.json").read_text())
    rows = (out / "sweep.csv").read_bytes().splitlines()[1:]
    return {"where": where, "process_s": process_s,
            "map_s": meta["timing"]["wall_seconds"],
            "tasks_per_node": meta["timing"]["tasks_per_node"], "runs_in_csv": len(rows),
            "distinct_runs_in_csv": len({tuple(r.split(b",")[:6]) for r in rows}),
            "csv": (out / "sweep.csv").read_bytes()} | extra


def _summary(values: list[float]) -> dict:
    return {"median": float(np.median(values)), "p99": float(np.percentile(values, 99)),
            "n": len(values), "all": [round(v, 3) for v in values]}


def run(quick: bool = False) -> dict:
    """Entry point of ``delay-rl bench ray_cluster`` (see the module docstring).

    Sweep passes interleaved local pool (2 processes) / cluster (head 1 CPU + worker 1 CPU):
    the same 2 CPUs either way; each pass a fresh command (Ray's start-up included, as a user
    sees it). Then ``train arm --runs 4`` on both, then a sweep with host b killed mid-task.
    """
    pairs = 1 if quick else 3
    runs, steps = ("2", "1000000") if quick else ("4", "1000000")
    sweep = ["sweep", "wmaze", "--grid", "alpha=0.2,1.0", "--methods", "dSARSA(0.8)",
             "Q(0.8)", "--runs", runs, "--steps", steps]
    episodes = 300 if quick else 1000
    out: dict = {"load_average_1min_before": load_average(),
                 "sweep": " ".join(sweep), "train": f"train arm --runs 4 --episodes {episodes}",
                 "cluster": "head (1 CPU) and worker (1 CPU) in two network namespaces, "
                            "driver on the head's host; local: a pool of 2 processes"}
    try:
        cluster = RayOnTwoHosts()
    except (NetnsUnavailableError, RayUnavailableError) as exc:
        return out | {"skipped": str(exc)}
    work = Path(tempfile.mkdtemp(prefix="bench_ray_cluster_"))
    try:
        passes = []
        for i in range(pairs):
            for where in ("local", "cluster"):
                passes.append(_sweep_pass(where, cluster, sweep, work / f"{where}{i}"))
        reference = passes[0]["csv"]
        out["sweep_same_csv_every_pass"] = all(p["csv"] == reference for p in passes)
        for key in ("process_s", "map_s"):
            by = {w: _summary([p[key] for p in passes if p["where"] == w])
                  for w in ("local", "cluster")}
            out[f"sweep_{key}"] = by | {
                "cluster_over_local_median": by["cluster"]["median"] / by["local"]["median"]}
        out["sweep_tasks_per_node"] = [p["tasks_per_node"] for p in passes
                                       if p["where"] == "cluster"]
        local_ckpt, cluster_ckpt = work / "local.ckpt", work / "cluster.ckpt"
        local_s, _ = _timed([*CLI, *train_args(local_ckpt, episodes), "--workers", "2"])
        cluster.start_worker()
        remote = on_cluster(cluster, train_args(cluster_ckpt, episodes))
        report = json_report(remote["stdout"])
        out["train"] = {"local_process_s": local_s, "cluster_process_s": remote["process_s"],
                        "tasks_per_node": report["tasks_per_node"],
                        "same_checkpoint": compare_train(local_ckpt, cluster_ckpt)}
        killed = _sweep_pass("cluster", cluster, sweep, work / "killed", kill=True)
        out["worker_killed_mid_sweep"] = {
            k: v for k, v in killed.items() if k not in ("csv", "where")} | {
            "same_csv_as_local": killed["csv"] == reference,
            "tasks_counted": sum(killed["tasks_per_node"].values())}
        for p in passes:
            del p["csv"]
        out["sweep_passes"] = passes
    finally:
        cluster.close()
        shutil.rmtree(work, ignore_errors=True)
    out["load_average_1min_after"] = load_average()
    return out
