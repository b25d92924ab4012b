"""Runs on Ray (issue 13): same CSV as the local pool, retries, resume, errors.

One local Ray instance with 2 CPUs (small object store, no dashboard, logs in a temporary
folder) serves the in-process tests and is shut down at the end of the module, also on failure.
The runs are tiny W-maze runs (their performance differs per seed, so an equal CSV means equal
results) and a few arm episodes (the machinery only), and ``delay-rl train`` runs. Skipped,
with the reason, when ray is not importable, except on CI (the environment variable ``CI`` set,
not empty, ``0`` or ``false``): ray is a pinned requirement, so a CI without it is a broken
install and the module fails to import instead.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

ON_CI = os.environ.get("CI", "").strip().lower() not in ("", "0", "false")
try:
    import ray
except ImportError as exc:
    if ON_CI:
        raise ImportError(f"ray is a pinned requirement but cannot be imported on CI ({exc}): "
                          "a broken install (pip install -r requirements.txt)") from exc
    pytest.skip(f"ray is not installed ({exc}; pip install -r requirements.txt)",
                allow_module_level=True)

from delay_rl_ros.experiments.backends import RAY_SLOW_START_CONFIG, BackendSpec  # noqa: E402
from delay_rl_ros.experiments.report import run_records  # noqa: E402
from delay_rl_ros.experiments.runner import run_experiment  # noqa: E402
from delay_rl_ros.experiments.specs import build_config  # noqa: E402

CLI = [sys.executable, "-m", "delay_rl_ros.cli.main"]
WMAZE = {"methods": ["dSARSA(0.8)", "Q(0.8)"], "alphas": [0.2, 1.0], "runs": 2,
         "steps": 20_000, "eval_every": 10_000}


@pytest.fixture(scope="module")
def local_ray():
    tmp = tempfile.mkdtemp(prefix="test_ray_")
    ray.init(num_cpus=2, object_store_memory=80 * 1024**2, include_dashboard=False,
             _temp_dir=tmp, log_to_driver=False, logging_level="ERROR",
             _system_config=RAY_SLOW_START_CONFIG)
    try:
        yield ray
    finally:
        ray.shutdown()
        shutil.rmtree(tmp, ignore_errors=True)


def wmaze_cfg(out: Path, figure: str = "3", **over):
    return build_config("wmaze", figure, out=out, workers=2, **(WMAZE | over))


def run_local(out: Path, figure: str = "3", **over) -> bytes:
    outcome = run_experiment(wmaze_cfg(out, figure, **over), progress=False)
    assert outcome.complete
    return outcome.csv_path.read_bytes()


def test_ray_csv_equals_the_local_pools_for_any_worker_count(local_ray, tmp_path):
    reference = run_local(tmp_path / "local")
    assert len(set(reference.splitlines()[1:])) == 8  # 8 runs, each with its own result
    for workers in (1, 2):
        cfg = wmaze_cfg(tmp_path / f"ray{workers}")
        outcome = run_experiment(cfg, progress=False, backend=BackendSpec("ray", workers))
        assert outcome.complete and len(outcome.results) == 8
        assert outcome.csv_path.read_bytes() == reference, f"ray, {workers} worker(s)"
    arm = {"runs": 2, "episodes": 4, "workers": 2}
    local = run_experiment(build_config("arm", "7", out=tmp_path / "arm_l", **arm),
                           progress=False)
    remote = run_experiment(build_config("arm", "7", out=tmp_path / "arm_r", **arm),
                            progress=False, backend=BackendSpec("ray", 2))
    assert remote.csv_path.read_bytes() == local.csv_path.read_bytes()


def _running_task_pids() -> list[int]:
    """This process's Ray workers that are executing a run (process title ray::_ray_call)."""
    out = []
    for child in psutil.Process().children(recursive=True):
        try:
            if child.cmdline()[:1] == ["ray::_ray_call"]:
                out.append(child.pid)
        except psutil.Error:
            pass
    return out


