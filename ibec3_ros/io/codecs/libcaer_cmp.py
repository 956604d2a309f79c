"""``libcaer_cmp`` (libcaer_driver's default): 16-bit words, code in the top 4 bits:
TIME_HIGH (t << 12), TIME_LOW, ADDR_X, ADDR_Y (emits an event, polarity bit 11),
VECT_BASE_Y, VECT_8 (8 events at y = base .. base+7, base += 8 after). Time in us from
the packet's ``time_base`` (ns); time state restarts with every packet, x and the
vector base carry over (``libcaer_cmp_types.h``, ``libcaer_decoder.h`` of
ros-event-camera/event_camera_codecs).
"""

from __future__ import annotations

import numpy as np

from ...errors import ArgumentError
from .base import (DecodedEvents, _WordCodes, _WordStateCodec, _encode_words, _expand_words,
                   _keep_inside, _last_index, _no_triggers, _split16)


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
