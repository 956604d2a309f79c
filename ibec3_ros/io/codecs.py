"""Vectorized decoders (and encoders) of event_camera_msgs payload encodings.

Bit layouts follow the public headers of ros-event-camera/event_camera_codecs
(``libcaer_cmp_types.h``, ``libcaer_decoder.h``, ``evt3_types.h``, ``mono_decoder.h``);
the implementation is numpy only: state that the reference decoders carry from one
word to the next (current x or y, vector base, time high bits) is forward-filled with
``np.maximum.accumulate`` over word indices, and vector words are expanded with
``np.unpackbits``.

- ``libcaer_cmp`` (libcaer_driver's default): 16-bit words, code in the top 4 bits:
  TIME_HIGH (t << 12), TIME_LOW, ADDR_X, ADDR_Y (emits an event, polarity bit 11),
  VECT_BASE_Y, VECT_8 (8 events at y = base .. base+7, base += 8 after). Time in us
  from the packet's ``time_base`` (ns); time state restarts with every packet.
- ``libcaer``: 8-byte libcaer polarity events {uint32 data, int32 timestamp us}; x bits
  17-31, y bits 2-16, polarity bit 1; timestamps roll over at 2^31 us within a packet.
- ``evt3`` (Prophesee): 16-bit words: ADDR_Y, ADDR_X (emits), VECT_BASE_X, VECT_12,
  VECT_8, TIME_LOW, TIME_HIGH (24-bit rollover detection), EXT_TRIGGER, OTHERS,
  CONTINUED. Sensor time in us; ``time_base`` is undefined. State carries across
  packets; nothing is emitted before the first TIME_HIGH + TIME_LOW pair.
- ``mono``: 64-bit words: dt (ns) bits 0-31, x bits 32-47, y bits 48-62, polarity bit
  63; t = time_base + dt.

Decoders are stateful objects (one per stream) because libcaer_cmp and evt3 carry state
from packet to packet. Words with codes a decoder does not know are counted in
``unknown_words``, not fatal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DecodeError

__all__ = ['DecodedEvents', 'make_decoder', 'ENCODINGS', 'encode_libcaer_cmp', 'encode_libcaer',
           'encode_evt3', 'encode_mono', 'LibcaerCmpDecoder', 'LibcaerDecoder', 'Evt3Decoder',
           'MonoDecoder']


@dataclass(frozen=True)
class DecodedEvents:
    """Events of one payload.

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
    """

    x: np.ndarray
    y: np.ndarray
    t_ns: np.ndarray
    polarity: np.ndarray
    trigger_t_ns: np.ndarray
    trigger_edge: np.ndarray

    @classmethod
    def empty(cls) -> 'DecodedEvents':
        z = np.zeros(0)
        return cls(z.astype(np.uint16), z.astype(np.uint16), z.astype(np.int64), z.astype(bool),
                   z.astype(np.int64), z.astype(np.uint8))

    def __len__(self) -> int:
        return int(self.x.shape[0])


def _last_value(mask: np.ndarray, values: np.ndarray, positions: np.ndarray, default, *,
                compressed: bool = False) -> np.ndarray:
    """For each of the sorted ``positions``, ``values`` at the last True of ``mask`` before it.

    ``values`` is aligned with ``mask`` (one per word), or holds only the values at the
    True words when ``compressed``. Positions before the first True get ``default``.
    Dense masks use one cumulative count over all words; sparse ones (a few state
    changes) search the change points among the positions and repeat values, which is
    much cheaper than a full scan.
    """
    n_true = int(np.count_nonzero(mask))
    if n_true == 0:
        return np.full(positions.shape[0], default, dtype=values.dtype)
    if n_true * 32 < positions.shape[0]:
        where = np.flatnonzero(mask)
        starts = np.searchsorted(positions, where, side='right')
        at = values if compressed else values[where]
        seq = np.concatenate([[default], at]).astype(values.dtype)
        counts = np.diff(np.concatenate([[0], starts, [positions.shape[0]]]))
        return np.repeat(seq, counts)
    count = np.cumsum(mask, dtype=np.int32)[positions] - 1
    at = values if compressed else np.compress(mask, values)
    out = at[np.maximum(count, 0)]
    before = int(np.searchsorted(count, 0))   # counts only grow: a prefix is negative
    if before:
        out[:before] = default
    return out


def _count_before(mask: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Number of True words of ``mask`` before each of the sorted ``positions`` (int64)."""
    n_true = int(np.count_nonzero(mask))
    if n_true == 0:
        return np.zeros(positions.shape[0], np.int64)
    if n_true * 32 < positions.shape[0]:
        return np.searchsorted(np.flatnonzero(mask), positions).astype(np.int64)
    return np.cumsum(mask, dtype=np.int32)[positions].astype(np.int64) - mask[positions]


