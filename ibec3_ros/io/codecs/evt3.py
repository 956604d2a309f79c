"""``evt3`` (Prophesee EVT 3.0): 16-bit words: ADDR_Y, ADDR_X (emits), VECT_BASE_X,
VECT_12, VECT_8, TIME_LOW, TIME_HIGH (24-bit rollover detection), EXT_TRIGGER, OTHERS,
CONTINUED. Sensor time in us; ``time_base`` is undefined. All state carries across
packets; nothing is emitted before a TIME_HIGH then a TIME_LOW in one packet
(``evt3_types.h`` of ros-event-camera/event_camera_codecs).
"""

from __future__ import annotations

import numpy as np

from ...errors import ArgumentError, DecodeError
from .base import (DecodedEvents, INT64_MAX, _WordCodes, _WordStateCodec, _empty_with_counts,
                   _encode_words, _expand_words, _join, _keep_inside,
                   _last_index, _split16)


# Most 24-bit rollovers of evt3's time that keep (rollovers << 24 | 0xFFFFFF) us an int64
# in nanoseconds.
EVT3_ROLLOVER_LIMIT = (INT64_MAX // 1000) >> 24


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
