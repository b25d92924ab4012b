"""``bag repair``: give a crashed or cut MCAP bag its index back and (re)write metadata.yaml.

A recorder that is killed leaves an MCAP file without summary (no chunk index, no statistics),
perhaps with a torn last record, and no ``metadata.yaml``. :func:`repair_bag` scans each MCAP
file of the bag as far as it is valid (:class:`~delay_rl_ros.bag.reader.BagReader` with
``force_scan``), rewrites it with every valid message — same channels, schemas, timestamps,
sequence numbers and bytes, in file order — plus summary, indexes and the ``rosbag2`` metadata
record, and then writes the bag folder's ``metadata.yaml`` from what the repaired files contain.
Files that already have a valid summary and end cleanly are left alone. Chunks that fail their
CRC or decompression, messages of channels whose definition was lost and a torn or corrupt tail
are dropped and reported.

Repair never destroys the only copy: the original of every rewritten file (and a replaced
``metadata.yaml``) is kept beside it as ``<name>.orig`` (``.orig.1``, ... if that exists; the
bag reader ignores these names), and the repaired file takes the original's name atomically.
Before anything is written, what each file would keep and drop is worked out; when a file would
keep fewer messages than it drops (compared in messages where the damaged file's own statistics
say how many it held, else in bytes of message data), ``repair_bag`` refuses with one line
unless ``force``.
"""

from __future__ import annotations

import os
import re
import shutil
import struct
from dataclasses import dataclass, field
from pathlib import Path

from mcap import __version__ as _mcap_version
from mcap.writer import CompressionType, IndexType, Writer

from delay_rl_ros.bag.errors import BagError
from delay_rl_ros.bag.mcap_file import McapFile
from delay_rl_ros.bag.mcap_records import MCAP_MAGIC
from delay_rl_ros.bag.metadata import (
    METADATA_FILE,
    ROS_DISTRO,
    FileSummary,
    TopicSummary,
    build_metadata,
    dump_yaml,
    write_metadata_file,
)
from delay_rl_ros.bag.reader import BagReader
from delay_rl_ros.bag.schema import parse_qos_profiles

LIBRARY = f"delay_rl_ros bag repair (mcap-python {_mcap_version})"


@dataclass
class FileRepair:
    """What happened to one storage file."""

    path: Path
    action: str                 # "rewritten" or "already indexed"
    messages: int               # kept
    dropped_tail_bytes: int = 0
    skipped_chunks: list[str] = field(default_factory=list)
    reason: str = ""
    dropped_messages: int | None = 0    # None: not known (the damaged file held no count)
    dropped_bytes: int = 0      # corrupt chunks + torn/corrupt tail
    backup: Path | None = None  # the original, kept


@dataclass
class RepairReport:
    """Outcome of :func:`repair_bag`."""

    bag: Path
    files: list[FileRepair]
    metadata_path: Path | None
    message_count: int
    metadata_backup: Path | None = None

    @property
    def kept(self) -> int:
        """Messages in the repaired files (rewritten and untouched)."""
        return sum(f.messages for f in self.files)

    @property
    def dropped(self) -> int | None:
        """Messages dropped, if every rewritten file knows; None otherwise."""
        counts = [f.dropped_messages for f in self.files]
        return None if any(c is None for c in counts) else sum(counts)

    def lines(self) -> list[str]:
        """Human-readable summary, one line per fact."""
        out = []
        for f in self.files:
            if f.action == "rewritten":
                extra = f" ({f.reason})" if f.reason else ""
                dropped = ("an unknown number of" if f.dropped_messages is None
                           else str(f.dropped_messages))
                out.append(f"{f.path}: rewritten with summary and index, {f.messages} messages "
                           f"kept, {dropped} dropped ({f.dropped_bytes} bytes){extra}")
                if f.dropped_tail_bytes:
                    out.append(f"{f.path}: dropped {f.dropped_tail_bytes} bytes of torn tail")
                out.extend(f"warning: {w}" for w in f.skipped_chunks)
                if f.backup is not None:
                    out.append(f"{f.path}: original kept as {f.backup}")
            else:
                out.append(f"{f.path}: already indexed, {f.messages} messages, left unchanged")
        if self.metadata_path is not None:
            out.append(f"{self.metadata_path}: written ({self.message_count} messages)")
            if self.metadata_backup is not None:
                out.append(f"{self.metadata_path}: previous one kept as {self.metadata_backup}")
        else:
            out.append(f"{self.bag}: no bag folder around the file, metadata.yaml not written")
        return out


def _bag_folder_of(path: Path) -> Path | None:
    """The rosbag2 folder a storage file belongs to, if it looks like one."""
    parent = path.parent
    if (parent / METADATA_FILE).exists() or re.fullmatch(
            re.escape(parent.name) + r"_\d+", path.stem):
        return parent
    return None


_REC = struct.Struct("<BQ")
_OP_CHUNK, _OP_MESSAGE, _OP_FOOTER, _OP_STATISTICS = 0x06, 0x05, 0x02, 0x0B


