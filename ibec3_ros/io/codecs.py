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


def _ffill_index(mask: np.ndarray) -> np.ndarray:
    """For each position, the index of the last True at or before it (-1 if none)."""
    idx = np.where(mask, np.arange(mask.shape[0]), -1)
    return np.maximum.accumulate(idx) if idx.size else idx


def _words16(payload: np.ndarray, what: str) -> np.ndarray:
    if payload.size % 2:
        raise DecodeError(f'{what} payload of {payload.size} bytes is not whole 16-bit words')
    return np.frombuffer(payload.tobytes() if not payload.flags.c_contiguous else payload,
                         dtype='<u2')


def _bit_table(n_bits: int) -> np.ndarray:
    return np.arange(n_bits, dtype=np.uint16)


def _expand_vectors(valid: np.ndarray, base: np.ndarray, n_bits: int
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Rows (word index within the given arrays) and coordinates of set bits, in order."""
    bits = ((valid[:, None] >> _bit_table(n_bits)[None, :]) & 1).astype(bool)
    rows, cols = np.nonzero(bits)
    return rows, base[rows] + cols.astype(np.int64)


class LibcaerCmpDecoder:
    """Decoder of the ``libcaer_cmp`` encoding (state carried from packet to packet)."""

    encoding = 'libcaer_cmp'

    def __init__(self) -> None:
        self.x = 0
        self.base_y = 0
        self.vector_polarity = 0
        self.unknown_words = 0

    def decode(self, payload: np.ndarray, *, time_base: int, width: int, height: int
               ) -> DecodedEvents:
        w = _words16(payload, self.encoding)
        n = w.shape[0]
        if n == 0:
            return DecodedEvents.empty()
        code = (w >> 12).astype(np.uint8)
        rest = (w & 0x0FFF).astype(np.int64)
        self.unknown_words += int(np.count_nonzero(code > 6))
        # Time restarts at zero in every packet (high and low both).
        i_th = _ffill_index(code == 0)
        i_tl = _ffill_index(code == 1)
        t_high = np.where(i_th >= 0, rest[np.maximum(i_th, 0)] << 12, 0)
        t_low = np.where(i_tl >= 0, rest[np.maximum(i_tl, 0)], 0)
        t_us = t_high | t_low
        # x carries over from the previous packet until an ADDR_X arrives.
        i_x = _ffill_index(code == 2)
        xs = np.where(i_x >= 0, rest[np.maximum(i_x, 0)] & 0x7FF, self.x)
        # Vector base: last VECT_BASE_Y, advanced by 8 for every VECT_8 since.
        is_base = code == 4
        is_v8 = code == 5
        i_base = _ffill_index(is_base)
        v8_count = np.cumsum(is_v8)
        base_y = np.where(i_base >= 0, rest[np.maximum(i_base, 0)] & 0x7FF, self.base_y)
        v8_before = v8_count - is_v8 - np.where(i_base >= 0, v8_count[np.maximum(i_base, 0)], 0)
        vec_base = base_y + 8 * v8_before
        vec_pol = np.where(i_base >= 0, (rest[np.maximum(i_base, 0)] >> 11) & 1,
                           self.vector_polarity)
        # Single events.
        addr = np.nonzero(code == 3)[0]
        a_y = rest[addr] & 0x7FF
        a_p = (rest[addr] >> 11) & 1
        # Vector events.
        vec = np.nonzero(is_v8)[0]
        rows, v_y = _expand_vectors(rest[vec] & 0xFF, vec_base[vec], 8)
        v_word = vec[rows]
        word = np.concatenate([addr, v_word])
        order = np.argsort(word, kind='stable')
        ex = np.concatenate([xs[addr], xs[v_word]])[order]
        ey = np.concatenate([a_y, v_y])[order]
        ep = np.concatenate([a_p, vec_pol[v_word]])[order]
        et = (np.concatenate([t_us[addr], t_us[v_word]])[order] * 1000 + int(time_base))
        keep = (ex < width) & (ey < height)
        # State for the next packet.
        self.x = int(xs[-1])
        if i_base[-1] >= 0:
            self.vector_polarity = int(vec_pol[-1])
        self.base_y = int(vec_base[-1] + (8 if is_v8[-1] else 0))
        return DecodedEvents(ex[keep].astype(np.uint16), ey[keep].astype(np.uint16),
                             et[keep].astype(np.int64), ep[keep].astype(bool),
                             np.zeros(0, np.int64), np.zeros(0, np.uint8))


class LibcaerDecoder:
    """Decoder of the ``libcaer`` encoding (8-byte polarity events)."""

    encoding = 'libcaer'
    unknown_words = 0

    def decode(self, payload: np.ndarray, *, time_base: int, width: int, height: int
               ) -> DecodedEvents:
        if payload.size % 8:
            raise DecodeError(f'libcaer payload of {payload.size} bytes is not whole events')
        rec = np.frombuffer(payload.tobytes(), dtype=[('data', '<u4'), ('ts', '<i4')])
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
        if payload.size % 8:
            raise DecodeError(f'mono payload of {payload.size} bytes is not whole 64-bit words')
        w = np.frombuffer(payload.tobytes(), dtype='<u8')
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

    def __init__(self) -> None:
        self.y = 0
        self.base_x = 0
        self.vector_polarity = 0
        self.time_high = 0       # last TIME_HIGH value (12 bits)
        self.rollovers = 0       # 24-bit rollovers of the high time
        self.time_low = 0
        self.valid_time = False  # a TIME_HIGH then a TIME_LOW have been seen
        self.unknown_words = 0

    def decode(self, payload: np.ndarray, *, time_base: int, width: int, height: int
               ) -> DecodedEvents:
        w = _words16(payload, self.encoding)
        if w.shape[0] == 0:
            return DecodedEvents.empty()
        code = (w >> 12).astype(np.uint8)
        rest = (w & 0x0FFF).astype(np.int64)
        start = 0
        if not self.valid_time:
            # Skip everything up to the first TIME_LOW after a TIME_HIGH.
            is_high = code == 8
            is_low = code == 6
            # As the reference decoder: a TIME_HIGH must precede the TIME_LOW within the
            # same packet.
            seen = np.maximum.accumulate(is_high)
            candidates = np.nonzero(is_low & seen)[0]
            if candidates.size == 0:
                self._update_high(rest[np.nonzero(is_high)[0]])
                return DecodedEvents.empty()
            start = int(candidates[0]) + 1
            highs = np.nonzero(is_high[:start])[0]
            self._update_high(rest[highs])
            self.time_low = int(rest[start - 1])
            self.valid_time = True
            code = code[start:]
            rest = rest[start:]
            if code.size == 0:
                return DecodedEvents.empty()
        known = np.isin(code, (0, 2, 3, 4, 5, 6, 7, 8, 9, 10, 14, 15))
        self.unknown_words += int(np.count_nonzero(~known))
        # Time: high bits with rollover counting, low bits forward-filled.
        is_high = code == 8
        highs = rest[is_high]
        prev = np.concatenate([[self.time_high], highs[:-1]])
        roll = np.cumsum((highs < prev) & (prev - highs > 10)) + self.rollovers
        high_full = (roll << 24) | (highs << 12)
        carried_high = (self.rollovers << 24) | (self.time_high << 12)
        if highs.size:
            high_rank = np.cumsum(is_high) - 1
            t_high = np.where(high_rank >= 0, high_full[np.maximum(high_rank, 0)],
                              carried_high)
        else:
            t_high = np.full(code.shape[0], carried_high, dtype=np.int64)
        i_low = _ffill_index(code == 6)
        t_low = np.where(i_low >= 0, rest[np.maximum(i_low, 0)], self.time_low)
        t_us = t_high | t_low
        # Row (ADDR_Y) and vector base (VECT_BASE_X, advanced by each vector word).
        i_y = _ffill_index(code == 0)
        ys = np.where(i_y >= 0, rest[np.maximum(i_y, 0)] & 0x7FF, self.y)
        is_base = code == 3
        is_v12 = code == 4
        is_v8 = code == 5
        step = np.where(is_v12, 12, np.where(is_v8, 8, 0))
        cum = np.cumsum(step)
        i_base = _ffill_index(is_base)
        advanced = cum - step - np.where(i_base >= 0, cum[np.maximum(i_base, 0)], 0)
        base_x = np.where(i_base >= 0, rest[np.maximum(i_base, 0)] & 0x7FF, self.base_x)
        vec_base = base_x + advanced
        vec_pol = np.where(i_base >= 0, (rest[np.maximum(i_base, 0)] >> 11) & 1,
                           self.vector_polarity)
        addr = np.nonzero(code == 2)[0]
        a_x = rest[addr] & 0x7FF
        a_p = (rest[addr] >> 11) & 1
        v12 = np.nonzero(is_v12)[0]
        r12, x12 = _expand_vectors(rest[v12] & 0xFFF, vec_base[v12], 12)
        v8 = np.nonzero(is_v8)[0]
        r8, x8 = _expand_vectors(rest[v8] & 0xFF, vec_base[v8], 8)
        w12, w8 = v12[r12], v8[r8]
        word = np.concatenate([addr, w12, w8])
        order = np.argsort(word, kind='stable')
        ex = np.concatenate([a_x, x12, x8])[order]
        src = word[order]
        ey = ys[src]
        ep = np.concatenate([a_p, vec_pol[w12], vec_pol[w8]])[order]
        et = t_us[src] * 1000
        keep = (ex < width) & (ey < height)
        trig = np.nonzero(code == 10)[0]
        trig_t = t_us[trig] * 1000
        trig_edge = (rest[trig] & 1).astype(np.uint8)
        # State for the next packet.
        if highs.size:
            self.time_high = int(highs[-1])
            self.rollovers = int(roll[-1])
        self.time_low = int(t_low[-1])
        self.y = int(ys[-1])
        if i_base[-1] >= 0:
            self.vector_polarity = int(vec_pol[-1])
        self.base_x = int(vec_base[-1] + step[-1])
        return DecodedEvents(ex[keep].astype(np.uint16), ey[keep].astype(np.uint16),
                             et[keep].astype(np.int64), ep[keep].astype(bool),
                             trig_t.astype(np.int64), trig_edge)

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


def encode_libcaer_cmp(x: np.ndarray, y: np.ndarray, t_ns: np.ndarray, polarity: np.ndarray,
                       *, time_base: int) -> bytes:
    """Encode one packet as libcaer_cmp: TIME_HIGH/TIME_LOW on change, ADDR_X on change, ADDR_Y.

    Times must be at or after ``time_base`` and within 2^24 us of it.
    """
    n = len(x)
    if n == 0:
        return b''
    t_us = (np.asarray(t_ns, np.int64) - int(time_base)) // 1000
    if t_us.min() < 0 or t_us.max() >= (1 << 24):
        raise ValueError('libcaer_cmp times must lie within 2^24 us after time_base')
    high = t_us >> 12
    low = t_us & 0xFFF
    xs = np.asarray(x, np.int64)
    new_high = np.concatenate([[True], high[1:] != high[:-1]])
    new_low = np.concatenate([[True], t_us[1:] != t_us[:-1]])
    new_x = np.concatenate([[True], xs[1:] != xs[:-1]]) | new_low
    # Per event: [TIME_HIGH] [TIME_LOW] [ADDR_X] ADDR_Y
    counts = new_high.astype(int) + new_low.astype(int) + new_x.astype(int) + 1
    out = np.zeros(int(counts.sum()), np.uint16)
    start = np.cumsum(counts) - counts
    pos = start.copy()
    out[pos[new_high]] = (0 << 12) | high[new_high]
    pos = pos + new_high
    out[pos[new_low]] = (1 << 12) | low[new_low]
    pos = pos + new_low
    out[pos[new_x]] = (2 << 12) | (xs[new_x] & 0x7FF)
    pos = pos + new_x
    pol = np.asarray(polarity, np.int64)
    out[pos] = (3 << 12) | (pol << 11) | (np.asarray(y, np.int64) & 0x7FF)
    return out.astype('<u2').tobytes()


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


def encode_evt3(x, y, t_ns, polarity, *, first_packet: bool = True) -> bytes:
    """Encode one packet as evt3 (sensor time = t_ns / 1000 us, below 2^24 us).

    Writes TIME_HIGH and TIME_LOW on change, ADDR_Y on change, then ADDR_X per event.
    The first packet of a stream starts with a TIME_HIGH, TIME_LOW pair.
    """
    n = len(x)
    if n == 0:
        return b''
    t_us = np.asarray(t_ns, np.int64) // 1000
    if t_us.max() >= (1 << 24):
        raise ValueError('this evt3 encoder writes times below 2^24 us only')
    high = t_us >> 12
    low = t_us & 0xFFF
    ys = np.asarray(y, np.int64)
    new_high = np.concatenate([[True], high[1:] != high[:-1]])
    new_low = np.concatenate([[True], t_us[1:] != t_us[:-1]])
    new_y = np.concatenate([[True], ys[1:] != ys[:-1]])
    counts = new_high.astype(int) + new_low.astype(int) + new_y.astype(int) + 1
    out = np.zeros(int(counts.sum()), np.uint16)
    pos = np.cumsum(counts) - counts
    out[pos[new_high]] = (8 << 12) | high[new_high]
    pos = pos + new_high
    out[pos[new_low]] = (6 << 12) | low[new_low]
    pos = pos + new_low
    out[pos[new_y]] = (0 << 12) | (ys[new_y] & 0x7FF)
    pos = pos + new_y
    pol = np.asarray(polarity, np.int64)
    out[pos] = (2 << 12) | (pol << 11) | (np.asarray(x, np.int64) & 0x7FF)
    return out.astype('<u2').tobytes()
