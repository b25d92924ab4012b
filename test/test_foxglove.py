"""The live Foxglove view end to end, and bags opening in Foxglove as they are.

* A client nobody here wrote — ``@foxglove/ws-protocol`` from npm with Foxglove's own ROS 2
  message parser and CDR reader (test/foxglove_client/) — against a live ``delay-rl bringup
  --foxglove``: it subscribes, decodes joint states and the URDF with only the advertised schema
  text, sees ``/tf``, disconnects and connects again: first offering the SDK's subprotocol name
  and the old one (as Foxglove and Lichtblick now do), then only ``FoxgloveClient``'s own,
  ``foxglove.websocket.v1`` (the protocol spec, Lichtblick before December 2025). Skipped, with
  npm's reason, where node or the npm registry cannot be reached; ``node_modules`` is
  git-ignored.
* Every channel of the bags the product recorded (bags/sample) is ros2msg + cdr, and each
  message decodes with mcap-ros2-support's decoder from the schema text alone.
* The node's bad parameters are one line and exit code 2.
"""

from __future__ import annotations

import json
import math
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from delay_rl_ros.processes import spawn
from delay_rl_ros.ros_env import isolated_ros_env
from delay_rl_ros.view.channels import LOOP_TOPICS, absolute

REPO = Path(__file__).resolve().parents[1]
CLIENT = REPO / "test" / "foxglove_client"
SAMPLE_BAGS = sorted((REPO / "bags" / "sample").glob("*/*.mcap"))
MESSAGES_PER_CHANNEL = 200  # decoded per channel of each sample bag