def backup_path(path: Path) -> Path:
    """``<name>.orig``, or ``.orig.1``, ``.orig.2``, ... : a name that is not taken."""
    candidate = path.with_name(path.name + ".orig")
    n = 0
    while candidate.exists():
        n += 1
        candidate = path.with_name(f"{path.name}.orig.{n}")
    return candidate


def _keep_original(path: Path) -> Path:
    """A second name (hard link, else a copy) for ``path``'s current contents."""
    backup = backup_path(path)
    try:
        os.link(path, backup)
    except OSError:
        shutil.copy2(path, backup)
    return backup


def _stated_message_count(src: McapFile) -> int | None:
    """The message count the file's own Statistics record states, even when the summary
    is damaged elsewhere (read record by record as far as lengths are sane); None if none."""
    size = src.size
    if size < src.data_start + 37:
        return None
    tail = src._read_at(size - 37, 37)
    if tail[-8:] != MCAP_MAGIC or tail[0] != _OP_FOOTER:
        return None
    start = struct.unpack_from("<Q", tail, 9)[0]
    if not src.data_start <= start <= size - 37:
        return None
    summary = src._read_at(start, size - 37 - start)
    pos = 0
    while pos + 9 <= len(summary):
        op, length = _REC.unpack_from(summary, pos)
        if pos + 9 + length > len(summary):
            return None
        if op == _OP_STATISTICS and length >= 8:
            return struct.unpack_from("<Q", summary, pos + 9)[0]
        pos += 9 + length
    return None


@dataclass
class _Plan:
    kept: int            # messages of known channels in the valid records
    orphans: int         # messages whose channel record was lost
    kept_bytes: int      # chunk and message records kept
    dropped_bytes: int   # corrupt chunks + tail
    stated: int | None   # what the damaged file said it held

    @property
    def dropped_messages(self) -> int | None:
        if self.stated is not None:
            return max(self.stated - self.kept, self.orphans)
        return self.orphans if not self.dropped_bytes else None

    @property
    def loses_more_than_it_keeps(self) -> bool:
        dropped = self.dropped_messages
        if dropped is not None:
            return self.kept < dropped
        return self.kept == 0 or self.kept_bytes < self.dropped_bytes


def _plan(src: McapFile) -> _Plan:
    kept = sum(n for cid, n in src.counts.items() if cid in src.channels)
    orphans = src.message_count - kept
    valid = {c.offset for c in src.chunks}
    kept_bytes = dropped_bytes = 0
    pos = src.data_start
    while pos + 9 <= src.valid_end:  # record headers only: cheap
        op, length = _REC.unpack(src._read_at(pos, 9))
        if op == _OP_CHUNK:
            if pos in valid:
                kept_bytes += 9 + length
            else:
                dropped_bytes += 9 + length
        elif op == _OP_MESSAGE:
            kept_bytes += 9 + length
        pos += 9 + length
    if src.truncated:
        dropped_bytes += src.size - src.valid_end
    return _Plan(kept, orphans, kept_bytes, dropped_bytes, _stated_message_count(src))


