"""Crash-safe writer of ROS 2 bags: an MCAP file in rosbag2's layout, ROS-free.

Long because it is one writer class whose crash safety is a single invariant (the file on disk
is a valid MCAP after every commit) that ``write``, ``_commit``, the failure path and ``close`` all
keep; they are read together. Metadata and schema text are already ``bag.metadata`` and
``bag.schema``; the record format is the ``mcap`` package's.

Output is a bag folder ``<name>/`` holding ``<name>_0.mcap`` and, once closed,
``metadata.yaml`` (rosbag2 metadata version 9, as Jazzy writes it). The MCAP file follows the
``ros2`` profile exactly as ``rosbag2_storage_mcap`` does: schema encoding ``ros2msg`` with the
full ``.msg`` text of the type and its dependencies (:mod:`delay_rl_ros.bag.schema`), message
encoding ``cdr``, channel metadata ``offered_qos_profiles`` (YAML) and ``topic_type_hash``, and
a metadata record ``rosbag2`` whose ``serialized_metadata`` is the bag metadata. Log time is the
receive time, publish time the source timestamp; the bytes are stored as given (record the raw
CDR of a ``raw=True`` subscription).

Crash safety. Messages are gathered in one open chunk; the chunk is compressed, written and
committed when it has been open ``flush_period`` seconds (checked on every write and by
:meth:`BagWriter.maybe_flush`, which a node calls from a timer), holds ``max_cache_messages``
messages, or exceeds ``chunk_size`` bytes. Each commit also writes (``pwrite``, without moving the
append position) a valid MCAP trailer after the last chunk: a ``DataEnd`` and a ``Footer`` without
summary and the closing magic. The next chunk overwrites that trailer. So between commits the
file on disk is always a complete MCAP file without an index: a SIGKILL loses at most the open
chunk (≤ ``flush_period`` of data) and the rest reads with any MCAP reader, streaming or seeking,
including rosbags on the bare ``.mcap``. :meth:`BagWriter.close` writes the summary (schemas,
channels, statistics, chunk and metadata indexes) and ``metadata.yaml``.

Write failures (disk full, I/O error) raise :class:`BagWriteError` with one line; the file is cut
back to the last commit and its trailer rewritten there, so everything committed stays readable,
and ``metadata.yaml`` is written (best effort) with what the file holds.
"""

from __future__ import annotations

import datetime as _dt
import os
import struct
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from mcap import __version__ as _mcap_version
from mcap.writer import CompressionType, IndexType, Writer

from delay_rl_ros.bag import metadata as meta
from delay_rl_ros.bag.errors import BagError, BagWriteError
from delay_rl_ros.bag.schema import (
    DefinitionNotFoundError,
    message_definition,
    normalize_type_name,
    qos_profiles_yaml,
    type_description_hash,
)

MCAP_MAGIC = b"\x89MCAP0\r\n"
# DataEnd(crc=0) + Footer(no summary) + magic: a valid end of an MCAP file without index.
TRAILER = (struct.pack("<BQI", 0x0F, 4, 0) + struct.pack("<BQQQI", 0x02, 20, 0, 0, 0)
           + MCAP_MAGIC)
COMPRESSIONS = {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD}
LIBRARY = f"delay_rl_ros recorder (mcap-python {_mcap_version})"

# Indirection so tests can inject write faults (ENOSPC) without touching the real os module.
_os_write = os.write
_os_pwrite = os.pwrite


def default_bag_name(now: _dt.datetime | None = None) -> str:
    """rosbag2's default folder name: ``rosbag2_YYYY_MM_DD-HH_MM_SS`` (local time)."""
    return (now or _dt.datetime.now()).strftime("rosbag2_%Y_%m_%d-%H_%M_%S")


def default_output(base: str | Path = "bags") -> Path:
    """A fresh timestamped bag folder under ``base`` (suffix ``_1``, ``_2`` … if taken)."""
    base = Path(base)
    name = default_bag_name()
    path, n = base / name, 0
    while path.exists():
        n += 1
        path = base / f"{name}_{n}"
    return path


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc) or type(exc).__name__


