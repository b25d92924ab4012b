"""The live stack's message flow in one process, without DDS, recorded as a bag.

:func:`simulate_stack` runs the two-link arm (``TwoLinkArm``), a ``LiveLearner`` built exactly
as ``learner_node`` builds it and driven call for call as the node drives it, the command delay
and the actuation echo, and writes what a recorder would get with
:class:`~delay_rl_ros.bag.BagWriter` in the recorder's layout (joint_states, command_undelayed,
command, actuation_echo, learner/control_delay, learner/effective_action,
learner/episode_return, learner/journal, /diagnostics). The bag benchmark
(:mod:`delay_rl_ros.bench.speed.bags`) times the bag tools on it; the tests use it for short
runs, since the learner it drives is a reference that ``learn-from-bag`` must reproduce exactly.
"""

from __future__ import annotations

import heapq
import math
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from delay_rl_ros.analysis import encode_float64, encode_joint_state, encode_time_reference
from delay_rl_ros.bag import BagWriter, qos_profile_dict
from delay_rl_ros.core.envs.two_link_arm import PAPER_DELAY

NS = 1_000_000_000
JOINTS = ("joint1", "joint2")

_RELIABLE = [qos_profile_dict("unknown", 0, "reliable", "volatile")]
_BEST_EFFORT = [qos_profile_dict("unknown", 0, "best_effort", "volatile")]
TOPICS = {
    "/joint_states": ("sensor_msgs/msg/JointState", _RELIABLE),
    "/command_undelayed": ("sensor_msgs/msg/JointState", _RELIABLE),
    "/command": ("sensor_msgs/msg/JointState", _RELIABLE),
    "/actuation_echo": ("sensor_msgs/msg/TimeReference", _RELIABLE),
    "/learner/control_delay": ("std_msgs/msg/Float64", _RELIABLE),
    "/learner/episode_return": ("std_msgs/msg/Float64", _RELIABLE),
    "/learner/effective_action": ("sensor_msgs/msg/JointState", _RELIABLE),
    "/learner/journal": ("std_msgs/msg/Int64MultiArray", _RELIABLE),
    "/diagnostics": ("diagnostic_msgs/msg/DiagnosticArray", _RELIABLE),
}


@dataclass
class SimulatedRun:
    """What :func:`simulate_stack` produced: the reference learner and message counts."""

    folder: Path
    learner: object
    counts: dict[str, int] = field(default_factory=dict)
    learner_seconds: float = 0.0     # time spent in the learner's calls
    steps: int = 0                   # observations the learner answered
    dropped_by_recorder: dict[str, int] = field(default_factory=dict)
    true_delays: list[float] = field(default_factory=list)
    late_states: int = 0             # states that reached the recorder 0.1 s late
    echoes_dropped: int = 0          # echoes lost (learner and recorder)


def _diagnostics(stamp_ns: int, values: dict) -> bytes:
    from rosbags.typesys import Stores, get_typestore

    ts = _diagnostics.__dict__.setdefault("ts", get_typestore(Stores.ROS2_JAZZY))
    t = ts.types
    sec, nsec = divmod(stamp_ns, NS)
    status = t["diagnostic_msgs/msg/DiagnosticStatus"](
        level=0, name="/learner_node: learner", message="learning", hardware_id="delay_rl_ros",
        values=[t["diagnostic_msgs/msg/KeyValue"](key=k, value=str(v))
                for k, v in values.items()])
    msg = t["diagnostic_msgs/msg/DiagnosticArray"](
        header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](
            sec=sec, nanosec=nsec), frame_id=""), status=[status])
    return bytes(ts.serialize_cdr(msg, "diagnostic_msgs/msg/DiagnosticArray"))


