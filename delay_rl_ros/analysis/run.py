"""Bags of the live stack as arrays: :func:`read_run` gathers the streams of a run.

Joint states, the learner's commands, actuation echoes, the learner's delay estimate, episode
returns and effective actions, in one pass over the bag, sorted by log time, with stamps kept as
integer nanoseconds (``sec·10⁹ + nanosec``, exact) and as the float seconds the nodes compute
(``sec + nanosec·1e-9``), so a learner fed from the arrays sees bit-identical numbers. Messages
are decoded by ``analysis.cdr`` (the bag's own definitions when that fails).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from delay_rl_ros.analysis import cdr
from delay_rl_ros.bag import BagError, BagReader
from delay_rl_ros.core.live.learner_loop import ZERO_TORQUE_FRAME


def stamp_seconds(ns) -> np.ndarray | float:
    """Integer ns → float seconds exactly as the nodes compute them (``sec + nanosec * 1e-9``)."""
    if isinstance(ns, np.ndarray):
        sec, nsec = np.divmod(ns.astype(np.int64), cdr.NS)
        return sec.astype(np.float64) + nsec.astype(np.float64) * 1e-9
    sec, nsec = divmod(int(ns), cdr.NS)
    return sec + nsec * 1e-9


def running_median(values: np.ndarray, ends: np.ndarray, window: int) -> np.ndarray:
    """Median of ``values[max(0, e - window):e]`` for each end index ``e`` (NaN for e = 0).

    What the live learner's ``DelayEstimator`` reports after ``e`` samples (np.median), for all
    ends at once.
    """
    ends = np.asarray(ends, dtype=np.int64)
    out = np.full(ends.size, np.nan)
    if not values.size:
        return out
    full = ends >= window
    if window <= values.size and np.any(full):
        win = np.lib.stride_tricks.sliding_window_view(values, window)
        med = np.median(win, axis=1)
        out[full] = med[ends[full] - window]
    for i in np.flatnonzero((~full) & (ends > 0)):
        out[i] = np.median(values[:ends[i]])
    return out


# ------------------------------------------------------------------------------------------------
# runs
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RunTopics:
    """Topic names of a run's streams (``None``: pick the stack's default if the bag has it)."""

    joint_states: str = "/joint_states"
    command: str | None = None  # /command_undelayed if recorded, else /command
    echo: str = "/actuation_echo"
    control_delay: str = "/learner/control_delay"
    episode_return: str = "/learner/episode_return"
    effective_action: str = "/learner/effective_action"
    journal: str = "/learner/journal"

    def resolved(self, available: Iterable[str]) -> RunTopics:
        """Fill in ``command`` from what the bag holds."""
        if self.command is not None:
            return self
        names = set(available)
        cmd = "/command_undelayed" if "/command_undelayed" in names else "/command"
        return dataclasses.replace(self, command=cmd)


def _empty(shape=(0,), dtype=np.float64) -> np.ndarray:
    return np.zeros(shape, dtype=dtype)


@dataclass
class RunStreams:
    """The streams of one run, each sorted by log time (ns).

    ``js_x`` are ``[φ1, …, φn, φ̇1, …, φ̇n]`` in ``joint_names`` order (NaN where a message lacks
    them); ``stop_*`` are the learner's zero-torque safety commands (``frame_id``
    ``ZERO_TORQUE_FRAME``), apart from ``cmd_*``, its answers to observations; ``*_stamp``
    are header stamps in ns; ``echo_ref`` is the echoed command stamp,
    ``echo_effect`` the effect instant.
    """

    topics: RunTopics
    joint_names: tuple[str, ...]
    js_log: np.ndarray = field(default_factory=lambda: _empty(dtype=np.int64))
    js_stamp: np.ndarray = field(default_factory=lambda: _empty(dtype=np.int64))
    js_x: np.ndarray = field(default_factory=lambda: _empty((0, 4)))
    js_effort: np.ndarray = field(default_factory=lambda: _empty((0, 2)))
    js_valid: np.ndarray = field(default_factory=lambda: _empty(dtype=bool))
    cmd_log: np.ndarray = field(default_factory=lambda: _empty(dtype=np.int64))
    cmd_stamp: np.ndarray = field(default_factory=lambda: _empty(dtype=np.int64))
    cmd_effort: np.ndarray = field(default_factory=lambda: _empty((0, 2)))
    stop_log: np.ndarray = field(default_factory=lambda: _empty(dtype=np.int64))
    stop_stamp: np.ndarray = field(default_factory=lambda: _empty(dtype=np.int64))
    echo_log: np.ndarray = field(default_factory=lambda: _empty(dtype=np.int64))
    echo_ref: np.ndarray = field(default_factory=lambda: _empty(dtype=np.int64))
    echo_effect: np.ndarray = field(default_factory=lambda: _empty(dtype=np.int64))
    delay_log: np.ndarray = field(default_factory=lambda: _empty(dtype=np.int64))
    delay_value: np.ndarray = field(default_factory=_empty)
    return_log: np.ndarray = field(default_factory=lambda: _empty(dtype=np.int64))
    return_value: np.ndarray = field(default_factory=_empty)
    eff_log: np.ndarray = field(default_factory=lambda: _empty(dtype=np.int64))
    eff_stamp: np.ndarray = field(default_factory=lambda: _empty(dtype=np.int64))
    eff_value: np.ndarray = field(default_factory=lambda: _empty((0, 2)))
    present: frozenset = frozenset()   # the topic names of ``topics`` the bag holds
    slow_decodes: int = 0             # messages decoded by the generic (rosbags) path
    # with ``every_topic``: log times and publication sequence numbers of every topic
    topic_log: dict[str, np.ndarray] = field(default_factory=dict)
    topic_seq: dict[str, np.ndarray] = field(default_factory=dict)
    extra: dict[str, list] = field(default_factory=dict)  # messages of ``keep`` topics

    @property
    def has_echoes(self) -> bool:
        return self.topics.echo in self.present and self.echo_ref.size > 0


class _Decoder:
    """Fast path first, the bag's generic decoder as fallback (counts how often)."""

    def __init__(self, reader: BagReader) -> None:
        self.reader = reader
        self.slow = 0

    def joint_state(self, msg) -> cdr.JointStateData:
        try:
            return cdr.decode_joint_state(msg.data)
        except cdr.CdrError:
            self.slow += 1
            m = self.reader.decode(msg)
            stamp = int(m.header.stamp.sec) * cdr.NS + int(m.header.stamp.nanosec)
            return cdr.JointStateData(stamp, tuple(m.name), tuple(float(v) for v in m.position),
                                      tuple(float(v) for v in m.velocity),
                                      tuple(float(v) for v in m.effort), str(m.header.frame_id))

    def time_reference(self, msg) -> tuple[int, int, str]:
        try:
            return cdr.decode_time_reference(msg.data)
        except cdr.CdrError:
            self.slow += 1
            m = self.reader.decode(msg)
            return (int(m.header.stamp.sec) * cdr.NS + int(m.header.stamp.nanosec),
                    int(m.time_ref.sec) * cdr.NS + int(m.time_ref.nanosec), str(m.source))

    def float64(self, msg) -> float:
        try:
            return cdr.decode_float64(msg.data)
        except cdr.CdrError:
            self.slow += 1
            return float(self.reader.decode(msg).data)


