"""Bag format: what BagWriter writes is a rosbag2-layout MCAP bag every independent reader reads.

ROS-free (no DDS). Readers checked: rosbags ``AnyReader`` (bag folder and bare .mcap, with its
type-hash check), ``mcap_ros2.reader.read_ros2_messages``, mcap's ``StreamReader`` (CRCs
validated) and seeking reader (summary), and our own reader. Also: schema text as rosbag2 builds
it, metadata.yaml v9, crash safety (abort, truncation, disk full), repair, bags written by
rosbags' Writer (MCAP and sqlite3), the topic filter, and the ``delay-rl bag`` command line on bad
input (subprocess: one line, exit 2, no traceback).
"""

from __future__ import annotations

import errno
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from cli_in_process import run_cli
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap_ros2.reader import read_ros2_messages
from msg_compare import plain
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from delay_rl_ros.bag import (
    BagError,
    BagWriteError,
    BagWriter,
    TopicFilter,
    message_definition,
    open_bag,
    qos_profile_dict,
    repair_bag,
    type_description_hash,
)
from delay_rl_ros.bag import writer as writer_module
from delay_rl_ros.bag.schema import SEPARATOR, interface_prefixes, qos_profiles_yaml

REPO = Path(__file__).resolve().parents[1]
TS = get_typestore(Stores.ROS2_JAZZY)
TYPES = ["sensor_msgs/msg/JointState", "sensor_msgs/msg/TimeReference", "std_msgs/msg/Float64",
         "std_msgs/msg/Float64MultiArray", "diagnostic_msgs/msg/DiagnosticArray",
         "std_msgs/msg/String"]
TOPICS = {"sensor_msgs/msg/JointState": "/joint_states",
          "sensor_msgs/msg/TimeReference": "/actuation_echo",
          "std_msgs/msg/Float64": "/learner/control_delay",
          "std_msgs/msg/Float64MultiArray": "/effort_controller/commands",
          "diagnostic_msgs/msg/DiagnosticArray": "/diagnostics",
          "std_msgs/msg/String": "/chatter"}


# ------------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------------


def msgtype(name):
    return TS.types[name]


def header(i: int, frame: str = ""):
    time_t = msgtype("builtin_interfaces/msg/Time")
    return msgtype("std_msgs/msg/Header")(stamp=time_t(sec=i, nanosec=7 * i), frame_id=frame)


def f64(values):
    return np.array(values, dtype=np.float64)


def sample(type_name: str, i: int):
    """Message i of a type; even i are the empty-array variants (the trailing-bytes trap)."""
    empty = i % 2 == 0
    if type_name == "sensor_msgs/msg/JointState":
        if empty:
            return msgtype(type_name)(header=header(i), name=[], position=f64([]), velocity=f64([]),
                                effort=f64([]))
        return msgtype(type_name)(header=header(i, "base"), name=["shoulder", "elbow"],
                            position=f64([0.1 * i, -0.2]), velocity=f64([1.5, i]),
                            effort=f64([0.25, -1.0]))
    if type_name == "sensor_msgs/msg/TimeReference":
        return msgtype(type_name)(header=header(i), time_ref=msgtype("builtin_interfaces/msg/Time")(
            sec=i, nanosec=3), source="" if empty else "sim_node")
    if type_name == "std_msgs/msg/Float64":
        return msgtype(type_name)(data=0.0 if empty else 0.001 * i - 3.0)
    if type_name == "std_msgs/msg/Float64MultiArray":
        layout_t = msgtype("std_msgs/msg/MultiArrayLayout")
        dim_t = msgtype("std_msgs/msg/MultiArrayDimension")
        if empty:
            return msgtype(type_name)(layout=layout_t(dim=[], data_offset=0), data=f64([]))
        return msgtype(type_name)(layout=layout_t(dim=[dim_t(label="joints", size=2, stride=2)],
                                            data_offset=0), data=f64([i, -i / 3.0]))
    if type_name == "diagnostic_msgs/msg/DiagnosticArray":
        if empty:
            return msgtype(type_name)(header=header(i), status=[])
        kv = msgtype("diagnostic_msgs/msg/KeyValue")
        st = msgtype("diagnostic_msgs/msg/DiagnosticStatus")(
            level=1, name="learner", message="ok", hardware_id="",
            values=[kv(key="dropped", value=str(i)), kv(key="tau", value="0.74")])
        return msgtype(type_name)(header=header(i), status=[st])
    if type_name == "std_msgs/msg/String":
        return msgtype(type_name)(data="" if empty else f"message {i} äö")
    raise AssertionError(type_name)


