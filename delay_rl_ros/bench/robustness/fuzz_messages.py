"""Random and adversarial messages at the running stack (issue 9): no node may die, every bad
message is counted, weights and states stay finite and within limits.

The stack (``bench.stack.Stack``: sim at real-time factor 5, delay node, learner, recorder, all
but the sim on ``/clock``) runs while a fuzzer publishes, at ``rate`` messages per second, on
every topic a node subscribes: ``joint_states`` and ``actuation_echo`` (learner),
``command`` and ``effort_controller/commands`` (sim), ``command_undelayed`` (the delay node's
input), ``/clock`` (every node on sim time) — all of them recorded by the recorder too. Each
message is one of the kinds below: typed messages that are wrong in one way (NaN, inf, huge,
arrays shorter/longer than the names, unknown/duplicate names, zero/future/backwards stamps,
nanoseconds ≥ 10⁹, a thousand names), plausible ones (they may be accepted, which is fine), and
random bytes (CDR that Fast DDS cannot deserialise: dropped by the rmw before any callback, so
no node can count them; the test is that nothing dies). Typed fuzz messages carry
``frame_id = "fuzz"`` so the checks can tell the stack's own messages from them.

Checks (``fuzz`` returns them): every node alive at the end and stopping with exit code 0; the
learner's dropped inputs ≥ the states and echoes that are bad whatever the learner's state, the
sim's dropped commands ≥ the bad commands; the learner's checkpoint finite with |w| ≤
``WEIGHT_LIMIT``; every state the sim published finite with |φ̇| ≤ ``MAX_ABS_STATE``; every
command the learner sent finite and within its torque limits; the bag readable.
"""

from __future__ import annotations

import math
import random
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np
from builtin_interfaces.msg import Time
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, TimeReference
from std_msgs.msg import Float64MultiArray

from delay_rl_ros.bench.stack import Probe, Stack
from delay_rl_ros.core.envs.two_link_arm import GOAL_REWARD, STEP_REWARD
from delay_rl_ros.core.live.checkpoint import load_checkpoint
from delay_rl_ros.core.live.input_checks import MAX_ABS_STATE
from delay_rl_ros.core.live.learner_parameters import LEARNER_DEFAULTS
from delay_rl_ros.nodes.common import sensor_qos

JOINTS = ["joint1", "joint2"]
TORQUE_LIMITS = LEARNER_DEFAULTS["torque_limits"]
#: |Q| ≤ max |r| / (1 − γ); a weight of the 16 tilings far beyond that means divergence.
WEIGHT_LIMIT = 10 * max(abs(GOAL_REWARD), abs(STEP_REWARD)) / (1 - LEARNER_DEFAULTS["gamma"])

FRAME = "fuzz"
# Kinds of typed message that are bad whatever the receiver's state (counted as drops).
BAD_STATES = ("nan", "inf", "huge", "short", "long", "names_vs_arrays", "unknown_names",
              "duplicate_names", "zero_stamp", "many_names")
OTHER_STATES = ("plausible", "future_stamp", "past_stamp", "nanosec_overflow", "no_names")
BAD_ECHOES = ("unstamped", "effect_before_command")
OTHER_ECHOES = ("plausible", "random")
BAD_COMMANDS = ("nan", "inf", "short", "long", "unknown_names", "duplicate_names")
OTHER_COMMANDS = ("plausible", "huge", "no_names")


def _time(t: float) -> Time:
    sec = math.floor(t)
    return Time(sec=int(sec), nanosec=min(999_999_999, int((t - sec) * 1e9)))