def _order_of(names: tuple[str, ...], joint_names: tuple[str, ...]) -> list[int] | None:
    if not names:
        return list(range(len(joint_names)))
    try:
        return [names.index(n) for n in joint_names]
    except ValueError:
        return None


EXPECTED_TYPES = {
    "joint_states": "sensor_msgs/msg/JointState", "command": "sensor_msgs/msg/JointState",
    "echo": "sensor_msgs/msg/TimeReference", "control_delay": "std_msgs/msg/Float64",
    "episode_return": "std_msgs/msg/Float64", "effective_action": "sensor_msgs/msg/JointState",
}


def require_messages(reader: BagReader) -> None:
    """A bag without a single message is a one-line ``ValueError`` (saying if it is cut off)."""
    if reader.message_count == 0:
        raise ValueError(f"{reader.path}: the bag holds no messages"
                         + (" (it is cut off before the first one)" if reader.truncated else ""))


def _roles_by_topic(reader: BagReader, topics: RunTopics) -> dict[str, list[str]]:
    """Which roles (``EXPECTED_TYPES``) each recorded topic plays; a wrong type is a BagError."""
    available = reader.topics
    role_of: dict[str, list[str]] = {}
    for role, expected in EXPECTED_TYPES.items():
        name = getattr(topics, role)
        info = available.get(name)
        if info is None:
            continue
        if info.type and info.type != expected:
            raise BagError(f"{reader.path}: topic {name} is {info.type}, expected {expected} "
                           f"(choose another topic)")
        role_of.setdefault(name, []).append(role)
    return role_of


@dataclass
class _Gathered:
    """The raw messages of one pass: per role, per kept topic, and every topic's log/sequence."""

    raw: dict[str, list]
    extra: dict[str, list]
    topic_log: dict[str, np.ndarray]
    topic_seq: dict[str, np.ndarray]


def _gather(reader: BagReader, role_of: dict[str, list[str]], keep: set[str],
            every_topic: bool) -> _Gathered:
    """One pass over the bag (only the needed topics unless ``every_topic``)."""
    raw: dict[str, list] = {role: [] for role in EXPECTED_TYPES}
    extra: dict[str, list] = {t: [] for t in keep}
    if not every_topic:
        for msg in reader.messages(list(set(role_of) | keep)):
            for role in role_of.get(msg.topic, ()):
                raw[role].append(msg)
            if msg.topic in keep:
                extra[msg.topic].append(msg)
        return _Gathered(raw, extra, {}, {})
    logs: dict[str, list[int]] = {t: [] for t in reader.topics}
    seqs: dict[str, list[int]] = {t: [] for t in reader.topics}
    for msg in reader.messages():
        t = msg.topic
        if t not in logs:
            logs[t], seqs[t] = [], []
        logs[t].append(msg.log_time_ns)
        seqs[t].append(msg.sequence)
        roles = role_of.get(t)
        if roles:
            for role in roles:
                raw[role].append(msg)
        if t in keep:
            extra[t].append(msg)
    return _Gathered(raw, extra, {t: np.array(v, np.int64) for t, v in logs.items()},
                     {t: np.array(v, np.int64) for t, v in seqs.items()})