def _rewrite(src: McapFile, plan: _Plan) -> FileRepair:
    tmp = src.path.with_name(src.path.name + ".repair-tmp")
    compressions = [c.compression for c in src.chunks]
    compression = (CompressionType.ZSTD if "zstd" in compressions or not compressions
                   else CompressionType.LZ4 if "lz4" in compressions else CompressionType.NONE)
    reason = src.tail_error if src.truncated else ("no summary" if not src.indexed else "")
    count = 0
    try:
        with open(tmp, "wb") as fh:
            w = Writer(fh, compression=compression, index_types=IndexType.ALL)
            w.start(profile=src.profile or "ros2", library=LIBRARY)
            schema_ids = {}
            for sid in sorted(src.schemas):
                s = src.schemas[sid]
                schema_ids[sid] = w.register_schema(s.name, s.encoding, s.data)
            channel_ids = {}
            for cid in sorted(src.channels):
                c = src.channels[cid]
                channel_ids[cid] = w.register_channel(c.topic, c.message_encoding,
                                                      schema_ids.get(c.schema_id, 0),
                                                      dict(c.metadata))
            times: list[int] = []
            for cid, seq, log_time, pub, data in src.file_order():
                new = channel_ids.get(cid)
                if new is None:
                    continue  # a message of an unknown channel cannot be read by anyone
                w.add_message(new, log_time, data, pub, seq)
                count += 1
                if not times:
                    times = [log_time, log_time]
                else:
                    times[0], times[1] = min(times[0], log_time), max(times[1], log_time)
            for name, values in src.metadata.items():
                if name != "rosbag2":
                    w.add_metadata(name, values)
            info = _file_metadata(src, times, count)
            w.add_metadata("rosbag2", {"serialized_metadata": dump_yaml(info)})
            w.finish()
            fh.flush()
            os.fsync(fh.fileno())
        backup = _keep_original(src.path)  # never the only copy: the original stays
        os.replace(tmp, src.path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise BagError(f"{src.path}: cannot write the repaired file "
                       f"({exc.strerror or exc})") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return FileRepair(src.path, "rewritten", count,
                      dropped_tail_bytes=(src.size - src.valid_end) if src.truncated else 0,
                      skipped_chunks=list(src.skipped_chunks), reason=reason,
                      dropped_messages=plan.dropped_messages, dropped_bytes=plan.dropped_bytes,
                      backup=backup)


def _file_metadata(src: McapFile, times: list[int],
                   count: int) -> dict:
    counts = dict(src.counts)
    topics = []
    for cid in sorted(src.channels):
        c = src.channels[cid]
        s = src.schemas.get(c.schema_id)
        topics.append(TopicSummary(c.topic, s.name if s else "", counts.get(cid, 0),
                                   c.message_encoding,
                                   parse_qos_profiles(c.metadata.get("offered_qos_profiles")),
                                   c.metadata.get("topic_type_hash", "")))
    start, end = (times or [0, 0])
    return build_metadata([FileSummary(src.path.name, start, end - start, count)], topics)


def folder_metadata(folder: Path, files: list[Path]) -> dict:
    """metadata.yaml contents for ``folder`` built from the (indexed) storage files."""
    file_summaries: list[FileSummary] = []
    topics: dict[str, TopicSummary] = {}
    distro = ROS_DISTRO
    for f in files:
        with BagReader(f) as r:
            start, end = r.start_time_ns, r.end_time_ns
            file_summaries.append(FileSummary(f.name, start or 0,
                                              (end - start) if start is not None else 0,
                                              r.message_count))
            for name, t in r.topics.items():
                prev = topics.get(name)
                if prev is None:
                    topics[name] = TopicSummary(name, t.type, t.message_count,
                                                t.serialization_format,
                                                list(t.offered_qos_profiles),
                                                t.type_description_hash)
                else:
                    prev.message_count += t.message_count
    return build_metadata(file_summaries, list(topics.values()), ros_distro=distro)


def repair_bag(path: str | Path, force: bool = False) -> RepairReport:
    """Repair the MCAP bag at ``path`` (folder or ``.mcap`` file); see the module docstring.

    Raises :class:`BagError` (one line, naming the file) for input that is not a readable MCAP
    bag: missing, empty, not MCAP, corrupt before the first record, sqlite3 storage; and,
    unless ``force``, when a file would keep fewer messages than it drops (nothing written).
    """
    path = Path(path)
    probe = BagReader(path)  # validates the input; cheap when the summary is there
    try:
        if probe.storage_identifier != "mcap":
            raise BagError(f"{path}: repair handles MCAP bags only (this one is "
                           f"{probe.storage_identifier})")
        files = list(probe.files)
        needs = [m.path for m in probe.mcap_files() if not m.indexed or m.truncated]
        clean = {m.path: m.message_count for m in probe.mcap_files() if m.path not in needs}
    finally:
        probe.close()
    scans: dict[Path, tuple[McapFile, _Plan]] = {}
    try:
        for f in needs:  # every file is judged before any is written
            scanned = McapFile(f, force_scan=True)
            scans[f] = (scanned, _plan(scanned))
        for f, (_scanned, plan) in scans.items():
            if plan.loses_more_than_it_keeps and not force:
                dropped = (f"{plan.dropped_messages} messages" if plan.dropped_messages
                           is not None else "an unknown number of messages")
                raise BagError(
                    f"{f}: repair would keep {plan.kept} messages ({plan.kept_bytes} bytes) and "
                    f"drop {dropped} ({plan.dropped_bytes} bytes); nothing written (--force "
                    "repairs anyway and keeps the original as .orig)")
        results: list[FileRepair] = []
        for f in files:
            if f not in scans:
                results.append(FileRepair(f, "already indexed", clean.get(f, 0)))
            else:
                results.append(_rewrite(*scans[f]))
    finally:
        for scanned, _ in scans.values():
            scanned.close()
    folder = path if path.is_dir() else _bag_folder_of(path)
    metadata_path = metadata_backup = None
    total = sum(r.messages for r in results)
    if folder is not None:
        storage = sorted(folder.glob("*.mcap"), key=lambda p: p.name) if path.is_file() \
            else files
        storage = [p for p in storage if not p.name.endswith(".repair-tmp")]
        info = folder_metadata(folder, storage)
        total = info["message_count"]
        old = folder / METADATA_FILE
        try:
            if old.is_file() and old.read_text(errors="replace") != dump_yaml(
                    {"rosbag2_bagfile_information": info}):
                metadata_backup = _keep_original(old)
            metadata_path = write_metadata_file(folder, info)
        except OSError as exc:
            raise BagError(f"{folder / METADATA_FILE}: cannot write "
                           f"({exc.strerror or exc})") from None
    return RepairReport(path, results, metadata_path, total, metadata_backup)
