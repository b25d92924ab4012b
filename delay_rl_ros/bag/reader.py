"""The one place that opens bags: rosbag2 folders (MCAP or sqlite3), bare ``.mcap``/``.db3``.

Long because it is the one façade every caller uses — the three kinds of input, merging their
files in log-time order, the sqlite3 path and decoding — after the format and recovery code moved
out (``bag.mcap_records``, ``bag.mcap_file``, ``bag.recovery``).

:func:`open_bag` (or :class:`BagReader`) accepts

* a rosbag2 bag folder with ``metadata.yaml`` (``storage_identifier`` ``mcap`` or ``sqlite3``;
  split bags with several files are read as one),
* a bag folder without ``metadata.yaml`` (e.g. left by a crashed recorder): its ``*.mcap`` files
  (or ``*.db3``) are read in ``_0``, ``_1``, … order,
* a bare ``.mcap`` or ``.db3`` file,

written by this package's :class:`~delay_rl_ros.bag.writer.BagWriter`, by rosbag2 or by rosbags'
``Writer``. Per message it yields :class:`BagMessage` (topic, type name, log time = receive time,
publish time = source time, raw CDR bytes, sequence) in log-time order; :attr:`BagReader.topics`
gives names, types, counts, QoS and definitions.

MCAP records and chunks are decoded by the ``mcap`` package (``bag.mcap_records``); each storage
file is a :class:`~delay_rl_ros.bag.mcap_file.McapFile`: with a valid summary the index is used;
without one (a crashed or cut file) the data section is scanned (``bag.recovery``) and read **as
far as it is valid** — a torn last record ends the scan (:attr:`BagReader.truncated`), a chunk
that fails its CRC or decompression is skipped and reported in :attr:`BagReader.warnings`. This
module merges the files' messages in log-time order. sqlite3 storage is read with ``rosbags``
(it stores no publish time: publish time = log time there).

Deserialization (:meth:`BagReader.decode`) uses a ``rosbags`` typestore built from the bag's
**own** message definitions (the schemas). Chosen over ``rclpy.serialization`` because it needs no
ROS installation and no installed type, reads exactly what was recorded even if the installed
definitions changed since, and keeps this package ROS-free; a node that wants rclpy message
objects calls ``rclpy.serialization.deserialize_message(msg.data, cls)`` on the raw bytes.

Every failure to open or read is a :class:`BagError` (a ``ValueError``) whose message is one line
naming the file: missing, empty, not MCAP, torn before the first record, corrupt, unsupported.
"""

from __future__ import annotations

import heapq
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.records import Channel, Schema

from delay_rl_ros.bag.errors import BagError
from delay_rl_ros.bag.mcap_file import McapFile
from delay_rl_ros.bag.mcap_records import MAX_RECORD, MCAP_MAGIC, schema_text
from delay_rl_ros.bag.metadata import METADATA_FILE, load_metadata_file
from delay_rl_ros.bag.schema import parse_qos_profiles

__all__ = ["BagError", "BagMessage", "BagReader", "TopicInfo", "open_bag"]

# Names from before the MCAP parsing moved to bag/mcap_file.py and bag/mcap_records.py.
_McapFile = McapFile
__all__ += ["MAX_RECORD", "MCAP_MAGIC"]


@dataclass(frozen=True, slots=True)
class BagMessage:
    """One recorded message: raw CDR bytes with its topic, type and both timestamps (ns)."""

    topic: str
    type: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    sequence: int = 0


@dataclass(frozen=True)
class TopicInfo:
    """A recorded topic: type, count, serialization, offered QoS, type hash and definition."""

    name: str
    type: str
    message_count: int
    serialization_format: str = "cdr"
    offered_qos_profiles: list[dict] = field(default_factory=list)
    type_description_hash: str = ""
    definition_encoding: str = ""
    definition: str = ""


# ------------------------------------------------------------------------------------------------
# The reader
# ------------------------------------------------------------------------------------------------
def _split_index(path: Path) -> tuple[int, str]:
    m = re.search(r"_(\d+)$", path.stem)
    return (int(m[1]) if m else 0, path.name)