class Fuzzer:
    """Builds and publishes the messages, counting what was sent by topic and kind."""

    def __init__(self, probe: Probe, seed: int) -> None:
        self.rng = random.Random(seed)
        n = probe.node
        self.node = n
        self.pubs = {
            "joint_states": n.create_publisher(JointState, "joint_states", 100),
            "actuation_echo": n.create_publisher(TimeReference, "actuation_echo", 100),
            "command": n.create_publisher(JointState, "command", 100),
            "effort_controller/commands": n.create_publisher(Float64MultiArray,
                                                             "effort_controller/commands", 100),
            "command_undelayed": n.create_publisher(JointState, "command_undelayed", 100),
            "/clock": n.create_publisher(Clock, "/clock", 100),
        }
        self.sent: Counter = Counter()
        self.publish_failures = 0
        self.last_stamp = time.time()

    # -- messages -------------------------------------------------------------------------------
    def _value(self) -> float:
        return self.rng.uniform(-3.0, 3.0)

    def joint_state(self, kind: str, now: float) -> JointState:
        r, m = self.rng, JointState()
        m.header.frame_id = FRAME
        m.header.stamp = _time(now)
        names = list(JOINTS)
        pos = [self._value(), self._value()]
        vel = [self._value(), self._value()]
        if kind == "nan":
            pos[r.randrange(2)] = math.nan
        elif kind == "inf":
            vel[r.randrange(2)] = r.choice([math.inf, -math.inf])
        elif kind == "huge":
            vel[r.randrange(2)] = r.choice([1e300, -1e12, 2 * MAX_ABS_STATE])
        elif kind == "short":
            pos = pos[:1]
        elif kind == "long":
            vel = [*vel, 0.0, 1.0]
        elif kind == "names_vs_arrays":  # issue 9, Found 1
            names = ["a", "b", *JOINTS]
        elif kind == "unknown_names":
            names = ["shoulder", "elbow"]
        elif kind == "duplicate_names":
            names = ["joint1", "joint1"]
        elif kind == "zero_stamp":
            m.header.stamp = Time()
        elif kind == "many_names":
            names = [f"j{i}" for i in range(1000)]
        elif kind == "future_stamp":
            m.header.stamp = Time(sec=2**31 - 1, nanosec=r.randrange(10**9))
        elif kind == "past_stamp":
            m.header.stamp = _time(now - r.uniform(0.01, 1e6))
        elif kind == "nanosec_overflow":
            m.header.stamp = Time(sec=int(now), nanosec=r.randrange(10**9, 2**32))
        elif kind == "no_names":
            names = []
        m.name, m.position, m.velocity = names, pos, vel
        return m

    def echo(self, kind: str, now: float) -> TimeReference:
        m = TimeReference(source=FRAME)
        m.header.frame_id = FRAME
        ref = now - self.rng.uniform(0.0, 1.0)
        m.time_ref, m.header.stamp = _time(ref), _time(ref + self.rng.uniform(0.0, 0.1))
        if kind == "unstamped":
            m.time_ref = Time()
        elif kind == "effect_before_command":
            m.header.stamp = _time(ref - self.rng.uniform(0.01, 10.0))
        elif kind == "random":
            m.time_ref = Time(sec=self.rng.randrange(-2**31, 2**31),
                              nanosec=self.rng.randrange(2**32))
            m.header.stamp = Time(sec=self.rng.randrange(-2**31, 2**31),
                                  nanosec=self.rng.randrange(2**32))
        return m

    def command(self, kind: str, now: float) -> JointState:
        r, m = self.rng, JointState()
        m.header.frame_id = FRAME
        m.header.stamp = _time(now)
        names = list(JOINTS)
        effort = [self._value() * 0.3, self._value() * 0.3]
        if kind == "nan":
            effort[r.randrange(2)] = math.nan
        elif kind == "inf":
            effort[r.randrange(2)] = math.inf
        elif kind == "short":
            effort = effort[:1]
        elif kind == "long":
            effort = [*effort, 1.0]
        elif kind == "unknown_names":
            names = ["shoulder", "elbow"]
        elif kind == "duplicate_names":
            names = ["joint2", "joint2"]
        elif kind == "huge":  # clamped by the sim
            effort = [r.choice([1e6, -1e300]), 0.0]
        elif kind == "no_names":
            names = []
        m.name, m.effort = names, effort
        return m

    def array(self, kind: str) -> Float64MultiArray:
        data = [self._value() * 0.3, self._value() * 0.3]
        if kind == "nan":
            data[0] = math.nan
        elif kind == "inf":
            data[1] = -math.inf
        elif kind in ("short", "unknown_names"):
            data = data[:1]
        elif kind in ("long", "duplicate_names"):
            data = [*data, 0.5, 0.5]
        elif kind == "huge":
            data = [1e300, -1e300]
        return Float64MultiArray(data=data)

    def clock(self) -> Clock:
        r = self.rng
        if r.random() < 0.5:  # a jump back of up to a minute, from the wall clock
            return Clock(clock=_time(time.time() - r.uniform(0.0, 60.0)))
        return Clock(clock=Time(sec=r.randrange(-2**31, 2**31), nanosec=r.randrange(2**32)))

    def garbage(self) -> bytes:
        n = self.rng.randrange(4, 200)
        head = bytes([0, 1, 0, 0])  # a valid CDR encapsulation header, then noise
        return head + bytes(self.rng.getrandbits(8) for _ in range(n - 4))

    # -- one message ----------------------------------------------------------------------------
    def send_one(self, clock_share: float = 0.02, garbage_share: float = 0.1) -> None:
        r, now = self.rng, time.time()
        u = r.random()
        if u < clock_share:
            topic, kind = "/clock", "clock"
            msg = self.clock()
        else:
            topic = r.choice(["joint_states", "joint_states", "actuation_echo", "command",
                              "effort_controller/commands", "command_undelayed"])
            if r.random() < garbage_share:
                kind, msg = "garbage", self.garbage()
            elif topic == "joint_states":
                kind = r.choice(BAD_STATES + OTHER_STATES)
                msg = self.joint_state(kind, now)
            elif topic == "actuation_echo":
                kind = r.choice(BAD_ECHOES + OTHER_ECHOES)
                msg = self.echo(kind, now)
            elif topic == "effort_controller/commands":
                kind = r.choice(BAD_COMMANDS + OTHER_COMMANDS)
                msg = self.array(kind)
            else:
                kind = r.choice(BAD_COMMANDS + OTHER_COMMANDS)
                msg = self.command(kind, now)
        try:
            self.pubs[topic].publish(msg)
        except Exception:  # noqa: BLE001 - the rmw refusing to send garbage is not our failure
            self.publish_failures += 1
            return
        self.sent[(topic, kind)] += 1

    def bad_sent(self, topic: str, kinds: tuple[str, ...]) -> int:
        return sum(n for (t, k), n in self.sent.items() if t == topic and k in kinds)


