"""Vectorized CDR (de)serialization of the two event message types.

rclpy's own deserialization makes one Python object per ``dvs_msgs/Event`` (about
0.1 M events/s), so the node subscribes with ``raw=True`` and parses the bytes here
with numpy; bags are read and written the same way. The layout is ROS 2's XCDR1
(little-endian, 4-byte encapsulation header, primitives aligned to their size relative
to the end of that header).

``dvs_msgs/msg/Event`` (x uint16, y uint16, ts {int32 sec, uint32 nanosec}, polarity
bool) has no fixed stride in CDR: the first event of the array starts 4-aligned and
takes 14 bytes, every later one starts at 2 mod 4 and takes 16 (2 bytes of padding
before ``ts``). So the array is the first event plus a structured numpy view of the
rest.
"""

from __future__ import annotations

from dataclasses import dataclass
import struct

import numpy as np

from ..errors import DecodeError

__all__ = [
    'PARSE_REASONS', 'Header', 'DvsEventArray', 'EventPacket', 'parse_dvs_event_array',
    'parse_event_packet',
    'serialize_dvs_event_array', 'serialize_event_packet', 'DVS_EVENT_ARRAY', 'EVENT_PACKET',
]

DVS_EVENT_ARRAY = 'dvs_msgs/msg/EventArray'
EVENT_PACKET = 'event_camera_msgs/msg/EventPacket'

_ENCAPSULATION_LE = b'\x00\x01\x00\x00'

# Why a message cannot be parsed, by status code (the native parser returns the codes).
PARSE_REASONS = ('', 'too short for CDR', 'not little-endian CDR', 'truncated',
                 'bad string length', 'string is not UTF-8',
                 'bytes after the last field (a message of another type?)')
_SHORT, _ENCAPSULATION, _TRUNCATED, _STRING, _UTF8, _TRAILING = range(1, 7)


def _error(what: str, text: str, status: int) -> DecodeError:
    return DecodeError(f'{what}: {text}', PARSE_REASONS[status])


_FIRST_EVENT = np.dtype({'names': ['x', 'y', 'sec', 'nsec', 'pol'],
                         'formats': ['<u2', '<u2', '<i4', '<u4', 'u1'],
                         'offsets': [0, 2, 4, 8, 12], 'itemsize': 14})
_LATER_EVENT = np.dtype({'names': ['x', 'y', 'sec', 'nsec', 'pol'],
                         'formats': ['<u2', '<u2', '<i4', '<u4', 'u1'],
                         'offsets': [0, 2, 6, 10, 14], 'itemsize': 16})


@dataclass(frozen=True)
class Header:
    """std_msgs/Header: stamp in integer nanoseconds, and frame id."""

    stamp_ns: int
    frame_id: str


@dataclass(frozen=True)
class DvsEventArray:
    """A parsed dvs_msgs/msg/EventArray.

    Attributes
    ----------
    header : Header
    height, width : int
    x, y : (N,) uint16 ndarray
    t_ns : (N,) int64 ndarray
        Event times, nanoseconds.
    polarity : (N,) bool ndarray
    """

    header: Header
    height: int
    width: int
    x: np.ndarray
    y: np.ndarray
    t_ns: np.ndarray
    polarity: np.ndarray


@dataclass(frozen=True)
class EventPacket:
    """A parsed event_camera_msgs/msg/EventPacket; ``events`` is its encoded payload (a view
    of the message's bytes from ``payload_offset``)."""

    header: Header
    height: int
    width: int
    seq: int
    time_base: int
    encoding: str
    is_bigendian: bool
    events: np.ndarray
    payload_offset: int = 0