def _value_at_count(mask: np.ndarray, values: np.ndarray, count: np.ndarray, default
                    ) -> np.ndarray:
    """Value of the ``count``-th True word of ``mask`` (1-based; 0 gives ``default``)."""
    at = np.compress(mask, values)
    if at.size == 0:
        return np.full(count.shape[0], default, dtype=values.dtype)
    out = at[np.maximum(count - 1, 0)]
    before = int(np.searchsorted(count, 1))  # counts only grow: a prefix is zero
    if before:
        out[:before] = default
    return out


def _last_index(mask: np.ndarray) -> int:
    """Index of the last True of ``mask``, or -1 (one vectorized pass, no allocation)."""
    if mask.shape[0] == 0:
        return -1
    k = int(np.argmax(mask[::-1]))
    return -1 if not mask[mask.shape[0] - 1 - k] else mask.shape[0] - 1 - k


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


class LibcaerCmpDecoder:
    """Decoder of the ``libcaer_cmp`` encoding (state carried from packet to packet)."""

    encoding = 'libcaer_cmp'
    filters_geometry = True

    def __init__(self) -> None:
        self.x = 0
        self.base_y = 0
        self.vector_polarity = 0
        self._v8_since_base = 0
        self.unknown_words = 0

    def decode(self, payload: np.ndarray, *, time_base: int, width: int, height: int
               ) -> DecodedEvents:
        code, rest = _split16(payload, self.encoding)
        if code.shape[0] == 0:
            return DecodedEvents.empty()
        counts = np.bincount(code, minlength=16)  # one pass tells which paths are needed
        self.unknown_words += int(counts[7:].sum())
        is_v8 = code == 5
        vectors = bool(counts[5])
        # Words that emit events, in order: ADDR_Y (one event) and VECT_8 (up to eight).
        pos = np.flatnonzero((code == 3) | is_v8) if vectors else np.flatnonzero(code == 3)
        if pos.size == 0:
            self._carry(code, rest, is_v8)
            return DecodedEvents.empty()
        # Time restarts at zero in every packet.
        is_low, is_high, is_x = code == 1, code == 0, code == 2
        n_low = _count_before(is_low, pos)
        n_high = _count_before(is_high, pos)
        if counts[4:].any():
            n_x = _count_before(is_x, pos)
        else:
            # Only the four basic codes: every word before an event that is not an event,
            # a time word or (so) an ADDR_X is accounted for without another scan.
            n_x = pos - np.arange(pos.shape[0]) - n_low - n_high
        x = _value_at_count(is_x, rest & np.uint16(0x7FF), n_x, np.uint16(self.x))
        t_low = _value_at_count(is_low, rest, n_low, np.uint16(0))
        t_high = _value_at_count(is_high, rest, n_high, np.uint16(0))
        t_ns = ((t_high.astype(np.int64) << 12) | t_low) * 1000 + int(time_base)
        r = rest[pos]
        if not vectors:
            y = r & np.uint16(0x7FF)
            pol = (r >> 11) & 1
        else:
            is_single = code[pos] == 3
            base_mask = code == 4
            base = _last_value(base_mask, rest, pos, np.uint16(
                self.base_y | (self.vector_polarity << 11)))
            # Each VECT_8 after a VECT_BASE_Y moves the base by 8 rows.
            v8_rank = np.cumsum(~is_single) - 1
            base_rank = _last_value(base_mask, np.cumsum(is_v8, dtype=np.int64), pos,
                                    np.int64(0))
            has_base = _last_value(base_mask, np.ones(code.shape[0], bool), pos, False)
            first_v8 = np.where(has_base, base_rank, -self._v8_since_base)
            offset = 8 * (v8_rank - first_v8)
            valid = r & np.uint16(0xFF)
            bits = ((valid[:, None] >> np.arange(8, dtype=np.uint16)) & 1).astype(bool)
            bits[is_single] = False
            bits[is_single, 0] = True
            rows, cols_ = np.nonzero(bits)
            single = is_single[rows]
            y = np.where(single, r[rows] & 0x7FF, (base[rows] & 0x7FF) + offset[rows] + cols_)
            pol = np.where(single, (r[rows] >> 11) & 1, (base[rows] >> 11) & 1)
            x, t_ns = x[rows], t_ns[rows]
        self._carry(code, rest, is_v8)
        keep = (x < width) & (y < height)
        if not keep.all():
            x, y, t_ns, pol = x[keep], y[keep], t_ns[keep], pol[keep]
        return DecodedEvents(x.astype(np.uint16), y.astype(np.uint16), t_ns,
                             pol.astype(bool), np.zeros(0, np.int64), np.zeros(0, np.uint8))

    def _carry(self, code: np.ndarray, rest: np.ndarray, is_v8: np.ndarray) -> None:
        """State for the next packet: last x, vector base and polarity."""
        last = _last_index(code == 2)
        if last >= 0:
            self.x = int(rest[last] & 0x7FF)
        last = _last_index(code == 4)
        if last >= 0:
            self.base_y = int(rest[last] & 0x7FF)
            self.vector_polarity = int((rest[last] >> 11) & 1)
            self._v8_since_base = int(np.count_nonzero(is_v8[last:]))
        else:
            self._v8_since_base += int(np.count_nonzero(is_v8))


