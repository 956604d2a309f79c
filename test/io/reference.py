"""Plain reference decoders: one word at a time, the documented semantics and nothing else.

They follow the layouts of ros-event-camera/event_camera_codecs' headers as
``ibec3_ros.io.codecs`` documents them (including where it bounds what the upstream
decoders leave undefined: the vector base saturates at 65535, libcaer timestamps are
signed, out-of-range time bases are refused). Slow and obvious on purpose: the
vectorized and compiled decoders are tested against them.
"""

from __future__ import annotations

import struct

INT64_MAX = (1 << 63) - 1
BASE_LIMIT = 0xFFFF


class RefError(Exception):
    """A payload the documented semantics refuse."""


class RefLibcaerCmp:
    def __init__(self):
        self.x = 0
        self.base = 0
        self.pol = 0
        self.unknown = 0

    def decode(self, payload: bytes, time_base: int, width: int, height: int):
        if len(payload) % 2:
            raise RefError('odd length')
        if not 0 <= time_base <= INT64_MAX - ((1 << 24) - 1) * 1000:
            raise RefError('time_base')
        events, outside = [], 0
        high = low = 0
        for (w,) in struct.iter_unpack('<H', payload):
            code, rest = w >> 12, w & 0xFFF
            t = time_base + ((high << 12) | low) * 1000
            if code == 0:
                high = rest
            elif code == 1:
                low = rest
            elif code == 2:
                self.x = rest & 0x7FF
            elif code == 3:
                ev = (self.x, rest & 0x7FF, t, (rest >> 11) & 1)
                if ev[0] < width and ev[1] < height:
                    events.append(ev)
                else:
                    outside += 1
            elif code == 4:
                self.base = rest & 0x7FF
                self.pol = (rest >> 11) & 1
            elif code == 5:
                for bit in range(8):
                    if rest & (1 << bit):
                        y = self.base + bit
                        if self.x < width and y < height:
                            events.append((self.x, y, t, self.pol))
                        else:
                            outside += 1
                self.base = min(self.base + 8, BASE_LIMIT)
            else:
                self.unknown += 1
        return events, [], outside


class RefEvt3:
    def __init__(self):
        self.y = 0
        self.base = 0
        self.pol = 0
        self.high = 0          # 12-bit value of the last TIME_HIGH
        self.rollovers = 0
        self.low = 0
        self.valid = False
        self.unknown = 0

    def _set_high(self, h):
        if h < self.high and self.high - h > 10:
            self.rollovers += 1
        self.high = h

    def _t(self):
        return ((self.rollovers << 24) | (self.high << 12) | self.low) * 1000

    def decode(self, payload: bytes, time_base: int, width: int, height: int):
        if len(payload) % 2:
            raise RefError('odd length')
        words = [w for (w,) in struct.iter_unpack('<H', payload)]
        i = 0
        if not self.valid:
            seen_high = False
            while i < len(words):
                code, rest = words[i] >> 12, words[i] & 0xFFF
                i += 1
                if code == 8:
                    self._set_high(rest)
                    seen_high = True
                elif code == 6:
                    self.low = rest
                    if seen_high:
                        self.valid = True
                        break
            if not self.valid:
                return [], [], 0
        events, triggers, outside = [], [], 0

        def emit(x, y, p):
            nonlocal outside
            if x < width and y < height:
                events.append((x, y, self._t(), p))
            else:
                outside += 1
        for w in words[i:]:
            code, rest = w >> 12, w & 0xFFF
            if code == 0:
                self.y = rest & 0x7FF
            elif code == 2:
                emit(rest & 0x7FF, self.y, (rest >> 11) & 1)
            elif code == 3:
                self.base = rest & 0x7FF
                self.pol = (rest >> 11) & 1
            elif code in (4, 5):
                bits = 12 if code == 4 else 8
                for bit in range(bits):
                    if rest & (1 << bit):
                        emit(self.base + bit, self.y, self.pol)
                self.base = min(self.base + bits, BASE_LIMIT)
            elif code == 6:
                self.low = rest
            elif code == 8:
                self._set_high(rest)
            elif code == 10:
                triggers.append((self._t(), rest & 1))
            elif code in (1, 9, 11, 12, 13):
                self.unknown += 1
        if self.rollovers > (INT64_MAX // 1000) >> 24:
            raise RefError('time beyond int64')
        return events, triggers, outside


class RefLibcaer:
    unknown = 0

    def decode(self, payload: bytes, time_base: int, width: int, height: int):
        if len(payload) % 8:
            raise RefError('length')
        if not 0 <= time_base <= INT64_MAX - (len(payload) // 8 + 1) * (1 << 31) * 1000:
            raise RefError('time_base')
        events, outside = [], 0
        rollovers, last = 0, None
        for data, ts in struct.iter_unpack('<Ii', payload):
            if last is not None and ts < last:
                rollovers += 1
            last = ts
            x, y = (data >> 17) & 0x7FFF, (data >> 2) & 0x7FFF
            if x < width and y < height:
                events.append((x, y, time_base + (ts + rollovers * (1 << 31)) * 1000,
                               (data >> 1) & 1))
            else:
                outside += 1
        return events, [], outside


class RefMono:
    unknown = 0

    def decode(self, payload: bytes, time_base: int, width: int, height: int):
        if len(payload) % 8:
            raise RefError('length')
        if not 0 <= time_base <= INT64_MAX - ((1 << 32) - 1):
            raise RefError('time_base')
        events, outside = [], 0
        for (w,) in struct.iter_unpack('<Q', payload):
            x, y = (w >> 32) & 0xFFFF, (w >> 48) & 0x7FFF
            if x < width and y < height:
                events.append((x, y, time_base + (w & 0xFFFFFFFF), w >> 63))
            else:
                outside += 1
        return events, [], outside


REFERENCES = {'libcaer_cmp': RefLibcaerCmp, 'evt3': RefEvt3, 'libcaer': RefLibcaer,
              'mono': RefMono}
