"""replay_node / ``delay-rl replay``: a bag's messages with their recorded timing (issue 5 §2).

* ROS-free: the schedule (rate, start offset, duration, loop, bag time for /clock), topic
  selection and remapping, parameter errors, the pacer, ``--dry-run``.
* Bad input (subprocess): empty, non-MCAP, corrupt and cut-before-any-message bags end in one
  line naming the file and exit 2; a corrupt chunk met during a replay stops the node with exit
  2; a cut bag with data replays as far as it is valid, with a warning.
* Over DDS: the recorded CDR bytes arrive unchanged with their timing and with QoS from the
  recorded offers; rate/offset/duration/loop and /clock; bags written by rosbags (MCAP,
  sqlite3), a bare .mcap, a folder without metadata.yaml and a truncated bag all replay.
* The learner fed from a replayed bag behaves as when fed from the sim (docstring of that test).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from cli_in_process import run_cli
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, TimeReference
from std_msgs.msg import Float64
from test_learn_from_bag import GATED, LIVE_PARAMETERS, _bad_inputs, write_rosbags_bag

from delay_rl_ros.analysis import encode_float64, encode_joint_state, encode_time_reference
from delay_rl_ros.analysis.replay_schedule import (
    Pacer,
    ReplayOptions,
    ReplaySchedule,
    parse_remaps,
    plan_topics,
)
from delay_rl_ros.bag import BagWriter, open_bag, qos_profile_dict
from delay_rl_ros.cli.main import main as cli_main
from delay_rl_ros.graph import NodeSpec, config_dir

NS = 1_000_000_000
T0 = 1_750_000_000 * NS
CLI = "delay_rl_ros.cli.main"


def make_bag(folder: Path, seconds: float = 3.0, chunk_size: int = 1 << 20,
             only_a: bool = False) -> list[tuple]:
    """/a JointState every 20 ms (reliable), /b TimeReference every 50 ms (best effort),
    /c Float64 3 times (transient_local); returns [(topic, log_ns, data)] in log order."""
    written = []
    with BagWriter(folder, chunk_size=chunk_size) as w:
        a = w.add_topic("/a", "sensor_msgs/msg/JointState",
                        qos_profiles=[qos_profile_dict("unknown", 0, "reliable", "volatile")])
        b = w.add_topic("/b", "sensor_msgs/msg/TimeReference",
                        qos_profiles=[qos_profile_dict("unknown", 0, "best_effort", "volatile")])
        c = w.add_topic("/c", "std_msgs/msg/Float64", qos_profiles=[
            qos_profile_dict("unknown", 0, "reliable", "transient_local")])
        events = []
        for i in range(round(seconds / 0.02)):
            t = T0 + i * 20_000_000
            events.append((t, "/a", a, encode_joint_state(t, ("j1", "j2"), (i * 0.1, 1.0),
                                                          (0.0, -1.0), ())))
        for i in range(0 if only_a else round(seconds / 0.05)):
            t = T0 + 7_000_000 + i * 50_000_000
            events.append((t, "/b", b, encode_time_reference(t, t - 5_000_000, "x")))
        for i in range(0 if only_a else 3):
            events.append((T0 + 3_000_000 + i * NS, "/c", c, encode_float64(i / 3)))
        for t, topic, ch, data in sorted(events):
            w.write(ch, data, t)
            written.append((topic, t, data))
    return written


# ------------------------------------------------------------------------------------------------
# ROS-free
# ------------------------------------------------------------------------------------------------
def test_schedule_due_times_rate_offset_duration(tmp_path):
    written = make_bag(tmp_path / "bag")
    with open_bag(tmp_path / "bag") as r:
        opts = ReplayOptions(rate=2.0, start_offset=1.0, duration=0.5)
        plan = plan_topics(r.topics, opts)
        assert [p.name for p in plan] == ["/a", "/b", "/c"]
        sched = ReplaySchedule(r, opts, [p.name for p in plan])
        got = [(m.topic, m.bag_time_ns, m.due_ns) for m in sched.messages()]
    begin, end = T0 + NS, T0 + NS + NS // 2
    want = [(t, log, round((log - begin) / 2)) for t, log, _ in written if begin <= log <= end]
    assert got == want and len(want) > 30
    assert sched.span_s == pytest.approx(0.25)


def test_schedule_loops_and_tells_the_bag_time(tmp_path):
    make_bag(tmp_path / "bag", seconds=1.0, only_a=True)
    with open_bag(tmp_path / "bag") as r:
        opts = ReplayOptions(loop=True, topics=("/a",))
        sched = ReplaySchedule(r, opts, ["/a"])
        it = sched.messages()
        first = [next(it) for _ in range(120)]
    assert [m.iteration for m in first[:50]] == [0] * 50 and first[50].iteration == 1
    assert first[50].bag_time_ns == first[0].bag_time_ns
    assert first[50].due_ns - first[49].due_ns == 20_000_000  # one recorded interval
    assert sched.bag_time_at(0) == sched.begin_ns
    assert sched.bag_time_at(sched.period_ns + 5_000_000) == sched.begin_ns + 5_000_000


def test_selection_remap_and_parameter_errors(tmp_path):
    make_bag(tmp_path / "bag", seconds=0.2)
    with open_bag(tmp_path / "bag") as r:
        topics = r.topics
    pick = plan_topics(topics, ReplayOptions(topic_regex="^/[ab]$", exclude_regex="b",
                                             remap=parse_remaps(["a:=/x/a"])))
    assert [(p.name, p.out) for p in pick] == [("/a", "/x/a")]
    assert [p.name for p in plan_topics(topics, ReplayOptions(topics=("c",)))] == ["/c"]
    with pytest.raises(ValueError, match="remap"):
        parse_remaps(["/a=/b"])
    with pytest.raises(ValueError, match="remap"):
        plan_topics(topics, ReplayOptions(remap=parse_remaps(["/a:=/c"])))
    for bad, name in ((dict(rate=0), "rate"), (dict(rate=float("nan")), "rate"),
                      (dict(start_offset=-1), "start_offset"), (dict(topic_regex="("),
                                                                "topic_regex")):
        with pytest.raises(ValueError, match=name):
            ReplayOptions(**bad)
    with open_bag(tmp_path / "bag") as r, pytest.raises(ValueError, match="start_offset"):
        ReplaySchedule(r, ReplayOptions(start_offset=5.0), ["/a"])


def test_pacer_waits_for_absolute_due_times():
    clock = {"t": 0}

    def now() -> int:
        clock["t"] += 100_000  # every look at the clock costs 0.1 ms
        return clock["t"]

    pacer = Pacer(spin_margin=0.001, clock=now)
    for due in (5_000_000, 5_000_000, 20_000_000):
        assert pacer.wait_until(due)
        assert clock["t"] - pacer.start_ns >= due
    assert max(pacer.late_ns) <= 200_000
    real = Pacer(spin_margin=0.0005)
    assert real.wait_until(20_000_000)
    assert 0 <= real.late_ns[-1] < 5_000_000


def test_config_file_lists_every_parameter():
    import yaml

    from delay_rl_ros.nodes.replay_node import PARAMETERS

    text = (config_dir() / "replay_node.yaml").read_text()
    values = yaml.safe_load(text)["/**"]["ros__parameters"]
    for name, (default, _doc) in PARAMETERS.items():
        if name in ("topics", "remap"):  # string arrays without a default: shown commented out
            assert f"# {name}: [" in text
        else:
            assert values[name] == default, name
    assert set(values) | {"topics", "remap"} == set(PARAMETERS)


def test_dry_run_lists_the_plan(tmp_path, capsys):
    make_bag(tmp_path / "bag")
    code = cli_main(["replay", str(tmp_path / "bag"), "--dry-run", "--rate", "2",
                     "--exclude-regex", "^/c$", "--remap", "/a:=/arm/a"])
    out = capsys.readouterr().out
    assert code == 0
    assert "210 messages on 2 topics, 1.490 s at rate 2.0" in out
    assert "/a -> /arm/a [sensor_msgs/msg/JointState] 150 messages" in out
    assert "/b [sensor_msgs/msg/TimeReference] 60 messages, recorded QoS best_effort" in out


# ------------------------------------------------------------------------------------------------
# bad input
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["empty", "not_mcap", "corrupt", "truncated"])
def test_bad_input_is_one_line_and_exit_2(tmp_path, kind):
    path = _bad_inputs(tmp_path)[kind]
    # one case in a real process, the others in this one (cli_in_process)
    r = run_cli("replay", str(path), real_process=kind == "empty")
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0], r.stderr


def _corrupt_second_chunk(tmp_path: Path) -> Path:
    make_bag(tmp_path / "bag", seconds=2.0, chunk_size=2000)
    with open_bag(tmp_path / "bag") as r:
        chunks = r.mcap_files()[0].chunks
        assert len(chunks) > 3
        off = chunks[2].offset + 60
    f = next((tmp_path / "bag").glob("*.mcap"))
    data = bytearray(f.read_bytes())
    for i in range(off, off + 200):
        data[i] ^= 0x5A
    f.write_bytes(bytes(data))
    return tmp_path / "bag"


def test_cli_finds_a_corrupt_chunk_before_publishing(tmp_path):
    bag = _corrupt_second_chunk(tmp_path)
    r = subprocess.run([sys.executable, "-m", CLI, "replay", str(bag)], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "corrupt" in lines[0] and str(bag) in lines[0], r.stderr


@pytest.mark.dds
def test_node_stops_with_exit_2_at_a_corrupt_chunk(ros, tmp_path):
    bag = _corrupt_second_chunk(tmp_path)
    proc = ros.start("delay_rl_ros.nodes.replay_node",
                     ros_args=["--params-file", str(config_dir() / "replay_node.yaml"),
                               "-p", f"bag:={bag}", "-p", "rate:=20.0"])
    assert proc.proc.wait(30) == 2
    log = proc.log()
    assert "Traceback" not in log
    assert log.strip().splitlines()[-1].startswith(f"error: {bag}") and "corrupt" in log


# ------------------------------------------------------------------------------------------------
# over DDS
# ------------------------------------------------------------------------------------------------
class Probe:
    """Raw subscriptions: the replay's publish instant (DDS source timestamp, system ns) and
    the bytes of every message. The publish instant is what the replay controls; this test
    process's own reception can lag under load."""

    def __init__(self, ros, topics: dict[str, type], qos: QoSProfile | None = None) -> None:
        self.got: dict[str, list[tuple[int, bytes]]] = {t: [] for t in topics}
        for topic, cls in topics.items():
            ros.node.create_subscription(
                cls, topic,
                lambda d, info, t=topic: self.got[t].append((info["source_timestamp"], d)),
                qos or QoSProfile(depth=1000), raw=True)

    def count(self, topic: str) -> int:
        return len(self.got[topic])


