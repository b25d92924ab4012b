"""MCAP records through the ``mcap`` package, with one error for everything that does not decode.

The ``mcap`` package parses record bodies (``mcap.records``) and breaks chunks up
(``mcap.stream_reader.breakup_chunk``: decompression, CRC check, the records inside). What it
raises for damaged data varies (``EndOfFile``, ``struct.error``, ``CRCValidationError``,
zstd/lz4 errors, ``UnicodeDecodeError``): :func:`decode_record` and :func:`chunk_records` turn
all of them into :class:`CorruptRecordError`, which the callers turn into their policy (skip the
chunk, end the scan, scan instead of the summary).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from io import BytesIO

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.records import Chunk, Message, Schema
from mcap.stream_reader import breakup_chunk

MCAP_MAGIC = b"\x89MCAP0\r\n"
#: Opcode + length in front of every record.
RECORD_HEADER = struct.Struct("<BQ")
#: Opcodes the MCAP spec defines (0x01-0x0F) or reserves for user records (0x80-0xFF); any other
#: value where a record should start is garbage.
VALID_OPCODES = frozenset(range(0x01, 0x10)) | frozenset(range(0x80, 0x100))
#: Largest record accepted (a corrupt length must not allocate gigabytes).
MAX_RECORD = 1 << 31

#: What ``mcap`` raises for data that does not decode.
# OverflowError, MemoryError: a flipped length field asks for more bytes than exist (an
# index-sized read, a decompressed size of gigabytes): corrupt data, not a bug
DECODE_ERRORS = (McapError, ValueError, struct.error, RuntimeError, OverflowError, MemoryError,
                 zstandard.ZstdError)


class CorruptRecordError(Exception):
    """A record's contents do not decode (the message says why)."""


@dataclass
class ChunkRef:
    """Where a chunk is in its file and what it holds (no data)."""

    offset: int          # of the chunk record (opcode byte)
    length: int          # whole record incl. the 9-byte opcode + length
    start: int           # message start / end time [ns]
    end: int
    # Channel id → messages in the chunk (scan: counts; summary: 1 = present); None: unknown.
    counts: dict[int, int] | None = None
    compression: str = ""


def decode_record(record_type, body: bytes):
    """One record body → its ``mcap.records`` object (``Message`` needs the length too)."""
    stream = ReadDataStream(BytesIO(body))
    try:
        if record_type is Message:
            if len(body) < 22:
                raise CorruptRecordError("message record too short")
            return Message.read(stream, len(body))
        record = record_type.read(stream)
    except DECODE_ERRORS as exc:
        raise CorruptRecordError(_reason(exc)) from None
    if isinstance(record, Schema):
        schema_text(record)
    return record


def schema_text(schema: Schema) -> str:
    """The message definition of a schema record (UTF-8 text)."""
    try:
        return schema.data.decode("utf-8")
    except UnicodeDecodeError:
        raise CorruptRecordError(f"schema {schema.name} is not UTF-8 text") from None


def chunk_records(chunk: Chunk) -> list:
    """The records inside a chunk: decompressed, CRC-checked and parsed by ``mcap``."""
    try:
        records = breakup_chunk(chunk, validate_crc=True)
    except DECODE_ERRORS as exc:
        raise CorruptRecordError(_reason(exc)) from None
    for record in records:
        if isinstance(record, Schema):
            schema_text(record)
    return records


def read_chunk(body: bytes) -> tuple[Chunk, list]:
    """A chunk record's body → the chunk and the records inside it."""
    chunk = decode_record(Chunk, body)
    return chunk, chunk_records(chunk)


def _reason(exc: Exception) -> str:
    text = str(exc).splitlines()[0] if str(exc) else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
