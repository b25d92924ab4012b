"""replay_node: publish a bag's messages with their original timing (``ros2 bag play``).

Any bag :func:`delay_rl_ros.bag.open_bag` reads (this package's recorder, rosbag2, rosbags'
Writer; MCAP or sqlite3; bag folders with or without ``metadata.yaml``, bare ``.mcap``). The
recorded CDR bytes are published as they are (no deserialisation) with the recorded type, on the
recorded (absolute) topic names — remappable with ``remap`` ("from:=to") or the usual
``--ros-args -r /from:=/to``. QoS per topic follows the bag's ``offered_qos_profiles``
(reliable / transient_local only if every recorded publisher offered it, as rosbag2 adapts),
depth ``qos_depth``. Command topics (``analysis.replay_schedule.is_command_topic``: the
learner's ``command``, ros2_control's ``*/commands``, ...) are left out, with a warning, unless
``include_commands``: a real arm's bag must not drive a live controller by accident.

Timing (``delay_rl_ros.analysis.replay_schedule``): message i is due
``(log_time_i − t_begin) / rate`` after the start (``t_begin`` = bag start + ``start_offset``),
published from a dedicated thread that sleeps to absolute due times on the steady clock and
yield-spins the last ``spin_margin`` (lateness p50/p99 in ``/diagnostics`` and the final log
line). ``loop`` repeats the window. ``publish_clock`` publishes ``/clock`` (rosgraph_msgs/Clock)
(clock QoS: best effort, depth 1) with the bag time every ``clock_period`` wall seconds and
before every message, so nodes with
``use_sim_time`` follow the bag's time (a recorded ``/clock`` is then not replayed).
``wait_for_subscribers`` N holds the start until every
replayed topic has N matched subscriptions (at most ``wait_timeout`` s), ``start_delay`` adds a
pause. When the bag is done (and not looping) the node exits (``exit_when_done``).

Nothing is lost at the exit: a reliable sample a subscriber has not acknowledged yet (its first
transmission missed, e.g. it arrived before the subscriber had matched this writer, on a busy
machine) is sent again only while this writer lives, so before exiting the node waits up to
``ack_timeout`` s for every subscriber's acknowledgement of every message (rosbag2's
``--wait-for-all-acked``): ``wait_for_acked`` ``auto`` (the default) does so when a replayed
topic is a learner's input (``joint_states``, ``actuation_echo``; ``is_learner_input``),
``always`` for any bag, ``never`` exits at once. A subscriber that matched only after the
message was published is not waited for (``wait_for_subscribers`` is for that).

Bad input: a missing, empty, non-MCAP or corrupt bag, no topic selected, or an invalid
parameter is one line naming the problem and exit code 2; a truncated bag (crashed recorder) is
replayed as far as it is valid, with a warning; a corrupt chunk met during the replay stops it
with one line and exit code 2. A topic whose type is not installed is skipped with a warning.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from delay_rl_ros.analysis.replay_schedule import (
    NS,
    Pacer,
    ReplayOptions,
    ReplaySchedule,
    is_learner_input,
    left_out_commands,
    parse_remaps,
    plan_topics,
)
from delay_rl_ros.bag import BagError, open_bag
from delay_rl_ros.nodes.common import (
    DelayRlNode,
    clock_qos,
    declare_parameters,
    import_message_type,
    qos_for_publishers,
    run_node,
)

# name → (default, description)
PARAMETERS: dict[str, tuple[Any, str]] = {
    "bag": ("", "Bag to replay: a bag folder (with or without metadata.yaml) or a .mcap/.db3 "
            "file. Required."),
    "rate": (1.0, "Playback speed factor (> 0): 2.0 plays twice as fast."),
    "start_offset": (0.0, "Seconds into the bag to start from (>= 0)."),
    "duration": (0.0, "Bag seconds to replay from the start offset; 0 = to the end."),
    "loop": (False, "Replay the window again and again."),
    "topics": (Parameter.Type.STRING_ARRAY, "Recorded topics to replay; unset/empty together "
               "with an empty topic_regex = all."),
    "topic_regex": ("", "Also replay recorded topics this regex matches (re.search)."),
    "exclude_regex": ("", "Never replay topics this regex matches (re.search)."),
    "include_commands": (False, "Also replay command topics (command, command_undelayed, "
                         "*/commands, joint_trajectory, cmd_vel); false: left out, so a real "
                         "arm's bag cannot drive a live controller."),
    "remap": (Parameter.Type.STRING_ARRAY, "Output names: list of 'from:=to' on the recorded "
              "names (also: --ros-args -r /from:=/to)."),
    "publish_clock": (False, "Publish /clock with the bag time (for use_sim_time nodes)."),
    "clock_period": (0.01, "Wall seconds between /clock messages (besides one before each "
                     "message) when publish_clock is true."),
    "qos_depth": (100, "KEEP_LAST depth of every replay publisher."),
    "wait_for_subscribers": (0, "Start only when every replayed topic has this many matched "
                             "subscriptions (0 = do not wait)."),
    "wait_timeout": (10.0, "Seconds to wait for wait_for_subscribers before starting anyway."),
    "start_delay": (0.0, "Seconds to pause before the first message."),
    "spin_margin": (0.001, "Seconds before a due time the thread stops sleeping and yields "
                    "(precision vs CPU)."),
    "exit_when_done": (True, "Exit (code 0) after the last message when not looping."),
    "wait_for_acked": ("auto", "Before exiting, wait for every subscriber to acknowledge every "
                       "message: 'auto' (when a replayed topic is a learner's input: "
                       "joint_states, actuation_echo), 'always' or 'never'."),
    "ack_timeout": (5.0, "Longest wait for the acknowledgements at the end (s, > 0)."),
    "diagnostics_period": (1.0, "Seconds between /diagnostics messages (0 disables)."),
}


#: values of ``wait_for_acked``
ACK_MODES = ("auto", "always", "never")


def recorded_offer(profile: dict) -> QoSProfile:
    """A bag's ``offered_qos_profiles`` entry → the QoS it describes (reliability and
    durability; ``system_default`` is the RMW's default, reliable and volatile)."""
    reliability = str(profile.get("reliability", "")).lower()
    durability = str(profile.get("durability", "")).lower()
    return QoSProfile(
        depth=1,
        reliability=(ReliabilityPolicy.RELIABLE if reliability in ("reliable", "system_default")
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if durability == "transient_local"
                    else DurabilityPolicy.VOLATILE))