@pytest.mark.dds
def test_replay_publishes_the_recorded_bytes_with_their_timing_and_qos(ros, tmp_path):
    written = make_bag(tmp_path / "bag", seconds=2.0)
    probe = Probe(ros, {"/a": JointState})
    probe_b = Probe(ros, {"/b": TimeReference}, QoSProfile(
        depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT))
    probe_c = Probe(ros, {"/c": Float64}, QoSProfile(
        depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    proc = ros.start(CLI, args=["replay", str(tmp_path / "bag"), "--wait-for-subscribers", "1"])
    ros.wait_for(lambda: all(ros.node.get_publishers_info_by_topic(t) for t in ("/a", "/b", "/c")),
                 30, "the replay's publishers")  # discovered one by one: wait for all three
    qos = {t: ros.node.get_publishers_info_by_topic(t)[0].qos_profile for t in ("/a", "/b", "/c")}
    assert qos["/a"].reliability == ReliabilityPolicy.RELIABLE
    assert qos["/b"].reliability == ReliabilityPolicy.BEST_EFFORT
    assert qos["/c"].durability == DurabilityPolicy.TRANSIENT_LOCAL
    ros.wait_for(lambda: not proc.alive(), 30, "the end of the replay")
    assert proc.proc.returncode == 0, proc.log()
    for topic in ("/a", "/b"):
        want = [(log, data) for t, log, data in written if t == topic]
        got = (probe if topic == "/a" else probe_b).got[topic]
        index = {data: i for i, (_, data) in enumerate(want)}
        assert all(d in index for _, d in got)  # the recorded CDR, unchanged
        sent = [index[d] for _, d in got]
        assert sent == sorted(set(sent))  # in the recorded order, none twice
        if topic == "/a":
            assert len(got) == len(want)  # reliable: every message
        else:  # best effort: DDS may drop one or two (of 40) when both cores are saturated
            assert len(got) >= 0.95 * len(want), (len(got), len(want))
        arrival = np.diff([a for a, _ in got]) / 1e6
        recorded = np.diff([want[i][0] for i in sent]) / 1e6
        err = np.abs(arrival - recorded)
        assert np.median(err) < 2.0, np.percentile(err, [50, 90, 99])
        span = (got[-1][0] - got[0][0]) / 1e6 - (want[sent[-1]][0] - want[sent[0]][0]) / 1e6
        assert abs(span) < 20.0
    assert [d for _, d in probe_c.got["/c"]] == [d for t, _, d in written if t == "/c"]
    assert "lateness p50" in proc.log()


@pytest.mark.dds
def test_rate_offset_duration_loop_and_clock(ros, tmp_path):
    written = make_bag(tmp_path / "bag")
    probe = Probe(ros, {"/r/a": JointState})
    # (DDS source timestamp, /clock value): the speed is fitted on the replay's own publish
    # instants, so a stall of this test process does not bend it.
    clocks: list[tuple[int, int]] = []
    ros.node.create_subscription(
        Clock, "/clock", lambda m, info: clocks.append(
            (info["source_timestamp"], m.clock.sec * NS + m.clock.nanosec)),
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT))  # the clock QoS
    proc = ros.start(CLI, args=["replay", str(tmp_path / "bag"), "--rate", "2",
                                "--start-offset", "1", "--duration", "1", "--loop",
                                "--topics", "/a", "--remap", "/a:=/r/a", "--clock", "0.02",
                                "--wait-for-subscribers", "1"])
    window = [d for t, log, d in written if t == "/a" and T0 + NS <= log <= T0 + 2 * NS]
    ros.wait_for(lambda: probe.count("/r/a") >= 2 * len(window) + 5, 30, "two passes")
    (offer,) = [i.qos_profile for i in ros.node.get_publishers_info_by_topic("/clock")]
    assert offer.reliability == ReliabilityPolicy.BEST_EFFORT  # the ROS clock QoS
    assert proc.stop() == 0
    got = [d for _, d in probe.got["/r/a"]]
    assert got[:len(window)] == window and got[len(window):2 * len(window)] == window
    pass_s = (probe.got["/r/a"][len(window)][0] - probe.got["/r/a"][0][0]) / NS
    assert pass_s == pytest.approx((1.0 + 0.02) / 2, abs=0.02)  # 1 s at rate 2 + one interval
    values = np.array([c for _, c in clocks])
    assert values.min() >= T0 + NS and values.max() <= T0 + 2 * NS + 20_000_000
    # /clock only runs back where the loop restarts, and then to the start of the window.
    back = np.flatnonzero(np.diff(values) < 0)
    assert len(back) >= 1 and np.all(values[back + 1] <= T0 + NS + 20_000_000), values[back + 1]
    w, c = np.array(clocks[:back[0] + 1]).T  # the first pass
    half = len(w) // 2  # median of slopes over half a pass: robust to a few late publishes
    speed = np.median((c[half:2 * half] - c[:half]) / (w[half:2 * half] - w[:half]))
    assert speed == pytest.approx(2.0, rel=0.05)


def _layouts(tmp_path: Path, kind: str) -> tuple[Path, int]:
    """A bag of the given kind and how many /joint_states it holds."""
    if kind in ("rosbags_mcap", "rosbags_sqlite3"):
        path = tmp_path / kind
        write_rosbags_bag(path, kind.split("_")[1], steps=40)
        return path, 40
    make_bag(tmp_path / "ours", seconds=2.0, chunk_size=1500)
    with open_bag(tmp_path / "ours") as r:
        n = r.topics["/a"].message_count
    if kind == "bare_mcap":
        return next((tmp_path / "ours").glob("*.mcap")), n
    if kind == "no_metadata":
        shutil.copytree(tmp_path / "ours", tmp_path / "nometa")
        (tmp_path / "nometa" / "metadata.yaml").unlink()
        return tmp_path / "nometa", n
    f = next((tmp_path / "ours").glob("*.mcap"))
    data = f.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:len(data) // 2])
    with open_bag(cut) as r:
        assert r.truncated
        return cut, sum(1 for _ in r.messages(["/a"]))


LAYOUTS = ["rosbags_mcap", "rosbags_sqlite3", "bare_mcap", "no_metadata", "truncated"]


@pytest.fixture(scope="module")
def layout_replays(tmp_path_factory) -> dict[str, tuple[int | None, str, int, int]]:
    """Every layout's bag replayed by its own ``delay-rl replay`` process, each to its own topic
    ``/out_<kind>``: (exit code, log, messages heard, messages in the bag) per kind.

    The five processes start together (one start-up wait instead of five in a row: ~15 s of the
    suite), but the replays begin only once all five are up: the probe subscribes when every
    replay's publisher is discovered (``--wait-for-subscribers 1``), so no replay publishes
    while the others still load (a busy machine can cost a reliable replay its last message:
    seen with the one-at-a-time version of this test too, with both cores kept busy)."""
    from ros_harness import RosHarness

    ros = RosHarness()
    try:
        runs = {}
        for kind in LAYOUTS:
            bag, n = _layouts(tmp_path_factory.mktemp(kind), kind)
            topic, out = ("/joint_states" if kind.startswith("rosbags") else "/a"), f"/out_{kind}"
            proc = ros.start(CLI, args=["replay", str(bag), "--topics", topic, "--remap",
                                        f"{topic}:={out}", "--rate", "4",
                                        "--wait-for-subscribers", "1", "--wait-timeout", "90",
                                        # every message counted: wait for the acknowledgements
                                        # (auto would not: /out_* feeds no learner)
                                        "--wait-for-acked", "always"])
            runs[kind] = (proc, out, n)
        ros.wait_for(lambda: all(ros.node.get_publishers_info_by_topic(out)
                                 for _, out, _ in runs.values()), 60, "every replay's publisher")
        probes = {kind: Probe(ros, {out: JointState}) for kind, (_, out, _) in runs.items()}
        end = time.monotonic() + 60  # each test below names a replay that did not end
        while any(p.alive() for p, _, _ in runs.values()) and time.monotonic() < end:
            ros.spin_for(0.05)
        return {kind: (proc.proc.poll(), proc.log(), probes[kind].count(out), n)
                for kind, (proc, out, n) in runs.items()}
    finally:
        ros.close()


@pytest.mark.dds
@pytest.mark.parametrize("kind", LAYOUTS)
def test_bags_of_other_writers_and_layouts_replay(layout_replays, kind):
    code, log, heard, n = layout_replays[kind]
    assert code == 0, log
    assert heard == n > 10
    if kind == "truncated":
        assert "warning" in log.lower() and "cut off" in log


# ------------------------------------------------------------------------------------------------
# the learner fed from a replayed bag
# ------------------------------------------------------------------------------------------------
@pytest.mark.dds
def test_the_learner_fed_from_a_replayed_bag_behaves_as_when_fed_from_the_sim(ros, live_run):
    """A live run (sim + cmd_delay 0.037 + learner + recorder, 9 s: conftest's ``live_run``,
    shared with test_learn_from_bag) is recorded; its
    ``joint_states`` and ``actuation_echo`` are replayed into a fresh learner_node with the same
    parameters and seed (its own commands go nowhere; the echoes still match them, since
    commands carry the observation stamps).

    What is compared, and why: the learner's outputs that depend only on its inputs, not on
    the plant it controls.

    (1) The control-delay estimates (one per observation, the running median of the echoed
    delays of the learner's commands): as time series, in blocks of 50 estimates (2.5 s), the
    block medians must agree within 0.5 ms, and at least 80 % of the estimates must be
    bit-identical. Not every single estimate: when an echo and a state arrive within about a
    millisecond — or while a learner starts up (its first observation loads the jitted
    kernels) — its executor may take them in either order, live and replayed alike. That moves
    one sample one observation earlier or later, or, at an episode's end, in or out of the
    window for the next ``delay_window`` estimates; with the delay spread of a loaded machine
    single estimates then differ by up to a few ms (measured: 0–10 % of them per run). The
    number of estimates may differ by one (the first echo taken after the second state).
    (2) The episodes: the same number with the same returns (a return is a function of the
    observed states only).
    (3) No input dropped, every replayed state received, and no more missed observations than
    the recording itself has gaps (its diagnostics): the bag's messages are accepted as the
    sim's are (valid, strictly increasing stamps).

    Not compared: weights and commands — the same seed makes them coincide while the event
    order does, but nothing guarantees that order; learn-from-bag's test checks learning
    exactly.
    """
    run = live_run
    with open_bag(run.bag) as r:
        live_delays = [float(np.frombuffer(m.data[4:12], "<f8")[0])
                       for m in r.messages(["/learner/control_delay"])]
        live_returns = [float(np.frombuffer(m.data[4:12], "<f8")[0])
                        for m in r.messages(["/learner/episode_return"])]
        n_states = r.topics[GATED["joint_states"]].message_count
    assert len(live_returns) >= 2 and len(live_delays) > 100
    with open_bag(run.bag) as r:
        stamps = np.sort([int.from_bytes(m.data[4:8], "little") * NS
                          + int.from_bytes(m.data[8:12], "little")
                          for m in r.messages([GATED["joint_states"]])])
    gaps = np.diff(stamps) / NS
    recorded_gaps = int(np.maximum(np.round(gaps[gaps > 0.075] / 0.05) - 1, 0).sum())
    delays: list[float] = []
    returns: list[float] = []
    diagnostics: list[dict] = []
    node = ros.node
    node.create_subscription(Float64, "/replayed/learner/control_delay",
                             lambda m: delays.append(m.data), QoSProfile(depth=1000))
    node.create_subscription(Float64, "/replayed/learner/episode_return",
                             lambda m: returns.append(m.data), QoSProfile(depth=100))

    from diagnostic_msgs.msg import DiagnosticArray

    def on_diag(msg) -> None:
        for st in msg.status:
            if st.name == "/replayed/learner_node: learner":
                diagnostics.append({kv.key: kv.value for kv in st.values})

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, QoSProfile(depth=100))
    spec = NodeSpec("learner_node", "learner_node", config_dir() / "learner_node.yaml",
                    {"seed": 7, "reset_service": ""} | LIVE_PARAMETERS,
                    {"command": "command_undelayed"})
    learner = ros.start("delay_rl_ros.nodes.learner_node",
                        ros_args=spec.ros_args() + ["-r", "__ns:=/replayed"])
    replay = ros.start(CLI, args=[
        "replay", str(run.bag), "--topics", GATED["joint_states"], GATED["actuation_echo"],
        "--remap", f"{GATED['joint_states']}:=/replayed/joint_states",
        f"{GATED['actuation_echo']}:=/replayed/actuation_echo", "--wait-for-subscribers", "1"])
    ros.wait_for(lambda: not replay.alive(), 60, "the end of the replay")
    assert replay.proc.returncode == 0, replay.log()
    ros.wait_for(lambda: diagnostics and int(diagnostics[-1]["received"]) == n_states, 10,
                 "the replayed learner's diagnostics after the last state")
    assert learner.alive()
    d = diagnostics[-1]
    assert int(d["dropped_inputs"]) == 0, d
    assert int(d["missed_observations"]) == recorded_gaps, (d, recorded_gaps)
    assert int(d["episodes"]) == len(live_returns)
    assert returns == live_returns
    mine, live = np.array(delays), np.array(live_delays)
    assert abs(mine.size - live.size) <= 1, (mine.size, live.size)
    n = min(mine.size, live.size)
    mine, live = mine[-n:], live[-n:]  # both end with the last state
    same = np.abs(mine - live)
    blocks = [(np.median(mine[i:i + 50]), np.median(live[i:i + 50])) for i in range(0, n, 50)]
    worst = max(abs(a - b) for a, b in blocks)
    assert worst <= 0.0005, (worst, blocks)
    assert (same == 0).mean() >= 0.8, np.flatnonzero(same)
    os.killpg(learner.proc.pid, signal.SIGINT)
    assert learner.proc.wait(10) == 0
    print(f"replayed {n_states} states, {n} estimates, {int((same > 0).sum())} differ (max "
          f"{same.max() * 1e3:.3f} ms), block medians within {worst * 1e3:.3f} ms")


