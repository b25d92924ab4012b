"""learn-from-bag: the live learner's learning rebuilt from a bag, bit for bit (issue 5 §3).

* In-process reference (no DDS): ``simulate_stack`` drives a LiveLearner exactly as the node
  does and records the run; learning from that bag gives identical weights, update and episode
  counts — also with jitter, a delay longer than h (echoes after the next state), lost echoes
  (echo_timeout), slow resets (states the learner ignored) and for SARSA(λ)/dQ(λ) — and the
  rebuilt learner's effective actions and delay estimates equal the recorded ones.
* Live (DDS): sim + cmd_delay 0.037 + learner (with a ``checkpoint``) + recorder; the learner
  is stopped with SIGINT first (it saves its checkpoint), then the recorder; learning from the
  bag with the same parameters gives the checkpoint's weights (rtol = atol = 1e-12) and update
  count; a learner_node then starts from the learned checkpoint.
* The committed sample bag and a bag written by rosbags' Writer train without error; bad input
  (corrupt, truncated, empty, non-MCAP) is one line, exit 2, no traceback.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_in_process import run_cli
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState, TimeReference
from std_msgs.msg import Float64

from delay_rl_ros.analysis import RunTopics, encode_joint_state, encode_time_reference
from delay_rl_ros.analysis.learn_from_bag import learn_from_bag
from delay_rl_ros.bag import open_bag
from delay_rl_ros.bench.speed.bags import simulate_stack
from delay_rl_ros.core.live.checkpoint import load_checkpoint
from delay_rl_ros.core.live.learner_parameters import (
    LEARNER_DEFAULTS,
    load_learner_parameters,
    parse_override,
)
from delay_rl_ros.graph import closed_loop_graph

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "bags" / "sample" / "run"
NS = 1_000_000_000


def _params(**overrides):
    return load_learner_parameters(overrides=overrides)[0]


def _same_learning(learner, reference) -> None:
    np.testing.assert_array_equal(learner.agent.q.weights, reference.agent.q.weights)
    assert learner.agent.updates == reference.agent.updates
    assert learner.episode == reference.episode
    assert learner.lost_commands == reference.lost_commands


# ------------------------------------------------------------------------------------------------
# in-process reference runs
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("case", [
    dict(seed=3),
    dict(seed=4, jitter=0.005, order="log"),
    dict(seed=5, delay=0.074),                       # τ ≈ 1.5: echoes come after the next state
    dict(seed=6, echo_drop=0.05),                    # lost echoes: echo_timeout bookkeeping
    dict(seed=7, reset_latency=0.12),                # states ignored while waiting for a reset
    dict(seed=12, delay=0.046, jitter=0.003, executor_window=0.003),  # echo handled after state
    dict(seed=8, params={"algorithm": "SARSA(0.92)"}),
    dict(seed=9, params={"algorithm": "dQ(0.8)", "end_on_goal": True, "goal_angle": 1.0,
                         "goal_velocity": 2.0}),
    dict(seed=10, params={"algorithm": "SARSA(0.92)+aug", "augment_steps": 2,
                          "table_size": 2**18}),
], ids=["plain", "jitter-log-order", "delay-1.5h", "lost-echoes", "slow-reset", "busy-executor",
        "sarsa", "dq", "augmented"])
def test_learning_from_a_recorded_run_equals_the_live_learner(tmp_path, case):
    case = dict(case)
    order = case.pop("order", "stamp")
    params = case.pop("params", {})
    sim = simulate_stack(tmp_path / "run", 40.0, params=params, **case)
    learner, report = learn_from_bag(tmp_path / "run", _params(seed=case["seed"], **params),
                                     tmp_path / "out.ckpt", order=order)
    _same_learning(learner, sim.learner)
    assert report.updates == sim.learner.agent.updates > 500
    if case.get("echo_drop"):
        assert sim.learner.lost_commands > 0  # the echo_timeout path was exercised
    assert report.commands_without_state == 0 and report.episode_end_mismatches == 0
    if learner.agent.method.delay_aware:
        assert report.effective_compared == report.effective_matched > 500
    assert report.delay_compared > 500
    if not case.get("executor_window"):  # else mid-episode estimates lag by an echo at times
        assert report.delay_max_abs_diff == 0.0
    saved = load_checkpoint(tmp_path / "out.ckpt")
    np.testing.assert_array_equal(saved["weights"], sim.learner.agent.q.weights)
    assert saved["updates"] == sim.learner.agent.updates
    assert saved["episode"] == sim.learner.episode


def test_ambiguous_echo_orders_are_settled_by_the_recorded_effective_actions(tmp_path,
                                                                            monkeypatch):
    """A busy learner handles an echo that arrived just before a state after it; the bag logs
    the echo first. At episode ends and at the bag's end that changes the learning; the
    recorded effective actions tell which order the live learner saw — without them the
    rebuilt weights differ."""
    from delay_rl_ros.analysis import feeding

    sim = simulate_stack(tmp_path / "run", 60.0, seed=1, delay=0.046, jitter=0.003,
                         executor_window=0.003, journal=False)  # an older bag
    learner, report = learn_from_bag(tmp_path / "run", _params(seed=1))
    assert report.replay == "re-derived" and any("re-derived" in w for w in report.warnings)
    _same_learning(learner, sim.learner)
    assert report.orders_settled >= 2 and report.orders_unsettled == 0
    monkeypatch.setattr(feeding, "AMBIGUITY_S", 0.0)
    plain, _ = learn_from_bag(tmp_path / "run", _params(seed=1))
    assert not np.array_equal(plain.agent.q.weights, sim.learner.agent.q.weights)


@pytest.mark.parametrize("seed", [2, 4])
def test_late_echoes_and_recorder_jitter_replay_exactly_from_the_journal(tmp_path, seed):
    """Issue 18: commands acting ~echo_timeout late (a stalled delay node) are given up or not
    by fractions of a millisecond of the learner's clock, and the recorder's receive times
    differ from the learner's. Replayed from learner/journal the rebuilt learner equals the
    live one bit for bit; re-derived from the receive times (a bag without the journal) it
    does not, which is why the journal exists."""
    case = dict(seed=seed, late_effects=0.05, recorder_jitter=0.004, jitter=0.003)
    sim = simulate_stack(tmp_path / "run", 40.0, **case)
    assert sim.learner.lost_commands > 0  # the give-up path was exercised
    learner, report = learn_from_bag(tmp_path / "run", _params(seed=seed))
    assert report.replay == "journal" and report.journal_missing_states == 0
    _same_learning(learner, sim.learner)
    assert report.effective_compared == report.effective_matched > 500
    assert report.delay_max_abs_diff == 0.0 and not report.warnings
    old = simulate_stack(tmp_path / "old", 40.0, journal=False, **case)
    rederived, report = learn_from_bag(tmp_path / "old", _params(seed=seed))
    np.testing.assert_array_equal(old.learner.agent.q.weights, sim.learner.agent.q.weights)
    assert report.replay == "re-derived"
    assert not (np.array_equal(rederived.agent.q.weights, sim.learner.agent.q.weights)
                and rederived.agent.updates == sim.learner.agent.updates)


def test_a_state_missing_from_the_bag_is_reported(tmp_path):
    """The recorder missed a state the live learner answered: the replay says so."""
    simulate_stack(tmp_path / "run", 10.0, seed=11)
    from delay_rl_ros.bag import BagWriter

    with open_bag(tmp_path / "run") as r, BagWriter(tmp_path / "cut") as w:
        ch = {t: w.add_topic(t, i.type) for t, i in r.topics.items()}
        n = 0
        for m in r.messages():
            n += m.topic == "/joint_states"
            if m.topic == "/joint_states" and n == 5:
                continue
            w.write(ch[m.topic], m.data, m.log_time_ns, m.publish_time_ns, m.sequence)
    _learner, report = learn_from_bag(tmp_path / "cut", _params(seed=11))
    assert report.replay == "journal" and report.journal_missing_states == 1
    assert any("1 states the live learner answered are missing" in w for w in report.warnings)


def test_slow_reset_really_leaves_states_without_commands(tmp_path):
    simulate_stack(tmp_path / "run", 20.0, seed=7, reset_latency=0.12)
    _learner, report = learn_from_bag(tmp_path / "run", _params(seed=7))
    assert report.joint_states_without_command >= 2 * report.episodes


def test_without_echoes_the_median_recorded_delay_is_used(tmp_path):
    simulate_stack(tmp_path / "run", 20.0, seed=2, delay=0.037, journal=False)
    learner, report = learn_from_bag(tmp_path / "run", _params(seed=2),
                                     topics=RunTopics(echo="/not_recorded"))
    assert report.delay_source == "fixed"
    assert report.fixed_delay_steps == pytest.approx(0.037 / 0.05, abs=0.01)
    assert report.updates > 300 and any("fixed delay" in w for w in report.warnings)
    assert learner.config.delay_source == "fixed"


def test_missing_first_observation_is_reported_and_episodes_stay_aligned(tmp_path):
    """The recorder missed the learner's first state: cannot be exact, but says so and the
    episode ends follow the recorded ones, so every later episode lines up."""
    sim = simulate_stack(tmp_path / "run", 20.0, seed=11, journal=False)
    # drop the very first joint state from the bag by rewriting it without it
    from delay_rl_ros.bag import BagWriter

    with open_bag(tmp_path / "run") as r, BagWriter(tmp_path / "cut") as w:
        ch = {t: w.add_topic(t, i.type) for t, i in r.topics.items()}
        first = True
        for m in r.messages():
            if m.topic == "/joint_states" and first:
                first = False
                continue
            w.write(ch[m.topic], m.data, m.log_time_ns, m.publish_time_ns, m.sequence)
    learner, report = learn_from_bag(tmp_path / "cut", _params(seed=11))
    assert report.commands_without_state == 1
    assert report.episode_end_mismatches == 1
    assert learner.episode == sim.learner.episode
    assert report.effective_matched >= report.effective_compared - 3
    assert any("no recorded joint state" in w for w in report.warnings)


def test_parameters_file_and_overrides(tmp_path):
    f = tmp_path / "learner.yaml"
    f.write_text("/**:\n  ros__parameters:\n    alpha: 1\n    use_sim_time: true\n"
                 "learner_node:\n  ros__parameters:\n    algorithm: 'SARSA(0.5)'\n"
                 "    bogus: 3\n")
    params, warnings = load_learner_parameters(f, {"epsilon": 0.1})
    assert params["alpha"] == 1.0 and isinstance(params["alpha"], float)
    assert params["algorithm"] == "SARSA(0.5)" and params["epsilon"] == 0.1
    assert warnings and "bogus" in warnings[0]
    assert parse_override("torque_limits=[2.0, 1.0]") == ("torque_limits", [2.0, 1.0])
    with pytest.raises(ValueError, match="not a learner_node parameter"):
        parse_override("alhpa=0.3")
    with pytest.raises(ValueError, match="gamma"):
        load_learner_parameters(overrides={"gamma": "high"})
    (tmp_path / "bad.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(ValueError, match="bad.yaml"):
        load_learner_parameters(tmp_path / "bad.yaml")


def test_defaults_are_the_learner_nodes(monkeypatch):
    """LEARNER_DEFAULTS mirrors the node's declared parameters (names and values).

    Builds a LearnerNode in this process (no spinning, an isolated local domain).
    """
    import rclpy

    from delay_rl_ros.nodes.learner_node import LearnerNode
    from delay_rl_ros.ros_env import fresh_domain_id

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rclpy.init(domain_id=fresh_domain_id())
    try:
        node = LearnerNode()
        try:
            declared = {n: p.value for n, p in node.get_parameters_by_prefix("").items()}
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown()
    for builtin in ("use_sim_time", "start_type_description_service"):  # every node has them
        declared.pop(builtin, None)
    assert set(declared) == set(LEARNER_DEFAULTS)
    for name, value in LEARNER_DEFAULTS.items():
        got = declared[name]
        assert (list(got or []) if isinstance(value, list) else got) == value, name


# ------------------------------------------------------------------------------------------------
# the live stack over DDS
# ------------------------------------------------------------------------------------------------
GATED = {"joint_states": "/joint_states_gated", "actuation_echo": "/actuation_echo_gated"}
LEARNER_TOPICS = {"/command_undelayed": JointState, "/learner/control_delay": Float64,
                  "/learner/episode_return": Float64, "/learner/effective_action": JointState}


class LiveRun:
    """A live run whose bag holds everything the learner used, from its first observation.

    DDS gives a late-matching reader none of the samples published before it matched, and a new
    writer matches its readers one by one: a recorder started with the stack may miss the first
    states the learner got (or the learner's first commands). So the test relays the sim's
    ``joint_states`` and ``actuation_echo`` to the learner (remapped to ``*_gated``) through its
    own publishers — a node of its own, spun by a thread, so the relay adds ~0.1 ms, not the
    probe's polling — and opens this gate only once those publishers are matched with both the
    learner and the recorder, the recorder subscribes to the learner's topics (placeholders
    created before the learner starts) and the learner's diagnostics reached the bag (the
    learner has discovered the recorder and all its readers). At the end the gate closes, the
    learner answers its last state and gets SIGINT while idle (no callback cut in half), and the
    recorder is stopped once the bag holds every command the probe saw.
    """

    def __init__(self, ros, tmp_path: Path, seconds: float, learner_parameters: dict,
                 graph: dict | None = None) -> None:
        import threading

        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.ros = ros
        self.bag = tmp_path / "live_bag"
        self.checkpoint = tmp_path / "live.ckpt"
        node = ros.node
        self.commands: dict[int, list[float]] = {}
        self.open = False
        self.relayed = {"joint_states": 0, "actuation_echo": 0}
        self.last_relayed_stamp: int | None = None
        self.graph = dict(graph or {})  # closed_loop_graph's other options (jitter, equalize)
        self._placeholders = [node.create_publisher(cls, name, QoSProfile(depth=10))
                              for name, cls in LEARNER_TOPICS.items()]
        node.create_subscription(JointState, "/command_undelayed", self._on_command,
                                 QoSProfile(depth=1000))
        ctx = Context()
        rclpy.init(context=ctx, domain_id=ros.domain_id)
        gate_node = Node("test_gate", context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(gate_node)
        self.gates = {}
        for name, cls in (("joint_states", JointState), ("actuation_echo", TimeReference)):
            pub = gate_node.create_publisher(cls, GATED[name], QoSProfile(depth=100))
            self.gates[name] = pub
            gate_node.create_subscription(cls, f"/{name}", self._relay(name, pub),
                                          QoSProfile(depth=100), raw=True)
        spinner = threading.Thread(target=executor.spin, daemon=True)
        spinner.start()
        try:
            self._run(ros, seconds, learner_parameters)
        finally:
            executor.shutdown()
            gate_node.destroy_node()
            rclpy.try_shutdown(context=ctx)
            spinner.join(2.0)

    def _run(self, ros, seconds: float, learner_parameters: dict) -> None:
        specs = {s.name: s for s in closed_loop_graph(
            delay=0.037, seed=7, record=str(self.bag),
            learner_parameters=learner_parameters | {"checkpoint": str(self.checkpoint)},
            **self.graph)}
        start = ros.start
        self.recorder = start("delay_rl_ros.nodes.recorder_node",
                              ros_args=specs["recorder_node"].ros_args())
        ros.wait_for(lambda: all(self._recorder_subscribed(t) for t in
                                 [*LEARNER_TOPICS, *GATED.values()]), 30,
                     "the recorder subscribing to the gated and learner topics")
        self.sim = start("delay_rl_ros.nodes.sim_node", ros_args=specs["sim_node"].ros_args())
        self.delay = start("delay_rl_ros.nodes.delay_node", ros_args=specs["cmd_delay"].ros_args())
        learner_args = specs["learner_node"].ros_args() + [
            "-r", f"joint_states:={GATED['joint_states']}",
            "-r", f"actuation_echo:={GATED['actuation_echo']}"]
        self.learner = start("delay_rl_ros.nodes.learner_node", ros_args=learner_args)
        ros.wait_for(lambda: all(p.get_subscription_count() >= 2 for p in self.gates.values()),
                     30, "learner and recorder matched with the gates")
        ros.wait_for(lambda: self._learner_diagnostics_recorded(), 30,
                     "the learner's diagnostics in the bag")
        self.open = True
        ros.spin_for(seconds)
        self.open = False
        # the learner answers the last relayed state (unless it is waiting for a reset)
        last = self.last_relayed_stamp
        ros.wait_for(lambda: self._answered(last), 2.0, "the learner's last command")
        assert self.learner.stop() == 0, self.learner.log()[-2000:]
        ros.wait_for(lambda: self._bag_commands() >= len(self.commands), 10,
                     "every command the probe saw in the bag")
        assert self.recorder.stop() == 0, self.recorder.log()[-2000:]
        self.sim.stop()
        self.delay.stop()

    def _relay(self, name: str, pub):
        def relay(data) -> None:
            if self.open:
                pub.publish(data)
                self.relayed[name] += 1
                if name == "joint_states":
                    self.last_relayed_stamp = int.from_bytes(data[4:8], "little") * NS + \
                        int.from_bytes(data[8:12], "little")
        return relay

    def _on_command(self, m: JointState) -> None:
        s = m.header.stamp
        self.commands[s.sec * NS + s.nanosec] = list(m.effort)

    def _answered(self, stamp_ns: int | None) -> bool:
        return stamp_ns is None or stamp_ns in self.commands or not self.learner.alive()

    def _recorder_subscribed(self, topic: str) -> bool:
        return any(i.node_name == "recorder_node"
                   for i in self.ros.node.get_subscriptions_info_by_topic(topic))

    def _learner_diagnostics_recorded(self) -> bool:
        try:
            with open_bag(self.bag) as r:
                for m in r.messages(["/diagnostics"]):
                    if any("learner" in s.name for s in r.decode(m).status):
                        return True
        except ValueError:
            pass
        return False

    def _bag_commands(self) -> int:
        try:
            with open_bag(self.bag) as r:
                return sum(1 for _ in r.messages(["/command_undelayed"]))
        except ValueError:
            return -1


LIVE_PARAMETERS = {"checkpoint_period": 0.0}
"""The learner parameters of the shared live run (conftest's ``live_run``)."""


@pytest.mark.dds
def test_learning_from_the_bag_of_a_live_run_equals_its_checkpoint(ros, tmp_path, live_run):
    run = live_run  # 9 s (conftest; the bringup test runs longer), shared with test_replay
    live = load_checkpoint(run.checkpoint)
    assert live["updates"] > 100 and live["episode"] >= 2, live["updates"]
    params = _params(seed=7, **LIVE_PARAMETERS)
    topics = RunTopics(joint_states=GATED["joint_states"], echo=GATED["actuation_echo"])
    out = tmp_path / "learned.ckpt"
    learner, report = learn_from_bag(run.bag, params, out, topics=topics)
    print("\n".join(report.lines()))
    assert report.commands_without_state == 0, report.lines()
    assert report.episode_end_mismatches == 0, report.lines()
    learned = load_checkpoint(out)
    assert learned["updates"] == live["updates"], report.lines()
    assert learned["episode"] == live["episode"]
    np.testing.assert_allclose(learned["weights"], live["weights"], rtol=1e-12, atol=1e-12)
    assert report.effective_matched == report.effective_compared > 100
    # ... and a learner_node starts from the learned checkpoint
    proc = ros.start("delay_rl_ros.nodes.learner_node",
                     ros_args=["-p", f"checkpoint:={out}", "-p", "reset_service:=''",
                               "-r", "__ns:=/resumed"])
    ros.wait_for(lambda: f"resumed from {out}: {live['updates']} updates, episode "
                         f"{live['episode']}" in proc.log(), 30, "the resumed learner's log")
    assert proc.stop() == 0
    assert load_checkpoint(out)["updates"] == live["updates"]  # saved again at shutdown


@pytest.mark.dds
def test_an_equalized_run_replays_bit_for_bit(ros, tmp_path):
    """±10 ms of jitter held to D = 50 ms by the equalizer, the learner told τ = D/h: the
    learning rebuilt from the bag equals the live checkpoint (issue 30)."""
    run = LiveRun(ros, tmp_path, 6.0, LIVE_PARAMETERS, {"jitter": 0.01, "equalize": "0.05"})
    live = load_checkpoint(run.checkpoint)
    assert live["updates"] > 50, live["updates"]
    told = {"delay_source": "fixed", "fixed_delay_steps": 1.0}
    params = _params(seed=7, **LIVE_PARAMETERS, **told)
    topics = RunTopics(joint_states=GATED["joint_states"], echo=GATED["actuation_echo"])
    out = tmp_path / "learned.ckpt"
    _, report = learn_from_bag(run.bag, params, out, topics=topics)
    print("\n".join(report.lines()))
    learned = load_checkpoint(out)
    assert report.commands_without_state == 0 and report.episode_end_mismatches == 0
    assert learned["updates"] == live["updates"]
    np.testing.assert_array_equal(learned["weights"], live["weights"])
    # the echoes in the bag: no command answering a state acted before its stamp + 50 ms (the
    # zero-torque ones at episode ends are never held)
    with open_bag(run.bag) as r:
        echoes = [r.decode(m) for m in r.messages(["/actuation_echo"])]

    def ns(t) -> int:
        return t.sec * NS + t.nanosec

    period = 50_000_000  # the sim stamps its states on its grid; zero-torque commands are
    delays = np.array([(ns(e.header.stamp) - ns(e.time_ref)) * 1e-9 for e in echoes  # not
                       if e.source == "sim_node" and ns(e.time_ref) % period == 0])
    assert len(delays) > 50
    print(f"echoed delay: median {np.median(delays) * 1e3:.3f} ms, p5–p95 "
          f"{np.quantile(delays, 0.05) * 1e3:.3f}–{np.quantile(delays, 0.95) * 1e3:.3f} ms")
    assert delays.min() >= 0.05


# ------------------------------------------------------------------------------------------------
# other writers, the sample bag, bad input
# ------------------------------------------------------------------------------------------------
def write_rosbags_bag(path: Path, storage: str, steps: int = 200, seed: int = 0) -> None:
    """A run synthesised with rosbags' Writer: joint states, commands on the grid, echoes."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    rng = np.random.default_rng(seed)
    grid = [(a, b) for a in np.linspace(-1.5, 1.5, 5) for b in np.linspace(-1, 1, 5)]
    t0 = 1_800_000_000 * NS
    with Writer(path, version=9, storage_plugin=getattr(StoragePlugin, storage.upper())) as w:
        js = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
        cmd = w.add_connection("/command", "sensor_msgs/msg/JointState", typestore=ts)
        echo = w.add_connection("/actuation_echo", "sensor_msgs/msg/TimeReference",
                                typestore=ts)
        for k in range(steps):
            t = t0 + k * 50_000_000
            x = rng.uniform(-1, 1, 4)
            w.write(js, t + 400_000, encode_joint_state(t, ("joint1", "joint2"), x[:2], x[2:],
                                                        (0.0, 0.0)))
            w.write(cmd, t + 900_000, encode_joint_state(t, ("joint1", "joint2"), (), (),
                                                         grid[rng.integers(25)]))
            e = t + 37_000_000
            w.write(echo, e + 300_000, encode_time_reference(e, t, "sim_node"))


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_bag_written_by_rosbags_trains(tmp_path, storage):
    bag = tmp_path / f"rb_{storage}"
    write_rosbags_bag(bag, storage)
    out = tmp_path / "x.ckpt"
    r = subprocess.run([sys.executable, "-m", "delay_rl_ros.cli.main", "learn-from-bag",
                        str(bag), "--out", str(out), "--json"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    assert report["steps"] == 200 and report["echoes_used"] >= 190
    # 3 finished episodes of 61 states update all but their last; 2 steps stay pending
    assert report["updates"] == 200 - 3 - 2
    assert load_checkpoint(out)["updates"] == report["updates"]


def test_the_sample_bag_trains(tmp_path):
    out = tmp_path / "sample.ckpt"
    _learner, report = learn_from_bag(SAMPLE, _params(), out)
    assert report.steps >= 300 and report.updates >= 290 and report.episodes >= 5
    assert report.effective_matched >= report.effective_compared - 3
    assert load_checkpoint(out)["updates"] == report.updates


def _bad_inputs(tmp_path: Path) -> dict[str, Path]:
    good = next(iter(sorted(SAMPLE.glob("*.mcap"))))
    data = good.read_bytes()
    bad = {"empty": tmp_path / "empty.mcap", "not_mcap": tmp_path / "notes.txt",
           "corrupt": tmp_path / "corrupt.mcap", "truncated": tmp_path / "cut.mcap"}
    bad["empty"].write_bytes(b"")
    bad["not_mcap"].write_text("this is not a bag\n")
    with open_bag(good) as r:  # damage the compressed data of the first chunk with states
        f = r.mcap_files()[0]
        js = next(c.id for c in f.channels.values() if c.topic == "/joint_states")
        chunk = next(c for c in f.chunks if c.counts and c.counts.get(js))
    c = bytearray(data)
    for i in range(chunk.offset + 80, chunk.offset + 280):
        c[i] ^= 0x5A
    bad["corrupt"].write_bytes(bytes(c))
    bad["truncated"].write_bytes(data[:300])  # torn inside the first chunk: nothing valid
    return bad


BAD_INPUT_KINDS = ["empty", "not_mcap", "corrupt", "truncated"]


def assert_bad_input_exits_2_in_one_line(tmp_path: Path, kind: str, command: str, out: Path,
                                         written: Path | None = None) -> None:
    """``delay-rl COMMAND BAD --out OUT`` on the bad input ``kind`` exits 2 with one line on
    stderr naming the input, and writes nothing (``written``, default ``out``)."""
    path = _bad_inputs(tmp_path)[kind]
    # one case in a real process, the others in this one (cli_in_process)
    r = run_cli(command, str(path), "--out", str(out), real_process=kind == "empty")
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0], r.stderr
    assert not (out if written is None else written).exists()


@pytest.mark.parametrize("kind", BAD_INPUT_KINDS)
def test_bad_input_is_one_line_and_exit_2(tmp_path, kind):
    assert_bad_input_exits_2_in_one_line(tmp_path, kind, "learn-from-bag", tmp_path / "x.ckpt")


@pytest.mark.parametrize("log, has_command, returns, want", [
    # plain: the final state (no command) is the last before the return
    ([0, 50, 100, 150], [1, 1, 0, 1], [110], [2]),
    # the reset took a while: two more unanswered states came before the (late) return
    ([0, 50, 100, 150, 200, 250], [1, 1, 0, 0, 0, 1], [210], [2]),
    # sim time: the next episode's first state logged at the return's /clock instant
    ([0, 50, 100, 150], [1, 0, 1, 1], [100], [1]),
    # two episodes, the second end right after the first episode's reset states
    ([0, 50, 100, 150, 200, 250, 300], [1, 0, 0, 1, 1, 0, 1], [110, 260], [1, 5]),
    # the final state is missing from the bag: the last state before the return
    ([0, 50, 100], [1, 1, 1], [120], [2]),
    # log order, not row order, decides
    ([50, 0, 100], [0, 1, 1], [60], [0]),
])
def test_final_states_are_the_first_unanswered_before_each_return(log, has_command, returns,
                                                                  want):
    from delay_rl_ros.analysis.experience import final_states

    got = final_states(np.array(log, np.int64), np.array(has_command, bool),
                       np.array(returns, np.int64))
    assert np.flatnonzero(got).tolist() == want


def test_delay_estimates_pair_in_order_when_log_times_tie():
    """One estimate per handled state: with /clock-resolution log times two states can share
    one, and pairing by log time would compare an estimate with the next state's."""
    from types import SimpleNamespace

    from delay_rl_ros.analysis.learn_from_bag import LearnReport, _compare_outputs

    outputs = {"effective": {}, "delays": {100: 0.04, 200: 0.05, 300: 0.06},
               "fed_log": [10, 20, 20], "fed_stamp": [100, 200, 300]}
    run = SimpleNamespace(eff_stamp=np.zeros(0), eff_value=np.zeros((0, 2)),
                          delay_value=np.array([0.04, 0.05, 0.06]),
                          delay_log=np.array([15, 20, 25], np.int64))
    report = LearnReport()
    _compare_outputs(run, outputs, report)
    assert report.delay_compared == 3 and report.delay_max_abs_diff == 0.0
    run.delay_value = run.delay_value[:2]  # counts differ: paired by log time, as before
    run.delay_log = run.delay_log[:2]
    _compare_outputs(run, outputs, report)
    assert report.delay_compared == 2 and report.delay_max_abs_diff == pytest.approx(0.01)
