"""The live view, ROS-free: frames from the URDF against forward kinematics written here from
the URDF and the arm's geometry (core/envs/two_link_arm.py), the goal region, and the server's
channels and schemas as a WebSocket client (the ``websockets`` package) sees them, under each
subprotocol name a viewer may offer."""

from __future__ import annotations

import json
import math
import struct
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from delay_rl_ros.analysis.cdr import encode_float64, encode_joint_state, encode_string
from delay_rl_ros.bag.schema import message_definition
from delay_rl_ros.core.envs.two_link_arm import GOAL_ANGLE, ArmParameters
from delay_rl_ros.view.channels import LOOP_TOPICS, absolute
from delay_rl_ros.view.kinematics import UrdfError, joint_transforms, load_urdf, parse_urdf
from delay_rl_ros.view.scene import arm_frames, goal_region_outline
from delay_rl_ros.view.server import DEFAULT_BACKLOG, LoopView

URDF = Path(__file__).resolve().parents[1] / "urdf" / "two_link_arm.urdf"
SUBPROTOCOL = "foxglove.sdk.v1"
OLD_SUBPROTOCOL = "foxglove.websocket.v1"  # the protocol spec's name: the same messages
RNG = np.random.default_rng(7)


# ------------------------------------------------------------------ kinematics written here
def _rpy_matrix(r: float, p: float, y: float) -> np.ndarray:
    cx, sx, cy, sy, cz, sz = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _axis_matrix(axis: np.ndarray, q: float) -> np.ndarray:
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(q) * k + (1 - np.cos(q)) * k @ k  # Rodrigues


def _homogeneous(rotation: np.ndarray, translation) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = rotation, translation
    return t


def urdf_forward_kinematics(q: dict[str, float]) -> dict[str, np.ndarray]:
    """Each link's pose in the root, straight from the URDF's XML with 4×4 matrices."""
    root = ET.parse(URDF).getroot()
    poses = {"base_link": np.eye(4)}
    for joint in root.findall("joint"):  # the file lists parents first
        origin = joint.find("origin")
        xyz = [float(v) for v in origin.get("xyz").split()]
        rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()]
        t = _homogeneous(_rpy_matrix(*rpy), xyz)
        if joint.get("type") != "fixed":
            axis = np.array([float(v) for v in joint.find("axis").get("xyz").split()])
            t = t @ _homogeneous(_axis_matrix(axis / np.linalg.norm(axis), q[joint.get("name")]),
                                 [0, 0, 0])
        poses[joint.find("child").get("link")] = poses[joint.find("parent").get("link")] @ t
    return poses


def _quaternion_matrix(x, y, z, w) -> np.ndarray:
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def composed(q: dict[str, float]) -> dict[str, np.ndarray]:
    """The view's transforms chained into link poses in the root."""
    _, joints = load_urdf(URDF)
    poses = {"base_link": np.eye(4)}
    for tf in joint_transforms(joints, q):
        assert math.isclose(sum(c * c for c in tf.rotation), 1.0, rel_tol=1e-12)
        poses[tf.child] = poses[tf.parent] @ _homogeneous(_quaternion_matrix(*tf.rotation),
                                                          tf.translation)
    return poses


@pytest.mark.parametrize("q", [(0.0, 0.0), (math.pi / 2, -math.pi / 3), (-3.0, 2.9),
                               *RNG.uniform(-math.pi, math.pi, (5, 2))])
def test_transforms_match_the_urdf_forward_kinematics_and_the_arm(q):
    angles = {"joint1": float(q[0]), "joint2": float(q[1])}
    ours, theirs = composed(angles), urdf_forward_kinematics(angles)
    assert set(ours) == set(theirs) == {"base_link", "link1", "link2", "tool0"}
    for link in ours:
        np.testing.assert_allclose(ours[link], theirs[link], atol=1e-12, err_msg=link)
    # the arm the simulator integrates: elbow at l1 along link 1, links' centres of mass at
    # c1, c2 from their joints, link 2 turned by φ1 + φ2 in the horizontal plane
    arm = ArmParameters()
    a1, a12 = angles["joint1"], angles["joint1"] + angles["joint2"]
    elbow = ours["link2"][:3, 3]
    np.testing.assert_allclose(elbow[:2], [arm.l1 * math.cos(a1), arm.l1 * math.sin(a1)],
                               atol=1e-12)
    com1 = ours["link1"] @ [arm.c1, 0, 0, 1]
    com2 = ours["link2"] @ [arm.c2, 0, 0, 1]
    np.testing.assert_allclose(com1[:2], [arm.c1 * math.cos(a1), arm.c1 * math.sin(a1)],
                               atol=1e-12)
    np.testing.assert_allclose(com2[:2] - elbow[:2], [arm.c2 * math.cos(a12),
                                                      arm.c2 * math.sin(a12)], atol=1e-12)
    assert math.isclose(math.atan2(ours["tool0"][1, 0], ours["tool0"][0, 0]),
                        math.atan2(math.sin(a12), math.cos(a12)), abs_tol=1e-12)


