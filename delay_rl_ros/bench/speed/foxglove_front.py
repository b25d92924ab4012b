"""What the subprotocol front (``view/front.py``, issue 29 item 4) costs the live view: the latency
from ``LoopView.forward`` to a client in another process, and the CPU of the view's process,
with the client on the SDK's own loopback port (the baseline, ``foxglove.sdk.v1``) and through
the front (the public port, ``foxglove.websocket.v1``), alternating in the same run.

The sender forwards the traffic of the 500 Hz loop to a client of every channel as
``foxglove_node`` does: every :data:`POLL_PERIOD` a batch of :data:`MESSAGES_PER_POLL` messages
(2,800/s, as ``bench foxglove``'s client got at 500 Hz) of :data:`PAYLOAD_BYTES`, each logged
with the wall clock at the call. The client (``websockets``, its own process) subscribes to the
one channel and records ``time_ns()`` minus the message's log time: the SDK's queue, the front
when there is one, the sockets and the client's own reading.
"""

from __future__ import annotations

import json
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil

from delay_rl_ros.bench.stats import load_average, summarize
from delay_rl_ros.processes import interrupt_and_read, spawn

POLL_PERIOD = 0.01  # [s] foxglove_node's default poll_period
MESSAGES_PER_POLL = 28  # 2,800 messages/s
PAYLOAD_BYTES = 96  # about a JointState's CDR (bench foxglove: 13.9 MB / 166k messages)
TOPIC = "/joint_states"
WARMUP = 0.5  # [s] sent before the measured window (connection, first allocations)
URDF = Path(__file__).resolve().parents[3] / "urdf" / "two_link_arm.urdf"


def client_main(url: str, subprotocol: str) -> None:
    """The client process: subscribe to :data:`TOPIC`, record latencies until SIGINT/SIGTERM,
    then print their summary (JSON, microseconds)."""
    from websockets.sync.client import connect

    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    latencies: list[int] = []
    with connect(url, subprotocols=[subprotocol], open_timeout=10, max_size=None) as ws:
        assert ws.subprotocol == subprotocol, ws.subprotocol
        while not stop:
            try:
                frame = ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            if isinstance(frame, str):
                message = json.loads(frame)
                if message.get("op") == "advertise":
                    channel = next(c["id"] for c in message["channels"] if c["topic"] == TOPIC)
                    ws.send(json.dumps({"op": "subscribe",
                                        "subscriptions": [{"id": 1, "channelId": channel}]}))
                continue
            now = time.time_ns()
            (log_time,) = struct.unpack_from("<Q", frame, 5)  # messageData: op, sub id, time
            if struct.unpack_from("<q", frame, 13 + 4)[0] >= 0:  # not a warm-up message
                latencies.append(now - log_time)
    print(json.dumps(summarize(np.array(latencies) / 1e9, "us") if latencies else {"n": 0}),
          flush=True)


def _wait(condition, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            raise TimeoutError(what)
        time.sleep(0.01)


def measure(view, port: int, subprotocol: str, seconds: float) -> dict:
    """One run: a client on ``port`` offering ``subprotocol`` while ``view`` forwards for
    ``seconds`` (after :data:`WARMUP`)."""
    client = spawn([sys.executable, "-m", "delay_rl_ros.bench.speed.foxglove_front",
                    f"ws://127.0.0.1:{port}", subprotocol], stdout=subprocess.PIPE, text=True)
    try:
        _wait(lambda: view.subscriptions == 1 or client.poll() is not None, 20, "no subscriber")
        if client.poll() is not None:
            raise RuntimeError(f"the client on port {port} offering {subprotocol} exited "
                               f"with code {client.returncode}")
        process, client_process = psutil.Process(), psutil.Process(client.pid)
        sent, index = 0, -1
        end_warmup = time.monotonic() + WARMUP
        started = None
        while True:
            now = time.monotonic()
            if started is None and now >= end_warmup:
                started, cpu, client_cpu = now, process.cpu_times(), client_process.cpu_times()
                index = 0
            if started is not None and now - started >= seconds:
                break
            for _ in range(MESSAGES_PER_POLL):
                payload = b"\x00\x01\x00\x00" + struct.pack("<q", index) + bytes(
                    PAYLOAD_BYTES - 12)
                view.forward(TOPIC, payload, log_time_ns=time.time_ns())
                if index >= 0:
                    index += 1
                    sent += 1
            time.sleep(max(0.0, POLL_PERIOD - (time.monotonic() - now)))
        wall = time.monotonic() - started
        cpu_end, client_end = process.cpu_times(), client_process.cpu_times()
        time.sleep(0.2)  # the last batch's way to the client
    finally:
        out = interrupt_and_read(client)
    _wait(lambda: view.subscriptions == 0, 10, "the client's subscription did not end")
    latency = json.loads(out.strip().splitlines()[-1])

    def percent(a, b) -> float:
        return 100 * (b.user + b.system - a.user - a.system) / wall

    return {"latency_us": latency, "sent": sent, "received": latency["n"],
            "view_process_cpu_percent_of_one_core": percent(cpu, cpu_end),
            "client_cpu_percent_of_one_core": percent(client_cpu, client_end)}


def run(quick: bool = False) -> dict:
    """``rounds`` pairs (the SDK's port, then the front), each run with the load average
    before it."""
    from delay_rl_ros.core.envs.two_link_arm import GOAL_ANGLE
    from delay_rl_ros.view.server import LoopView

    seconds = 3.0 if quick else 10.0
    rounds = 1 if quick else 3
    out: dict = {"seconds_per_run": seconds, "rounds": rounds,
                 "messages_per_second": MESSAGES_PER_POLL / POLL_PERIOD,
                 "payload_bytes": PAYLOAD_BYTES, "sdk_direct": [], "through_front": []}
    view = LoopView(URDF, port=0, goal_angle=GOAL_ANGLE, static_period=3600.0)
    try:
        for _ in range(rounds):
            for key, port, subprotocol in (
                    ("sdk_direct", view.server.port, "foxglove.sdk.v1"),
                    ("through_front", view.port, "foxglove.websocket.v1")):
                load = load_average()
                out[key].append(measure(view, port, subprotocol, seconds)
                                | {"load_average_before": load})
    finally:
        view.close()
    out["load_average_after"] = load_average()
    return out


if __name__ == "__main__":
    client_main(sys.argv[1], sys.argv[2])
