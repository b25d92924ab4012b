"""Two "hosts" on one machine: Linux network namespaces joined by a veth pair.

Used where a test or benchmark needs traffic between machines without a second machine: the
DDS stack split across two hosts (``bench/robustness/two_hosts.py``) and a Ray cluster with its
head and a worker on different hosts (``bench/robustness/ray_cluster.py``). The namespaces and
their veth pair (10.200.N.1 and .2/24, loopback up in each, a multicast route on the veth) are
made by :class:`TwoHosts` and deleted by its ``close``; making them needs root or
CAP_NET_ADMIN, otherwise :class:`NetnsUnavailableError` says why (callers skip with it).
"""

from __future__ import annotations

import os
import random
import shutil
import subprocess


class NetnsUnavailableError(RuntimeError):
    """Network namespaces cannot be made here (not root, no ``ip``, no veth support)."""


def _ip(*args: str) -> str:
    proc = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)
    if proc.returncode != 0:
        raise NetnsUnavailableError(f"ip {' '.join(args)}: {proc.stderr.strip()}")
    return proc.stdout


class TwoHosts:
    """Two namespaces ``a`` and ``b`` joined by a veth pair; deleted by ``close``."""

    def __init__(self) -> None:
        if shutil.which("ip") is None:
            raise NetnsUnavailableError("the 'ip' command is not installed")
        tag = f"{os.getpid() % 10000}{random.randint(0, 99)}"
        self.ns = {"a": f"drl_a{tag}", "b": f"drl_b{tag}"}
        self.dev = {"a": f"drla{tag}", "b": f"drlb{tag}"}
        subnet = random.randint(1, 254)
        self.addr = {"a": f"10.200.{subnet}.1", "b": f"10.200.{subnet}.2"}
        self._made: list[str] = []
        try:
            for side in "ab":
                _ip("netns", "add", self.ns[side])
                self._made.append(self.ns[side])
            _ip("link", "add", self.dev["a"], "type", "veth", "peer", "name", self.dev["b"])
            for side in "ab":
                ns, dev = self.ns[side], self.dev[side]
                _ip("link", "set", dev, "netns", ns)
                _ip("-n", ns, "addr", "add", f"{self.addr[side]}/24", "dev", dev)
                _ip("-n", ns, "link", "set", "lo", "up")
                _ip("-n", ns, "link", "set", dev, "up")
                _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)
        except BaseException:
            self.close()
            raise

    def exec_prefix(self, side: str) -> list[str]:
        """The command prefix that runs a program on host ``side`` (``ip netns exec NS``)."""
        return ["ip", "netns", "exec", self.ns[side]]

    def pids(self, side: str) -> list[int]:
        """Every process running in host ``side``'s namespace (``ip netns pids``)."""
        try:
            return [int(p) for p in _ip("netns", "pids", self.ns[side]).split()]
        except NetnsUnavailableError:  # already deleted
            return []

    def link(self, up: bool) -> None:
        """Bring side a's end of the link down (a cut cable) or up again."""
        _ip("-n", self.ns["a"], "link", "set", self.dev["a"], "up" if up else "down")

    def close(self) -> None:
        for ns in self._made:  # deleting a namespace deletes its veth end and the peer
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)
        self._made.clear()


def namespaces_left(names) -> list[str]:
    """Those of ``names`` that ``ip netns list`` still shows (a teardown check)."""
    listed = {line.split()[0] for line in
              subprocess.run(["ip", "netns", "list"], capture_output=True, text=True,
                             timeout=10).stdout.splitlines() if line.strip()}
    return [n for n in names if n in listed]