def test_a_joint_missing_from_the_state_is_left_out():
    _, joints = load_urdf(URDF)
    children = [tf.child for tf in joint_transforms(joints, {"joint1": 0.3, "joint2": math.nan})]
    assert children == ["link1", "tool0"]  # the fixed tool frame is always there


@pytest.mark.parametrize("text, what", [
    ("not xml", "not XML"), ("<robt/>", "not <robot>"),
    ('<robot><joint name="j" type="revolute"><parent link="a"/></joint></robot>', "child link"),
    ('<robot><joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
     '<origin xyz="1 2"/></joint></robot>', "three"),
])
def test_a_bad_robot_description_is_one_clear_error(text, what):
    with pytest.raises(UrdfError, match=what):
        parse_urdf(text)


#: Chords of the curved region's edges: 8 grid steps of 2·0.17 rad cut an arc of radius
#: l1 + l2 = 0.8 m by at most 0.8·(0.0425²/8) ≈ 0.2 mm.
CHORD_TOLERANCE = 3e-4  # [m]


def _segment_distance(p, a, b) -> float:
    ab, ap = b - a, p - a
    t = min(1.0, max(0.0, float(ap @ ab) / float(ab @ ab)))
    return float(np.linalg.norm(ap - t * ab))


def _inside(point, triangle) -> bool:
    """``point`` (x, y) in the triangle's xy projection, give or take CHORD_TOLERANCE."""
    p = np.array(point)
    a, b, c = (np.array(v[:2]) for v in triangle)
    d1, d2, d3 = ((v - u)[0] * (p - u)[1] - (v - u)[1] * (p - u)[0]
                  for u, v in ((a, b), (b, c), (c, a)))
    if not (min(d1, d2, d3) < 0 < max(d1, d2, d3)):
        return True
    return min(_segment_distance(p, u, v) for u, v in ((a, b), (b, c), (c, a))) < CHORD_TOLERANCE


def _tip(q1: float, q2: float) -> tuple[float, float]:
    x, y = urdf_forward_kinematics({"joint1": q1, "joint2": q2})["tool0"][:2, 3]
    return float(x), float(y)


def test_the_goal_region_is_eq_14s_joint_box_drawn_through_the_arm():
    _, joints = load_urdf(URDF)
    assert arm_frames(joints) == ("base_link", "link2", "tool0")
    arc, triangles = goal_region_outline(joints, GOAL_ANGLE)
    l1 = ArmParameters().l1
    assert all(math.isclose(math.hypot(x, y), l1, rel_tol=1e-12) for x, y, _ in arc)
    angles = [math.atan2(y, x) for x, y, _ in arc]
    assert math.isclose(min(angles), -GOAL_ANGLE) and math.isclose(max(angles), GOAL_ANGLE)
    # every tip position of the box is covered, the goal pose and the corners included ...
    for q1, q2 in [(0, 0), (GOAL_ANGLE, GOAL_ANGLE), (-GOAL_ANGLE, GOAL_ANGLE),
                   *RNG.uniform(-GOAL_ANGLE, GOAL_ANGLE, (30, 2))]:
        assert any(_inside(_tip(q1, q2), t) for t in triangles), (q1, q2)
    # ... and tips of poses well outside it are not
    for q1, q2 in [(4 * GOAL_ANGLE, 0), (0, 4 * GOAL_ANGLE), (-3 * GOAL_ANGLE, -3 * GOAL_ANGLE)]:
        assert not any(_inside(_tip(q1, q2), t) for t in triangles), (q1, q2)


# ------------------------------------------------------------------ the server, as a client
def _recv_json(ws, op: str, timeout: float = 5.0) -> dict:
    while True:
        frame = ws.recv(timeout=timeout)
        if isinstance(frame, str) and json.loads(frame).get("op") == op:
            return json.loads(frame)