def test_a_killed_worker_is_retried_with_the_same_result(local_ray, tmp_path):
    # runs of ~1 s each: long enough for the killer (polling every 50 ms) to find one running
    # also on an idle machine, where 2·10⁵ steps took ~0.1 s and finished unseen
    over = {"methods": ["dSARSA(0.8)"], "alphas": [0.2], "runs": 3, "steps": 2_000_000}
    reference = run_local(tmp_path / "local", **over)
    killed: list[int] = []
    stop = threading.Event()

    def killer() -> None:  # SIGKILL the first Ray worker seen running a run
        while not stop.is_set() and not killed:
            pids = _running_task_pids()
            if pids:
                os.kill(pids[0], signal.SIGKILL)
                killed.append(pids[0])
            time.sleep(0.05)

    thread = threading.Thread(target=killer, daemon=True)
    thread.start()
    try:
        outcome = run_experiment(wmaze_cfg(tmp_path / "ray", **over), progress=False,
                                 backend=BackendSpec("ray", 2))
    finally:
        stop.set()
        thread.join(5)
    assert killed, "no Ray worker was seen running a task"
    assert outcome.complete and len(outcome.results) == 3
    assert outcome.csv_path.read_bytes() == reference


class _InterruptAfter:
    """SIGTERM to this process 50 ms after the n-th result: it arrives while the runner waits
    for the next one (on Ray: inside its native wait).

    Used as a context manager around the run: on leaving, a timer that has not fired yet is
    cancelled, and a signal that comes after the run ended lands in a handler of this test's
    instead of ending pytest (then ``late`` says so, and the test fails with that message).
    """

    def __init__(self, n: int) -> None:
        self.n, self.seen, self.late, self.timer = n, [], [], None

    def __call__(self, job, res) -> None:
        self.seen.append(job.index)
        if len(self.seen) == self.n:
            self.timer = threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGTERM))
            self.timer.start()

    def __enter__(self):
        self._old = signal.signal(signal.SIGTERM, lambda *_: self.late.append(True))
        return self

    def __exit__(self, *exc) -> None:
        if self.timer is not None:
            self.timer.cancel()
            self.timer.join()
        signal.signal(signal.SIGTERM, self._old)


@pytest.mark.parametrize("backend", ["local", "ray"])
def test_resume_keeps_finished_runs_and_runs_only_the_rest(local_ray, tmp_path, backend,
                                                           monkeypatch):
    over = {"runs": 3, "steps": 200_000}  # 2 methods, Fig. 4's one α per method: 6 runs
    # an interrupt must never ray.cancel: racing a task that finishes, it aborts this process
    # inside Ray (RAY_CHECK "Tried to complete task that was not pending"; ~1 run in 8 here)
    cancels = []
    monkeypatch.setattr(local_ray, "cancel", lambda *a, **k: cancels.append(a))
    reference = run_local(tmp_path / "ref", "4", **over)
    spec = BackendSpec(backend, 2)
    cfg = wmaze_cfg(tmp_path / "out", "4", **over)
    with _InterruptAfter(2) as interrupt:
        first = run_experiment(cfg, progress=False, backend=spec, on_result=interrupt)
    assert not interrupt.late, "every run had finished before the SIGTERM came"
    assert not first.complete and first.signum == signal.SIGTERM
    assert cancels == []
    kept = len(first.results)
    assert 2 <= kept < 6 and first.csv_path.read_bytes().count(b"\n") == 1 + 20 * kept
    # a kill while a run's rows were being written leaves a cut-short last run: dropped
    missing = next(j for j in first.jobs if j.index not in first.results)
    head = f"{missing.method},{missing.lam!r},{missing.alpha!r},{missing.delay},{missing.run}"
    with open(first.csv_path, "a") as f:
        f.write(f"{head},10000,640,0\n{head},200")
    second = run_experiment(cfg, progress=False, backend=spec, resume=True)
    assert second.complete
    assert len(second.resumed) == kept and len(second.results) == 6
    # the JSON's run records: resumed runs were not timed now (no made-up time or steps)
    records = run_records(second)
    assert sum(bool(r.get("resumed")) for r in records) == kept
    assert all(r["elapsed_s"] is None and r["agent_steps"] is None
               for r in records if r.get("resumed"))
    assert all(r["agent_steps"] > 0 for r in records if not r.get("resumed"))
    assert second.csv_path.read_bytes() == reference
    third = run_experiment(cfg, progress=False, backend=spec, resume=True)  # nothing to do
    assert len(third.resumed) == 6 and third.csv_path.read_bytes() == reference


