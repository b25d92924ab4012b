"""A Ray cluster on two hosts (issue 29 item 6): head and worker in two network namespaces.

``delay-rl sweep`` runs across them with the worker's host lost mid-sweep: the sweep finishes on
the head, the lost run is run again, every run is in the CSV once and counted once, and the CSV
is byte-identical with the local pool's. The slow test (run by hand or by ``delay-rl bench
ray_cluster``, which also measures the overhead) runs a sweep and ``train arm --runs 4`` on both
nodes untouched. Skipped, with the reason, where network namespaces cannot be made (not root,
no ``ip``) or the Ray nodes do not start.
"""

from __future__ import annotations

import json
import time

import psutil
import pytest
from netns_skip import skip_without_netns

pytest.importorskip("ray", reason="ray is not installed (pip install -r requirements.txt)")

from delay_rl_ros.bench.robustness.ray_cluster import (  # noqa: E402
    RayOnTwoHosts,
    RayUnavailableError,
    compare_train,
    json_report,
    on_cluster,
    train_args,
)
from delay_rl_ros.cli.main import main  # noqa: E402
from delay_rl_ros.netns import namespaces_left  # noqa: E402

# 8 runs of ~0.7 s: host b's worker starts ~2 s after the head's (its lease is spilled over), so b
# gets a run before the head has done them all, and the sweep is still over in ~20 s
SWEEP = ["sweep", "wmaze", "--grid", "alpha=0.2,1.0", "--methods", "dSARSA(0.8)", "Q(0.8)",
         "--runs", "2", "--steps", "500000"]
RUNS = 8


def running(pids: list[int], wait_s: float = 5.0) -> list[int]:
    """Those of ``pids`` still running after up to ``wait_s`` (a SIGKILLed process may take a
    moment to go; a zombie waiting for its parent to reap it no longer runs)."""
    deadline = time.monotonic() + wait_s
    while True:
        alive = []
        for pid in pids:
            try:
                if psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
                    alive.append(pid)
            except psutil.NoSuchProcess:
                pass
        if not alive or time.monotonic() > deadline:
            return alive
        time.sleep(0.1)


@pytest.fixture(scope="module")
def cluster():
    with skip_without_netns():
        try:
            two = RayOnTwoHosts()
        except RayUnavailableError as exc:
            pytest.skip(f"the Ray nodes did not start: {exc}")
    names = list(two.hosts.ns.values())
    started = [p.pid for p in two.nodes.values()]
    try:
        yield two
    finally:
        two.close()
        assert not namespaces_left(names), "namespaces left behind"
        assert not running(started), "ray start left running"


def test_a_start_that_fails_after_the_head_is_up_leaves_nothing_behind(monkeypatch):
    """The head's ``ray start`` dies abruptly (SIGKILL: no clean stop of its GCS, raylet and
    agents) and the start fails: every process that was in the namespaces is gone afterwards,
    and so are the namespaces."""
    seen: dict = {}
    close = RayOnTwoHosts.close

    def spy(self, *args, **kwargs):
        seen["ns"] = list(self.hosts.ns.values())
        seen["pids"] = self.hosts.pids("a") + self.hosts.pids("b")
        close(self, *args, **kwargs)

    def failing_worker(self):
        self.nodes["a"].kill()
        self.nodes["a"].wait(10)
        raise RayUnavailableError("the worker node did not start (test)")

    monkeypatch.setattr(RayOnTwoHosts, "close", spy)
    monkeypatch.setattr(RayOnTwoHosts, "start_worker", failing_worker)
    with skip_without_netns(), pytest.raises(RayUnavailableError, match="did not start"):
        RayOnTwoHosts()
    assert seen["pids"], "nothing outlived the head's ray start"  # (its agents do)
    assert not running(seen["pids"])
    assert not namespaces_left(seen["ns"])


def test_a_sweep_finishes_on_the_head_when_the_worker_host_dies(cluster, tmp_path):
    assert main([*SWEEP, "--workers", "2", "--out", str(tmp_path / "local")]) == 0
    cluster.start_worker()  # (again, if another test killed it)
    run = on_cluster(cluster, [*SWEEP, "--out", str(tmp_path / "cluster")], kill=True)
    assert run["worker_killed_mid_task"], "host b never executed a task"
    assert not cluster.hosts.pids("b")  # the worker's host is gone
    csv = (tmp_path / "cluster/sweep.csv").read_bytes()
    assert csv == (tmp_path / "local/sweep.csv").read_bytes()
    rows = csv.splitlines()[1:]
    # each run once: (method, lambda, alpha, delay, jitter, run) are the first six columns
    assert len(rows) == RUNS and len({tuple(r.split(b",")[:6]) for r in rows}) == RUNS
    per_node = json.loads((tmp_path / "cluster/sweep.json").read_text())["timing"][
        "tasks_per_node"]
    head, worker = cluster.hosts.addr["a"], cluster.hosts.addr["b"]
    assert set(per_node) <= {head, worker} and per_node[head] >= 1, per_node
    assert sum(per_node.values()) == RUNS, per_node  # the re-run counted once


@pytest.mark.slow  # ~1 min more on 2 loaded cores; delay-rl bench ray_cluster runs it too
def test_a_sweep_and_train_use_both_hosts_and_equal_the_local_pool(cluster, tmp_path):
    cluster.start_worker()
    head, worker = cluster.hosts.addr["a"], cluster.hosts.addr["b"]
    assert main([*SWEEP, "--workers", "2", "--out", str(tmp_path / "local")]) == 0
    on_cluster(cluster, [*SWEEP, "--out", str(tmp_path / "cluster")])
    assert (tmp_path / "cluster/sweep.csv").read_bytes() == \
        (tmp_path / "local/sweep.csv").read_bytes()
    per_node = json.loads((tmp_path / "cluster/sweep.json").read_text())["timing"][
        "tasks_per_node"]
    assert set(per_node) == {head, worker} and sum(per_node.values()) == RUNS, per_node
    local_ckpt, cluster_ckpt = tmp_path / "local.ckpt", tmp_path / "cluster.ckpt"
    assert main([*train_args(local_ckpt, 300), "--workers", "2"]) == 0
    # joined through RAY_ADDRESS (what Ray's job tools set) instead of --address
    report = json_report(on_cluster(cluster, train_args(cluster_ckpt, 300),
                                    via_environment=True)["stdout"])
    assert set(report["tasks_per_node"]) == {head, worker}, report["tasks_per_node"]
    assert sum(report["tasks_per_node"].values()) == 4
    assert compare_train(local_ckpt, cluster_ckpt)