class BagReader:
    """An opened bag (folder or single file); see the module docstring.

    ``force_scan=True`` ignores MCAP summaries and scans the data (what ``bag repair`` uses).
    """

    def __init__(self, path: str | Path, *, force_scan: bool = False) -> None:
        self.path = Path(path)
        self.warnings: list[str] = []
        self.metadata: dict | None = None       # inner metadata.yaml mapping, if one was read
        self.storage_identifier = "mcap"
        self.files: list[Path] = []
        self._mcaps: list[McapFile] = []
        self._rosbags = None                     # rosbags.rosbag2.Reader for sqlite3 storage
        self._typestore = None
        self._open(force_scan)

    # -- opening ---------------------------------------------------------------------------------
    def _open(self, force_scan: bool) -> None:
        p = self.path
        if not p.exists():
            raise BagError(f"{p}: no such bag (file or folder does not exist)")
        if p.is_dir():
            files, storage = self._folder_files(p)
        else:
            files = [p]
            storage = "sqlite3" if p.suffix == ".db3" else "mcap"
        self.files, self.storage_identifier = files, storage
        if storage == "sqlite3":
            self._open_rosbags(p)
            return
        try:
            for f in files:
                self._mcaps.append(McapFile(f, force_scan=force_scan))
        except BaseException:
            self.close()
            raise
        for m in self._mcaps:
            self.warnings.extend(m.warnings)
            if m.truncated:
                self.warnings.append(f"{m.path}: no summary; read up to offset {m.valid_end} "
                                     f"({m.tail_error})")

    def _folder_files(self, folder: Path) -> tuple[list[Path], str]:
        meta = folder / METADATA_FILE
        if meta.is_file():
            try:
                info = load_metadata_file(meta)
            except ValueError as exc:
                self.warnings.append(f"{exc}; ignored it and looked for storage files")
            else:
                self.metadata = info
                storage = str(info.get("storage_identifier") or "")
                names = [Path(str(x)).name for x in info.get("relative_file_paths") or []]
                if storage not in ("mcap", "sqlite3"):
                    raise BagError(f"{meta}: storage '{storage}' is not supported "
                                   f"(mcap or sqlite3)")
                files = [folder / n for n in names]
                missing = [str(f) for f in files if not f.is_file()]
                if missing and storage == "mcap":
                    present = sorted(folder.glob("*.mcap"), key=_split_index)
                    if present:
                        self.warnings.append(f"{meta}: lists missing files {missing}; read the "
                                             f".mcap files present instead")
                        return present, storage
                if missing:
                    raise BagError(f"{meta}: storage file {missing[0]} is missing")
                if files:
                    return files, storage
        mcaps = sorted(folder.glob("*.mcap"), key=_split_index)
        if mcaps:
            return mcaps, "mcap"
        db3s = sorted(folder.glob("*.db3"), key=_split_index)
        if db3s:
            if not meta.is_file():
                raise BagError(f"{folder}: sqlite3 bag without {METADATA_FILE} (open the .db3 "
                               f"file itself)")
            return db3s, "sqlite3"
        raise BagError(f"{folder}: no bag here (no {METADATA_FILE}, .mcap or .db3 file)")

    def _open_rosbags(self, path: Path) -> None:
        try:
            from rosbags.rosbag2 import Reader
        except ImportError:  # pragma: no cover - rosbags is a dependency
            raise BagError(f"{path}: sqlite3 bags need the 'rosbags' package") from None
        try:
            reader = Reader(path)
            reader.open()
        except Exception as exc:  # noqa: BLE001 - rosbags raises several error types
            text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise BagError(f"{path}: cannot read sqlite3 bag ({text})") from None
        self._rosbags = reader

    # -- summary ---------------------------------------------------------------------------------
    @property
    def indexed(self) -> bool:
        """Every MCAP file has a valid summary (sqlite3 bags always count as indexed)."""
        return self._rosbags is not None or all(m.indexed for m in self._mcaps)

    @property
    def truncated(self) -> bool:
        """Some MCAP file ended in a torn or invalid record (read as far as valid)."""
        return any(m.truncated for m in self._mcaps)

    @property
    def corrupt_chunks(self) -> list[str]:
        """One line per chunk that failed its CRC/decompression and was left out (scan mode)."""
        return [c for m in self._mcaps for c in m.skipped_chunks]

    @property
    def ros_distro(self) -> str:
        if self.metadata and self.metadata.get("ros_distro"):
            return str(self.metadata["ros_distro"])
        if self._rosbags is not None:
            return str(self._rosbags.ros_distro or "")
        return ""

    def _connections(self) -> list[tuple[int, Channel, Schema | None, McapFile]]:
        out = []
        for i, m in enumerate(self._mcaps):
            for c in m.channels.values():
                out.append((i, c, m.schemas.get(c.schema_id), m))
        return out

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Recorded topics by name (sorted), with type and message count."""
        if self._rosbags is not None:
            return self._rosbags_topics()
        acc: dict[str, dict[str, Any]] = {}
        for _i, c, s, m in self._connections():
            entry = acc.setdefault(c.topic, {
                "type": s.name if s else "", "count": 0, "fmt": c.message_encoding,
                "qos": parse_qos_profiles(c.metadata.get("offered_qos_profiles")),
                "hash": c.metadata.get("topic_type_hash", ""), "enc": s.encoding if s else "",
                "def": schema_text(s) if s else ""})
            entry["count"] += m.counts.get(c.id, 0)
        return {name: TopicInfo(name, e["type"], e["count"], e["fmt"], e["qos"], e["hash"],
                                e["enc"], e["def"]) for name, e in sorted(acc.items())}

    def _rosbags_topics(self) -> dict[str, TopicInfo]:
        out: dict[str, TopicInfo] = {}
        for conn in self._rosbags.connections:
            prev = out.get(conn.topic)
            fmt = getattr(conn.msgdef.format, "name", "")
            enc = {"MSG": "ros2msg", "IDL": "ros2idl"}.get(fmt, "")
            qos = [_rosbags_qos(q) for q in getattr(conn.ext, "offered_qos_profiles", [])]
            count = conn.msgcount + (prev.message_count if prev else 0)
            out[conn.topic] = TopicInfo(conn.topic, conn.msgtype, count,
                                        getattr(conn.ext, "serialization_format", "cdr"), qos,
                                        conn.digest or "", enc, conn.msgdef.data if enc else "")
        return dict(sorted(out.items()))

    @property
    def message_count(self) -> int:
        if self._rosbags is not None:
            return int(self._rosbags.message_count)
        return sum(m.message_count for m in self._mcaps)

    @property
    def start_time_ns(self) -> int | None:
        """Earliest log time (None for an empty bag)."""
        if self._rosbags is not None:
            return int(self._rosbags.start_time) if self._rosbags.message_count else None
        times = [m.start_ns for m in self._mcaps if m.start_ns is not None and m.message_count]
        return min(times) if times else None

    @property
    def end_time_ns(self) -> int | None:
        """Latest log time (None for an empty bag)."""
        if self._rosbags is not None:
            return int(self._rosbags.end_time) - 1 if self._rosbags.message_count else None
        times = [m.end_ns for m in self._mcaps if m.end_ns is not None and m.message_count]
        return max(times) if times else None

    @property
    def duration_ns(self) -> int:
        s, e = self.start_time_ns, self.end_time_ns
        return 0 if s is None or e is None else e - s

    @property
    def size_bytes(self) -> int:
        return sum(f.stat().st_size for f in self.files if f.is_file())

    # -- messages --------------------------------------------------------------------------------
    def messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 stop_ns: int | None = None) -> Iterator[BagMessage]:
        """Messages in log-time order (ties: file order); filter by topics and [start, stop)."""
        wanted = None if topics is None else set(topics)
        if self._rosbags is not None:
            yield from self._rosbags_messages(wanted, start_ns, stop_ns)
            return
        streams = []
        names: dict[tuple[int, int], tuple[str, str]] = {}
        order = 0
        for i, m in enumerate(self._mcaps):
            cids = set()
            for c in m.channels.values():
                if wanted is None or c.topic in wanted:
                    cids.add(c.id)
                    s = m.schemas.get(c.schema_id)
                    names[(i, c.id)] = (c.topic, s.name if s else "")
            if not cids:
                continue
            srcs, next_order = m.sources(i, cids, start_ns, stop_ns, order)
            streams.extend(srcs)
            order = next_order
        for log_time, _order, off, i, cid, pub, seq, data in heapq.merge(
                *streams, key=lambda x: (x[0], x[1], x[2])):
            if off < 0:
                continue  # chunk sentinel
            topic, typ = names[(i, cid)]
            yield BagMessage(topic, typ, log_time, pub, data, seq)

    def _rosbags_messages(self, wanted, start, stop) -> Iterator[BagMessage]:
        conns = [c for c in self._rosbags.connections if wanted is None or c.topic in wanted]
        if not conns:
            return
        try:
            for conn, ts, data in self._rosbags.messages(connections=conns, start=start,
                                                         stop=stop):
                yield BagMessage(conn.topic, conn.msgtype, ts, ts, bytes(data))
        except Exception as exc:  # noqa: BLE001 - rosbags raises several error types
            text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise BagError(f"{self.path}: cannot read messages ({text})") from None

    # -- deserialization -------------------------------------------------------------------------
    @property
    def typestore(self):
        """rosbags typestore with the bag's own definitions (Jazzy defaults fill gaps)."""
        if self._typestore is None:
            self._typestore = self._build_typestore()
        return self._typestore

    def _build_typestore(self):
        from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

        store = get_typestore(Stores.EMPTY)
        types: dict = {}
        missing = []
        for info in self.topics.values():
            try:
                if info.definition_encoding == "ros2msg" and info.definition:
                    types.update(get_types_from_msg(info.definition, info.type))
                elif info.definition_encoding == "ros2idl" and info.definition:
                    sep = "=" * 80 + "\n"
                    for part in info.definition.split(sep):
                        if part.startswith("IDL: "):
                            types.update(get_types_from_idl(part.split("\n", 1)[1]))
                else:
                    missing.append(info.type)
            except Exception as exc:  # noqa: BLE001 - rosbags parser errors
                raise BagError(f"{self.path}: message definition of {info.type} does not "
                               f"parse ({str(exc).splitlines()[0] if str(exc) else exc})") \
                    from None
        if missing:  # no definition in the bag: fall back to the Jazzy standard types
            for name, fd in get_typestore(Stores.ROS2_JAZZY).fielddefs.items():
                types.setdefault(name, fd)
        try:
            store.register(types)
        except Exception as exc:  # noqa: BLE001 - conflicting definitions
            raise BagError(f"{self.path}: inconsistent message definitions ({exc})") from None
        return store

    def decode(self, msg: BagMessage) -> Any:
        """Deserialize ``msg`` with the bag's own definitions (a rosbags message object)."""
        try:
            return self.typestore.deserialize_cdr(msg.data, msg.type)
        except BagError:
            raise
        except Exception as exc:  # noqa: BLE001 - rosbags SerdeError / KeyError
            text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise BagError(f"{self.path}: cannot decode a {msg.type} on {msg.topic} at "
                           f"{msg.log_time_ns} ns ({text})") from None

    # -- lifecycle -------------------------------------------------------------------------------
    def mcap_files(self) -> list[McapFile]:
        """The opened MCAP storage files (internal structures, for repair)."""
        return list(self._mcaps)

    def close(self) -> None:
        for m in self._mcaps:
            m.close()
        if self._rosbags is not None:
            try:
                self._rosbags.close()
            except Exception:  # noqa: BLE001, S110 - closing twice is harmless
                pass
            self._rosbags = None

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _rosbags_qos(q) -> dict:
    from delay_rl_ros.bag.schema import qos_profile_dict

    def ns(t) -> int:
        return int(t.sec) * 1_000_000_000 + int(t.nsec)

    return qos_profile_dict(q.history.name, q.depth, q.reliability.name, q.durability.name,
                            ns(q.deadline), ns(q.lifespan), q.liveliness.name,
                            ns(q.liveliness_lease_duration), q.avoid_ros_namespace_conventions)


def open_bag(path: str | Path, *, force_scan: bool = False) -> BagReader:
    """Open a bag folder or file for reading (see :class:`BagReader`)."""
    return BagReader(path, force_scan=force_scan)