class _Reader:
    """Cursor over a CDR buffer with alignment relative to the encapsulation header."""

    def __init__(self, data: bytes | memoryview, what: str) -> None:
        self.buf = memoryview(data).cast('B')
        self.what = what
        if len(self.buf) < 4:
            raise _error(what, f'{len(self.buf)} bytes is too short for CDR', _SHORT)
        if bytes(self.buf[:2]) != b'\x00\x01':
            kind = 'big-endian CDR' if bytes(self.buf[:2]) == b'\x00\x00' else \
                f'encapsulation {bytes(self.buf[:2]).hex()}'
            raise _error(what, f'unsupported {kind} (expected little-endian CDR)',
                         _ENCAPSULATION)
        self.pos = 4

    def _align(self, size: int) -> None:
        rel = self.pos - 4
        self.pos += (-rel) % size

    def _take(self, fmt: str, size: int):
        self._align(size)
        end = self.pos + size
        if end > len(self.buf):
            raise _error(self.what, f'truncated at byte {self.pos} of {len(self.buf)}',
                         _TRUNCATED)
        value = struct.unpack_from(fmt, self.buf, self.pos)[0]
        self.pos = end
        return value

    def u32(self) -> int:
        return self._take('<I', 4)

    def i32(self) -> int:
        return self._take('<i', 4)

    def u64(self) -> int:
        return self._take('<Q', 8)

    def boolean(self) -> bool:
        return bool(self._take('<B', 1))

    def string(self) -> str:
        n = self.u32()
        end = self.pos + n
        if n == 0 or end > len(self.buf):
            raise _error(self.what, f'bad string length {n} at byte {self.pos}', _STRING)
        raw = bytes(self.buf[self.pos:end - 1])
        self.pos = end
        try:
            return raw.decode('utf-8')
        except UnicodeDecodeError as err:
            raise _error(self.what, 'string is not UTF-8', _UTF8) from err

    def header(self) -> Header:
        sec = self.i32()
        nsec = self.u32()
        return Header(sec * 1_000_000_000 + nsec, self.string())


def _check_trailing(extra: int, what: str) -> None:
    """Bytes after the last field beyond CDR's padding mean the message is another type."""
    if extra > 3:
        raise _error(what, f'{extra} bytes after the last field; the message is not a {what} '
                     '(is the topic of another type?)', _TRAILING)


def parse_dvs_event_array(data: bytes | memoryview) -> DvsEventArray:
    """Parse the CDR bytes of a dvs_msgs/msg/EventArray without a Python object per event.

    Raises
    ------
    DecodeError
        Truncated or malformed bytes.
    """
    r = _Reader(data, DVS_EVENT_ARRAY)
    header = r.header()
    height = r.u32()
    width = r.u32()
    n = r.u32()
    start = r.pos  # 4-aligned relative to the payload
    # Byte span: the first event 14 (13 used), later ones 16 each (the last uses 15).
    need = 0 if n == 0 else (13 if n == 1 else 14 + 16 * (n - 2) + 15)
    if start + need > len(r.buf):
        raise _error(DVS_EVENT_ARRAY, f'{n} events need {need} bytes, '
                     f'{len(r.buf) - start} left (truncated)', _TRUNCATED)
    _check_trailing(len(r.buf) - (start + need), DVS_EVENT_ARRAY)
    x = np.empty(n, np.uint16)
    y = np.empty(n, np.uint16)
    t = np.empty(n, np.int64)
    pol = np.empty(n, bool)
    if n:
        raw = np.frombuffer(r.buf, np.uint8)
        first = np.frombuffer(raw[start:start + 13].tobytes() + b'\x00', _FIRST_EVENT, count=1)
        x[0] = first['x'][0]
        y[0] = first['y'][0]
        t[0] = int(first['sec'][0]) * 1_000_000_000 + int(first['nsec'][0])
        pol[0] = first['pol'][0] != 0
        rest_count = n - 1
        if rest_count:
            block = raw[start + 14:start + 14 + 16 * rest_count]
            if block.size < 16 * rest_count:  # the last event's trailing pad may be absent
                block = np.concatenate([block, np.zeros(16 * rest_count - block.size, np.uint8)])
            rest = np.frombuffer(block.data, _LATER_EVENT, count=rest_count)
            x[1:] = rest['x']
            y[1:] = rest['y']
            t[1:] = rest['sec'].astype(np.int64) * 1_000_000_000 + rest['nsec']
            pol[1:] = rest['pol'] != 0
    return DvsEventArray(header, int(height), int(width), x, y, t, pol)


