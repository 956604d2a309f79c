"""``mono``: 64-bit words: dt (ns) bits 0-31, x bits 32-47, y bits 48-62, polarity bit
63; t = time_base + dt (``mono_decoder.h`` of ros-event-camera/event_camera_codecs).
"""

from __future__ import annotations

import numpy as np

from .base import (DecodedEvents, _Codec, _keep_inside, _no_triggers, _records)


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


def encode_mono(x, y, t_ns, polarity, *, time_base: int) -> bytes:
    """Encode one packet as mono 64-bit words (dt in ns from time_base)."""
    dt = (np.asarray(t_ns, np.int64) - int(time_base)).astype(np.uint64)
    w = ((dt & np.uint64(0xFFFFFFFF)) | (np.asarray(x, np.uint64) << np.uint64(32))
         | (np.asarray(y, np.uint64) << np.uint64(48))
         | (np.asarray(polarity, np.uint64) << np.uint64(63)))
    return w.astype('<u8').tobytes()
