"""What the live Foxglove view costs the loop (issue 21): loop latency and missed observations
at 20 Hz and at 500 Hz, without the view and with ``foxglove_node`` serving a connected client.

Each rate runs ``bench.live.closed_loop_run`` (sim + learner over DDS, the echoes' measurement →
effect latency, the learner's missed observations) twice in the same run: the baseline, then the
same loop with a ``foxglove_node`` beside it and a client process that subscribes to every
channel and reads everything (a WebSocket client of the ``websockets`` package: the worst case
of a Foxglove app on the same machine, which subscribes only to what its panels show). The
client's message count shows it was served.
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import threading
import time

import psutil

from delay_rl_ros.bench.speed.live import closed_loop_run
from delay_rl_ros.bench.stats import load_average
from delay_rl_ros.graph import NodeSpec, config_dir
from delay_rl_ros.processes import interrupt_and_read, spawn

SUBPROTOCOL = "foxglove.sdk.v1"
RATES = (("at_20hz", 0.05), ("at_500hz", 0.002))


class ReadingClient:
    """Connects to ``url`` (retrying until the server is up), subscribes to every advertised
    channel and reads until stopped; counts the data messages and bytes it got."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.messages = 0
        self.bytes = 0
        self.channels = 0
        self.connections = 0
        self._done = threading.Event()

    def run(self) -> None:
        from websockets.sync.client import connect

        while not self._done.is_set():
            try:
                with connect(self.url, subprotocols=[SUBPROTOCOL], open_timeout=2) as ws:
                    self.connections += 1
                    self._serve(ws)
            except (OSError, TimeoutError, ConnectionError):
                time.sleep(0.2)  # the node is not up yet (or restarted): try again
            except Exception:  # noqa: BLE001 - websockets' closed-connection errors
                time.sleep(0.2)

    def _serve(self, ws) -> None:
        subscribed: set[int] = set()
        while not self._done.is_set():
            try:
                frame = ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            if isinstance(frame, bytes):
                self.messages += 1
                self.bytes += len(frame)
                continue
            msg = json.loads(frame)
            if msg.get("op") == "advertise":
                new = [c["id"] for c in msg["channels"] if c["id"] not in subscribed]
                subscribed.update(new)
                self.channels = len(subscribed)
                ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                    {"id": cid, "channelId": cid} for cid in new]}))

    def stop(self, *_signal) -> None:
        self._done.set()

    def counts(self) -> dict:
        return {"connections": self.connections, "channels_subscribed": self.channels,
                "messages_received": self.messages, "megabytes_received": self.bytes / 1e6}


def client_main(url: str) -> None:
    """The client process: read ``url`` until SIGINT/SIGTERM, then print its counts (JSON)."""
    client = ReadingClient(url)
    signal.signal(signal.SIGINT, client.stop)
    signal.signal(signal.SIGTERM, client.stop)
    client.run()
    print(json.dumps(client.counts()), flush=True)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _row(result: dict) -> dict:
    """The figures this suite compares, from one ``closed_loop_run``."""
    return {"loop_latency_ms": result["loop_latency_sim_measurement_to_effect"],
            "learner_missed_observations": result["learner_missed_observations"],
            "learner_received": result["learner_received"],
            "sim_ticks_skipped": result["sim_ticks_skipped"],
            "cpu_percent_of_one_core": result["cpu_percent_of_one_core"]}


def with_view(period: float, seconds: float) -> dict:
    """The loop at ``period`` with a foxglove_node and a connected, reading client."""
    port = _free_port()
    client = spawn([sys.executable, "-m", "delay_rl_ros.bench.speed.foxglove",
                    f"ws://127.0.0.1:{port}"], stdout=subprocess.PIPE, text=True)
    started = time.monotonic()
    cpu_percent = float("nan")
    try:
        result = closed_loop_run(period, seconds, extra_nodes=(NodeSpec(
            "foxglove_node", "foxglove_node", config_dir() / "foxglove_node.yaml",
            {"port": port}),))
        times = psutil.Process(client.pid).cpu_times()
        cpu_percent = 100 * (times.user + times.system) / (time.monotonic() - started)
    finally:
        out = interrupt_and_read(client)
    counts = json.loads(out.strip().splitlines()[-1]) if out.strip() else {"error": "no counts"}
    return _row(result) | {"client": counts | {"cpu_percent_of_one_core": cpu_percent}}


def run(quick: bool = False) -> dict:
    """Per rate, ``rounds`` pairs (without the view, then with it), each run with the load
    average before it: on a shared machine one pair alone can compare two different loads."""
    seconds = 15.0 if quick else 60.0
    rounds = 1 if quick else 2
    out: dict = {"targets": {"missed_at_500hz_with_client": 0},
                 "seconds_per_run": seconds, "rounds": rounds}
    for name, period in RATES:
        out[name] = {"without_view": [], "with_view_and_client": []}
        for _ in range(rounds):
            for key, measure in (("without_view", lambda p: _row(closed_loop_run(p, seconds))),
                                 ("with_view_and_client", lambda p: with_view(p, seconds))):
                load = load_average()
                out[name][key].append(measure(period) | {"load_average_before": load})
    out["load_average_after"] = load_average()
    return out

if __name__ == "__main__":
    client_main(sys.argv[1])