def publisher_qos(profiles: tuple[dict, ...], depth: int) -> QoSProfile:
    """The replay publisher of a topic: the recorded publishers' QoS copied by the one rule
    (``nodes.common.qos_for_publishers``)."""
    return qos_for_publishers([recorded_offer(p) for p in profiles], depth, publisher=True)


def _time(ns: int) -> Time:
    sec, nsec = divmod(int(ns), NS)
    return Time(sec=sec, nanosec=nsec)


def _check_parameters(p: dict[str, Any]) -> None:
    """A one-line ``ValueError`` for the first out-of-range replay parameter."""
    if p["qos_depth"] < 1:
        raise ValueError(f"parameter 'qos_depth' must be >= 1, got {p['qos_depth']}")
    if p["wait_for_subscribers"] < 0:
        raise ValueError(f"parameter 'wait_for_subscribers' must be >= 0, got "
                         f"{p['wait_for_subscribers']}")
    for name in ("wait_timeout", "start_delay", "spin_margin", "diagnostics_period"):
        if not p[name] >= 0:
            raise ValueError(f"parameter '{name}' must be >= 0, got {p[name]}")
    if p["wait_for_acked"] not in ACK_MODES:
        raise ValueError(f"parameter 'wait_for_acked' must be one of {', '.join(ACK_MODES)}"
                         f", got {p['wait_for_acked']!r}")
    if not p["ack_timeout"] > 0:
        raise ValueError(f"parameter 'ack_timeout' must be > 0, got {p['ack_timeout']}")
    if p["publish_clock"] and not p["clock_period"] > 0:
        raise ValueError(f"parameter 'clock_period' must be > 0, got {p['clock_period']}")


