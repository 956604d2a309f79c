"""``libcaer``: 8-byte libcaer polarity events {uint32 data, int32 timestamp us}; x bits
17-31, y bits 2-16, polarity bit 1; timestamps roll over at 2^31 us within a packet.
"""

from __future__ import annotations

import numpy as np

from .base import (DecodedEvents, INT64_MAX, _Codec, _keep_inside, _no_triggers, _records)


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


def encode_libcaer(x, y, t_ns, polarity, *, time_base: int) -> bytes:
    """Encode one packet as libcaer polarity events (valid bit set)."""
    t_us = (np.asarray(t_ns, np.int64) - int(time_base)) // 1000
    rec = np.zeros(len(x), dtype=[('data', '<u4'), ('ts', '<i4')])
    rec['data'] = ((np.asarray(x, np.uint32) << 17) | (np.asarray(y, np.uint32) << 2)
                   | (np.asarray(polarity, np.uint32) << 1) | 1)
    rec['ts'] = (t_us % (1 << 31)).astype(np.int32)
    return rec.tobytes()