def test_resume_refuses_other_options(tmp_path):
    run_local(tmp_path)
    proc = subprocess.run([*CLI, "experiment", "wmaze", "--figure", "3", "--methods",
                           "dSARSA(0.8)", "Q(0.8)", "--alphas", "0.2", "1.0", "--runs", "2",
                           "--steps", "20000", "--seed", "7", "--out", str(tmp_path),
                           "--resume"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "--resume" in proc.stderr and "seed" in proc.stderr


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("args, needle", [
    (["--backend", "ray", "--address", f"127.0.0.1:{_free_port()}"], "no Ray cluster reachable"),
    (["--backend", "ray", "--address", "nonsense"], "HOST:PORT"),
    (["--address", "127.0.0.1:6379"], "--address needs --backend ray"),
])
def test_bad_addresses_give_one_line_errors(tmp_path, args, needle):
    proc = subprocess.run([*CLI, "experiment", "arm", "--figure", "7", "--quick",
                           "--out", str(tmp_path), *args],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and needle in proc.stderr, proc.stderr


@pytest.mark.slow  # suite time; the other Ray tests run on a local Ray instance in CI
def test_cli_joins_a_cluster_started_with_ray_start(tmp_path):
    """``ray start --head`` (by PID, stopped afterwards), then ``--address``: same CSV."""
    port = _free_port()
    temp = tempfile.mkdtemp(prefix="test_ray_head_")
    # a token of our own: not ~/.ray/auth_token, which other Ray users of this machine share
    env = os.environ | {"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(16)} | {
        f"RAY_{k}": str(v) for k, v in RAY_SLOW_START_CONFIG.items()}
    head = subprocess.Popen([str(Path(sys.executable).with_name("ray")), "start", "--head",
                             "--block", f"--port={port}", "--num-cpus=2",
                             "--include-dashboard=false", f"--temp-dir={temp}",
                             "--object-store-memory=80000000"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                time.sleep(0.5)
        args = ["wmaze", "--figure", "3", "--methods", "dSARSA(0.8)", "Q(0.8)", "--alphas",
                "0.2", "1.0", "--runs", "2", "--steps", "20000"]
        local = subprocess.run([*CLI, "experiment", *args, "--out", str(tmp_path / "l")],
                               capture_output=True, text=True, timeout=300)
        assert local.returncode == 0, local.stderr
        proc = subprocess.run([*CLI, "experiment", *args, "--out", str(tmp_path / "r"),
                               "--backend", "ray", "--address", f"127.0.0.1:{port}"],
                              capture_output=True, text=True, timeout=300, env=env)
        assert proc.returncode == 0, proc.stderr
        assert (tmp_path / "r/fig3.csv").read_bytes() == (tmp_path / "l/fig3.csv").read_bytes()
    finally:
        family = [head, *psutil.Process(head.pid).children(recursive=True)] \
            if psutil.pid_exists(head.pid) else [head]
        head.send_signal(signal.SIGTERM)
        try:
            head.wait(60)
        except subprocess.TimeoutExpired:
            head.kill()
            head.wait(10)
        for proc in family[1:]:  # the head's own processes, by PID
            try:
                proc.wait(20)
            except psutil.TimeoutExpired:
                proc.kill()
            except psutil.NoSuchProcess:
                pass
        shutil.rmtree(temp, ignore_errors=True)


def test_sweep_csv_is_the_same_on_ray(local_ray, tmp_path):
    from delay_rl_ros.cli.main import main

    tiny = ["sweep", "wmaze", "--grid", "alpha=0.2,1.0", "lambda=0,0.8", "--methods", "dSARSA",
            "Q", "--runs", "2", "--steps", "20000", "--workers", "2"]
    assert main([*tiny, "--out", str(tmp_path / "local")]) == 0
    assert main([*tiny, "--out", str(tmp_path / "ray"), "--backend", "ray"]) == 0
    local = (tmp_path / "local/sweep.csv").read_bytes()
    assert local.count(b"\n") == 1 + 16
    assert (tmp_path / "ray/sweep.csv").read_bytes() == local
    assert (tmp_path / "ray/sweep.png").is_file()
    # where the runs ran, each counted once: the pool, or this (one-node) Ray instance's node
    per_node = {name: json.loads((tmp_path / name / "sweep.json").read_text())["timing"][
        "tasks_per_node"] for name in ("local", "ray")}
    assert per_node == {"local": {"local": 16}, "ray": {ray.util.get_node_ip_address(): 16}}


# ---------------------------------------------------------------------- delay-rl train on Ray
def _train_spec(episodes: int, seed: int = 3, eval_episodes: int = 10, jitter: float = 0.005):
    from delay_rl_ros.core.live.learner_parameters import load_learner_parameters
    from delay_rl_ros.experiments.delays import constant_delay
    from delay_rl_ros.experiments.train import TrainSpec

    params = load_learner_parameters("config/learner_node.yaml", {"table_size": 2**14})[0]
    return TrainSpec(params, constant_delay(0.037, jitter), episodes, seed=seed,
                     eval_episodes=eval_episodes)


def _comparable(state: dict) -> dict:
    """A checkpoint without its weights and the run's timings (train_seconds, steps/s)."""
    run = {k: v for k, v in state["trained_offline"]["run"].items()
           if k not in ("train_seconds", "steps_per_second")}
    return {k: v for k, v in state.items() if k not in ("weights", "trained_offline")} | {
        "run": run}


def test_train_keeps_the_same_best_on_ray_as_on_the_local_pool(local_ray, tmp_path):
    from delay_rl_ros.core.live.checkpoint import load_checkpoint
    from delay_rl_ros.experiments.train import train

    # 3 runs of 12 chunks: long enough that one run's greedy return stands out (run 2 here;
    # shorter runs all return -60 greedy and only the tie rule picks, see test_train.py)
    spec = _train_spec(3000, seed=0, eval_episodes=5, jitter=0.0)
    outcomes, states = {}, {}
    for name, backend in (("local", BackendSpec("local", 2)), ("ray", BackendSpec("ray", 2))):
        out = tmp_path / f"{name}.ckpt"
        outcomes[name] = train(spec, runs=3, out=out, progress_bar=False, backend=backend)
        states[name] = load_checkpoint(out)
    local, remote = outcomes["local"], outcomes["ray"]
    assert [r.run for r in local.results] == [0, 1, 2] and not local.interrupted
    best = max(local.results, key=lambda r: (r.eval_mean, -r.run))
    assert sum(r.eval_mean == best.eval_mean for r in local.results) == 1, \
        [r.eval_mean for r in local.results]  # a real choice, not a tie
    assert local.best is best and states["local"]["trained_offline"]["run"]["run"] == best.run
    assert not remote.interrupted and remote.best.run == best.run
    assert local.tasks_per_node == {"local": 3}
    assert remote.tasks_per_node == {ray.util.get_node_ip_address(): 3}
    assert remote.best.seed == best.seed
    assert [(r.run, r.seed, r.episodes, r.final_mean, r.eval_mean) for r in remote.results] \
        == [(r.run, r.seed, r.episodes, r.final_mean, r.eval_mean) for r in local.results]
    for a, b in zip(remote.results, local.results, strict=True):
        np.testing.assert_array_equal(a.returns, b.returns)
        np.testing.assert_array_equal(a.eval_returns, b.eval_returns)
    np.testing.assert_array_equal(states["ray"]["weights"], states["local"]["weights"])
    assert _comparable(states["ray"]) == _comparable(states["local"])
    assert np.any(states["ray"]["weights"] != 0)


def test_train_on_ray_stopped_by_sigterm_keeps_the_finished_runs(local_ray, tmp_path,
                                                                  monkeypatch):
    import types

    from delay_rl_ros.core.live.checkpoint import load_checkpoint
    from delay_rl_ros.experiments import train as train_mod

    cancels = []
    monkeypatch.setattr(local_ray, "cancel", lambda *a, **k: cancels.append(a))
    keep = train_mod._Kept.__call__
    out = tmp_path / "best.ckpt"
    with _InterruptAfter(1) as interrupt:
        def kept(self, result, state):
            keep(self, result, state)
            interrupt(types.SimpleNamespace(index=result.run), None)

        monkeypatch.setattr(train_mod._Kept, "__call__", kept)
        outcome = train_mod.train(_train_spec(2000), runs=3, out=out, progress_bar=False,
                                  backend=BackendSpec("ray", 2))
    assert not interrupt.late, "every run had finished before the SIGTERM came"
    assert outcome.interrupted and outcome.signum == signal.SIGTERM and cancels == []
    assert 1 <= len(outcome.results) < 3
    assert all(r.episodes == 2000 and not r.interrupted for r in outcome.results)
    assert load_checkpoint(out)["trained_offline"]["run"]["run"] == outcome.best.run


def test_ray_address_in_the_environment_is_checked_like_address(tmp_path, monkeypatch):
    """``RAY_ADDRESS`` (what Ray's job tools set) stands for --address with --backend ray; the
    local pool ignores it."""
    import argparse

    from delay_rl_ros.cli.experiment import backend_spec
    from delay_rl_ros.experiments.backends import BackendUnavailableError

    address = f"127.0.0.1:{_free_port()}"
    proc = subprocess.run([*CLI, "train", "arm", "--delay", "0.037", "--episodes", "10",
                           "--runs", "2", "--table-size", str(2**14), "--out",
                           str(tmp_path / "x.ckpt"), "--backend", "ray"], capture_output=True,
                          text=True, timeout=60, env=os.environ | {"RAY_ADDRESS": address})
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr[-2000:]
    assert f"RAY_ADDRESS {address}: no Ray cluster reachable" in proc.stderr, proc.stderr
    monkeypatch.setenv("RAY_ADDRESS", address)
    with pytest.raises(BackendUnavailableError, match="RAY_ADDRESS"):
        backend_spec(argparse.Namespace(backend="ray", address=None, workers=None), 2)
    local = argparse.Namespace(backend="local", address=None, workers=2)
    assert backend_spec(local, 2) == BackendSpec("local", 2, None)


@pytest.mark.parametrize("args, needle", [
    (["--backend", "ray", "--address", f"127.0.0.1:{_free_port()}"], "no Ray cluster reachable"),
    (["--backend", "ray", "--address", "nonsense"], "HOST:PORT"),
    (["--address", "127.0.0.1:6379"], "--address needs --backend ray"),
])
def test_train_bad_addresses_give_one_line_errors(tmp_path, args, needle):
    out = tmp_path / "x.ckpt"
    proc = subprocess.run([*CLI, "train", "arm", "--delay", "0.037", "--episodes", "10",
                           "--runs", "2", "--table-size", str(2**14), "--out", str(out),
                           *args], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and needle in proc.stderr, proc.stderr
    assert proc.stderr.startswith("delay-rl train: error:") and not out.exists()


def test_a_missing_ray_fails_on_ci_and_skips_elsewhere(tmp_path):
    """An unimportable ``ray`` (a package of that name that raises ImportError, first on the
    path): collecting this module is an error with CI set, a skip without."""
    fake = tmp_path / "fake" / "ray"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("raise ImportError('no ray here (test)')\n")
    repo = Path(__file__).resolve().parents[1]
    base = os.environ | {"PYTHONPATH": os.pathsep.join([str(fake.parent), str(repo)])}
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--collect-only",
           str(Path(__file__).resolve())]
    on_ci = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=repo,
                           env=base | {"CI": "true"})
    assert on_ci.returncode != 0 and "broken install" in on_ci.stdout, on_ci.stdout[-2000:]
    off_ci = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=repo,
                            env={k: v for k, v in base.items() if k != "CI"})
    # a module-level skip: "no tests collected" (exit 5) with the skip reported
    assert off_ci.returncode in (0, 5) and "SKIPPED" in off_ci.stdout \
        and "ray is not installed" in off_ci.stdout, off_ci.stdout[-2000:]