def _recv_message(ws, timeout: float = 5.0) -> tuple[int, bytes]:
    """The next messageData frame: (subscription id, payload)."""
    while True:
        frame = ws.recv(timeout=timeout)
        if isinstance(frame, bytes) and frame[0] == 1:
            (sub,) = struct.unpack_from("<I", frame, 1)
            return sub, frame[13:]


@pytest.fixture
def view():
    v = LoopView(URDF, port=0, goal_angle=GOAL_ANGLE, static_period=3600.0)
    yield v
    v.close()


@pytest.mark.parametrize("subprotocol", [SUBPROTOCOL, OLD_SUBPROTOCOL])
def test_the_server_serves_every_loop_topic_with_the_bag_schema(view, subprotocol):
    assert view.host == "127.0.0.1"
    with connect(view.url, subprotocols=[subprotocol], open_timeout=5) as ws:
        assert ws.subprotocol == subprotocol
        info = _recv_json(ws, "serverInfo")
        assert info["capabilities"] == []  # watch only: no publishing, services or parameters
        channels = {c["topic"]: c for c in _recv_json(ws, "advertise")["channels"]}
    expected = {absolute(t.name): t.type for t in LOOP_TOPICS} | {
        "/robot_description": "std_msgs/msg/String"}
    assert set(channels) == set(expected) | {"/tf", "/goal_region"}
    decoders = DecoderFactory()
    for topic, type_name in expected.items():
        c = channels[topic]
        assert (c["schemaName"], c["schemaEncoding"], c["encoding"]) == (type_name, "ros2msg",
                                                                          "cdr"), topic
        assert c["schema"] == message_definition(type_name)[1], topic  # the bag's text
        assert decoders.decoder_for("cdr", Schema(id=c["id"], name=type_name,
                                                  encoding="ros2msg",
                                                  data=c["schema"].encode())) is not None
    assert channels["/tf"]["schemaName"] == "foxglove.FrameTransforms"
    assert channels["/goal_region"]["schemaName"] == "foxglove.SceneUpdate"


@pytest.mark.parametrize("offered, chosen", [
    ([OLD_SUBPROTOCOL, SUBPROTOCOL], SUBPROTOCOL),  # the SDK's name when offered ...
    (["foxglove.sdk.v1.1", SUBPROTOCOL], "foxglove.sdk.v1.1"),  # ... its newest one first
    (["unknown", OLD_SUBPROTOCOL], OLD_SUBPROTOCOL), (["unknown"], None), ([], None)])
def test_each_name_of_the_protocol_is_answered_with_its_own_advertisements(view, offered, chosen):
    if chosen is None:  # as the SDK itself answers: nothing it could speak was offered
        with pytest.raises(InvalidStatus, match="HTTP 400"):
            connect(view.url, subprotocols=offered or None, open_timeout=5)
        return
    with connect(view.url, subprotocols=offered, open_timeout=5) as ws:
        assert ws.subprotocol == chosen
        assert _recv_json(ws, "serverInfo")["name"] == "delay_rl_ros"
        advertise = _recv_json(ws, "advertise")
    if chosen == "foxglove.sdk.v1.1":  # schemas in a table of their own
        assert advertise["schemas"] and all("schemaId" in c for c in advertise["channels"])
    else:  # the spec's inline schemas, which the old name's clients read
        assert all(c["schema"] for c in advertise["channels"])


def test_requests_that_are_no_websocket_handshake_are_refused_and_the_view_serves_on(view):
    import socket

    answers = []
    for request in (b"GET / HTTP/1.1\r\nHost: x\r\n\r\n",  # a browser's plain GET
                    b"\x16\x03\x01 not http\r\n\r\n",  # TLS or noise
                    b"GET / HTTP/1.1\r\nHost: x\r\n" + b"X: y\r\n" * 20000):  # no end
        with socket.create_connection(("127.0.0.1", view.port), timeout=5) as s:
            try:
                s.sendall(request)
                answers.append(s.recv(200))
            except (ConnectionResetError, BrokenPipeError):  # closed with our bytes unread
                answers.append(b"")
    assert answers[0].startswith(b"HTTP/1.1 426"), answers[0]  # the library's Upgrade Required
    assert answers[1] == b"" and answers[2] == b"", answers[1:]  # closed without an answer
    with connect(view.url, subprotocols=[OLD_SUBPROTOCOL], open_timeout=5) as ws:
        assert _recv_json(ws, "serverInfo")["name"] == "delay_rl_ros"