# ------------------------------------------------------------------------------------------------
# command topics (issue 19 §5)
# ------------------------------------------------------------------------------------------------
def _real_arm_bag(folder: Path) -> None:
    """What the recorder takes on a real arm: states, the learner's commands, the commands
    the effort controller got, and a namespaced controller's commands."""
    with BagWriter(folder) as w:
        rel = [qos_profile_dict("unknown", 0, "reliable", "volatile")]
        chans = {name: w.add_topic(name, kind, qos_profiles=rel) for name, kind in (
            ("/joint_states", "sensor_msgs/msg/JointState"),
            ("/command", "sensor_msgs/msg/JointState"),
            ("/command_undelayed", "sensor_msgs/msg/JointState"),
            ("/effort_controller/commands", "std_msgs/msg/Float64MultiArray"),
            ("/arm1/forward_controller/commands", "std_msgs/msg/Float64MultiArray"),
            ("/learner/episode_return", "std_msgs/msg/Float64"))}
        for i in range(5):
            t = T0 + i * 50_000_000
            js = encode_joint_state(t, ("joint1", "joint2"), (0.1, 0.2), (0.0, 0.0), ())
            for name, ch in chans.items():
                data = encode_float64(1.0) if name.endswith("return") else js
                w.write(ch, data, t)