class _CrashSafeFile:
    """Append-only unbuffered file whose committed state always ends in a valid trailer."""

    def __init__(self, path: Path, fsync: bool) -> None:
        self.path = path
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._fsync = fsync
        self.pos = 0
        self.good_pos = 0
        self.dirty = False

    # The file-object interface mcap.Writer uses.
    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            n = _os_write(self._fd, view)
            self.pos += n
            view = view[n:]
        self.dirty = True
        return len(data)

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        """No buffering here; durability points are :meth:`commit`."""

    def commit(self) -> None:
        """Make everything written so far a complete (index-less) MCAP file on disk."""
        _os_pwrite(self._fd, TRAILER, self.pos)
        if self._fsync:
            os.fsync(self._fd)
        self.good_pos = self.pos
        self.dirty = False

    def rollback(self) -> None:
        """After a failed write: cut back to the last commit and restore its trailer."""
        try:
            os.ftruncate(self._fd, self.good_pos)
            os.pwrite(self._fd, TRAILER, self.good_pos)
        except OSError:
            pass  # the tail may stay torn; the reader's scan and `bag repair` cope with that
        self.pos = self.good_pos
        self.dirty = False

    def finalize(self) -> None:
        """After the summary is written: drop stale trailer bytes, sync, close."""
        os.ftruncate(self._fd, self.pos)
        os.fsync(self._fd)
        self.good_pos = self.pos
        self.close()

    def close(self) -> None:
        if self._fd >= 0:
            try:
                os.close(self._fd)
            finally:
                self._fd = -1


@dataclass(slots=True)
class _Topic:
    """A topic of the bag: its channel, and how many of its messages are committed/pending."""

    name: str
    type: str
    channel_id: int
    qos: list[dict]
    type_hash: str
    serialization_format: str
    committed: int = 0
    pending: int = 0


