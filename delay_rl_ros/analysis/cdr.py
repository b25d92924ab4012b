"""Fast CDR for the stack's message types (JointState, TimeReference, Float64), both directions.

Why a CDR path of our own: a one-hour bag of the 20 Hz stack holds ~360,000 JointState,
TimeReference and Float64 messages; rosbags' generic ``deserialize_cdr`` costs ~10–20 µs each
(several seconds), these fixed-layout decoders ~1–2 µs. They read little-endian plain CDR
(encapsulation ``00 01``, what every ROS 2 RMW writes) and raise :class:`CdrError` on anything
else (big-endian, XCDR2, a payload that does not parse); the run reader then falls back to the
bag's own ``decode`` (rosbags, the bag's definitions), so no message is ever misread silently.
The encoders write what a recording of DDS traffic holds — rclpy's serialization with zeroed
alignment padding, the whole payload padded to a multiple of 4 bytes as the RTPS wire carries
it — and are used to synthesise bags for tests and benchmarks.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

CDR_LE = b"\x00\x01"
_I32U32 = struct.Struct("<iI")
_U32 = struct.Struct("<I")
_F64 = struct.Struct("<d")
NS = 1_000_000_000


class CdrError(ValueError):
    """A payload is not the plain little-endian CDR of the expected type."""


# ------------------------------------------------------------------------------------------------
# decoding
# ------------------------------------------------------------------------------------------------
def _string(data: bytes, o: int) -> tuple[str, int]:
    o = (o + 3) & ~3
    (n,) = _U32.unpack_from(data, o)
    o += 4
    if n == 0 or o + n > len(data):
        raise CdrError("string runs past the end of the payload")
    return data[o:o + n - 1].decode("utf-8"), o + n


def _doubles(data: bytes, o: int) -> tuple[tuple[float, ...], int]:
    o = (o + 3) & ~3
    (n,) = _U32.unpack_from(data, o)
    o += 4
    if n == 0:
        return (), o
    o = (o + 7) & ~7
    end = o + 8 * n
    if end > len(data):
        raise CdrError("float64 sequence runs past the end of the payload")
    return struct.unpack_from(f"<{n}d", data, o), end


def _check(data: bytes, minimum: int) -> None:
    if len(data) < minimum or data[:2] != CDR_LE:
        raise CdrError("not little-endian plain CDR")


@dataclass(frozen=True, slots=True)
class JointStateData:
    """A decoded sensor_msgs/JointState (stamp as integer ns)."""

    stamp_ns: int
    name: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]
    frame_id: str = ""


def header_stamp_ns(data: bytes) -> int:
    """The ``header.stamp`` (ns) of any stamped message's CDR (little- or big-endian): the
    first field after the 4-byte encapsulation header. The one raw-stamp reader."""
    if len(data) < 12:
        raise CdrError("payload too short for a header stamp")
    sec, nsec = struct.unpack_from("<iI" if data[1] & 1 else ">iI", data, 4)
    return sec * NS + nsec


def decode_joint_state(data: bytes) -> JointStateData:
    """sensor_msgs/msg/JointState CDR → :class:`JointStateData`; CdrError if it does not parse."""
    _check(data, 4 + 12)
    try:
        sec, nsec = _I32U32.unpack_from(data, 4)
        body = data[4:]
        frame, o = _string(body, 8)
        o = (o + 3) & ~3
        (count,) = _U32.unpack_from(body, o)
        o += 4
        names = []
        for _ in range(count):
            s, o = _string(body, o)
            names.append(s)
        pos, o = _doubles(body, o)
        vel, o = _doubles(body, o)
        eff, o = _doubles(body, o)
    except (struct.error, UnicodeDecodeError) as exc:
        raise CdrError(f"JointState does not parse ({exc})") from None
    return JointStateData(sec * NS + nsec, tuple(names), pos, vel, eff, frame)


def decode_time_reference(data: bytes) -> tuple[int, int, str]:
    """sensor_msgs/msg/TimeReference CDR → (header stamp ns, time_ref ns, source)."""
    _check(data, 4 + 12)
    try:
        body = data[4:]
        sec, nsec = _I32U32.unpack_from(body, 0)
        _frame, o = _string(body, 8)
        o = (o + 3) & ~3
        rsec, rnsec = _I32U32.unpack_from(body, o)
        source, _ = _string(body, o + 8)
    except (struct.error, UnicodeDecodeError) as exc:
        raise CdrError(f"TimeReference does not parse ({exc})") from None
    return sec * NS + nsec, rsec * NS + rnsec, source


def decode_float64(data: bytes) -> float:
    """std_msgs/msg/Float64 CDR → float."""
    _check(data, 12)
    return _F64.unpack_from(data, 4)[0]


def decode_int64_array(data: bytes) -> np.ndarray:
    """std_msgs/msg/Int64MultiArray CDR → its ``data`` as int64 (the layout is skipped)."""
    _check(data, 16)
    body = memoryview(data)[4:]
    (dims,) = _U32.unpack_from(body, 0)
    o = 4
    for _ in range(dims):  # MultiArrayDimension: string label, uint32 size, uint32 stride
        (n,) = _U32.unpack_from(body, o)
        o = (o + 4 + n + 3) & ~3
        o += 8
        if o > len(body):
            raise CdrError("layout runs past the end of the payload")
    o += 4  # data_offset
    (n,) = _U32.unpack_from(body, o)
    o += 4
    if n == 0:
        return np.zeros(0, np.int64)
    o = (o + 7) & ~7
    if o + 8 * n > len(body):
        raise CdrError("int64 sequence runs past the end of the payload")
    return np.frombuffer(body, "<i8", n, o).astype(np.int64)


# ------------------------------------------------------------------------------------------------
# encoding (what rclpy writes, with zeroed padding)
# ------------------------------------------------------------------------------------------------
class _Out:
    __slots__ = ("b",)

    def __init__(self) -> None:
        self.b = bytearray()

    def align(self, n: int) -> None:
        self.b.extend(b"\x00" * (-len(self.b) % n))

    def u32(self, v: int) -> None:
        self.align(4)
        self.b.extend(_U32.pack(v))

    def stamp(self, ns: int) -> None:
        self.align(4)
        sec, nsec = divmod(int(ns), NS)
        self.b.extend(_I32U32.pack(sec, nsec))

    def string(self, s: str) -> None:
        raw = s.encode("utf-8") + b"\x00"
        self.u32(len(raw))
        self.b.extend(raw)

    def doubles(self, values: Sequence[float]) -> None:
        self.u32(len(values))
        if len(values):
            self.align(8)
            self.b.extend(struct.pack(f"<{len(values)}d", *values))


def encode_joint_state(stamp_ns: int, name: Sequence[str] = (), position: Sequence[float] = (),
                       velocity: Sequence[float] = (), effort: Sequence[float] = (),
                       frame_id: str = "") -> bytes:
    """A sensor_msgs/msg/JointState as CDR bytes."""
    out = _Out()
    out.stamp(stamp_ns)
    out.string(frame_id)
    out.u32(len(name))
    for n in name:
        out.string(n)
    out.doubles(position)
    out.doubles(velocity)
    out.doubles(effort)
    out.align(4)
    return b"\x00\x01\x00\x00" + bytes(out.b)


def encode_time_reference(stamp_ns: int, time_ref_ns: int, source: str = "",
                          frame_id: str = "") -> bytes:
    """A sensor_msgs/msg/TimeReference as CDR bytes."""
    out = _Out()
    out.stamp(stamp_ns)
    out.string(frame_id)
    out.stamp(time_ref_ns)
    out.string(source)
    out.align(4)
    return b"\x00\x01\x00\x00" + bytes(out.b)


def encode_int64_array(values: Sequence[int]) -> bytes:
    """A std_msgs/msg/Int64MultiArray (no layout dimensions) as CDR bytes."""
    out = _Out()
    out.u32(0)   # layout.dim
    out.u32(0)   # layout.data_offset
    out.u32(len(values))
    if len(values):
        out.align(8)
        out.b.extend(np.asarray(values, "<i8").tobytes())
    return b"\x00\x01\x00\x00" + bytes(out.b)


def encode_float64(value: float) -> bytes:
    """A std_msgs/msg/Float64 as CDR bytes."""
    return b"\x00\x01\x00\x00" + _F64.pack(float(value))


def encode_string(text: str) -> bytes:
    """A std_msgs/msg/String as CDR bytes (the robot description a viewer reads)."""
    out = _Out()
    out.string(text)
    out.align(4)
    return b"\x00\x01\x00\x00" + bytes(out.b)
