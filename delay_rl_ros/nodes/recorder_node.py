"""recorder_node: record live topics into a crash-safe MCAP bag in rosbag2's layout.

What ``ros2 bag record`` does, in Python, for a stack where no rosbag2 exists: every topic
(default) or those in ``topics`` / matching ``topic_regex``, minus ``exclude_regex``; the graph is
polled every ``discovery_period`` s so topics that appear later are picked up. Each topic gets a
``raw=True`` subscription — the CDR bytes are stored exactly as received — whose QoS is adapted
to the publishers like rosbag2 does (reliable / transient_local only if every publisher offers
it), and the publishers' offered profiles and type hash go into the bag. Log time is the DDS
receive timestamp from the message info (the node clock at receipt under ``use_sim_time``),
publish time the source timestamp, sequence the publication sequence number.

The bag is written by :class:`delay_rl_ros.bag.BagWriter`: a chunk is committed at the latest
``flush_period`` s (≤ 1 s) after its first message, so a SIGKILL loses at most that much and the
file stays a valid MCAP (``delay-rl bag repair`` adds the index). SIGINT/SIGTERM close the bag
(summary + metadata.yaml) before exiting. A write failure (disk full) is logged as one line, the
bag is closed with what was committed and the node exits with code 1; an unwritable ``output``
is a parameter error (exit code 2).

Throughput: one executor callback drains up to ``max_take_per_callback`` queued messages of its
subscription (``take_message``), which is what lets Python keep up with tens of thousands of
messages per second. Malformed input (not bytes, shorter than a CDR header) is dropped, counted
and warned about (throttled); the node never dies on a message.

Diagnostics: one status ``"<node>: recorder"`` on ``/diagnostics`` every ``diagnostics_period``
s (steady clock) with the bag, the topics recorded, the messages written and committed and the
inputs dropped; WARN (``nodes.common.Diagnostics``) once an input was dropped. When all topics
are recorded, ``/diagnostics`` is one of them, the recorder's own status included.

Parameters: see ``config/recorder_node.yaml`` (``ros2 run delay_rl_ros recorder_node --help``).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile

from delay_rl_ros.bag import BagError, BagWriteError, BagWriter, TopicFilter, default_output
from delay_rl_ros.bag.schema import qos_profile_dict
from delay_rl_ros.nodes.common import (
    RelayNode,
    check_number,
    declare_parameters,
    qos_for_publishers,
    run_node,
)

#: A CDR payload starts with a 4-byte encapsulation header; anything shorter is not a message.
CDR_HEADER_BYTES = 4

# name → (default, description)
PARAMETERS: dict[str, tuple[Any, str]] = {
    "output": ("", "Bag folder to create (must not exist or be empty); empty = "
               "bags/rosbag2_YYYY_MM_DD-HH_MM_SS under the working directory."),
    "compression": ("zstd", "Chunk compression: 'none' or 'zstd'."),
    "flush_period": (0.5, "Seconds (0 < x <= 1) a received message may wait in memory before "
                     "its chunk is written and committed: the most a crash can lose."),
    "chunk_size": (1 << 20, "Bytes after which the open chunk is committed early."),
    "max_cache_messages": (10_000, "Messages after which the open chunk is committed early."),
    "topics": (Parameter.Type.STRING_ARRAY, "Topics to record (relative names resolve in the "
               "node's namespace); unset/empty together with an empty topic_regex = all."),
    "topic_regex": ("", "Also record topics this regex matches (re.search; anchor with ^$)."),
    "exclude_regex": ("", "Never record topics this regex matches (re.search)."),
    "include_hidden_topics": (False, "Also record hidden topics (a name token starting with "
                              "'_') when recording all / by regex."),
    "discovery_period": (0.5, "Seconds between looks at the graph for new topics."),
    "qos_depth": (10_000, "KEEP_LAST depth of each recording subscription: the backlog DDS "
                  "holds while the recorder is busy (0.5 s at 20 kHz)."),
    "max_take_per_callback": (2000, "Messages drained from one subscription per executor "
                              "callback (batching for throughput; bounds one topic's turn)."),
    "fsync": (False, "fsync the bag file at every commit (survives power loss; costs I/O)."),
    "diagnostics_period": (1.0, "Seconds between /diagnostics messages (0 disables)."),
}


def offered_profile(qos: QoSProfile) -> dict:
    """A publisher's offered QoS (from endpoint info) in rosbag2's metadata form."""
    return qos_profile_dict(
        qos.history.name, qos.depth, qos.reliability.name, qos.durability.name,
        qos.deadline.nanoseconds, qos.lifespan.nanoseconds, qos.liveliness.name,
        qos.liveliness_lease_duration.nanoseconds, qos.avoid_ros_namespace_conventions)


@dataclass(slots=True)
class _Recording:
    """A recorded topic: its message class, its bag channel, its subscription and count."""

    name: str
    type_name: str
    msg_type: type
    channel: int
    sub: Any = None
    count: int = 0


class RecorderNode(RelayNode):
    """Record topics of the ROS graph into an MCAP bag (rosbag2 layout), crash-safe."""

    def __init__(self, node_name: str = "recorder_node", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        p = declare_parameters(self, PARAMETERS)  # all read-only at run time
        if p["compression"] not in ("none", "zstd"):
            raise ValueError(f"parameter 'compression' must be 'none' or 'zstd', got "
                             f"{p['compression']!r}")
        if not 0.0 < p["flush_period"] <= 1.0:
            raise ValueError(f"parameter 'flush_period' must be in (0, 1] s, got "
                             f"{p['flush_period']!r}")
        for name in ("chunk_size", "max_cache_messages", "qos_depth", "max_take_per_callback"):
            if p[name] < 1:
                raise ValueError(f"parameter '{name}' must be >= 1, got {p[name]!r}")
        check_number("diagnostics_period", 0.0)(p["diagnostics_period"])
        topics = [self._resolve(t) for t in (p["topics"] or []) if t]
        self._filter = TopicFilter(topics, p["topic_regex"], p["exclude_regex"],
                                   p["include_hidden_topics"])
        self._depth = int(p["qos_depth"])
        self._max_take = int(p["max_take_per_callback"])
        self._use_sim_time = bool(self.get_parameter("use_sim_time").value)
        output = Path(p["output"]) if p["output"] else default_output()
        try:
            self._writer: BagWriter | None = BagWriter(
                output, compression=p["compression"], chunk_size=int(p["chunk_size"]),
                flush_period=float(p["flush_period"]),
                max_cache_messages=int(p["max_cache_messages"]), fsync=bool(p["fsync"]))
        except BagError as exc:
            raise ValueError(f"parameter 'output': {exc}") from None
        self.output = output
        self.fatal_exit_code = 1
        self._recordings: dict[str, _Recording] = {}
        self._ignored: set[str] = set()
        self._steady = self.steady_clock
        self._flush_timer = self.create_timer(float(p["flush_period"]) / 4.0, self._on_flush,
                                              clock=self._steady)
        self.start_diagnostics("recorder", p["diagnostics_period"])
        what = "all topics" if self._filter.records_all else "selected topics"
        self.get_logger().info(f"recording {what} to {output} ({p['compression']}, commit "
                               f"every {p['flush_period']} s)")
        self.start_discovery(p["discovery_period"])

    # -- parameters ------------------------------------------------------------------------------
    def _resolve(self, topic: str) -> str:
        try:
            return self.resolve_topic_name(topic)
        except Exception as exc:  # noqa: BLE001 - rclpy raises several name-validation types
            raise ValueError(f"parameter 'topics': invalid topic name '{topic}' "
                             f"({str(exc).splitlines()[0]})") from None

    # -- discovery -------------------------------------------------------------------------------
    def discover(self) -> None:
        if self._writer is None:
            return
        for name, types in self.get_topic_names_and_types():
            if name in self._recordings or name in self._ignored:
                continue
            if not self._filter(name):
                self._ignored.add(name)
                continue
            try:
                type_name, msg_type = self.message_type(name, types)
            except ValueError as exc:
                self.get_logger().warning(f"not recording {name}: {exc}")
                self._ignored.add(name)
                continue
            infos = self.publishers(name, others_only=False)  # its own /diagnostics too
            if not infos:
                continue  # only subscribers so far; look again next time
            self._start_recording(name, type_name, msg_type, infos)

    def _start_recording(self, name: str, type_name: str, msg_type: type, infos: list) -> None:
        type_hash = str(infos[0].topic_type_hash)
        try:
            channel = self._writer.add_topic(
                name, type_name, qos_profiles=[offered_profile(i.qos_profile) for i in infos],
                type_hash=type_hash if type_hash.startswith("RIHS01_") else None)
        except BagWriteError as exc:
            self._fatal(exc)
            return
        except BagError as exc:
            self.get_logger().warning(f"not recording {name}: {exc}")
            self._ignored.add(name)
            return
        rec = _Recording(name, type_name, msg_type, channel)
        qos = qos_for_publishers([i.qos_profile for i in infos], self._depth)
        rec.sub = self.create_subscription(msg_type, name, self._callback_for(rec), qos,
                                           raw=True)
        self._recordings[name] = rec
        self.get_logger().info(f"recording {name} [{type_name}] "
                               f"({qos.reliability.name.lower()}, "
                               f"{qos.durability.name.lower()})")

    # -- messages --------------------------------------------------------------------------------
    def _callback_for(self, rec: _Recording):
        def on_message(data, info) -> None:
            self._record(rec, data, info)
            sub = rec.sub
            if sub is None or self._writer is None:
                return  # recording stopped (write failure) inside _record
            handle = sub.handle
            taken = 1
            with handle:
                while taken < self._max_take and self._writer is not None:
                    item = handle.take_message(rec.msg_type, True)
                    if item is None:
                        break
                    self._record(rec, item[0], item[1])
                    taken += 1
        return on_message

    def _record(self, rec: _Recording, data, info) -> None:
        writer = self._writer
        if writer is None:
            return
        if not isinstance(data, bytes) or len(data) < CDR_HEADER_BYTES:
            self.drops.drop(f"{rec.name}: not a serialized message ({type(data).__name__}, "
                             f"{len(data) if isinstance(data, bytes) else '?'} bytes)")
            return
        info = info if isinstance(info, dict) else {}
        recv = self.get_clock().now().nanoseconds if self._use_sim_time else 0
        if not recv:  # not on sim time, or before its first /clock (ROS time 0 until then):
            # the receive time, on the system clock, where sim time starts (timing/sim_clock.py)
            recv = int(info.get("received_timestamp") or 0) or time.time_ns()
        pub = int(info.get("source_timestamp") or 0) or recv
        seq = int(info.get("publication_sequence_number") or 0)
        try:
            writer.write(rec.channel, data, recv, pub, seq)
        except BagWriteError as exc:
            self._fatal(exc)
            return
        except BagError as exc:
            self.drops.drop(f"{rec.name}: {exc}")
            return
        rec.count += 1

    def _on_flush(self) -> None:
        writer = self._writer
        if writer is None:
            return
        try:
            writer.maybe_flush()
        except BagWriteError as exc:
            self._fatal(exc)

    # -- diagnostics -----------------------------------------------------------------------------
    def diagnostic_status(self):
        """What was written and committed, what was dropped."""
        writer = self._writer
        values = {"output": str(self.output), "topics": len(self._recordings),
                  "written": sum(r.count for r in self._recordings.values()),
                  "committed": writer.committed_count if writer is not None else "",
                  "dropped_inputs": self.drops.total}
        return (values, {"inputs dropped": self.drops.total}, DiagnosticStatus.OK,
                "recording" if writer is not None else "closed")

    # -- ending ----------------------------------------------------------------------------------
    def _fatal(self, exc: BagError) -> None:
        """A write failure: stop recording, close what we have, make the process exit 1."""
        if self.fatal_error is not None:
            return
        self.fatal_error = str(exc)
        self.get_logger().error(f"recording stopped: {exc}")
        self._close_writer()
        self.context.try_shutdown()

    def _close_writer(self) -> None:
        writer, self._writer = self._writer, None
        if writer is None:
            return
        for rec in self._recordings.values():
            if rec.sub is not None:
                self.destroy_subscription(rec.sub)
                rec.sub = None
        try:
            writer.close()
        except BagError as exc:
            if self.fatal_error is None:
                self.fatal_error = str(exc)
                self.get_logger().error(f"closing the bag failed: {exc}")
        counts = {r.name: r.count for r in self._recordings.values()}
        self.get_logger().info(f"bag closed: {writer.committed_count} messages on "
                               f"{len(counts)} topics in {self.output}"
                               + (f" ({self.drops.total} inputs dropped)" if self.drops.total
                                  else ""))

    def close(self) -> None:
        """Finish the bag (summary + metadata.yaml); run_node calls this on shutdown."""
        self._close_writer()

    @property
    def recorded_counts(self) -> dict[str, int]:
        return {r.name: r.count for r in self._recordings.values()}


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run delay_rl_ros recorder_node``."""
    return run_node(RecorderNode, args, description=__doc__)


if __name__ == "__main__":
    sys.exit(main())
