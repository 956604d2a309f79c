"""Decoders (and encoders) of the event_camera_msgs payload encodings, one module each,
behind one factory (:func:`make_decoder`), as event_camera_codecs keeps them.

Bit layouts follow the public headers of ros-event-camera/event_camera_codecs; each
module's docstring gives its encoding's. A decoder decodes one payload with numpy
(:meth:`_numpy_one`: state that the reference decoders carry from one word to the next,
such as the current address, the vector base or the time's high bits, is forward-filled
over word indices with ``np.maximum.accumulate``; vector words are expanded bit by bit),
or whole runs of payloads with the compiled kernels of ``io/csrc/`` where they are
built; the property tests hold both to a plain reference decoder. Decoders are
stateful objects (one per stream) because libcaer_cmp and evt3 carry state from packet
to packet. The only exception they raise is DecodeError. What every decoder shares is
in :mod:`.base`.
"""

from __future__ import annotations

from ...errors import DecodeError
from .base import (COORDINATE_LIMITS, INT64_MAX, PAYLOAD_REASONS, DecodedBatch, DecodedEvents,
                   _Codec)
from .evt3 import EVT3_ROLLOVER_LIMIT, Evt3Decoder, encode_evt3
from .libcaer import LibcaerDecoder, encode_libcaer
from .libcaer_cmp import LibcaerCmpDecoder, encode_libcaer_cmp
from .mono import MonoDecoder, encode_mono

__all__ = ['DecodedEvents', 'DecodedBatch', 'make_decoder', 'ENCODINGS', 'COORDINATE_LIMITS',
           'INT64_MAX', 'PAYLOAD_REASONS', 'EVT3_ROLLOVER_LIMIT',
           'encode_libcaer_cmp', 'encode_libcaer', 'encode_evt3', 'encode_mono',
           'LibcaerCmpDecoder', 'LibcaerDecoder', 'Evt3Decoder', 'MonoDecoder']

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