def test_a_front_whose_sdk_server_is_gone_answers_503(view):
    view.server.stop()  # the SDK's server alone (the fixture stops it again: a no-op)
    with pytest.raises(InvalidStatus, match="HTTP 503"):
        connect(view.url, subprotocols=[OLD_SUBPROTOCOL], open_timeout=5)


def test_closing_the_view_disconnects_a_client():
    view = LoopView(URDF, port=0, goal_angle=GOAL_ANGLE)
    closed = False
    try:
        with connect(view.url, subprotocols=[OLD_SUBPROTOCOL], open_timeout=5) as ws:
            _recv_json(ws, "advertise")
            view.close()
            closed = True
            with pytest.raises(ConnectionClosed):
                while True:
                    ws.recv(timeout=5)
    finally:
        if not closed:
            view.close()
    with pytest.raises(OSError):  # nothing listens on the port any more
        connect(view.url, subprotocols=[SUBPROTOCOL], open_timeout=5)


def test_a_client_gets_states_frames_and_the_description_and_a_slow_one_stalls_no_one(view):
    channels_by_topic = {}
    # the slow client's close handshake waits behind its unread backlog: do not wait for it
    with connect(view.url, subprotocols=[OLD_SUBPROTOCOL], open_timeout=5,
                 close_timeout=0.1) as slow, \
            connect(view.url, subprotocols=[SUBPROTOCOL], open_timeout=5) as ws:
        for client in (slow, ws):
            channels_by_topic = {c["topic"]: c for c in _recv_json(client, "advertise")["channels"]}
        wanted = ["/joint_states", "/robot_description", "/tf", "/learner/episode_return"]
        subscribe = json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": channels_by_topic[t]["id"]} for i, t in enumerate(wanted)]})
        slow.send(subscribe)  # ... and never reads again
        ws.send(subscribe)
        state = encode_joint_state(5 * 10**9, ["joint1", "joint2"], [0.25, -0.5], [0.0, 0.0],
                                   [0.0, 0.0])
        schema = channels_by_topic["/joint_states"]
        decode = DecoderFactory().decoder_for("cdr", Schema(
            id=1, name=schema["schemaName"], encoding="ros2msg", data=schema["schema"].encode()))
        for _ in range(3 * DEFAULT_BACKLOG):  # far past the slow client's queue: none blocks
            view.forward("/joint_states", state)
        got: dict[int, bytes] = {}
        for _ in range(100):
            view.tick()
            view.forward("/joint_states", state)
            view.forward("/learner/episode_return", encode_float64(-60.0))
            try:
                while len(got) < len(wanted):
                    sub, payload = _recv_message(ws, timeout=0.05)
                    got[sub] = payload
            except TimeoutError:
                continue
            break
        assert set(got) == set(range(len(wanted))), f"received only {sorted(got)}"
        msg = decode(got[0])
        assert list(msg.name) == ["joint1", "joint2"] and list(msg.position) == [0.25, -0.5]
        assert got[1] == encode_string(URDF.read_text())
        assert got[3] == encode_float64(-60.0)
        assert view.subscriptions == 2 * len(wanted)
    end = time.monotonic() + 5  # gone from the SDK's server too: the front closed their side
    while view.subscriptions and time.monotonic() < end:
        time.sleep(0.01)
    assert view.subscriptions == 0
    # both gone: still serving, a new client gets states at once
    with connect(view.url, subprotocols=[SUBPROTOCOL], open_timeout=5) as again:
        channel = next(c for c in _recv_json(again, "advertise")["channels"]
                       if c["topic"] == "/joint_states")
        again.send(json.dumps({"op": "subscribe",
                               "subscriptions": [{"id": 9, "channelId": channel["id"]}]}))
        for _ in range(100):
            view.forward("/joint_states", state)
            try:
                assert _recv_message(again, timeout=0.05) == (9, state)
                break
            except TimeoutError:
                continue
        else:
            raise AssertionError("a client connecting after others left got no state")


