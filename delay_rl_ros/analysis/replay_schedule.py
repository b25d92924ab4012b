"""Timing of a bag replay, ROS-free: which messages go out, on which topic, and when.

What ``ros2 bag play`` does, as plain logic the ``replay_node`` drives:

* **selection**: ``topics`` / ``topic_regex`` / ``exclude_regex`` with rosbag2's rules
  (:class:`~delay_rl_ros.bag.TopicFilter`; nothing given = every recorded topic, hidden ones
  included since they were recorded on purpose);
* **commands left out**: a topic that commands an arm (``is_command_topic``) is not replayed
  unless ``include_commands``: a bag recorded on a real arm replayed next to a live
  controller would otherwise drive it with the recorded torques;
* **learner inputs**: a topic a learner_node reads (``is_learner_input``: ``joint_states``,
  ``actuation_echo``), for which the node waits for every acknowledgement before it exits;
* **remap**: ``"from:=to"`` pairs on the recorded (absolute) names;
* **timing**: message i is due ``(log_time_i − t_begin) / rate`` after the start, where
  ``t_begin = bag start + start_offset``; ``duration`` (bag seconds, 0 = to the end) cuts the
  window; with ``loop`` the window repeats every ``span / rate + one mean message interval``;
* **bag time** (``/clock``): the bag instant that corresponds to a time since the start
  (``t_begin + elapsed·rate`` within the current pass);
* **pacing**: :class:`Pacer` waits for absolute due times on a monotonic clock — sleeps until
  ``spin_margin`` before, then yields until due (a plain ``sleep`` wakes ~0.1–1 ms late).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field

from delay_rl_ros.bag import BagReader, TopicFilter, TopicInfo

NS = 1_000_000_000


def _number(name: str, value, *, low: float, low_open: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"parameter '{name}' must be a number, got {value!r}") from None
    ok = math.isfinite(v) and (v > low if low_open else v >= low)
    if not ok:
        raise ValueError(f"parameter '{name}' must be {'>' if low_open else '>='} {low:g}, "
                         f"got {value!r}")
    return v


def _absolute(name: str) -> str:
    return name if name.startswith("/") else "/" + name


def parse_remaps(items: Iterable[str]) -> dict[str, str]:
    """``["from:=to", ...]`` → {from: to} on absolute names; ValueError naming ``remap``."""
    out: dict[str, str] = {}
    for item in items:
        src, sep, dst = str(item).partition(":=")
        src, dst = src.strip(), dst.strip()
        if not sep or not src or not dst:
            raise ValueError(f"parameter 'remap': {item!r} is not 'from:=to'")
        out[_absolute(src)] = _absolute(dst)
    return out


#: last name segments of topics that command an arm: the learner's ``command`` and
#: ``command_undelayed``, ros2_control's forward command controllers (``<controller>/commands``,
#: e.g. ``effort_controller/commands``), a trajectory controller's ``joint_trajectory``, and a
#: mobile base's ``cmd_vel``
COMMAND_TOPIC_NAMES = frozenset({"command", "command_undelayed", "commands", "joint_trajectory",
                                 "cmd_vel"})
#: message types that are commands whatever the topic is called
COMMAND_TYPES = frozenset({"trajectory_msgs/msg/JointTrajectory",
                           "control_msgs/msg/JointJog"})


def is_command_topic(name: str, type_name: str = "") -> bool:
    """Whether replaying this recorded topic could drive hardware (``COMMAND_TOPIC_NAMES``,
    ``COMMAND_TYPES``; any ``std_msgs/Float64MultiArray`` on ``*/commands`` is covered by the
    name)."""
    return (name.rstrip("/").rsplit("/", 1)[-1] in COMMAND_TOPIC_NAMES
            or type_name.replace("/msg/", "/") in {t.replace("/msg/", "/")
                                                   for t in COMMAND_TYPES})


#: the learner_node's inputs (its subscriptions, relative names) and their types: a replay
#: that publishes one of them feeds a learner
LEARNER_INPUTS = {"joint_states": "sensor_msgs/msg/JointState",
                  "actuation_echo": "sensor_msgs/msg/TimeReference"}


def is_learner_input(name: str, type_name: str) -> bool:
    """Whether a learner_node reads this topic (``LEARNER_INPUTS``, in any namespace): the
    replay then waits for its subscribers' acknowledgements by default before it exits."""
    wanted = LEARNER_INPUTS.get(name.rstrip("/").rsplit("/", 1)[-1])
    return wanted is not None and type_name.replace("/msg/", "/") == wanted.replace("/msg/", "/")


@dataclass(frozen=True)
class ReplayOptions:
    """What to replay and how fast (the replay node's parameters)."""

    rate: float = 1.0
    start_offset: float = 0.0
    duration: float = 0.0
    loop: bool = False
    topics: tuple[str, ...] = ()
    topic_regex: str = ""
    exclude_regex: str = ""
    remap: dict[str, str] = field(default_factory=dict)
    include_commands: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "rate", _number("rate", self.rate, low=0.0, low_open=True))
        object.__setattr__(self, "start_offset",
                           _number("start_offset", self.start_offset, low=0.0))
        object.__setattr__(self, "duration", _number("duration", self.duration, low=0.0))
        object.__setattr__(self, "topics", tuple(_absolute(t) for t in self.topics if t))
        TopicFilter(self.topics, self.topic_regex, self.exclude_regex)  # validates the regexes

    @property
    def topic_filter(self) -> TopicFilter:
        return TopicFilter(self.topics, self.topic_regex, self.exclude_regex,
                           include_hidden=True)