class ReplayNode(DelayRlNode):
    """Publish a bag's messages with their recorded timing; see the module docstring."""

    def __init__(self, node_name: str = "replay_node", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        p = declare_parameters(self, PARAMETERS)  # all read-only at run time
        if not p["bag"]:
            raise ValueError("parameter 'bag' is required (a bag folder or .mcap/.db3 file)")
        self.options = ReplayOptions(
            rate=p["rate"], start_offset=p["start_offset"], duration=p["duration"],
            loop=p["loop"], topics=tuple(p["topics"] or ()), topic_regex=p["topic_regex"],
            exclude_regex=p["exclude_regex"], remap=parse_remaps(r for r in p["remap"] or () if r),
            include_commands=p["include_commands"])
        _check_parameters(p)
        self.p = p
        try:
            self.reader = open_bag(p["bag"])
        except BagError as exc:
            raise ValueError(str(exc)) from None
        for w in self.reader.warnings:
            self.get_logger().warning(f"{w} (replaying what is valid)")
        try:
            plan = self._plan()
            self._create_replay_publishers(plan)
            self.schedule = ReplaySchedule(self.reader, self.options, self._replay_pubs)
        except BaseException:
            self.reader.close()
            raise
        self.plan = plan
        self.learner_inputs = [self._replay_pubs[t.name].topic_name for t in plan
                               if t.name in self._replay_pubs
                               and is_learner_input(self._replay_pubs[t.name].topic_name, t.type)]
        self.waits_for_acks = (p["wait_for_acked"] == "always" or p["wait_for_acked"] == "auto"
                               and bool(self.learner_inputs))
        self.ack_wait_s: float | None = None
        self._clock_pub = (self.create_publisher(ClockMsg, "/clock", clock_qos())
                           if p["publish_clock"] else None)
        self.start_diagnostics("replay", p["diagnostics_period"])
        self._stop = threading.Event()
        self.pacer = Pacer(p["spin_margin"], stop=self._stop)
        self.fatal_exit_code = 2
        self.published = 0
        self.iteration = 0
        self.state = "waiting"
        total = sum(self.reader.topics[n].message_count for n in self._replay_pubs)
        self.get_logger().info(
            f"replaying {len(self._replay_pubs)} topics ({total} messages recorded) from "
            f"{self.reader.path} ({self.schedule.span_s:.3f} s at rate {self.options.rate}"
            f"{', loop' if self.options.loop else ''}"
            f"{', /clock' if self._clock_pub else ''}"
            f"{', waiting for acknowledgements at the end' if self.waits_for_acks else ''})")
        self._thread = threading.Thread(target=self._run, name="replay", daemon=True)
        self._thread.start()

    # -- what to replay --------------------------------------------------------------------------
    def _plan(self) -> list:
        """The recorded topics to replay; why the others are left out goes to the log."""
        if self.reader.message_count == 0:
            raise ValueError(f"{self.reader.path}: the bag holds no messages")
        plan = plan_topics(self.reader.topics, self.options)
        commands = left_out_commands(self.reader.topics, self.options)
        if commands:
            self.get_logger().warning(f"not replaying {', '.join(commands)}: command "
                                      "topics drive a live controller (include_commands "
                                      "to replay them)")
        if self.p["publish_clock"] and any(t.out == "/clock" for t in plan):
            self.get_logger().info("not replaying the recorded /clock: publish_clock "
                                   "publishes the bag time there")
            plan = [t for t in plan if t.out != "/clock"]
        if not plan:
            hint = (f"; {', '.join(commands)} left out as commands: include_commands"
                    if commands else "")
            raise ValueError(f"{self.reader.path}: no recorded topic is selected (recorded: "
                             f"{', '.join(self.reader.topics) or 'none'}{hint})")
        return plan

    def _create_replay_publishers(self, plan: list) -> None:
        """One publisher per planned topic whose message type is installed (QoS as recorded)."""
        self._replay_pubs: dict[str, Any] = {}
        self._replay_counts: dict[str, int] = {}
        for t in plan:
            try:
                cls = import_message_type(t.type)
            except ValueError as exc:
                self.get_logger().warning(f"not replaying {t.name}: {exc}")
                continue
            self._replay_pubs[t.name] = self.create_publisher(
                cls, t.out, publisher_qos(t.qos_profiles, int(self.p["qos_depth"])))
            self._replay_counts[t.name] = 0
        if not self._replay_pubs:
            raise ValueError(f"{self.reader.path}: none of the selected topics has an "
                             "installed message type")

    # -- replay thread ---------------------------------------------------------------------------
    def _wait_for_subscribers(self) -> None:
        need = int(self.p["wait_for_subscribers"])
        if need <= 0:
            return
        end = time.monotonic() + self.p["wait_timeout"]
        while not self._stop.is_set():
            missing = [n for n, pub in self._replay_pubs.items()
                       if pub.get_subscription_count() < need]
            if not missing:
                return
            if time.monotonic() >= end:
                self.get_logger().warning(f"starting without {need} subscriber(s) on "
                                          f"{', '.join(missing)} after {self.p['wait_timeout']} s")
                return
            self._stop.wait(0.01)

    def _run(self) -> None:
        try:
            self._wait_for_subscribers()
            if self.p["start_delay"] > 0 and self._stop.wait(self.p["start_delay"]):
                return
            self.state = "playing"
            if self._play() and self.waits_for_acks:
                self._wait_for_acks()
        except BagError as exc:
            self.fatal_error = str(exc)
        except Exception as exc:  # noqa: BLE001 - the thread must not die silently
            if self.context.ok():
                self.fatal_error = f"replay stopped: {exc!r}"
        finally:
            self.state = "done"
            late = np.array(self.pacer.late_ns) / 1e6 if self.pacer.late_ns else np.zeros(1)
            if self.context.ok():
                if self.fatal_error is None:
                    self.get_logger().info(
                        f"replayed {self.published} messages ({self.iteration + 1} pass"
                        f"{'es' if self.iteration else ''}); lateness p50 "
                        f"{np.median(late):.3f} ms, p99 {np.percentile(late, 99):.3f} ms"
                        + (f"; acknowledged after {self.ack_wait_s * 1e3:.1f} ms"
                           if self.ack_wait_s is not None else ""))
                if self.fatal_error is not None or self.p["exit_when_done"]:
                    self.context.try_shutdown()

    def _wait_for_acks(self) -> None:
        """Block until every matched subscriber acknowledged every message, at most
        ``ack_timeout`` s in all (in slices, so that a stop request ends it); a warning names
        the topics still unacknowledged."""
        t0 = time.monotonic()
        end = t0 + self.p["ack_timeout"]
        unacked = list(self._replay_pubs.values())
        while unacked and not self._stop.is_set():
            slice_ns = round(min(0.1, max(0.0, end - time.monotonic())) * NS)
            unacked = [pub for pub in unacked
                       if not pub.wait_for_all_acked(Duration(nanoseconds=slice_ns))]
            if time.monotonic() >= end:
                break
        self.ack_wait_s = time.monotonic() - t0
        if unacked and not self._stop.is_set():
            self.get_logger().warning(
                f"not every subscriber acknowledged every message on "
                f"{', '.join(pub.topic_name for pub in unacked)} within ack_timeout "
                f"{self.p['ack_timeout']} s")

    def _play(self) -> bool:
        """Publish the schedule; True when it ran to its end, False when stopped."""
        pacer = self.pacer
        clock_pub = self._clock_pub
        clock_ns = round(self.p["clock_period"] * NS)
        last_clock = -1
        next_clock = 0
        pubs = self._replay_pubs
        counts = self._replay_counts
        pacer.restart()
        if clock_pub is not None:
            t = self.schedule.bag_time_at(0)
            clock_pub.publish(ClockMsg(clock=_time(t)))
            last_clock = t
            next_clock = clock_ns
        for item in self.schedule.messages():
            if clock_pub is not None:
                while next_clock < item.due_ns:
                    if not pacer.wait_until(next_clock):
                        return False
                    t = self.schedule.bag_time_at(next_clock)
                    if t != last_clock:
                        clock_pub.publish(ClockMsg(clock=_time(t)))
                        last_clock = t
                    next_clock += clock_ns
            if not pacer.wait_until(item.due_ns):
                return False
            if clock_pub is not None and item.bag_time_ns != last_clock:
                clock_pub.publish(ClockMsg(clock=_time(item.bag_time_ns)))
                last_clock = item.bag_time_ns
            self.iteration = item.iteration
            pubs[item.topic].publish(item.data)
            counts[item.topic] += 1
            self.published += 1
            if self._stop.is_set():
                return False
        return True

    # -- diagnostics -----------------------------------------------------------------------------
    def diagnostic_status(self):
        late = np.array(self.pacer.late_ns[-1000:]) / 1e9 if self.pacer.late_ns else None
        values = {"bag": str(self.reader.path), "state": self.state,
                  "published": self.published, "pass": self.iteration + 1,
                  "rate": self.options.rate,
                  "lateness_p50_s": float(np.median(late)) if late is not None else "",
                  "lateness_p99_s": float(np.percentile(late, 99)) if late is not None else ""}
        return values, {}, DiagnosticStatus.OK, self.state

    def close(self) -> None:
        """Stop the replay thread and close the bag; run_node calls this on shutdown."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.reader.close()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run delay_rl_ros replay_node``."""
    return run_node(ReplayNode, args, description=__doc__)


if __name__ == "__main__":
    sys.exit(main())