# (replay_schedule's predicate, topic, type, its answer): which topics the replay takes for
# commands, and which for the learner's inputs (those whose acknowledgements it waits for by
# default, issue 29 §1)
TOPIC_CASES = [
    ("is_command_topic", "/command", "sensor_msgs/msg/JointState", True),
    ("is_command_topic", "/ns/command_undelayed", "sensor_msgs/msg/JointState", True),
    ("is_command_topic", "/effort_controller/commands", "std_msgs/msg/Float64MultiArray", True),
    ("is_command_topic", "/x/joint_trajectory_controller/joint_trajectory",
     "trajectory_msgs/msg/JointTrajectory", True),
    ("is_command_topic", "/anything", "trajectory_msgs/JointTrajectory", True),
    ("is_command_topic", "/joint_states", "sensor_msgs/msg/JointState", False),
    ("is_command_topic", "/actuation_echo", "sensor_msgs/msg/TimeReference", False),
    ("is_command_topic", "/learner/command_delay", "std_msgs/msg/Float64", False),
    ("is_command_topic", "/commander/status", "std_msgs/msg/String", False),
    ("is_learner_input", "/joint_states", "sensor_msgs/msg/JointState", True),
    ("is_learner_input", "/replayed/joint_states", "sensor_msgs/JointState", True),
    ("is_learner_input", "/arm1/actuation_echo", "sensor_msgs/msg/TimeReference", True),
    ("is_learner_input", "/joint_states", "std_msgs/msg/Float64", False),
    ("is_learner_input", "/actuation_echo", "sensor_msgs/msg/JointState", False),
    ("is_learner_input", "/learner/control_delay", "std_msgs/msg/Float64", False),
    ("is_learner_input", "/a", "sensor_msgs/msg/JointState", False),
]