class LibcaerDecoder:
    """Decoder of the ``libcaer`` encoding (8-byte polarity events)."""

    encoding = 'libcaer'
    unknown_words = 0

    def decode(self, payload: np.ndarray, *, time_base: int, width: int, height: int
               ) -> DecodedEvents:
        rec = _records(payload, [('data', '<u4'), ('ts', '<i4')], self.encoding)
        if rec.size == 0:
            return DecodedEvents.empty()
        ts = rec['ts'].astype(np.int64)
        rollover = np.concatenate([[0], np.cumsum(ts[1:] < ts[:-1])])
        t = int(time_base) + (ts + rollover * (1 << 31)) * 1000
        data = rec['data']
        x = (data >> 17) & 0x7FFF
        y = (data >> 2) & 0x7FFF
        p = (data >> 1) & 1
        return DecodedEvents(x.astype(np.uint16), y.astype(np.uint16), t.astype(np.int64),
                             p.astype(bool), np.zeros(0, np.int64), np.zeros(0, np.uint8))


class MonoDecoder:
    """Decoder of the ``mono`` encoding (64-bit words)."""

    encoding = 'mono'
    unknown_words = 0

    def decode(self, payload: np.ndarray, *, time_base: int, width: int, height: int
               ) -> DecodedEvents:
        w = _records(payload, '<u8', self.encoding)
        if w.size == 0:
            return DecodedEvents.empty()
        t = int(time_base) + (w & np.uint64(0xFFFFFFFF)).astype(np.int64)
        x = (w >> np.uint64(32)) & np.uint64(0xFFFF)
        y = (w >> np.uint64(48)) & np.uint64(0x7FFF)
        p = (w >> np.uint64(63)) != 0
        return DecodedEvents(x.astype(np.uint16), y.astype(np.uint16), t, p,
                             np.zeros(0, np.int64), np.zeros(0, np.uint8))