def write_sample_bag(folder: Path, per_type: int = 30, **kwargs) -> list[tuple]:
    """All six types interleaved; returns [(topic, type, log_ns, pub_ns, msg)] in write order."""
    written = []
    with BagWriter(folder, **kwargs) as w:
        channels = {}
        for t in TYPES:
            qos = [qos_profile_dict(reliability="best_effort" if "Joint" in t else "reliable")]
            channels[t] = w.add_topic(TOPICS[t], t, qos_profiles=qos)
        log = 1_700_000_000_000_000_000
        for i in range(per_type):
            for t in TYPES:
                log += 1_000_000
                msg = sample(t, i)
                w.write(channels[t], TS.serialize_cdr(msg, t), log, log - 250_000, i)
                written.append((TOPICS[t], t, log, log - 250_000, msg))
    return written


def mcap_file(folder: Path) -> Path:
    return folder / f"{folder.name}_0.mcap"


def write_torn_bag(folder: Path) -> Path:
    """A sample bag whose file is cut inside its first chunk, without metadata: no readable
    message; returns the cut file."""
    write_sample_bag(folder, per_type=40, compression="none", max_cache_messages=1000)
    path = mcap_file(folder)
    with open(path, "rb") as fh:
        first = min(c.chunk_start_offset for c in make_reader(fh).get_summary().chunk_indexes)
    path.write_bytes(path.read_bytes()[:first + 100])
    (folder / "metadata.yaml").unlink()
    return path


def anyreader_messages(paths: list[Path]) -> list[tuple]:
    with AnyReader(paths) as reader:
        return [(c.topic, c.msgtype, t, plain(reader.deserialize(raw, c.msgtype)))
                for c, t, raw in reader.messages()]


def expected(written: list[tuple]) -> list[tuple]:
    return [(topic, typ, log, plain(msg)) for topic, typ, log, _pub, msg in written]


# ------------------------------------------------------------------------------------------------
# schema text, hashes, QoS text
# ------------------------------------------------------------------------------------------------
def _msg_text(type_name: str) -> str:
    pkg, _, name = type_name.split("/")
    for prefix in interface_prefixes():
        path = prefix / "share" / pkg / "msg" / f"{name}.msg"
        if path.is_file():
            return path.read_text()
    raise AssertionError(f"{type_name} not installed")


def test_schema_text_is_rosbag2s_concatenation():
    enc, text = message_definition("sensor_msgs/msg/JointState")
    assert enc == "ros2msg"
    assert text == (_msg_text("sensor_msgs/msg/JointState")
                    + "\n" + SEPARATOR + "MSG: std_msgs/Header\n" + _msg_text("std_msgs/msg/Header")
                    + "\n" + SEPARATOR + "MSG: builtin_interfaces/Time\n"
                    + _msg_text("builtin_interfaces/msg/Time"))
    # Depth first, dependencies sorted, each type once.
    _, diag = message_definition("diagnostic_msgs/msg/DiagnosticArray")
    names = [line[5:] for line in diag.splitlines() if line.startswith("MSG: ")]
    assert names == ["diagnostic_msgs/DiagnosticStatus", "diagnostic_msgs/KeyValue",
                     "std_msgs/Header", "builtin_interfaces/Time"]
    _, tref = message_definition("sensor_msgs/TimeReference")  # short form accepted too
    assert [line[5:] for line in tref.splitlines() if line.startswith("MSG: ")] == \
        ["builtin_interfaces/Time", "std_msgs/Header"]


@pytest.mark.parametrize("type_name", TYPES)
def test_schema_parses_to_the_installed_types_and_hash(type_name):
    _, text = message_definition(type_name)
    parsed = get_types_from_msg(text, type_name)
    for name, fields in parsed.items():
        assert TS.fielddefs[name] == fields, name
    store = get_typestore(Stores.EMPTY)
    store.register(parsed)
    assert type_description_hash(type_name).startswith("RIHS01_")
    assert store.hash_rihs01(type_name) == type_description_hash(type_name)