def _joint_rows(dec: _Decoder, msgs: list, joint_names: tuple[str, ...], want_state: bool):
    """JointState messages as arrays: log, stamp, x (2n: positions, velocities), effort (n),
    valid, zero-torque stop, for the n ``joint_names``.

    ``valid``: the state (``want_state``) or the effort was complete and named as
    ``joint_names``; ``stop``: the message was one of the learner's zero-torque stops.
    """
    n, n_joints = len(msgs), len(joint_names)
    stops = np.zeros(n, bool)
    log = np.empty(n, np.int64)
    stamp = np.empty(n, np.int64)
    x = np.full((n, 2 * n_joints), np.nan)
    eff = np.full((n, n_joints), np.nan)
    valid = np.zeros(n, bool)
    cache: dict[tuple, list[int] | None] = {}
    for i, m in enumerate(msgs):
        d = dec.joint_state(m)
        stops[i] = d.frame_id == ZERO_TORQUE_FRAME
        log[i] = m.log_time_ns
        stamp[i] = d.stamp_ns
        order = cache.get(d.name)
        if order is None and d.name not in cache:
            order = cache[d.name] = _order_of(d.name, joint_names)
        if order is None:
            continue
        k = len(d.name) if d.name else n_joints  # one entry per name (or per joint)
        if want_state and len(d.position) == k and len(d.velocity) == k:
            x[i, :n_joints] = [d.position[j] for j in order]
            x[i, n_joints:] = [d.velocity[j] for j in order]
            valid[i] = True
        if len(d.effort) == k:
            eff[i] = [d.effort[j] for j in order]
            if not want_state:
                valid[i] = True
    return log, stamp, x, eff, valid, stops


def _fill_commands(run: RunStreams, dec: _Decoder, msgs: list) -> None:
    """The learner's commands, its zero-torque safety stops kept apart.

    The stops (episode ends, watchdog, disarm, shutdown) answer no observation.
    """
    log, stamp, _x, effort, _v, stop = _joint_rows(dec, msgs, run.joint_names, False)
    run.stop_log, run.stop_stamp = log[stop], stamp[stop]
    run.cmd_log, run.cmd_stamp, run.cmd_effort = log[~stop], stamp[~stop], effort[~stop]


def _fill_echoes(run: RunStreams, dec: _Decoder, msgs: list) -> None:
    """The actuation echoes: log time, the command stamp they refer to, the effect instant."""
    n = len(msgs)
    run.echo_log = np.empty(n, np.int64)
    run.echo_ref = np.empty(n, np.int64)
    run.echo_effect = np.empty(n, np.int64)
    for i, m in enumerate(msgs):
        run.echo_effect[i], run.echo_ref[i], _src = dec.time_reference(m)
        run.echo_log[i] = m.log_time_ns


def read_run(reader: BagReader, topics: RunTopics | None = None,
             joint_names: Sequence[str] = ("joint1", "joint2"), *, every_topic: bool = False,
             keep: Iterable[str] = ()) -> RunStreams:
    """One pass over ``reader``: the run's streams as arrays (see :class:`RunStreams`).

    A topic with a type other than the stack's (e.g. ``/command`` as Float64MultiArray) is a
    one-line :class:`BagError`; a missing topic gives empty arrays (``present`` tells).
    ``every_topic`` also gathers log times and sequence numbers of all topics (same pass);
    messages of the ``keep`` topics are returned raw in ``extra``.
    """
    topics = (topics or RunTopics()).resolved(reader.topics)
    joint_names = tuple(joint_names)
    role_of = _roles_by_topic(reader, topics)
    got = _gather(reader, role_of, set(keep), every_topic)
    raw = got.raw
    dec = _Decoder(reader)
    run = RunStreams(topics, joint_names, present=frozenset(role_of), topic_log=got.topic_log,
                     topic_seq=got.topic_seq, extra=got.extra)
    run.js_log, run.js_stamp, run.js_x, run.js_effort, js_valid, _stop = _joint_rows(
        dec, raw["joint_states"], joint_names, True)
    run.js_valid = js_valid & np.all(np.isfinite(run.js_x), axis=1)
    _fill_commands(run, dec, raw["command"])
    run.eff_log, run.eff_stamp, _x, run.eff_value, _v, _stop = _joint_rows(
        dec, raw["effective_action"], joint_names, False)
    _fill_echoes(run, dec, raw["echo"])
    for role, log_attr, val_attr in (("control_delay", "delay_log", "delay_value"),
                                     ("episode_return", "return_log", "return_value")):
        msgs = raw[role]
        setattr(run, log_attr, np.fromiter((m.log_time_ns for m in msgs), np.int64, len(msgs)))
        setattr(run, val_attr, np.fromiter((dec.float64(m) for m in msgs), np.float64,
                                           len(msgs)))
    run.slow_decodes = dec.slow
    return run
