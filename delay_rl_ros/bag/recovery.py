"""Crash recovery: read an MCAP file's data section record by record, as far as it is valid.

A recorder killed mid-write leaves a file without summary and footer, usually ending in a torn
record. :func:`scan_data_section` walks the records from the end of the header; the ``mcap``
package decodes each one (``bag.mcap_records``). Our policy on top of it:

* a record whose header or body runs past the end of the file is the **torn tail**: the scan
  ends there, everything before it counts (``truncated``, ``tail_error``, ``valid_end``);
* a record header that cannot be one (an undefined opcode, a length over ``MAX_RECORD``) or a
  non-chunk record that does not decode is **garbage**: the scan ends there too; garbage right
  after the header (no valid record at all) is an error, not an empty bag;
* a **chunk** that fails decompression or its CRC is skipped and reported
  (``skipped_chunks``); the scan goes on with the next record;
* Data End or Footer ends the scan normally.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from mcap.records import Channel, Message, Metadata, Schema

from delay_rl_ros.bag.errors import BagError
from delay_rl_ros.bag.mcap_records import (
    MAX_RECORD,
    RECORD_HEADER,
    VALID_OPCODES,
    ChunkRef,
    CorruptRecordError,
    decode_record,
    read_chunk,
)

OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x02, 0x03, 0x04, 0x05, 0x06
OP_METADATA, OP_DATA_END = 0x0C, 0x0F
_WITH_BODY = (OP_SCHEMA, OP_CHANNEL, OP_CHUNK, OP_MESSAGE, OP_METADATA)


@dataclass
class ScanResult:
    """What the scan found; the fields of ``McapFile`` it fills."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    chunks: list[ChunkRef] = field(default_factory=list)
    loose: list[tuple[int, int]] = field(default_factory=list)  # (log time, offset) outside chunks
    counts: dict[int, int] = field(default_factory=dict)        # channel id → messages
    start_ns: int | None = None
    end_ns: int | None = None
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    complete: bool = False      # ended with Data End/Footer and the closing magic
    truncated: bool = False     # ended at a torn or invalid record
    tail_error: str = ""
    valid_end: int = 0          # offset after the last valid record
    skipped_chunks: list[str] = field(default_factory=list)

    def note_time(self, t: int) -> None:
        self.start_ns = t if self.start_ns is None else min(self.start_ns, t)
        self.end_ns = t if self.end_ns is None else max(self.end_ns, t)


def scan_data_section(fh: BinaryIO, path: Path, data_start: int, size: int,
                      magic_at_end: bool) -> ScanResult:
    """Scan ``fh`` (``size`` bytes) from ``data_start``; see the module docstring.

    ``magic_at_end``: the file ends with the MCAP magic (a Data End then means complete).
    """
    out = ScanResult()
    pos, records, garbage = data_start, 0, False
    fh.seek(pos)
    while True:
        out.valid_end = pos
        header = fh.read(RECORD_HEADER.size)
        if len(header) < RECORD_HEADER.size:
            out.truncated = True
            out.tail_error = ("file ends without a footer" if not header else
                              f"torn record header at offset {pos}")
            break
        op, length = RECORD_HEADER.unpack(header)
        if op not in VALID_OPCODES or length > MAX_RECORD:
            out.truncated = garbage = True
            out.tail_error = f"invalid record at offset {pos} (opcode 0x{op:02x}, length {length})"
            break
        end = pos + RECORD_HEADER.size + length
        if end > size:
            out.truncated = True
            out.tail_error = (f"record at offset {pos} (opcode 0x{op:02x}) is cut off "
                              f"({size - pos - RECORD_HEADER.size} of {length} bytes present)")
            break
        if op in (OP_DATA_END, OP_FOOTER):
            out.complete = op == OP_FOOTER or (magic_at_end and size >= end + 37)
            break
        if op in _WITH_BODY:
            body = fh.read(length)
        else:
            fh.seek(end)
        try:
            if op in _WITH_BODY:
                _take(out, op, pos, length, body)
        except CorruptRecordError as exc:
            if op != OP_CHUNK:
                out.truncated = garbage = True
                out.tail_error = f"corrupt record at offset {pos} ({exc})"
                break
            out.skipped_chunks.append(f"{path}: skipped corrupt chunk at offset {pos} ({exc})")
        records += 1
        pos = end
    if garbage and records == 0:
        raise BagError(f"{path}: corrupt: no valid MCAP record after the header "
                       f"({out.tail_error})")
    return out


def _take(out: ScanResult, op: int, pos: int, length: int, body: bytes) -> None:
    """Add one decoded data-section record to ``out``."""
    if op == OP_SCHEMA:
        schema = decode_record(Schema, body)
        out.schemas[schema.id] = schema
    elif op == OP_CHANNEL:
        channel = decode_record(Channel, body)
        out.channels[channel.id] = channel
    elif op == OP_MESSAGE:
        message = decode_record(Message, body)
        out.loose.append((message.log_time, pos))
        out.counts[message.channel_id] = out.counts.get(message.channel_id, 0) + 1
        out.note_time(message.log_time)
    elif op == OP_CHUNK:
        chunk, inner = read_chunk(body)
        counts: dict[int, int] = {}
        for record in inner:
            if isinstance(record, Message):
                counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
            elif isinstance(record, Schema):
                out.schemas.setdefault(record.id, record)
            elif isinstance(record, Channel):
                out.channels.setdefault(record.id, record)
        for cid, n in counts.items():
            out.counts[cid] = out.counts.get(cid, 0) + n
        if counts:
            out.note_time(chunk.message_start_time)
            out.note_time(chunk.message_end_time)
        out.chunks.append(ChunkRef(pos, RECORD_HEADER.size + length, chunk.message_start_time,
                                   chunk.message_end_time, counts, chunk.compression))
    elif op == OP_METADATA:
        metadata = decode_record(Metadata, body)
        out.metadata[metadata.name] = metadata.metadata