class _Watch:
    """What the stack itself publishes (frame_id ≠ fuzz): states and commands, checked."""

    def __init__(self, probe: Probe) -> None:
        self.states = self.bad_states = self.commands = self.bad_commands = 0
        probe.node.create_subscription(JointState, "joint_states", self._on_state,
                                       sensor_qos(1000))
        probe.node.create_subscription(JointState, "command_undelayed", self._on_command, 1000)

    def _on_state(self, m: JointState) -> None:
        if m.header.frame_id == FRAME or list(m.name) != JOINTS:
            return
        self.states += 1
        values = [*m.position, *m.velocity, *m.effort]
        if not all(math.isfinite(v) and abs(v) <= MAX_ABS_STATE for v in values):
            self.bad_states += 1

    def _on_command(self, m: JointState) -> None:
        if m.header.frame_id == FRAME or list(m.name) != JOINTS:
            return
        self.commands += 1
        ok = len(m.effort) == 2 and all(math.isfinite(v) and abs(v) <= lim + 1e-9
                                        for v, lim in zip(m.effort, TORQUE_LIMITS, strict=True))
        self.bad_commands += not ok


#: The nodes whose /diagnostics counters the fuzz run compares before and after.
DIAGNOSED = ("learner_node", "sim_node", "cmd_delay")


def _wait_for_loop(probe: Probe, fuzzer: Fuzzer, out: Path) -> None:
    """Wait (up to 60 s) for a closed loop, every node's first diagnostics and subscribers.

    The start counts need every node's diagnostics (the sim's come once per
    diagnostics_period: on a fast machine the loop closes before them).
    """
    if not probe.spin_until(lambda: len(probe.echoes) > 5
                            and all(n in probe.diag for n in DIAGNOSED)
                            and all(p.get_subscription_count() > 0
                                    for p in fuzzer.pubs.values()), 60.0):
        raise RuntimeError("the loop did not close; logs in " + str(out / "logs"))


def _send_for(probe: Probe, fuzzer: Fuzzer, seconds: float, rate: float) -> None:
    """Send one fuzzed message every 1/``rate`` s for ``seconds``, spinning the probe between."""
    t0, period = time.monotonic(), 1.0 / rate
    sent = 0
    while time.monotonic() - t0 < seconds:
        due = t0 + sent * period
        if time.monotonic() >= due:
            fuzzer.send_one()
            sent += 1
        else:
            probe.spin(min(0.005, due - time.monotonic()))