@pytest.mark.parametrize(("predicate", "name", "kind", "expected"), TOPIC_CASES)
def test_command_topics_and_learner_inputs_are_recognised(predicate, name, kind, expected):
    from delay_rl_ros.analysis import replay_schedule

    assert bool(getattr(replay_schedule, predicate)(name, kind)) is expected


def test_replay_leaves_commands_out_unless_included(tmp_path, capsys):
    bag = tmp_path / "arm"
    _real_arm_bag(bag)
    with open_bag(bag) as r:
        topics = r.topics
    assert [p.name for p in plan_topics(topics, ReplayOptions())] == [
        "/joint_states", "/learner/episode_return"]
    # naming a command topic is not enough: it takes --include-commands
    assert [p.name for p in plan_topics(topics, ReplayOptions(topics=("/command",
                                                                      "/joint_states")))] \
        == ["/joint_states"]
    assert len(plan_topics(topics, ReplayOptions(include_commands=True))) == 6
    assert cli_main(["replay", str(bag), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "/effort_controller/commands" not in out.split("not replayed")[0]
    assert ("not replayed (commands; --include-commands to replay them): "
            "/arm1/forward_controller/commands, /command, /command_undelayed, "
            "/effort_controller/commands") in out
    assert cli_main(["replay", str(bag), "--dry-run", "--include-commands"]) == 0
    out = capsys.readouterr().out
    assert "/effort_controller/commands [std_msgs/msg/Float64MultiArray] 5 messages" in out
    assert "not replayed" not in out


def test_replaying_only_commands_is_refused_with_the_way_out(tmp_path):
    bag = tmp_path / "arm"
    _real_arm_bag(bag)
    r = subprocess.run([sys.executable, "-m", CLI, "replay", str(bag), "--topics",
                        "/effort_controller/commands"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "left out as commands: --include-commands" in r.stderr


@pytest.mark.dds
def test_the_node_publishes_no_command_unless_included(ros, tmp_path):
    """Over DDS: listeners on the bag's topics hear the states but no command; with
    --include-commands they hear the commands too."""
    from std_msgs.msg import Float64MultiArray

    bag = tmp_path / "arm"
    _real_arm_bag(bag)
    for include in (False, True):
        probe = Probe(ros, {"/joint_states": JointState, "/command": JointState})
        probe_c = Probe(ros, {"/effort_controller/commands": Float64MultiArray,
                              "/command_undelayed": JointState,
                              "/arm1/forward_controller/commands": Float64MultiArray,
                              "/learner/episode_return": Float64})
        proc = ros.start(CLI, args=["replay", str(bag), "--wait-for-subscribers", "1"]
                         + (["--include-commands"] if include else []))
        ros.wait_for(lambda p=proc: not p.alive(), 30, "the end of the replay")
        assert proc.proc.returncode == 0, proc.log()
        ros.wait_for(lambda p=probe: p.count("/joint_states") == 5, 10, "the states")
        if include:
            ros.wait_for(lambda p=probe_c: p.count("/effort_controller/commands") == 5, 10,
                         "the commands")
            assert probe.count("/command") == 5
        else:
            assert probe.count("/command") == 0
            assert probe_c.count("/effort_controller/commands") == 0
            assert ros.node.get_publishers_info_by_topic("/effort_controller/commands") == []
            assert "not replaying" in proc.log()