def test_unknown_type_and_bad_name():
    with pytest.raises(LookupError):
        message_definition("no_such_pkg/msg/Nothing")
    with pytest.raises(ValueError):
        message_definition("not a type")
    assert type_description_hash("no_such_pkg/msg/Nothing") == ""


def test_qos_profiles_yaml_is_rosbag2_v9_text():
    text = qos_profiles_yaml([qos_profile_dict(reliability="BEST_EFFORT",
                                               deadline_ns=1_500_000_000)])
    assert text.startswith("- history: unknown\n  depth: 0\n  reliability: best_effort\n"
                           "  durability: volatile\n  deadline:\n    sec: 1\n    nsec: 500000000\n"
                           "  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n")
    assert text.endswith("avoid_ros_namespace_conventions: false")
    assert qos_profiles_yaml([]) == "[]"


# ------------------------------------------------------------------------------------------------
# round trip through every reader
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_every_reader_reads_every_message(tmp_path, compression):
    bag = tmp_path / "roundtrip"
    written = write_sample_bag(bag, compression=compression, max_cache_messages=40)
    want = expected(written)
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "roundtrip_0.mcap"]

    # rosbags, folder (metadata.yaml + type-hash check) and bare file
    assert anyreader_messages([bag]) == want
    assert anyreader_messages([mcap_file(bag)]) == want

    # mcap-ros2-support
    got = [(m.channel.topic, m.schema.name, m.log_time_ns, m.publish_time_ns, plain(m.ros_msg))
           for m in read_ros2_messages(str(mcap_file(bag)))]
    assert got == [(t, ty, log, pub, plain(msg)) for t, ty, log, pub, msg in written]

    # mcap: streaming with CRC validation, and the summary of the seeking reader
    with open(mcap_file(bag), "rb") as fh:
        records = list(StreamReader(fh, validate_crcs=True).records)
    assert sum(type(r).__name__ == "Message" for r in records) == len(written)
    with open(mcap_file(bag), "rb") as fh:
        reader = make_reader(fh)
        header = reader.get_header()
        summary = reader.get_summary()
        meta = dict(reader.iter_metadata().__next__().metadata)
    assert (header.profile, summary.statistics.message_count) == ("ros2", len(written))
    assert len(summary.chunk_indexes) >= 4
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    for c in summary.channels.values():
        assert c.metadata["topic_type_hash"].startswith("RIHS01_")
        profiles = yaml.safe_load(c.metadata["offered_qos_profiles"])
        assert profiles[0]["reliability"] == ("best_effort" if c.topic == "/joint_states"
                                              else "reliable")
    inner = yaml.safe_load(meta["serialized_metadata"])
    assert inner["message_count"] == len(written) and inner["version"] == 9

    # ours
    with open_bag(bag) as r:
        assert r.indexed and not r.truncated and r.message_count == len(written)
        msgs = list(r.messages())
        assert [(m.topic, m.type, m.log_time_ns, m.publish_time_ns, plain(r.decode(m)))
                for m in msgs] == [(t, ty, log, pub, plain(msg)) for t, ty, log, pub, msg in
                                   written]
        assert [m.sequence for m in msgs] == [i for i in range(30) for _ in TYPES]
        assert {n: t.message_count for n, t in r.topics.items()} == {t: 30 for t in
                                                                      TOPICS.values()}
        assert list(r.messages(topics=["/chatter"], start_ns=msgs[6].log_time_ns,
                               stop_ns=msgs[18].log_time_ns)) == \
            [m for m in msgs[6:18] if m.topic == "/chatter"]


