"""Optional real-time settings (issue 9): SCHED_FIFO priority, CPU affinity and mlockall for
the learner's observation thread and the sim's tick thread; a clear warning where refused."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from delay_rl_ros.nodes.common import apply_realtime, parse_cpu_list


class _Log:
    def __init__(self) -> None:
        self.warnings: list[str] = []
        self.infos: list[str] = []

    def warning(self, text: str, **_kw) -> None:
        self.warnings.append(text)

    def info(self, text: str, **_kw) -> None:
        self.infos.append(text)


class _Node:
    def __init__(self) -> None:
        self.log = _Log()

    def get_logger(self) -> _Log:
        return self.log


def test_cpu_lists_parse_like_taskset():
    assert parse_cpu_list("") == set() and parse_cpu_list("1") == {1}
    assert parse_cpu_list("0,2-3") == {0, 2, 3}
    for bad in ("x", "3-1", "-1", "1-a"):
        with pytest.raises(ValueError, match="cpu_affinity"):
            parse_cpu_list(bad)


def test_nothing_requested_changes_nothing():
    node = _Node()
    policy, cpus = os.sched_getscheduler(0), os.sched_getaffinity(0)
    assert not any(apply_realtime(node, "test").values())
    assert (os.sched_getscheduler(0), os.sched_getaffinity(0)) == (policy, cpus)
    assert node.log.warnings == [] and node.log.infos == []


def test_refused_settings_are_one_warning_each_naming_the_fix(monkeypatch):
    def refuse(*_a):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    monkeypatch.setattr(os, "sched_setaffinity", refuse)
    import ctypes

    class _Libc:
        def mlockall(self, _flags):
            ctypes.set_errno(12)
            return -1

    monkeypatch.setattr(ctypes, "CDLL", lambda *_a, **_k: _Libc())
    node = _Node()
    applied = apply_realtime(node, "tick", 50, "0", True)
    assert applied == {"thread_priority": False, "cpu_affinity": False, "lock_memory": False}
    w = node.log.warnings
    assert len(w) == 3
    assert "SCHED_FIFO" in w[0] and "CAP_SYS_NICE" in w[0] and "rtprio" in w[0]
    assert "cpu_affinity '0'" in w[1]
    assert "mlockall" in w[2] and "RLIMIT_MEMLOCK" in w[2]


def _thread_states(pid: int) -> list[tuple[int, int, set[int]]]:
    """(tid, policy, cpus) of every thread of ``pid``."""
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        tid = int(task.name)
        try:
            out.append((tid, os.sched_getscheduler(tid), os.sched_getaffinity(tid)))
        except OSError:
            pass
    return out


def _locked_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmLck:"):
            return int(line.split()[1])
    return 0


@pytest.mark.dds
@pytest.mark.parametrize("module, extra", [
    ("delay_rl_ros.nodes.sim_node", ["publish_period:=0.05"]),
    ("delay_rl_ros.nodes.learner_node", ["reset_service:=''", "table_size:=4096"]),
])
def test_a_node_applies_priority_affinity_and_locked_memory(ros, module, extra):
    """Where permitted (root / CAP_SYS_NICE here) the settings take effect in the process;
    elsewhere the node logs the warning and runs on: both are checked."""
    cpu = max(os.sched_getaffinity(0))
    params = [*extra, "thread_priority:=10", f"cpu_affinity:='{cpu}'", "lock_memory:=true"]
    proc = ros.start(module, ros_args=[a for p in params for a in ("-p", p)])
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and "real-time settings" not in proc.log() and \
            "thread_priority 10" not in proc.log():
        time.sleep(0.2)
    log = proc.log()
    assert proc.alive(), log
    threads = _thread_states(proc.proc.pid)
    fifo = [t for t in threads if t[1] == os.SCHED_FIFO]
    if "cannot use SCHED_FIFO" in log:
        assert not fifo  # refused: told, and normal scheduling
    else:
        assert "thread_priority" in log and len(fifo) == 1 and fifo[0][2] == {cpu}
    if "mlockall failed" not in log:
        assert _locked_kb(proc.proc.pid) > 10_000  # the interpreter, numpy, the node
