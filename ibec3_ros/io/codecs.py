"""Vectorized decoders (and encoders) of event_camera_msgs payload encodings.

Bit layouts follow the public headers of ros-event-camera/event_camera_codecs
(``libcaer_cmp_types.h``, ``libcaer_decoder.h``, ``evt3_types.h``, ``mono_decoder.h``);
the implementation is numpy only. State that the reference decoders carry from one
word to the next (current address, vector base, time high bits) is forward-filled over
word indices with ``np.maximum.accumulate``; vector words are expanded bit by bit.

- ``libcaer_cmp`` (libcaer_driver's default): 16-bit words, code in the top 4 bits:
  TIME_HIGH (t << 12), TIME_LOW, ADDR_X, ADDR_Y (emits an event, polarity bit 11),
  VECT_BASE_Y, VECT_8 (8 events at y = base .. base+7, base += 8 after). Time in us
  from the packet's ``time_base`` (ns); time state restarts with every packet, x and
  the vector base carry over.
- ``libcaer``: 8-byte libcaer polarity events {uint32 data, int32 timestamp us}; x bits
  17-31, y bits 2-16, polarity bit 1; timestamps roll over at 2^31 us within a packet.
- ``evt3`` (Prophesee): 16-bit words: ADDR_Y, ADDR_X (emits), VECT_BASE_X, VECT_12,
  VECT_8, TIME_LOW, TIME_HIGH (24-bit rollover detection), EXT_TRIGGER, OTHERS,
  CONTINUED. Sensor time in us; ``time_base`` is undefined. All state carries across
  packets; nothing is emitted before a TIME_HIGH then a TIME_LOW in one packet.
- ``mono``: 64-bit words: dt (ns) bits 0-31, x bits 32-47, y bits 48-62, polarity bit
  63; t = time_base + dt.

Where the reference decoders have undefined or overflowing behaviour on malformed
input, these are defined and bounded: the vector base saturates at 65535 instead of
wrapping at 16 bits; libcaer timestamps are read as signed; a ``time_base`` that would
put an event time beyond int64 nanoseconds is a :class:`~ibec3_ros.errors.DecodeError`.
Words with codes a decoder does not know are counted in ``unknown_words``, not fatal.
Events outside ``width`` x ``height`` are dropped and counted in ``outside``, as the
reference decoders drop them.

Decoders are stateful objects (one per stream) because libcaer_cmp and evt3 carry state
from packet to packet. The only exception they raise is DecodeError.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..errors import ArgumentError, DecodeError

__all__ = ['DecodedEvents', 'DecodedBatch', 'make_decoder', 'ENCODINGS', 'COORDINATE_LIMITS',
           'INT64_MAX',
           'PAYLOAD_REASONS', 'EVT3_ROLLOVER_LIMIT',
           'encode_libcaer_cmp', 'encode_libcaer', 'encode_evt3', 'encode_mono',
           'LibcaerCmpDecoder', 'LibcaerDecoder', 'Evt3Decoder', 'MonoDecoder']

INT64_MAX = (1 << 63) - 1

# One past the largest (x, y) each encoding can express.
COORDINATE_LIMITS: dict[str, tuple[int, int]] = {
    'libcaer_cmp': (2048, 2048), 'libcaer': (32768, 32768), 'evt3': (2048, 2048),
    'mono': (65536, 32768)}

_BASE_LIMIT = 0xFFFF   # the vector base saturates here (the reference wraps at 16 bits)
# Most 24-bit rollovers of evt3's time that keep (rollovers << 24 | 0xFFFFFF) us an int64
# in nanoseconds.
EVT3_ROLLOVER_LIMIT = (INT64_MAX // 1000) >> 24


@dataclass(frozen=True)
class DecodedEvents:
    """Events of one payload, or of consecutive payloads of one stream.

    Attributes
    ----------
    x, y : (N,) uint16 ndarray
    t_ns : (N,) int64 ndarray
        Event time in nanoseconds (ROS time for libcaer*, mono; sensor time for evt3).
    polarity : (N,) bool ndarray
    trigger_t_ns : (M,) int64 ndarray
        Times of external trigger events.
    trigger_edge : (M,) uint8 ndarray
        Edge of each trigger event (as encoded).
    outside : int
        Events dropped because they lie outside the requested width x height.
    packet_counts : (P,) int64 ndarray or None
        Events of each payload, in order (from :meth:`decode_packets`).
    """

    x: np.ndarray
    y: np.ndarray
    t_ns: np.ndarray
    polarity: np.ndarray
    trigger_t_ns: np.ndarray
    trigger_edge: np.ndarray
    outside: int = 0
    packet_counts: np.ndarray | None = None

    @classmethod
    def empty(cls) -> 'DecodedEvents':
        z = np.zeros(0)
        return cls(z.astype(np.uint16), z.astype(np.uint16), z.astype(np.int64), z.astype(bool),
                   z.astype(np.int64), z.astype(np.uint8))

    def __len__(self) -> int:
        return int(self.x.shape[0])


@dataclass(frozen=True)
class DecodedBatch:
    """Events of consecutive payloads as :class:`~ibec3_ros.core.events.EventBatch` holds
    them: ``t`` float64 seconds after ``t0_ns`` (the first event's time), ``p`` +1/-1
    int8, all inside the requested width x height.

    The compiled decoders write this directly, so nothing passes over the events again.
    ``on`` counts ON events; ``t_min_ns`` and ``t_max_ns`` bound the times (0 events:
    int64's max and min).
    """

    x: np.ndarray
    y: np.ndarray
    t: np.ndarray
    p: np.ndarray
    t0_ns: int
    on: int
    t_min_ns: int
    t_max_ns: int
    outside: int
    packet_counts: np.ndarray
    trigger_t_ns: np.ndarray
    trigger_edge: np.ndarray

    @classmethod
    def from_events(cls, ev: DecodedEvents) -> 'DecodedBatch':
        """The same conversion the compiled decoders do, in numpy."""
        t0 = int(ev.t_ns[0]) if len(ev) else 0
        t = (ev.t_ns - np.int64(t0)).astype(np.float64) * 1e-9
        p = ev.polarity.view(np.int8) * np.int8(2) - np.int8(1)
        empty = not len(ev)
        return cls(ev.x, ev.y, t, p, t0, int(np.count_nonzero(ev.polarity)),
                   INT64_MAX if empty else int(ev.t_ns.min()),
                   -INT64_MAX - 1 if empty else int(ev.t_ns.max()), ev.outside,
                   ev.packet_counts, ev.trigger_t_ns, ev.trigger_edge)

    def __len__(self) -> int:
        return int(self.x.shape[0])


def _no_triggers() -> tuple[np.ndarray, np.ndarray]:
    return np.zeros(0, np.int64), np.zeros(0, np.uint8)


def _records(payload: np.ndarray, dtype, what: str) -> np.ndarray:
    """The payload as an array of fixed-size records (a view where possible)."""
    dtype = np.dtype(dtype)
    if payload.size % dtype.itemsize:
        raise DecodeError(f'{what} payload of {payload.size} bytes is not whole '
                          f'{dtype.itemsize}-byte words')
    return np.frombuffer(payload if payload.flags.c_contiguous else payload.tobytes(), dtype)


def _split16(payload: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
    """16-bit words split into their 4-bit code (top) and 12-bit content (libcaer_cmp, evt3)."""
    w = _records(payload, '<u2', what)
    return w >> 12, w & np.uint16(0x0FFF)


def _last_index(mask: np.ndarray, index: np.ndarray) -> np.ndarray:
    """For every word, the index of the last True of ``mask`` at or before it, or -1."""
    return np.maximum.accumulate(np.where(mask, index, -1))


def _keep_inside(x, y, width, height):
    """Mask of events inside width x height, and how many are outside."""
    keep = (x < width) & (y < height)
    return keep, int(keep.size - np.count_nonzero(keep))


@dataclass
class _WordState:
    """Registers of a 16-bit word stream, carried from word to word and packet to packet.

    ``address`` is the coordinate an address word sets (x in libcaer_cmp, y in evt3);
    ``base`` and ``polarity`` belong to the vector words (y, resp. x, of vector events).
    """

    address: int = 0
    base: int = 0
    polarity: int = 0


@dataclass(frozen=True)
class _WordCodes:
    """Codes of a 16-bit word stream: address, single event, vector base, vectors."""

    address: int
    event: int
    base: int
    vectors: tuple[tuple[int, int], ...]   # (code, number of valid bits)


def _expand_words(code: np.ndarray, rest: np.ndarray, codes: _WordCodes, state: _WordState
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Events of a word stream in word and bit order; ``state`` is advanced past it.

    Returns
    -------
    word : (N,) int64 ndarray
        Index of the word each event came from.
    address, varying : (N,) int64 ndarray
        The address register's coordinate and the word's own (single events: bits 0-10;
        vector events: vector base + bit number).
    polarity : (N,) int64 ndarray
    """
    n = code.shape[0]
    index = np.arange(n, dtype=np.int64)
    steps = np.zeros(n, np.int64)
    for vector_code, bits in codes.vectors:
        steps[code == vector_code] = bits
    single = code == codes.event
    has_vectors = bool(steps.any())
    pos = np.flatnonzero(single | (steps > 0)) if has_vectors else np.flatnonzero(single)
    last_address = _last_index(code == codes.address, index)
    last_base = _last_index(code == codes.base, index)
    cum = np.cumsum(steps) - steps         # vector bits before each word
    out = (np.zeros(0, np.int64),) * 4
    if pos.size:
        la = last_address[pos]
        address = np.where(la >= 0, rest[la] & 0x7FF, state.address).astype(np.int64)
        r = rest[pos].astype(np.int64)
        if not has_vectors:
            out = (pos.astype(np.int64), address, r & 0x7FF, (r >> 11) & 1)
        else:
            lb = last_base[pos]
            from_base = (rest[lb] & 0x7FF).astype(np.int64) + cum[pos] - cum[lb]
            base = np.minimum(np.where(lb >= 0, from_base, state.base + cum[pos]), _BASE_LIMIT)
            vector_polarity = np.where(lb >= 0, (rest[lb] >> 11) & 1, state.polarity)
            is_single = single[pos]
            valid = np.where(is_single, 1, r & ((np.int64(1) << steps[pos]) - 1))
            rows, bit = np.nonzero((valid[:, None] >> np.arange(12, dtype=np.int64)) & 1)
            one = is_single[rows]
            varying = np.where(one, r[rows] & 0x7FF, base[rows] + bit)
            polarity = np.where(one, (r[rows] >> 11) & 1, vector_polarity[rows])
            out = (pos[rows].astype(np.int64), address[rows], varying, polarity)
    if n:
        if last_address[-1] >= 0:
            state.address = int(rest[last_address[-1]] & 0x7FF)
        total = int(cum[-1] + steps[-1])
        b = int(last_base[-1])
        if b >= 0:
            state.base = min(int(rest[b] & 0x7FF) + total - int(cum[b]), _BASE_LIMIT)
            state.polarity = int((rest[b] >> 11) & 1)
        else:
            state.base = min(state.base + total, _BASE_LIMIT)
    return out


class _Codec:
    """What every payload decoder offers.

    Subclasses define the numpy decoding of one payload (:meth:`_numpy_one`) and, for
    the compiled kernels, how their state maps to the kernel's int64 state array.
    ``native`` picks the kernels (None: when :func:`~ibec3_ros.io.native.available`).
    """

    encoding = ''
    word_bytes = 1
    max_offset_ns = 0   # the largest event time after time_base, ns
    _state_names: tuple[str, ...] = ()

    def __init__(self, native: bool | None = None) -> None:
        from .native import native as _kernels
        self.unknown_words = 0
        kernels = _kernels()
        if native and kernels is None:
            raise DecodeError('the compiled decoders are not available here')
        self._native = kernels if native is None or native else None

    @property
    def is_native(self) -> bool:
        return self._native is not None

    # ------------------------------------------------------------------ validity

    def problems(self, length: np.ndarray, time_base: np.ndarray) -> np.ndarray:
        """Per payload: 0 if it can be decoded, else the index of its reason in
        :data:`PAYLOAD_REASONS` (not whole words, time base beyond int64 nanoseconds)."""
        length = np.asarray(length, np.int64)
        base = np.asarray(time_base, np.uint64)
        out = np.zeros(length.shape, np.int8)
        out[~self._time_base_ok(length, base)] = 2
        out[length % self.word_bytes != 0] = 1
        return out

    def _time_base_ok(self, length: np.ndarray, time_base: np.ndarray) -> np.ndarray:
        return time_base <= np.uint64(INT64_MAX - self.max_offset_ns)

    def check(self, payload: np.ndarray, time_base: int) -> None:
        """Raise DecodeError if one payload cannot be decoded (length, time base)."""
        base = int(time_base) if 0 <= int(time_base) < 1 << 64 else (1 << 64) - 1
        problem = int(self.problems(np.array([payload.size]), np.array([base], np.uint64))[0])
        if problem:
            raise DecodeError(f'{self.encoding} payload of {payload.size} bytes with time_base '
                              f'{int(time_base)}: {PAYLOAD_REASONS[problem]}',
                              f'{self.encoding}: {PAYLOAD_REASONS[problem]}')

    # ------------------------------------------------------------------ decoding

    def decode(self, payload: np.ndarray, *, time_base: int, width: int, height: int
               ) -> DecodedEvents:
        """Decode one payload (state carried over from the previous one)."""
        out = self.decode_packets([payload], [time_base], width=width, height=height)
        return DecodedEvents(out.x, out.y, out.t_ns, out.polarity, out.trigger_t_ns,
                             out.trigger_edge, out.outside)

    def decode_packets(self, payloads: Sequence[np.ndarray], time_bases: Sequence[int], *,
                       width: int, height: int) -> DecodedEvents:
        """Decode consecutive payloads of this stream; ``packet_counts`` says whose is what.

        Raises DecodeError (before decoding anything) if any payload fails :meth:`check`.
        """
        for payload, base in zip(payloads, time_bases):
            self.check(payload, base)
        if self._native is not None:
            n = len(payloads)
            return self.decode_run(list(payloads), np.arange(n, dtype=np.int64),
                                   np.zeros(n, np.int64),
                                   np.array([p.size for p in payloads], np.int64),
                                   np.array([int(b) for b in time_bases], np.uint64),
                                   width=width, height=height)
        return self._numpy_packets(list(payloads), [int(b) for b in time_bases], width, height)

    def decode_run(self, messages: Sequence, index: np.ndarray, offset: np.ndarray,
                   length: np.ndarray, time_base: np.ndarray, *, width: int, height: int,
                   batch: bool = False) -> 'DecodedEvents | DecodedBatch':
        """Decode payloads that lie inside messages (message ``index[k]``, from
        ``offset[k]``, ``length[k]`` bytes) without copying them out first.

        The payloads must have passed :meth:`problems`. With ``batch``, the events come
        as an :class:`~ibec3_ros.core.events.EventBatch` holds them (:class:`DecodedBatch`).
        """
        if self._native is None:
            payloads = [np.frombuffer(messages[i], np.uint8, count=n, offset=o)
                        for i, o, n in zip(index.tolist(), offset.tolist(), length.tolist())]
            out = self._numpy_packets(payloads, time_base.tolist(), width, height)
            return DecodedBatch.from_events(out) if batch else out
        state = np.array([self._get_state(name) for name in self._state_names] or [0],
                         np.int64)
        kernel = getattr(self._native, 'decode_' + self.encoding)
        try:
            result = kernel(messages, np.ascontiguousarray(index, np.int64),
                            np.ascontiguousarray(offset, np.int64),
                            np.ascontiguousarray(length, np.int64),
                            np.ascontiguousarray(time_base, np.uint64), state, int(width),
                            int(height), bool(batch))
        except OverflowError as err:
            raise DecodeError(str(err), str(err)) from None
        finally:
            for name, value in zip(self._state_names, state.tolist()):
                self._set_state(name, value)
        x, y, t, p, trig_t, trig_edge, counts, n, n_trig, outside, unknown = result[:11]
        self.unknown_words += unknown
        if batch:
            t0, on, t_min, t_max = result[11:]
            return DecodedBatch(x[:n], y[:n], t[:n], p[:n], t0, on, t_min, t_max, outside,
                                counts, trig_t[:n_trig], trig_edge[:n_trig])
        return DecodedEvents(x[:n], y[:n], t[:n], p[:n], trig_t[:n_trig], trig_edge[:n_trig],
                             outside, counts)

    def _numpy_packets(self, payloads: list[np.ndarray], time_bases: list[int], width: int,
                       height: int) -> DecodedEvents:
        return _join([self._numpy_one(p, b, width, height) for p, b in zip(payloads, time_bases)])

    def _numpy_one(self, payload: np.ndarray, time_base: int, width: int, height: int
                   ) -> DecodedEvents:
        raise NotImplementedError

    def _get_state(self, name: str) -> int:
        return int(getattr(self, name))

    def _set_state(self, name: str, value: int) -> None:
        setattr(self, name, int(value))


PAYLOAD_REASONS = ('', 'payload is not whole words', 'time_base puts event times beyond int64 '
                   'nanoseconds')


def _join(parts: list[DecodedEvents]) -> DecodedEvents:
    """Concatenate the events of consecutive payloads, with their packet counts."""
    if not parts:
        return _empty_with_counts(0)
    counts = np.concatenate([p.packet_counts if p.packet_counts is not None
                             else np.array([len(p)], np.int64) for p in parts])
    if len(parts) == 1:
        p = parts[0]
        return DecodedEvents(p.x, p.y, p.t_ns, p.polarity, p.trigger_t_ns, p.trigger_edge,
                             p.outside, counts)
    cat = np.concatenate

    def joined(name):
        return cat([getattr(p, name) for p in parts])
    return DecodedEvents(joined('x'), joined('y'), joined('t_ns'), joined('polarity'),
                         joined('trigger_t_ns'), joined('trigger_edge'),
                         sum(p.outside for p in parts), counts)


def _empty_with_counts(packets: int) -> DecodedEvents:
    e = DecodedEvents.empty()
    return DecodedEvents(e.x, e.y, e.t_ns, e.polarity, e.trigger_t_ns, e.trigger_edge, 0,
                         np.zeros(packets, np.int64))


class _WordStateCodec(_Codec):
    """A 16-bit word stream decoder whose registers live in a :class:`_WordState`."""

    word_bytes = 2

    def __init__(self, native: bool | None = None) -> None:
        super().__init__(native)
        self.state = _WordState()

    def _get_state(self, name: str) -> int:
        if name.startswith('state.'):
            return int(getattr(self.state, name[6:]))
        return super()._get_state(name)

    def _set_state(self, name: str, value: int) -> None:
        if name.startswith('state.'):
            setattr(self.state, name[6:], int(value))
        else:
            super()._set_state(name, value)


class LibcaerCmpDecoder(_WordStateCodec):
    """Decoder of the ``libcaer_cmp`` encoding (x and vector base carried across packets)."""

    encoding = 'libcaer_cmp'
    max_offset_ns = ((1 << 24) - 1) * 1000
    _codes = _WordCodes(address=2, event=3, base=4, vectors=((5, 8),))
    _state_names = ('state.address', 'state.base', 'state.polarity')

    def _numpy_one(self, payload: np.ndarray, time_base: int, width: int, height: int
                   ) -> DecodedEvents:
        code, rest = _split16(payload, self.encoding)
        if code.shape[0] == 0:
            return DecodedEvents.empty()
        self.unknown_words += int(np.count_nonzero(code >= 6))
        word, x, y, pol = _expand_words(code, rest, self._codes, self.state)
        keep, outside = _keep_inside(x, y, width, height)
        if outside:
            word, x, y, pol = word[keep], x[keep], y[keep], pol[keep]
        # Time restarts at zero in every packet.
        index = np.arange(code.shape[0], dtype=np.int64)
        lh = _last_index(code == 0, index)[word]
        ll = _last_index(code == 1, index)[word]
        t_high = np.where(lh >= 0, rest[lh], 0).astype(np.int64)
        t_low = np.where(ll >= 0, rest[ll], 0).astype(np.int64)
        t_ns = ((t_high << 12) | t_low) * 1000 + int(time_base)
        return DecodedEvents(x.astype(np.uint16), y.astype(np.uint16), t_ns, pol.astype(bool),
                             *_no_triggers(), outside)


class LibcaerDecoder(_Codec):
    """Decoder of the ``libcaer`` encoding (8-byte polarity events)."""

    encoding = 'libcaer'
    word_bytes = 8
    _dtype = np.dtype([('data', '<u4'), ('ts', '<i4')])

    def _time_base_ok(self, length: np.ndarray, time_base: np.ndarray) -> np.ndarray:
        # Times reach 2^31 us per record at most (one rollover each), a bound the data
        # cannot exceed whatever its timestamps: (records + 1) 2^31 us after time_base.
        unit = np.uint64((1 << 31) * 1000)
        headroom = np.where(time_base <= np.uint64(INT64_MAX),
                            (np.uint64(INT64_MAX) - np.minimum(time_base, np.uint64(INT64_MAX)))
                            // unit, np.uint64(0))
        return (time_base <= np.uint64(INT64_MAX)) & (
            (length // self.word_bytes + 1).astype(np.uint64) <= headroom)

    def _numpy_one(self, payload: np.ndarray, time_base: int, width: int, height: int
                   ) -> DecodedEvents:
        rec = _records(payload, self._dtype, self.encoding)
        if rec.size == 0:
            return DecodedEvents.empty()
        ts = rec['ts'].astype(np.int64)
        rollovers = np.zeros(ts.shape[0], np.int64)
        np.cumsum(ts[1:] < ts[:-1], out=rollovers[1:])
        offset_us = ts + rollovers * (1 << 31)
        data = rec['data']
        x = (data >> 17) & 0x7FFF
        y = (data >> 2) & 0x7FFF
        keep, outside = _keep_inside(x, y, width, height)
        t = int(time_base) + offset_us * 1000
        p = ((data >> 1) & 1).astype(bool)
        if outside:
            x, y, t, p = x[keep], y[keep], t[keep], p[keep]
        return DecodedEvents(x.astype(np.uint16), y.astype(np.uint16), t, p, *_no_triggers(),
                             outside)


class MonoDecoder(_Codec):
    """Decoder of the ``mono`` encoding (64-bit words)."""

    encoding = 'mono'
    word_bytes = 8
    max_offset_ns = (1 << 32) - 1

    def _numpy_one(self, payload: np.ndarray, time_base: int, width: int, height: int
                   ) -> DecodedEvents:
        w = _records(payload, '<u8', self.encoding)
        if w.size == 0:
            return DecodedEvents.empty()
        x = ((w >> np.uint64(32)) & np.uint64(0xFFFF)).astype(np.int64)
        y = ((w >> np.uint64(48)) & np.uint64(0x7FFF)).astype(np.int64)
        keep, outside = _keep_inside(x, y, width, height)
        if outside:
            w, x, y = w[keep], x[keep], y[keep]
        t = int(time_base) + (w & np.uint64(0xFFFFFFFF)).astype(np.int64)
        p = (w >> np.uint64(63)) != 0
        return DecodedEvents(x.astype(np.uint16), y.astype(np.uint16), t, p, *_no_triggers(),
                             outside)


class Evt3Decoder(_WordStateCodec):
    """Decoder of Prophesee's ``evt3`` (all state carried from packet to packet)."""

    encoding = 'evt3'
    _codes = _WordCodes(address=0, event=2, base=3, vectors=((4, 12), (5, 8)))
    _unknown_codes = (1, 9, 11, 12, 13)   # the reference decoder throws on these
    _state_names = ('state.address', 'state.base', 'state.polarity', 'time_high',
                    'rollovers', 'time_low', 'valid_time')

    def __init__(self, native: bool | None = None) -> None:
        super().__init__(native)
        self.time_high = 0        # last TIME_HIGH value (12 bits)
        self.rollovers = 0        # 24-bit rollovers of the high time
        self.time_low = 0
        self.valid_time = False   # a TIME_HIGH then a TIME_LOW have been seen

    def _time_base_ok(self, length: np.ndarray, time_base: np.ndarray) -> np.ndarray:
        return np.ones(length.shape, bool)   # evt3 times are the sensor's: no time base

    def _set_state(self, name: str, value: int) -> None:
        if name == 'valid_time':
            self.valid_time = bool(value)
        else:
            super()._set_state(name, value)

    def _numpy_packets(self, payloads: list[np.ndarray], time_bases: list[int], width: int,
                       height: int) -> DecodedEvents:
        """Once time is valid, all the rest in one pass.

        Evt3 state and time run on from packet to packet and do not depend on the
        packet, so consecutive payloads are one word stream: decoding them together
        costs the per-call overhead once (real packets hold a few hundred events).
        """
        parts = []
        k = 0
        while k < len(payloads) and not self.valid_time:
            parts.append(self._decode_words(*self._gate(payloads[k]), width, height))
            k += 1
        if k < len(payloads):
            rest_payloads = payloads[k:]
            words = np.array([p.size // 2 for p in rest_payloads], np.int64)
            joined = rest_payloads[0] if len(rest_payloads) == 1 else np.concatenate(
                rest_payloads)
            code, rest = _split16(joined, self.encoding)
            parts.append(self._decode_words(code, rest, width, height, words))
        return _join(parts)

    def _gate(self, payload: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Words after the first TIME_HIGH then TIME_LOW of a packet (as the reference)."""
        code, rest = _split16(payload, self.encoding)
        highs = np.flatnonzero(code == 8)
        lows = np.flatnonzero(code == 6)
        after = lows[lows > highs[0]] if highs.size else lows[:0]
        if after.size == 0:
            self._update_high(rest[highs])
            if lows.size:
                self.time_low = int(rest[lows[-1]])
            return code[:0], rest[:0]
        start = int(after[0]) + 1
        self._update_high(rest[highs[highs < start]])
        self.time_low = int(rest[start - 1])
        self.valid_time = True
        return code[start:], rest[start:]

    def _decode_words(self, code: np.ndarray, rest: np.ndarray, width: int, height: int,
                      packet_words: np.ndarray | None = None) -> DecodedEvents:
        """Events and triggers of a valid-time word stream of one packet, or of several
        with ``packet_words`` words each."""
        n = code.shape[0]
        packets = 1 if packet_words is None else len(packet_words)
        if n == 0:
            return _empty_with_counts(packets)
        counts = np.bincount(code, minlength=16)
        self.unknown_words += int(counts[list(self._unknown_codes)].sum())
        index = np.arange(n, dtype=np.int64)
        # High time with rollovers: a drop of more than 10 (of 4096) is a rollover.
        high_at = np.flatnonzero(code == 8)
        highs = rest[high_at].astype(np.int64)
        prev = np.empty_like(highs)
        if highs.size:
            prev[0] = self.time_high
            prev[1:] = highs[:-1]
        roll = self.rollovers + np.cumsum((highs < prev) & (prev - highs > 10))
        full_high = (roll << 24) | (highs << 12)
        if highs.size and int(roll[-1]) > EVT3_ROLLOVER_LIMIT:
            raise DecodeError('evt3: sensor time beyond int64 nanoseconds',
                              'evt3: sensor time beyond int64 nanoseconds')
        carried_high = (self.rollovers << 24) | (self.time_high << 12)
        last_low = _last_index(code == 6, index)

        def time_ns(at: np.ndarray) -> np.ndarray:
            k = np.searchsorted(high_at, at, side='right') - 1
            high = np.where(k >= 0, full_high[np.maximum(k, 0)] if highs.size else 0,
                            carried_high)
            ll = last_low[at]
            low = np.where(ll >= 0, rest[ll], self.time_low).astype(np.int64)
            return (high | low) * 1000

        word, y, x, pol = _expand_words(code, rest, self._codes, self.state)
        keep, outside = _keep_inside(x, y, width, height)
        if outside:
            word, x, y, pol = word[keep], x[keep], y[keep], pol[keep]
        t_ns = time_ns(word)
        trig = np.flatnonzero(code == 10)
        trig_t = time_ns(trig) if trig.size else np.zeros(0, np.int64)
        trig_edge = (rest[trig] & 1).astype(np.uint8)
        if highs.size:
            self.time_high = int(highs[-1])
            self.rollovers = int(roll[-1])
        if last_low[-1] >= 0:
            self.time_low = int(rest[last_low[-1]])
        if packet_words is None:
            packet_counts = np.array([word.shape[0]])
        else:
            packet_counts = np.diff(np.searchsorted(word, np.concatenate(
                [[0], np.cumsum(packet_words)]), side='left'))
        return DecodedEvents(x.astype(np.uint16), y.astype(np.uint16), t_ns, pol.astype(bool),
                             trig_t, trig_edge, outside, packet_counts.astype(np.int64))

    def _update_high(self, highs: np.ndarray) -> None:
        for h in highs.tolist():
            if h < self.time_high and self.time_high - h > 10:
                self.rollovers += 1
            self.time_high = int(h)


_DECODERS = {'libcaer_cmp': LibcaerCmpDecoder, 'libcaer': LibcaerDecoder, 'evt3': Evt3Decoder,
             'mono': MonoDecoder}
ENCODINGS = tuple(_DECODERS)


def make_decoder(encoding: str, *, native: bool | None = None) -> _Codec:
    """A new decoder for ``encoding``; raises DecodeError for unknown encodings.

    ``native``: use the compiled kernels (True), numpy (False), or the kernels where
    they are available (None).
    """
    try:
        cls = _DECODERS[encoding]
    except KeyError:
        raise DecodeError(f'unknown event encoding {encoding!r}; supported: {list(ENCODINGS)}'
                          ) from None
    return cls(native)


# ----------------------------------------------------------------------------- encoders
# Used by the simulator to write realistic bags, and by tests to exercise every path.


def _encode_words(t_us: np.ndarray, address: np.ndarray, event: np.ndarray, *,
                  codes: tuple[int, int, int, int], address_after_time: bool) -> bytes:
    """16-bit word stream shared by libcaer_cmp and evt3.

    Per event: [TIME_HIGH] [TIME_LOW] [address] event word, where the time words are
    written when they change and the address word (x for libcaer_cmp, y for evt3) when
    it changes (and, with ``address_after_time``, after every time word).
    ``codes`` are the (TIME_HIGH, TIME_LOW, address, event) codes; ``address`` and
    ``event`` hold the words' 12-bit contents.
    """
    high = t_us >> 12
    new_high = np.concatenate([[True], high[1:] != high[:-1]])
    new_low = np.concatenate([[True], t_us[1:] != t_us[:-1]])
    new_addr = np.concatenate([[True], address[1:] != address[:-1]])
    if address_after_time:
        new_addr |= new_low
    counts = new_high.astype(int) + new_low.astype(int) + new_addr.astype(int) + 1
    out = np.zeros(int(counts.sum()), np.uint16)
    pos = np.cumsum(counts) - counts
    c_high, c_low, c_addr, c_event = codes
    out[pos[new_high]] = (c_high << 12) | high[new_high]
    pos = pos + new_high
    out[pos[new_low]] = (c_low << 12) | (t_us[new_low] & 0xFFF)
    pos = pos + new_low
    out[pos[new_addr]] = (c_addr << 12) | address[new_addr]
    pos = pos + new_addr
    out[pos] = (c_event << 12) | event
    return out.astype('<u2').tobytes()


def encode_libcaer_cmp(x: np.ndarray, y: np.ndarray, t_ns: np.ndarray, polarity: np.ndarray,
                       *, time_base: int) -> bytes:
    """Encode one packet as libcaer_cmp: TIME_HIGH/TIME_LOW on change, ADDR_X on change, ADDR_Y.

    Times must be at or after ``time_base`` and within 2^24 us of it.
    """
    if len(x) == 0:
        return b''
    t_us = (np.asarray(t_ns, np.int64) - int(time_base)) // 1000
    if t_us.min() < 0 or t_us.max() >= (1 << 24):
        raise ArgumentError('libcaer_cmp times must lie within 2^24 us after time_base')
    event = (np.asarray(polarity, np.int64) << 11) | (np.asarray(y, np.int64) & 0x7FF)
    return _encode_words(t_us, np.asarray(x, np.int64) & 0x7FF, event, codes=(0, 1, 2, 3),
                         address_after_time=True)


def encode_libcaer(x, y, t_ns, polarity, *, time_base: int) -> bytes:
    """Encode one packet as libcaer polarity events (valid bit set)."""
    t_us = (np.asarray(t_ns, np.int64) - int(time_base)) // 1000
    rec = np.zeros(len(x), dtype=[('data', '<u4'), ('ts', '<i4')])
    rec['data'] = ((np.asarray(x, np.uint32) << 17) | (np.asarray(y, np.uint32) << 2)
                   | (np.asarray(polarity, np.uint32) << 1) | 1)
    rec['ts'] = (t_us % (1 << 31)).astype(np.int32)
    return rec.tobytes()


def encode_mono(x, y, t_ns, polarity, *, time_base: int) -> bytes:
    """Encode one packet as mono 64-bit words (dt in ns from time_base)."""
    dt = (np.asarray(t_ns, np.int64) - int(time_base)).astype(np.uint64)
    w = ((dt & np.uint64(0xFFFFFFFF)) | (np.asarray(x, np.uint64) << np.uint64(32))
         | (np.asarray(y, np.uint64) << np.uint64(48))
         | (np.asarray(polarity, np.uint64) << np.uint64(63)))
    return w.astype('<u8').tobytes()


def encode_evt3(x, y, t_ns, polarity) -> bytes:
    """Encode one packet as evt3 (sensor time = t_ns / 1000 us, below 2^24 us).

    Writes TIME_HIGH and TIME_LOW on change (so every packet starts with both), ADDR_Y on
    change, then ADDR_X per event.
    """
    if len(x) == 0:
        return b''
    t_us = np.asarray(t_ns, np.int64) // 1000
    if t_us.max() >= (1 << 24):
        raise ArgumentError('this evt3 encoder writes times below 2^24 us only')
    event = (np.asarray(polarity, np.int64) << 11) | (np.asarray(x, np.int64) & 0x7FF)
    return _encode_words(t_us, np.asarray(y, np.int64) & 0x7FF, event, codes=(8, 6, 0, 2),
                         address_after_time=False)