def test_metadata_yaml_is_jazzy_version_9(tmp_path):
    bag = tmp_path / "meta"
    written = write_sample_bag(bag, per_type=3)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["ros_distro"] == "jazzy" and info["custom_data"] is None
    assert info["relative_file_paths"] == ["meta_0.mcap"]
    assert info["message_count"] == len(written) == info["files"][0]["message_count"]
    logs = [w[2] for w in written]
    assert info["starting_time"]["nanoseconds_since_epoch"] == min(logs)
    assert info["duration"]["nanoseconds"] == max(logs) - min(logs)
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    js = topics["/joint_states"]
    assert js["message_count"] == 3
    assert js["topic_metadata"]["type"] == "sensor_msgs/msg/JointState"
    assert js["topic_metadata"]["offered_qos_profiles"][0]["reliability"] == "best_effort"
    assert js["topic_metadata"]["type_description_hash"] == \
        type_description_hash("sensor_msgs/msg/JointState")
    text = (bag / "metadata.yaml").read_text()
    assert "custom_data: ~" in text and "    - topic_metadata:" in text


# ------------------------------------------------------------------------------------------------
# crash safety
# ------------------------------------------------------------------------------------------------
class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _string_bytes(i: int) -> bytes:
    return TS.serialize_cdr(msgtype("std_msgs/msg/String")(data=f"m{i}"), "std_msgs/msg/String")


def test_commit_is_time_based_and_an_abort_keeps_every_committed_message(tmp_path):
    clock = FakeClock()
    bag = tmp_path / "crash"
    w = BagWriter(bag, flush_period=0.5, clock=clock)
    ch = w.add_topic("/chatter", "std_msgs/msg/String")
    for i in range(100):           # 100 messages over 0.99 s, 10 ms apart
        clock.t = i * 0.01
        w.write(ch, _string_bytes(i), 10**9 + i * 10**7)
    assert w.committed_count == 51  # committed when the chunk turned 0.5 s old (message 50)
    clock.t = 1.2
    assert w.maybe_flush() is True  # the timer path: the open chunk (messages 51..99) is 0.7 s old
    assert w.committed_count == 100
    for i in range(100, 130):
        clock.t = 1.2 + (i - 99) * 0.01
        w.write(ch, _string_bytes(i), 10**9 + i * 10**7)
    w.abort()                       # SIGKILL: no summary, no metadata.yaml, open chunk lost
    assert not (bag / "metadata.yaml").exists()
    path = mcap_file(bag)
    with open_bag(bag) as r:        # folder without metadata.yaml
        assert not r.indexed and not r.truncated and r.message_count == 100
        assert [r.decode(m).data for m in r.messages()] == [f"m{i}" for i in range(100)]
    # The file is a complete MCAP without index: streaming and rosbags readers take it as is.
    with open(path, "rb") as fh:
        assert sum(type(x).__name__ == "Message" for x in StreamReader(fh).records) == 100
    assert len(anyreader_messages([path])) == 100
    report = repair_bag(bag)
    assert report.message_count == 100 and report.metadata_path == bag / "metadata.yaml"
    assert len(anyreader_messages([bag])) == 100
    with open(path, "rb") as fh:
        assert make_reader(fh).get_summary().statistics.message_count == 100