@dataclass(frozen=True)
class StackTiming:
    """The timing and the faults of one :func:`simulate_stack` run (its keyword arguments)."""

    delay: float = PAPER_DELAY
    jitter: float = 0.0
    transport: float = 0.0004
    compute: float = 0.0003
    reset_latency: float = 0.002
    echo_drop: float = 0.0
    record_drop: dict[str, float] = field(default_factory=dict)
    late_joint_states: float = 0.0
    executor_window: float = 0.0
    late_effects: float = 0.0
    recorder_jitter: float = 0.0


class _StackSimulation:
    """The event loop of :func:`simulate_stack`: plant, learner loop, delay and recorder.

    Events are (time_ns, priority, counter, kind, payload) on a heap; ``on_<kind>`` handles
    each. Every message the recorder gets goes to ``out`` as (log, order, topic, data,
    publish, sequence). The random draws come in one fixed order, so a seed gives one bag.
    """

    def __init__(self, loop, sent_commands: list[tuple[int, int]], clock: list[int],
                 timing: StackTiming, rng: np.random.Generator, start_ns: int, end_ns: int,
                 diagnostics: bool, journal: bool, integrate=None) -> None:
        from delay_rl_ros.core.envs.two_link_arm import TwoLinkArm

        self.loop, self.learner = loop, loop.learner
        self.sent_commands, self.clock = sent_commands, clock
        self.timing, self.rng = timing, rng
        self.start_ns, self.end_ns = start_ns, end_ns
        self.diagnostics, self.journal = diagnostics, journal
        self.h_ns = round(self.learner.config.h * NS)
        self.transport_ns = round(timing.transport * NS)
        self.integrate = integrate or TwoLinkArm().integrate
        self.joint = list(self.learner.parameters["joint_names"])  # the plant's joints
        self.n = len(self.joint)
        self.out: list[tuple[int, int, str, bytes, int, int]] = []
        self.seq: dict[str, int] = {t: 0 for t in TOPICS}
        self.dropped: dict[str, int] = {}
        self.order = 0
        self.events: list = []
        self.counter = 0
        self.x = self.start_state()
        self.torque = np.zeros(self.n)
        self.t_plant = start_ns
        self.received = 0              # states measured (the diagnostics' "received")
        self.learner_s = 0.0
        self.true_delays: list[float] = []
        self.late_count = 0
        self.echoes_dropped = 0
        self.next_diag = start_ns + NS

    # ------------------------------------------------------------------ plumbing
    def emit(self, topic: str, log_ns: int, data: bytes, publish_ns: int | None = None) -> None:
        """One message as the recorder gets it (or loses it, ``record_drop``)."""
        self.seq[topic] += 1
        q = self.timing.record_drop.get(topic, 0.0)
        if q and self.rng.random() < q:
            self.dropped[topic] = self.dropped.get(topic, 0) + 1
            return
        self.order += 1
        self.out.append((int(log_ns), self.order, topic, data, int(publish_ns or log_ns),
                         self.seq[topic]))

    def push(self, t_ns: int, prio: int, kind: str, payload=None) -> None:
        self.counter += 1
        heapq.heappush(self.events, (int(t_ns), prio, self.counter, kind, payload))

    def skew(self) -> int:
        """How much later than sent the recorder gets one of the learner's messages."""
        jitter = self.timing.recorder_jitter
        return round(self.rng.uniform(0.0, jitter) * NS) if jitter else 0

    def start_state(self) -> np.ndarray:
        x = np.zeros(2 * self.n)
        x[:self.n] = self.rng.uniform(-math.pi, math.pi, self.n)
        return x

    def advance(self, t_ns: int) -> None:
        """Integrate the arm under the applied torque up to ``t_ns``."""
        if t_ns > self.t_plant:
            self.x = self.integrate(self.x, self.torque, (t_ns - self.t_plant) / NS)
            self.t_plant = t_ns

    def command(self, stamp_ns: int, torque: np.ndarray, sent_ns: int, late_ok: bool) -> None:
        """Record a command leaving the learner and schedule when it takes effect."""
        from delay_rl_ros.core.live.learner_loop import ZERO_TORQUE_FRAME

        tm = self.timing
        out_ns = sent_ns + self.transport_ns
        cmd = encode_joint_state(stamp_ns, self.joint, (), (), torque.tolist(),
                                 "" if late_ok else ZERO_TORQUE_FRAME)
        self.emit("/command_undelayed", out_ns + self.skew(), cmd, sent_ns)
        d = tm.delay + (self.rng.uniform(-tm.jitter, tm.jitter) if tm.jitter else 0.0)
        if late_ok and tm.late_effects and self.rng.random() < tm.late_effects:
            d = self.rng.uniform(0.49, 0.56)
        self.push(max(out_ns, stamp_ns + round(d * NS)), 2, "effect",
                  (stamp_ns, torque.copy(), cmd, late_ok))

    def publish_outbox(self, now_ns: int) -> None:
        """What learner_node publishes after a call, as the recorder receives it."""
        from delay_rl_ros.analysis.cdr import encode_int64_array

        o = self.loop.out
        out_ns = now_ns + self.transport_ns
        for stamp_ns, action in self.sent_commands:
            self.command(stamp_ns, self.learner.grid[action], now_ns, True)
        self.sent_commands.clear()
        if o.zero_torque:
            self.command(now_ns, np.zeros(self.n), now_ns, False)
        for s_ns, eff in o.effective:
            self.emit("/learner/effective_action", out_ns + self.skew(),
                      encode_joint_state(s_ns, self.joint, (), (), eff.tolist()), now_ns)
        if o.delay is not None:
            self.emit("/learner/control_delay", out_ns + self.skew(), encode_float64(o.delay),
                      now_ns)
        for _episode, ret, _goal in o.episodes:
            self.emit("/learner/episode_return", out_ns + 1000 + self.skew(),
                      encode_float64(ret), now_ns)
        data = self.loop.journal.take()
        if data is not None:
            log_ns = out_ns + 2000 + self.skew()
            if self.journal:
                self.emit("/learner/journal", log_ns, encode_int64_array(data), now_ns)
        if o.reset:
            self.push(now_ns + round(self.timing.reset_latency * NS), 0, "reset")
        o.clear()

    def timed(self, call, *args) -> None:
        """Call the learner loop, counting its time in ``learner_s``."""
        c0 = time.perf_counter()
        call(*args)
        self.learner_s += time.perf_counter() - c0

    # ------------------------------------------------------------------ events
    def on_tick(self, t_ns: int, _payload) -> bool:
        """The plant measures a state; it reaches the recorder and the learner."""
        if t_ns > self.end_ns:
            return False
        self.advance(t_ns)
        x, torque = self.x, self.torque
        data = encode_joint_state(t_ns, self.joint, x[:self.n].tolist(), x[self.n:].tolist(),
                                  torque.tolist())
        arrive = t_ns + self.transport_ns
        late_p = self.timing.late_joint_states
        late = bool(late_p) and self.rng.random() < late_p
        self.late_count += late
        self.emit("/joint_states", arrive + (NS // 10 if late else 0), data, t_ns)
        self.push(arrive, 0, "observe", (t_ns, x.copy(), torque.copy()))
        self.push(t_ns + self.h_ns, 1, "tick")
        self.received += 1
        return True

    def on_observe(self, t_ns: int, payload) -> bool:
        stamp_ns, xs, effort = payload
        self.clock[0] = t_ns
        self.timed(self.loop.state, stamp_ns, self.joint, xs[:self.n].tolist(),
                   xs[self.n:].tolist(),
                   effort.tolist())
        self.publish_outbox(self.clock[0])
        return True

    def on_effect(self, t_ns: int, payload) -> bool:
        """A command takes effect; its echo goes out (unless ``echo_drop`` loses it)."""
        stamp_ns, tq, cmd, answer = payload
        self.advance(t_ns)
        self.torque = tq
        self.emit("/command", t_ns, cmd, t_ns)
        if answer:  # (a zero-torque stop answers no state)
            self.true_delays.append((t_ns - stamp_ns) / NS)
        if self.timing.echo_drop and self.rng.random() < self.timing.echo_drop:
            self.echoes_dropped += answer
            return False
        arrive = t_ns + self.transport_ns
        self.emit("/actuation_echo", arrive,
                  encode_time_reference(t_ns, stamp_ns, "sim_node"), t_ns)
        self.push(arrive, 1, "echo", (stamp_ns, t_ns))
        return True

    def on_echo(self, t_ns: int, payload) -> bool:
        """An echo reaches the learner (deferred past a state inside ``executor_window``)."""
        ref_ns, eff_ns = payload[0], payload[1]
        window = self.timing.executor_window
        if window and len(payload) == 2:
            tick = self.start_ns + ((t_ns - self.start_ns) // self.h_ns + 1) * self.h_ns
            arrive = tick + self.transport_ns
            if 0 < arrive - t_ns <= round(window * NS) and tick <= self.end_ns:
                self.push(arrive, 1, "echo", (ref_ns, eff_ns, "deferred"))
                return False
        self.clock[0] = max(self.clock[0], t_ns)
        self.timed(self.loop.echo, ref_ns, eff_ns)
        self.publish_outbox(self.clock[0])
        return True

    def on_reset(self, t_ns: int, _payload) -> bool:
        from delay_rl_ros.core.live.journal import RESET_DONE

        self.advance(t_ns)
        self.x = self.start_state()
        self.torque = np.zeros(self.n)
        self.clock[0] = max(self.clock[0], t_ns)
        self.loop.reset_result(RESET_DONE)
        self.publish_outbox(self.clock[0])
        return True

    def emit_diagnostics(self, t_ns: int) -> None:
        """The learner's once-a-second /diagnostics, when one is due."""
        if not (self.diagnostics and t_ns >= self.next_diag):
            return
        learner, at = self.learner, self.next_diag
        self.emit("/diagnostics", at, _diagnostics(at, {
            "received": self.received, "observations": self.loop.observations,
            "updates": learner.update_count, "episodes": learner.episode,
            "dropped_inputs": 0, "lost_commands": learner.lost_commands,
            "queue_depth": learner.queue_depth,
            "control_delay_s": learner.delay_estimate}))
        self.next_diag += NS

    def run(self) -> None:
        """Handle events until none is left (ticks stop at ``end_ns``).

        A handler returns False for an event that came to nothing (a tick past the end, a
        lost or deferred echo); no diagnostics are checked after it, so that a seed gives the
        bag it always gave.
        """
        handlers = {"tick": self.on_tick, "observe": self.on_observe, "effect": self.on_effect,
                    "echo": self.on_echo, "reset": self.on_reset}
        self.push(self.start_ns, 1, "tick")
        while self.events:
            t_ns, _prio, _c, kind, payload = heapq.heappop(self.events)
            if handlers[kind](t_ns, payload):
                self.emit_diagnostics(t_ns)


def _write_bag(folder: Path, out: list, compression: str, diagnostics: bool,
               journal: bool) -> dict[str, int]:
    """Write the recorder's messages in log-time order; the count per topic."""
    out.sort()
    if folder.exists():
        shutil.rmtree(folder)
    counts: dict[str, int] = {}
    with BagWriter(folder, compression=compression, flush_period=3600.0) as w:
        channels = {t: w.add_topic(t, typ, qos_profiles=qos) for t, (typ, qos) in TOPICS.items()
                    if (diagnostics or t != "/diagnostics")
                    and (journal or t != "/learner/journal")}
        for log_ns, _o, topic, data, pub_ns, sq in out:
            w.write(channels[topic], data, log_ns, pub_ns, sq)
            counts[topic] = counts.get(topic, 0) + 1
    return counts


def simulate_stack(folder: str | Path, duration: float, *, delay: float = PAPER_DELAY,
                   jitter: float = 0.0, seed: int = 0, params: dict | None = None,
                   start_ns: int = 1_700_000_000 * NS, transport: float = 0.0004,
                   compute: float = 0.0003, reset_latency: float = 0.002,
                   echo_drop: float = 0.0, record_drop: dict[str, float] | None = None,
                   late_joint_states: float = 0.0, executor_window: float = 0.0,
                   late_effects: float = 0.0, recorder_jitter: float = 0.0,
                   journal: bool = True, compression: str = "zstd",
                   diagnostics: bool = True, integrate=None) -> SimulatedRun:
    """Run the stack's message flow for ``duration`` s of plant time and record it as a bag.

    The learner is ``learner_node``'s own ``LearnerLoop``, its clocks the simulated time.
    Timing: state k is measured at ``t_k`` (a multiple of h), reaches the learner (and the
    recorder) ``transport`` later; the learner answers after ``compute``; the command takes
    effect at ``t_k + delay ± jitter`` (never before it was sent) and its echo reaches the
    learner ``transport`` after that. Between episodes the loop commands zero torque and the
    plant resets ``reset_latency`` after the episode's end. ``echo_drop`` loses echoes (learner
    and recorder alike), ``record_drop`` {topic: p} loses messages only in the recorder
    (visible as sequence gaps), ``late_joint_states`` is the probability that a state reaches
    the recorder 0.1 s late. ``executor_window``: an echo that reaches the learner at most
    this long before a state is handled after it (a busy executor takes the joint_states
    subscription first when both are ready) — the recorder still logs the echo first.
    ``late_effects``: the probability that a command takes effect 0.49-0.56 s after its stamp
    (a stalled delay node), around the learner's echo_timeout, so that whether it gives the
    command up turns on fractions of a millisecond; ``recorder_jitter``: the recorder gets each
    of the learner's messages up to this much later than it was sent. ``journal``: record
    ``learner/journal`` as the node does (False: a bag of a node from before it did).
    ``params`` are learner_node parameters (defaults: the node's, seed = ``seed``); their
    ``joint_names`` are the plant's joints. ``integrate(x, torque, dt)``: the plant (None: the
    paper's two-link arm, ``TwoLinkArm.integrate``; another arm needs its own).
    """
    from delay_rl_ros.core.live.learner_loop import LoopIO
    from delay_rl_ros.core.live.learner_parameters import build_loop, load_learner_parameters

    timing = StackTiming(delay, jitter, transport, compute, reset_latency, echo_drop,
                         dict(record_drop or {}), late_joint_states, executor_window,
                         late_effects, recorder_jitter)
    p, _ = load_learner_parameters(overrides={"seed": seed} | dict(params or {}))
    clock = [start_ns]  # the learner's node clock and wall clock: the simulated time
    sent_commands: list[tuple[int, int]] = []
    compute_ns = round(compute * NS)

    def send(stamp_ns: int, action: int) -> None:
        clock[0] += compute_ns  # the command leaves ``compute`` after the state arrived
        sent_commands.append((stamp_ns, action))

    loop = build_loop(p, LoopIO(node_clock_ns=lambda: clock[0], send=send,
                                wall=lambda: clock[0] * 1e-9, perf=lambda: clock[0] * 1e-9))
    sim = _StackSimulation(loop, sent_commands, clock, timing, np.random.default_rng(seed + 1),
                           start_ns, start_ns + round(duration * NS), diagnostics, journal,
                           integrate)
    sim.run()
    counts = _write_bag(Path(folder), sim.out, compression, diagnostics, journal)
    return SimulatedRun(Path(folder), loop.learner, counts, sim.learner_s, loop.observations,
                        sim.dropped, sim.true_delays, sim.late_count, sim.echoes_dropped)