@dataclass(frozen=True)
class PlannedTopic:
    """A recorded topic that will be replayed, and where."""

    name: str
    out: str
    type: str
    count: int
    qos_profiles: tuple[dict, ...] = ()


def plan_topics(topics: dict[str, TopicInfo], options: ReplayOptions) -> list[PlannedTopic]:
    """The recorded topics the options select (with their output names), sorted by name;
    command topics only with ``include_commands`` (``left_out_commands`` names the others)."""
    chosen = options.topic_filter
    plan = [PlannedTopic(name, options.remap.get(name, name), info.type, info.message_count,
                         tuple(info.offered_qos_profiles))
            for name, info in sorted(topics.items()) if chosen(name)
            and (options.include_commands or not is_command_topic(name, info.type))]
    outs: dict[str, str] = {}
    for p in plan:
        other = outs.setdefault(p.out, p.name)
        if other != p.name and topics[other].type != p.type:
            raise ValueError(f"parameter 'remap': {other} and {p.name} would both be published "
                             f"on {p.out} with different types")
    return plan


def left_out_commands(topics: dict[str, TopicInfo], options: ReplayOptions) -> list[str]:
    """The selected recorded topics ``plan_topics`` leaves out as commands."""
    if options.include_commands:
        return []
    chosen = options.topic_filter
    return [name for name, info in sorted(topics.items())
            if chosen(name) and is_command_topic(name, info.type)]


@dataclass(frozen=True, slots=True)
class Scheduled:
    """One message to publish ``due_ns`` after the start of the replay."""

    due_ns: int
    bag_time_ns: int
    topic: str
    data: bytes
    iteration: int


class ReplaySchedule:
    """Due times of the selected messages of ``reader`` (see the module docstring)."""

    def __init__(self, reader: BagReader, options: ReplayOptions, topics: Iterable[str]) -> None:
        self.reader = reader
        self.options = options
        self.topics = sorted(set(topics))
        start, end = reader.start_time_ns, reader.end_time_ns
        if start is None or end is None:
            raise ValueError(f"{reader.path}: the bag holds no messages")
        self.begin_ns = start + round(options.start_offset * NS)
        if self.begin_ns > end:
            raise ValueError(f"parameter 'start_offset': {options.start_offset} s is past the "
                             f"end of the bag ({(end - start) / NS:.3f} s long)")
        self.end_ns = end if not options.duration else min(
            end, self.begin_ns + round(options.duration * NS))
        counts = sum(reader.topics[t].message_count for t in self.topics if t in reader.topics)
        span = self.end_ns - self.begin_ns
        gap = span / max(1, counts - 1) if counts > 1 else NS / 10
        #: one pass of the window, in replay (wall) ns, when looping
        self.period_ns = max(1, round((span + gap) / options.rate))

    @property
    def span_s(self) -> float:
        """Wall seconds one pass takes."""
        return (self.end_ns - self.begin_ns) / NS / self.options.rate

    def messages(self) -> Iterator[Scheduled]:
        """Every selected message with its due time, pass after pass when looping."""
        rate = self.options.rate
        iteration = 0
        while True:
            offset = iteration * self.period_ns
            any_message = False
            for m in self.reader.messages(self.topics, self.begin_ns, self.end_ns + 1):
                any_message = True
                due = offset + round((m.log_time_ns - self.begin_ns) / rate)
                yield Scheduled(due, m.log_time_ns, m.topic, m.data, iteration)
            if not self.options.loop or not any_message:
                return
            iteration += 1

    def bag_time_at(self, elapsed_ns: int) -> int:
        """Bag time (ns) at ``elapsed_ns`` since the start (the value of /clock)."""
        if self.options.loop:
            elapsed_ns %= self.period_ns
        t = self.begin_ns + round(elapsed_ns * self.options.rate)
        return min(t, self.end_ns) if not self.options.loop else t


class Pacer:
    """Waits for absolute due times on a monotonic clock, precisely (sleep, then yield-spin).

    ``clock`` returns ns (default ``time.monotonic_ns``); ``stop`` (an Event-like with
    ``wait(timeout) -> bool``) ends a wait early. Lateness of each wait is kept for statistics.
    """

    def __init__(self, spin_margin: float = 0.001, clock: Callable[[], int] = time.monotonic_ns,
                 stop=None) -> None:
        self.spin_margin_ns = round(_number("spin_margin", spin_margin, low=0.0) * NS)
        self.clock = clock
        self.stop = stop
        self.start_ns = clock()
        self.late_ns: list[int] = []

    def restart(self) -> None:
        self.start_ns = self.clock()

    def elapsed_ns(self) -> int:
        return self.clock() - self.start_ns

    def wait_until(self, due_ns: int) -> bool:
        """Block until ``due_ns`` after the start; False if stopped meanwhile."""
        target = self.start_ns + due_ns
        while True:
            now = self.clock()
            left = target - now
            if left <= 0:
                self.late_ns.append(-left)
                if len(self.late_ns) > 10000:
                    del self.late_ns[:5000]
                return True
            if left > self.spin_margin_ns:
                seconds = (left - self.spin_margin_ns) / NS
                if self.stop is not None:
                    if self.stop.wait(seconds):
                        return False
                else:
                    time.sleep(seconds)
            else:
                if self.stop is not None and self.stop.is_set():
                    return False
                time.sleep(0)