class BagWriter:
    """Write one bag folder; see the module docstring for layout and crash-safety guarantees.

    ``folder`` must not exist or be empty. ``compression`` is ``'none'`` or ``'zstd'`` (per
    chunk). Use as a context manager or call :meth:`close`.
    """

    def __init__(self, folder: str | Path, *, compression: str = "zstd",
                 chunk_size: int = 1 << 20, flush_period: float = 0.5,
                 max_cache_messages: int = 10_000, fsync: bool = False,
                 ros_distro: str = meta.ROS_DISTRO, custom_data: dict[str, str] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if compression not in COMPRESSIONS:
            raise BagError(f"compression must be one of {', '.join(COMPRESSIONS)}, "
                           f"got {compression!r}")
        if not (flush_period > 0):
            raise BagError(f"flush_period must be > 0 s, got {flush_period!r}")
        if int(chunk_size) < 1 or int(max_cache_messages) < 1:
            raise BagError("chunk_size and max_cache_messages must be >= 1")
        self.folder = Path(folder)
        self.mcap_path = self.folder / f"{self.folder.name}_0.mcap"
        self.compression = compression
        self.flush_period = float(flush_period)
        self.max_cache_messages = int(max_cache_messages)
        self._ros_distro = ros_distro
        self._custom = custom_data
        self._clock = clock
        self._create_folder()
        try:
            self._file = _CrashSafeFile(self.mcap_path, fsync)
        except OSError as exc:
            raise BagWriteError(f"cannot create {self.mcap_path}: {_reason(exc)}") from None
        self._mcap = Writer(self._file, chunk_size=int(chunk_size),
                            compression=COMPRESSIONS[compression], index_types=IndexType.ALL)
        self._topics: dict[str, _Topic] = {}
        self._by_channel: dict[int, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._pending = 0
        self._pending_since: float | None = None
        self._pending_range: tuple[int, int] | None = None
        self._committed_range: tuple[int, int] | None = None
        self._failed: BagWriteError | None = None
        self._closed = False
        self._guard(self._start)

    # -- setup -----------------------------------------------------------------------------------
    def _create_folder(self) -> None:
        try:
            if self.folder.exists():
                if not self.folder.is_dir():
                    raise BagWriteError(f"cannot create bag folder {self.folder}: "
                                        f"a file of that name exists")
                if any(self.folder.iterdir()):
                    raise BagWriteError(f"cannot create bag folder {self.folder}: it exists "
                                        f"and is not empty")
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BagWriteError(f"cannot create bag folder {self.folder}: {_reason(exc)}") \
                from None

    def _start(self) -> None:
        self._mcap.start(profile="ros2", library=LIBRARY)
        self._file.commit()

    # -- topics ----------------------------------------------------------------------------------
    def add_topic(self, name: str, type_name: str, *, qos_profiles: Iterable[dict] = (),
                  type_hash: str | None = None, definition: tuple[str, str] | None = None,
                  serialization_format: str = "cdr") -> int:
        """Register ``name`` (channel) with its type (schema, once per type); its channel id.

        ``definition`` is ``(encoding, text)``; by default it is built from the installed
        interface files. A type that is not installed gets a schema with its name but no
        definition (readers then need the type from elsewhere), as rosbag2 does. ``type_hash``
        defaults to the installed RIHS01.
        """
        self._check_usable()
        type_name = normalize_type_name(type_name)
        if name in self._topics:
            topic = self._topics[name]
            if topic.type != type_name:
                raise BagError(f"{self.mcap_path}: topic {name} already recorded as "
                               f"{topic.type}, not {type_name}")
            return topic.channel_id
        if definition is None:
            try:
                definition = message_definition(type_name)
            except DefinitionNotFoundError:
                definition = ("", "")
        if type_hash is None:
            type_hash = type_description_hash(type_name)
        qos = [dict(p) for p in qos_profiles]
        metadata = {"offered_qos_profiles": qos_profiles_yaml(qos),
                    "topic_type_hash": type_hash or ""}

        def register() -> int:
            schema_id = self._schemas.get(type_name)
            if schema_id is None:
                encoding, text = definition  # ("", "") keeps the type name, without definition
                schema_id = self._mcap.register_schema(name=type_name, encoding=encoding,
                                                       data=text.encode("utf-8"))
                self._schemas[type_name] = schema_id
            return self._mcap.register_channel(topic=name, message_encoding=serialization_format,
                                               schema_id=schema_id, metadata=metadata)

        channel_id = self._guard(register)
        topic = _Topic(name, type_name, channel_id, qos, type_hash or "", serialization_format)
        self._topics[name] = topic
        self._by_channel[channel_id] = topic
        return channel_id

    def channel_id(self, topic: str) -> int | None:
        """Channel id of a registered topic (None if not registered)."""
        t = self._topics.get(topic)
        return t.channel_id if t else None

    # -- messages --------------------------------------------------------------------------------
    def write(self, channel_id: int, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None, sequence: int = 0) -> None:
        """Append one message (raw CDR ``data``) to the open chunk; may commit the chunk."""
        self._check_usable()
        topic = self._by_channel.get(channel_id)
        if topic is None:
            raise BagError(f"{self.mcap_path}: unknown channel id {channel_id}")
        if not isinstance(data, bytes):
            data = bytes(data)
        log_time_ns = int(log_time_ns)
        publish_time_ns = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        if not (0 <= log_time_ns < 2**64 and 0 <= publish_time_ns < 2**64):
            raise BagError(f"{self.mcap_path}: timestamps must be in [0, 2**64) ns")
        self._guard(self._mcap.add_message, channel_id, log_time_ns, data, publish_time_ns,
                    int(sequence) & 0xFFFFFFFF)
        topic.pending += 1
        self._pending += 1
        rng = self._pending_range
        self._pending_range = ((log_time_ns, log_time_ns) if rng is None else
                               (min(rng[0], log_time_ns), max(rng[1], log_time_ns)))
        if self._file.dirty:  # the chunk hit chunk_size and was written by mcap
            self._guard(self._commit)
            return
        now = self._clock()
        if self._pending_since is None:
            self._pending_since = now
        if self._pending >= self.max_cache_messages or now - self._pending_since >= \
                self.flush_period:
            self.flush()

    def maybe_flush(self, now: float | None = None) -> bool:
        """Commit the open chunk if it has been open ``flush_period`` s; True if it did."""
        if self._closed or self._failed or self._pending_since is None:
            return False
        now = self._clock() if now is None else now
        if now - self._pending_since >= self.flush_period:
            self.flush()
            return True
        return False

    def flush(self) -> None:
        """Compress, write and commit the open chunk now (no-op if it is empty)."""
        self._check_usable()
        if self._pending:
            self._guard(self._mcap.flush)
        if self._file.dirty:
            self._guard(self._commit)

    def _commit(self) -> None:
        self._file.commit()
        for topic in self._topics.values():
            topic.committed += topic.pending
            topic.pending = 0
        if self._pending_range is not None:
            c = self._committed_range
            p = self._pending_range
            self._committed_range = p if c is None else (min(c[0], p[0]), max(c[1], p[1]))
        self._pending = 0
        self._pending_since = None
        self._pending_range = None

    # -- state -----------------------------------------------------------------------------------
    @property
    def message_count(self) -> int:
        """Messages accepted so far (committed + in the open chunk)."""
        return sum(t.committed + t.pending for t in self._topics.values())

    @property
    def committed_count(self) -> int:
        """Messages on disk in a committed chunk (survive a crash)."""
        return sum(t.committed for t in self._topics.values())

    @property
    def failed(self) -> BagWriteError | None:
        """The write error that stopped this writer, if any."""
        return self._failed

    @property
    def closed(self) -> bool:
        return self._closed

    def topic_counts(self) -> dict[str, int]:
        """Accepted messages per topic."""
        return {n: t.committed + t.pending for n, t in self._topics.items()}

    def _check_usable(self) -> None:
        if self._failed is not None:
            raise self._failed
        if self._closed:
            raise BagError(f"{self.mcap_path}: bag is closed")

    def _guard(self, fn, *args):
        try:
            return fn(*args)
        except OSError as exc:
            self._file.rollback()
            self._drop_pending()
            self._failed = BagWriteError(
                f"cannot write {self.mcap_path}: {_reason(exc)}; the {self.committed_count} "
                f"messages committed before stay readable")
            raise self._failed from None

    def _drop_pending(self) -> None:
        for topic in self._topics.values():
            topic.pending = 0
        self._pending = 0
        self._pending_since = None
        self._pending_range = None

    # -- closing ---------------------------------------------------------------------------------
    def _metadata(self) -> dict:
        start, end = self._committed_range or (0, 0)
        count = self.committed_count
        files = [meta.FileSummary(self.mcap_path.name, start if count else 0,
                             (end - start) if count else 0, count)]
        topics = [meta.TopicSummary(t.name, t.type, t.committed, t.serialization_format, t.qos,
                               t.type_hash) for t in self._topics.values()]
        return meta.build_metadata(files, topics, ros_distro=self._ros_distro,
                              custom_data=self._custom)

    def close(self) -> Path:
        """Commit the open chunk, write the summary and ``metadata.yaml``; its path.

        Idempotent. After a write failure it only closes the file and writes metadata.yaml for
        what was committed (best effort), then re-raises the failure.
        """
        if self._closed:
            return self.folder / "metadata.yaml"
        self._closed = True
        if self._failed is None:
            try:
                if self._pending:
                    self._mcap.flush()
                if self._file.dirty:
                    self._commit()
                self._mcap.add_metadata("rosbag2",
                                        {"serialized_metadata": meta.dump_yaml(self._metadata())})
                self._mcap.finish()
                self._file.finalize()
            except OSError as exc:
                self._file.rollback()
                self._failed = BagWriteError(
                    f"cannot finish {self.mcap_path}: {_reason(exc)}; the "
                    f"{self.committed_count} messages committed before stay readable "
                    f"(`delay-rl bag repair` adds the index)")
        self._file.close()
        try:
            path = meta.write_metadata_file(self.folder, self._metadata())
        except OSError as exc:
            if self._failed is None:
                raise BagWriteError(f"cannot write {self.folder / 'metadata.yaml'}: "
                                    f"{_reason(exc)}") from None
            path = self.folder / "metadata.yaml"
        if self._failed is not None:
            raise self._failed
        return path

    def abort(self) -> None:
        """Close the file without summary or metadata.yaml (what a crash would leave)."""
        self._closed = True
        self._file.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
