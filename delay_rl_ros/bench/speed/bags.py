"""Bag tools benchmark: ``analyze`` of a one-hour 20 Hz bag, ``learn-from-bag`` steps per second.

The bag is synthesised with :func:`simulate_stack`: the live stack's message flow, in one
process and without DDS — the two-link arm (``TwoLinkArm``), a ``LiveLearner`` built exactly as
``learner_node`` builds it and driven call for call as the node drives it, the command delay
and the actuation echo — written with :class:`~delay_rl_ros.bag.BagWriter` in the recorder's
layout (joint_states, command_undelayed, command, actuation_echo, learner/control_delay,
learner/effective_action, learner/episode_return, /diagnostics). One hour at h = 0.05 s is
72,000 joint states and as many commands, delayed commands, echoes, delay estimates and
effective actions (~430,000 messages). The tests use the same function for short runs, since
the learner it drives is a reference that ``learn-from-bag`` must reproduce exactly.

Measurements (``run``):

* ``analyze``: wall time of :func:`delay_rl_ros.analysis.analyze.analyze_bag` on the bag
  (summary + the four PNGs), median of 3 runs (quick: a 10-minute bag, 1 run); baseline: one
  bare pass over all messages with the bag reader (no decoding), same bag, same run.
* ``learn_from_bag``: steps per second of the feed loop (median of 3) and end to end (read +
  decode + learn); baseline: the same ``LiveLearner`` selecting its own actions in the
  simulation (the live learner's cost per step without ROS).
"""

from __future__ import annotations

import heapq
import math
import shutil
import statistics
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from delay_rl_ros.analysis import encode_float64, encode_joint_state, encode_time_reference
from delay_rl_ros.bag import BagWriter, qos_profile_dict
from delay_rl_ros.core.envs.two_link_arm import PAPER_DELAY

