"""``delay-rl analyze``: the summary's numbers against a run whose defects are known (issue 5 §3).

ROS-free. ``simulate_stack`` records a run with states the recorder lost, states that reached it
late, echoes that were lost and jittered delays; the summary must count exactly those, give the
echoed delay and the episodes, and write summary.json and the four figures. Also: the fast CDR
decoders agree with rosbags (the bag's own definitions) and fall back to them, the committed
sample bag and bags written by rosbags' Writer analyse, and bad input (corrupt, truncated,
empty, non-MCAP) is one line and exit 2; the time axes start at the first message with a clock.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_learn_from_bag import (
    BAD_INPUT_KINDS,
    SAMPLE,
    assert_bad_input_exits_2_in_one_line,
    write_rosbags_bag,
)

from delay_rl_ros.analysis import cdr, read_run
from delay_rl_ros.analysis.analyze import FIGURES, analyze_bag, format_summary
from delay_rl_ros.bag import open_bag
from delay_rl_ros.bench.speed.bags import simulate_stack
from delay_rl_ros.cli.main import main as cli_main

PNG = b"\x89PNG\r\n\x1a\n"


def test_fast_cdr_agrees_with_rosbags_and_falls_back():
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    js = cdr.encode_joint_state(12 * 10**9 + 345, ("a", "bcd"), (1.5, -2.0), (0.25, 3.0), (),
                            frame_id="base")
    m = ts.deserialize_cdr(js, "sensor_msgs/msg/JointState")
    d = cdr.decode_joint_state(js)
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (12, 345)
    assert d.stamp_ns == 12 * 10**9 + 345 and d.frame_id == m.header.frame_id == "base"
    assert d.name == tuple(m.name) and d.position == tuple(m.position)
    assert d.velocity == tuple(m.velocity) and d.effort == () == tuple(m.effort)
    tr = cdr.encode_time_reference(7 * 10**9 + 1, 6 * 10**9 + 2, "sim_node")
    m = ts.deserialize_cdr(tr, "sensor_msgs/msg/TimeReference")
    assert cdr.decode_time_reference(tr) == (7 * 10**9 + 1, 6 * 10**9 + 2, m.source)
    assert cdr.decode_float64(cdr.encode_float64(0.037)) == 0.037
    assert len(js) % 4 == 0 and len(tr) % 4 == 0  # as DDS carries (and a recorder stores) them
    # rosbags' own serialization decodes the same way
    msg = ts.types["sensor_msgs/msg/JointState"](
        header=ts.types["std_msgs/msg/Header"](
            stamp=ts.types["builtin_interfaces/msg/Time"](sec=3, nanosec=4), frame_id=""),
        name=["x", "y"], position=np.array([1.0, 2.0]), velocity=np.array([3.0, 4.0]),
        effort=np.array([5.0, 6.0]))
    d = cdr.decode_joint_state(bytes(ts.serialize_cdr(msg, "sensor_msgs/msg/JointState")))
    assert d.position == (1.0, 2.0) and d.effort == (5.0, 6.0) and d.stamp_ns == 3 * 10**9 + 4
    big_endian = b"\x00\x00" + js[2:]
    with pytest.raises(cdr.CdrError):
        cdr.decode_joint_state(big_endian)
    with pytest.raises(cdr.CdrError):
        cdr.decode_joint_state(js[:30])


def test_read_run_falls_back_to_the_bags_definitions(tmp_path):
    """A big-endian payload (valid CDR, not what our fast path reads) is decoded by rosbags."""
    from rosbags.typesys import Stores, get_typestore

    from delay_rl_ros.bag import BagWriter

    ts = get_typestore(Stores.ROS2_JAZZY)
    t = ts.types
    msg = t["sensor_msgs/msg/JointState"](
        header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](
            sec=10, nanosec=5), frame_id=""), name=["joint1", "joint2"],
        position=np.array([0.1, 0.2]), velocity=np.array([0.3, 0.4]), effort=np.array([]))
    data = bytes(ts.serialize_cdr(msg, "sensor_msgs/msg/JointState", little_endian=False))
    with BagWriter(tmp_path / "be") as w:
        ch = w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        w.write(ch, data, 10 * 10**9 + 5)
    with open_bag(tmp_path / "be") as r:
        run = read_run(r)
    assert run.slow_decodes == 1
    np.testing.assert_array_equal(run.js_x[0], [0.1, 0.2, 0.3, 0.4])


@pytest.fixture(scope="module")
def defective(tmp_path_factory):
    folder = tmp_path_factory.mktemp("analyze") / "run"
    sim = simulate_stack(folder, 60.0, seed=5, jitter=0.004, echo_drop=0.02,
                         late_joint_states=0.01, record_drop={"/joint_states": 0.02})
    out = folder.parent / "out"
    return sim, analyze_bag(folder, out), out


def test_summary_counts_the_known_defects(defective):
    sim, s, _out = defective
    lost = sim.dropped_by_recorder["/joint_states"]
    assert lost >= 5 and sim.late_states >= 3 and sim.echoes_dropped >= 5
    topics = {t["name"]: t for t in s["topics"]}
    js = s["joint_states"]
    assert js["count"] == 1201 - lost == topics["/joint_states"]["count"]
    assert topics["/joint_states"]["sequence_gaps"] == lost
    assert js["missing"] == lost and js["gaps"] >= 1 and js["duplicate_stamps"] == 0
    assert js["late"] == sim.late_states and 0 < js["out_of_order"] <= sim.late_states
    assert topics["/command_undelayed"]["sequence_gaps"] == 0
    assert s["echoes"]["missing"] == sim.echoes_dropped and s["echoes"]["late"] == 0
    delays = np.array(sim.true_delays)
    assert s["echoes"]["delay_ms"]["p50"] == pytest.approx(np.median(delays) * 1e3, abs=0.5)
    assert s["echoes"]["delay_ms"]["max"] <= 41.0 and s["echoes"]["delay_ms"]["min"] >= 33.0
    assert s["echoes"]["tau"]["p50"] == pytest.approx(0.74, abs=0.02)
    # The learner ignores no state here: the states without a command are the episodes' final
    # ones (the node sends nothing for s_T) that the recorder kept, the commands without a state
    # those answering a state the recorder lost; both miss the finals it lost.
    cmd = s["commands"]
    assert 0 < cmd["states_without_command"] <= sim.learner.episode
    assert cmd["commands_without_state"] - cmd["states_without_command"] == \
        lost - sim.learner.episode
    assert s["episodes"]["count"] == sim.learner.episode
    assert s["learner_estimate"]["abs_error_ms"]["p50"] < 0.5
    assert s["settings"]["control_period"] == pytest.approx(0.05)
    learner_diagnostics = s["diagnostics"]["/learner_node: learner"]
    assert learner_diagnostics["lost_commands"] == str(sim.learner.lost_commands)


def test_summary_json_and_figures_are_written(defective):
    _sim, s, out = defective
    assert json.loads((out / "summary.json").read_text()) == json.loads(json.dumps(s))
    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data.startswith(PNG) and len(data) > 10_000, name
    text = format_summary(s)
    assert "/joint_states" in text and "control delay" in text and "late" in text


def test_the_sample_bag_analyses(tmp_path, capsys):
    assert cli_main(["analyze", str(SAMPLE), "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    assert "/actuation_echo" in out and "summary:" in out
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert s["joint_states"]["count"] > 300 and s["episodes"]["count"] >= 5
    assert 0.030 < s["echoes"]["delay_ms"]["p50"] / 1e3 < 0.060
    assert all((tmp_path / "a" / f).is_file() for f in FIGURES)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_bag_written_by_rosbags_analyses(tmp_path, storage):
    write_rosbags_bag(tmp_path / "rb", storage, steps=100)
    s = analyze_bag(tmp_path / "rb", tmp_path / "out", figures=False)
    assert s["joint_states"]["count"] == 100 and s["commands"]["topic"] == "/command"
    assert s["echoes"]["delay_ms"]["p50"] == pytest.approx(37.0)
    assert {t["name"]: t["sequence_gaps"] for t in s["topics"]}["/joint_states"] is None
    assert s["episodes"]["count"] == 0 and s["learner_estimate"]["count"] == 0


def test_a_cut_bag_is_analysed_as_far_as_valid(tmp_path):
    data = next(SAMPLE.glob("*.mcap")).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    s = analyze_bag(cut, tmp_path / "out", figures=False)
    assert s["truncated"] and s["warnings"] and 100 < s["joint_states"]["count"] < 500


@pytest.mark.parametrize("kind", BAD_INPUT_KINDS)
def test_bad_input_is_one_line_and_exit_2(tmp_path, kind):
    assert_bad_input_exits_2_in_one_line(tmp_path, kind, "analyze", tmp_path / "out",
                                         written=tmp_path / "out" / "summary.json")


def test_the_learners_goal_steps_per_episode_are_summarised(tmp_path):
    from delay_rl_ros.bag import BagWriter

    with BagWriter(tmp_path / "g") as w:
        js = w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        ret = w.add_topic("/learner/episode_return", "std_msgs/msg/Float64")
        goal = w.add_topic("/learner/episode_goal_steps", "std_msgs/msg/Float64")
        for i, g in enumerate([0, 3, 0, 12]):
            t = 10**9 * (i + 1)
            w.write(js, cdr.encode_joint_state(t, ("joint1", "joint2"), (0, 0), (0, 0)), t)
            w.write(ret, cdr.encode_float64(101.0 * g - 60), t + 1)
            w.write(goal, cdr.encode_float64(float(g)), t + 2)
    s = analyze_bag(tmp_path / "g", tmp_path / "out", figures=False)
    assert s["episodes"]["goal_steps"] | {"topic": None} == {
        "topic": None, "count": 4, "reached": 2, "reached_pct": 50.0, "mean": 3.75}
    assert "2/4 episodes (50 %)" in format_summary(s)


def test_a_three_joint_run_is_read_and_drawn_with_its_own_joints(tmp_path):
    """Issue 28, item 1: the joints are the recorded ones (here three, named as a MuJoCo model
    names them, among them none of the paper arm's), each drawn in the trajectory figure."""
    from delay_rl_ros.analysis.analyze import recorded_joint_names
    from delay_rl_ros.bag import BagWriter, open_bag

    names = ("shoulder", "elbow", "wrist")
    with BagWriter(tmp_path / "three") as w:
        js = w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        for i in range(50):
            t = 10**9 + i * 50_000_000
            w.write(js, cdr.encode_joint_state(t, names, (0.1 * i, 0.2, -0.3), (1.0, 0.0, 2.0),
                                               (4.0, -3.0, 1.5)), t)
    with open_bag(tmp_path / "three") as reader:
        assert recorded_joint_names(reader) == names
    s = analyze_bag(tmp_path / "three", tmp_path / "out")
    with open_bag(tmp_path / "three") as reader:
        run = read_run(reader, None, names)
    assert run.js_x.shape == (50, 6) and run.js_effort.shape == (50, 3)
    assert not np.isnan(run.js_x).any()
    assert any(p.endswith(".png") and "joint" in p for p in s["figures"])


def _sim_time_bag(folder: Path) -> Path:
    """A run recorded with ``use_sim_time``: a node's messages before the first /clock carry
    log time 0 (ROS time is 0 until the clock runs), the run's own from 1.798e18 ns on."""
    from delay_rl_ros.analysis.cdr import encode_string
    from delay_rl_ros.bag import BagWriter

    t0 = 1_798_145_644_500_000_000
    with BagWriter(folder) as w:
        status = w.add_topic("/status", "std_msgs/msg/String")
        js = w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        echo = w.add_topic("/actuation_echo", "sensor_msgs/msg/TimeReference")
        for i in range(3):
            w.write(status, encode_string(f"starting {i}"), 0)
        for k in range(100):
            t = t0 + k * 50_000_000
            w.write(js, cdr.encode_joint_state(t, ("joint1", "joint2"), (0.1, 0.2), (0, 0)), t)
            w.write(echo, cdr.encode_time_reference(t + 37_000_000, t, "sim_node"), t + 38_000_000)
    return folder


def test_time_axes_are_seconds_since_the_first_message_with_a_clock(tmp_path):
    """Issue 29, item 3: the axes labelled "since bag start" start near 0 (read back from the
    figures), not at absolute stamps with a +1.798e9 offset; the duration is the run's."""
    import matplotlib

    matplotlib.use("Agg")
    from delay_rl_ros.analysis.analyze import draw_figures

    bag = _sim_time_bag(tmp_path / "bag")
    s = analyze_bag(bag, tmp_path / "out", figures=False)
    with open_bag(bag) as reader:
        run = read_run(reader, None, ("joint1", "joint2"), every_topic=True)
    for name, fig, _dpi in draw_figures(run, s):
        fig.canvas.draw()
        for ax in fig.axes:
            xs = [np.asarray(line.get_xdata(), float) for line in ax.get_lines()]
            if "bag start" not in ax.get_xlabel() or not any(x.size for x in xs):
                continue
            first = min(np.nanmin(x) for x in xs if x.size)
            assert 0 <= first < 0.1, (name, first)
            assert ax.xaxis.get_major_formatter().get_offset() == "", name
            ticks = [float(t.get_text().replace("−", "-")) for t in ax.get_xticklabels()]
            assert max(ticks) < 10, (name, ticks)
    assert s["duration_s"] == pytest.approx(4.988, abs=1e-3)
    assert any("3 messages" in w and "log time 0" in w for w in s["warnings"]), s["warnings"]