def _weights_check(checkpoint: Path) -> dict:
    """Whether the learner's saved weights are finite, and their largest magnitude."""
    if not checkpoint.exists():
        return {"finite": False, "max_abs": math.nan}
    w = load_checkpoint(checkpoint)["weights"]
    return {"finite": bool(np.all(np.isfinite(w))), "max_abs": float(np.max(np.abs(w)))}


def _bag_check(bags: list[Path]) -> dict:
    """Whether the recorder's (first) bag reads, and how many messages it holds."""
    from delay_rl_ros.bag import open_bag

    try:
        with open_bag(bags[0]) as reader:
            return {"readable": True,
                    "messages": sum(t.message_count for t in reader.topics.values())}
    except Exception as exc:  # noqa: BLE001 - reported, the check fails
        return {"readable": False, "error": str(exc)}


def fuzz(seconds: float = 20.0, rate: float = 200.0, seed: int = 1,
         out: Path | None = None) -> dict:
    """Fuzz the running stack for ``seconds``; the checks of the module docstring (dict)."""
    out = Path(out or tempfile.mkdtemp(prefix="fuzz_"))
    stack = Stack(out, real_time_factor=5.0, checkpoint_period=5.0)
    probe = Probe(stack.domain_id)
    fuzzer = Fuzzer(probe, seed)
    watch = _Watch(probe)
    error = None
    try:
        stack.start_all()
        _wait_for_loop(probe, fuzzer, out)
        start = {n: dict(d) for n, d in probe.diag.items()}
        _send_for(probe, fuzzer, seconds, rate)
        probe.spin(2.5)  # every node's diagnostics after the last message
        alive = [n for n in stack.names if n not in stack.dead()]
        end = {n: dict(d) for n, d in probe.diag.items()}
    except RuntimeError as exc:
        error, alive, start, end = str(exc), [], {}, {}
    finally:
        codes = stack.stop()
        probe.close()

    def grew(node: str, key: str) -> float:
        try:
            return float(end[node][key]) - float(start[node].get(key, 0))
        except (KeyError, ValueError):
            return math.nan

    bad_learner = (fuzzer.bad_sent("joint_states", BAD_STATES)
                   + fuzzer.bad_sent("actuation_echo", BAD_ECHOES))
    bad_sim = (fuzzer.bad_sent("command", BAD_COMMANDS)
               + fuzzer.bad_sent("effort_controller/commands", BAD_COMMANDS))
    weights = _weights_check(stack.checkpoint)
    bag = _bag_check(stack.bags)
    logs = {p.name: p.read_text(errors="replace") for p in (out / "logs").glob("*.log")}
    return {
        "seconds": seconds, "rate_per_s": rate, "seed": seed, "error": error,
        "sent": sum(fuzzer.sent.values()), "publish_failures": fuzzer.publish_failures,
        "sent_by_topic_and_kind": {f"{t} {k}": n for (t, k), n in sorted(fuzzer.sent.items())},
        "alive_at_end": alive, "exit_codes": codes,
        "logs_with_traceback": [n for n, text in logs.items() if "Traceback" in text],
        "learner": {"bad_sent": bad_learner,
                    "dropped": grew("learner_node", "dropped_inputs"),
                    "callback_errors": grew("learner_node", "callback_errors"),
                    "interrupted_episodes": grew("learner_node", "interrupted_episodes"),
                    "clock_resets": grew("learner_node", "clock_resets"),
                    "observations": grew("learner_node", "observations")},
        "sim": {"bad_sent": bad_sim, "dropped": grew("sim_node", "dropped_total")},
        "cmd_delay": {"sent": sum(n for (t, _), n in fuzzer.sent.items()
                                  if t == "command_undelayed"),
                      "received": grew("cmd_delay", "received")},
        "weights": weights | {"limit": WEIGHT_LIMIT},
        "stack_states": watch.states, "stack_states_out_of_limits": watch.bad_states,
        "learner_commands": watch.commands, "learner_commands_out_of_limits": watch.bad_commands,
        "bag": bag, "out": str(out),
    }


def run(quick: bool = False) -> dict:
    """Entry point of ``delay-rl bench fuzz_messages`` (``quick``: 9 s, as its test runs).

    The stack's folder (logs, bag, checkpoint) is kept: the result's ``out`` names it.
    """
    return fuzz(seconds=9.0 if quick else 20.0)
