"""One MCAP storage file of a bag: header, summary (or the recovery scan), messages by chunk.

The ``mcap`` package decodes the records (``bag.mcap_records``); this module decides where to
read them from. A file whose footer points to a consistent summary is read through it (the
summary is parsed by ``mcap``'s ``StreamReader``); any other file — no footer, a bad summary CRC,
no statistics — is scanned (``bag.recovery``). Messages come out as lazily read, individually
time-sorted streams, one per chunk, which :class:`~delay_rl_ros.bag.reader.BagReader` merges.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterator
from io import BytesIO
from pathlib import Path

from mcap.records import (
    Channel,
    ChunkIndex,
    Footer,
    Header,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
)
from mcap.stream_reader import StreamReader

from delay_rl_ros.bag.errors import BagError
from delay_rl_ros.bag.mcap_records import (
    DECODE_ERRORS,
    MCAP_MAGIC,
    RECORD_HEADER,
    ChunkRef,
    CorruptRecordError,
    decode_record,
    read_chunk,
)
from delay_rl_ros.bag.recovery import scan_data_section

OP_HEADER, OP_FOOTER, OP_METADATA = 0x01, 0x02, 0x0C
FOOTER_RECORD = RECORD_HEADER.size + 20  # opcode, length, summary start/offset start, CRC

#: A merged stream item: (log time, stream order, index in the stream (-1: sentinel),
#: file index, channel id, publish time, sequence, data).
Item = tuple[int, int, int, int, int, int, int, bytes]


class McapFile:
    """One MCAP storage file: its schemas, channels, chunk list and counts.

    ``force_scan`` ignores the summary (what ``bag repair`` uses).
    """

    def __init__(self, path: Path, force_scan: bool = False) -> None:
        self.path = path
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.chunks: list[ChunkRef] = []
        self.loose: list[tuple[int, int]] = []  # (log_time, offset) of messages outside chunks
        self.counts: dict[int, int] = {}
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self.metadata: dict[str, dict[str, str]] = {}
        self.indexed = False       # a valid summary was used
        self.complete = False      # the file ends with a footer and magic
        self.truncated = False     # the scan ended at a torn or invalid record
        self.tail_error = ""
        self.valid_end = 0         # offset after the last valid data-section record
        self.warnings: list[str] = []
        self.skipped_chunks: list[str] = []  # corrupt chunks the scan left out
        self.profile = ""
        self.library = ""
        try:
            self._fh = open(path, "rb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise BagError(f"{path}: cannot open ({exc.strerror or exc})") from None
        try:
            self._open(force_scan)
        except BaseException:
            self.close()
            raise

    def _err(self, text: str) -> BagError:
        return BagError(f"{self.path}: {text}")

    def _read_at(self, offset: int, n: int) -> bytes:
        self._fh.seek(offset)
        return self._fh.read(n)

    def close(self) -> None:
        fh, self._fh = getattr(self, "_fh", None), None
        if fh is not None:
            fh.close()

    # -- opening ---------------------------------------------------------------------------------
    def _open(self, force_scan: bool) -> None:
        self._fh.seek(0, 2)
        self.size = size = self._fh.tell()
        if size == 0:
            raise self._err("empty file (0 bytes), not an MCAP bag")
        head = self._read_at(0, 8)
        if len(head) < 8 and MCAP_MAGIC.startswith(head):
            raise self._err(f"truncated inside the MCAP magic ({size} bytes)")
        if head != MCAP_MAGIC:
            if head.startswith(b"SQLite f"):
                raise self._err("not an MCAP file but a SQLite database (open a sqlite3 bag "
                                "by its .db3 file or its folder)")
            raise self._err(f"not an MCAP file (starts with {head!r})")
        record = self._read_at(8, RECORD_HEADER.size)
        if len(record) < RECORD_HEADER.size:
            raise self._err(f"truncated before the first record ({size} bytes)")
        op, length = RECORD_HEADER.unpack(record)
        if op != OP_HEADER:
            raise self._err(f"corrupt: first record has opcode 0x{op:02x}, not a Header")
        self.data_start = 8 + RECORD_HEADER.size + length
        if self.data_start > size:
            raise self._err(f"truncated inside the MCAP header ({size} bytes)")
        try:
            header = decode_record(Header, self._read_at(8 + RECORD_HEADER.size, length))
        except CorruptRecordError as exc:
            raise self._err(f"corrupt MCAP header ({exc})") from None
        self.profile, self.library = header.profile, header.library
        if self.profile not in ("ros2", ""):
            raise self._err(f"MCAP profile is '{self.profile}', not a ROS 2 bag (profile ros2)")
        if not force_scan and self._try_summary():
            return
        self._scan()

    def _scan(self) -> None:
        magic_at_end = self.size >= 8 and self._read_at(self.size - 8, 8) == MCAP_MAGIC
        found = scan_data_section(self._fh, self.path, self.data_start, self.size, magic_at_end)
        self.schemas, self.channels, self.chunks = found.schemas, found.channels, found.chunks
        self.loose, self.counts, self.metadata = found.loose, found.counts, found.metadata
        self.start_ns, self.end_ns = found.start_ns, found.end_ns
        self.complete, self.truncated = found.complete, found.truncated
        self.tail_error, self.valid_end = found.tail_error, found.valid_end
        self.skipped_chunks = found.skipped_chunks
        self.warnings.extend(found.skipped_chunks)

    def _try_summary(self) -> bool:
        """Use the summary section if the footer points to a consistent one."""
        size = self.size
        if size < self.data_start + FOOTER_RECORD + 8:
            return False
        tail = self._read_at(size - FOOTER_RECORD - 8, FOOTER_RECORD + 8)
        if tail[-8:] != MCAP_MAGIC:
            return False
        op, length = RECORD_HEADER.unpack_from(tail, 0)
        if op != OP_FOOTER or length != 20:
            return False
        footer = decode_record(Footer, tail[RECORD_HEADER.size:FOOTER_RECORD])
        summary_start, footer_pos = footer.summary_start, size - FOOTER_RECORD - 8
        self.complete = True
        if summary_start == 0 or not self.data_start <= summary_start <= footer_pos:
            return False
        summary = self._read_at(summary_start, footer_pos - summary_start)
        crc = zlib.crc32(tail[:RECORD_HEADER.size + 16], zlib.crc32(summary))
        if footer.summary_crc and crc != footer.summary_crc:
            self.warnings.append(f"{self.path}: summary CRC mismatch, scanned the data instead")
            return False
        schemas, channels, chunks, stats = {}, {}, [], None
        try:
            records = StreamReader(BytesIO(summary + tail), skip_magic=True,
                                   record_size_limit=len(summary) + len(tail)).records
            for record in records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, ChunkIndex):
                    if record.chunk_start_offset + record.chunk_length > summary_start:
                        raise CorruptRecordError("chunk index points past the data section")
                    chunks.append(ChunkRef(
                        record.chunk_start_offset, record.chunk_length,
                        record.message_start_time, record.message_end_time,
                        dict.fromkeys(record.message_index_offsets, 1) or None,
                        record.compression))
                elif isinstance(record, Statistics):
                    stats = record
                elif isinstance(record, MetadataIndex):
                    self._read_metadata(record, summary_start)
        except (CorruptRecordError, *DECODE_ERRORS) as exc:
            self.warnings.append(f"{self.path}: summary unusable ({exc}), scanned the data")
            self.metadata.clear()
            return False
        if stats is None or (stats.message_count and (not chunks or not channels)):
            self.metadata.clear()
            return False  # no statistics, messages outside chunks, no channels: scan instead
        self.schemas, self.channels = schemas, channels
        self.chunks = sorted(chunks, key=lambda c: c.offset)
        self.counts = {cid: n for cid, n in stats.channel_message_counts.items() if n}
        if stats.message_count:
            self.start_ns, self.end_ns = stats.message_start_time, stats.message_end_time
        self.indexed = True
        self.valid_end = summary_start
        return True

    def _read_metadata(self, index: MetadataIndex, summary_start: int) -> None:
        if index.offset + index.length > summary_start:
            return
        record = self._read_at(index.offset, index.length)
        if record[:1] != bytes([OP_METADATA]):
            return
        try:
            metadata = decode_record(Metadata, record[RECORD_HEADER.size:])
        except CorruptRecordError:
            self.warnings.append(f"{self.path}: unreadable metadata {index.name}")
            return
        self.metadata[metadata.name] = metadata.metadata

    # -- messages --------------------------------------------------------------------------------
    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    def _chunk_contents(self, chunk: ChunkRef) -> list:
        body = self._read_at(chunk.offset + RECORD_HEADER.size, chunk.length - RECORD_HEADER.size)
        if len(body) != chunk.length - RECORD_HEADER.size:
            raise self._err(f"chunk at offset {chunk.offset} is cut off")
        try:
            return read_chunk(body)[1]
        except CorruptRecordError as exc:
            raise self._err(f"chunk at offset {chunk.offset} is corrupt ({exc})") from None

    def _loose_message(self, offset: int) -> Message:
        _op, length = RECORD_HEADER.unpack(self._read_at(offset, RECORD_HEADER.size))
        try:
            return decode_record(Message, self._fh.read(length))
        except CorruptRecordError as exc:
            raise self._err(f"message at offset {offset} is corrupt ({exc})") from None

    def _chunk_messages(self, chunk: ChunkRef, order: int, fidx: int, cids: set[int],
                        start: int | None, stop: int | None) -> Iterator[Item]:
        """Sentinel at the chunk's start time, then its selected messages sorted by log time."""
        yield (chunk.start, order, -1, fidx, 0, 0, 0, b"")
        selected = [
            (m.log_time, order, i, fidx, m.channel_id, m.publish_time, m.sequence, m.data)
            for i, m in enumerate(self._chunk_contents(chunk))
            if isinstance(m, Message) and m.channel_id in cids
            and (start is None or m.log_time >= start) and (stop is None or m.log_time < stop)]
        selected.sort(key=lambda item: (item[0], item[2]))
        yield from selected

    def _loose_messages(self, order: int, fidx: int, cids: set[int], start: int | None,
                        stop: int | None) -> Iterator[Item]:
        for log_time, offset in sorted(self.loose):
            if (start is not None and log_time < start) or (stop is not None and log_time >= stop):
                continue
            m = self._loose_message(offset)
            if m.channel_id in cids:
                yield (m.log_time, order, offset, fidx, m.channel_id, m.publish_time, m.sequence,
                       m.data)

    def file_order(self) -> Iterator[tuple[int, int, int, int, bytes]]:
        """Every message as (channel_id, sequence, log_time, publish_time, data) in file order."""
        items = [(c.offset, c) for c in self.chunks] + [(off, None) for _t, off in self.loose]
        for offset, chunk in sorted(items, key=lambda x: x[0]):
            messages = ([self._loose_message(offset)] if chunk is None else
                        [m for m in self._chunk_contents(chunk) if isinstance(m, Message)])
            for m in messages:
                yield m.channel_id, m.sequence, m.log_time, m.publish_time, m.data

    def sources(self, fidx: int, cids: set[int], start: int | None, stop: int | None,
                order0: int) -> tuple[list[Iterator[Item]], int]:
        """Lazy, individually time-sorted message streams (one per chunk, plus loose ones)."""
        out = []
        order = order0
        for chunk in self.chunks:
            if chunk.counts is not None and not any(chunk.counts.get(c) for c in cids):
                continue
            if (stop is not None and chunk.start >= stop) or (start is not None and
                                                               chunk.end < start):
                continue
            out.append(self._chunk_messages(chunk, order, fidx, cids, start, stop))
            order += 1
        if self.loose:
            out.append(self._loose_messages(order, fidx, cids, start, stop))
            order += 1
        return out, order


__all__ = ["McapFile"]