NS = 1_000_000_000
JOINTS = ("joint1", "joint2")  # the paper arm's (the default joint_names)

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
    from delay_rl_ros.analysis.cdr import encode_int64_array
    from delay_rl_ros.core.envs.two_link_arm import TwoLinkArm
    from delay_rl_ros.core.live.journal import RESET_DONE
    from delay_rl_ros.core.live.learner_loop import ZERO_TORQUE_FRAME, LoopIO
    from delay_rl_ros.core.live.learner_parameters import build_loop, load_learner_parameters

    p, _ = load_learner_parameters(overrides={"seed": seed} | dict(params or {}))
    clock = [start_ns]  # the learner's node clock and wall clock: the simulated time
    sent_commands: list[tuple[int, int]] = []
    compute_ns = round(compute * NS)

    def send(stamp_ns: int, action: int) -> None:
        clock[0] += compute_ns  # the command leaves ``compute`` after the state arrived
        sent_commands.append((stamp_ns, action))

    loop = build_loop(p, LoopIO(node_clock_ns=lambda: clock[0], send=send,
                                wall=lambda: clock[0] * 1e-9, perf=lambda: clock[0] * 1e-9))
    learner = loop.learner
    grid = learner.grid
    h = learner.config.h
    h_ns = round(h * NS)
    rng = np.random.default_rng(seed + 1)
    integrate = integrate or TwoLinkArm().integrate
    joint = list(p["joint_names"])
    n = len(joint)
    record_drop = dict(record_drop or {})
    folder = Path(folder)
    out: list[tuple[int, int, str, bytes, int]] = []  # (log, order, topic, data, publish)
    seq: dict[str, int] = {t: 0 for t in TOPICS}
    dropped: dict[str, int] = {}
    order = [0]

    def emit(topic: str, log_ns: int, data: bytes, publish_ns: int | None = None) -> None:
        seq[topic] += 1
        q = record_drop.get(topic, 0.0)
        if q and rng.random() < q:
            dropped[topic] = dropped.get(topic, 0) + 1
            return
        order[0] += 1
        out.append((int(log_ns), order[0], topic, data, int(publish_ns or log_ns), seq[topic]))

    def start_state() -> np.ndarray:
        x = np.zeros(2 * n)
        x[:n] = rng.uniform(-math.pi, math.pi, n)
        return x

    # event heap: (time_ns, priority, counter, kind, payload)
    events: list = []
    counter = [0]

    def push(t_ns: int, prio: int, kind: str, payload=None) -> None:
        counter[0] += 1
        heapq.heappush(events, (int(t_ns), prio, counter[0], kind, payload))

    def command(stamp_ns: int, torque: np.ndarray, sent_ns: int, late_ok: bool) -> None:
        out_ns = sent_ns + round(transport * NS)
        cmd = encode_joint_state(stamp_ns, joint, (), (), torque.tolist(),
                                 "" if late_ok else ZERO_TORQUE_FRAME)
        emit("/command_undelayed", out_ns + skew(), cmd, sent_ns)
        d = delay + (rng.uniform(-jitter, jitter) if jitter else 0.0)
        if late_ok and late_effects and rng.random() < late_effects:
            d = rng.uniform(0.49, 0.56)
        push(max(out_ns, stamp_ns + round(d * NS)), 2, "effect",
             (stamp_ns, torque.copy(), cmd, late_ok))

    def skew() -> int:
        return round(rng.uniform(0.0, recorder_jitter) * NS) if recorder_jitter else 0

    def publish_outbox(now_ns: int) -> None:
        """What learner_node publishes after a call, as the recorder receives it."""
        o = loop.out
        out_ns = now_ns + round(transport * NS)
        for stamp_ns, action in sent_commands:
            command(stamp_ns, grid[action], now_ns, True)
        sent_commands.clear()
        if o.zero_torque:
            command(now_ns, np.zeros(n), now_ns, False)
        for s_ns, eff in o.effective:
            emit("/learner/effective_action", out_ns + skew(),
                 encode_joint_state(s_ns, joint, (), (), eff.tolist()), now_ns)
        if o.delay is not None:
            emit("/learner/control_delay", out_ns + skew(), encode_float64(o.delay), now_ns)
        for _episode, ret, _goal in o.episodes:
            emit("/learner/episode_return", out_ns + 1000 + skew(), encode_float64(ret), now_ns)
        data = loop.journal.take()
        if data is not None:
            log_ns = out_ns + 2000 + skew()
            if journal:
                emit("/learner/journal", log_ns, encode_int64_array(data), now_ns)
        if o.reset:
            push(now_ns + round(reset_latency * NS), 0, "reset")
        o.clear()

    x = start_state()
    torque = np.zeros(n)
    t_plant = start_ns
    end_ns = start_ns + round(duration * NS)
    k = 0
    push(start_ns, 1, "tick")
    learner_s = 0.0
    true_delays: list[float] = []
    late_count = echoes_dropped = 0
    next_diag = start_ns + NS

    def advance(t_ns: int) -> None:
        nonlocal x, t_plant
        if t_ns > t_plant:
            x = integrate(x, torque, (t_ns - t_plant) / NS)
            t_plant = t_ns

    while events:
        t_ns, _prio, _c, kind, payload = heapq.heappop(events)
        if kind == "tick":
            if t_ns > end_ns:
                continue
            advance(t_ns)
            data = encode_joint_state(t_ns, joint, x[:n].tolist(), x[n:].tolist(),
                                      torque.tolist())
            arrive = t_ns + round(transport * NS)
            late = bool(late_joint_states) and rng.random() < late_joint_states
            late_count += late
            emit("/joint_states", arrive + (NS // 10 if late else 0), data, t_ns)
            push(arrive, 0, "observe", (t_ns, x.copy(), torque.copy()))
            push(t_ns + h_ns, 1, "tick")
            k += 1
        elif kind == "observe":
            stamp_ns, xs, effort = payload
            clock[0] = t_ns
            c0 = time.perf_counter()
            loop.state(stamp_ns, joint, xs[:n].tolist(), xs[n:].tolist(), effort.tolist())
            learner_s += time.perf_counter() - c0
            publish_outbox(clock[0])
        elif kind == "effect":
            stamp_ns, tq, cmd, answer = payload
            advance(t_ns)
            torque = tq
            emit("/command", t_ns, cmd, t_ns)
            if answer:  # (a zero-torque stop answers no state)
                true_delays.append((t_ns - stamp_ns) / NS)
            if echo_drop and rng.random() < echo_drop:
                echoes_dropped += answer
                continue
            arrive = t_ns + round(transport * NS)
            emit("/actuation_echo", arrive, encode_time_reference(t_ns, stamp_ns, "sim_node"),
                 t_ns)
            push(arrive, 1, "echo", (stamp_ns, t_ns))
        elif kind == "echo":
            ref_ns, eff_ns = payload[0], payload[1]
            if executor_window and len(payload) == 2:
                tick = start_ns + ((t_ns - start_ns) // h_ns + 1) * h_ns
                arrive = tick + round(transport * NS)
                if 0 < arrive - t_ns <= round(executor_window * NS) and tick <= end_ns:
                    push(arrive, 1, "echo", (ref_ns, eff_ns, "deferred"))
                    continue
            clock[0] = max(clock[0], t_ns)
            c0 = time.perf_counter()
            loop.echo(ref_ns, eff_ns)
            learner_s += time.perf_counter() - c0
            publish_outbox(clock[0])
        elif kind == "reset":
            advance(t_ns)
            x = start_state()
            torque = np.zeros(n)
            clock[0] = max(clock[0], t_ns)
            loop.reset_result(RESET_DONE)
            publish_outbox(clock[0])
        if diagnostics and t_ns >= next_diag:
            emit("/diagnostics", next_diag, _diagnostics(next_diag, {
                "received": k, "observations": loop.observations,
                "updates": learner.update_count, "episodes": learner.episode,
                "dropped_inputs": 0, "lost_commands": learner.lost_commands,
                "queue_depth": learner.queue_depth,
                "control_delay_s": learner.delay_estimate}))
            next_diag += NS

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
    return SimulatedRun(folder, learner, counts, learner_s, loop.observations, dropped,
                        true_delays, late_count, echoes_dropped)


def _median_time(fn, repeats: int) -> tuple[float, list[float]]:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


def run(quick: bool = False) -> dict:
    """Synthesise the bag, time analyze and learn-from-bag (see the module docstring)."""
    from delay_rl_ros.analysis import read_run
    from delay_rl_ros.analysis.analyze import analyze_bag
    from delay_rl_ros.analysis.learn_from_bag import learn_from_run
    from delay_rl_ros.bag import open_bag
    from delay_rl_ros.core.live.learner_parameters import load_learner_parameters

    duration = 600.0 if quick else 3600.0
    repeats = 1 if quick else 3
    tmp = Path(tempfile.mkdtemp(prefix="delay_rl_bench_bags_"))
    try:
        t0 = time.perf_counter()
        sim = simulate_stack(tmp / "hour", duration, delay=PAPER_DELAY, jitter=0.002, seed=1)
        synth_s = time.perf_counter() - t0
        bag = tmp / "hour"
        size = sum(f.stat().st_size for f in bag.iterdir())

        def bare_pass():
            with open_bag(bag) as r:
                for _m in r.messages():
                    pass

        bare, _ = _median_time(bare_pass, repeats)
        n_out = [0]

        def analyze_once():
            n_out[0] += 1
            analyze_bag(bag, tmp / f"analysis{n_out[0]}")

        analyze_med, analyze_times = _median_time(analyze_once, repeats)

        params, _ = load_learner_parameters(overrides={"seed": 1})
        with open_bag(bag) as r:
            t0 = time.perf_counter()
            streams = read_run(r)
            read_s = time.perf_counter() - t0
        rates, totals = [], []
        updates_equal = True
        for _ in range(repeats):
            t0 = time.perf_counter()
            learner, report = learn_from_run(streams, params)
            totals.append(time.perf_counter() - t0 + read_s)
            rates.append(report.steps_per_second)
            updates_equal &= bool(np.array_equal(learner.agent.q.weights,
                                                 sim.learner.agent.q.weights))
        return {
            "bag": {"duration_s": duration, "messages": sum(sim.counts.values()),
                    "joint_states": sim.counts.get("/joint_states", 0),
                    "size_bytes": size, "synthesis_s": synth_s},
            "analyze": {"median_s": analyze_med, "runs_s": analyze_times,
                        "target_s_for_one_hour": 30.0,
                        "baseline_bare_read_s": bare},
            "learn_from_bag": {"steps": report.steps,
                               "median_steps_per_s": statistics.median(rates),
                               "runs_steps_per_s": rates,
                               "end_to_end_median_s": statistics.median(totals),
                               "read_and_decode_s": read_s,
                               "target_steps_per_s": 20000,
                               "weights_equal_live_reference": updates_equal,
                               "baseline_live_learner_steps_per_s":
                                   sim.steps / sim.learner_seconds if sim.learner_seconds else 0},
        }
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
