"""Real-time settings of a node's thread (priority, affinity, locked memory)."""

from __future__ import annotations

import os

from rclpy.node import Node

# ------------------------------------------------------------------------------- real time

_MCL_CURRENT, _MCL_FUTURE = 1, 2


def parse_cpu_list(text: str) -> set[int]:
    """taskset's list syntax: ``""`` (all: no change) → empty set, ``"0,2-3"`` → {0, 2, 3}."""
    cpus: set[int] = set()
    for part in (p.strip() for p in str(text).split(",") if p.strip()):
        low, _, high = part.partition("-")
        try:
            first, last = int(low), int(high) if high else int(low)
        except ValueError:
            raise ValueError(f"parameter 'cpu_affinity' must be a CPU list like '1' or "
                             f"'0,2-3', got {text!r}") from None
        if first < 0 or last < first:
            raise ValueError(f"parameter 'cpu_affinity': bad range {part!r} in {text!r}")
        cpus.update(range(first, last + 1))
    return cpus


def apply_realtime(node: Node, thread: str, priority: int = 0, cpus: str = "",
                   lock_memory: bool = False) -> dict[str, bool]:
    """Real-time settings for the calling thread, as ros2_control's control thread takes them,
    each optional: SCHED_FIFO ``priority`` (1-99; 0 = leave as is), CPU affinity ``cpus`` (a
    CPU list; ``""`` = leave as is) and ``mlockall`` (whole process, current and future
    pages). What the OS refuses (no CAP_SYS_NICE / rtprio limit, no such CPU, RLIMIT_MEMLOCK)
    is a warning naming the setting and the fix; the node runs on without it. Which were
    applied, by name."""
    log = node.get_logger()
    applied = {"thread_priority": False, "cpu_affinity": False, "lock_memory": False}
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            applied["thread_priority"] = True
        except (OSError, AttributeError) as exc:
            log.warning(f"thread_priority {priority}: the {thread} thread cannot use SCHED_FIFO "
                        f"({exc}); it runs with normal scheduling (grant CAP_SYS_NICE or an "
                        "rtprio limit, e.g. '@realtime - rtprio 98' in limits.conf)")
    wanted = parse_cpu_list(cpus)
    if wanted:
        try:
            os.sched_setaffinity(0, wanted)
            applied["cpu_affinity"] = True
        except (OSError, AttributeError) as exc:
            log.warning(f"cpu_affinity '{cpus}': the {thread} thread keeps CPUs "
                        f"{sorted(os.sched_getaffinity(0))} ({exc})")
    if lock_memory:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
            applied["lock_memory"] = True
        else:
            err = ctypes.get_errno()
            log.warning(f"lock_memory: mlockall failed ({os.strerror(err)}); pages may be "
                        "swapped out (raise RLIMIT_MEMLOCK, e.g. '@realtime - memlock "
                        "unlimited' in limits.conf, or grant CAP_IPC_LOCK)")
    if any(applied.values()):
        log.info(f"{thread} thread real-time settings applied: "
                 + ", ".join(k for k, v in applied.items() if v))
    return applied