# ---------------------------------------------------------------------------------- the bags
@pytest.mark.parametrize("bag", SAMPLE_BAGS, ids=lambda p: p.parent.name)
def test_every_channel_of_a_recorded_bag_is_ros2msg_cdr_that_foxglove_decodes(bag):
    decoders = DecoderFactory()
    decoded: dict[str, int] = {}
    with open(bag, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.channels, "no channels"
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert (schema.encoding, channel.message_encoding) == ("ros2msg", "cdr"), channel.topic
            assert decoders.decoder_for("cdr", schema) is not None, channel.topic
        for schema, channel, message in reader.iter_messages():
            if decoded.get(channel.topic, 0) >= MESSAGES_PER_CHANNEL:
                continue
            decoders.decoder_for(channel.message_encoding, schema)(message.data)
            decoded[channel.topic] = decoded.get(channel.topic, 0) + 1
    assert set(decoded) == {c.topic for c in summary.channels.values()
                            if summary.statistics.channel_message_counts.get(c.id)}


# ---------------------------------------------------------------------------- the npm client
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def npm_client() -> list[str]:
    """``node client.mjs``, its npm packages installed into the git-ignored node_modules."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if not (node and npm):
        pytest.skip("node/npm not on PATH")
    if not (CLIENT / "node_modules" / "@foxglove" / "ws-protocol").is_dir():
        done = subprocess.run([npm, "ci", "--no-audit", "--no-fund"], cwd=CLIENT,
                              capture_output=True, text=True, timeout=120)
        if done.returncode != 0:
            lines = (done.stderr or done.stdout).strip().splitlines()
            pytest.skip(f"npm ci failed (registry unreachable?): {lines[-1] if lines else ''}")
    return [node, str(CLIENT / "client.mjs")]


@pytest.mark.dds
def test_a_foxglove_client_follows_a_live_bringup_across_a_reconnect(npm_client, tmp_path):
    port = _free_port()
    out = tmp_path / "out"
    log_path = tmp_path / "bringup.log"
    with open(log_path, "w") as log:
        proc = spawn([sys.executable, "-m", "delay_rl_ros.cli.main", "bringup",
                      "--real-time-factor", "5", "--seed", "3", "--duration", "60",
                      "--foxglove", str(port), "--out", str(out)],
                     env=isolated_ros_env(), stdout=log, stderr=subprocess.STDOUT)
        try:
            end = time.monotonic() + 40
            while "loop closed" not in log_path.read_text():
                assert proc.poll() is None and time.monotonic() < end, log_path.read_text()
                time.sleep(0.05)
            client = subprocess.run([*npm_client, f"ws://127.0.0.1:{port}", "15", "current",
                                     "ws-protocol"], capture_output=True, text=True, timeout=40)
            assert client.returncode == 0, client.stderr + client.stdout
            proc.send_signal(signal.SIGINT)
            assert proc.wait(30) == 128 + signal.SIGINT
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
    sessions = [json.loads(line) for line in client.stdout.splitlines()]
    assert [s["session"] for s in sessions] == [1, 2]
    assert [s["subprotocol"] for s in sessions] == ["foxglove.sdk.v1", "foxglove.websocket.v1"]
    for s in sessions:
        for topic in LOOP_TOPICS:
            assert s["channels"][absolute(topic.name)] == [topic.type, "ros2msg", "cdr"]
        assert s["joint_states"] >= 5 and s["joint_names"] == ["joint1", "joint2"]
        assert all(math.isfinite(p) and abs(p) <= math.pi for p in s["position"])
        assert s["robot_name"] == "two_link_arm" and s["tf"] >= 1
    # the loop went on: the second session's states are later than the first's
    assert (sessions[1]["stamp"]["sec"], sessions[1]["stamp"]["nanosec"]) > \
        (sessions[0]["stamp"]["sec"], sessions[0]["stamp"]["nanosec"])
    node_log = (out / "logs" / "foxglove_node.log").read_text()
    assert f"serving the loop on ws://127.0.0.1:{port}" in node_log
    assert "Traceback" not in node_log


# ------------------------------------------------------------------------ the node's inputs
@pytest.mark.parametrize("param, what", [("port:=70000", "'port' must be in"),
                                         ("urdf:=/nonexistent.urdf", "/nonexistent.urdf")])
def test_a_bad_parameter_is_one_line_and_exit_code_2(param, what):
    done = subprocess.run([sys.executable, "-m", "delay_rl_ros.nodes.foxglove_node",
                           "--ros-args", "-p", param], env=isolated_ros_env(),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    assert what in done.stderr and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr


def test_a_port_in_use_is_one_line_and_exit_code_2():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = subprocess.run([sys.executable, "-m", "delay_rl_ros.nodes.foxglove_node",
                               "--ros-args", "-p", f"port:={port}"], env=isolated_ros_env(),
                              capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    assert f"cannot serve on 127.0.0.1:{port}" in done.stderr and "in use" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr


# ------------------------------------------------------------------- bringup --foxglove [PORT]
def _bringup_args(*argv: str):
    import argparse

    from delay_rl_ros.cli import bringup

    parser = argparse.ArgumentParser()
    bringup.register(parser.add_subparsers())
    return bringup, parser.parse_args(["bringup", *argv])


def test_bringup_foxglove_adds_the_view_on_localhost_and_the_sim_waits_for_it_to_read():
    from delay_rl_ros.cli.main import UsageError
    from delay_rl_ros.graph import closed_loop_graph

    bringup, args = _bringup_args("--foxglove")
    assert bringup.foxglove_parameters(args) == {"port": 8765, "host": "127.0.0.1"}
    _, args = _bringup_args("--foxglove", "9000", "--foxglove-host", "0.0.0.0")
    assert bringup.foxglove_parameters(args) == {"port": 9000, "host": "0.0.0.0"}
    _, args = _bringup_args()
    assert bringup.foxglove_parameters(args) is None
    for argv in (("--foxglove-host", "0.0.0.0"), ("--foxglove", "70000")):
        with pytest.raises(UsageError):
            bringup.foxglove_parameters(_bringup_args(*argv)[1])
    plain, viewed = closed_loop_graph(), closed_loop_graph(foxglove={"port": 1})
    assert [s.name for s in viewed] == [s.name for s in plain] + ["foxglove_node"]
    waits = [s.parameters["wait_for_subscribers"] for g in (plain, viewed) for s in g
             if s.name == "sim_node"]
    assert waits[1] == waits[0] + 1  # its first states reach the view too


def test_the_yaml_file_holds_every_parameter_with_its_default():
    import yaml

    from delay_rl_ros.nodes.foxglove_node import PARAMETERS

    text = (REPO / "config" / "foxglove_node.yaml").read_text()
    params = yaml.safe_load(text)["/**"]["ros__parameters"]
    assert params == {name: default for name, (default, _) in PARAMETERS.items()}