def parse_event_packet(data: bytes | memoryview) -> EventPacket:
    """Parse the CDR bytes of an event_camera_msgs/msg/EventPacket (payload as a view).

    Raises
    ------
    DecodeError
        Truncated or malformed bytes.
    """
    r = _Reader(data, EVENT_PACKET)
    header = r.header()
    height = r.u32()
    width = r.u32()
    seq = r.u64()
    time_base = r.u64()
    encoding = r.string()
    is_bigendian = r.boolean()
    n = r.u32()
    if r.pos + n > len(r.buf):
        raise _error(EVENT_PACKET, f'payload of {n} bytes, {len(r.buf) - r.pos} left '
                     '(truncated)', _TRUNCATED)
    _check_trailing(len(r.buf) - (r.pos + n), EVENT_PACKET)
    events = np.frombuffer(r.buf, np.uint8, count=n, offset=r.pos)
    return EventPacket(header, int(height), int(width), int(seq), int(time_base), encoding,
                       is_bigendian, events, r.pos)


class _Writer:
    def __init__(self) -> None:
        self.parts: list[bytes] = [_ENCAPSULATION_LE]
        self.size = 0

    def _pad(self, size: int) -> None:
        pad = (-self.size) % size
        if pad:
            self.parts.append(b'\x00' * pad)
            self.size += pad

    def put(self, fmt: str, size: int, value) -> None:
        self._pad(size)
        self.parts.append(struct.pack(fmt, value))
        self.size += size

    def raw(self, data: bytes, align: int = 1) -> None:
        self._pad(align)
        self.parts.append(data)
        self.size += len(data)

    def string(self, text: str) -> None:
        data = text.encode('utf-8') + b'\x00'
        self.put('<I', 4, len(data))
        self.raw(data)

    def header(self, stamp_ns: int, frame_id: str) -> None:
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        self.put('<i', 4, sec)
        self.put('<I', 4, nsec)
        self.string(frame_id)

    def bytes(self) -> bytes:
        return b''.join(self.parts)


def serialize_dvs_event_array(stamp_ns: int, frame_id: str, width: int, height: int,
                              x: np.ndarray, y: np.ndarray, t_ns: np.ndarray,
                              polarity: np.ndarray) -> bytes:
    """CDR bytes of a dvs_msgs/msg/EventArray, built with numpy (no object per event)."""
    n = int(len(x))
    w = _Writer()
    w.header(stamp_ns, frame_id)
    w.put('<I', 4, int(height))
    w.put('<I', 4, int(width))
    w.put('<I', 4, n)
    if n:
        t_ns = np.asarray(t_ns, dtype=np.int64)
        sec, nsec = np.divmod(t_ns, 1_000_000_000)
        first = np.zeros(1, _FIRST_EVENT)
        first['x'], first['y'] = x[0], y[0]
        first['sec'], first['nsec'], first['pol'] = sec[0], nsec[0], bool(polarity[0])
        body = first.tobytes()
        if n > 1:
            rest = np.zeros(n - 1, _LATER_EVENT)
            rest['x'], rest['y'] = x[1:], y[1:]
            rest['sec'], rest['nsec'] = sec[1:], nsec[1:]
            rest['pol'] = np.asarray(polarity[1:], bool)
            body = body + rest.tobytes()[:-1]  # no trailing pad after the last element
        else:
            body = body[:-1]
        w.raw(body)
    return w.bytes()


def serialize_event_packet(stamp_ns: int, frame_id: str, width: int, height: int, seq: int,
                           time_base: int, encoding: str, payload: bytes | np.ndarray,
                           is_bigendian: bool = False) -> bytes:
    """CDR bytes of an event_camera_msgs/msg/EventPacket."""
    data = payload.tobytes() if isinstance(payload, np.ndarray) else bytes(payload)
    w = _Writer()
    w.header(stamp_ns, frame_id)
    w.put('<I', 4, int(height))
    w.put('<I', 4, int(width))
    w.put('<Q', 8, int(seq))
    w.put('<Q', 8, int(time_base))
    w.string(encoding)
    w.put('<B', 1, 1 if is_bigendian else 0)
    w.put('<I', 4, len(data))
    w.raw(data)
    return w.bytes()