def test_a_joint_state_that_does_not_decode_is_served_but_moves_no_frame(view):
    with connect(view.url, subprotocols=[SUBPROTOCOL], open_timeout=5) as ws:
        channels = {c["topic"]: c for c in _recv_json(ws, "advertise")["channels"]}
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": channels[t]["id"]}
            for i, t in enumerate(["/joint_states", "/tf"])]}))
        garbage = b"\x00\x01\x00\x00" + b"\xff" * 9
        for _ in range(100):  # until the subscription to /tf is in place
            if not view.forward("/joint_states", garbage):
                break
            time.sleep(0.01)
        assert view.undecodable == 1
        assert _recv_message(ws) == (0, garbage)  # forwarded as it came: the viewer decides


# ------------------------------------------------------------------ the layouts under share/
LAYOUTS = Path(__file__).resolve().parents[1] / "layouts"
SERVED = {absolute(t.name): t.type for t in LOOP_TOPICS} | {
    "/robot_description": "std_msgs/msg/String", "/tf": "", "/goal_region": ""}


def _field_of(type_name: str, field: str) -> bool:
    """Whether ``field`` is a top-level field of the ros2msg ``type_name``."""
    text = message_definition(type_name)[1].split("=" * 80)[0]
    return any(line.split()[1:2] == [field] for line in text.splitlines()
               if line.strip() and not line.lstrip().startswith("#"))


def test_the_foxglove_layout_shows_the_arm_and_plots_only_what_is_served():
    layout = json.loads((LAYOUTS / "delay_rl_ros.foxglove.json").read_text())
    panels = layout["configById"]
    arm = panels["3D!arm"]
    assert arm["layers"]["arm"]["topic"] == "/robot_description"
    assert {"/goal_region", "/tf"} <= set(arm["topics"])
    assert panels["DiagnosticSummary!nodes"]["topicToRender"] == "/diagnostics"
    plotted = [p["value"] for k, v in panels.items() if k.startswith("Plot!") for p in v["paths"]]
    assert "/learner/episode_return.data" in plotted and "/learner/control_delay.data" in plotted
    for path in plotted:
        topic, field = path.split(".")
        assert topic in SERVED, path
        assert _field_of(SERVED[topic], field.split("[")[0]), path
    tiles = json.dumps(layout["layout"])
    assert all(f'"{panel}"' in tiles for panel in panels)


def _keys(model) -> set[str]:
    return set(model._to_dict())  # the app's camelCase names, as foxglove-sdk generates them


def test_the_foxglove_layout_uses_only_settings_the_app_knows():
    """Every setting in the layout is one of the names of Foxglove's own layout schema (the SDK's
    ``foxglove.layouts`` models, generated from it): a misspelt key would be silently ignored."""
    import foxglove.layouts as fl
    panels = json.loads((LAYOUTS / "delay_rl_ros.foxglove.json").read_text())["configById"]
    arm = panels["3D!arm"]
    checks = [(arm, fl.ThreeDeeConfig()), (arm["cameraState"], fl.ThreeDeeCameraState()),
              (arm["scene"], fl.BaseRendererSceneSettings()),
              (arm["scene"]["transforms"], fl.BaseRendererTransforms()),
              (arm["layers"]["arm"], fl.BaseRendererUrdfLayerSettings()),
              (arm["layers"]["grid"], fl.BaseRendererGridLayerSettings()),
              (panels["DiagnosticSummary!nodes"], fl.DiagnosticsSummaryConfig())]
    for topic in arm["topics"].values():
        checks.append((topic, fl.BaseRendererBaseSettings()))
    for name, config in panels.items():
        if name.startswith("Plot!"):
            checks.append(({k: v for k, v in config.items() if k != "title"}, fl.PlotConfig()))
            checks += [(series, fl.PlotSeries()) for series in config["paths"]]
    for settings, model in checks:
        assert set(settings) <= _keys(model), (type(model).__name__, set(settings) - _keys(model))


def test_the_plotjuggler_layout_plots_topics_of_the_bags():
    tree = ET.parse(LAYOUTS / "delay_rl_ros.plotjuggler.xml")
    curves = [c.get("name") for c in tree.iter("curve")]
    assert curves
    for name in curves:
        topic = next((t for t in SERVED if name.startswith(t + "/")), None)
        assert topic is not None, name
        rest = name[len(topic) + 1:].split("/")
        if SERVED[topic] == "sensor_msgs/msg/JointState":  # PlotJuggler: topic/<joint>/<field>
            assert rest[0] in ("joint1", "joint2") and _field_of(SERVED[topic], rest[1]), name
        else:
            assert _field_of(SERVED[topic], rest[0]), name