def test_truncated_file_is_read_as_far_as_valid_and_repaired(tmp_path):
    bag = tmp_path / "cut"
    written = write_sample_bag(bag, per_type=40, max_cache_messages=30, compression="zstd")
    path = mcap_file(bag)
    data = path.read_bytes()
    with open(path, "rb") as fh:
        chunks = sorted(make_reader(fh).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    # Cut in the middle of the 5th chunk: exactly the first 4 chunks (120 messages) survive.
    cut = chunks[4].chunk_start_offset + chunks[4].chunk_length // 2
    path.write_bytes(data[:cut])
    (bag / "metadata.yaml").unlink()
    with open_bag(path) as r:
        assert r.truncated and not r.indexed and r.message_count == 120
        got = [(m.topic, m.log_time_ns, plain(r.decode(m))) for m in r.messages()]
    assert got == [(t, log, plain(msg)) for t, _ty, log, _p, msg in written[:120]]
    with pytest.raises(Exception):  # noqa: B017 - rosbags cannot read a file without footer
        anyreader_messages([path])
    report = repair_bag(bag)
    assert report.files[0].action == "rewritten" and report.files[0].messages == 120
    assert report.files[0].dropped_tail_bytes == cut - chunks[4].chunk_start_offset
    assert anyreader_messages([bag]) == expected(written[:120])
    with open(path, "rb") as fh:
        s = make_reader(fh).get_summary()
    assert s.statistics.message_count == 120 and s.chunk_indexes
    with open_bag(bag) as r:
        assert r.indexed and not r.truncated and r.message_count == 120


def test_file_cut_inside_its_first_chunk_is_an_empty_bag_repaired_only_by_force(tmp_path):
    bag = tmp_path / "torn"
    write_torn_bag(bag)
    with open_bag(bag) as r:
        assert r.truncated and r.message_count == 0 and list(r.messages()) == []
    with pytest.raises(BagError, match="would keep 0 messages"):
        repair_bag(bag)  # it would keep nothing and drop the torn chunk
    assert repair_bag(bag, force=True).message_count == 0
    with open_bag(bag) as r:
        assert r.indexed and r.message_count == 0


def test_disk_full_keeps_what_was_committed(tmp_path, monkeypatch):
    bag = tmp_path / "full"
    clock = FakeClock()
    w = BagWriter(bag, max_cache_messages=10, clock=clock)
    ch = w.add_topic("/chatter", "std_msgs/msg/String")
    for i in range(25):
        w.write(ch, _string_bytes(i), 10**9 + i)
    assert w.committed_count == 20

    def full(fd, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(writer_module, "_os_write", full)
    with pytest.raises(BagWriteError) as err:
        for i in range(25, 40):
            w.write(ch, _string_bytes(i), 10**9 + i)
    text = str(err.value)
    assert "\n" not in text and "No space left on device" in text and str(mcap_file(bag)) in text
    assert "20 messages" in text
    monkeypatch.undo()
    with pytest.raises(BagWriteError):
        w.close()
    assert len(anyreader_messages([mcap_file(bag)])) == 20
    assert len(anyreader_messages([bag])) == 20  # metadata.yaml written for what was committed
    with open_bag(bag) as r:
        assert r.message_count == 20


def test_unwritable_or_occupied_output_is_a_clear_error(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    for target in (blocker / "bag", Path("/proc/delay_rl_no_such_dir/bag")):
        with pytest.raises(BagWriteError) as err:
            BagWriter(target)
        assert str(target) in str(err.value) and "\n" not in str(err.value)
    occupied = tmp_path / "occupied"
    occupied.mkdir()
    (occupied / "x").write_text("x")
    with pytest.raises(BagWriteError, match="not empty"):
        BagWriter(occupied)


# ------------------------------------------------------------------------------------------------
# bags written by rosbags
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bags_written_by_rosbags_are_read(tmp_path, storage):
    from rosbags.rosbag2 import StoragePlugin, Writer

    bag = tmp_path / f"rosbags_{storage}"
    written = []
    with Writer(bag, version=9, storage_plugin=getattr(StoragePlugin, storage.upper())) as w:
        conns = {t: w.add_connection(TOPICS[t], t, typestore=TS) for t in TYPES}
        ts = 1_000
        for i in range(6):
            for t in TYPES:
                ts += 10
                msg = sample(t, i)
                w.write(conns[t], ts, TS.serialize_cdr(msg, t))
                written.append((TOPICS[t], t, ts, plain(msg)))
    targets = [bag] + sorted(bag.glob("*.mcap")) + sorted(bag.glob("*.db3"))
    for target in targets:
        with open_bag(target) as r:
            assert r.storage_identifier == storage
            assert r.message_count == len(written)
            assert {n: (t.type, t.message_count) for n, t in r.topics.items()} == \
                {TOPICS[t]: (t, 6) for t in TYPES}
            got = [(m.topic, m.type, m.log_time_ns, plain(r.decode(m))) for m in r.messages()]
            assert got == written


# ------------------------------------------------------------------------------------------------
# topic filter
# ------------------------------------------------------------------------------------------------
def test_topic_filter_rules():
    every = TopicFilter()
    assert every("/joint_states") and every("/rosout") and not every("/a/_hidden")
    assert TopicFilter(include_hidden=True)("/a/_hidden")
    chosen = TopicFilter(topics=["/joint_states", "/a/_hidden"], regex=r"^/learner/")
    assert chosen("/joint_states") and chosen("/learner/control_delay") and chosen("/a/_hidden")
    assert not chosen("/rosout")
    excl = TopicFilter(regex="state", exclude_regex=r"^/(rosout|parameter_events)$")
    assert excl("/joint_states") and not excl("/rosout") and not excl("/chatter")
    assert not TopicFilter(topics=["/rosout"], exclude_regex="rosout")("/rosout")
    with pytest.raises(ValueError, match="topic_regex"):
        TopicFilter(regex="(")


# ------------------------------------------------------------------------------------------------
# bad input: library errors and the command line
# ------------------------------------------------------------------------------------------------
def _bad_inputs(tmp_path: Path) -> dict[str, Path]:
    good = tmp_path / "good"
    write_sample_bag(good, per_type=2)
    raw = mcap_file(good).read_bytes()
    cases = {
        "empty": tmp_path / "empty.mcap",
        "text": tmp_path / "notes.mcap",
        "header_cut": tmp_path / "header_cut.mcap",
        "garbage": tmp_path / "garbage.mcap",
        "missing": tmp_path / "does_not_exist",
        "no_bag_folder": tmp_path / "empty_folder",
    }
    cases["empty"].write_bytes(b"")
    cases["text"].write_text("this is not a bag\n" * 20)
    cases["header_cut"].write_bytes(raw[:12])
    header_end = 17 + int.from_bytes(raw[9:17], "little")
    cases["garbage"].write_bytes(raw[:header_end] + np.random.default_rng(1).bytes(4000))
    cases["no_bag_folder"].mkdir()
    return cases


def test_bad_input_is_a_one_line_bag_error(tmp_path):
    for name, path in _bad_inputs(tmp_path).items():
        with pytest.raises(BagError) as err:
            open_bag(path)
        assert "\n" not in str(err.value) and str(path) in str(err.value), name
        with pytest.raises(BagError):
            repair_bag(path)


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "delay_rl_ros.cli.main", "bag", *args],
                          capture_output=True, text=True, cwd=REPO, timeout=60)


@pytest.mark.parametrize("action", ["info", "repair"])
def test_cli_bad_input_exit_2_one_line(tmp_path, action):
    for name, path in _bad_inputs(tmp_path).items():
        if name == "no_bag_folder" and action == "repair":
            continue  # same code path as for info; keep the subprocess count down
        # one case in a real process, the others in this one (cli_in_process)
        real = (action, name) == ("info", "empty")
        proc = _cli(action, str(path)) if real else run_cli("bag", action, str(path))
        assert proc.returncode == 2, (name, proc.stdout, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and str(path) in lines[0], (name, proc.stderr)
        assert "Traceback" not in proc.stderr + proc.stdout


def test_cli_info_and_repair_on_good_cut_and_corrupt_bags(tmp_path):
    bag = tmp_path / "cli"
    write_sample_bag(bag, per_type=20, max_cache_messages=30)
    proc = _cli("info", str(bag))
    assert proc.returncode == 0 and "Messages:            120" in proc.stdout
    assert "Topic: /joint_states | Type: sensor_msgs/msg/JointState | Count: 20" in proc.stdout
    assert "complete" in proc.stdout

    # A chunk with a flipped byte: `info --verify` refuses, `repair` drops just that chunk.
    path = mcap_file(bag)
    with open(path, "rb") as fh:
        chunk = sorted(make_reader(fh).get_summary().chunk_indexes,
                       key=lambda c: c.chunk_start_offset)[1]
    data = bytearray(path.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length - 20] ^= 0xFF
    path.write_bytes(bytes(data[:len(data) - 300]))  # and cut off the summary
    proc = _cli("info", "--verify", str(bag))
    assert proc.returncode == 2 and "corrupt" in proc.stderr and "Traceback" not in proc.stderr
    proc = _cli("repair", str(bag))
    assert proc.returncode == 0, proc.stderr
    assert "90 messages kept" in proc.stdout and "skipped corrupt chunk" in proc.stdout
    proc = _cli("info", "--json", str(bag))
    assert proc.returncode == 0
    assert '"indexed": true' in proc.stdout and '"message_count": 90' in proc.stdout