class Evt3Decoder:
    """Decoder of Prophesee's ``evt3`` (state carried from packet to packet)."""

    encoding = 'evt3'
    filters_geometry = True

    def __init__(self) -> None:
        self.y = 0
        self.base_x = 0           # vector base, already advanced by the vectors since
        self.vector_polarity = 0
        self.time_high = 0        # last TIME_HIGH value (12 bits)
        self.rollovers = 0        # 24-bit rollovers of the high time
        self.time_low = 0
        self.valid_time = False   # a TIME_HIGH then a TIME_LOW have been seen
        self.unknown_words = 0

    def decode(self, payload: np.ndarray, *, time_base: int, width: int, height: int
               ) -> DecodedEvents:
        code, rest = _split16(payload, self.encoding)
        if code.shape[0] == 0:
            return DecodedEvents.empty()
        if not self.valid_time:
            # As the reference decoder: nothing counts before a TIME_LOW that follows a
            # TIME_HIGH within the same packet.
            highs = np.flatnonzero(code == 8)
            lows = np.flatnonzero(code == 6)
            after = lows[lows > highs[0]] if highs.size else lows[:0]
            if after.size == 0:
                self._update_high(rest[highs])
                return DecodedEvents.empty()
            start = int(after[0]) + 1
            self._update_high(rest[highs[highs < start]])
            self.time_low = int(rest[start - 1])
            self.valid_time = True
            code, rest = code[start:], rest[start:]
            if code.size == 0:
                return DecodedEvents.empty()
        counts = np.bincount(code, minlength=16)  # one pass tells which paths are needed
        self.unknown_words += int(counts[1] + counts[11:14].sum())
        # High time with rollovers: a drop of more than 10 (of 4096) is a rollover.
        is_high = code == 8
        highs = np.compress(is_high, rest).astype(np.int64)
        if highs.size:
            prev = np.empty_like(highs)
            prev[0] = self.time_high
            prev[1:] = highs[:-1]
            roll = np.cumsum((highs < prev) & (prev - highs > 10)) + self.rollovers
            high_full = (roll << 24) | (highs << 12)
        else:
            roll = high_full = highs
        is_v12 = code == 4
        is_v8 = code == 5
        vectors = bool(counts[4] or counts[5])
        is_x = code == 2
        pos = np.flatnonzero(is_x | is_v12 | is_v8) if vectors else np.flatnonzero(is_x)
        trig = np.flatnonzero(code == 10) if counts[10] else np.zeros(0, np.intp)
        carried_high = (self.rollovers << 24) | (self.time_high << 12)
        if pos.size:
            is_low, is_y = code == 6, code == 0
            n_low = _count_before(is_low, pos)
            n_high = _count_before(is_high, pos)
            if vectors:
                n_y = _count_before(is_y, pos)
            else:
                # Words before an ADDR_X that are not events, times or others are ADDR_Y.
                n_y = pos - np.arange(pos.shape[0]) - n_low - n_high
                if counts[[1, 7, 9, 10, 11, 12, 13, 14, 15]].any():
                    n_y -= _count_before(~(is_x | is_low | is_high | is_y), pos)
            y = _value_at_count(is_y, rest & np.uint16(0x7FF), n_y, np.uint16(self.y))
            t_low = _value_at_count(is_low, rest, n_low, np.uint16(self.time_low))
            t_high = _last_value(is_high, high_full, pos, np.int64(carried_high),
                                 compressed=True)
            t_ns = (t_high | t_low) * 1000
            r = rest[pos]
            if not vectors:
                x = r & np.uint16(0x7FF)
                pol = (r >> 11) & 1
            else:
                x, y, t_ns, pol = self._expand(code, rest, pos, r, y, t_ns, is_v12, is_v8)
            keep = (x < width) & (y < height)
            if not keep.all():
                x, y, t_ns, pol = x[keep], y[keep], t_ns[keep], pol[keep]
        else:
            x = y = np.zeros(0, np.uint16)
            t_ns = np.zeros(0, np.int64)
            pol = np.zeros(0, bool)
        if trig.size:
            tl = _last_value(code == 6, rest, trig, np.uint16(self.time_low))
            th = _last_value(is_high, high_full, trig, np.int64(carried_high), compressed=True)
            trig_t = (th | tl) * 1000
            trig_edge = (rest[trig] & 1).astype(np.uint8)
        else:
            trig_t = np.zeros(0, np.int64)
            trig_edge = np.zeros(0, np.uint8)
        self._carry(code, rest, highs, roll, is_v12, is_v8)
        return DecodedEvents(x.astype(np.uint16), y.astype(np.uint16), t_ns.astype(np.int64),
                             pol.astype(bool), trig_t.astype(np.int64), trig_edge)

    def _expand(self, code, rest, pos, r, y, t_ns, is_v12, is_v8):
        """Events of ADDR_X, VECT_12 and VECT_8 words at ``pos``, in word and bit order."""
        kind = code[pos]
        is_single = kind == 2
        step = np.where(kind == 4, 12, np.where(kind == 5, 8, 0))
        base_mask = code == 3
        base = _last_value(base_mask, rest, pos,
                           np.uint16(self.base_x | (self.vector_polarity << 11)))
        # Vector base: the last VECT_BASE_X advanced by every vector word since.
        advance = np.cumsum(step) - step
        at_base = _last_value(base_mask, np.cumsum(np.where(is_v12, 12, np.where(is_v8, 8, 0)
                                                            )), pos, np.int64(0))
        has_base = _last_value(base_mask, np.ones(code.shape[0], bool), pos, False)
        offset = np.where(has_base, advance - at_base, advance)
        valid = np.where(is_single, 1, r & np.uint16(0x0FFF))
        valid = np.where(kind == 5, valid & 0xFF, valid)
        bits = ((valid[:, None] >> np.arange(12, dtype=np.uint16)) & 1).astype(bool)
        rows, cols = np.nonzero(bits)
        single = is_single[rows]
        x = np.where(single, r[rows] & 0x7FF, (base[rows] & 0x7FF) + offset[rows] + cols)
        pol = np.where(single, (r[rows] >> 11) & 1, (base[rows] >> 11) & 1)
        return x, y[rows], t_ns[rows], pol

    def _carry(self, code, rest, highs, roll, is_v12, is_v8) -> None:
        """State for the next packet."""
        if highs.size:
            self.time_high = int(highs[-1])
            self.rollovers = int(roll[-1])
        last = _last_index(code == 6)
        if last >= 0:
            self.time_low = int(rest[last])
        last = _last_index(code == 0)
        if last >= 0:
            self.y = int(rest[last] & 0x7FF)
        last = _last_index(code == 3)
        if last >= 0:
            self.vector_polarity = int((rest[last] >> 11) & 1)
            self.base_x = int(rest[last] & 0x7FF)
        start = max(last, 0)
        self.base_x += 12 * int(np.count_nonzero(is_v12[start:])) + 8 * int(
            np.count_nonzero(is_v8[start:]))

    def _update_high(self, highs: np.ndarray) -> None:
        for h in highs.tolist():
            if h < self.time_high and self.time_high - h > 10:
                self.rollovers += 1
            self.time_high = int(h)


_DECODERS = {'libcaer_cmp': LibcaerCmpDecoder, 'libcaer': LibcaerDecoder, 'evt3': Evt3Decoder,
             'mono': MonoDecoder}
ENCODINGS = tuple(_DECODERS)


def make_decoder(encoding: str):
    """A new decoder for ``encoding``; raises DecodeError for unknown encodings."""
    try:
        return _DECODERS[encoding]()
    except KeyError:
        raise DecodeError(f'unknown event encoding {encoding!r}; supported: {list(ENCODINGS)}'
                          ) from None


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
        raise ValueError('libcaer_cmp times must lie within 2^24 us after time_base')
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
        raise ValueError('this evt3 encoder writes times below 2^24 us only')
    event = (np.asarray(polarity, np.int64) << 11) | (np.asarray(x, np.int64) & 0x7FF)
    return _encode_words(t_us, np.asarray(y, np.int64) & 0x7FF, event, codes=(8, 6, 0, 2),
                         address_after_time=False)
